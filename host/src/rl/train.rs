//! The training loop: episodes of the human-in-the-loop chain, replay,
//! TD3/Hug-DRL updates or imitation, per-episode logs, and checkpoints that
//! resume bit-for-bit.
//!
//! ## Determinism and resume
//! Everything random is drawn from seeded streams: episode `k` spawns from
//! `episode_seed(seed, k)`, the participant reseeds itself per episode, and
//! exploration noise, minibatch sampling and target smoothing noise come
//! from two [`Rng`]s that are saved. Checkpoints are written at episode
//! boundaries (atomically: temporary file + rename), holding the networks,
//! the Adam moments, the replay buffer, both RNG states, the counters and
//! the log. A run resumed from a checkpoint therefore takes exactly the
//! steps the uninterrupted run would have taken.

use super::env::{
    observe_env, DrivingEnv, EpisodeMetrics, Human, Normaliser, Observation, Pendulum, RlEnv, SpawnAugment,
};
use super::replay::{Batch, NStepWindow, Replay, Transition};
use super::td3::{Agent, AgentState, GuidanceConfig, Method, ObsShape, Td3Config, UpdateStats};
use crate::human::{GuidanceMode, ParticipantParams, Proficiency, Qualification, SimulatedParticipant};
use crate::policy::{calibration_set, FloatNet, ObsKind};
use crate::rng::Rng;
use crate::sim::reward::RewardConfig;
use crate::sim::scenario::Scenario;
use crate::sim::{Env, SimConfig};
use anyhow::Context as _;
use candle_core::Device;
use firmware_core::policy::format::ModelKind;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Which environment to train in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum EnvKind {
    /// The driving simulator with the human-in-the-loop chain.
    Driving,
    /// gymnasium's Pendulum-v1 (TD3 validation).
    Pendulum,
}

/// Imitation settings (Vanilla-IL, DAgger, supervised pre-initialisation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImitationConfig {
    /// Demonstration episodes driven by the participant (Vanilla-IL's data,
    /// DAgger's and the pre-initialisation's pre-training set).
    pub demo_episodes: u32,
    /// σ of the Gaussian noise added to the executed steering during
    /// demonstrations, α units (Supp. Table 9: 0.1); the label stays clean.
    pub demo_noise: f32,
    /// Learning rate (Supp. Tables 9–10: 1e-5 for the paper's CNN).
    pub lr: f32,
    /// Gradient steps of minibatch 128 over the demonstrations.
    pub steps: u32,
    /// DAgger's agent share β of Eq. S2 while the human intervenes.
    pub dagger_beta: f32,
    /// DAgger gradient steps after each episode.
    pub dagger_steps: u32,
}

impl Default for ImitationConfig {
    fn default() -> Self {
        Self { demo_episodes: 10, demo_noise: 0.1, lr: 1e-3, steps: 3000, dagger_beta: 0.5, dagger_steps: 200 }
    }
}

/// Steps of the stored returns for the driving task (1 s at 20 Hz). The
/// paper's one-step targets bootstrap a human sample with the agent's own μ′,
/// so the value of the human's whole lane change never reaches Q(s, a_h):
/// measured on scenario 0 (seed 1, 50 000 steps), n = 1 never succeeded
/// without the participant, n = 20 did in 30–50 % of the unguided episodes
/// (docs/training.md). `--n-step 1` restores the paper's targets.
pub const DRIVING_N_STEP: usize = 20;

/// Discount for the driving task. The paper's γ = 0.95 per 0.05 s step is a
/// horizon of about 1 s, shorter than one lane change: a crash 2 s ahead
/// weighs 13 %. With γ = 0.99 (5 s) the policy passed scenario 0 in 85–100 %
/// of its spawns after 50 000–100 000 steps where γ = 0.95 passed 55 %
/// (docs/training.md). `--gamma 0.95` restores the paper's.
pub const DRIVING_GAMMA: f32 = 0.99;

/// Environment steps of the driving task's default run: three times the
/// paper's 50 000 (Supp. Table 1 "maximum steps"), because the default run
/// trains on augmented spawns ([`DRIVING_EGO_SPEED_JITTER_MPS`] and the two
/// after it), which take longer to
/// learn than scenario 0 as written (docs/training.md). About 10 minutes on
/// 2 cores.
pub const DRIVING_MAX_STEPS: u64 = 150_000;

/// Spawn augmentation of the default run: the ego's speed within ± 5 m/s of
/// scenario 0's 5 m/s (kept fast enough to finish). Scenario 0 as written
/// shows one ego speed and parked cars only, and every policy trained on it
/// alone failed the faster scenarios with moving traffic (2, 4, 5):
/// docs/training.md. `--ego-speed-jitter 0 --traffic-speed 0 --lane-flip 0
/// --ped-speed-jitter 0 --ped-trigger-jitter 0` trains on scenario 0 as
/// written (the paper's protocol).
pub const DRIVING_EGO_SPEED_JITTER_MPS: f64 = 5.0;
/// Spawn augmentation of the default run: each vehicle's speed plus up to
/// 8 m/s (kept 2 m/s below the ego's and slow enough to pass). With 4 m/s
/// no car of the training spawns moved faster than 4 m/s, and seed 3's
/// policy hit the car it overtook on scenario 4's highway (cars at 6–8 m/s)
/// in all 20 spawns (seed 1's in none); with 8 m/s seeds 1 and 3 passed 20
/// and 19 (docs/training.md).
pub const DRIVING_TRAFFIC_SPEED_MPS: f64 = 8.0;
/// Spawn augmentation of the default run: each pedestrian's walking speed
/// within ± 1.2 m/s of scenario 0's 1.3 m/s (0.5–2.5 m/s). Scenario 0 shows
/// one walking speed and one trigger distance; with both jittered the
/// policies of seeds 1 and 3 passed scenario 5's pedestrians in 10 and 17
/// of 20 spawns, against 1 and 3 without (docs/training.md).
pub const DRIVING_PED_SPEED_JITTER_MPS: f64 = 1.2;
/// Spawn augmentation of the default run: each pedestrian's trigger
/// distance within ± 7 m of scenario 0's 22 m (15–29 m).
pub const DRIVING_PED_TRIGGER_JITTER_M: f64 = 7.0;
/// Spawn augmentation of the default run: each vehicle moves to the other
/// lane with this probability.
pub const DRIVING_LANE_FLIP: f64 = 0.3;

/// Replay augmentation of the default run: each sampled transition is
/// mirrored left to right with this probability ([`TrainConfig::mirror`]).
/// Measured over eight seeds of the main job: 90.1 % success on the test
/// scenarios against 77.2 % without, the worst seed 84.0 % against 59.8 %
/// (docs/training.md).
pub const DRIVING_MIRROR: f64 = 0.5;

/// One training run's settings. Every `hugdrl train` flag maps to one field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Environment.
    pub env: EnvKind,
    /// Method.
    pub method: Method,
    /// Observation of the driving networks.
    pub observation: Observation,
    /// Training scenario (paper: 0).
    pub scenario: usize,
    /// Participant proficiency.
    pub proficiency: Proficiency,
    /// Participant qualification.
    pub qualification: Qualification,
    /// Guidance mode.
    pub guidance_mode: GuidanceMode,
    /// Reward (Eq. 14–21): weights, survival bonus and the shaping scheme.
    pub reward: RewardConfig,
    /// Probability of removing each obstacle vehicle of the training
    /// scenario per episode (spawn augmentation; 0: the scenario as written,
    /// the paper's protocol).
    pub obstacle_dropout: f64,
    /// Spawn augmentation: the ego's speed uniform within ± this of the
    /// training scenario's, m/s (0: as written).
    pub ego_speed_jitter_mps: f64,
    /// Spawn augmentation: each vehicle's speed plus a uniform draw in
    /// [0, this), m/s, kept 2 m/s below the ego's (0: as written).
    pub traffic_speed_mps: f64,
    /// Spawn augmentation: probability of moving each vehicle to the other
    /// lane (0: as written).
    pub lane_flip: f64,
    /// Spawn augmentation: probability of turning each vehicle into a
    /// motorcycle or a bus (0: as written).
    pub kind_swap: f64,
    /// Spawn augmentation: each pedestrian's walking speed uniform within ±
    /// this of the scenario's, m/s (0: as written).
    pub ped_speed_jitter_mps: f64,
    /// Spawn augmentation: each pedestrian's trigger distance uniform within
    /// ± this of the scenario's, m (0: as written).
    pub ped_trigger_jitter_m: f64,
    /// Spawn augmentation: each pedestrian of the training scenario appears
    /// with at least this probability (0: as written).
    pub ped_presence: f64,
    /// Spawn augmentation: each vehicle's position along the road within ±
    /// this of the scenario's, m (0: as written).
    pub position_jitter_m: f64,
    /// Spawn augmentation: keep only augmented spawns the lane-choice oracle
    /// can solve, redrawing the others ([`SpawnAugment::solvable_only`]).
    pub solvable_spawns: bool,
    /// Replay augmentation: the probability of mirroring each sampled
    /// transition left to right before an update ([`mirror_rows`]; 0: off).
    pub mirror: f64,
    /// Episode limit.
    pub episodes: u64,
    /// Environment-step limit (Supp. Table 1 "maximum steps": 50 000).
    pub max_steps: u64,
    /// Master seed.
    pub seed: u64,
    /// Supervised pre-initialisation of the actor on demonstrations before
    /// a DRL method starts (the paper's "pre-trained start").
    pub pretrain: bool,
    /// Checkpoint every this many episodes (0: only at the end).
    pub checkpoint_every: u64,
    /// TD3.
    pub td3: Td3Config,
    /// Human guidance (Hug-DRL, IA-RL).
    pub guidance: GuidanceConfig,
    /// Imitation.
    pub imitation: ImitationConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            env: EnvKind::Driving,
            method: Method::HugDrl,
            observation: Observation::Compact,
            scenario: 0,
            proficiency: Proficiency::Proficient,
            qualification: Qualification::Qualified,
            guidance_mode: GuidanceMode::Intermittent,
            reward: training_reward(),
            obstacle_dropout: 0.0,
            ego_speed_jitter_mps: DRIVING_EGO_SPEED_JITTER_MPS,
            traffic_speed_mps: DRIVING_TRAFFIC_SPEED_MPS,
            lane_flip: DRIVING_LANE_FLIP,
            kind_swap: 0.0,
            ped_speed_jitter_mps: DRIVING_PED_SPEED_JITTER_MPS,
            ped_trigger_jitter_m: DRIVING_PED_TRIGGER_JITTER_M,
            ped_presence: 0.0,
            position_jitter_m: 0.0,
            solvable_spawns: false,
            mirror: DRIVING_MIRROR,
            episodes: 2000,
            max_steps: DRIVING_MAX_STEPS,
            seed: 1,
            pretrain: false,
            checkpoint_every: 10,
            // 20-step returns: see [`DRIVING_N_STEP`].
            td3: Td3Config { n_step: DRIVING_N_STEP, gamma: DRIVING_GAMMA, ..Td3Config::default() },
            guidance: GuidanceConfig::default(),
            imitation: ImitationConfig::default(),
        }
    }
}

impl TrainConfig {
    /// rl-baselines3-zoo's TD3 settings for Pendulum-v1: γ 0.98, lr 1e-3,
    /// [400, 300] networks, 10 000 random steps before learning, N(0, 0.1)
    /// exploration (0.025 in α), τ 0.005, 20 000 steps.
    #[must_use]
    pub fn pendulum() -> Self {
        Self {
            env: EnvKind::Pendulum,
            method: Method::Td3,
            episodes: 100,
            max_steps: 20_000,
            checkpoint_every: 20,
            mirror: 0.0,
            td3: Td3Config {
                buffer: 200_000,
                batch: 128,
                lr_actor: 1e-3,
                lr_critic: 1e-3,
                gamma: 0.98,
                tau: 0.005,
                policy_noise: 0.05,
                noise_clip: 0.125,
                explore_sd_start: 0.025,
                explore_sd_end: 0.025,
                explore_decay: 1.0,
                learning_starts: 10_000,
                actor_hidden: vec![400, 300],
                critic_hidden: vec![400, 300],
                ..Td3Config::default()
            },
            ..Self::default()
        }
    }
}

/// The trainer's reward: Eq. 14 with a survival reward of 1.0 per step, the
/// front-distance cost starting at 25 m (θ_front = 0.15 /m), τ4 = 50 and
/// τ3 = 1 (docs/training.md explains why Eq. 14 with the authors' weights
/// makes crashing the better return under γ = 0.95), the road-side cost an
/// edge cost only (θ_side = 6 /m: 0.03 per step in a lane centre, where the
/// authors' θ = 2 costs 0.67 there and 0.02 astride the centre line) and a
/// lane-centre cost τ_lane = 0.3 ([`crate::sim::reward`]).
#[must_use]
pub fn training_reward() -> RewardConfig {
    RewardConfig {
        alive_per_step: 1.0,
        theta_front_per_m: 0.15,
        tau_fail: 50.0,
        tau_smooth: 1.0,
        theta_side_per_m: 6.0,
        tau_lane: 0.3,
        ..RewardConfig::default()
    }
}

/// One row of `episodes.csv`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    /// Episode index k.
    pub episode: u64,
    /// Environment steps so far (all episodes).
    pub total_steps: u64,
    /// Episode metrics.
    pub metrics: EpisodeMetrics,
    /// A human took part in this episode.
    pub human_available: bool,
    /// Mean ω_I over the episode's actor updates.
    pub omega_mean: f32,
    /// Largest ω_I.
    pub omega_max: f32,
    /// Mean critic loss.
    pub critic_loss: f32,
    /// Mean actor loss.
    pub actor_loss: f32,
    /// Exploration σ at the episode's end.
    pub explore_sd: f32,
}

impl EpisodeLog {
    /// The CSV header.
    pub const HEADER: &'static str = "episode,total_steps,reward,length,success,outcome,human_available,human_steps,\
takeovers,intervention_rate,omega_mean,omega_max,critic_loss,actor_loss,explore_sd,mean_abs_yaw_rate_rps,mean_abs_lat_acc_mps2";

    /// One CSV line.
    #[must_use]
    pub fn csv(&self) -> String {
        let m = &self.metrics;
        let outcome = m.outcome.map_or("none".to_string(), |o| format!("{o:?}"));
        format!(
            "{},{},{:.5},{},{},{},{},{},{},{:.4},{:.5},{:.5},{:.6},{:.6},{:.5},{:.5},{:.5}",
            self.episode,
            self.total_steps,
            m.reward,
            m.length,
            u8::from(m.success),
            outcome,
            u8::from(self.human_available),
            m.human_steps,
            m.takeovers,
            f64::from(m.human_steps) / f64::from(m.length.max(1)),
            self.omega_mean,
            self.omega_max,
            self.critic_loss,
            self.actor_loss,
            self.explore_sd,
            m.mean_abs_yaw_rate_rps,
            m.mean_abs_lat_acc_mps2,
        )
    }
}

/// Checkpoint file magic: "HGDLCKP" and the format version digit. Bump the
/// digit whenever `TrainState` changes (postcard is not self-describing).
const CHECKPOINT_MAGIC: &[u8; 8] = b"HGDLCKPA";

/// Everything a resumed run needs.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
    /// The run's settings (a resume must use the same).
    pub config: TrainConfig,
    /// Next episode index.
    pub episode: u64,
    /// Environment steps taken.
    pub steps: u64,
    /// Current exploration σ.
    pub explore_sd: f32,
    /// Exploration-noise stream.
    pub rng_explore: Rng,
    /// Minibatch and target-noise stream.
    pub rng_update: Rng,
    /// Networks and optimisers.
    pub agent: AgentState,
    /// Replay (DRL) or the aggregated data set (imitation).
    pub replay: Replay,
    /// Observation normalisation.
    pub norm: Normaliser,
    /// Per-episode log.
    pub log: Vec<EpisodeLog>,
}

/// Writes a checkpoint atomically.
///
/// # Errors
/// I/O.
pub fn save_checkpoint(path: &Path, st: &TrainState) -> anyhow::Result<()> {
    let mut bytes = CHECKPOINT_MAGIC.to_vec();
    bytes.extend(postcard::to_allocvec(st).context("encoding the checkpoint")?);
    let crc = firmware_core::crc::crc32(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    crate::io::write_atomic(path, &bytes).with_context(|| format!("writing checkpoint {}", path.display()))
}

/// Reads a checkpoint.
///
/// # Errors
/// I/O, a wrong magic, a CRC mismatch or a decoding error, naming the file.
pub fn load_checkpoint(path: &Path) -> anyhow::Result<TrainState> {
    let bytes = std::fs::read(path).with_context(|| format!("reading checkpoint {}", path.display()))?;
    let body_len = bytes.len().checked_sub(4).filter(|&n| n >= CHECKPOINT_MAGIC.len());
    let Some(body_len) = body_len else { anyhow::bail!("{}: too short for a checkpoint", path.display()) };
    let (body, crc) = bytes.split_at(body_len);
    if !body.starts_with(CHECKPOINT_MAGIC) {
        if body.starts_with(&CHECKPOINT_MAGIC[..7]) {
            anyhow::bail!(
                "{}: checkpoint format {} (this hugdrl reads format {}); resume it with the hugdrl that wrote it",
                path.display(),
                char::from(body[7]),
                char::from(CHECKPOINT_MAGIC[7])
            );
        }
        anyhow::bail!("{}: not a hugdrl checkpoint (magic {:?})", path.display(), &body[..8]);
    }
    let want = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let got = firmware_core::crc::crc32(body);
    if want != got {
        anyhow::bail!("{}: checkpoint CRC mismatch (stored {want:#010x}, computed {got:#010x})", path.display());
    }
    postcard::from_bytes(&body[CHECKPOINT_MAGIC.len()..])
        .with_context(|| format!("decoding checkpoint {}", path.display()))
}

pub use super::env::episode_seed;

/// The normaliser for the driving vector observation: min-max over guided
/// lane-keeper episodes in scenarios 0–5 (the quantiser's calibration set).
#[must_use]
pub fn driving_normaliser(observation: Observation, seed: u64) -> Normaliser {
    match observation {
        Observation::Compact => Normaliser::fit_compact(&calibration_set(ObsKind::Vector, 3000, 3, seed)),
        // Image pixels are category values in [0, 1] already.
        Observation::Image => Normaliser::default(),
    }
}

/// Mirrors each row of `batch` left to right with probability `p`
/// ([`TrainConfig::mirror`]): s and s′ through
/// [`crate::sim::observe::mirror_vector`] (undoing and redoing the
/// normalisation, whose ranges need not be symmetric) or
/// [`crate::sim::observe::mirror_image`], and a ↦ 1 − a. Reward, done, I and
/// the step count stay: the reward is symmetric, and a human's steering
/// mirrored is still the human's. One draw from `rng` per row when p > 0,
/// none when p = 0 (so runs without the mirror keep their random streams).
pub fn mirror_rows(batch: &mut Batch, observation: Observation, norm: &Normaliser, p: f64, rng: &mut Rng) {
    if p <= 0.0 {
        return;
    }
    use crate::sim::observe::{mirror_image, mirror_vector};
    let d = batch.obs.len().checked_div(batch.len).unwrap_or(0);
    let flip = |x: &mut [f32]| match observation {
        Observation::Compact => {
            norm.unapply(x);
            mirror_vector(x);
            norm.apply(x);
        }
        Observation::Image => mirror_image(x),
    };
    for i in 0..batch.len {
        if rng.uniform() < p {
            flip(&mut batch.obs[i * d..(i + 1) * d]);
            flip(&mut batch.next_obs[i * d..(i + 1) * d]);
            batch.action[i] = 1.0 - batch.action[i];
        }
    }
}

/// The spawn augmentation of a run's training episodes and demonstrations.
#[must_use]
pub fn spawn_augment(c: &TrainConfig) -> SpawnAugment {
    SpawnAugment {
        obstacle_dropout: c.obstacle_dropout,
        ego_speed_jitter_mps: c.ego_speed_jitter_mps,
        traffic_speed_mps: c.traffic_speed_mps,
        lane_flip: c.lane_flip,
        kind_swap: c.kind_swap,
        ped_speed_jitter_mps: c.ped_speed_jitter_mps,
        ped_trigger_jitter_m: c.ped_trigger_jitter_m,
        ped_presence: c.ped_presence,
        position_jitter_m: c.position_jitter_m,
        solvable_only: c.solvable_spawns,
    }
}

/// The participant of a run.
#[must_use]
pub fn participant(c: &TrainConfig) -> Human {
    if !c.method.uses_human() {
        return Human::Nobody(crate::human::NoHuman);
    }
    let seed = participant_seed(c);
    Human::Simulated(Box::new(SimulatedParticipant::new(
        ParticipantParams::draw(c.proficiency, c.qualification, seed),
        guidance_mode(c),
        seed,
    )))
}

/// The participant's seed (its parameters and randomness).
fn participant_seed(c: &TrainConfig) -> u64 {
    c.seed ^ 0x4855_4d41_4e00
}

/// The guidance mode the participant follows: Vanilla-IL's agent learns
/// offline and DAgger is supervised throughout, so both are continuous.
fn guidance_mode(c: &TrainConfig) -> GuidanceMode {
    match c.method {
        Method::Dagger | Method::VanillaIl => GuidanceMode::Continuous,
        _ => c.guidance_mode,
    }
}

/// Builds the training environment.
///
/// # Errors
/// Scenario or configuration errors.
pub fn build_env(c: &TrainConfig, norm: &Normaliser) -> anyhow::Result<Box<dyn RlEnv>> {
    Ok(match c.env {
        EnvKind::Pendulum => Box::new(Pendulum::new()),
        EnvKind::Driving => {
            let scenario = Scenario::built_in(c.scenario).with_context(|| format!("scenario {}", c.scenario))?;
            let sim = SimConfig { reward: c.reward, ..SimConfig::default() };
            let env = Env::new(scenario, sim)?;
            Box::new(DrivingEnv::new(env, participant(c), c.observation, norm.clone())?.with_augment(spawn_augment(c)))
        }
    })
}

/// The device of a run: CPU, or CUDA 0 with the `cuda` feature.
///
/// # Errors
/// CUDA requested without the feature or without a GPU.
pub fn device(cuda: bool) -> anyhow::Result<Device> {
    if cuda {
        Device::new_cuda(0).context("opening CUDA device 0 (build with --features cuda)")
    } else {
        Ok(Device::Cpu)
    }
}

/// Progress callback: called after each episode with the log so far.
pub type Progress<'a> = &'a mut dyn FnMut(&TrainState);

/// A training run.
#[derive(Debug)]
pub struct Trainer {
    /// State (what a checkpoint holds besides the live networks).
    pub state: TrainState,
    /// The agent.
    pub agent: Agent,
    checkpoint: Option<PathBuf>,
}

impl Trainer {
    /// A new run.
    ///
    /// # Errors
    /// Network construction.
    pub fn new(config: TrainConfig, device: &Device) -> anyhow::Result<Self> {
        if config.env == EnvKind::Pendulum && config.mirror > 0.0 {
            anyhow::bail!("--mirror {}: the pendulum has no left-right mirror here; use --mirror 0", config.mirror);
        }
        if !(0.0..=1.0).contains(&config.mirror) {
            anyhow::bail!("--mirror {}: a probability must lie in [0, 1]", config.mirror);
        }
        let norm = match config.env {
            EnvKind::Driving => driving_normaliser(config.observation, config.seed),
            EnvKind::Pendulum => Normaliser::default(),
        };
        let obs = build_env(&config, &norm)?.obs_shape();
        let mut init = Rng::substream(config.seed, 0x494e_4954);
        let mut td3 = config.td3.clone();
        if !config.method.is_drl() {
            td3.lr_actor = config.imitation.lr;
        }
        let agent = Agent::new(config.method, td3, config.guidance.clone(), obs, &mut init, device)?;
        let state = TrainState {
            episode: 0,
            steps: 0,
            explore_sd: config.td3.explore_sd_start,
            rng_explore: Rng::substream(config.seed, 0x4558_504c),
            rng_update: Rng::substream(config.seed, 0x5550_4454),
            agent: agent.state(),
            replay: Replay::new(config.td3.buffer, obs.len()),
            norm,
            log: Vec::new(),
            config,
        };
        Ok(Self { state, agent, checkpoint: None })
    }

    /// Continues the run saved in `path`.
    ///
    /// # Errors
    /// Reading, or a checkpoint that does not fit its own configuration.
    pub fn resume(path: &Path, device: &Device) -> anyhow::Result<Self> {
        let state = load_checkpoint(path)?;
        let mut t = Self::new(state.config.clone(), device)?;
        t.agent.restore(state.agent.clone()).with_context(|| format!("restoring networks from {}", path.display()))?;
        t.state = state;
        Ok(t)
    }

    /// Checkpoints go to `path`.
    pub fn set_checkpoint(&mut self, path: PathBuf) {
        self.checkpoint = Some(path);
    }

    /// Writes the checkpoint now (if a path is set).
    ///
    /// # Errors
    /// I/O.
    pub fn save(&mut self) -> anyhow::Result<()> {
        self.state.agent = self.agent.state();
        if let Some(p) = &self.checkpoint {
            save_checkpoint(p, &self.state)?;
        }
        Ok(())
    }

    /// Whether the run has reached its episode or step limit.
    #[must_use]
    pub fn finished(&self) -> bool {
        let c = &self.state.config;
        self.state.episode >= c.episodes || self.state.steps >= c.max_steps
    }

    /// Runs to the end, calling `progress` after every episode.
    ///
    /// # Errors
    /// Environment, network or I/O failures.
    pub fn run(&mut self, progress: Progress<'_>) -> anyhow::Result<()> {
        let c = self.state.config.clone();
        let mut env = build_env(&c, &self.state.norm)?;
        if self.state.episode == 0 && self.state.steps == 0 {
            if c.method == Method::VanillaIl || c.method == Method::Dagger || c.pretrain {
                self.pretrain()?;
            }
            if c.method == Method::VanillaIl {
                // Offline: the demonstrations are the whole training.
                self.state.episode = c.episodes;
                self.save()?;
                progress(&self.state);
                return Ok(());
            }
        }
        while !self.finished() {
            let log = self.episode(env.as_mut())?;
            self.state.log.push(log);
            self.state.episode += 1;
            let every = c.checkpoint_every;
            if every > 0 && self.state.episode.is_multiple_of(every) && !self.finished() {
                self.save()?;
            }
            progress(&self.state);
        }
        self.save()
    }

    /// Demonstrations driven by the participant with noise injected into the
    /// executed steering (Supp. Note 6), then supervised steps on them
    /// (Eq. S1). Used by Vanilla-IL, DAgger's pre-training and the DRL
    /// methods' pre-initialisation.
    fn pretrain(&mut self) -> anyhow::Result<()> {
        let c = self.state.config.clone();
        let EnvKind::Driving = c.env else { return Ok(()) };
        let scenario = Scenario::built_in(c.scenario)?;
        let sim = SimConfig { reward: c.reward, ..SimConfig::default() };
        let mut demo = Env::new(scenario, sim)?;
        let mut person = match participant(&TrainConfig { method: Method::VanillaIl, ..c.clone() }) {
            Human::Simulated(p) => *p,
            Human::Nobody(_) => return Ok(()),
        };
        let mut rng = Rng::substream(c.seed, 0x4445_4d4f);
        let augment = spawn_augment(&c);
        let mut obs = Vec::new();
        let mut data: Vec<f32> = Vec::new();
        let mut labels: Vec<f32> = Vec::new();
        for k in 0..u64::from(c.imitation.demo_episodes) {
            let seed = episode_seed(c.seed ^ 0x4445_4d4f, k);
            demo.reset(seed);
            augment.apply_env(&mut demo, seed)?;
            crate::human::HumanInput::begin_episode(&mut person, k, seed);
            loop {
                let label = firmware_core::units::alpha_from_angle_deg(person.demonstrate_deg(&demo) as f32);
                observe_env(&demo, c.observation, &self.state.norm, &mut obs);
                data.extend_from_slice(&obs);
                labels.push(label);
                let noisy = (label + (rng.normal() as f32) * c.imitation.demo_noise).clamp(0.0, 1.0);
                let s = demo.step(f64::from(noisy))?;
                if s.terminated || s.truncated {
                    break;
                }
            }
        }
        let d = self.agent.obs_shape().len();
        let n = labels.len();
        let bs = c.td3.batch.min(n.max(1));
        let (mut xb, mut yb) = (Vec::with_capacity(bs * d), Vec::with_capacity(bs));
        for _ in 0..c.imitation.steps {
            xb.clear();
            yb.clear();
            for _ in 0..bs {
                let i = self.state.rng_update.below(n as u64) as usize;
                xb.extend_from_slice(&data[i * d..(i + 1) * d]);
                yb.push(labels[i]);
            }
            self.agent.bc_step(&xb, &yb)?;
        }
        self.agent.sync_actor_target()?;
        // DAgger keeps aggregating into the same data set.
        if c.method == Method::Dagger {
            for i in 0..n {
                let o = &data[i * d..(i + 1) * d];
                self.state.replay.push(Transition {
                    obs: o,
                    action: labels[i],
                    reward: 0.0,
                    done: false,
                    next_obs: o,
                    human: true,
                    steps: 1,
                });
            }
        }
        Ok(())
    }

    /// One training episode on `env` (updates included), not logged or
    /// counted in the state: the caller does that (fine-tuning's online stage).
    ///
    /// # Errors
    /// Environment or network failures.
    pub fn run_episode(&mut self, env: &mut dyn RlEnv) -> anyhow::Result<EpisodeLog> {
        self.episode(env)
    }

    fn episode(&mut self, env: &mut dyn RlEnv) -> anyhow::Result<EpisodeLog> {
        let c = self.state.config.clone();
        let k = self.state.episode;
        env.reset(k, episode_seed(c.seed, k))?;
        let human_available = match c.env {
            EnvKind::Driving => participant_available(&c, k),
            EnvKind::Pendulum => false,
        };
        let mut obs = Vec::new();
        let mut next = Vec::new();
        env.observe(&mut obs);
        let mut batch = Batch::default();
        let mut window = NStepWindow::new(c.td3.n_step, c.td3.gamma);
        let (mut closs, mut aloss, mut om, mut om_max, mut n_c, mut n_a) = (0.0, 0.0, 0.0, 0.0_f32, 0u32, 0u32);
        loop {
            let st = &mut self.state;
            let step = if c.method == Method::Dagger {
                let a = self.agent.act(&obs)?;
                env.step_mixed(a, c.imitation.dagger_beta)?
            } else {
                let a = if (st.steps as usize) < random_steps(&c) {
                    st.rng_explore.uniform() as f32
                } else {
                    let mu = self.agent.act(&obs)?;
                    (mu + (st.rng_explore.normal() as f32) * st.explore_sd).clamp(0.0, 1.0)
                };
                env.step(a)?
            };
            env.observe(&mut next);
            st.steps += 1;
            st.explore_sd = (st.explore_sd * c.td3.explore_decay).max(c.td3.explore_sd_end);
            if c.method == Method::Dagger {
                // Eq. S3: only the human's labels are recorded.
                if let (true, Some(h)) = (step.human, step.human_alpha) {
                    st.replay.push(Transition {
                        obs: &obs,
                        action: h,
                        reward: 0.0,
                        done: false,
                        next_obs: &obs,
                        human: true,
                        steps: 1,
                    });
                }
            } else {
                let over = step.terminated || step.truncated || st.steps >= c.max_steps;
                let t = Transition {
                    obs: &obs,
                    action: step.applied,
                    reward: step.reward,
                    done: step.terminated,
                    next_obs: &next,
                    human: step.human,
                    steps: 1,
                };
                window.push(&mut st.replay, t, over);
                if st.replay.len() >= c.td3.learning_starts.max(1) {
                    for _ in 0..c.td3.updates_per_step {
                        st.replay.sample_into(c.td3.batch, &mut st.rng_update, &mut batch);
                        mirror_rows(&mut batch, c.observation, &st.norm, c.mirror, &mut st.rng_update);
                        let u: UpdateStats = self.agent.update(&batch, k, &mut st.rng_update)?;
                        closs += u.critic_loss;
                        n_c += 1;
                        if let (Some(a), Some(o)) = (u.actor_loss, u.omega) {
                            aloss += a;
                            om += o;
                            om_max = om_max.max(o);
                            n_a += 1;
                        }
                    }
                }
            }
            std::mem::swap(&mut obs, &mut next);
            if step.terminated || step.truncated || self.state.steps >= c.max_steps {
                break;
            }
        }
        if c.method == Method::Dagger && !self.state.replay.is_empty() {
            let idx_all = self.state.replay.human_indices();
            for _ in 0..c.imitation.dagger_steps {
                let idx: Vec<usize> = (0..c.td3.batch)
                    .map(|_| idx_all[self.state.rng_update.below(idx_all.len() as u64) as usize])
                    .collect();
                self.state.replay.gather_into(&idx, &mut batch);
                let l = self.agent.bc_step(&batch.obs, &batch.action)?;
                aloss += l;
                n_a += 1;
            }
        }
        let div = |s: f32, n: u32| if n > 0 { s / n as f32 } else { 0.0 };
        Ok(EpisodeLog {
            episode: k,
            total_steps: self.state.steps,
            metrics: env.metrics(),
            human_available,
            omega_mean: div(om, n_a),
            omega_max: om_max,
            critic_loss: div(closs, n_c),
            actor_loss: div(aloss, n_a),
            explore_sd: self.state.explore_sd,
        })
    }

    /// The actor as a float policy for export and evaluation.
    #[must_use]
    pub fn float_policy(&self) -> FloatNet {
        let kind = match self.agent.obs_shape() {
            ObsShape::Vector(_) => ModelKind::Mlp,
            ObsShape::Image { .. } => ModelKind::Cnn,
        };
        let n = &self.state.norm;
        self.agent.actor.to_float_net(kind, (&n.offset, &n.scale))
    }
}

/// Uniform random actions before the first update (SB3's `learning_starts`
/// semantics; only the pendulum preset uses it).
fn random_steps(c: &TrainConfig) -> usize {
    match c.env {
        EnvKind::Pendulum => c.td3.learning_starts,
        EnvKind::Driving => 0,
    }
}

/// Whether the run's participant takes part in episode `k`.
#[must_use]
pub fn participant_available(c: &TrainConfig, k: u64) -> bool {
    c.method.uses_human() && SimulatedParticipant::active_in(guidance_mode(c), participant_seed(c), k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::observe::OBS_DIM;
    use crate::sim::scenario::Scenario;

    /// A mirrored replay row is what the network would see in the mirrored
    /// world, with its normalisation; mirroring twice gives the row back;
    /// p = 0 leaves the batch alone.
    #[test]
    fn mirror_rows_matches_the_mirrored_world_under_normalisation() {
        let norm = driving_normaliser(Observation::Compact, 1);
        let mut env = Env::new(Scenario::built_in(0).unwrap(), SimConfig::default()).unwrap();
        env.reset(5);
        for _ in 0..60 {
            env.step(0.35).unwrap();
        }
        let observe = |env: &Env| {
            let mut v = [0.0; OBS_DIM];
            env.observe_vector(&mut v);
            let mut v = v.to_vec();
            norm.apply(&mut v);
            v
        };
        let s = observe(&env);
        let mut mirror_env = env.clone();
        mirror_env.set_world(env.world().mirrored());
        let want = observe(&mirror_env);
        assert!(s.iter().zip(&want).any(|(a, b)| (a - b).abs() > 0.1), "the state should not be symmetric");
        let mut batch = Batch {
            len: 1,
            obs: s.clone(),
            action: vec![0.3],
            reward: vec![1.5],
            done: vec![0.0],
            next_obs: s.clone(),
            human: vec![1.0],
            steps: vec![20.0],
        };
        let mut rng = Rng::substream(1, 1);
        mirror_rows(&mut batch, Observation::Compact, &norm, 0.0, &mut rng);
        assert_eq!(batch.obs, s);
        mirror_rows(&mut batch, Observation::Compact, &norm, 1.0, &mut rng);
        for (j, (a, b)) in batch.obs.iter().zip(&want).enumerate() {
            assert!((a - b).abs() < 1e-4, "feature {j}: {a} vs {b}");
        }
        assert_eq!(batch.next_obs, batch.obs);
        assert!((batch.action[0] - 0.7).abs() < 1e-6);
        assert_eq!((batch.reward[0], batch.human[0], batch.steps[0]), (1.5, 1.0, 20.0));
        mirror_rows(&mut batch, Observation::Compact, &norm, 1.0, &mut rng);
        for (a, b) in batch.obs.iter().zip(&s) {
            assert!((a - b).abs() < 1e-4);
        }
    }
}
