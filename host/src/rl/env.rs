//! What the trainer steps: the driving chain (simulator + human + detector +
//! switch) and a port of gymnasium's `Pendulum-v1` for validating TD3
//! against a published result.

use crate::guided::GuidedEnv;
use crate::human::{HumanInput, HumanView, NoHuman, SimulatedParticipant};
use crate::rng::Rng;
use crate::sim::scenario::{Lane, Scenario, VehicleKind};
use crate::sim::{oracle, Env, Outcome, Pedestrian, SimError, World, IMAGE_COLS, IMAGE_LEN, IMAGE_ROWS, OBS_DIM};
use firmware_core::{DetectorConfig, SwitchConfig};
use serde::{Deserialize, Serialize};

/// One trainer-visible step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RlStep {
    /// The action applied (Eq. 2a): the human's α when `human`, α ∈ [0, 1].
    pub applied: f32,
    /// I(s_t).
    pub human: bool,
    /// The human's own α at this step, if one was read (DAgger's label).
    pub human_alpha: Option<f32>,
    /// r_t.
    pub reward: f32,
    /// Terminal (no bootstrap).
    pub terminated: bool,
    /// Cut by the time limit (bootstrap).
    pub truncated: bool,
}

/// What an episode measured (the paper's metrics).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Sum of rewards.
    pub reward: f64,
    /// Steps.
    pub length: u32,
    /// Success (driving) / never for the pendulum.
    pub success: bool,
    /// Mean |yaw rate|, rad/s.
    pub mean_abs_yaw_rate_rps: f64,
    /// Mean |lateral acceleration|, m/s².
    pub mean_abs_lat_acc_mps2: f64,
    /// Steps with I = 1.
    pub human_steps: u32,
    /// Separate takeovers.
    pub takeovers: u32,
    /// How the episode ended.
    pub outcome: Option<Outcome>,
}

/// An environment the trainer can run.
pub trait RlEnv {
    /// Observation shape.
    fn obs_shape(&self) -> ObsShape;
    /// Starts episode `episode` from spawn seed `seed`.
    ///
    /// # Errors
    /// Environment failures.
    fn reset(&mut self, episode: u64, seed: u64) -> anyhow::Result<()>;
    /// The current observation, normalised as the networks see it.
    fn observe(&mut self, out: &mut Vec<f32>);
    /// One control step with the agent's α.
    ///
    /// # Errors
    /// Environment failures.
    fn step(&mut self, agent_alpha: f32) -> anyhow::Result<RlStep>;
    /// Step with a different mixing of agent and human: the applied action
    /// is `beta`·agent + (1 − `beta`)·human while the human intervenes
    /// (DAgger, Eq. S2). The default ignores `beta`.
    ///
    /// # Errors
    /// Environment failures.
    fn step_mixed(&mut self, agent_alpha: f32, beta: f32) -> anyhow::Result<RlStep> {
        let _ = beta;
        self.step(agent_alpha)
    }
    /// The episode so far.
    fn metrics(&self) -> EpisodeMetrics;
}

/// Per-feature affine normalisation x′ = (x − offset)·scale.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    /// Offsets.
    pub offset: Vec<f32>,
    /// Scales.
    pub scale: Vec<f32>,
}

impl Normaliser {
    /// Min-max to [−1, 1] over `data` (the quantiser's choice: every feature
    /// gets the full int8 range); constant features keep scale 1.
    #[must_use]
    pub fn fit(data: &[Vec<f32>], n: usize) -> Self {
        let (lo, hi) = Self::ranges(data, n);
        Self::from_ranges(&lo, &hi)
    }

    /// [`Normaliser::fit`] for the compact vector: the two lanes share one
    /// range per feature, and so do the pedestrian slots (a gap is a gap
    /// whichever lane it is in), so a value that the calibration set showed
    /// only in one lane is not clipped when it turns up in the other (what
    /// int8 inputs would do).
    #[must_use]
    pub fn fit_compact(data: &[Vec<f32>]) -> Self {
        use crate::sim::observe::{OBS_LANES, OBS_LANE_START, OBS_LANE_WIDTH, OBS_PEDS, OBS_PED_START, OBS_PED_WIDTH};
        let (mut lo, mut hi) = Self::ranges(data, OBS_DIM);
        let groups = [(OBS_LANE_START, OBS_LANE_WIDTH, OBS_LANES), (OBS_PED_START, OBS_PED_WIDTH, OBS_PEDS)];
        for (start, width, count) in groups {
            for j in 0..width {
                let idx = (0..count).map(|k| start + k * width + j);
                let l = idx.clone().map(|i| lo[i]).fold(f32::INFINITY, f32::min);
                let h = idx.clone().map(|i| hi[i]).fold(f32::NEG_INFINITY, f32::max);
                for i in idx {
                    lo[i] = l;
                    hi[i] = h;
                }
            }
        }
        Self::from_ranges(&lo, &hi)
    }

    fn ranges(data: &[Vec<f32>], n: usize) -> (Vec<f32>, Vec<f32>) {
        let mut lo = vec![f32::INFINITY; n];
        let mut hi = vec![f32::NEG_INFINITY; n];
        for x in data {
            for (i, &v) in x.iter().enumerate().take(n) {
                lo[i] = lo[i].min(v);
                hi[i] = hi[i].max(v);
            }
        }
        (lo, hi)
    }

    fn from_ranges(lo: &[f32], hi: &[f32]) -> Self {
        Self {
            offset: lo.iter().zip(hi).map(|(l, h)| if l.is_finite() { 0.5 * (l + h) } else { 0.0 }).collect(),
            scale: lo.iter().zip(hi).map(|(l, h)| if h - l > 1e-6 { 2.0 / (h - l) } else { 1.0 }).collect(),
        }
    }

    /// Undoes [`Normaliser::apply`] in place (empty: identity).
    pub fn unapply(&self, x: &mut [f32]) {
        for ((v, o), s) in x.iter_mut().zip(&self.offset).zip(&self.scale) {
            *v = *v / s + o;
        }
    }

    /// Applies in place (empty: identity).
    pub fn apply(&self, x: &mut [f32]) {
        for ((v, o), s) in x.iter_mut().zip(&self.offset).zip(&self.scale) {
            *v = (*v - o) * s;
        }
    }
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

/// Which observation the driving networks see.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Observation {
    /// The compact 27-feature vector (MLP networks, the ECU's policy).
    Compact,
    /// The paper's 45×80 semantic image (CNN actor).
    Image,
}

/// The observation of `env` as the networks see it, into `out`.
pub fn observe_env(env: &Env, observation: Observation, norm: &Normaliser, out: &mut Vec<f32>) {
    out.clear();
    match observation {
        Observation::Compact => {
            let mut v = [0.0; OBS_DIM];
            env.observe_vector(&mut v);
            out.extend_from_slice(&v);
        }
        Observation::Image => {
            let mut img = Box::new([0.0; IMAGE_LEN]);
            env.render_image(&mut img);
            out.extend_from_slice(&img[..]);
        }
    }
    norm.apply(out);
}

/// Spawn augmentation of a training scenario: the paper trains on scenario 0
/// alone, whose vehicles are parked and whose ego always drives at 5 m/s, so
/// a policy on the compact vector (which carries the ego's speed and the
/// obstacles' relative speeds) never sees the speeds of scenarios 1–5.
/// All zero: the scenario as written (the paper's protocol).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SpawnAugment {
    /// Probability of removing each obstacle vehicle.
    pub obstacle_dropout: f64,
    /// The ego's speed is drawn uniformly within ± this of the scenario's, m/s,
    /// and raised to the slowest that can still finish (at least
    /// [`MIN_AUGMENTED_SPEED_MPS`]).
    pub ego_speed_jitter_mps: f64,
    /// Each vehicle's speed gets a uniform draw in [0, this) added, m/s, kept
    /// at least [`MIN_OVERTAKE_SPEED_MPS`] below the ego's.
    pub traffic_speed_mps: f64,
    /// Probability of moving each vehicle to the other lane.
    pub lane_flip: f64,
    /// Probability of turning each vehicle into a motorcycle or a bus (one
    /// of the two, evenly), keeping its centre.
    pub kind_swap: f64,
    /// Each pedestrian's walking speed uniform within ± this of the
    /// scenario's (at least [`MIN_PED_SPEED_MPS`]), m/s.
    pub ped_speed_jitter_mps: f64,
    /// Each pedestrian's trigger distance uniform within ± this of the
    /// scenario's (at least [`MIN_PED_TRIGGER_M`]), m.
    pub ped_trigger_jitter_m: f64,
    /// Each of the scenario's pedestrians appears with at least this
    /// probability (its own `probability` when higher), at a fresh draw of
    /// its departure point and side; 0: as the reset drew them.
    pub ped_presence: f64,
    /// Each vehicle's position along the road moves by a uniform draw
    /// within ± this, m, unless that would bring it within
    /// [`MIN_SPAWN_GAP_M`] of the ego's start or of another vehicle in its
    /// lane (then it stays where the scenario put it).
    pub position_jitter_m: f64,
    /// Keep only spawns the lane-choice oracle ([`crate::sim::oracle`])
    /// solves: up to [`AUGMENT_DRAWS`] draws, then the scenario as written.
    pub solvable_only: bool,
}

/// The closest a jittered vehicle's centre comes to the ego's centre at the
/// start, or to another vehicle's centre in the same lane, m: two car
/// lengths and a gap, so that the first decision is not forced at once.
pub const MIN_SPAWN_GAP_M: f64 = 15.0;
/// Lowest ego speed an augmented spawn draws, m/s.
pub const MIN_AUGMENTED_SPEED_MPS: f64 = 3.0;
/// An augmented vehicle stays this much slower than the ego, m/s.
pub const MIN_OVERTAKE_SPEED_MPS: f64 = 2.0;
/// Share of the scenario's time limit within which an augmented spawn must
/// still let the ego reach the finish and pass every vehicle at its
/// constant speed (the rest is left for lane changes and slack).
pub const AUGMENT_TIME_SHARE: f64 = 0.75;
/// Slowest pedestrian an augmented spawn draws, m/s.
pub const MIN_PED_SPEED_MPS: f64 = 0.5;
/// Shortest pedestrian trigger distance an augmented spawn draws, m.
pub const MIN_PED_TRIGGER_M: f64 = 10.0;
/// Draws of an augmented spawn [`SpawnAugment::apply_env`] tries before it
/// falls back to the scenario as written (which the oracle test proves
/// solvable for every spawn). Measured on scenario 0 with the augmentation
/// of the defaults before pedestrian jitter (traffic + 4 m/s; seed 1, 300
/// spawns): the oracle solved 71 % of single draws, so 8 draws leave the
/// fallback about 10⁻⁴ of the episodes.
pub const AUGMENT_DRAWS: u32 = 8;
/// Oracle node budget per draw ([`crate::sim::oracle::solve`]); a draw whose
/// search runs out of budget counts as unsolvable.
pub const AUGMENT_ORACLE_BUDGET: u32 = 5_000;
/// Length the ego must gain on a vehicle to pass it, beyond the start
/// distance of their centres: both bodies and a margin, m.
const PASS_MARGIN_M: f64 = 12.0;

impl SpawnAugment {
    /// Whether it changes anything.
    #[must_use]
    pub fn is_active(&self) -> bool {
        self.kind_swap > 0.0
            || self.ped_presence > 0.0
            || self.ped_speed_jitter_mps > 0.0
            || self.ped_trigger_jitter_m > 0.0
            || self.obstacle_dropout > 0.0
            || self.ego_speed_jitter_mps > 0.0
            || self.traffic_speed_mps > 0.0
            || self.lane_flip > 0.0
            || self.position_jitter_m > 0.0
    }

    /// Augments the episode `env` was just reset to (seed `seed`): draws
    /// [`Self::apply`] until the oracle solves the spawn if
    /// [`Self::solvable_only`] (an episode no steering can pass teaches the
    /// critic that crashing is unavoidable; with the augmentation of the
    /// defaults before pedestrian jitter, 29 % of the training spawns had no
    /// plan). Returns the draws used
    /// (0: the scenario as written was kept).
    ///
    /// # Errors
    /// A simulator error while the oracle steps its clones.
    pub fn apply_env(&self, env: &mut Env, seed: u64) -> Result<u32, SimError> {
        if !self.is_active() {
            return Ok(0);
        }
        let written = env.world().clone();
        let draws = if self.solvable_only { AUGMENT_DRAWS } else { 1 };
        for d in 0..draws {
            let mut w = written.clone();
            self.apply(&mut w, env.scenario(), seed ^ u64::from(d).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            env.set_world(w);
            if !self.solvable_only || oracle::solve(env, AUGMENT_ORACLE_BUDGET)?.is_solved() {
                return Ok(d + 1);
            }
        }
        env.set_world(written);
        Ok(0)
    }

    /// Applies the augmentation to the world of a freshly reset episode of
    /// `scenario` (deterministic in `seed`). The draws keep the episode
    /// passable: the ego stays fast enough to reach the finish, and each
    /// vehicle slow enough to be passed, within [`AUGMENT_TIME_SHARE`] of
    /// the time limit (an episode that cannot succeed teaches nothing about
    /// succeeding, and a time limit is a truncation, not a failure).
    pub fn apply(&self, w: &mut World, scenario: &Scenario, seed: u64) {
        if !self.is_active() {
            return;
        }
        let t_s = AUGMENT_TIME_SHARE * scenario.episode.time_limit_s;
        let mut rng = Rng::substream(seed, 0x4452_4f50);
        let p = self.obstacle_dropout.clamp(0.0, 1.0);
        if p > 0.0 {
            w.vehicles.retain(|_| !rng.chance(p));
        }
        if self.position_jitter_m > 0.0 {
            // A substream of its own, drawn before the speeds below (whose
            // passability cap depends on where each vehicle starts).
            let mut xrng = Rng::substream(seed, 0x504f_5358);
            let j = self.position_jitter_m;
            for i in 0..w.vehicles.len() {
                let x = w.vehicles[i].body.x_m + xrng.range(-j, j);
                let y = w.vehicles[i].body.y_m;
                let clear = (x - w.ego.x_m) >= MIN_SPAWN_GAP_M
                    && w.vehicles.iter().enumerate().all(|(k, o)| {
                        k == i
                            || Lane::nearest(o.body.y_m) != Lane::nearest(y)
                            || (o.body.x_m - x).abs() >= MIN_SPAWN_GAP_M
                    });
                if clear {
                    w.vehicles[i].body.x_m = x;
                }
            }
        }
        if self.ego_speed_jitter_mps > 0.0 {
            let j = self.ego_speed_jitter_mps;
            let to_finish_m = scenario.episode.finish_x_m - w.ego.x_m + PASS_MARGIN_M;
            let slowest = (to_finish_m / t_s).max(MIN_AUGMENTED_SPEED_MPS);
            w.ego.speed_mps = (w.ego.speed_mps + rng.range(-j, j)).max(slowest);
        }
        if self.kind_swap > 0.0 {
            // A substream of its own (the draws above and below unchanged).
            let mut krng = Rng::substream(seed, 0x4b49_4e44);
            for v in &mut w.vehicles {
                if krng.chance(self.kind_swap.clamp(0.0, 1.0)) {
                    v.kind = if krng.chance(0.5) { VehicleKind::Motorcycle } else { VehicleKind::Bus };
                    let (length_m, width_m) = v.kind.size_m();
                    v.body.half_length_m = length_m / 2.0;
                    v.body.half_width_m = width_m / 2.0;
                }
            }
        }
        if self.traffic_speed_mps > 0.0 {
            let v_ego = w.ego.speed_mps;
            let car_m = VehicleKind::Car.size_m().0;
            for v in &mut w.vehicles {
                // Passing it must take at most t_s: v ≤ v_ego − gain / t_s
                // (a bus is longer to pass than the car the margin assumes).
                let longer_m = (2.0 * v.body.half_length_m - car_m).max(0.0);
                let gain_m = (v.body.x_m - w.ego.x_m).max(0.0) + PASS_MARGIN_M + longer_m;
                let cap = (v_ego - MIN_OVERTAKE_SPEED_MPS).min(v_ego - gain_m / t_s).max(0.0);
                let drawn = v.speed_mps + rng.range(0.0, self.traffic_speed_mps);
                v.speed_mps = drawn.min(cap);
            }
        }
        if self.ped_presence > 0.0 {
            // A substream of its own, drawn before the jitter below so that
            // a redrawn pedestrian is jittered like any other.
            let mut arng = Rng::substream(seed, 0x5052_4553);
            let floor = self.ped_presence.clamp(0.0, 1.0);
            w.pedestrians.clear();
            for spec in &scenario.pedestrians {
                w.pedestrians.extend(Pedestrian::draw(spec, spec.probability.max(floor), true, &mut arng));
            }
        }
        if self.ped_speed_jitter_mps > 0.0 || self.ped_trigger_jitter_m > 0.0 {
            // A substream of its own: runs without pedestrian jitter draw the
            // same vehicles as before it existed.
            let mut prng = Rng::substream(seed, 0x5045_4453);
            let (j, t) = (self.ped_speed_jitter_mps, self.ped_trigger_jitter_m);
            for p in &mut w.pedestrians {
                let speed = (p.vy_mps.abs() + prng.range(-j, j)).max(MIN_PED_SPEED_MPS);
                p.vy_mps = speed.copysign(p.vy_mps);
                p.trigger_distance_m = (p.trigger_distance_m + prng.range(-t, t)).max(MIN_PED_TRIGGER_M);
            }
        }
        if self.lane_flip > 0.0 {
            for v in &mut w.vehicles {
                if rng.chance(self.lane_flip.clamp(0.0, 1.0)) {
                    v.body.y_m = -v.body.y_m;
                }
            }
        }
    }
}

/// The driving chain as an [`RlEnv`].
#[derive(Clone, Debug)]
pub struct DrivingEnv {
    guided: GuidedEnv<Human>,
    observation: Observation,
    norm: Normaliser,
    human_steps: u32,
    takeovers: u32,
    last_human: bool,
    augment: SpawnAugment,
}

impl DrivingEnv {
    /// Augments every spawn ([`SpawnAugment`]).
    #[must_use]
    pub fn with_augment(mut self, augment: SpawnAugment) -> Self {
        self.augment = augment;
        self
    }

    /// The chain with the paper's detector and switch.
    ///
    /// # Errors
    /// Invalid detector or switch settings.
    pub fn new(env: Env, human: Human, observation: Observation, norm: Normaliser) -> anyhow::Result<Self> {
        Ok(Self {
            guided: GuidedEnv::new(env, human, DetectorConfig::PAPER, SwitchConfig::PAPER)?,
            observation,
            norm,
            human_steps: 0,
            takeovers: 0,
            last_human: false,
            augment: SpawnAugment::default(),
        })
    }

    /// The guided chain.
    #[must_use]
    pub fn guided(&self) -> &GuidedEnv<Human> {
        &self.guided
    }

    /// The raw observation of the current state, unnormalised.
    pub fn raw_observation(&mut self, out: &mut Vec<f32>) {
        observe_env(self.guided.env(), self.observation, &Normaliser::default(), out);
    }

    fn finish(&mut self, applied: f64, human: bool, human_alpha: Option<f32>, s: crate::sim::Step) -> RlStep {
        if human {
            self.human_steps += 1;
            if !self.last_human {
                self.takeovers += 1;
            }
        }
        self.last_human = human;
        RlStep {
            applied: applied as f32,
            human,
            human_alpha,
            reward: s.reward as f32,
            terminated: s.terminated,
            truncated: s.truncated,
        }
    }
}

impl RlEnv for DrivingEnv {
    fn obs_shape(&self) -> ObsShape {
        match self.observation {
            Observation::Compact => ObsShape::Vector(OBS_DIM),
            Observation::Image => ObsShape::Image { rows: IMAGE_ROWS, cols: IMAGE_COLS },
        }
    }

    fn reset(&mut self, episode: u64, seed: u64) -> anyhow::Result<()> {
        self.human_steps = 0;
        self.takeovers = 0;
        self.last_human = false;
        self.guided.reset(episode, seed)?;
        if self.augment.is_active() {
            let mut env = self.guided.env().clone();
            self.augment.apply_env(&mut env, seed)?;
            self.guided.set_world(env.world().clone());
        }
        Ok(())
    }

    fn observe(&mut self, out: &mut Vec<f32>) {
        observe_env(self.guided.env(), self.observation, &self.norm, out);
    }

    fn step(&mut self, agent_alpha: f32) -> anyhow::Result<RlStep> {
        let g = self.guided.step(f64::from(agent_alpha.clamp(0.0, 1.0)))?;
        Ok(self.finish(g.applied_alpha, g.intervention, g.output.human_alpha, g.step))
    }

    fn step_mixed(&mut self, agent_alpha: f32, beta: f32) -> anyhow::Result<RlStep> {
        let a = f64::from(agent_alpha.clamp(0.0, 1.0));
        let beta = f64::from(beta.clamp(0.0, 1.0));
        let g = self.guided.step_with(a, |out| {
            if out.intervention {
                out.human_alpha.map_or(f64::from(out.alpha), |h| beta * a + (1.0 - beta) * f64::from(h))
            } else {
                a
            }
        })?;
        Ok(self.finish(g.applied_alpha, g.intervention, g.output.human_alpha, g.step))
    }

    fn metrics(&self) -> EpisodeMetrics {
        let e = self.guided.env().episode_stats();
        EpisodeMetrics {
            reward: e.reward,
            length: e.length,
            success: e.success,
            mean_abs_yaw_rate_rps: e.mean_abs_yaw_rate_rps,
            mean_abs_lat_acc_mps2: e.mean_abs_lat_acc_mps2,
            human_steps: self.human_steps,
            takeovers: self.takeovers,
            outcome: self.guided.env().world().done,
        }
    }
}

/// gymnasium `Pendulum-v1`: g = 10, m = l = 1, dt = 0.05 s, |u| ≤ 2,
/// |θ̇| ≤ 8, reward −(θ² + 0.1 θ̇² + 0.001 u²) with θ normalised to [−π, π),
/// spawn θ, θ̇ uniform in [−π, π] × [−1, 1], 200-step episodes (truncation
/// only). The action α ∈ [0, 1] maps to u = 4α − 2 N·m.
#[derive(Clone, Debug)]
pub struct Pendulum {
    theta: f64,
    theta_dot: f64,
    steps: u32,
    reward: f64,
}

/// Pendulum episode length (gymnasium's TimeLimit).
pub const PENDULUM_STEPS: u32 = 200;

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Pendulum {
    /// Upright at rest; call `reset`.
    #[must_use]
    pub fn new() -> Self {
        Self { theta: 0.0, theta_dot: 0.0, steps: 0, reward: 0.0 }
    }

    /// Torque of an action α, N·m.
    #[must_use]
    pub fn torque(alpha: f32) -> f64 {
        (4.0 * f64::from(alpha) - 2.0).clamp(-2.0, 2.0)
    }
}

fn angle_normalize(x: f64) -> f64 {
    (x + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

impl RlEnv for Pendulum {
    fn obs_shape(&self) -> ObsShape {
        ObsShape::Vector(3)
    }

    fn reset(&mut self, _episode: u64, seed: u64) -> anyhow::Result<()> {
        let mut rng = Rng::seed_from_u64(seed);
        self.theta = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
        self.theta_dot = rng.range(-1.0, 1.0);
        self.steps = 0;
        self.reward = 0.0;
        Ok(())
    }

    fn observe(&mut self, out: &mut Vec<f32>) {
        out.clear();
        out.extend_from_slice(&[self.theta.cos() as f32, self.theta.sin() as f32, self.theta_dot as f32]);
    }

    fn step(&mut self, agent_alpha: f32) -> anyhow::Result<RlStep> {
        let (g, m, l, dt) = (10.0, 1.0, 1.0, 0.05);
        let u = Self::torque(agent_alpha);
        let th = self.theta;
        let cost = angle_normalize(th).powi(2) + 0.1 * self.theta_dot.powi(2) + 0.001 * u * u;
        let new_dot = (self.theta_dot + (3.0 * g / (2.0 * l) * th.sin() + 3.0 / (m * l * l) * u) * dt).clamp(-8.0, 8.0);
        self.theta = th + new_dot * dt;
        self.theta_dot = new_dot;
        self.steps += 1;
        self.reward -= cost;
        Ok(RlStep {
            applied: agent_alpha,
            human: false,
            human_alpha: None,
            reward: -cost as f32,
            terminated: false,
            truncated: self.steps >= PENDULUM_STEPS,
        })
    }

    fn metrics(&self) -> EpisodeMetrics {
        EpisodeMetrics { reward: self.reward, length: self.steps, ..EpisodeMetrics::default() }
    }
}

/// Observation shapes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ObsShape {
    /// A feature vector of this length (compact MLP networks).
    Vector(usize),
    /// A 1×H×W image (the paper's CNN actor, FC critics on the flattened image).
    Image {
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
    },
}

impl ObsShape {
    /// Elements per observation.
    #[must_use]
    pub fn len(self) -> usize {
        match self {
            Self::Vector(n) => n,
            Self::Image { rows, cols } => rows * cols,
        }
    }

    /// Never empty.
    #[must_use]
    pub fn is_empty(self) -> bool {
        self.len() == 0
    }

    #[cfg(feature = "train")]
    pub(crate) fn chw(self) -> [usize; 3] {
        match self {
            Self::Vector(n) => [n, 1, 1],
            Self::Image { rows, cols } => [1, rows, cols],
        }
    }
}

/// Spawn seed of episode `k`.
#[must_use]
pub fn episode_seed(seed: u64, k: u64) -> u64 {
    Rng::substream(seed, 0x4550_0000 ^ k).next_u64()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spawn_augment_draws_speeds_within_bounds_deterministically() {
        let sc = crate::sim::scenario::Scenario::built_in(0).unwrap();
        let mut env = Env::new(sc.clone(), crate::sim::SimConfig::default()).unwrap();
        let aug = SpawnAugment { ego_speed_jitter_mps: 5.0, traffic_speed_mps: 8.0, ..SpawnAugment::default() };
        let mut speeds = Vec::new();
        for seed in 0..50 {
            env.reset(seed);
            let mut w = env.world().clone();
            aug.apply(&mut w, &sc, seed);
            // Fast enough to finish within 75 % of the 40 s limit:
            // (130 m + 12 m) / 30 s = 4.73 m/s.
            assert!((4.73..=10.0).contains(&w.ego.speed_mps), "{}", w.ego.speed_mps);
            for v in &w.vehicles {
                assert!(v.speed_mps >= 0.0 && v.speed_mps <= w.ego.speed_mps - MIN_OVERTAKE_SPEED_MPS + 1e-12);
                let pass_s = (v.body.x_m - w.ego.x_m + 12.0) / (w.ego.speed_mps - v.speed_mps);
                assert!(pass_s <= 30.0 + 1e-9, "passing the vehicle at {} m takes {pass_s} s", v.body.x_m);
            }
            env.reset(seed);
            let mut again = env.world().clone();
            aug.apply(&mut again, &sc, seed);
            assert_eq!(again, w, "same seed, same spawn");
            speeds.push(w.ego.speed_mps);
        }
        let (lo, hi) = speeds.iter().fold((f64::MAX, f64::MIN), |(a, b), &s| (a.min(s), b.max(s)));
        assert!(lo < 5.5 && hi > 9.0, "the draws cover the range: {lo}..{hi}");
        // A spawn as reset and as `aug` changes it.
        let mut spawn = |aug: &SpawnAugment, seed: u64| {
            env.reset(seed);
            let before = env.world().clone();
            let mut after = before.clone();
            aug.apply(&mut after, &sc, seed);
            (before, after)
        };
        // Lane flips move vehicles across the centre line, some and not all.
        let flip = SpawnAugment { lane_flip: 0.5, ..SpawnAugment::default() };
        let mut flipped = 0;
        for seed in 0..20 {
            let (before, after) = spawn(&flip, seed);
            for (a, b) in before.vehicles.iter().zip(&after.vehicles) {
                assert!(b.body.y_m == a.body.y_m || b.body.y_m == -a.body.y_m);
                flipped += usize::from(b.body.y_m != a.body.y_m);
            }
        }
        assert!((10..50).contains(&flipped), "{flipped} of 60 vehicles flipped");
        // Kind swaps: motorcycles and buses of their own footprints, some
        // vehicles and not all; a bus stays passable.
        let swap = SpawnAugment {
            kind_swap: 0.5,
            ego_speed_jitter_mps: 5.0,
            traffic_speed_mps: 8.0,
            ..SpawnAugment::default()
        };
        let (mut motorcycles, mut buses) = (0, 0);
        for seed in 0..20 {
            let (_, w) = spawn(&swap, seed);
            for v in &w.vehicles {
                let (l, wd) = v.kind.size_m();
                assert_eq!((2.0 * v.body.half_length_m, 2.0 * v.body.half_width_m), (l, wd));
                motorcycles += usize::from(v.kind == VehicleKind::Motorcycle);
                buses += usize::from(v.kind == VehicleKind::Bus);
                let gain = v.body.x_m - w.ego.x_m + 12.0 + (l - 4.8).max(0.0);
                assert!(gain / (w.ego.speed_mps - v.speed_mps) <= 30.0 + 1e-9, "{:?} at {} m", v.kind, v.body.x_m);
            }
        }
        assert!(
            motorcycles > 5 && buses > 5 && motorcycles + buses < 50,
            "{motorcycles} motorcycles, {buses} buses of 60"
        );
        // Pedestrian jitter: speeds and triggers within their ranges, the
        // walking direction kept.
        let peds = SpawnAugment { ped_speed_jitter_mps: 1.2, ped_trigger_jitter_m: 7.0, ..SpawnAugment::default() };
        let mut seen = 0;
        for seed in 0..20 {
            let (before, after) = spawn(&peds, seed);
            assert_eq!(after.vehicles, before.vehicles);
            for (a, b) in before.pedestrians.iter().zip(&after.pedestrians) {
                assert_eq!(a.vy_mps.signum(), b.vy_mps.signum());
                assert!((0.5..=2.5).contains(&b.vy_mps.abs()), "{}", b.vy_mps);
                assert!((15.0..=29.0).contains(&b.trigger_distance_m), "{}", b.trigger_distance_m);
                seen += usize::from(b.vy_mps != a.vy_mps);
            }
        }
        assert!(seen > 5, "{seen} pedestrians changed");
        // Position jitter: along the road only, within the range, most
        // vehicles moved, and none closer than the minimum gap to the ego's
        // start or to another vehicle in its lane.
        let shift = SpawnAugment { position_jitter_m: 10.0, ..SpawnAugment::default() };
        let mut moved = 0;
        for seed in 0..20 {
            let (before, after) = spawn(&shift, seed);
            assert_eq!(after.pedestrians, before.pedestrians);
            for (a, b) in before.vehicles.iter().zip(&after.vehicles) {
                assert_eq!((a.body.y_m, a.speed_mps), (b.body.y_m, b.speed_mps));
                assert!((b.body.x_m - a.body.x_m).abs() <= 10.0);
                assert!(b.body.x_m - after.ego.x_m >= MIN_SPAWN_GAP_M || b.body.x_m == a.body.x_m);
                moved += usize::from(b.body.x_m != a.body.x_m);
            }
            for (i, a) in after.vehicles.iter().enumerate() {
                for b in after.vehicles.iter().skip(i + 1) {
                    let same_lane = (a.body.y_m - b.body.y_m).abs() <= 1.0;
                    assert!(!same_lane || (a.body.x_m - b.body.x_m).abs() >= MIN_SPAWN_GAP_M, "seed {seed}");
                }
            }
        }
        assert!(moved > 40, "{moved} of 60 vehicles moved");
        // Pedestrian presence 1: both of scenario 0's pedestrians (each
        // present in half the spawns as written) in every spawn, inside
        // their departure areas, with the scenario's speed and trigger.
        let all = SpawnAugment { ped_presence: 1.0, ..SpawnAugment::default() };
        let (mut written, mut moved) = (0, 0);
        for seed in 0..20 {
            let (before, after) = spawn(&all, seed);
            written += before.pedestrians.len();
            assert_eq!(after.vehicles, before.vehicles);
            assert_eq!(after.pedestrians.len(), sc.pedestrians.len(), "seed {seed}");
            for (p, spec) in after.pedestrians.iter().zip(&sc.pedestrians) {
                assert!((spec.x_min_m..=spec.x_max_m).contains(&p.body.x_m), "{}", p.body.x_m);
                assert!((p.vy_mps.abs() - spec.speed_mps).abs() < 1e-12);
                assert_eq!(p.trigger_distance_m, spec.trigger_distance_m);
                assert_eq!(p.phase, crate::sim::PedPhase::Waiting);
            }
            moved += usize::from(
                after.pedestrians.first().map(|p| p.body.x_m) != before.pedestrians.first().map(|p| p.body.x_m),
            );
        }
        assert!(written < 30 && moved > 10, "{written} pedestrians as written in 20 spawns, {moved} redrawn");
        // Nothing set: the scenario as written.
        let (before, after) = spawn(&SpawnAugment::default(), 7);
        assert_eq!(after, before);
    }

    #[test]
    fn solvable_only_keeps_spawns_the_oracle_solves() {
        let sc = Scenario::built_in(0).unwrap();
        let mut env = Env::new(sc, crate::sim::SimConfig::default()).unwrap();
        let any = SpawnAugment {
            ego_speed_jitter_mps: 5.0,
            traffic_speed_mps: 4.0,
            lane_flip: 0.3,
            ..SpawnAugment::default()
        };
        let solvable = SpawnAugment { solvable_only: true, ..any };
        let (mut redrawn, mut unsolved_first) = (0, 0);
        for seed in 0..30 {
            env.reset(seed);
            assert_eq!(any.apply_env(&mut env, seed).unwrap(), 1, "without the filter one draw");
            let first = env.world().clone();
            if !oracle::solve(&env, AUGMENT_ORACLE_BUDGET).unwrap().is_solved() {
                unsolved_first += 1;
            }
            env.reset(seed);
            let draws = solvable.apply_env(&mut env, seed).unwrap();
            assert!(oracle::solve(&env, AUGMENT_ORACLE_BUDGET).unwrap().is_solved());
            if draws == 1 {
                assert_eq!(env.world(), &first, "a solvable first draw is kept as drawn");
            } else {
                redrawn += 1;
            }
            let kept = env.world().clone();
            env.reset(seed);
            solvable.apply_env(&mut env, seed).unwrap();
            assert_eq!(env.world(), &kept, "same seed, same spawn");
        }
        // The filter acts: some first draws are unsolvable and were redrawn.
        assert!(unsolved_first > 0 && redrawn == unsolved_first, "{unsolved_first} unsolved, {redrawn} redrawn");
    }

    #[test]
    fn pendulum_matches_gymnasium_dynamics() {
        // One step from θ = π/2, θ̇ = 0 with u = 2 (α = 1), worked by hand:
        // θ̇′ = 0 + (15·1 + 3·2)·0.05 = 1.05; θ′ = π/2 + 0.0525;
        // cost = (π/2)² + 0 + 0.001·4.
        let mut p = Pendulum::new();
        p.theta = std::f64::consts::FRAC_PI_2;
        let s = p.step(1.0).expect("step");
        assert!((p.theta_dot - 1.05).abs() < 1e-12);
        assert!((p.theta - (std::f64::consts::FRAC_PI_2 + 0.0525)).abs() < 1e-12);
        let cost = std::f64::consts::FRAC_PI_2.powi(2) + 0.004;
        assert!((f64::from(s.reward) + cost).abs() < 1e-5);
        // The speed limit holds and episodes are cut at 200 steps.
        let mut p = Pendulum::new();
        p.reset(0, 3).expect("reset");
        let mut last = None;
        for _ in 0..PENDULUM_STEPS {
            last = Some(p.step(1.0).expect("step"));
            assert!(p.theta_dot.abs() <= 8.0);
        }
        assert!(last.is_some_and(|s| s.truncated && !s.terminated));
    }

    #[test]
    fn angle_normalisation_wraps_into_minus_pi_pi() {
        assert!((angle_normalize(3.0 * std::f64::consts::PI) + std::f64::consts::PI).abs() < 1e-12);
        assert!((angle_normalize(0.5) - 0.5).abs() < 1e-12);
    }
}
