//! The ego vehicle: a kinematic bicycle model at constant speed.
//!
//! ẋ = v·cos ψ, ẏ = v·sin ψ, ψ̇ = v·tan δ / L, with δ the road-wheel angle.
//! For a steering angle held over a physics step the motion is an exact
//! circular arc, so the integration has no step-size error. The handwheel
//! angle maps to δ by a fixed steering ratio.

use crate::math as M;
use serde::{Deserialize, Serialize};

/// Vehicle parameters (a mid-size passenger car, e.g. CARLA's Tesla Model 3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Wheelbase L, m.
    pub wheelbase_m: f64,
    /// Handwheel angle / road-wheel angle. 13.5: ±135° of handwheel (the
    /// paper's range) gives ±10° at the road wheels.
    pub steering_ratio: f64,
    /// Body length, m.
    pub length_m: f64,
    /// Body width, m.
    pub width_m: f64,
}

impl VehicleParams {
    /// Road-wheel angle (rad, positive left) of a pure-pursuit controller
    /// aiming at the point `preview_m` ahead on the line y = `target_y_m`,
    /// with the bearing of that point limited to ± `max_bearing_rad`:
    /// δ = atan(2L·sin(η)/d), η the bearing relative to the heading.
    #[must_use]
    pub fn pursuit_wheel_angle_rad(
        &self,
        ego: &EgoState,
        target_y_m: f64,
        preview_m: f64,
        max_bearing_rad: f64,
    ) -> f64 {
        let bearing = M::atan2(target_y_m - ego.y_m, preview_m).clamp(-max_bearing_rad, max_bearing_rad);
        let eta = bearing - ego.heading_rad;
        M::atan(2.0 * self.wheelbase_m * M::sin(eta) / preview_m)
    }
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self { wheelbase_m: 2.875, steering_ratio: 13.5, length_m: 4.7, width_m: 1.9 }
    }
}

/// The ego's state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EgoState {
    /// Centre x along the road, m.
    pub x_m: f64,
    /// Centre y (left positive), m.
    pub y_m: f64,
    /// Heading, rad (0 along the road, positive left).
    pub heading_rad: f64,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Yaw rate, rad/s (positive left).
    pub yaw_rate_rps: f64,
    /// Lateral acceleration, m/s² (positive left), v·ψ̇.
    pub lat_acc_mps2: f64,
}

impl EgoState {
    /// Road-wheel angle δ for a handwheel angle, rad.
    #[must_use]
    pub fn road_wheel_rad(p: &VehicleParams, handwheel_deg: f64) -> f64 {
        (handwheel_deg / p.steering_ratio).to_radians()
    }

    /// Yaw rate v·tan δ / L for a handwheel angle, rad/s.
    #[must_use]
    pub fn yaw_rate_for(&self, p: &VehicleParams, handwheel_deg: f64) -> f64 {
        self.speed_mps * M::tan(Self::road_wheel_rad(p, handwheel_deg)) / p.wheelbase_m
    }

    /// Advances `n` steps of `dt_s` at yaw rate `omega` (an exact arc per
    /// step), rotating the heading's sine and cosine instead of evaluating
    /// them per step. Returns (sin ψ, cos ψ) at the end.
    pub fn advance_arc(
        &mut self,
        omega: f64,
        dt_s: f64,
        n: u32,
        mut on_step: impl FnMut(&Self, f64, f64) -> bool,
    ) -> (f64, f64) {
        let v = self.speed_mps;
        let (mut s, mut c) = M::sin_cos(self.heading_rad);
        let (sd, cd) = M::sin_cos(omega * dt_s);
        self.yaw_rate_rps = omega;
        self.lat_acc_mps2 = v * omega;
        for _ in 0..n {
            if omega.abs() < 1e-9 {
                self.x_m += v * c * dt_s;
                self.y_m += v * s * dt_s;
            } else {
                let r = v / omega;
                let (s1, c1) = (s * cd + c * sd, c * cd - s * sd);
                self.x_m += r * (s1 - s);
                self.y_m += r * (c - c1);
                self.heading_rad += omega * dt_s;
                (s, c) = (s1, c1);
            }
            if !on_step(self, s, c) {
                break;
            }
        }
        (s, c)
    }

    /// Advances `dt_s` with the handwheel at `handwheel_deg` (positive left).
    pub fn advance(&mut self, p: &VehicleParams, handwheel_deg: f64, dt_s: f64) {
        let delta = Self::road_wheel_rad(p, handwheel_deg);
        let v = self.speed_mps;
        let omega = v * M::tan(delta) / p.wheelbase_m;
        let h0 = self.heading_rad;
        if omega.abs() < 1e-9 {
            self.x_m += v * M::cos(h0) * dt_s;
            self.y_m += v * M::sin(h0) * dt_s;
        } else {
            let h1 = h0 + omega * dt_s;
            let r = v / omega;
            self.x_m += r * (M::sin(h1) - M::sin(h0));
            self.y_m += r * (M::cos(h0) - M::cos(h1));
            self.heading_rad = h1;
        }
        self.yaw_rate_rps = omega;
        self.lat_acc_mps2 = v * omega;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_state_yaw_rate_is_v_tan_delta_over_l() {
        let p = VehicleParams::default();
        for hw in [-135.0, -40.0, 10.0, 90.0] {
            let mut s =
                EgoState { x_m: 0.0, y_m: 0.0, heading_rad: 0.0, speed_mps: 7.0, yaw_rate_rps: 0.0, lat_acc_mps2: 0.0 };
            for _ in 0..500 {
                s.advance(&p, hw, 0.01);
            }
            let delta = (hw / 13.5_f64).to_radians();
            let want = 7.0 * M::tan(delta) / 2.875;
            assert!((s.yaw_rate_rps - want).abs() < 1e-12);
            assert!((s.heading_rad - want * 5.0).abs() < 1e-9, "heading after 5 s");
            // The path is a circle of radius v/ω about the start's turn centre.
            let r = 7.0 / want;
            let d = (s.x_m.powi(2) + (s.y_m - r).powi(2)).sqrt();
            assert!((d - r.abs()).abs() < 1e-6);
            assert!((s.lat_acc_mps2 - 7.0 * want).abs() < 1e-12);
        }
    }

    #[test]
    fn straight_stays_straight_and_substeps_agree() {
        let p = VehicleParams::default();
        let mut a =
            EgoState { x_m: 0.0, y_m: -1.75, heading_rad: 0.0, speed_mps: 5.0, yaw_rate_rps: 0.0, lat_acc_mps2: 0.0 };
        for _ in 0..1000 {
            a.advance(&p, 0.0, 0.01);
        }
        assert_eq!((a.y_m, a.heading_rad), (-1.75, 0.0));
        assert!((a.x_m - 50.0).abs() < 1e-9);
        let (mut b, mut c) = (a, a);
        b.advance(&p, 30.0, 0.05);
        for _ in 0..5 {
            c.advance(&p, 30.0, 0.01);
        }
        assert!((b.x_m - c.x_m).abs() < 1e-9 && (b.y_m - c.y_m).abs() < 1e-9, "exact arcs");
    }
}
