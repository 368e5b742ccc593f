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
    run_config, Arm, Preset, EXPERIMENT_A, EXPERIMENT_A_PROFILE, EXPERIMENT_B, EXPERIMENT_C, EXPERIMENT_E,
};
use crate::ExperimentError;
use hugdrl_rl::config::TrainConfig;
use hugdrl_rl::log::EpisodeLog;
use hugdrl_rl::train::Trainer;
use hugdrl_sim::io::write_atomic;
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

fn run_spec(arm: &Arm, participant: u32, seed: u64, preset: Preset, quick: bool) -> RunSpec {
    RunSpec {
        id: format!("{}/p{participant:02}", arm.name),
        arm: arm.name.into(),
        participant,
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
        } else {
            Trainer::new(spec.config.clone(), &device).map_err(fail)?
        };
        t.set_checkpoint(ckpt);
        t.run(&mut |st| progress(done, mine.len(), spec, st.steps)).map_err(fail)?;
        hugdrl_rl::job::write_log(&rd.join("episodes.csv"), &t.state.log).map_err(fail)?;
        let result = measure(&spec.id, &t.state.log, spec.config.guidance.omega_max);
        write_atomic(&rd.join("result.toml"), toml::to_string(&result)?.as_bytes())?;
        progress(done + 1, mine.len(), spec, t.state.steps);
    }
    Ok(())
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

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hugdrl-exp-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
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
