//! One training run's settings ([`TrainConfig`]), their defaults with the
//! reason for each deviation from the paper, and the trainer's reward.

use crate::td3::{GuidanceConfig, Method, Td3Config};
use hugdrl_sim::human::{GuidanceMode, Proficiency, Qualification};
use hugdrl_sim::reward::RewardConfig;
use hugdrl_sim::{ObsKind, SpawnAugment};
use serde::{Deserialize, Serialize};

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

/// Critic hidden widths of the driving task's default run (Fujimoto et
/// al.'s TD3 and [`Td3Config::default`]: 256, 256). Three quarters of a
/// run's CPU time went to the update's matrix products, most of it the
/// critics' 256 × 256 layer; at 128, 128 that layer costs a quarter, the
/// main job takes 160 s instead of 343 s, and its eight seeds passed
/// 84.4 % of the test spawns against 78.8 % (not significant:
/// docs/results/2026-12-24-main-job-critic.md).
/// `--critic-hidden 256,256` restores Fujimoto's.
pub const DRIVING_CRITIC_HIDDEN: [usize; 2] = [128, 128];

/// Actor learning rate of the image networks' default run (`--observation
/// image`), a tenth of Supp. Table 1's 5e-4. Adam moves every weight by
/// about its learning rate per step whatever the gradient's size, and the
/// paper CNN's first dense layer sums 1 792 inputs where the compact
/// actor's sums 27: at 5e-4 its α reached exactly 0 or 1 on 98.7–100 % of
/// the replay's states within 1 000 steps (three seeds; at 5e-5 on none),
/// where no gradient reaches it, and a pre-initialised run with 20-step
/// targets never came back in 2 000 episodes where at 5e-5 it learned
/// (docs/results/2026-12-25-actor-saturation.md). Supp. Tables 9–10 give
/// the CNN 1e-5 for imitation.
pub const IMAGE_LR_ACTOR: f32 = 5e-5;

/// Environment steps of the driving task's default run: three times the
/// paper's 50 000 (Supp. Table 1 "maximum steps"), because the default run
/// trains on augmented spawns ([`DRIVING_EGO_SPEED_JITTER_MPS`] and the two
/// after it), which take longer to
/// learn than scenario 0 as written (docs/training.md). 160 s on 2 cores
/// (docs/results/2026-12-24-main-job-critic.md).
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
    pub observation: ObsKind,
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
    /// Spawn augmentation of the training scenario (all zero: the scenario
    /// as written, the paper's protocol). A table of its own in TOML
    /// (`[augment]`), not flattened: the checkpoint's postcard encoding has no
    /// maps, and a nested struct encodes to the same bytes as its fields.
    pub augment: SpawnAugment,
    /// Replay augmentation: the probability of mirroring each sampled
    /// transition left to right before an update ([`crate::replay::mirror_rows`]; 0: off).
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
    /// Quantisation-aware training of the actor for its int8 export: every
    /// actor pass (acting, pre-initialisation, the actor loss, the target
    /// actor) computes with its weights on the export's int8 grid, the
    /// gradient straight through to the unrounded weights
    /// ([`hugdrl_nn::Net::set_int8_weights`]), and its input and hidden
    /// activations rounded to int8 grids on ranges learned from its
    /// training batches ([`hugdrl_nn::Net::set_int8_activations`]), which
    /// the export takes. The exported policy is then the network that was
    /// trained. Off by default: the paper trains in float.
    pub quant_aware: bool,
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
            observation: ObsKind::Compact,
            scenario: 0,
            proficiency: Proficiency::Proficient,
            qualification: Qualification::Qualified,
            guidance_mode: GuidanceMode::Intermittent,
            reward: training_reward(),
            augment: SpawnAugment {
                ego_speed_jitter_mps: DRIVING_EGO_SPEED_JITTER_MPS,
                traffic_speed_mps: DRIVING_TRAFFIC_SPEED_MPS,
                lane_flip: DRIVING_LANE_FLIP,
                ped_speed_jitter_mps: DRIVING_PED_SPEED_JITTER_MPS,
                ped_trigger_jitter_m: DRIVING_PED_TRIGGER_JITTER_M,
                ..SpawnAugment::default()
            },
            mirror: DRIVING_MIRROR,
            episodes: 2000,
            max_steps: DRIVING_MAX_STEPS,
            seed: 1,
            pretrain: false,
            quant_aware: false,
            checkpoint_every: 10,
            // 20-step returns: see [`DRIVING_N_STEP`].
            td3: Td3Config {
                n_step: DRIVING_N_STEP,
                gamma: DRIVING_GAMMA,
                critic_hidden: DRIVING_CRITIC_HIDDEN.to_vec(),
                ..Td3Config::default()
            },
            guidance: GuidanceConfig::default(),
            imitation: ImitationConfig::default(),
        }
    }
}

impl TrainConfig {
    /// The driving defaults with the paper's 45×80 semantic image and CNN
    /// actor, at the actor learning rate the CNN keeps learning with
    /// ([`IMAGE_LR_ACTOR`]).
    #[must_use]
    pub fn image() -> Self {
        let mut c = Self { observation: ObsKind::Image, ..Self::default() };
        c.td3.lr_actor = IMAGE_LR_ACTOR;
        c
    }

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
/// lane-centre cost τ_lane = 0.3 ([`hugdrl_sim::reward`]).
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

pub use crate::error::Invalid;

impl TrainConfig {
    /// Checks every numeric setting against the range where training can
    /// work (a discount above 1 diverges, an empty batch or a zero-width
    /// layer cannot be computed); the first one outside it.
    ///
    /// # Errors
    /// [`Invalid`] naming the field.
    pub fn validate(&self) -> Result<(), Invalid> {
        fn bad(field: &'static str, value: impl std::fmt::Display, rule: &'static str) -> Invalid {
            Invalid { field, value: value.to_string(), rule }
        }
        let unit = |field, v: f64| {
            (v.is_finite() && (0.0..=1.0).contains(&v)).then_some(()).ok_or_else(|| bad(field, v, "must be in [0, 1]"))
        };
        let nonneg = |field, v: f64| {
            (v.is_finite() && v >= 0.0).then_some(()).ok_or_else(|| bad(field, v, "must be finite and ≥ 0"))
        };
        let pos = |field, v: f64| {
            (v.is_finite() && v > 0.0).then_some(()).ok_or_else(|| bad(field, v, "must be finite and > 0"))
        };
        let at_least_1 = |field, v: u64| (v >= 1).then_some(()).ok_or_else(|| bad(field, v, "must be at least 1"));
        let t = &self.td3;
        at_least_1("episodes", self.episodes)?;
        at_least_1("max_steps", self.max_steps)?;
        unit("mirror", self.mirror)?;
        let a = &self.augment;
        unit("augment.obstacle_dropout", a.obstacle_dropout)?;
        unit("augment.lane_flip", a.lane_flip)?;
        unit("augment.kind_swap", a.kind_swap)?;
        unit("augment.ped_presence", a.ped_presence)?;
        nonneg("augment.ego_speed_jitter_mps", a.ego_speed_jitter_mps)?;
        nonneg("augment.traffic_speed_mps", a.traffic_speed_mps)?;
        nonneg("augment.ped_speed_jitter_mps", a.ped_speed_jitter_mps)?;
        nonneg("augment.ped_trigger_jitter_m", a.ped_trigger_jitter_m)?;
        nonneg("augment.position_jitter_m", a.position_jitter_m)?;
        at_least_1("td3.batch", t.batch as u64)?;
        if t.buffer < t.batch {
            return Err(bad("td3.buffer", t.buffer, "must hold at least one batch (td3.batch)"));
        }
        pos("td3.lr_actor", f64::from(t.lr_actor))?;
        pos("td3.lr_critic", f64::from(t.lr_critic))?;
        if !(t.gamma.is_finite() && t.gamma > 0.0 && t.gamma <= 1.0) {
            return Err(bad("td3.gamma", t.gamma, "must be in (0, 1]"));
        }
        if !(t.tau.is_finite() && t.tau > 0.0 && t.tau <= 1.0) {
            return Err(bad("td3.tau", t.tau, "must be in (0, 1]"));
        }
        nonneg("td3.policy_noise", f64::from(t.policy_noise))?;
        nonneg("td3.noise_clip", f64::from(t.noise_clip))?;
        at_least_1("td3.policy_delay", u64::from(t.policy_delay))?;
        at_least_1("td3.n_step", t.n_step as u64)?;
        nonneg("td3.explore_sd_start", f64::from(t.explore_sd_start))?;
        nonneg("td3.explore_sd_end", f64::from(t.explore_sd_end))?;
        unit("td3.explore_decay", f64::from(t.explore_decay))?;
        at_least_1("td3.updates_per_step", u64::from(t.updates_per_step))?;
        nonneg("td3.smooth_weight", f64::from(t.smooth_weight))?;
        nonneg("td3.smooth_sd", f64::from(t.smooth_sd))?;
        for (field, widths) in [("td3.actor_hidden", &t.actor_hidden), ("td3.critic_hidden", &t.critic_hidden)] {
            if widths.contains(&0) {
                return Err(bad(field, format!("{widths:?}"), "every hidden width must be at least 1"));
            }
        }
        let g = &self.guidance;
        unit("guidance.lambda", f64::from(g.lambda))?;
        nonneg("guidance.fixed_weight", f64::from(g.fixed_weight))?;
        if g.omega_max.is_nan() || g.omega_max <= 0.0 {
            return Err(bad("guidance.omega_max", g.omega_max, "must be > 0 (inf: no cap)"));
        }
        nonneg("guidance.q_norm", f64::from(g.q_norm))?;
        let i = &self.imitation;
        nonneg("imitation.demo_noise", f64::from(i.demo_noise))?;
        pos("imitation.lr", f64::from(i.lr))?;
        unit("imitation.dagger_beta", f64::from(i.dagger_beta))?;
        Ok(())
    }
}

#[cfg(test)]
mod validate_tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_each_bad_value_names_its_field() {
        TrainConfig::default().validate().unwrap();
        TrainConfig::pendulum().validate().unwrap();
        TrainConfig::image().validate().unwrap();
        type Case = (fn(&mut TrainConfig), &'static str);
        let cases: [Case; 10] = [
            (|c| c.td3.gamma = 2.0, "td3.gamma"),
            (|c| c.td3.buffer = 0, "td3.buffer"),
            (|c| c.td3.batch = 0, "td3.batch"),
            (|c| c.td3.lr_actor = f32::NAN, "td3.lr_actor"),
            (|c| c.max_steps = 0, "max_steps"),
            (|c| c.augment.obstacle_dropout = 2.0, "augment.obstacle_dropout"),
            (|c| c.td3.actor_hidden = vec![0], "td3.actor_hidden"),
            (|c| c.td3.tau = 0.0, "td3.tau"),
            (|c| c.guidance.omega_max = f32::NAN, "guidance.omega_max"),
            (|c| c.mirror = -0.1, "mirror"),
        ];
        for (set, field) in cases {
            let mut c = TrainConfig::default();
            set(&mut c);
            assert_eq!(c.validate().unwrap_err().field, field);
        }
        let mut c = TrainConfig::default();
        c.guidance.omega_max = f32::INFINITY;
        c.validate().unwrap();
    }
}

#[cfg(test)]
mod audit_tests {
    use super::*;
    use hugdrl_sim::{audit, oracle, scenario::Scenario, Env, SimConfig};

    /// The trainer's reward and γ never make failing the better return
    /// along a successful drive through scenario 0 (the printed reward
    /// under γ = 0.95 does from most states: `hugdrl_sim::audit`'s test).
    #[test]
    fn the_trainer_reward_never_pays_for_failing() {
        let c = TrainConfig::default();
        let sim = SimConfig { reward: c.reward, ..SimConfig::default() };
        let mut env = Env::new(Scenario::built_in(0).unwrap(), sim).unwrap();
        let a = audit::audit(&mut env, f64::from(c.td3.gamma), 0, 3, oracle::DEFAULT_BUDGET).unwrap();
        assert_eq!((a.audited, a.failure_pays), (3, 0), "{a:?}");
        assert!(a.states > 1000 && a.drive_return > a.failure_return, "{a:?}");
    }
}
