//! `hugdrl experiment a | b | c | d | e | f | report`.

use anyhow::Result;
use clap::{Args, Subcommand};
use hugdrl_experiment::cohort::Cohort;
use hugdrl_experiment::protocol::{
    Preset, EXPERIMENT_A_PARTICIPANTS, EXPERIMENT_A_PROFILE, EXPERIMENT_C_PARTICIPANTS, EXPERIMENT_D_PARTICIPANTS,
};
use hugdrl_experiment::run::{adopt, execute, plan_a, plan_b, plan_c, plan_d, plan_e, plan_f, prepare, Plan, Shard};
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
    /// Experiment B: each participant guides Hug-DRL in the continuous and in
    /// the intermittent mode; intervention rates and the guided, non-guided
    /// and overall rewards, Mann-Whitney U (paper: Fig. 4a–e).
    ///
    /// Example: hugdrl experiment b --quick --out out/exp-b
    B(RunArgs),
    /// Experiment C: Hug-DRL guided by proficient, non-proficient licensed and
    /// non-proficient unlicensed participants, TD3 as the reference; section
    /// rewards, Mann-Whitney U and Kruskal-Wallis (paper: Fig. 4f–g).
    ///
    /// Example: hugdrl experiment c --quick --out out/exp-c
    C(RunArgs),
    /// Experiment D: a TD3 policy trained without a human, fine-tuned online
    /// by each participant under Hug-DRL, IA-RL and HI-RL (10 guided
    /// episodes, then 20 without); paired t-tests (paper: Fig. 5).
    ///
    /// Example: hugdrl experiment d --quick --out out/exp-d
    D(RunArgs),
    /// Experiment E: Hug-DRL with and without pre-initialisation (paired
    /// t-test) and under no, potential-based or NGU reward shaping (ANOVA)
    /// (paper: Supplementary Fig. 5).
    ///
    /// Example: hugdrl experiment e --quick --out out/exp-e
    E(RunArgs),
    /// Experiment F: each participant's policy under Hug-DRL, IA-RL, HI-RL,
    /// TD3, Vanilla-IL and DAgger on the test scenarios 1–5, float and int8;
    /// success heat map, dynamics in scenario 1 (paper: Fig. 6).
    ///
    /// Example: hugdrl experiment f --quick --out out/exp-f --from out/exp-a
    F(RunArgs),
    /// Merges the runs in DIR (every shard's) into report.md, runs.csv and
    /// reward.png; says which runs are missing.
    Report {
        /// The experiment directory.
        dir: PathBuf,
    },
}

#[derive(Args)]
pub struct RunArgs {
    /// Output directory (experiment.toml, runs/, report.md) [default:
    /// out/experiment-a, -b, …, -f].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Participants in the cohort, per group in C (default: the paper's: 10
    /// in A, B and F, 5 in C and E, 15 in D; 2 with --quick).
    #[arg(long)]
    participants: Option<u32>,
    /// Seed of the cohort (the participants' parameters and run seeds).
    #[arg(long, default_value_t = 1)]
    cohort_seed: u64,
    /// Settings of every run.
    #[arg(long, value_enum, default_value_t = Preset::Project)]
    preset: Preset,
    /// ω_I's cap in every run (`inf`: none) [default: the trainer's, 20].
    #[arg(long)]
    omega_max: Option<f32>,
    /// Quantisation-aware training in every run: each actor computes with
    /// its weights and activations on the int8 export's grids (`hugdrl
    /// train --quant-aware`).
    #[arg(long)]
    quant_aware: bool,
    /// A small cohort and short runs: the protocol end to end, not a result.
    #[arg(long)]
    quick: bool,
    /// Run only shard i of n (0-based; also read from SLURM_ARRAY_TASK_ID and
    /// SLURM_ARRAY_TASK_COUNT). Without it: every run, then the report.
    #[arg(long)]
    shard: Option<String>,
    /// Take the finished runs of another experiment's directory whose
    /// settings equal this plan's runs instead of training them again
    /// (F's DRL arms are A's runs: `--from out/experiment-a`).
    #[arg(long)]
    from: Option<PathBuf>,
    /// Experiment D: fine-tune on an empty replay buffer, the session's own
    /// transitions alone, instead of the base's (the default keeps it).
    #[arg(long)]
    fresh_replay: bool,
}

pub fn run(cmd: ExperimentCommand) -> Result<()> {
    match cmd {
        ExperimentCommand::A(a) => start(&a, "a", plan_a)?,
        ExperimentCommand::B(a) => start(&a, "b", plan_b)?,
        ExperimentCommand::C(a) => start(&a, "c", plan_c)?,
        ExperimentCommand::D(a) => start(&a, "d", plan_d)?,
        ExperimentCommand::E(a) => start(&a, "e", plan_e)?,
        ExperimentCommand::F(a) => start(&a, "f", plan_f)?,
        ExperimentCommand::Report { dir } => print!("{}", hugdrl_experiment::report::write_report(&dir)?),
    }
    Ok(())
}

/// Plans, runs (this shard) and, unsharded, reports experiment `name`.
fn start(a: &RunArgs, name: &str, plan_of: fn(Cohort, Preset, bool) -> Plan) -> Result<()> {
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from(format!("out/experiment-{name}")));
    let paper_n = match name {
        "c" | "e" => EXPERIMENT_C_PARTICIPANTS,
        "d" => EXPERIMENT_D_PARTICIPANTS,
        _ => EXPERIMENT_A_PARTICIPANTS,
    };
    let n = a.participants.unwrap_or(if a.quick { QUICK_PARTICIPANTS } else { paper_n });
    let cohort = Cohort::draw(n, a.cohort_seed, EXPERIMENT_A_PROFILE)?;
    let mut plan = plan_of(cohort, a.preset, a.quick);
    if let Some(cap) = a.omega_max {
        plan = plan.with_omega_max(cap);
    }
    if a.quant_aware {
        plan = plan.with_quant_aware();
    }
    if a.fresh_replay {
        anyhow::ensure!(name == "d", "--fresh-replay: only experiment d fine-tunes from a base run");
        plan = plan.with_fresh_replay();
    }
    let shard = match &a.shard {
        Some(s) => Some(Shard::parse(s)?),
        None => Shard::from_slurm()?,
    };
    prepare(&out, &plan)?;
    if let Some(from) = &a.from {
        let taken = adopt(&out, &plan, from)?;
        eprintln!("{} of {} runs taken from {}", taken.len(), plan.runs.len(), from.display());
    }
    hugdrl_rl::train::set_tensor_threads(0);
    let bar = indicatif::ProgressBar::new(plan.runs.len() as u64);
    bar.set_style(indicatif::ProgressStyle::with_template(
        "{elapsed_precise} {bar:30} {pos}/{len} runs, ETA {eta} {msg}",
    )?);
    // Where stderr is no terminal (a log, Slurm) the bar draws nothing: a
    // plain line as each run ends instead, with the time so far.
    let plain = !std::io::IsTerminal::is_terminal(&std::io::stderr());
    let t0 = std::time::Instant::now();
    let mut last = 0;
    execute(&out, &plan, shard.unwrap_or(Shard::ALL), &mut |done, total, spec, steps| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        bar.set_message(format!("{}: {steps}/{} steps", spec.id, spec.config.max_steps));
        if plain && done != last {
            eprintln!("{done}/{total} runs done ({} last), {:.1} min", spec.id, t0.elapsed().as_secs_f64() / 60.0);
            last = done;
        }
    })?;
    bar.finish_and_clear();
    match shard {
        Some(s) if s.count > 1 => println!(
            "shard {}/{} done in {}; `hugdrl experiment report {}` merges the shards",
            s.index,
            s.count,
            out.display(),
            out.display()
        ),
        _ => print!("{}", hugdrl_experiment::report::write_report(&out)?),
    }
    Ok(())
}
