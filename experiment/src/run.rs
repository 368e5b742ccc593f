//! An experiment's runs on disk: the plan (`experiment.toml`), one
//! directory per run with its checkpoint, log and `result.toml`, shards that
//! split the runs between processes (or a Slurm array), and resuming.
//!
//! ```text
//! DIR/experiment.toml          what was asked: experiment, preset, cohort, runs
//! DIR/runs/<arm>/p<NN>/        checkpoint.bin, episodes.csv, result.toml
//! ```
//!
//! Runs are deterministic, so the merged report of any sharding equals the
//! unsharded one byte for byte.

use crate::cohort::Cohort;
use crate::protocol::{
    run_config, Arm, Preset, EXPERIMENT_A, EXPERIMENT_A_PROFILE, EXPERIMENT_B, EXPERIMENT_C, EXPERIMENT_D,
    EXPERIMENT_D_BASE, EXPERIMENT_E, EXPERIMENT_F, FINETUNE_EPISODES, FINETUNE_MAX_STEPS, QUICK_EVAL_EPISODES,
};
use crate::ExperimentError;
use hugdrl_rl::config::TrainConfig;
use hugdrl_rl::eval::{evaluate, EvalConfig, Int8Policy, EVAL_EPISODES};
use hugdrl_rl::log::EpisodeLog;
use hugdrl_rl::train::Trainer;
use hugdrl_sim::human::{GuidanceMode, FINETUNE_GUIDED_EPISODES};
use hugdrl_sim::io::write_atomic;
use hugdrl_sim::rng::Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `experiment.toml`'s format; another one is refused.
pub const FORMAT: &str = "hugdrl-experiment/1";

/// The plan of an experiment directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// [`FORMAT`].
    pub format: String,
    /// Which experiment ("a").
    pub experiment: String,
    /// The preset.
    pub preset: Preset,
    /// `--quick`.
    pub quick: bool,
    /// The cohort.
    pub cohort: Cohort,
    /// Every run, in order.
    pub runs: Vec<RunSpec>,
}

impl Plan {
    /// Every fine-tuning run starts with an empty replay buffer instead of
    /// its base's (experiment D's `--fresh-replay`).
    #[must_use]
    pub fn with_fresh_replay(mut self) -> Self {
        for r in self.runs.iter_mut().filter(|r| r.base.is_some()) {
            r.fresh_replay = true;
        }
        self
    }

    /// Every run trains its actor for the int8 export
    /// ([`TrainConfig::quant_aware`], `--quant-aware`).
    #[must_use]
    pub fn with_quant_aware(mut self) -> Self {
        for r in &mut self.runs {
            r.config.quant_aware = true;
        }
        self
    }

    /// Every run's cap on ω_I (`--omega-max`; ∞ or 0: no cap).
    #[must_use]
    pub fn with_omega_max(mut self, omega_max: f32) -> Self {
        for r in &mut self.runs {
            r.config.guidance.omega_max = omega_max;
        }
        self
    }
}

/// One training run of a plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// `<arm>/p<NN>`: its directory under `runs/`.
    pub id: String,
    /// The arm's name.
    pub arm: String,
    /// The participant's index in the cohort.
    pub participant: u32,
    /// The run whose finished checkpoint this one starts from
    /// ([`Trainer::from_base`]: experiment D's base).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<String>,
    /// A run from a base starts with an empty replay buffer instead of the
    /// base's (`--fresh-replay`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub fresh_replay: bool,
    /// Randomised spawns per test scenario (1–5) the finished policy is
    /// evaluated on, float and int8 (experiment F).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_episodes: Option<u32>,
    /// The whole configuration.
    pub config: TrainConfig,
}

/// What a finished run measured (`result.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunResult {
    /// The run's id.
    pub id: String,
    /// Episodes.
    pub episodes: u64,
    /// Environment steps.
    pub steps: u64,
    /// Mean reward per step over the whole session (Σ reward / Σ steps).
    pub mean_step_reward: f64,
    /// Mean episode length, steps.
    pub mean_length: f64,
    /// Mean episode reward over the last tenth of the episodes.
    pub asymptotic_reward: f64,
    /// Share of the guided episodes' steps with I = 1.
    pub intervention_rate: f64,
    /// Share of all the session's steps with I = 1 (the paper's
    /// "intervention rate, count by step").
    pub step_intervention_rate: f64,
    /// Share of the session's episodes with at least one take-over.
    pub episode_intervention_rate: f64,
    /// Mean reward per step in the episodes the human intervened in.
    pub guided_step_reward: f64,
    /// Mean reward per step in the episodes without an intervention.
    pub unguided_step_reward: f64,
    /// Share of the episodes with actor updates in which ω_I reached its cap
    /// (`--omega-max`; 0 without a cap).
    pub omega_cap_share: f64,
    /// Mean ω_I over the episodes with actor updates.
    pub omega_mean: f64,
    /// A fine-tuning run's two stages (experiment D).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finetune: Option<FinetuneStages>,
    /// The finished policy on the test scenarios (experiment F).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tests: Vec<ScenarioScore>,
}

/// A fine-tuning session's stages: the guided one (the first
/// `FINETUNE_GUIDED_EPISODES` episodes) and the one after, without a human
/// (the paper's Fig. 5b "fine-tuning" and "post-fine-tuning").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FinetuneStages {
    /// Mean episode reward in the guided stage.
    pub guided_episode_reward: f64,
    /// Mean episode reward after it.
    pub post_episode_reward: f64,
    /// Mean episode length in the guided stage, steps.
    pub guided_length: f64,
    /// Mean episode length after it, steps.
    pub post_length: f64,
    /// Share of the episodes after it that reached the finish line.
    pub post_success: f64,
}

/// A policy on one test scenario (experiment F), no human, the paper's 50 Hz.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioScore {
    /// The scenario (1–5).
    pub scenario: usize,
    /// The float policy's success rate in [0, 1].
    pub success: f64,
    /// The int8 policy's (firmware-core's inference of the exported blob).
    pub int8_success: f64,
    /// The float policy's mean |yaw rate|, rad/s.
    pub yaw_rate_rps: f64,
    /// The float policy's mean |lateral acceleration|, m/s².
    pub lat_acc_mps2: f64,
}

/// A slice of a plan's runs: run k belongs to shard k mod count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// 0 ≤ index < count.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
}

impl Shard {
    /// All runs.
    pub const ALL: Self = Self { index: 0, count: 1 };

    /// `i/n` (0-based i).
    ///
    /// # Errors
    /// Not two numbers, n = 0, or i ≥ n.
    pub fn parse(s: &str) -> Result<Self, ExperimentError> {
        let bad = || ExperimentError::Shard(s.to_string());
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    /// From Slurm's job array: `SLURM_ARRAY_TASK_ID` (0-based, as the
    /// shipped sbatch asks) and `SLURM_ARRAY_TASK_COUNT`; `None` outside one.
    ///
    /// # Errors
    /// Values that do not form a shard.
    pub fn from_slurm() -> Result<Option<Self>, ExperimentError> {
        match (std::env::var("SLURM_ARRAY_TASK_ID"), std::env::var("SLURM_ARRAY_TASK_COUNT")) {
            (Ok(i), Ok(n)) => Self::parse(&format!("{i}/{n}")).map(Some),
            _ => Ok(None),
        }
    }

    fn owns(self, k: usize) -> bool {
        k % self.count == self.index
    }
}

/// A plan: every arm's run for every participant, arm i's configuration
/// adjusted by `set(i, …)`.
fn plan_of(
    experiment: &str,
    cohort: Cohort,
    (preset, quick): (Preset, bool),
    arms: &[Arm],
    set: impl Fn(usize, &mut TrainConfig),
) -> Plan {
    let mut runs = Vec::new();
    for (i, arm) in arms.iter().enumerate() {
        for p in &cohort.participants {
            let mut spec = run_spec(arm, p.index, p.seed, preset, quick);
            set(i, &mut spec.config);
            runs.push(spec);
        }
    }
    Plan { format: FORMAT.into(), experiment: experiment.into(), preset, quick, cohort, runs }
}

/// The plan of experiment A for a cohort.
#[must_use]
pub fn plan_a(cohort: Cohort, preset: Preset, quick: bool) -> Plan {
    plan_of("a", cohort, (preset, quick), &EXPERIMENT_A, |_, _| {})
}

/// The plan of experiment B for a cohort: each participant guides Hug-DRL
/// in the continuous and in the intermittent mode.
#[must_use]
pub fn plan_b(cohort: Cohort, preset: Preset, quick: bool) -> Plan {
    let arms = EXPERIMENT_B.map(|(arm, _)| arm);
    plan_of("b", cohort, (preset, quick), &arms, |i, c| c.guidance_mode = EXPERIMENT_B[i].1)
}

/// The plan of experiment C for a cohort (one participant slot per arm and
/// index; see [`EXPERIMENT_C`]).
#[must_use]
pub fn plan_c(cohort: Cohort, preset: Preset, quick: bool) -> Plan {
    let arms = EXPERIMENT_C.map(|(arm, _)| arm);
    plan_of("c", cohort, (preset, quick), &arms, |i, c| {
        (c.proficiency, c.qualification) = EXPERIMENT_C[i].1;
        c.guidance_mode = hugdrl_sim::human::GuidanceMode::Continuous;
    })
}

/// The plan of experiment E for a cohort (see [`EXPERIMENT_E`]).
#[must_use]
pub fn plan_e(cohort: Cohort, preset: Preset, quick: bool) -> Plan {
    let arms = EXPERIMENT_E.map(|(name, _, _)| Arm { name, ..EXPERIMENT_A[0] });
    plan_of("e", cohort, (preset, quick), &arms, |i, c| {
        (_, c.pretrain, c.reward.shaping) = EXPERIMENT_E[i];
    })
}

/// The plan of experiment D for a cohort: the TD3 base first (run 0, seeded
/// from the cohort seed), then each participant fine-tuning it under each
/// arm of [`EXPERIMENT_D`] for [`FINETUNE_EPISODES`] episodes (a `--quick`
/// plan: 12, two after the guided stage).
#[must_use]
pub fn plan_d(cohort: Cohort, preset: Preset, quick: bool) -> Plan {
    let base_seed = Rng::substream(cohort.seed, 0x4241_5345).next_u64();
    let mut base = run_spec(&EXPERIMENT_D_BASE, 0, base_seed, preset, quick);
    base.config.pretrain = false;
    let mut plan = plan_of("d", cohort, (preset, quick), &EXPERIMENT_D, |_, c| {
        c.pretrain = false;
        c.guidance_mode = GuidanceMode::FineTuning;
        c.episodes = if quick { FINETUNE_GUIDED_EPISODES + 2 } else { FINETUNE_EPISODES };
        c.max_steps = FINETUNE_MAX_STEPS;
    });
    for r in &mut plan.runs {
        r.base = Some(base.id.clone());
    }
    plan.runs.insert(0, base);
    plan
}

/// The plan of experiment F for a cohort: each participant's policy under
/// each method of [`EXPERIMENT_F`], trained as in experiment A (the DRL
/// arms' runs are experiment A's: [`adopt`] takes them from its directory),
/// then tested on scenarios 1–5.
#[must_use]
pub fn plan_f(cohort: Cohort, preset: Preset, quick: bool) -> Plan {
    let mut plan = plan_of("f", cohort, (preset, quick), &EXPERIMENT_F, |_, _| {});
    for r in &mut plan.runs {
        r.eval_episodes = Some(if quick { QUICK_EVAL_EPISODES } else { EVAL_EPISODES });
    }
    plan
}

fn run_spec(arm: &Arm, participant: u32, seed: u64, preset: Preset, quick: bool) -> RunSpec {
    RunSpec {
        id: format!("{}/p{participant:02}", arm.name),
        arm: arm.name.into(),
        participant,
        base: None,
        fresh_replay: false,
        eval_episodes: None,
        config: run_config(preset, arm, seed, EXPERIMENT_A_PROFILE, quick),
    }
}

/// Where a run lives.
#[must_use]
pub fn run_dir(dir: &Path, id: &str) -> PathBuf {
    dir.join("runs").join(id)
}

fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ExperimentError> {
    parse_toml(path, &read_text(path)?)
}

fn read_text(path: &Path) -> Result<String, ExperimentError> {
    std::fs::read_to_string(path).map_err(|source| ExperimentError::Io {
        what: "reading",
        path: path.to_path_buf(),
        source,
    })
}

fn parse_toml<T: serde::de::DeserializeOwned>(path: &Path, text: &str) -> Result<T, ExperimentError> {
    toml::from_str(text).map_err(|e| ExperimentError::Toml {
        path: path.to_path_buf(),
        line: e.span().map_or(0, |s| text[..s.start.min(text.len())].matches('\n').count() + 1),
        message: e.message().to_string(),
    })
}

/// An `experiment.toml`, refused when it is of another format (checked
/// before parsing, so another version's fields give this error, not a
/// parser's).
fn read_plan(path: &Path) -> Result<Plan, ExperimentError> {
    let text = read_text(path)?;
    let format = text.lines().find_map(|l| l.strip_prefix("format = ")).unwrap_or("").trim_matches('"');
    if format != FORMAT {
        return Err(ExperimentError::Format { path: path.to_path_buf(), found: format.to_string() });
    }
    parse_toml(path, &text)
}

/// Writes `plan` to `DIR/experiment.toml`, or checks that the one there is
/// the same (a shard, a resume); a directory of another format or plan is
/// refused, so no report mixes two.
///
/// # Errors
/// I/O, or a different plan in `dir`.
pub fn prepare(dir: &Path, plan: &Plan) -> Result<(), ExperimentError> {
    let path = dir.join("experiment.toml");
    if path.exists() {
        if &read_plan(&path)? != plan {
            return Err(ExperimentError::OtherPlan(path));
        }
        return Ok(());
    }
    std::fs::create_dir_all(dir).map_err(|source| ExperimentError::Io {
        what: "creating",
        path: dir.into(),
        source,
    })?;
    write_atomic(&path, toml::to_string(plan)?.as_bytes())?;
    Ok(())
}

/// Runs the shard's runs that have no `result.toml` yet (a run interrupted
/// mid-way resumes from its checkpoint), calling `progress(done, total,
/// run, steps)` as it goes.
///
/// # Errors
/// A run's training or I/O failure, naming the run.
pub fn execute(
    dir: &Path,
    plan: &Plan,
    shard: Shard,
    progress: &mut dyn FnMut(usize, usize, &RunSpec, u64),
) -> Result<(), ExperimentError> {
    let mine: Vec<&RunSpec> = plan.runs.iter().enumerate().filter(|(k, _)| shard.owns(*k)).map(|(_, r)| r).collect();
    for (done, spec) in mine.iter().enumerate() {
        let rd = run_dir(dir, &spec.id);
        if rd.join("result.toml").exists() {
            progress(done + 1, mine.len(), spec, spec.config.max_steps);
            continue;
        }
        let fail =
            |source: hugdrl_rl::error::RlError| ExperimentError::Run { id: spec.id.clone(), source: Box::new(source) };
        std::fs::create_dir_all(&rd).map_err(|source| ExperimentError::Io {
            what: "creating",
            path: rd.clone(),
            source,
        })?;
        let ckpt = rd.join("checkpoint.bin");
        let device = candle_core::Device::Cpu;
        let mut t = if ckpt.exists() {
            let t = Trainer::resume(&ckpt, &device).map_err(fail)?;
            if t.state.config != spec.config {
                return Err(ExperimentError::OtherPlan(ckpt));
            }
            t
        } else if let Some(base) = &spec.base {
            wait_for_base(dir, base, shard);
            let path = run_dir(dir, base).join("checkpoint.bin");
            let state = hugdrl_rl::checkpoint::load_checkpoint(&path).map_err(|e| fail(e.into()))?;
            Trainer::from_base(&state, spec.config.clone(), !spec.fresh_replay, &device).map_err(fail)?
        } else {
            Trainer::new(spec.config.clone(), &device).map_err(fail)?
        };
        t.set_checkpoint(ckpt);
        t.run(&mut |st| progress(done, mine.len(), spec, st.steps)).map_err(fail)?;
        hugdrl_rl::job::write_log(&rd.join("episodes.csv"), &t.state.log).map_err(fail)?;
        let mut result = measure(&spec.id, &t.state.log, spec.config.guidance.omega_max);
        if spec.base.is_some() {
            result.finetune = Some(stages(&t.state.log));
        }
        if let Some(episodes) = spec.eval_episodes {
            result.tests = test_policy(&t, episodes, &rd).map_err(fail)?;
        }
        write_atomic(&rd.join("result.toml"), toml::to_string(&result)?.as_bytes())?;
        progress(done + 1, mine.len(), spec, t.state.steps);
    }
    Ok(())
}

/// Waits for `base`'s result when another shard trains it (a Slurm array's
/// tasks start together); an unsharded run trains its base first and never
/// waits.
fn wait_for_base(dir: &Path, base: &str, shard: Shard) {
    let done = run_dir(dir, base).join("result.toml");
    if !done.exists() {
        eprintln!(
            "{}: waiting for {base}, which shard 0/{} trains (start it, or stop this one and run unsharded)",
            dir.display(),
            shard.count
        );
    }
    while !done.exists() {
        std::thread::sleep(std::time::Duration::from_secs(BASE_POLL_S));
    }
}

/// How often a shard waiting for its base run looks for it, s.
const BASE_POLL_S: u64 = 10;

/// A fine-tuning log's two stages.
#[must_use]
pub fn stages(log: &[EpisodeLog]) -> FinetuneStages {
    let (guided, post): (Vec<&EpisodeLog>, Vec<&EpisodeLog>) =
        log.iter().partition(|l| l.episode < FINETUNE_GUIDED_EPISODES);
    let mean = |eps: &[&EpisodeLog], f: fn(&EpisodeLog) -> f64| {
        if eps.is_empty() {
            f64::NAN
        } else {
            eps.iter().map(|l| f(l)).sum::<f64>() / eps.len() as f64
        }
    };
    FinetuneStages {
        guided_episode_reward: mean(&guided, |l| l.metrics.reward),
        post_episode_reward: mean(&post, |l| l.metrics.reward),
        guided_length: mean(&guided, |l| f64::from(l.metrics.length)),
        post_length: mean(&post, |l| f64::from(l.metrics.length)),
        post_success: mean(&post, |l| f64::from(u8::from(l.metrics.success))),
    }
}

/// Exports the run's policy to int8 (`policy.hgdl` in `rd`) and evaluates
/// the float and the int8 policy on scenarios 1–5, `episodes` spawns each.
fn test_policy(t: &Trainer, episodes: u32, rd: &Path) -> Result<Vec<ScenarioScore>, hugdrl_rl::error::RlError> {
    let net = t.float_policy();
    let (blob, _) = hugdrl_rl::job::export(&net, &t.state, &rd.join("policy.hgdl"))?;
    let cfg = EvalConfig { episodes, ..EvalConfig::default() };
    let float = evaluate(&mut net.clone(), t.state.config.observation, &cfg)?;
    let int8 = evaluate(&mut Int8Policy::new(&blob)?, t.state.config.observation, &cfg)?;
    Ok(float
        .iter()
        .zip(&int8)
        .map(|(f, q)| ScenarioScore {
            scenario: f.scenario,
            success: f.success_rate(),
            int8_success: q.success_rate(),
            yaw_rate_rps: f.mean_abs_yaw_rate_rps,
            lat_acc_mps2: f.mean_abs_lat_acc_mps2,
        })
        .collect())
}

/// Copies into `dir` the finished runs of the experiment in `from` whose
/// configuration equals one of `plan`'s runs (experiment F's DRL arms are
/// experiment A's runs), so they are evaluated instead of trained again;
/// runs `dir` already has are left alone. Gives back the ids taken.
///
/// # Errors
/// No or another format of plan in `from`, I/O.
pub fn adopt(dir: &Path, plan: &Plan, from: &Path) -> Result<Vec<String>, ExperimentError> {
    let path = from.join("experiment.toml");
    if !path.exists() {
        return Err(ExperimentError::NoPlan(from.to_path_buf()));
    }
    let theirs = read_plan(&path)?;
    let mut taken = Vec::new();
    for spec in &plan.runs {
        let rd = run_dir(dir, &spec.id);
        if rd.join("checkpoint.bin").exists() {
            continue;
        }
        let same = |r: &&RunSpec| r.config == spec.config && r.base == spec.base && r.fresh_replay == spec.fresh_replay;
        let Some(src) = theirs.runs.iter().find(same) else { continue };
        let sd = run_dir(from, &src.id);
        if !sd.join("result.toml").exists() {
            continue;
        }
        std::fs::create_dir_all(&rd).map_err(|source| ExperimentError::Io {
            what: "creating",
            path: rd.clone(),
            source,
        })?;
        let ckpt = std::fs::read(sd.join("checkpoint.bin")).map_err(|source| ExperimentError::Io {
            what: "reading",
            path: sd.join("checkpoint.bin"),
            source,
        })?;
        write_atomic(&rd.join("checkpoint.bin"), &ckpt)?;
        taken.push(spec.id.clone());
    }
    Ok(taken)
}

/// The paper's training metrics of one run's log.
#[must_use]
pub fn measure(id: &str, log: &[EpisodeLog], omega_cap: f32) -> RunResult {
    let steps: f64 = log.iter().map(|l| f64::from(l.metrics.length)).sum();
    let reward: f64 = log.iter().map(|l| l.metrics.reward).sum();
    let tail = &log[log.len() - log.len().div_ceil(10).min(log.len())..];
    let mean = |v: &mut dyn Iterator<Item = f64>| {
        let (s, n) = v.fold((0.0, 0_usize), |(s, n), x| (s + x, n + 1));
        if n > 0 {
            s / n as f64
        } else {
            f64::NAN
        }
    };
    let guided: Vec<&EpisodeLog> = log.iter().filter(|l| l.human_available).collect();
    let guided_steps: f64 = guided.iter().map(|l| f64::from(l.metrics.length)).sum();
    let human_steps: f64 = guided.iter().map(|l| f64::from(l.metrics.human_steps)).sum();
    let updated: Vec<&EpisodeLog> = log.iter().filter(|l| l.omega_max > 0.0).collect();
    let step_reward = |eps: &mut dyn Iterator<Item = &EpisodeLog>| {
        let (r, n) = eps.fold((0.0, 0.0), |(r, n), l| (r + l.metrics.reward, n + f64::from(l.metrics.length)));
        if n > 0.0 {
            r / n
        } else {
            f64::NAN
        }
    };
    let all_human: f64 = log.iter().map(|l| f64::from(l.metrics.human_steps)).sum();
    RunResult {
        id: id.into(),
        episodes: log.len() as u64,
        steps: steps as u64,
        mean_step_reward: reward / steps.max(1.0),
        mean_length: steps / (log.len().max(1) as f64),
        asymptotic_reward: mean(&mut tail.iter().map(|l| l.metrics.reward)),
        intervention_rate: if guided_steps > 0.0 { human_steps / guided_steps } else { 0.0 },
        step_intervention_rate: all_human / steps.max(1.0),
        episode_intervention_rate: log.iter().filter(|l| l.metrics.human_steps > 0).count() as f64
            / log.len().max(1) as f64,
        guided_step_reward: step_reward(&mut log.iter().filter(|l| l.metrics.human_steps > 0)),
        unguided_step_reward: step_reward(&mut log.iter().filter(|l| l.metrics.human_steps == 0)),
        omega_cap_share: if omega_cap > 0.0 && omega_cap.is_finite() && !updated.is_empty() {
            updated.iter().filter(|l| l.omega_max >= omega_cap * (1.0 - 1e-6)).count() as f64 / updated.len() as f64
        } else {
            0.0
        },
        omega_mean: mean(&mut updated.iter().map(|l| f64::from(l.omega_mean))),
        finetune: None,
        tests: Vec::new(),
    }
}

/// The results of every run of `dir`'s plan, or the ids of those missing.
///
/// # Errors
/// No or another plan, unreadable results, or missing runs (listed).
pub fn collect(dir: &Path) -> Result<(Plan, Vec<RunResult>), ExperimentError> {
    let path = dir.join("experiment.toml");
    if !path.exists() {
        return Err(ExperimentError::NoPlan(dir.to_path_buf()));
    }
    let plan = read_plan(&path)?;
    let missing: Vec<String> =
        plan.runs.iter().filter(|r| !run_dir(dir, &r.id).join("result.toml").exists()).map(|r| r.id.clone()).collect();
    if !missing.is_empty() {
        return Err(ExperimentError::Missing { dir: dir.to_path_buf(), runs: missing, total: plan.runs.len() });
    }
    let results =
        plan.runs.iter().map(|r| read_toml(&run_dir(dir, &r.id).join("result.toml"))).collect::<Result<_, _>>()?;
    Ok((plan, results))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::EXPERIMENT_A_PROFILE;
    use hugdrl_rl::td3::Method;

    fn tmp(name: &str) -> PathBuf {
        let d = hugdrl_sim::io::scratch_dir(&format!("exp-{name}")).expect("scratch dir");
        std::fs::remove_dir(&d).expect("empty");
        d
    }

    fn plan(n: u32, seed: u64) -> Plan {
        plan_a(Cohort::draw(n, seed, EXPERIMENT_A_PROFILE).unwrap(), Preset::Project, true)
    }

    #[test]
    fn a_cohort_is_reproducible_and_serves_every_arm() {
        let p = plan(3, 7);
        assert_eq!(p, plan(3, 7));
        assert_ne!(p.cohort, plan(3, 8).cohort);
        assert_eq!(p.runs.len(), 3 * EXPERIMENT_A.len());
        // The same participant (the same run seed) under each arm.
        for k in 0..3 {
            let seeds: Vec<u64> = p.runs.iter().filter(|r| r.participant == k).map(|r| r.config.seed).collect();
            assert!(seeds.windows(2).all(|w| w[0] == w[1]), "{seeds:?}");
        }
        assert!(matches!(Cohort::draw(0, 1, EXPERIMENT_A_PROFILE), Err(ExperimentError::EmptyCohort)));
    }

    #[test]
    fn experiment_d_fine_tunes_one_base_under_every_arm() {
        let p = plan_d(Cohort::draw(3, 2, EXPERIMENT_A_PROFILE).unwrap(), Preset::Project, false);
        let (base, tuned) = p.runs.split_first().unwrap();
        assert_eq!((base.id.as_str(), base.base.as_deref(), base.config.method), ("base/p00", None, Method::Td3));
        assert!(!base.config.pretrain, "a standard-DRL base: no human data");
        assert_eq!(tuned.len(), 3 * EXPERIMENT_D.len());
        for r in tuned {
            assert_eq!(r.base.as_deref(), Some("base/p00"));
            assert_eq!(r.config.td3, base.config.td3, "the base's networks fit every arm");
            assert_eq!(r.config.guidance_mode, GuidanceMode::FineTuning);
            assert_eq!((r.config.episodes, r.config.pretrain), (FINETUNE_EPISODES, false));
        }
        // The same participant under each arm.
        for k in 0..3 {
            let seeds: Vec<u64> = tuned.iter().filter(|r| r.participant == k).map(|r| r.config.seed).collect();
            assert!(seeds.len() == 3 && seeds.windows(2).all(|w| w[0] == w[1]), "{seeds:?}");
        }
        assert!(p.runs.iter().all(|r| !r.fresh_replay));
        let fresh = p.clone().with_fresh_replay();
        assert!(!fresh.runs[0].fresh_replay && fresh.runs[1..].iter().all(|r| r.fresh_replay));
    }

    #[test]
    fn experiment_f_tests_the_runs_of_experiment_a() {
        let cohort = Cohort::draw(2, 4, EXPERIMENT_A_PROFILE).unwrap();
        let (a, f) = (plan_a(cohort.clone(), Preset::Project, true), plan_f(cohort, Preset::Project, true));
        assert_eq!(f.runs.len(), 2 * EXPERIMENT_F.len());
        assert!(f.runs.iter().all(|r| r.eval_episodes == Some(QUICK_EVAL_EPISODES)));
        let shared = f.runs.iter().filter(|r| a.runs.iter().any(|x| x.config == r.config)).count();
        assert_eq!(shared, 2 * 4, "Hug-DRL, IA-RL, HI-RL and TD3 are A's runs");
        // adopt() takes the finished ones only.
        let (da, df) = (tmp("adopt-a"), tmp("adopt-f"));
        prepare(&da, &a).unwrap();
        prepare(&df, &f).unwrap();
        for (k, id) in ["hug-drl/p00", "td3/p01"].iter().enumerate() {
            std::fs::create_dir_all(run_dir(&da, id)).unwrap();
            std::fs::write(run_dir(&da, id).join("checkpoint.bin"), format!("ckpt {k}")).unwrap();
        }
        std::fs::write(run_dir(&da, "hug-drl/p00").join("result.toml"), "").unwrap();
        assert_eq!(adopt(&df, &f, &da).unwrap(), vec!["hug-drl/p00".to_string()]);
        assert_eq!(std::fs::read(run_dir(&df, "hug-drl/p00").join("checkpoint.bin")).unwrap(), b"ckpt 0");
        assert!(adopt(&df, &f, &da).unwrap().is_empty(), "a run the directory has is left alone");
        assert!(matches!(adopt(&df, &f, &tmp("adopt-none")), Err(ExperimentError::NoPlan(_))));
        std::fs::remove_dir_all(da).unwrap();
        std::fs::remove_dir_all(df).unwrap();
    }

    #[test]
    fn shards_split_the_runs_without_overlap() {
        assert_eq!(Shard::parse("1/3").unwrap(), Shard { index: 1, count: 3 });
        for bad in ["3/3", "1/0", "x/2", "2"] {
            assert!(matches!(Shard::parse(bad), Err(ExperimentError::Shard(_))), "{bad}");
        }
        let shards = [Shard { index: 0, count: 3 }, Shard { index: 1, count: 3 }, Shard { index: 2, count: 3 }];
        for k in 0..10 {
            assert_eq!(shards.iter().filter(|s| s.owns(k)).count(), 1);
        }
    }

    #[test]
    fn a_directory_keeps_its_plan() {
        let dir = tmp("plan");
        prepare(&dir, &plan(2, 1)).unwrap();
        prepare(&dir, &plan(2, 1)).expect("the same plan again: a shard or a resume");
        assert!(matches!(prepare(&dir, &plan(3, 1)), Err(ExperimentError::OtherPlan(_))));
        assert!(matches!(prepare(&dir, &plan(2, 1).with_omega_max(5.0)), Err(ExperimentError::OtherPlan(_))));
        let uncapped = tmp("uncapped");
        prepare(&uncapped, &plan(2, 1).with_omega_max(f32::INFINITY)).unwrap();
        prepare(&uncapped, &plan(2, 1).with_omega_max(f32::INFINITY)).expect("∞ reads back as ∞");
        std::fs::remove_dir_all(uncapped).unwrap();
        let text = std::fs::read_to_string(dir.join("experiment.toml")).unwrap();
        std::fs::write(dir.join("experiment.toml"), text.replace(FORMAT, "hugdrl-experiment/0")).unwrap();
        assert!(matches!(prepare(&dir, &plan(2, 1)), Err(ExperimentError::Format { .. })));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_report_of_missing_runs_names_them() {
        let dir = tmp("missing");
        assert!(matches!(collect(&dir), Err(ExperimentError::NoPlan(_))));
        let p = plan(1, 1);
        prepare(&dir, &p).unwrap();
        let id = &p.runs[0].id;
        std::fs::create_dir_all(run_dir(&dir, id)).unwrap();
        let r = measure(id, &[], 20.0);
        std::fs::write(run_dir(&dir, id).join("result.toml"), toml::to_string(&r).unwrap()).unwrap();
        match collect(&dir) {
            Err(ExperimentError::Missing { runs, total, .. }) => {
                assert_eq!(total, EXPERIMENT_A.len());
                assert_eq!(runs.len(), EXPERIMENT_A.len() - 1);
                assert!(!runs.contains(id));
            }
            other => panic!("{other:?}"),
        }
        std::fs::remove_dir_all(dir).unwrap();
    }
}
