//! The driving simulator: the paper's two-lane road, scenarios 0–5, the
//! ego on a kinematic bicycle, obstacle vehicles and crossing pedestrians.
//!
//! A gymnasium-like API: [`Env::reset`] with a seed, [`Env::step`] with the
//! applied action α ∈ [0, 1], giving the reward, `terminated` (success or
//! failure) and `truncated` (time limit) separately, and [`StepInfo`] with the
//! per-step metrics. Observations are written into caller buffers:
//! [`Env::observe_vector`] (the compact vector, `docs/simulator.md`) and
//! [`Env::render_image`] (the paper's 45×80 semantic image). The same seed
//! gives the same episode bit for bit. [`batch::BatchEnv`] steps many at once.
//!
//! Time: physics advances in fixed steps of [`SimConfig::physics_dt_s`]
//! (10 ms) whatever the control rate (20 Hz training, 50 Hz testing); the
//! action is held over the substeps of one control period.

#![deny(unsafe_code)]

pub mod agents;
pub mod audit;
pub mod augment;
pub mod batch;
pub mod bench;
pub mod geometry;
pub mod guided;
pub mod human;
pub mod io;
pub mod math;
pub mod ngu;
pub mod observe;
pub mod oracle;
pub mod reward;
pub mod rng;
pub mod scenario;
pub mod topview;
pub mod vehicle;

use crate::rng::Rng;
use geometry::Obb;
use reward::{RewardConfig, RewardInputs, RewardTerms, Shaping};
use scenario::{Lane, PedestrianSpec, Scenario, Side, VehicleKind, LANE_WIDTH_M, ROAD_WIDTH_M};
use serde::{Deserialize, Serialize};
use vehicle::{EgoState, VehicleParams};

pub use augment::SpawnAugment;
pub use observe::{observe_env, Normaliser, ObsKind, IMAGE_COLS, IMAGE_LEN, IMAGE_ROWS, OBS_DIM, OBS_LAYOUT_ID};

/// Seed of the NGU networks (fixed, so runs are comparable).
pub const NGU_SEED: u64 = 0x004E_4755;

/// Half the road width, m: the road edges are at y = ±3.5 m.
pub const ROAD_HALF_WIDTH_M: f64 = ROAD_WIDTH_M / 2.0;
/// Training control rate (paper, Supplementary Note 2): 20 Hz.
pub const TRAIN_HZ: f64 = 20.0;
/// Testing control rate (task statement): 50 Hz.
pub const TEST_HZ: f64 = 50.0;

/// Simulator parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Control rate, Hz; must divide the physics rate.
    pub control_hz: f64,
    /// Physics step, s (10 ms).
    pub physics_dt_s: f64,
    /// Randomise spawns with the scenario's jitter ranges (off: nominal).
    pub randomise_spawn: bool,
    /// Ego vehicle.
    pub vehicle: VehicleParams,
    /// Reward.
    pub reward: RewardConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            control_hz: TRAIN_HZ,
            physics_dt_s: 0.01,
            randomise_spawn: true,
            vehicle: VehicleParams::default(),
            reward: RewardConfig::default(),
        }
    }
}

impl SimConfig {
    /// Physics substeps per control step.
    ///
    /// # Errors
    /// If the control period is not a whole number of physics steps.
    pub fn substeps(&self) -> Result<u32, SimError> {
        let n = 1.0 / (self.control_hz * self.physics_dt_s);
        if !(n.is_finite() && n >= 1.0 && (n - n.round()).abs() < 1e-9) {
            return Err(SimError::Rate { control_hz: self.control_hz, physics_dt_s: self.physics_dt_s });
        }
        Ok(n.round() as u32)
    }
}

/// Bad simulator configuration.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The control period is not a multiple of the physics step.
    #[error("control rate {control_hz} Hz is not a whole number of {physics_dt_s} s physics steps")]
    Rate {
        /// Control rate.
        control_hz: f64,
        /// Physics step.
        physics_dt_s: f64,
    },
    /// An action outside [0, 1] or not finite.
    #[error("action α = {0} is not within [0, 1]")]
    Action(f64),
}

/// An obstacle vehicle in the episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Vehicle {
    /// Kind.
    pub kind: VehicleKind,
    /// Footprint (heading 0 along the road).
    pub body: Obb,
    /// Speed along the road, m/s.
    pub speed_mps: f64,
}

/// Where a pedestrian is in its crossing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PedPhase {
    /// Waiting at the kerb for the ego to come within the trigger distance.
    Waiting,
    /// Crossing.
    Walking,
    /// Reached the other side; no longer simulated.
    Gone,
}

/// A crossing pedestrian in the episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pedestrian {
    /// Position and footprint (0.5 × 0.5 m).
    pub body: Obb,
    /// Lateral walking velocity, m/s (sign: direction).
    pub vy_mps: f64,
    /// Starts walking when the ego is this close, m.
    pub trigger_distance_m: f64,
    /// Phase.
    pub phase: PedPhase,
}

impl Pedestrian {
    /// Draws `spec`'s pedestrian from `rng`: present with `probability`, a
    /// departure point within its area (its centre unless `randomise`) and
    /// a side, in that order and always all three, so the stream stays the
    /// same whatever is drawn; `None` when absent. It waits at the kerb.
    pub fn draw(spec: &PedestrianSpec, probability: f64, randomise: bool, rng: &mut Rng) -> Option<Self> {
        let present = rng.chance(probability);
        let x_m = if randomise { rng.range(spec.x_min_m, spec.x_max_m) } else { 0.5 * (spec.x_min_m + spec.x_max_m) };
        let from_left = match spec.side {
            Side::Left => true,
            Side::Right => false,
            Side::Random => rng.chance(0.5),
        };
        let y0 = if from_left { ROAD_HALF_WIDTH_M + PED_KERB_M } else { -(ROAD_HALF_WIDTH_M + PED_KERB_M) };
        present.then(|| Self {
            body: Obb { x_m, y_m: y0, heading_rad: 0.0, half_length_m: PED_HALF_M, half_width_m: PED_HALF_M },
            vy_mps: if from_left { -spec.speed_mps } else { spec.speed_mps },
            trigger_distance_m: spec.trigger_distance_m,
            phase: PedPhase::Waiting,
        })
    }
}

/// Pedestrian half size, m.
pub const PED_HALF_M: f64 = 0.25;
/// Kerb offset where pedestrians start and end, beyond the road edge, m.
pub const PED_KERB_M: f64 = 0.8;

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// Passed every vehicle and the finish line without a collision.
    Success,
    /// Hit an obstacle vehicle.
    CollisionVehicle,
    /// Hit a pedestrian.
    CollisionPedestrian,
    /// Touched a road edge (collision with the road boundary).
    OffRoad,
    /// Time limit (truncation).
    TimeLimit,
}

impl Outcome {
    /// A failure (Eq. 18's c_fail = −1).
    #[must_use]
    pub fn is_failure(self) -> bool {
        matches!(self, Self::CollisionVehicle | Self::CollisionPedestrian | Self::OffRoad)
    }
}

/// Per-step metrics.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StepInfo {
    /// Control step index within the episode (after this step).
    pub step: u32,
    /// Simulated time, s.
    pub time_s: f64,
    /// Yaw rate at the end of the step, rad/s.
    pub yaw_rate_rps: f64,
    /// Lateral acceleration, m/s².
    pub lat_acc_mps2: f64,
    /// Lateral position, m.
    pub lateral_m: f64,
    /// Longitudinal position, m.
    pub x_m: f64,
    /// Distance to the left road edge, m.
    pub d_left_m: f64,
    /// Distance to the right road edge, m.
    pub d_right_m: f64,
    /// Distance to the obstacle ahead in the ego's lane, m.
    pub d_front_m: Option<f64>,
    /// Reward terms.
    pub terms: RewardTerms,
    /// How the episode ended, if it did.
    pub outcome: Option<Outcome>,
}

/// Result of one step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Step {
    /// r_t.
    pub reward: f64,
    /// Success or failure: no bootstrapping past this step.
    pub terminated: bool,
    /// Time limit: the episode was cut, the state is not terminal.
    pub truncated: bool,
    /// Metrics.
    pub info: StepInfo,
}

/// Per-episode summary, accumulated by [`Env`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct EpisodeStats {
    /// Sum of rewards.
    pub reward: f64,
    /// Control steps.
    pub length: u32,
    /// The episode ended in success.
    pub success: bool,
    /// Mean |yaw rate|, rad/s.
    pub mean_abs_yaw_rate_rps: f64,
    /// Mean |lateral acceleration|, m/s².
    pub mean_abs_lat_acc_mps2: f64,
}

/// The full simulation state (cloneable: the fine-tuner replays from it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct World {
    /// Ego.
    pub ego: EgoState,
    /// Ego x at spawn, m.
    pub spawn_x_m: f64,
    /// Obstacle vehicles.
    pub vehicles: Vec<Vehicle>,
    /// Pedestrians in this episode.
    pub pedestrians: Vec<Pedestrian>,
    /// Time, s.
    pub time_s: f64,
    /// Control steps taken.
    pub step: u32,
    /// α applied at the last step (0.5 at reset).
    pub alpha: f64,
    /// Set once the episode ended.
    pub done: Option<Outcome>,
}

impl World {
    /// This world mirrored about the road's centre line (y ↦ −y): every
    /// lateral position, heading, lateral velocity and yaw quantity changes
    /// sign and the applied α becomes 1 − α. The road, the lanes, the reward
    /// and the kinematics are symmetric about y = 0, so stepping the mirror
    /// with 1 − α gives the mirror of stepping this world with α (tested).
    #[must_use]
    pub fn mirrored(&self) -> Self {
        let mirror = |b: Obb| Obb { y_m: -b.y_m, heading_rad: -b.heading_rad, ..b };
        let e = self.ego;
        Self {
            ego: EgoState {
                y_m: -e.y_m,
                heading_rad: -e.heading_rad,
                yaw_rate_rps: -e.yaw_rate_rps,
                lat_acc_mps2: -e.lat_acc_mps2,
                ..e
            },
            vehicles: self.vehicles.iter().map(|v| Vehicle { body: mirror(v.body), ..*v }).collect(),
            pedestrians: self
                .pedestrians
                .iter()
                .map(|p| Pedestrian { body: mirror(p.body), vy_mps: -p.vy_mps, ..*p })
                .collect(),
            alpha: 1.0 - self.alpha,
            ..self.clone()
        }
    }
}

/// One environment.
#[derive(Clone, Debug)]
pub struct Env {
    scenario: Scenario,
    config: SimConfig,
    substeps: u32,
    world: World,
    ngu: Option<ngu::Ngu>,
    sums: (f64, f64, f64, u32),
}

impl Env {
    /// An environment for `scenario`; call [`Env::reset`] before stepping.
    ///
    /// # Errors
    /// [`SimError::Rate`].
    pub fn new(scenario: Scenario, config: SimConfig) -> Result<Self, SimError> {
        let substeps = config.substeps()?;
        let ngu = (config.reward.shaping == Shaping::Ngu).then(|| ngu::Ngu::new(NGU_SEED));
        let mut env = Self {
            world: World {
                ego: EgoState {
                    x_m: 0.0,
                    y_m: 0.0,
                    heading_rad: 0.0,
                    speed_mps: 0.0,
                    yaw_rate_rps: 0.0,
                    lat_acc_mps2: 0.0,
                },
                spawn_x_m: 0.0,
                vehicles: Vec::new(),
                pedestrians: Vec::new(),
                time_s: 0.0,
                step: 0,
                alpha: 0.5,
                done: None,
            },
            scenario,
            config,
            substeps,
            ngu,
            sums: (0.0, 0.0, 0.0, 0),
        };
        env.reset(0);
        Ok(env)
    }

    /// The scenario.
    #[must_use]
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The state.
    #[must_use]
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Replaces the state (for deterministic replay from a saved state).
    pub fn set_world(&mut self, world: World) {
        self.world = world;
    }

    /// Control period, s.
    #[must_use]
    pub fn dt_s(&self) -> f64 {
        f64::from(self.substeps) * self.config.physics_dt_s
    }

    /// Physics substeps per control step.
    #[must_use]
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// Maximum control steps before truncation.
    #[must_use]
    pub fn max_steps(&self) -> u32 {
        (self.scenario.episode.time_limit_s / self.dt_s()).ceil() as u32
    }

    /// Starts an episode; the spawn (jitter, pedestrians) is drawn from `seed`.
    pub fn reset(&mut self, seed: u64) {
        let s = &self.scenario;
        let mut rng = Rng::seed_from_u64(seed);
        let jit = self.config.randomise_spawn;
        let mut u = |a: f64| if jit && a > 0.0 { rng.range(-a, a) } else { 0.0 };
        let ego = EgoState {
            x_m: 0.0,
            y_m: s.ego.lane.centre_y_m() + u(s.ego.lateral_jitter_m),
            heading_rad: u(s.ego.heading_jitter_deg).to_radians(),
            speed_mps: s.ego.speed_mps,
            yaw_rate_rps: 0.0,
            lat_acc_mps2: 0.0,
        };
        let vehicles = s
            .vehicles
            .iter()
            .map(|v| {
                let (len, wid) = v.kind.size_m();
                Vehicle {
                    kind: v.kind,
                    body: Obb {
                        x_m: v.x_m + u(v.x_jitter_m),
                        y_m: v.lane.centre_y_m(),
                        heading_rad: 0.0,
                        half_length_m: len / 2.0,
                        half_width_m: wid / 2.0,
                    },
                    speed_mps: v.speed_mps,
                }
            })
            .collect();
        let mut pedestrians = Vec::new();
        for p in &s.pedestrians {
            pedestrians.extend(Pedestrian::draw(p, p.probability, jit, &mut rng));
        }
        self.world = World { ego, spawn_x_m: 0.0, vehicles, pedestrians, time_s: 0.0, step: 0, alpha: 0.5, done: None };
        self.sums = (0.0, 0.0, 0.0, 0);
        if let Some(n) = &mut self.ngu {
            n.start_episode();
        }
    }

    /// The ego's footprint.
    #[must_use]
    pub fn ego_body(&self) -> Obb {
        let e = &self.world.ego;
        let p = &self.config.vehicle;
        Obb {
            x_m: e.x_m,
            y_m: e.y_m,
            heading_rad: e.heading_rad,
            half_length_m: p.length_m / 2.0,
            half_width_m: p.width_m / 2.0,
        }
    }

    /// Applies α (held for one control period) and advances the world.
    ///
    /// # Errors
    /// [`SimError::Action`] for α outside [0, 1] or not finite; the world is
    /// unchanged then.
    pub fn step(&mut self, alpha: f64) -> Result<Step, SimError> {
        if !(alpha.is_finite() && (0.0..=1.0).contains(&alpha)) {
            return Err(SimError::Action(alpha));
        }
        let handwheel_deg = (0.5 - alpha) * 2.0 * f64::from(firmware_core::units::HANDWHEEL_RANGE_DEG);
        let dt = self.config.physics_dt_s;
        let progress_before = self.world.ego.x_m - self.world.spawn_x_m;
        let mut outcome = None;
        let omega = self.world.ego.yaw_rate_for(&self.config.vehicle, handwheel_deg);
        let mut ego = self.world.ego;
        let (hl, hw) = (self.config.vehicle.length_m / 2.0, self.config.vehicle.width_m / 2.0);
        ego.advance_arc(omega, dt, self.substeps, |e, s, c| {
            let w = &mut self.world;
            w.ego = *e;
            for v in &mut w.vehicles {
                v.body.x_m += v.speed_mps * dt;
            }
            for p in &mut w.pedestrians {
                match p.phase {
                    PedPhase::Waiting if p.body.x_m - e.x_m <= p.trigger_distance_m => p.phase = PedPhase::Walking,
                    PedPhase::Walking => {
                        p.body.y_m += p.vy_mps * dt;
                        if p.body.y_m.abs() > ROAD_HALF_WIDTH_M + PED_KERB_M + 1e-9 {
                            p.phase = PedPhase::Gone;
                        }
                    }
                    _ => {}
                }
            }
            w.time_s += dt;
            // Lateral half-extent of the rotated body: |sin ψ|·l/2 + |cos ψ|·w/2.
            let half_y = s.abs() * hl + c.abs() * hw;
            outcome = check_outcome(
                w,
                &self.scenario,
                Obb { x_m: e.x_m, y_m: e.y_m, heading_rad: e.heading_rad, half_length_m: hl, half_width_m: hw },
                half_y,
            );
            outcome.is_none()
        });
        self.world.step += 1;
        let prev_alpha = self.world.alpha;
        self.world.alpha = alpha;
        if outcome.is_none() && self.world.step >= self.max_steps() {
            outcome = Some(Outcome::TimeLimit);
        }
        self.world.done = outcome;

        let body = self.ego_body();
        let (ylo, yhi) = body.y_extent();
        let d_left_m = (ROAD_HALF_WIDTH_M - yhi).max(0.0);
        let d_right_m = (ylo + ROAD_HALF_WIDTH_M).max(0.0);
        let d_front_m = self.front_distance();
        let failed = outcome.is_some_and(Outcome::is_failure);
        let succeeded = outcome == Some(Outcome::Success);
        let rc = self.config.reward;
        let mut terms = reward::terms(
            &rc,
            &RewardInputs {
                d_left_m,
                d_right_m,
                d_front_m,
                lane_offset_m: self.world.ego.y_m - Lane::nearest(self.world.ego.y_m).centre_y_m(),
                alpha,
                prev_alpha,
                dt_s: self.dt_s(),
                failed,
                succeeded,
            },
        );
        terms.shaping = match rc.shaping {
            Shaping::None => 0.0,
            Shaping::Potential => {
                let progress_after = self.world.ego.x_m - self.world.spawn_x_m;
                rc.shaping_gamma * rc.potential_per_m * progress_after - rc.potential_per_m * progress_before
            }
            Shaping::Ngu => {
                let mut v = [0.0_f32; OBS_DIM];
                self.observe_vector(&mut v);
                self.ngu.as_mut().map_or(0.0, |n| rc.ngu_beta * n.bonus(&v))
            }
        };
        let reward = terms.total(&rc);
        let e = self.world.ego;
        self.sums.0 += reward;
        self.sums.1 += e.yaw_rate_rps.abs();
        self.sums.2 += e.lat_acc_mps2.abs();
        self.sums.3 += 1;
        Ok(Step {
            reward,
            terminated: outcome.is_some_and(|o| o != Outcome::TimeLimit),
            truncated: outcome == Some(Outcome::TimeLimit),
            info: StepInfo {
                step: self.world.step,
                time_s: self.world.time_s,
                yaw_rate_rps: e.yaw_rate_rps,
                lat_acc_mps2: e.lat_acc_mps2,
                lateral_m: e.y_m,
                x_m: e.x_m,
                d_left_m,
                d_right_m,
                d_front_m,
                terms,
                outcome,
            },
        })
    }

    /// Summary of the episode so far.
    #[must_use]
    pub fn episode_stats(&self) -> EpisodeStats {
        let n = f64::from(self.sums.3.max(1));
        EpisodeStats {
            reward: self.sums.0,
            length: self.sums.3,
            success: self.world.done == Some(Outcome::Success),
            mean_abs_yaw_rate_rps: self.sums.1 / n,
            mean_abs_lat_acc_mps2: self.sums.2 / n,
        }
    }

    /// Bumper-to-bumper distance to the nearest vehicle or walking
    /// pedestrian ahead whose footprint overlaps the ego's lanes (the lane of
    /// its centre and every lane its footprint overlaps), m.
    #[must_use]
    pub fn front_distance(&self) -> Option<f64> {
        let e = &self.world.ego;
        // The ego's lanes: every lane its footprint overlaps (both while it
        // changes lanes, so that driving astride the centre line does not
        // hide the car ahead in either).
        // The lanes of the footprint's two sides span them (the centre's lane
        // lies between).
        let (ylo, yhi) = self.ego_body().y_extent();
        let lane_lo = Lane::nearest(ylo).centre_y_m() - LANE_WIDTH_M / 2.0;
        let lane_hi = Lane::nearest(yhi).centre_y_m() + LANE_WIDTH_M / 2.0;
        let front = e.x_m + self.config.vehicle.length_m / 2.0;
        let candidates = self
            .world
            .vehicles
            .iter()
            .map(|v| v.body)
            .chain(self.world.pedestrians.iter().filter(|p| p.phase == PedPhase::Walking).map(|p| p.body));
        candidates
            .filter(|b| b.y_m + b.half_width_m > lane_lo && b.y_m - b.half_width_m < lane_hi)
            .map(|b| b.x_m - b.half_length_m - front)
            .filter(|d| *d > -self.config.vehicle.length_m)
            .map(|d| d.max(0.0))
            .reduce(f64::min)
    }
}

/// Success or failure after a physics step; `half_y` is the ego's lateral
/// half-extent.
fn check_outcome(w: &World, scenario: &Scenario, body: Obb, half_y: f64) -> Option<Outcome> {
    if body.y_m - half_y < -ROAD_HALF_WIDTH_M || body.y_m + half_y > ROAD_HALF_WIDTH_M {
        return Some(Outcome::OffRoad);
    }
    if w.vehicles.iter().any(|v| v.body.intersects(&body)) {
        return Some(Outcome::CollisionVehicle);
    }
    if w.pedestrians.iter().any(|p| p.phase != PedPhase::Gone && p.body.intersects(&body)) {
        return Some(Outcome::CollisionPedestrian);
    }
    let rear = body.x_m - body.half_length_m;
    if rear > scenario.episode.finish_x_m && w.vehicles.iter().all(|v| rear > v.body.x_m + v.body.half_length_m) {
        return Some(Outcome::Success);
    }
    None
}

/// Spawn seed of episode `k`.
#[must_use]
pub fn episode_seed(seed: u64, k: u64) -> u64 {
    Rng::substream(seed, 0x4550_0000 ^ k).next_u64()
}

#[cfg(test)]
mod tests;
