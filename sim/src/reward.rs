//! The reward of the paper, Eq. 14–18, and the two shaping schemes.
//!
//! r_t = τ1·c_side + τ2·c_front + τ3·c_smo + τ4·c_fail (Eq. 14) with
//!
//! * c_side = −|1 − f_sig(min(d_left, d_right); θ_side)| (Eq. 15), d the
//!   distance from the ego's outermost point to each road edge, m;
//! * c_front = −|1 − f_sig(d_front; θ_front)| if a vehicle or a pedestrian is
//!   ahead in the ego's lane, else 0 (Eq. 16), d_front bumper to bumper, m.
//!   While the ego's footprint overlaps both lanes, both are its lanes
//!   ([`super::Env::front_distance`]): otherwise driving astride the centre
//!   line would hide the car ahead in the lane it is leaving;
//! * c_smo = −(|dα/dt| + |α − 0.5|) (Eq. 17). The paper's signed sum would
//!   reward steering one way; the magnitudes are what "smoothness" means.
//!   dα/dt is the change of α per paper step (0.05 s), so its size does not
//!   depend on the control rate;
//! * c_fail = −1 on a collision or leaving the road (Eq. 18);
//! * c_lane = −|y − y_lane| / (W/2), the distance of the ego's centre from
//!   the nearest lane centre as a share of half a lane width W, weighted by
//!   [`RewardConfig::tau_lane`] (not in Eq. 14; 0 = the paper). With the
//!   authors' θ_side = 2, Eq. 15 costs 0.67 per step in a lane centre
//!   (0.8 m from the edge) and 0.02 on the centre line (2.55 m): it pays
//!   the agent to drive astride the lanes. The trainer's defaults
//!   (`hugdrl_rl::config::training_reward`) make c_side an edge cost only
//!   (θ_side = 6 /m) and pay for keeping to a lane with c_lane.
//!
//! f_sig(x; θ) = 2/(1 + e^(−θx)) − 1 maps a distance ≥ 0 into [0, 1), the
//! "sigmoid-like normalisation" of the paper, with the authors' θ (2 for the
//! road sides, 1 for the front distance, clipped at 10 m and 25 m). The
//! weights τ default to the authors' code (2, 1, 3, 10); the paper gives no
//! numbers. Eq. 14 has no success term; [`RewardConfig::tau_success`] adds
//! one (0 by default, the authors' code used +10).
//!
//! Shaping scheme 1 (Eq. 19–20): F = γ·φ(s′) − φ(s) with the paper's
//! heuristic potential φ(s) = κ·(P_x − P_x,spawn), the longitudinal progress
//! from the spawn point. Scheme 2 (Eq. 21): NGU-style novelty, see
//! [`super::ngu`].

use super::scenario::LANE_WIDTH_M;
use crate::math as M;
use serde::{Deserialize, Serialize};

/// Which shaping term is added to Eq. 14.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Shaping {
    /// Scheme 0: the plain reward.
    #[default]
    None,
    /// Scheme 1: potential-based progress shaping (Eq. 19–20).
    Potential,
    /// Scheme 2: NGU-style novelty (Eq. 21).
    Ngu,
}

/// Reward parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// τ1, road-side cost weight.
    pub tau_side: f64,
    /// τ2, front-obstacle cost weight.
    pub tau_front: f64,
    /// τ3, smoothness cost weight.
    pub tau_smooth: f64,
    /// τ4, failure cost weight.
    pub tau_fail: f64,
    /// τ_lane, lane-centre cost weight (not in Eq. 14; 0 = the paper).
    pub tau_lane: f64,
    /// Reward on success (not in Eq. 14; 0 = the paper).
    pub tau_success: f64,
    /// Reward for every step that does not fail (not in Eq. 14; 0 = the
    /// paper, the authors' code used +0.2). Eq. 14 alone costs at least
    /// 2·(1 − f_sig(0.85 m; 2)) ≈ 0.62 per step in a lane centre, so under
    /// γ = 0.95 an early crash (−10) returns more than driving on; the
    /// trainer's default of 1.0 makes a well-driven step worth more than it
    /// costs.
    pub alive_per_step: f64,
    /// θ of f_sig for the road-side distance, 1/m.
    pub theta_side_per_m: f64,
    /// Road-side distance clip, m.
    pub side_clip_m: f64,
    /// θ of f_sig for the front distance, 1/m.
    pub theta_front_per_m: f64,
    /// Front distance clip (and sensing range of c_front), m.
    pub front_clip_m: f64,
    /// Shaping scheme.
    pub shaping: Shaping,
    /// γ of the potential-based shaping (Supplementary Table 1: 0.95).
    pub shaping_gamma: f64,
    /// κ of φ(s) = κ·progress, per m.
    pub potential_per_m: f64,
    /// β: scale of the NGU term.
    pub ngu_beta: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            tau_side: 2.0,
            tau_front: 1.0,
            tau_smooth: 3.0,
            tau_fail: 10.0,
            tau_lane: 0.0,
            tau_success: 0.0,
            alive_per_step: 0.0,
            theta_side_per_m: 2.0,
            side_clip_m: 10.0,
            theta_front_per_m: 1.0,
            front_clip_m: 25.0,
            shaping: Shaping::None,
            shaping_gamma: 0.95,
            potential_per_m: 0.1,
            ngu_beta: 0.1,
        }
    }
}

/// The terms of one step's reward.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct RewardTerms {
    /// c_side (Eq. 15).
    pub side: f64,
    /// c_front (Eq. 16).
    pub front: f64,
    /// c_smo (Eq. 17).
    pub smooth: f64,
    /// c_fail (Eq. 18).
    pub fail: f64,
    /// c_lane (not in Eq. 14).
    pub lane: f64,
    /// Success bonus (if configured).
    pub success: f64,
    /// Survival bonus (if configured).
    pub alive: f64,
    /// Shaping term F (scheme 1 or 2), already scaled.
    pub shaping: f64,
}

impl RewardTerms {
    /// r_t: Eq. 14 plus success and shaping.
    #[must_use]
    pub fn total(&self, c: &RewardConfig) -> f64 {
        c.tau_side * self.side
            + c.tau_front * self.front
            + c.tau_smooth * self.smooth
            + c.tau_fail * self.fail
            + c.tau_lane * self.lane
            + self.success
            + self.alive
            + self.shaping
    }
}

/// f_sig(x; θ) = 2/(1 + e^(−θx)) − 1, for x ≥ 0 in [0, 1).
#[must_use]
pub fn f_sig(x: f64, theta: f64) -> f64 {
    2.0 / (1.0 + M::exp(-theta * x.max(0.0))) - 1.0
}

/// Inputs of Eq. 15–18 for one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardInputs {
    /// Distance of the ego's leftmost point to the left road edge, m.
    pub d_left_m: f64,
    /// Distance of the ego's rightmost point to the right road edge, m.
    pub d_right_m: f64,
    /// Bumper-to-bumper distance to the obstacle ahead in the ego's lane.
    pub d_front_m: Option<f64>,
    /// Distance of the ego's centre from the nearest lane centre, m.
    pub lane_offset_m: f64,
    /// α applied this step.
    pub alpha: f64,
    /// α applied the step before.
    pub prev_alpha: f64,
    /// Control period, s.
    pub dt_s: f64,
    /// The step ended in a failure.
    pub failed: bool,
    /// The step ended in success.
    pub succeeded: bool,
}

/// The paper's step of reference for dα/dt, s (20 Hz): firmware-core's,
/// in `f64` (the division rounds to the nearest `f64`, as the literal 0.05
/// does).
pub const PAPER_STEP_S: f64 = firmware_core::detector::PAPER_STEP_US as f64 / 1e6;

/// Eq. 15–18 (shaping is added by the environment).
#[must_use]
pub fn terms(c: &RewardConfig, i: &RewardInputs) -> RewardTerms {
    let side_d = i.d_left_m.min(i.d_right_m).clamp(0.0, c.side_clip_m);
    let side = -(1.0 - f_sig(side_d, c.theta_side_per_m)).abs();
    let front = match i.d_front_m {
        Some(d) if d < c.front_clip_m => -(1.0 - f_sig(d.clamp(0.0, c.front_clip_m), c.theta_front_per_m)).abs(),
        _ => 0.0,
    };
    let rate_per_step = (i.alpha - i.prev_alpha).abs() * PAPER_STEP_S / i.dt_s.max(1e-9);
    let smooth = -(rate_per_step + (i.alpha - 0.5).abs());
    RewardTerms {
        side,
        front,
        smooth,
        fail: if i.failed { -1.0 } else { 0.0 },
        lane: -(i.lane_offset_m.abs() / (0.5 * LANE_WIDTH_M)).min(1.0),
        success: if i.succeeded { c.tau_success } else { 0.0 },
        alive: if i.failed { 0.0 } else { c.alive_per_step },
        shaping: 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_terms() {
        let c = RewardConfig::default();
        let i = RewardInputs {
            d_left_m: 4.3,
            d_right_m: 0.8,
            d_front_m: Some(3.0),
            lane_offset_m: 0.7,
            alpha: 0.55,
            prev_alpha: 0.5,
            dt_s: 0.05,
            failed: false,
            succeeded: false,
        };
        let t = terms(&c, &i);
        // f_sig(0.8; 2) = 2/(1+e^-1.6) - 1 = 0.664037
        assert!((t.side + (1.0 - 0.664_036_770)).abs() < 1e-6, "{}", t.side);
        // f_sig(3; 1) = 0.905148
        assert!((t.front + (1.0 - 0.905_148_254)).abs() < 1e-6, "{}", t.front);
        assert!((t.smooth + 0.1).abs() < 1e-12);
        assert!((t.lane + 0.4).abs() < 1e-12, "0.7 m of a 1.75 m half lane");
        assert_eq!(terms(&c, &RewardInputs { lane_offset_m: -2.0, ..i }).lane, -1.0);
        let with_lane = RewardConfig { tau_lane: 0.5, ..c };
        assert!((t.total(&with_lane) - t.total(&c) + 0.2).abs() < 1e-12);
        // At 50 Hz the same change per 20 ms is a 2.5× faster rate.
        let t50 = terms(&c, &RewardInputs { dt_s: 0.02, ..i });
        assert!((t50.smooth + (0.05 * 2.5 + 0.05)).abs() < 1e-12);
        let fail = terms(&c, &RewardInputs { failed: true, d_front_m: None, ..i });
        assert_eq!((fail.fail, fail.front), (-1.0, 0.0));
        assert!((fail.total(&c) - (2.0 * t.side + 3.0 * t.smooth - 10.0)).abs() < 1e-12);
    }
}
