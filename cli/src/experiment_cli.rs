//! `hugdrl experiment a | report`.

use anyhow::Result;
use clap::{Args, Subcommand};
use hugdrl_experiment::cohort::Cohort;
use hugdrl_experiment::protocol::{Preset, EXPERIMENT_A_PARTICIPANTS, EXPERIMENT_A_PROFILE};
use hugdrl_experiment::run::{execute, plan_a, prepare, Shard};
use std::path::PathBuf;

/// Participants of a `--quick` cohort.
const QUICK_PARTICIPANTS: u32 = 2;

#[derive(Subcommand)]
pub enum ExperimentCommand {
    /// Experiment A: Hug-DRL (both ω_I variants), IA-RL and HI-RL with each
    /// participant, and TD3 without a human, pre-initialised, in scenario 0;
    /// ANOVA over the arms (paper: Fig. 3, Supplementary Tables 2–3).
    ///
    /// Example: hugdrl experiment a --quick --out out/exp-a
    A(RunArgs),
    /// Merges the runs in DIR (every shard's) into report.md, runs.csv and
    /// reward.png; says which runs are missing.
    Report {
        /// The experiment directory.
        dir: PathBuf,
    },
}

#[derive(Args)]
pub struct RunArgs {
    /// Output directory (experiment.toml, runs/, report.md).
    #[arg(long, default_value = "out/experiment-a")]
    out: PathBuf,
    /// Participants in the cohort (default: the paper's 10; 2 with --quick).
    #[arg(long)]
    participants: Option<u32>,
    /// Seed of the cohort (the participants' parameters and run seeds).
    #[arg(long, default_value_t = 1)]
    cohort_seed: u64,
    /// Settings of every run.
    #[arg(long, value_enum, default_value_t = Preset::Project)]
    preset: Preset,
    /// A small cohort and short runs: the protocol end to end, not a result.
    #[arg(long)]
    quick: bool,
    /// Run only shard i of n (0-based; also read from SLURM_ARRAY_TASK_ID and
    /// SLURM_ARRAY_TASK_COUNT). Without it: every run, then the report.
    #[arg(long)]
    shard: Option<String>,
}

pub fn run(cmd: ExperimentCommand) -> Result<()> {
    match cmd {
        ExperimentCommand::A(a) => {
            let n = a.participants.unwrap_or(if a.quick { QUICK_PARTICIPANTS } else { EXPERIMENT_A_PARTICIPANTS });
            let cohort = Cohort::draw(n, a.cohort_seed, EXPERIMENT_A_PROFILE)?;
            let plan = plan_a(cohort, a.preset, a.quick);
            let shard = match &a.shard {
                Some(s) => Some(Shard::parse(s)?),
                None => Shard::from_slurm()?,
            };
            prepare(&a.out, &plan)?;
            hugdrl_rl::train::set_tensor_threads(&plan.runs[0].config, 0);
            let bar = indicatif::ProgressBar::new(plan.runs.len() as u64);
            bar.set_style(indicatif::ProgressStyle::with_template(
                "{elapsed_precise} {bar:30} {pos}/{len} runs, ETA {eta} {msg}",
            )?);
            execute(&a.out, &plan, shard.unwrap_or(Shard::ALL), &mut |done, total, spec, steps| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
                bar.set_message(format!("{}: {steps}/{} steps", spec.id, spec.config.max_steps));
            })?;
            bar.finish_and_clear();
            match shard {
                Some(s) if s.count > 1 => println!(
                    "shard {}/{} done in {}; `hugdrl experiment report {}` merges the shards",
                    s.index,
                    s.count,
                    a.out.display(),
                    a.out.display()
                ),
                _ => print!("{}", hugdrl_experiment::report::write_report(&a.out)?),
            }
        }
        ExperimentCommand::Report { dir } => print!("{}", hugdrl_experiment::report::write_report(&dir)?),
    }
    Ok(())
}
