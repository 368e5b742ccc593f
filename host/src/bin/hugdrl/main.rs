//! `hugdrl`: the command-line front end.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use firmware_core::{DetectorConfig, SwitchConfig};
use host::bench::{replace_section, sim_throughput, ObsKind};
use host::guided::GuidedEnv;
use host::human::{
    GuidanceMode, HumanInput, NoHuman, ParticipantParams, Proficiency, Qualification, SimulatedParticipant,
};
use host::sim::scenario::Scenario;
use host::sim::topview::EpisodeRecord;
use host::sim::{Env, Outcome, SimConfig, World};
use std::path::PathBuf;

mod train_cli;

#[derive(Parser)]
#[command(
    name = "hugdrl",
    version,
    about = "Human-in-the-loop deep reinforcement learning for vehicle steering (Hug-DRL)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train a steering policy (Hug-DRL by default) and export and evaluate it.
    ///
    /// Examples:
    ///   hugdrl train                                  # the README's main job
    ///   hugdrl train --method ia-rl --seed 2 --out out/ia-rl
    ///   hugdrl train --env pendulum --seed 3 --out out/pendulum
    ///   hugdrl train --observation image --episodes 300 --cuda
    ///   hugdrl train --out out/train --resume         # continue after an interruption
    #[command(verbatim_doc_comment)]
    Train(Box<train_cli::TrainArgs>),
    /// Evaluate a checkpoint (float actor) or an int8 blob on scenarios 1–5.
    ///
    /// Example: hugdrl eval out/train/policy.hgdl --episodes 50
    Eval {
        /// checkpoint.bin or a .hgdl blob.
        policy: PathBuf,
        /// Randomised episodes per scenario.
        #[arg(long, default_value_t = host::rl::eval::EVAL_EPISODES)]
        episodes: u32,
        /// Spawn seed base.
        #[arg(long, default_value_t = 0x4556_414c)]
        seed: u64,
        /// Scenarios, e.g. 1,2,3,4,5.
        #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5")]
        scenarios: Vec<usize>,
        /// Control rate, Hz (paper's testing: 50).
        #[arg(long, default_value_t = 50.0)]
        hz: f64,
    },
    /// Quantise a checkpoint's actor into the int8 weight blob.
    ///
    /// Example: hugdrl export out/train/checkpoint.bin --out policy.hgdl
    Export {
        /// checkpoint.bin.
        checkpoint: PathBuf,
        /// Blob to write.
        #[arg(long, default_value = "policy.hgdl")]
        out: PathBuf,
    },
    /// Reward and length curves, mean ± SD across runs (the paper's Fig. 3).
    ///
    /// Example: hugdrl plot out/seed-1 out/seed-2 out/seed-3 --label HUG-DRL --out out/fig3
    Plot {
        /// Run directories (each with episodes.csv).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Legend label.
        #[arg(long, default_value = "RUNS")]
        label: String,
        /// Output directory for reward.png/.svg and length.png/.svg.
        #[arg(long, default_value = "out/plot")]
        out: PathBuf,
    },
    /// Record a driving session (the simulator, a deployed int8 policy and a
    /// simulated participant through the ECU's chain) as a candump log and a
    /// manifest, for `hugdrl finetune` (docs/finetune.md).
    ///
    /// Example: hugdrl session --policy out/train/policy.hgdl --out out/session --episodes 10
    #[command(verbatim_doc_comment)]
    Session {
        /// The deployed policy (int8 blob).
        #[arg(long)]
        policy: PathBuf,
        /// Session directory to write.
        #[arg(long, default_value = "out/session")]
        out: PathBuf,
        /// Guided episodes (the paper's Experiment D: 10).
        #[arg(long, default_value_t = 10)]
        episodes: u64,
        /// Scenario.
        #[arg(long, default_value_t = 0)]
        scenario: usize,
        /// Seed (spawns and the participant).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// A non-proficient participant.
        #[arg(long)]
        non_proficient: bool,
        /// Who steers: `participant` (simulated), `live` (a wheel on CAN:
        /// STEERING samples from can-bridge on `PREFIX/steering`; the session
        /// then runs in real time) or `log` (the STEERING frames of
        /// `--wheel-log`, replayed at simulated time).
        #[arg(long, default_value = "participant")]
        human: String,
        /// A candump log, or a session directory, whose STEERING frames steer
        /// (`--human log`; a session directory re-drives its episodes).
        #[arg(long)]
        wheel_log: Option<PathBuf>,
        /// iceoryx2 service prefix of the bridge (`--human live`).
        #[arg(long, default_value = "hugdrl")]
        prefix: String,
        /// Stop an episode after this many steps.
        #[arg(long, default_value_t = u32::MAX)]
        max_steps: u32,
    },
    /// Fine-tune a policy from a recorded session: rebuild the guided episodes
    /// from the CAN log, train on them with Hug-DRL, continue online without
    /// guidance, export the new blob, and report (docs/finetune.md).
    ///
    /// Example: hugdrl finetune --policy out/train/checkpoint.bin --session out/session --out out/finetune
    #[command(verbatim_doc_comment)]
    Finetune {
        /// The base checkpoint (the deployed policy's training run).
        #[arg(long)]
        policy: PathBuf,
        /// Session directory (session.log, manifest.toml).
        #[arg(long)]
        session: PathBuf,
        /// Output directory.
        #[arg(long, default_value = "out/finetune")]
        out: PathBuf,
        /// Learning method of the updates.
        #[arg(long, value_enum, default_value_t = host::rl::td3::Method::HugDrl)]
        method: host::rl::td3::Method,
        /// Gradient updates per session transition.
        #[arg(long, default_value_t = 1)]
        updates_per_transition: usize,
        /// Fine-tune on the session's transitions alone instead of adding
        /// them to the base run's replay buffer.
        #[arg(long)]
        fresh_replay: bool,
        /// Episodes without guidance after the guided stage (paper: 20).
        #[arg(long, default_value_t = 20)]
        online_episodes: u64,
        /// Noise-free evaluation episodes for the base level and the result.
        #[arg(long, default_value_t = 10)]
        eval_episodes: u64,
        /// Seed of the online and evaluation episodes.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// The driving simulator.
    #[command(subcommand)]
    Sim(SimCommand),
    /// Benchmarks that write their figures to docs/benchmarks.md.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// int8 policy blobs.
    #[command(subcommand)]
    Policy(PolicyCommand),
}

#[derive(Subcommand)]
enum PolicyCommand {
    /// Validate a weight blob as the ECU would and print what it holds.
    ///
    /// Example: hugdrl policy info out/policy.hgdl
    Info {
        /// The blob file.
        file: PathBuf,
    },
}

#[derive(Subcommand)]
enum SimCommand {
    /// Run one episode and write a top view (SVG), the agent's semantic
    /// frames (PNG) and their animation (GIF).
    ///
    /// Example: hugdrl sim render --scenario 0 --participant proficient --out out/render
    Render {
        #[command(flatten)]
        run: RunArgs,
        /// Episode seed (spawn randomisation, pedestrians).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output directory.
        #[arg(long, default_value = "out/render")]
        out: PathBuf,
        /// Write every N-th semantic frame as PNG.
        #[arg(long, default_value_t = 10)]
        png_every: usize,
    },
    /// Run episodes with a participant and report interventions by step and
    /// by episode, success and dynamics.
    ///
    /// Example: hugdrl sim guide --scenario 0 --episodes 100 --mode intermittent
    Guide {
        #[command(flatten)]
        run: RunArgs,
        /// Episodes.
        #[arg(long, default_value_t = 20)]
        episodes: u64,
        /// First episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Check that a scenario can be passed at all: an oracle searches lane
    /// plans on randomised spawns (the ego's speed is constant, so a layout
    /// of vehicles and pedestrians can make a spawn unsolvable).
    ///
    /// Example: hugdrl sim check                                # built-in scenarios 0–5
    ///          hugdrl sim check --scenario-file my-scenario.toml
    #[command(verbatim_doc_comment)]
    Check {
        /// A scenario file instead of the built-in scenarios.
        #[arg(long)]
        scenario_file: Option<PathBuf>,
        /// Randomised spawns per scenario.
        #[arg(long, default_value_t = 50)]
        spawns: u32,
        /// First spawn seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Plan segments the oracle may simulate per spawn.
        #[arg(long, default_value_t = host::sim::oracle::DEFAULT_BUDGET)]
        budget: u32,
    },
    /// Print a built-in scenario file (to copy and edit).
    ///
    /// Example: hugdrl sim scenario 2 > my-scenario.toml
    Scenario {
        /// Scenario index 0–5.
        index: usize,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Time per TD3 update of hugdrl against the PyTorch reference
    /// (scripts/td3_pytorch.py), both in this run.
    ///
    /// Example: cargo run --release -p host -- bench td3 --python target/py-torch/bin/python --write docs/benchmarks.md
    Td3 {
        /// MLP updates to time.
        #[arg(long, default_value_t = 300)]
        updates: usize,
        /// CNN updates to time.
        #[arg(long, default_value_t = 10)]
        cnn_updates: usize,
        /// Rounds, each timing hugdrl and then PyTorch on every case; the
        /// median round's ratio is reported (a burst of load on this
        /// machine then hits one round, not one side).
        #[arg(long, default_value_t = 5)]
        rounds: usize,
        /// Python with torch installed (scripts/bench-setup.sh makes one).
        #[arg(long, default_value = "python3")]
        python: String,
        /// Update this Markdown file's TD3 section.
        #[arg(long)]
        write: Option<PathBuf>,
    },
    /// Simulator steps per second per core, vector and image observations.
    ///
    /// Example: cargo run --release -p host -- bench sim --write docs/benchmarks.md
    Sim {
        /// Seconds per repetition.
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Repetitions (the median is reported).
        #[arg(long, default_value_t = 5)]
        repetitions: usize,
        /// Update this Markdown file's simulator section.
        #[arg(long)]
        write: Option<PathBuf>,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum AgentKind {
    /// Keeps its lane, ignores obstacles.
    LaneKeeper,
    /// Holds the wheel straight.
    Straight,
}

#[derive(Clone, Copy, ValueEnum)]
enum ParticipantKind {
    /// Nobody at the wheel.
    None,
    /// A proficient participant.
    Proficient,
    /// A non-proficient participant.
    NonProficient,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    /// Every episode.
    Continuous,
    /// 30 of every 100 episodes.
    Intermittent,
}

#[derive(Args)]
struct RunArgs {
    /// Built-in scenario 0–5.
    #[arg(long, default_value_t = 0)]
    scenario: usize,
    /// A scenario file instead of a built-in one.
    #[arg(long)]
    scenario_file: Option<PathBuf>,
    /// Control rate, Hz (20 training, 50 testing).
    #[arg(long, default_value_t = 20.0)]
    hz: f64,
    /// The agent that drives.
    #[arg(long, value_enum, default_value_t = AgentKind::LaneKeeper)]
    agent: AgentKind,
    /// The simulated participant.
    #[arg(long, value_enum, default_value_t = ParticipantKind::Proficient)]
    participant: ParticipantKind,
    /// The participant holds no driving licence.
    #[arg(long)]
    unqualified: bool,
    /// Guidance mode.
    #[arg(long, value_enum, default_value_t = ModeArg::Continuous)]
    mode: ModeArg,
    /// Seed of the participant (its parameters and randomness).
    #[arg(long, default_value_t = 1)]
    participant_seed: u64,
}

impl RunArgs {
    fn env(&self) -> Result<Env> {
        let scenario = match &self.scenario_file {
            Some(p) => Scenario::load(p)?,
            None => Scenario::built_in(self.scenario)?,
        };
        Ok(Env::new(scenario, SimConfig { control_hz: self.hz, ..SimConfig::default() })?)
    }

    fn human(&self) -> Box<dyn HumanInput> {
        let q = if self.unqualified { Qualification::Unqualified } else { Qualification::Qualified };
        let mode = match self.mode {
            ModeArg::Continuous => GuidanceMode::Continuous,
            ModeArg::Intermittent => GuidanceMode::Intermittent,
        };
        let p = match self.participant {
            ParticipantKind::None => return Box::new(NoHuman),
            ParticipantKind::Proficient => Proficiency::Proficient,
            ParticipantKind::NonProficient => Proficiency::NonProficient,
        };
        Box::new(SimulatedParticipant::new(
            ParticipantParams::draw(p, q, self.participant_seed),
            mode,
            self.participant_seed,
        ))
    }

    fn agent(&self) -> fn(&World) -> f64 {
        match self.agent {
            AgentKind::LaneKeeper => host::agents::lane_keeper,
            AgentKind::Straight => host::agents::straight,
        }
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Session {
            policy,
            out,
            episodes,
            scenario,
            seed,
            non_proficient,
            human,
            wheel_log,
            prefix,
            max_steps,
        } => {
            let blob = std::fs::read(&policy).with_context(|| format!("reading {}", policy.display()))?;
            let sim = SimConfig { reward: host::rl::train::training_reward(), ..SimConfig::default() };
            let plan = host::session::SessionPlan { scenario, seed, episodes, sim, max_steps };
            let m = match human.as_str() {
                "participant" => {
                    let prof = if non_proficient { Proficiency::NonProficient } else { Proficiency::Proficient };
                    let person = SimulatedParticipant::new(
                        ParticipantParams::draw(prof, Qualification::Qualified, seed ^ 0x4855_4d41_4e00),
                        GuidanceMode::Continuous,
                        seed ^ 0x4855_4d41_4e00,
                    );
                    host::session::record(&out, &blob, person, &plan)?
                }
                "live" => {
                    let wheel = host::session::LiveWheel::new(&prefix)?;
                    println!("live wheel on {prefix}/steering: the session runs in real time");
                    host::session::record(&out, &blob, wheel, &plan)?
                }
                "log" => {
                    let path = wheel_log.context("--human log needs --wheel-log FILE|DIR")?;
                    let wheel = host::session::LoggedWheel::open(
                        &path,
                        host::session::FrameIds::default().steering,
                        sim.control_hz,
                    )?;
                    println!(
                        "wheel replayed from {}: {} STEERING samples ({} frames refused)",
                        path.display(),
                        wheel.counts.0,
                        wheel.counts.1
                    );
                    host::session::record(&out, &blob, wheel, &plan)?
                }
                other => bail!("--human {other:?}: expected participant, live or log"),
            };
            for e in &m.episodes {
                println!("episode {}: {} after {} steps, reward {:.1}", e.index, e.outcome, e.steps, e.reward);
            }
            println!("session written to {} (session.log, manifest.toml)", out.display());
        }
        Command::Finetune {
            policy,
            session,
            out,
            method,
            updates_per_transition,
            fresh_replay,
            online_episodes,
            eval_episodes,
            seed,
        } => {
            let cfg = host::rl::finetune::FinetuneConfig {
                session,
                base: policy,
                out: out.clone(),
                method,
                updates_per_transition,
                fresh_replay,
                online_episodes,
                eval_episodes,
                seed,
            };
            let r = host::rl::finetune::finetune(&cfg, &candle_core::Device::Cpu)?;
            let i = &r.issues;
            println!(
                "rebuilt {} transitions; log: {} lines, {} skipped, {} foreign, {} CRC errors, {} repeated, {} out of order, {} steps without GUIDANCE, {} I mismatches",
                r.transitions,
                i.lines,
                i.skipped.len(),
                i.foreign,
                i.crc_errors,
                i.repeated,
                i.out_of_order,
                i.missing_guidance.len(),
                i.intervention_mismatches.len()
            );
            println!(
                "base level {:.2}, after fine-tuning {:.2} (mean noise-free episodic reward)",
                r.base_level, r.final_level
            );
            println!("wrote {}/policy.bin, finetune.csv, finetune.png, lengths.png, report.md", out.display());
        }
        Command::Sim(SimCommand::Scenario { index }) => {
            let text = Scenario::built_in_text(index)
                .with_context(|| format!("no built-in scenario {index} (there are 0 to 5)"))?;
            print!("{text}");
        }
        Command::Sim(SimCommand::Render { run, seed, out, png_every }) => {
            let mut g = GuidedEnv::new(run.env()?, run.human(), DetectorConfig::PAPER, SwitchConfig::PAPER)?;
            let agent = run.agent();
            g.reset(0, seed)?;
            let mut rec = EpisodeRecord::default();
            rec.push(g.env(), false, true);
            loop {
                let s = g.step(agent(g.env().world()))?;
                rec.push(g.env(), s.intervention, true);
                if s.step.terminated || s.step.truncated {
                    break;
                }
            }
            let files = rec.write(&out, png_every).with_context(|| format!("writing {}", out.display()))?;
            let st = g.stats();
            println!(
                "{}: {:?} after {} steps; human steered {} steps ({:.1} %) in {} take-overs",
                g.env().scenario().name,
                rec.outcome.unwrap_or(Outcome::TimeLimit),
                st.steps,
                st.human_steps,
                100.0 * st.rate_by_step(),
                st.takeovers
            );
            println!("wrote {} files to {} (topview.svg, view.gif, frame_*.png)", files.len(), out.display());
        }
        Command::Sim(SimCommand::Guide { run, episodes, seed }) => guide(&run, episodes, seed)?,
        Command::Sim(SimCommand::Check { scenario_file, spawns, seed, budget }) => {
            check_scenarios(scenario_file.as_deref(), spawns, seed, budget)?;
        }
        Command::Bench(BenchCommand::Sim { seconds, repetitions, write }) => bench_sim(seconds, repetitions, write)?,
        Command::Bench(BenchCommand::Td3 { updates, cnn_updates, rounds, python, write }) => {
            bench_td3(updates, cnn_updates, rounds, &python, write)?;
        }
        Command::Policy(PolicyCommand::Info { file }) => policy_info(&file)?,
        Command::Train(args) => train_cli::train(&args)?,
        Command::Plot { runs, label, out } => {
            let logs =
                runs.iter().map(|r| host::rl::job::read_log(&r.join("episodes.csv"))).collect::<Result<Vec<_>>>()?;
            let refs: Vec<&[host::rl::train::EpisodeLog]> = logs.iter().map(Vec::as_slice).collect();
            host::rl::job::write_curves(&out, &label, &refs)?;
            println!("wrote {}/reward.png, length.png (+ .svg) from {} runs", out.display(), runs.len());
        }
        Command::Eval { policy, episodes, seed, scenarios, hz } => {
            let cfg = host::rl::eval::EvalConfig { scenarios, episodes, control_hz: hz, seed };
            train_cli::eval(&policy, &cfg)?;
        }
        Command::Export { checkpoint, out } => train_cli::export(&checkpoint, &out)?,
    }
    Ok(())
}

fn check_scenarios(file: Option<&std::path::Path>, spawns: u32, seed: u64, budget: u32) -> Result<()> {
    let scenarios: Vec<Scenario> = match file {
        Some(f) => vec![Scenario::load(f)?],
        None => (0..6).map(Scenario::built_in).collect::<Result<_, _>>()?,
    };
    println!("| scenario | spawns | solvable | unsolvable | undecided (budget) |");
    println!("|---|---|---|---|---|");
    let mut bad = 0;
    for sc in scenarios {
        let name = sc.name.clone();
        let mut env = host::sim::Env::new(sc, host::sim::SimConfig::default())?;
        let f = host::sim::oracle::feasibility(&mut env, seed, spawns, budget)?;
        println!("| {name} | {} | {} | {} | {} |", f.spawns, f.solved, f.unsolvable, f.unknown);
        bad += f.spawns - f.solved;
    }
    if bad > 0 {
        bail!("{bad} spawns without a solution: move the obstacles or pedestrians apart in time (docs/simulator.md)");
    }
    Ok(())
}

fn guide(run: &RunArgs, episodes: u64, seed: u64) -> Result<()> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let mut g = GuidedEnv::new(run.env()?, run.human(), DetectorConfig::PAPER, SwitchConfig::PAPER)?;
    let agent = run.agent();
    let bar = indicatif::ProgressBar::new(episodes);
    bar.set_style(indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} episodes, ETA {eta} {msg}")?);
    let (mut steps, mut human_steps, mut intervened, mut available, mut successes) =
        (0_u64, 0_u64, 0_u64, 0_u64, 0_u64);
    let (mut yaw, mut lat) = (0.0, 0.0);
    for k in 0..episodes {
        g.reset(k, seed + k)?;
        loop {
            let s = g.step(agent(g.env().world()))?;
            if s.step.terminated || s.step.truncated {
                break;
            }
        }
        let st = g.stats();
        let ep = g.env().episode_stats();
        steps += u64::from(st.steps);
        human_steps += u64::from(st.human_steps);
        intervened += u64::from(st.human_steps > 0);
        available += u64::from(g.human().available());
        successes += u64::from(ep.success);
        yaw += ep.mean_abs_yaw_rate_rps;
        lat += ep.mean_abs_lat_acc_mps2;
        bar.inc(1);
        bar.set_message(format!("success {successes}/{}", k + 1));
    }
    bar.finish_and_clear();
    let n = episodes as f64;
    println!("{}", g.env().scenario().name);
    println!("episodes                          {episodes} (participant available in {available})");
    println!("success rate                      {:.1} %", 100.0 * successes as f64 / n);
    println!(
        "intervention rate by step         {:.1} % ({human_steps} of {steps} steps)",
        100.0 * human_steps as f64 / steps.max(1) as f64
    );
    println!("intervention rate by episode      {:.1} % ({intervened} of {episodes})", 100.0 * intervened as f64 / n);
    println!("mean |yaw rate|                   {:.4} rad/s", yaw / n);
    println!("mean |lateral acceleration|       {:.4} m/s²", lat / n);
    Ok(())
}

fn bench_sim(seconds: f64, repetitions: usize, write: Option<PathBuf>) -> Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    println!("measuring: scenario 0, 20 Hz, lane keeper, one thread, {repetitions} × {seconds} s");
    let v = sim_throughput(ObsKind::Vector, seconds, repetitions);
    let i = sim_throughput(ObsKind::Image, seconds, repetitions);
    let body = format!(
        "| observation | steps/s on one core (median) | range over {repetitions} runs | target |\n|---|---|---|---|\n\
         | compact vector (27 features) | {:.0} | {:.0} – {:.0} | ≥ 1 000 000 |\n\
         | semantic image (45×80) | {:.0} | {:.0} – {:.0} | ≥ 50 000 |\n\n\
         Measured with `cargo run --release -p host -- bench sim --write docs/benchmarks.md` \
         on a machine with {cores} logical cores (one used). A step is one 20 Hz control step \
         (5 physics substeps), the reward and the observation.\n",
        v.steps_per_s, v.range.0, v.range.1, i.steps_per_s, i.range.0, i.range.1
    );
    print!("{body}");
    if let Some(path) = write {
        let doc = std::fs::read_to_string(&path).unwrap_or_else(|_| "# Benchmarks\n".to_string());
        let new = replace_section(&doc, "sim-bench", &body);
        host::io::write_atomic(&path, new.as_bytes())?;
        println!("updated {}", path.display());
    }
    Ok(())
}

fn policy_info(file: &std::path::Path) -> Result<()> {
    use firmware_core::policy::format::Layer;
    let bytes = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let p = firmware_core::policy::Policy::<18_000>::from_bytes(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    let m = p.model();
    let pr = p.provenance();
    println!(
        "{}: valid hugdrl weight blob, format {}, {} bytes, CRC-32 {:08x}",
        file.display(),
        m.format_version,
        bytes.len(),
        p.blob_crc()
    );
    println!(
        "model {:?}, input {:?} (layout {}), {} MACs per decision",
        m.kind,
        m.input.shape,
        m.input.layout_id,
        p.macs()
    );
    println!("trained by {} (seed {}, {} steps), weights id {}", pr.algorithm, pr.seed, pr.steps, pr.weights_id);
    for (k, l) in m.layers.iter().enumerate() {
        let text = match l {
            Layer::Dense { in_features, out_features, relu, output, .. } => format!(
                "Dense {in_features} → {out_features}{} (out scale {:.5}, zp {})",
                if *relu { " + ReLU" } else { "" },
                output.scale,
                output.zero_point
            ),
            Layer::Conv2d { out_channels, kernel, relu, output, .. } => format!(
                "Conv2d {out_channels}@{kernel}×{kernel}{} (out scale {:.5}, zp {})",
                if *relu { " + ReLU" } else { "" },
                output.scale,
                output.zero_point
            ),
            Layer::MaxPool2d { size } => format!("MaxPool2d {size}"),
            Layer::Flatten => "Flatten".to_string(),
            Layer::Lut { function, .. } => format!("Lut {function:?}"),
        };
        println!("  layer {k}: {text}");
    }
    Ok(())
}

fn bench_td3(updates: usize, cnn_updates: usize, rounds: usize, python: &str, write: Option<PathBuf>) -> Result<()> {
    use host::rl::td3::ObsShape;
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/td3_pytorch.py");
    let torch = |case: &str, n: usize| -> Result<f64> {
        let out = std::process::Command::new(python)
            .arg(&script)
            .args(["--case", case, "--updates", &n.to_string()])
            .output()
            .with_context(|| format!("running {python} {}", script.display()))?;
        if !out.status.success() {
            bail!("{python} {}: {}", script.display(), String::from_utf8_lossy(&out.stderr));
        }
        let text = String::from_utf8_lossy(&out.stdout);
        let key = "\"ms_per_update\": ";
        let v = text
            .split(key)
            .nth(1)
            .and_then(|t| t.split([',', '}']).next())
            .and_then(|t| t.trim().parse::<f64>().ok())
            .with_context(|| format!("no ms_per_update in the PyTorch output: {text}"))?;
        Ok(v)
    };
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let rounds = rounds.max(1);
    println!("TD3 update, batch 128, {cores} cores: hugdrl (candle) and PyTorch in this run, {rounds} rounds");
    // Per round and case: (hugdrl ms, PyTorch ms).
    let mut mlp = Vec::new();
    let mut cnn = Vec::new();
    // hugdrl's own thread choice per case (as `hugdrl train` makes it): one
    // thread for the compact networks, every core for the CNN. Each case
    // runs in a pool of that size (the global pool is sized once, by
    // whichever case touches it first).
    let in_pool = |threads: usize, obs: ObsShape, n: usize| -> Result<f64> {
        std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().context("a rayon thread pool")?;
        pool.install(|| host::bench::td3_update_ms(obs, n))
    };
    for round in 1..=rounds {
        let h = in_pool(1, ObsShape::Vector(27), updates)?;
        std::env::set_var("RAYON_NUM_THREADS", cores.to_string());
        let t = torch("mlp", updates)?;
        println!("round {round} MLP: hugdrl {h:.2} ms, PyTorch {t:.2} ms ({:.2}×)", t / h);
        mlp.push((h, t));
        let h = in_pool(cores, ObsShape::Image { rows: 45, cols: 80 }, cnn_updates)?;
        let t = torch("cnn", cnn_updates)?;
        println!("round {round} CNN: hugdrl {h:.1} ms, PyTorch {t:.1} ms ({:.2}×)", t / h);
        cnn.push((h, t));
    }
    // The round with the median ratio, and every round's ratio.
    let median = |v: &mut Vec<(f64, f64)>| -> ((f64, f64), String) {
        v.sort_by(|a, b| (a.1 / a.0).total_cmp(&(b.1 / b.0)));
        let all = v.iter().map(|(h, t)| format!("{:.2}×", t / h)).collect::<Vec<_>>().join(", ");
        (v[v.len() / 2], all)
    };
    let ((mlp_h, mlp_t), mlp_all) = median(&mut mlp);
    let ((cnn_h, cnn_t), cnn_all) = median(&mut cnn);
    let verdict = |r: f64, target: f64| if r >= target { "met" } else { "not met" };
    let body = format!(
        "| case | hugdrl (candle-core) ms/update | PyTorch ms/update | speed-up (PyTorch ÷ hugdrl) | every round | target | verdict |\n|---|---|---|---|---|---|---|\n\
         | compact MLP (actor 27-64-64-1, critics 28-256-256-1) | {mlp_h:.2} | {mlp_t:.2} | {:.2}× | {mlp_all} | ≥ 2× | {} |\n\
         | paper CNN (actor conv 6/16, critics 3601-256-256-256-1) | {cnn_h:.1} | {cnn_t:.1} | {:.2}× | {cnn_all} | ≥ 1.25× | {} |\n\n\
         Measured with `cargo run --release -p host -- bench td3 --write docs/benchmarks.md` on {cores} cores, \
         both implementations in the same run: {rounds} rounds, each timing hugdrl and then PyTorch on both cases \
         ({updates} MLP and {cnn_updates} CNN updates per side and round, after warm-up); the row is the round with \
         the median ratio. hugdrl on one thread for the MLP and {cores} for the CNN, PyTorch on its default of {cores}. \
         An update is one critic step on both critics plus, every second update, the actor step and the \
         Polyak averaging, as in `host/src/rl/td3.rs`; the reference is `scripts/td3_pytorch.py`.\n",
        mlp_t / mlp_h,
        verdict(mlp_t / mlp_h, 2.0),
        cnn_t / cnn_h,
        verdict(cnn_t / cnn_h, 1.25)
    );
    print!("{body}");
    if let Some(path) = write {
        let doc = std::fs::read_to_string(&path).unwrap_or_else(|_| "# Benchmarks\n".to_string());
        host::io::write_atomic(&path, replace_section(&doc, "td3-bench", &body).as_bytes())?;
        println!("updated {}", path.display());
    }
    Ok(())
}
