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

use super::env::{DrivingEnv, Pendulum, RlEnv};
use super::replay::{Batch, Replay, Transition};
use super::td3::{Agent, Method, ObsShape};
use crate::checkpoint::{load_checkpoint, save_checkpoint, TrainState};
use crate::config::{EnvKind, TrainConfig};
use crate::error::{Result, RlError};
use crate::learner::{learner_for, Ctx, Losses};
use crate::log::EpisodeLog;
use candle_core::Device;
use firmware_core::policy::format::ModelKind;
use hugdrl_policy::{calibration_set, FloatNet};
use hugdrl_sim::human::Human;
use hugdrl_sim::human::{GuidanceMode, ParticipantParams, SimulatedParticipant};
use hugdrl_sim::rng::Rng;
use hugdrl_sim::scenario::Scenario;
use hugdrl_sim::{episode_seed, observe_env, Normaliser, ObsKind};
use hugdrl_sim::{Env, SimConfig};
use std::path::{Path, PathBuf};

/// Replay states the end of a run reads the actor's saturation on
/// ([`Trainer::actor_saturation`]).
pub const SATURATION_STATES: usize = 2000;

/// Rows per actor pass of the saturation count.
const SATURATION_CHUNK: usize = 256;

/// How many of the states an actor trains on it answers with α exactly 0
/// or 1. There the head α = ½ + ½·tanh z has rounded in f32 (z beyond
/// about 8.3 or below −9), its slope ½·(1 − (2α − 1)²) is exactly 0, and neither the
/// policy gradient nor an imitation term moves the actor on that state
/// again: an actor saturated on every state has stopped learning for good
/// (measured: the paper CNN's actor in its first few hundred updates at the
/// paper's actor learning rate, docs/training.md).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Saturation {
    /// States read.
    pub states: usize,
    /// Of them, those with α exactly 0 or 1.
    pub saturated: usize,
    /// The pre-tanh z over them: minimum, quartiles, maximum (nearest rank).
    pub z_quartiles: [f32; 5],
}

impl std::fmt::Display for Saturation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "saturated on {} of {} replay states", self.saturated, self.states)?;
        if self.saturated > 0 {
            write!(f, " (α exactly 0 or 1: no gradient reaches the actor there)")?;
        }
        let [lo, q1, med, q3, hi] = self.z_quartiles;
        write!(f, "; pre-tanh z {lo:.1} to {hi:.1}, quartiles {q1:.2}, {med:.2}, {q3:.2}")?;
        if self.saturated == self.states {
            write!(f, "; it no longer learns")?;
        }
        Ok(())
    }
}

/// The normaliser for the driving vector observation: min-max over guided
/// lane-keeper episodes in scenarios 0–5 (the quantiser's calibration set).
#[must_use]
pub fn driving_normaliser(observation: ObsKind, seed: u64) -> Normaliser {
    match observation {
        ObsKind::Compact => Normaliser::fit_compact(&calibration_set(ObsKind::Compact, 3000, 3, seed)),
        // Image pixels are category values in [0, 1] already.
        ObsKind::Image => Normaliser::default(),
    }
}

/// The participant of a run.
#[must_use]
pub fn participant(c: &TrainConfig) -> Human {
    if !c.method.uses_human() {
        return Human::Nobody(hugdrl_sim::human::NoHuman);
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
    hugdrl_sim::human::participant_seed(c.seed)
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
pub fn build_env(c: &TrainConfig, norm: &Normaliser) -> Result<Box<dyn RlEnv>> {
    Ok(match c.env {
        EnvKind::Pendulum => Box::new(Pendulum::new()),
        EnvKind::Driving => {
            let scenario = Scenario::built_in(c.scenario)?;
            let sim = SimConfig { reward: c.reward, ..SimConfig::default() };
            let env = Env::new(scenario, sim)?;
            Box::new(DrivingEnv::new(env, participant(c), c.observation, norm.clone())?.with_augment(c.augment))
        }
    })
}

/// Threads for tensor operations, unless RAYON_NUM_THREADS is set already:
/// `requested`, or for 0 every core (the compact networks' twin critics
/// side by side, one thread each; the image networks' products split over
/// the cores). Candle's CPU matmul and the engine read the variable on every
/// call, so this runs before any thread starts.
///
/// Candle's own pool for large element-wise operations is turned off
/// (CANDLE_NUM_THREADS=1, unless set): its worker spins between calls and
/// took a core from the critics (measured: the compact update ran 1.4× slower
/// on 2 threads than on 1 with it, `hugdrl bench td3`), and the update's
/// arithmetic is all in the engine's passes.
///
/// glibc's malloc keeps the update's freed buffers for the next update
/// instead of returning them to the kernel
/// ([`hugdrl_nn::keep_freed_memory`]; measured on the compact update: 1.26×
/// faster by the median of 18 timings, the minor page faults from 300 000 to
/// 3 600 in 3 000 updates).
///
/// The calling thread joins rayon's global pool as its thread 0, so that
/// the update's side-by-side passes start from a pool thread instead of
/// being handed to the pool and waited for (measured: 1.1–1.3× faster
/// main job with it than without, at 2 threads). Where the global pool
/// exists already, it stays as it is.
pub fn set_tensor_threads(requested: usize) {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    let n = match std::env::var("RAYON_NUM_THREADS").ok().and_then(|v| v.parse::<usize>().ok()) {
        Some(n) if n > 0 => n,
        _ => match requested {
            0 => std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
            n => n,
        },
    };
    std::env::set_var("RAYON_NUM_THREADS", n.to_string());
    hugdrl_nn::keep_freed_memory();
    if n > 1 {
        // An Err is a pool built already: it stays as it is.
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n).use_current_thread().build_global();
    }
}

/// The device of a run: CPU, or CUDA 0 with the `cuda` feature.
///
/// # Errors
/// CUDA requested without the feature or without a GPU.
pub fn device(cuda: bool) -> Result<Device> {
    if cuda {
        Device::new_cuda(0).map_err(RlError::Cuda)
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
    /// A setting out of range ([`TrainConfig::validate`]), network construction.
    pub fn new(config: TrainConfig, device: &Device) -> Result<Self> {
        config.validate()?;
        if config.env == EnvKind::Pendulum && config.mirror > 0.0 {
            return Err(RlError::Setting {
                flag: "--mirror",
                value: config.mirror.to_string(),
                reason: "the pendulum has no left-right mirror here; use --mirror 0",
            });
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
        let mut agent = Agent::new(config.method, td3, config.guidance.clone(), obs, &mut init, device)?;
        if config.quant_aware {
            agent.set_int8_actor()?;
        }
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

    /// A run that starts from a finished run's agent (Experiment D's
    /// pre-trained policy): its networks, optimiser moments, normalisation
    /// and exploration σ, and its replay buffer if `keep_replay` (else an
    /// empty one: the fine-tuning learns from its own transitions alone),
    /// under `config` (method, participant, seed, episodes); the episode and
    /// step counters and the log start from zero, so `config`'s limits count
    /// the fine-tuning alone and ω_I's k (Eq. 9) is the fine-tuning episode.
    ///
    /// # Errors
    /// A `config` whose environment, observation or TD3 settings (networks,
    /// buffer) differ from the base run's, one with pre-initialisation (it
    /// would replace the base's actor), or network construction.
    pub fn from_base(base: &TrainState, config: TrainConfig, keep_replay: bool, device: &Device) -> Result<Self> {
        let b = &base.config;
        let mismatch = |field, base: String, run: String| Err(RlError::BaseMismatch { field, base, run });
        if b.env != config.env {
            return mismatch("environment", format!("{:?}", b.env), format!("{:?}", config.env));
        }
        if b.observation != config.observation {
            return mismatch("observation", format!("{:?}", b.observation), format!("{:?}", config.observation));
        }
        if b.td3 != config.td3 {
            return mismatch("TD3 settings", format!("{:?}", b.td3), format!("{:?}", config.td3));
        }
        if config.pretrain || !config.method.is_drl() {
            return Err(RlError::Setting {
                flag: "--pretrain/--method",
                value: format!("{}/{:?}", config.pretrain, config.method),
                reason: "a fine-tuning run is a DRL method starting from its base run's networks, without pre-initialisation",
            });
        }
        let mut t = Self::new(config, device)?;
        t.agent.restore(base.agent.clone()).map_err(|source| RlError::BaseMismatch {
            field: "networks",
            base: "the base run's".into(),
            run: source.to_string(),
        })?;
        t.state.agent = base.agent.clone();
        if keep_replay {
            t.state.replay = base.replay.clone();
        }
        t.state.norm = base.norm.clone();
        t.state.explore_sd = base.explore_sd;
        Ok(t)
    }

    /// Continues the run saved in `path`.
    ///
    /// # Errors
    /// Reading, or a checkpoint that does not fit its own configuration.
    pub fn resume(path: &Path, device: &Device) -> Result<Self> {
        let state = load_checkpoint(path)?;
        let mut t = Self::new(state.config.clone(), device)?;
        t.agent.restore(state.agent.clone()).map_err(|source| RlError::Restore { path: path.to_path_buf(), source })?;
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
    pub fn save(&mut self) -> Result<()> {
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
    pub fn run(&mut self, progress: Progress<'_>) -> Result<()> {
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
    fn pretrain(&mut self) -> Result<()> {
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
        let augment = c.augment;
        let mut obs = Vec::new();
        let mut data: Vec<f32> = Vec::new();
        let mut labels: Vec<f32> = Vec::new();
        for k in 0..u64::from(c.imitation.demo_episodes) {
            let seed = episode_seed(c.seed ^ 0x4445_4d4f, k);
            demo.reset(seed);
            augment.apply_env(&mut demo, seed)?;
            hugdrl_sim::human::HumanInput::begin_episode(&mut person, k, seed);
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
    pub fn run_episode(&mut self, env: &mut dyn RlEnv) -> Result<EpisodeLog> {
        self.episode(env)
    }

    /// One episode of Algorithm 1: act, step the human-in-the-loop chain,
    /// learn; the method's part is its [`Learner`].
    fn episode(&mut self, env: &mut dyn RlEnv) -> Result<EpisodeLog> {
        let c = self.state.config.clone();
        let k = self.state.episode;
        env.reset(k, episode_seed(c.seed, k))?;
        let human_available = match c.env {
            EnvKind::Driving => participant_available(&c, k),
            EnvKind::Pendulum => false,
        };
        let mut learner = learner_for(&c);
        let mut losses = Losses::default();
        let (mut obs, mut next) = (Vec::new(), Vec::new());
        env.observe(&mut obs);
        loop {
            let mut ctx = Ctx { agent: &mut self.agent, state: &mut self.state, config: &c, episode: k };
            let a = learner.act(&mut ctx, &obs)?;
            // The detector decides I(s_t); the switch applies a (Eq. 2a or S2).
            let step = env.step(a, learner.control())?;
            env.observe(&mut next);
            ctx.state.steps += 1;
            ctx.state.explore_sd = (ctx.state.explore_sd * c.td3.explore_decay).max(c.td3.explore_sd_end);
            let over = step.terminated || step.truncated || ctx.state.steps >= c.max_steps;
            learner.record(&mut ctx, &obs, &next, &step, over, &mut losses)?;
            std::mem::swap(&mut obs, &mut next);
            if over {
                break;
            }
        }
        let mut ctx = Ctx { agent: &mut self.agent, state: &mut self.state, config: &c, episode: k };
        learner.after_episode(&mut ctx, &mut losses)?;
        Ok(EpisodeLog {
            episode: k,
            total_steps: self.state.steps,
            metrics: env.metrics(),
            human_available,
            omega_mean: losses.omega_mean(),
            omega_max: losses.omega_max,
            critic_loss: losses.critic_mean(),
            actor_loss: losses.actor_mean(),
            explore_sd: self.state.explore_sd,
        })
    }

    /// The actor's saturation on up to `max_states` states of its replay,
    /// evenly spaced (no random stream is drawn); `None` with an empty
    /// replay (Vanilla-IL keeps none).
    ///
    /// # Errors
    /// Network failures.
    pub fn actor_saturation(&self, max_states: usize) -> Result<Option<Saturation>> {
        let replay = &self.state.replay;
        let len = replay.len();
        if len == 0 || max_states == 0 {
            return Ok(None);
        }
        let n = len.min(max_states);
        let idx: Vec<usize> = (0..n).map(|k| k * len / n).collect();
        // α from the actor as trained (its own head decides what rounds),
        // z from the same layers without the head.
        let actor = &self.agent.actor;
        let pre_tanh = actor.with_head(hugdrl_nn::Head::Linear)?;
        let mut batch = Batch::default();
        let (mut saturated, mut zs) = (0, Vec::with_capacity(n));
        for chunk in idx.chunks(SATURATION_CHUNK) {
            replay.gather_into(chunk, &mut batch);
            let x = self.agent.obs_tensor(chunk.len(), &batch.obs)?;
            let out = |net: &hugdrl_nn::Net| -> std::result::Result<Vec<f32>, hugdrl_nn::NnError> {
                Ok(net.forward_frozen(&x)?.flatten_all()?.to_vec1::<f32>()?)
            };
            saturated += out(actor)?.iter().filter(|&&a| a <= 0.0 || a >= 1.0).count();
            zs.extend(out(&pre_tanh)?);
        }
        zs.sort_by(f32::total_cmp);
        let at = |q: usize| zs.get(q * (n - 1) / 4).copied().unwrap_or(f32::NAN);
        Ok(Some(Saturation { states: n, saturated, z_quartiles: [at(0), at(1), at(2), at(3), at(4)] }))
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

/// Whether the run's participant takes part in episode `k`.
#[must_use]
pub fn participant_available(c: &TrainConfig, k: u64) -> bool {
    c.method.uses_human() && SimulatedParticipant::active_in(guidance_mode(c), participant_seed(c), k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::{mirror_rows, Batch};
    use hugdrl_sim::observe::OBS_DIM;
    use hugdrl_sim::scenario::Scenario;

    /// A mirrored replay row is what the network would see in the mirrored
    /// world, with its normalisation; mirroring twice gives the row back;
    /// p = 0 leaves the batch alone.
    #[test]
    fn mirror_rows_matches_the_mirrored_world_under_normalisation() {
        let norm = driving_normaliser(ObsKind::Compact, 1);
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
        mirror_rows(&mut batch, ObsKind::Compact, &norm, 0.0, &mut rng);
        assert_eq!(batch.obs, s);
        mirror_rows(&mut batch, ObsKind::Compact, &norm, 1.0, &mut rng);
        for (j, (a, b)) in batch.obs.iter().zip(&want).enumerate() {
            assert!((a - b).abs() < 1e-4, "feature {j}: {a} vs {b}");
        }
        assert_eq!(batch.next_obs, batch.obs);
        assert!((batch.action[0] - 0.7).abs() < 1e-6);
        assert_eq!((batch.reward[0], batch.human[0], batch.steps[0]), (1.5, 1.0, 20.0));
        mirror_rows(&mut batch, ObsKind::Compact, &norm, 1.0, &mut rng);
        for (a, b) in batch.obs.iter().zip(&s) {
            assert!((a - b).abs() < 1e-4);
        }
    }
}
