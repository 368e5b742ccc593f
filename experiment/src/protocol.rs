//! What an experiment runs: its arms (a method and its settings), the
//! cohort each arm sees, and the two presets every experiment is reported
//! under.

use hugdrl_rl::config::TrainConfig;
use hugdrl_rl::td3::{Method, OmegaVariant};
use hugdrl_sim::human::{GuidanceMode, Proficiency, Qualification};
use hugdrl_sim::reward::Shaping;
use hugdrl_sim::{ObsKind, SpawnAugment};
use serde::{Deserialize, Serialize};

/// The settings a whole experiment runs under.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Supplementary Table 1 and the Methods as printed: γ 0.95, 1-step
    /// targets, 50 000 steps, pre-initialisation, the 45×80 semantic image
    /// and the paper CNN, the reward of Eq. 14 as printed (no survival
    /// reward, the authors' weights), no spawn or replay augmentation.
    Paper,
    /// hugdrl's defaults (docs/training.md lists each deviation from the
    /// paper with its reason), with pre-initialisation as the paper's
    /// experiments use it, and the compact critics of the published cohorts
    /// (256, 256: `PROJECT_CRITIC_HIDDEN`).
    Project,
}

/// The compact critics' hidden widths under the project preset: Fujimoto's
/// 256, 256, which the published cohorts (docs/experiments/*-project) were
/// trained with. The trainer's default is 128, 128
/// ([`hugdrl_rl::config::DRIVING_CRITIC_HIDDEN`], chosen after those
/// cohorts); the preset keeps the published width so that a cohort rerun
/// from the repository gives the published runs byte for byte.
pub const PROJECT_CRITIC_HIDDEN: [usize; 2] = [256, 256];

/// Steps of one run under the paper preset (Supp. Table 1, "maximum steps").
pub const PAPER_STEPS: u64 = 50_000;

/// Steps of one run in a `--quick` experiment: enough for the replay to fill
/// and the first updates, not to learn the task (CI's form of the protocol).
pub const QUICK_STEPS: u64 = 1_000;

/// Minibatch of a `--quick` run's updates: the protocol's every step at a
/// quarter of the arithmetic (a quick run learns nothing either way).
pub const QUICK_BATCH: usize = 32;

impl Preset {
    /// The base configuration of every run.
    #[must_use]
    pub fn base(self) -> TrainConfig {
        let mut c = TrainConfig { pretrain: true, ..TrainConfig::default() };
        if self == Self::Project {
            c.td3.critic_hidden = PROJECT_CRITIC_HIDDEN.to_vec();
        }
        if self == Self::Paper {
            c.observation = ObsKind::Image;
            c.td3.gamma = 0.95;
            c.td3.n_step = 1;
            c.max_steps = PAPER_STEPS;
            c.reward = hugdrl_sim::reward::RewardConfig::default();
            c.augment = SpawnAugment::default();
            c.mirror = 0.0;
        }
        c
    }

    /// Its name in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Project => "project",
        }
    }
}

/// One arm of an experiment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arm {
    /// Short name (file names, tables).
    pub name: &'static str,
    /// The method.
    pub method: Method,
    /// ω_I's variant (Hug-DRL).
    pub omega: OmegaVariant,
    /// Whether the cohort's participants guide it (otherwise one run per
    /// participant slot without a human, as the paper's TD3 runs).
    pub guided: bool,
}

/// Experiment A (paper: Results, "Experiment A"; Methods; Fig. 3;
/// Supplementary Tables 2–3): each participant under Hug-DRL (both ω_I
/// variants), IA-RL and HI-RL, and as many TD3 runs without a human, all
/// pre-initialised, intermittent guidance, scenario 0.
pub const EXPERIMENT_A: [Arm; 5] = [
    Arm { name: "hug-drl", method: Method::HugDrl, omega: OmegaVariant::Paper, guided: true },
    Arm { name: "hug-drl-authors", method: Method::HugDrl, omega: OmegaVariant::AuthorsCode, guided: true },
    Arm { name: "ia-rl", method: Method::IaRl, omega: OmegaVariant::Paper, guided: true },
    Arm { name: "hi-rl", method: Method::HiRl, omega: OmegaVariant::Paper, guided: true },
    Arm { name: "td3", method: Method::Td3, omega: OmegaVariant::Paper, guided: false },
];

/// Experiment A's participants: licensed drivers trained on the simulator
/// for 30 minutes (Methods), so qualified and proficient.
pub const EXPERIMENT_A_PROFILE: (Proficiency, Qualification) = (Proficiency::Proficient, Qualification::Qualified);

/// The paper's cohort size for experiment A.
pub const EXPERIMENT_A_PARTICIPANTS: u32 = 10;

/// Experiment B (paper: Results, "Experiment B"; Fig. 4a–e): the same
/// participants as A guide Hug-DRL in the continuous and in the
/// intermittent mode (Methods: "The continuous guidance", "The intermittent
/// guidance"), cold-start in the Methods, pre-initialised here as in A.
pub const EXPERIMENT_B: [(Arm, GuidanceMode); 2] = [
    (
        Arm { name: "continuous", method: Method::HugDrl, omega: OmegaVariant::Paper, guided: true },
        GuidanceMode::Continuous,
    ),
    (
        Arm { name: "intermittent", method: Method::HugDrl, omega: OmegaVariant::Paper, guided: true },
        GuidanceMode::Intermittent,
    ),
];

/// Experiment C (paper: Results, "The effects of human proficiency /
/// qualification"; Fig. 4f–g; Supplementary Tables 5–6): Hug-DRL guided by
/// proficient (trained, licensed) participants, by non-proficient licensed
/// and non-proficient unlicensed ones, and TD3 without a human as the
/// reference, continuous guidance (the paper's proficient group is
/// experiment B's continuous one). The groups are different people: each
/// arm's participant k draws from its own profile, with the same run seed
/// (the same spawns and initial networks) across arms.
pub const EXPERIMENT_C: [(Arm, (Proficiency, Qualification)); 4] = [
    (
        Arm { name: "proficient", method: Method::HugDrl, omega: OmegaVariant::Paper, guided: true },
        (Proficiency::Proficient, Qualification::Qualified),
    ),
    (
        Arm { name: "non-proficient-qualified", method: Method::HugDrl, omega: OmegaVariant::Paper, guided: true },
        (Proficiency::NonProficient, Qualification::Qualified),
    ),
    (
        Arm { name: "non-proficient-unqualified", method: Method::HugDrl, omega: OmegaVariant::Paper, guided: true },
        (Proficiency::NonProficient, Qualification::Unqualified),
    ),
    (
        Arm { name: "td3", method: Method::Td3, omega: OmegaVariant::Paper, guided: false },
        (Proficiency::Proficient, Qualification::Qualified),
    ),
];

/// Experiment E (paper: Results; Methods "Experiment E"; Supplementary
/// Fig. 5): Hug-DRL with and without pre-initialisation, and with no reward
/// shaping, potential-based shaping (Eq. 19–20) or NGU novelty (Eq. 21),
/// guided by experiment A's kind of participant, intermittently. The
/// pre-initialised arm is the no-shaping arm too.
pub const EXPERIMENT_E: [(&str, bool, Shaping); 4] = [
    ("pre-initialised", true, Shaping::None),
    ("cold-start", false, Shaping::None),
    ("potential", true, Shaping::Potential),
    ("ngu", true, Shaping::Ngu),
];

/// Experiment D (paper: Results, "The improved online fine-tuning
/// performance"; Methods "Experiment D"; Fig. 5): a TD3 policy trained
/// without a human (the base, one run: [`EXPERIMENT_D_BASE`]) is fine-tuned
/// online by each participant under Hug-DRL, IA-RL and HI-RL, every arm from
/// the same base: [`FINETUNE_EPISODES`] episodes in scenario 0, the
/// participant guiding in the first 10 (`GuidanceMode::FineTuning`), the
/// agent learning at every step of all 30 as in training.
pub const EXPERIMENT_D: [Arm; 3] = [
    Arm { name: "hug-drl", method: Method::HugDrl, omega: OmegaVariant::Paper, guided: true },
    Arm { name: "ia-rl", method: Method::IaRl, omega: OmegaVariant::Paper, guided: true },
    Arm { name: "hi-rl", method: Method::HiRl, omega: OmegaVariant::Paper, guided: true },
];

/// Experiment D's base: "the initial training with the cold-start had been
/// completed by the agent under the standard DRL algorithm" (Methods), so
/// TD3 without a human and without pre-initialisation.
pub const EXPERIMENT_D_BASE: Arm = Arm { name: "base", method: Method::Td3, omega: OmegaVariant::Paper, guided: false };

/// Episodes of a fine-tuning session (Methods, "Experiment D": "set to 30
/// episodes in total"), the first `FINETUNE_GUIDED_EPISODES` guided.
pub const FINETUNE_EPISODES: u64 = 30;

/// A fine-tuning run's step limit: no limit within its 30 episodes (the
/// simulator's time limit ends each episode first).
pub const FINETUNE_MAX_STEPS: u64 = 1_000_000;

/// The paper's cohort in experiment D ("Fifteen new participants").
pub const EXPERIMENT_D_PARTICIPANTS: u32 = 15;

/// Experiment F (paper: Results; Methods "Experiment F"; Fig. 6): one
/// policy per participant and method, Hug-DRL, IA-RL, HI-RL, TD3 (trained as
/// in experiment A), Vanilla-IL (on the participant's noise-injected
/// demonstrations) and DAgger (guided by the participant), each evaluated
/// without a human in scenarios 1–5, float and int8.
pub const EXPERIMENT_F: [Arm; 6] = [
    EXPERIMENT_A[0],
    EXPERIMENT_A[2],
    EXPERIMENT_A[3],
    EXPERIMENT_A[4],
    Arm { name: "vanilla-il", method: Method::VanillaIl, omega: OmegaVariant::Paper, guided: true },
    Arm { name: "dagger", method: Method::Dagger, omega: OmegaVariant::Paper, guided: true },
];

/// Randomised spawns per scenario in a `--quick` experiment F (the full one
/// uses the evaluation's [`hugdrl_rl::eval::EVAL_EPISODES`]).
pub const QUICK_EVAL_EPISODES: u32 = 5;

/// The paper's cohort per group in experiment C (5 + 5 new participants).
pub const EXPERIMENT_C_PARTICIPANTS: u32 = 5;

/// The configuration of one run: the preset, the arm, the participant.
#[must_use]
pub fn run_config(
    preset: Preset,
    arm: &Arm,
    seed: u64,
    profile: (Proficiency, Qualification),
    quick: bool,
) -> TrainConfig {
    let mut c = preset.base();
    c.method = arm.method;
    c.guidance.omega = arm.omega;
    c.guidance_mode = GuidanceMode::Intermittent;
    (c.proficiency, c.qualification) = profile;
    c.seed = seed;
    c.scenario = 0;
    if quick {
        c.max_steps = QUICK_STEPS;
        c.imitation.demo_episodes = 2;
        c.imitation.steps = 100;
        c.td3.batch = QUICK_BATCH;
    }
    c.checkpoint_every = 10;
    c
}
