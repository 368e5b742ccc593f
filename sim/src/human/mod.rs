//! Humans at the wheel: the [`HumanInput`] trait the trainer consumes, and
//! simulated participants that act only through a handwheel-angle signal.
//!
//! A simulated participant never sets I(s_t) itself: it turns a wheel, a
//! simulated angle sensor samples the wheel at 100 Hz (±0.1° noise, 0.1°
//! quantisation), and firmware-core's detector decides the intervention from
//! those samples, exactly as it does for a real wheel. A replayed CAN log or
//! a live wheel implements the same trait, so the trainer does not know which
//! it has.
//!
//! ## The driver model
//!
//! * **Perception** (every [`DECISION_PERIOD_S`]): the participant predicts
//!   the ego's path for a horizon of `horizon_s` with its current yaw rate
//!   and the obstacles' current velocities, and sees **risk** if that path
//!   hits a vehicle or pedestrian, or leaves the road.
//! * **Reaction**: steering starts `reaction_delay_s` after risk is first
//!   seen (drawn per event).
//! * **Steering**: the participant picks a target lane (the one whose path
//!   ahead is clear; the right lane when both are), and computes the
//!   handwheel angle a pure-pursuit preview controller would use
//!   (preview `preview_s`), scaled by its `gain` error and offset by its
//!   lateral `bias_m`. While it has control it tracks that angle at up to
//!   `hand_rate_dps`; while it does not (the detector released, or it just
//!   started) and the applied steering differs from what it wants by more
//!   than `deadband_deg`, it **grabs**: a brisk minimum-jerk movement at its
//!   hand rate (overshooting by `grab_overshoot_deg` when the wheel is
//!   already close), which the detector sees as dα/dt > ε1.
//! * **Letting go**: once the predicted path is clear, the ego is within
//!   0.35 m of the target lane centre and heading within 3°, for `settle_s`,
//!   the participant holds the wheel still; after t_N the detector releases.
//! * **Availability**: in *intermittent* mode a participant takes part in 30
//!   of every 100 episodes (chosen at random within each block of 100, as the
//!   paper's "30 episodes per 100"), in *continuous* mode in all.

use crate::geometry::Obb;
use crate::math as M;
use crate::rng::Rng;
use crate::scenario::{Lane, LANE_WIDTH_M};
use crate::{Env, PedPhase, World, ROAD_HALF_WIDTH_M};
use serde::{Deserialize, Serialize};

/// How often a participant re-assesses the scene, s (human decisions at ~10 Hz).
pub const DECISION_PERIOD_S: f64 = 0.1;
/// Road edges are checked over this fraction of the horizon (a time to
/// line crossing is judged over a shorter time than a time to collision).
pub const EDGE_HORIZON_FRACTION: f64 = 0.5;
/// How long a participant expects the current turn to go on, s; after it the
/// predicted path keeps its heading.
pub const TURN_PREDICTION_S: f64 = 0.5;
/// Shortest preview distance of the path controller, m.
pub const MIN_PREVIEW_M: f64 = 8.0;
/// Room a participant leaves around a pedestrian when predicting conflicts, m.
pub const PEDESTRIAN_MARGIN_M: f64 = 0.3;
/// Time step of the participant's imagined manoeuvre, s.
pub const MANOEUVRE_DT_S: f64 = 0.1;
/// How much later the other lane's manoeuvre must meet an obstacle before
/// the participant prefers it to the lane it would otherwise take, s.
pub const MANOEUVRE_MARGIN_S: f64 = 0.5;
/// Angle-sensor noise, degrees (uniform ±).
pub const SENSOR_NOISE_DEG: f64 = 0.1;
/// Angle-sensor resolution, degrees per bit.
pub const SENSOR_RESOLUTION_DEG: f64 = 0.1;

/// What a human input sees of the world at a sample.
#[derive(Clone, Copy, Debug)]
pub struct HumanView<'a> {
    /// The environment (state before the coming step).
    pub env: &'a Env,
    /// The action α being applied.
    pub applied_alpha: f64,
    /// Whether the human currently has authority (I = 1).
    pub intervening: bool,
}

/// One handwheel reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandwheelReading {
    /// Angle, degrees, positive left.
    pub angle_deg: f32,
}

/// A source of handwheel angles: a simulated participant, a replayed log, or
/// a live wheel on CAN.
pub trait HumanInput {
    /// A new episode begins (episode index from 0, and its seed).
    fn begin_episode(&mut self, episode: u64, seed: u64);
    /// Whether the human takes part in the current episode.
    fn available(&self) -> bool;
    /// The reading at `timestamp_us` (monotonic), or `None` if the sensor
    /// gave none.
    fn handwheel(&mut self, view: &HumanView<'_>, timestamp_us: u64) -> Option<HandwheelReading>;
}

impl<H: HumanInput + ?Sized> HumanInput for Box<H> {
    fn begin_episode(&mut self, episode: u64, seed: u64) {
        (**self).begin_episode(episode, seed);
    }
    fn available(&self) -> bool {
        (**self).available()
    }
    fn handwheel(&mut self, view: &HumanView<'_>, timestamp_us: u64) -> Option<HandwheelReading> {
        (**self).handwheel(view, timestamp_us)
    }
}

/// A wheel nobody touches: held still at 0° (the "no human" baseline).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoHuman;

impl HumanInput for NoHuman {
    fn begin_episode(&mut self, _episode: u64, _seed: u64) {}
    fn available(&self) -> bool {
        false
    }
    fn handwheel(&mut self, _view: &HumanView<'_>, _timestamp_us: u64) -> Option<HandwheelReading> {
        Some(HandwheelReading { angle_deg: 0.0 })
    }
}

/// Participant proficiency (paper, Methods): trained on the simulator for
/// 30 minutes before the experiment, or not.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Proficiency {
    /// Proficient.
    Proficient,
    /// Non-proficient.
    NonProficient,
}

/// Driving qualification (paper, Methods): holds a driving licence or not.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Qualification {
    /// Qualified.
    Qualified,
    /// Unqualified.
    Unqualified,
}

/// Guidance mode (paper, Methods).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum GuidanceMode {
    /// The participant watches every episode.
    Continuous,
    /// The participant takes part in 30 of every 100 episodes.
    Intermittent,
    /// The participant takes part in the first [`FINETUNE_GUIDED_EPISODES`]
    /// episodes only (Experiment D's fine-tuning stage).
    FineTuning,
}

/// Episodes with a participant in the fine-tuning mode (Methods,
/// "Experiment D": guidance "only … within the first 10 episodes", then 20
/// without).
pub const FINETUNE_GUIDED_EPISODES: u64 = 10;

/// Episodes per block in intermittent mode.
pub const INTERMITTENT_BLOCK: u64 = 100;
/// Episodes with a participant per block in intermittent mode.
pub const INTERMITTENT_ACTIVE: u64 = 30;

/// One participant's parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParticipantParams {
    /// Mean delay from seeing risk to the first movement, s.
    pub reaction_delay_s: f64,
    /// Standard deviation of that delay per event, s.
    pub reaction_sd_s: f64,
    /// Prediction horizon of the risk check, s (a time-to-collision threshold).
    pub horizon_s: f64,
    /// Preview time of the path controller, s.
    pub preview_s: f64,
    /// Multiplies the ideal handwheel angle (1 = exact).
    pub gain: f64,
    /// Lateral offset of the participant's idea of a lane centre, m.
    pub bias_m: f64,
    /// Standard deviation of motor noise, degrees (per decision).
    pub noise_deg: f64,
    /// Peak hand speed, deg/s.
    pub hand_rate_dps: f64,
    /// Steering differences smaller than this are tolerated, degrees.
    pub deadband_deg: f64,
    /// Overshoot of a grab when the wheel is already near the wanted angle, degrees.
    pub grab_overshoot_deg: f64,
    /// How long the situation must be settled before letting go, s.
    pub settle_s: f64,
    /// Extra lateral clearance wanted around obstacles, m.
    pub clearance_m: f64,
    /// Largest bearing of the preview point from the road direction, degrees
    /// (how steeply the participant changes lanes).
    pub max_bearing_deg: f64,
}

impl ParticipantParams {
    /// The mean parameters of a profile.
    #[must_use]
    pub fn profile(p: Proficiency, q: Qualification) -> Self {
        let mut s = match p {
            Proficiency::Proficient => Self {
                reaction_delay_s: 0.45,
                reaction_sd_s: 0.08,
                horizon_s: 4.0,
                preview_s: 1.6,
                gain: 1.0,
                bias_m: 0.0,
                noise_deg: 1.0,
                hand_rate_dps: 300.0,
                deadband_deg: 4.0,
                grab_overshoot_deg: 12.0,
                settle_s: 0.6,
                clearance_m: 0.4,
                max_bearing_deg: 22.0,
            },
            Proficiency::NonProficient => Self {
                reaction_delay_s: 0.7,
                reaction_sd_s: 0.2,
                horizon_s: 3.2,
                preview_s: 1.2,
                gain: 1.0,
                bias_m: 0.0,
                noise_deg: 3.0,
                hand_rate_dps: 220.0,
                deadband_deg: 6.0,
                grab_overshoot_deg: 15.0,
                settle_s: 0.4,
                clearance_m: 0.3,
                max_bearing_deg: 18.0,
            },
        };
        if q == Qualification::Unqualified {
            s.horizon_s *= 0.8;
            s.clearance_m *= 0.5;
            s.settle_s *= 0.7;
        }
        s
    }

    /// A participant drawn around the profile's means from `seed`: gain
    /// error, lane-centre bias and reaction time differ between people.
    #[must_use]
    pub fn draw(p: Proficiency, q: Qualification, seed: u64) -> Self {
        let mut rng = Rng::substream(seed, 0x5041_5254);
        let mut s = Self::profile(p, q);
        let (gain_sd, bias_sd) = match (p, q) {
            (Proficiency::Proficient, Qualification::Qualified) => (0.05, 0.1),
            (Proficiency::Proficient, Qualification::Unqualified) => (0.08, 0.3),
            (Proficiency::NonProficient, Qualification::Qualified) => (0.2, 0.15),
            (Proficiency::NonProficient, Qualification::Unqualified) => (0.25, 0.4),
        };
        s.gain = rng.gaussian(1.0, gain_sd).clamp(0.5, 1.6);
        s.bias_m = rng.gaussian(0.0, bias_sd).clamp(-0.8, 0.8);
        s.reaction_delay_s = rng.gaussian(s.reaction_delay_s, 0.5 * s.reaction_sd_s).clamp(0.2, 2.0);
        s.hand_rate_dps = rng.gaussian(s.hand_rate_dps, 30.0).clamp(150.0, 450.0);
        s
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    Monitoring,
    Reacting { start_s: f64 },
    Steering { settled_since_s: Option<f64> },
}

/// A minimum-jerk movement of the wheel from `from` to `to`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Movement {
    t0_s: f64,
    duration_s: f64,
    from_deg: f64,
    to_deg: f64,
}

impl Movement {
    fn angle(&self, t_s: f64) -> f64 {
        let tau = ((t_s - self.t0_s) / self.duration_s).clamp(0.0, 1.0);
        let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        self.from_deg + (self.to_deg - self.from_deg) * s
    }
    fn done(&self, t_s: f64) -> bool {
        t_s >= self.t0_s + self.duration_s
    }
}

/// Counters of what a participant did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ParticipantStats {
    /// Risk events perceived.
    pub risks_seen: u32,
    /// Grabs (brisk take-over movements).
    pub grabs: u32,
    /// Times the participant let go after settling.
    pub let_go: u32,
}

/// A simulated participant.
#[derive(Clone, Debug)]
pub struct SimulatedParticipant {
    params: ParticipantParams,
    mode_setting: GuidanceMode,
    seed: u64,
    rng: Rng,
    available: bool,
    mode: Mode,
    wheel_deg: f64,
    movement: Option<Movement>,
    next_decision_s: f64,
    target: Lane,
    stats: ParticipantStats,
}

impl SimulatedParticipant {
    /// A participant with `params`, guidance mode `mode`, and its own
    /// randomness from `seed`.
    #[must_use]
    pub fn new(params: ParticipantParams, mode: GuidanceMode, seed: u64) -> Self {
        Self {
            params,
            mode_setting: mode,
            seed,
            rng: Rng::seed_from_u64(seed),
            available: true,
            mode: Mode::Monitoring,
            wheel_deg: 0.0,
            movement: None,
            next_decision_s: 0.0,
            target: Lane::Right,
            stats: ParticipantStats::default(),
        }
    }

    /// Its parameters.
    #[must_use]
    pub fn params(&self) -> &ParticipantParams {
        &self.params
    }

    /// What it did so far.
    #[must_use]
    pub fn stats(&self) -> &ParticipantStats {
        &self.stats
    }

    /// The handwheel angle the participant steers when it drives the whole
    /// episode itself (Vanilla-IL's demonstrations, Supp. Note 6): the target
    /// lane is re-chosen and the preview controller's angle, with motor noise,
    /// is returned, degrees (positive left).
    pub fn demonstrate_deg(&mut self, env: &Env) -> f64 {
        self.target = self.choose_lane(env);
        (self.wanted_deg(env) + self.rng.gaussian(0.0, self.params.noise_deg)).clamp(-135.0, 135.0)
    }

    /// Whether the participant is in intermittent mode's active set for
    /// `episode`: 30 episodes drawn without replacement in each block of 100.
    #[must_use]
    pub fn active_in(mode: GuidanceMode, seed: u64, episode: u64) -> bool {
        match mode {
            GuidanceMode::Continuous => true,
            GuidanceMode::FineTuning => episode < FINETUNE_GUIDED_EPISODES,
            GuidanceMode::Intermittent => {
                let block = episode / INTERMITTENT_BLOCK;
                let mut order: Vec<u64> = (0..INTERMITTENT_BLOCK).collect();
                let mut rng = Rng::substream(seed, 0x4241_0000 + block);
                for i in (1..order.len()).rev() {
                    let j = rng.below(i as u64 + 1) as usize;
                    order.swap(i, j);
                }
                order[..INTERMITTENT_ACTIVE as usize].contains(&(episode % INTERMITTENT_BLOCK))
            }
        }
    }

    fn sensor(&mut self) -> HandwheelReading {
        let noisy = self.wheel_deg + self.rng.range(-SENSOR_NOISE_DEG, SENSOR_NOISE_DEG);
        let q = (noisy / SENSOR_RESOLUTION_DEG).round() * SENSOR_RESOLUTION_DEG;
        HandwheelReading { angle_deg: q as f32 }
    }

    /// Whether the ego's predicted path over `horizon_s` conflicts with an
    /// obstacle or the road edge.
    fn predicted_conflict(&self, env: &Env, horizon_s: f64) -> bool {
        let w = env.world();
        let e = w.ego;
        let p = env.config().vehicle;
        let margin = self.params.clearance_m;
        let mut t = 0.0;
        while t <= horizon_s {
            // The current turn continues for TURN_PREDICTION_S, then the heading holds.
            let tt = t.min(TURN_PREDICTION_S);
            let h = e.heading_rad + e.yaw_rate_rps * tt;
            let (xt, yt) = if e.yaw_rate_rps.abs() < 1e-9 {
                (e.x_m + e.speed_mps * tt * M::cos(e.heading_rad), e.y_m + e.speed_mps * tt * M::sin(e.heading_rad))
            } else {
                let r = e.speed_mps / e.yaw_rate_rps;
                (e.x_m + r * (M::sin(h) - M::sin(e.heading_rad)), e.y_m + r * (M::cos(e.heading_rad) - M::cos(h)))
            };
            let rest = t - tt;
            let (x, y) = (xt + e.speed_mps * rest * M::cos(h), yt + e.speed_mps * rest * M::sin(h));
            let ego = Obb {
                x_m: x,
                y_m: y,
                heading_rad: h,
                half_length_m: p.length_m / 2.0,
                half_width_m: p.width_m / 2.0 + margin,
            };
            let (lo, hi) = ego.y_extent();
            let edge = ROAD_HALF_WIDTH_M + margin;
            if t <= EDGE_HORIZON_FRACTION * horizon_s && (lo < -edge || hi > edge) {
                return true;
            }
            if Self::meets_obstacle(w, &ego, t) {
                return true;
            }
            t += 0.1;
        }
        false
    }

    /// Whether `ego` (a footprint `t` s from now) meets a vehicle moving on
    /// at its speed or a pedestrian (walking on, or waiting), each
    /// pedestrian with [`PEDESTRIAN_MARGIN_M`] around it.
    fn meets_obstacle(w: &World, ego: &Obb, t: f64) -> bool {
        let vehicle = w.vehicles.iter().any(|v| {
            let mut b = v.body;
            b.x_m += v.speed_mps * t;
            b.intersects(ego)
        });
        vehicle
            || w.pedestrians.iter().filter(|ped| ped.phase != PedPhase::Gone).any(|ped| {
                let mut b = ped.body;
                if ped.phase == PedPhase::Walking {
                    b.y_m += ped.vy_mps * t;
                }
                b.half_width_m += PEDESTRIAN_MARGIN_M;
                b.half_length_m += PEDESTRIAN_MARGIN_M;
                b.intersects(ego)
            })
    }

    /// Free distance ahead in a lane (to the first vehicle or crossing
    /// pedestrian whose footprint overlaps it), m.
    fn lane_free_m(env: &Env, lane: Lane, clearance_m: f64) -> f64 {
        let w = env.world();
        let e = w.ego;
        let (lo, hi) = (
            lane.centre_y_m() - LANE_WIDTH_M / 2.0 - clearance_m,
            lane.centre_y_m() + LANE_WIDTH_M / 2.0 + clearance_m,
        );
        // An obstacle whose front is a metre behind the ego's rear is passed.
        let rear_limit = e.x_m - env.config().vehicle.length_m / 2.0 - 1.0;
        let horizon = 3.0 * e.speed_mps;
        let mut free = f64::INFINITY;
        let mut check = |b: &Obb, vx: f64| {
            // Where it will be when the ego gets there (constant velocities).
            let closing = (e.speed_mps - vx).max(0.1);
            let gap = b.x_m - e.x_m;
            if b.x_m + b.half_length_m < rear_limit || b.y_m + b.half_width_m < lo || b.y_m - b.half_width_m > hi {
                return;
            }
            free = free.min((gap / closing * e.speed_mps).max(0.0));
        };
        for v in &w.vehicles {
            check(&v.body, v.speed_mps);
        }
        for p in &w.pedestrians {
            if p.phase == PedPhase::Walking {
                // Where the pedestrian will be when the ego reaches it.
                let eta = ((p.body.x_m - e.x_m) / e.speed_mps).max(0.0);
                let mut b = p.body;
                b.y_m += p.vy_mps * eta.min(horizon);
                check(&b, 0.0);
            }
        }
        free
    }

    fn choose_lane(&self, env: &Env) -> Lane {
        let c = self.params.clearance_m;
        let right = Self::lane_free_m(env, Lane::Right, c);
        let left = Self::lane_free_m(env, Lane::Left, c);
        let need = env.world().ego.speed_mps * (self.params.horizon_s + 1.0);
        let preferred = if right >= need || right >= left { Lane::Right } else { Lane::Left };
        // Anticipation: a driver does not swerve into the path of someone
        // crossing. Imagine driving to each lane over the horizon; if the
        // preferred manoeuvre meets an obstacle before the other does, take
        // the other.
        let other = match preferred {
            Lane::Right => Lane::Left,
            Lane::Left => Lane::Right,
        };
        let t_pref = self.manoeuvre_conflict_s(env, preferred);
        if t_pref.is_finite() && self.manoeuvre_conflict_s(env, other) > t_pref + MANOEUVRE_MARGIN_S {
            other
        } else {
            preferred
        }
    }

    /// When driving to `lane` with this participant's controller would first
    /// meet an obstacle or a road edge (s from now, `INFINITY` if not within
    /// the horizon). A kinematic rollout: vehicles at their speeds, walking
    /// pedestrians at theirs, waiting pedestrians where they stand.
    fn manoeuvre_conflict_s(&self, env: &Env, lane: Lane) -> f64 {
        let w = env.world();
        let p = env.config().vehicle;
        let mut e = w.ego;
        let margin = self.params.clearance_m;
        let d = (e.speed_mps * self.params.preview_s).max(MIN_PREVIEW_M);
        let y_t = lane.centre_y_m() + self.params.bias_m;
        let lim = self.params.max_bearing_deg.to_radians();
        let mut t = 0.0;
        while t <= self.params.horizon_s {
            let ego = Obb {
                x_m: e.x_m,
                y_m: e.y_m,
                heading_rad: e.heading_rad,
                half_length_m: p.length_m / 2.0,
                half_width_m: p.width_m / 2.0 + margin,
            };
            let (lo, hi) = ego.y_extent();
            if lo < -ROAD_HALF_WIDTH_M || hi > ROAD_HALF_WIDTH_M {
                return t;
            }
            if Self::meets_obstacle(w, &ego, t) {
                return t;
            }
            let delta = p.pursuit_wheel_angle_rad(&e, y_t, d, lim);
            let yaw_rate = e.speed_mps * M::tan(delta) / p.wheelbase_m;
            e.x_m += e.speed_mps * MANOEUVRE_DT_S * M::cos(e.heading_rad);
            e.y_m += e.speed_mps * MANOEUVRE_DT_S * M::sin(e.heading_rad);
            e.heading_rad += yaw_rate * MANOEUVRE_DT_S;
            t += MANOEUVRE_DT_S;
        }
        f64::INFINITY
    }

    /// Handwheel angle of a pure-pursuit controller aiming at the target
    /// lane centre (+ bias), degrees.
    fn wanted_deg(&self, env: &Env) -> f64 {
        let e = env.world().ego;
        let p = env.config().vehicle;
        let d = (e.speed_mps * self.params.preview_s).max(MIN_PREVIEW_M);
        let y_t = self.target.centre_y_m() + self.params.bias_m;
        // Bearing of the preview point, limited: people change lanes at a
        // moderate angle rather than aiming straight at the other lane.
        let delta = p.pursuit_wheel_angle_rad(&e, y_t, d, self.params.max_bearing_deg.to_radians());
        (self.params.gain * delta.to_degrees() * p.steering_ratio).clamp(-135.0, 135.0)
    }

    fn settled(&self, env: &Env) -> bool {
        let e = env.world().ego;
        let y_t = self.target.centre_y_m() + self.params.bias_m;
        (e.y_m - y_t).abs() < 0.35
            && e.heading_rad.to_degrees().abs() < 3.0
            && !self.predicted_conflict(env, self.params.horizon_s)
    }

    fn decide(&mut self, view: &HumanView<'_>, t_s: f64) {
        let env = view.env;
        match self.mode {
            Mode::Monitoring => {
                if self.predicted_conflict(env, self.params.horizon_s) {
                    self.stats.risks_seen += 1;
                    let delay = self.rng.gaussian(self.params.reaction_delay_s, self.params.reaction_sd_s).max(0.15);
                    self.mode = Mode::Reacting { start_s: t_s + delay };
                }
            }
            Mode::Reacting { start_s } => {
                if t_s >= start_s && !self.predicted_conflict(env, self.params.horizon_s) {
                    // The threat resolved itself while reacting: stand down.
                    self.mode = Mode::Monitoring;
                } else if t_s >= start_s {
                    self.target = self.choose_lane(env);
                    self.mode = Mode::Steering { settled_since_s: None };
                    self.steer(view, t_s);
                }
            }
            Mode::Steering { settled_since_s } => {
                self.target = self.choose_lane(env);
                if self.settled(env) {
                    let since = settled_since_s.unwrap_or(t_s);
                    if t_s - since >= self.params.settle_s {
                        // Let go: hold the wheel still where it is.
                        self.movement = None;
                        self.mode = Mode::Monitoring;
                        self.stats.let_go += 1;
                        return;
                    }
                    self.mode = Mode::Steering { settled_since_s: Some(since) };
                } else {
                    self.mode = Mode::Steering { settled_since_s: None };
                }
                self.steer(view, t_s);
            }
        }
    }

    fn steer(&mut self, view: &HumanView<'_>, t_s: f64) {
        let wanted = (self.wanted_deg(view.env) + self.rng.gaussian(0.0, self.params.noise_deg)).clamp(-135.0, 135.0);
        let applied_deg = firmware_core::units::angle_deg_from_alpha_f64(view.applied_alpha);
        if self.movement.is_some_and(|m| !m.done(t_s)) {
            // A movement is under way: a hand finishes it before the next.
            return;
        }
        let from = self.wheel_deg;
        if view.intervening {
            // In control: track the wanted angle within one decision period.
            let max_step = self.params.hand_rate_dps * DECISION_PERIOD_S;
            let to = from + (wanted - from).clamp(-max_step, max_step);
            self.movement = Some(Movement { t0_s: t_s, duration_s: DECISION_PERIOD_S, from_deg: from, to_deg: to });
        } else if (applied_deg - wanted).abs() > self.params.deadband_deg {
            // Not in control and the car does not steer as wanted: grab.
            self.stats.grabs += 1;
            let mut to = wanted;
            if (to - from).abs() < self.params.grab_overshoot_deg {
                // Already near: a brisk turn past the wanted angle (away from
                // the wheel's end stop), the tracking brings it back.
                let mut dir = if wanted >= applied_deg { 1.0 } else { -1.0 };
                if (wanted + dir * self.params.grab_overshoot_deg).abs() > 135.0 {
                    dir = -dir;
                }
                to = wanted + dir * self.params.grab_overshoot_deg;
            }
            // Minimum jerk: peak speed 1.875·Δ/T at the participant's hand rate.
            let duration = (1.875 * (to - from).abs() / self.params.hand_rate_dps).clamp(0.08, 0.6);
            self.movement = Some(Movement { t0_s: t_s, duration_s: duration, from_deg: from, to_deg: to });
        }
    }
}

impl HumanInput for SimulatedParticipant {
    fn begin_episode(&mut self, episode: u64, seed: u64) {
        self.available = Self::active_in(self.mode_setting, self.seed, episode);
        self.rng = Rng::substream(self.seed ^ seed, episode);
        self.mode = Mode::Monitoring;
        self.movement = None;
        self.wheel_deg = 0.0;
        self.next_decision_s = 0.0;
    }

    fn available(&self) -> bool {
        self.available
    }

    fn handwheel(&mut self, view: &HumanView<'_>, timestamp_us: u64) -> Option<HandwheelReading> {
        let t_s = timestamp_us as f64 * 1e-6;
        if self.available && t_s + 1e-9 >= self.next_decision_s {
            self.decide(view, t_s);
            self.next_decision_s = t_s + DECISION_PERIOD_S;
        }
        if let Some(m) = self.movement {
            self.wheel_deg = m.angle(t_s);
        }
        Some(self.sensor())
    }
}

/// The seed of a run's participant (its parameters and its randomness),
/// apart from the run's own streams.
#[must_use]
pub fn participant_seed(run_seed: u64) -> u64 {
    run_seed ^ 0x4855_4d41_4e00
}

/// The participant of a training run, or nobody.
#[derive(Clone, Debug)]
pub enum Human {
    /// No human (vanilla TD3).
    Nobody(NoHuman),
    /// A simulated participant.
    Simulated(Box<SimulatedParticipant>),
}

impl HumanInput for Human {
    fn begin_episode(&mut self, episode: u64, seed: u64) {
        match self {
            Self::Nobody(h) => h.begin_episode(episode, seed),
            Self::Simulated(h) => h.begin_episode(episode, seed),
        }
    }
    fn available(&self) -> bool {
        match self {
            Self::Nobody(h) => h.available(),
            Self::Simulated(h) => h.available(),
        }
    }
    fn handwheel(&mut self, view: &HumanView<'_>, timestamp_us: u64) -> Option<crate::human::HandwheelReading> {
        match self {
            Self::Nobody(h) => h.handwheel(view, timestamp_us),
            Self::Simulated(h) => h.handwheel(view, timestamp_us),
        }
    }
}

#[cfg(test)]
mod tests;
