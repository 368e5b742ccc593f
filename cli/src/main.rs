//! `hugdrl`: the command-line front end.

#![deny(unsafe_code)]

use anyhow::{bail, ensure, Context, Result};
use clap::{Args, CommandFactory, FromArgMatches, Parser, Subcommand, ValueEnum};
use firmware_core::{DetectorConfig, SwitchConfig};
use hugdrl_sim::guided::GuidedEnv;
use hugdrl_sim::human::{
    GuidanceMode, HumanInput, NoHuman, ParticipantParams, Proficiency, Qualification, SimulatedParticipant,
};
use hugdrl_sim::io::replace_section;
use hugdrl_sim::scenario::Scenario;
use hugdrl_sim::topview::EpisodeRecord;
use hugdrl_sim::{Env, Outcome, SimConfig, World};
use std::path::PathBuf;

mod audit_cli;
mod bench_logs;
mod drive_cli;
mod ecu_cli;
mod experiment_cli;
mod log_cli;
mod online_cli;
mod raster;
mod steering_args;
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
        #[arg(long, default_value_t = hugdrl_rl::eval::EVAL_EPISODES)]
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
        /// Also evaluate this many copies of the float actor whose weights
        /// are moved by seeded noise of int8 rounding's size (± half a
        /// step of each channel's int8 scale): how far changes as large as
        /// the int8 export's move this policy's success (checkpoints only).
        #[arg(long, default_value_t = 0)]
        weight_noise: u32,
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
        /// Also write OUT.signed, the blob signed with this key (`hugdrl key
        /// new`), for `hugdrl flash`.
        #[arg(long)]
        sign: Option<PathBuf>,
    },
    /// Signing keys for the ECU's weights (docs/ecu-update.md).
    #[command(subcommand)]
    Key(ecu_cli::KeyCommand),
    /// Download a signed image into the ECU over CAN (UDS over ISO-TP), have
    /// it checked and activated at the ECU's next boundary.
    ///
    /// Example: hugdrl flash policy.hgdl.signed --interface vcan0 --slot b --secret c0ffee00
    #[command(verbatim_doc_comment)]
    Flash(Box<ecu_cli::FlashArgs>),
    /// Drive a policy yourself, the road in the browser (docs/drive.md).
    Drive(Box<drive_cli::DriveArgs>),
    /// The paper's experiments with simulated cohorts, and their reports.
    #[command(subcommand)]
    Experiment(experiment_cli::ExperimentCommand),
    /// CAN logs (candump, Vector ASC): what one holds.
    #[command(subcommand)]
    Log(log_cli::LogCommand),
    /// Reward and length curves, mean ± SD across runs (the paper's Fig. 3).
    ///
    /// Example: hugdrl plot out/seed-1 out/seed-2 out/seed-3 --label Hug-DRL --out out/fig3
    Plot {
        /// Run directories (each with episodes.csv).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Legend label.
        #[arg(long, default_value = "runs")]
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
        /// then runs in real time) or `log` (the handwheel angle of
        /// `--wheel-log`, replayed at simulated time).
        #[arg(long, default_value = "participant")]
        human: String,
        /// A log (candump, ASC, BLF), or a session directory, whose STEERING
        /// frames or `--steering-signal` steer (`--human log`; a session
        /// directory re-drives its episodes).
        #[arg(long)]
        wheel_log: Option<PathBuf>,
        #[command(flatten)]
        steering: steering_args::SteeringArgs,
        /// Cut a plain --wheel-log into episodes at its silences longer than
        /// this, ms: each stretch of samples one episode with a human (by
        /// default one stream, each episode going on where the last stopped).
        #[arg(long)]
        wheel_gap_ms: Option<f64>,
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
    /// Example: hugdrl finetune --checkpoint out/train/checkpoint.bin --session out/session --out out/finetune
    /// Online: hugdrl finetune --checkpoint out/train/checkpoint.bin --online --sign ecu.key --out out/online
    #[command(verbatim_doc_comment)]
    Finetune {
        /// The base checkpoint: the training run the session's policy was
        /// exported from (its weights id must match the manifest's).
        #[arg(long)]
        checkpoint: PathBuf,
        /// Session directory (session.log, manifest.toml).
        #[arg(long, required_unless_present = "online", conflicts_with = "online")]
        session: Option<PathBuf>,
        #[command(flatten)]
        online: online_cli::OnlineArgs,
        /// The drive's log in place of the session's session.log: candump,
        /// Vector ASC or BLF (a car's log, with --steering-signal).
        #[arg(long)]
        log: Option<PathBuf>,
        #[command(flatten)]
        steering: steering_args::SteeringArgs,
        /// The deployed int8 blob, which recomputes the agent's commands
        /// where the log has no GUIDANCE frame (a car's log); default: the
        /// policy.hgdl beside --checkpoint.
        #[arg(long)]
        policy: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "out/finetune")]
        out: PathBuf,
        /// Learning method of the updates.
        #[arg(long, value_enum, default_value_t = hugdrl_rl::td3::Method::HugDrl)]
        method: hugdrl_rl::td3::Method,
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
        /// Seed of the online and evaluation episodes (--online: of the
        /// drive's spawns and participant).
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
    /// Sign a blob for the ECU: writes BLOB.signed (the blob, then its
    /// Ed25519 signature).
    ///
    /// Example: hugdrl policy sign out/finetune/policy.hgdl --key ecu.key
    Sign {
        /// The blob file.
        blob: PathBuf,
        /// The key (`hugdrl key new`).
        #[arg(long)]
        key: PathBuf,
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
        #[arg(long, default_value_t = hugdrl_sim::oracle::DEFAULT_BUDGET)]
        budget: u32,
    },
    /// Does the reward, under its γ, pay for succeeding? From every state of
    /// the oracle's successful drives, the discounted return of driving on
    /// against that of the best of 21 constant steers that fail.
    ///
    /// Example: hugdrl sim audit --preset paper
    ///          hugdrl sim audit --config out/train/config.toml --scenario-file my-scenario.toml
    #[command(verbatim_doc_comment)]
    Audit(audit_cli::AuditArgs),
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
    /// Time per TD3 update of hugdrl against PyTorch (eager and
    /// torch.compile) and JAX (jax.jit) at 1 and every thread
    /// (scripts/td3_pytorch.py, scripts/td3_jax.py), all in this run.
    ///
    /// Example: cargo run --release -p hugdrl -- bench td3 --python target/py-torch/bin/python --write docs/benchmarks.md
    Td3 {
        /// MLP updates to time.
        #[arg(long, default_value_t = 300)]
        updates: usize,
        /// CNN updates to time.
        #[arg(long, default_value_t = 40)]
        cnn_updates: usize,
        /// Rounds, each timing every peer on every case between two timings
        /// of hugdrl (a peer's ratio is over their mean, so that the
        /// machine's drift hits both sides); the median round's ratio is
        /// reported.
        #[arg(long, default_value_t = 3)]
        rounds: usize,
        /// Python with torch and jax installed (scripts/bench-setup.sh makes one).
        #[arg(long, default_value = "python3")]
        python: String,
        /// Update this Markdown file's TD3 section.
        #[arg(long)]
        write: Option<PathBuf>,
    },
    /// CAN log reading speed on one core, candump, Vector ASC and BLF, against
    /// python-can's readers on the same files (scripts/bench_logs.py).
    ///
    /// Example: cargo run --release -p hugdrl -- bench logs --python target/py/bin/python --write docs/benchmarks.md
    Logs {
        /// Frames in each file.
        #[arg(long, default_value_t = 1_000_000)]
        frames: usize,
        /// Rounds (the median round's ratio is reported).
        #[arg(long, default_value_t = 3)]
        rounds: usize,
        /// Python with python-can installed.
        #[arg(long, default_value = "python3")]
        python: String,
        /// Update this Markdown file's log-reading section.
        #[arg(long)]
        write: Option<PathBuf>,
    },
    /// Simulator steps per second per core, vector and image observations.
    ///
    /// Example: cargo run --release -p hugdrl -- bench sim --write docs/benchmarks.md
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
    #[arg(long, value_enum, default_value_t = GuidanceMode::Continuous)]
    mode: GuidanceMode,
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
        let mode = self.mode;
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
            AgentKind::LaneKeeper => hugdrl_sim::agents::lane_keeper,
            AgentKind::Straight => hugdrl_sim::agents::straight,
        }
    }
}

/// Exit status of a process that a closed pipe stopped (128 + SIGPIPE).
const EXIT_BROKEN_PIPE: i32 = 141;

/// A write to a closed pipe (`hugdrl sim guide … | head -3`) ends the
/// process quietly with [`EXIT_BROKEN_PIPE`], as Unix tools end, instead of
/// panicking in `println!` (Rust ignores SIGPIPE, so the write fails).
fn quiet_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let p = info.payload();
        let msg = p.downcast_ref::<String>().map(String::as_str).or_else(|| p.downcast_ref::<&str>().copied());
        if msg.is_some_and(|m| m.contains("Broken pipe")) {
            std::process::exit(EXIT_BROKEN_PIPE);
        }
        default(info);
    }));
}

fn main() -> std::process::ExitCode {
    can_bridge::exit::run_main("hugdrl", run)
}

fn run() -> Result<()> {
    quiet_on_broken_pipe();
    let cmd = Cli::command().mut_subcommand("train", train_cli::with_defaults);
    let cli = Cli::from_arg_matches(&cmd.get_matches())?;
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
            steering,
            wheel_gap_ms,
            prefix,
            max_steps,
        } => {
            let blob = std::fs::read(&policy).with_context(|| format!("reading {}", policy.display()))?;
            let sim = SimConfig { reward: hugdrl_rl::config::training_reward(), ..SimConfig::default() };
            let plan = hugdrl_session::SessionPlan { scenario, seed, episodes, sim, max_steps };
            let m = match human.as_str() {
                "participant" => {
                    let prof = if non_proficient { Proficiency::NonProficient } else { Proficiency::Proficient };
                    let person_seed = hugdrl_sim::human::participant_seed(seed);
                    let person = SimulatedParticipant::new(
                        ParticipantParams::draw(prof, Qualification::Qualified, person_seed),
                        GuidanceMode::Continuous,
                        person_seed,
                    );
                    hugdrl_session::record(&out, &blob, person, &plan)?
                }
                "live" => {
                    let wheel = hugdrl_session::LiveWheel::new(&prefix)?;
                    println!("live wheel on {prefix}/steering: the session runs in real time");
                    let m = hugdrl_session::record(&out, &blob, wheel, &plan)?;
                    // An episode has a human only if the bridge delivered a sample.
                    if m.episodes.iter().all(|e| !e.human) {
                        bail!(
                            "--human live: no STEERING sample arrived on {prefix}/steering in any episode: is \
                             `can-bridge run` up with --prefix {prefix}? (the session in {} was driven by the agent alone)",
                            out.display()
                        );
                    }
                    m
                }
                "log" => {
                    let path = wheel_log.context("--human log needs --wheel-log FILE|DIR")?;
                    let mut wheel = hugdrl_session::LoggedWheel::open_with(
                        &path,
                        &steering.source()?,
                        hugdrl_session::FrameIds::default().steering,
                        sim.control_hz,
                    )?;
                    if let Some(gap_ms) = wheel_gap_ms {
                        ensure!(
                            gap_ms.is_finite() && gap_ms > 0.0,
                            "--wheel-gap-ms {gap_ms}: must be a positive number of ms"
                        );
                        let n = wheel.cut_at_gaps((gap_ms * 1000.0).round() as u64).context("--wheel-gap-ms")?;
                        println!("{n} stretches of steering apart by more than {gap_ms} ms: one episode each");
                    }
                    println!(
                        "wheel replayed from {}: {} samples ({} frames refused)",
                        path.display(),
                        wheel.counts.0,
                        wheel.counts.1
                    );
                    online_cli::redrive(&path, &out, &blob, wheel, &plan)?
                }
                other => bail!("--human {other:?}: expected participant, live or log"),
            };
            for e in &m.episodes {
                println!("episode {}: {} after {} steps, reward {:.1}", e.index, e.outcome, e.steps, e.reward);
            }
            println!("session written to {} (session.log, manifest.toml)", out.display());
        }
        Command::Finetune {
            checkpoint,
            session,
            online,
            log,
            steering,
            policy,
            out,
            method,
            updates_per_transition,
            fresh_replay,
            online_episodes,
            eval_episodes,
            seed,
        } => {
            hugdrl_rl::train::set_tensor_threads(0);
            let Some(session) = session else {
                return online_cli::run(&online, checkpoint, out, method, updates_per_transition, seed);
            };
            let policy = match policy {
                Some(p) => Some(std::fs::read(&p).with_context(|| format!("--policy {}", p.display()))?),
                None => None,
            };
            let input = hugdrl_session::finetune::LogInput { log, steering: steering.source()?, policy };
            let cfg = hugdrl_session::finetune::FinetuneConfig {
                session,
                input,
                base: checkpoint,
                out: out.clone(),
                method,
                updates_per_transition,
                fresh_replay,
                online_episodes,
                eval_episodes,
                seed,
            };
            let r = hugdrl_session::finetune::finetune(&cfg, &candle_core::Device::Cpu)?;
            println!("{r}");
            println!("wrote {}/policy.hgdl, finetune.csv, finetune.png, lengths.png, report.md", out.display());
        }
        Command::Sim(SimCommand::Scenario { index }) => {
            let text = Scenario::built_in_text(index)
                .with_context(|| format!("no built-in scenario {index} (there are 0 to 5)"))?;
            print!("{text}");
        }
        Command::Sim(SimCommand::Render { run, seed, out, png_every }) => {
            let mut g = GuidedEnv::new(run.env()?, run.human(), DetectorConfig::PAPER, SwitchConfig::PAPER)?;
            let agent = run.agent();
            let rec = EpisodeRecord::drive(&mut g, agent, seed)?;
            let mut files = rec.write(&out, png_every).with_context(|| format!("writing {}", out.display()))?;
            let png = out.join("topview.png");
            hugdrl_sim::io::write_atomic(&png, &raster::svg_to_png(&rec.svg())?)?;
            files.push(png);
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
            println!(
                "wrote {} files to {} (topview.svg and .png, view.gif, frame_*.png, view_*.png)",
                files.len(),
                out.display()
            );
        }
        Command::Sim(SimCommand::Guide { run, episodes, seed }) => guide(&run, episodes, seed)?,
        Command::Sim(SimCommand::Audit(args)) => audit_cli::run(&args)?,
        Command::Sim(SimCommand::Check { scenario_file, spawns, seed, budget }) => {
            check_scenarios(scenario_file.as_deref(), spawns, seed, budget)?;
        }
        Command::Bench(BenchCommand::Sim { seconds, repetitions, write }) => bench_sim(seconds, repetitions, write)?,
        Command::Bench(BenchCommand::Logs { frames, rounds, python, write }) => {
            let body = bench_logs::bench_logs(frames, rounds, &python)?;
            print!("{body}");
            if let Some(path) = write {
                write_section(&path, "log-bench", &body)?;
            }
        }
        Command::Bench(BenchCommand::Td3 { updates, cnn_updates, rounds, python, write }) => {
            bench_td3(updates, cnn_updates, rounds, &python, write)?;
        }
        Command::Policy(PolicyCommand::Info { file }) => policy_info(&file)?,
        Command::Policy(PolicyCommand::Sign { blob, key }) => ecu_cli::sign(&blob, &key, &ecu_cli::signed_path(&blob))?,
        Command::Key(cmd) => ecu_cli::key(cmd)?,
        Command::Flash(args) => ecu_cli::flash(&args)?,
        Command::Train(args) => train_cli::train(&args)?,
        Command::Experiment(cmd) => experiment_cli::run(cmd)?,
        Command::Log(cmd) => log_cli::run(cmd)?,
        Command::Drive(args) => drive_cli::drive(&args)?,
        Command::Plot { runs, label, out } => {
            let logs = runs
                .iter()
                .map(|r| hugdrl_rl::job::read_log(&r.join("episodes.csv")))
                .collect::<Result<Vec<_>, _>>()?;
            for (r, l) in runs.iter().zip(&logs) {
                anyhow::ensure!(!l.is_empty(), "{}: no episodes to plot", r.join("episodes.csv").display());
            }
            // The curves are averaged over the runs episode by episode: the
            // shortest run sets their length.
            let shortest = logs.iter().map(Vec::len).min().unwrap_or(0);
            for (r, l) in runs.iter().zip(&logs).filter(|(_, l)| l.len() > shortest) {
                eprintln!("{}: {} episodes, drawn up to episode {shortest} (the shortest run's)", r.display(), l.len());
            }
            let refs: Vec<&[hugdrl_rl::log::EpisodeLog]> = logs.iter().map(Vec::as_slice).collect();
            hugdrl_rl::job::write_curves(&out, &label, &refs)?;
            println!("wrote {}/reward.png, length.png (+ .svg) from {} runs", out.display(), runs.len());
        }
        Command::Eval { policy, episodes, seed, scenarios, hz, weight_noise } => {
            let cfg = hugdrl_rl::eval::EvalConfig { scenarios, episodes, control_hz: hz, seed };
            train_cli::eval(&policy, &cfg, weight_noise)?;
        }
        Command::Export { checkpoint, out, sign } => {
            train_cli::export(&checkpoint, &out)?;
            if let Some(key) = sign {
                ecu_cli::sign(&out, &key, &ecu_cli::signed_path(&out))?;
            }
        }
    }
    Ok(())
}

/// The scenario in `file`, or the built-in scenarios 0–5.
fn scenarios(file: Option<&std::path::Path>) -> Result<Vec<Scenario>> {
    Ok(match file {
        Some(f) => vec![Scenario::load(f)?],
        None => (0..6).map(Scenario::built_in).collect::<Result<_, _>>()?,
    })
}

fn check_scenarios(file: Option<&std::path::Path>, spawns: u32, seed: u64, budget: u32) -> Result<()> {
    let scenarios = scenarios(file)?;
    println!("| scenario | spawns | solvable | unsolvable | undecided (budget) |");
    println!("|---|---|---|---|---|");
    let (mut unsolvable, mut unknown) = (0, 0);
    for sc in scenarios {
        let name = sc.name.clone();
        let mut env = hugdrl_sim::Env::new(sc, hugdrl_sim::SimConfig::default())?;
        let f = hugdrl_sim::oracle::feasibility(&mut env, seed, spawns, budget)?;
        println!("| {name} | {} | {} | {} | {} |", f.spawns, f.solved, f.unsolvable, f.unknown);
        (unsolvable, unknown) = (unsolvable + f.unsolvable, unknown + f.unknown);
    }
    if unsolvable > 0 {
        bail!(
            "{unsolvable} spawns without a solution: move the obstacles or pedestrians apart in time (docs/simulator.md)"
        );
    }
    if unknown > 0 {
        bail!("{unknown} spawns undecided within --budget {budget} plans: raise --budget (a long or slow episode has more decisions)");
    }
    Ok(())
}

fn guide(run: &RunArgs, episodes: u64, seed: u64) -> Result<()> {
    let mut g = GuidedEnv::new(run.env()?, run.human(), DetectorConfig::PAPER, SwitchConfig::PAPER)?;
    let bar = indicatif::ProgressBar::new(episodes);
    bar.set_style(indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} episodes, ETA {eta} {msg}")?);
    let report = hugdrl_sim::guided::guide(&mut g, run.agent(), episodes, seed, |r| {
        bar.inc(1);
        bar.set_message(format!("success {}/{}", r.successes, r.episodes));
    })?;
    bar.finish_and_clear();
    println!("{report}");
    Ok(())
}

fn bench_sim(seconds: f64, repetitions: usize, write: Option<PathBuf>) -> Result<()> {
    println!("measuring: scenario 0, 20 Hz, lane keeper, one thread, {repetitions} × {seconds} s");
    let body = hugdrl_sim::bench::sim_bench(seconds, repetitions).to_string();
    print!("{body}");
    if let Some(path) = write {
        write_section(&path, "sim-bench", &body)?;
    }
    Ok(())
}

/// Replaces the tagged section of the Markdown file `path` with `body`.
fn write_section(path: &std::path::Path, tag: &str, body: &str) -> Result<()> {
    let doc = std::fs::read_to_string(path).unwrap_or_else(|_| "# Benchmarks\n".to_string());
    hugdrl_sim::io::write_atomic(path, replace_section(&doc, tag, body).as_bytes())?;
    println!("updated {}", path.display());
    Ok(())
}

fn policy_info(file: &std::path::Path) -> Result<()> {
    let bytes = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let info = hugdrl_policy::info::blob_info(&bytes).with_context(|| file.display().to_string())?;
    println!("{}: {info}", file.display());
    Ok(())
}

fn bench_td3(updates: usize, cnn_updates: usize, rounds: usize, python: &str, write: Option<PathBuf>) -> Result<()> {
    let scripts = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts");
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let peers = hugdrl_rl::bench::peers(&scripts.join("td3_pytorch.py"), &scripts.join("td3_jax.py"), cores);
    let cfg = hugdrl_rl::bench::Td3Bench { updates, cnn_updates, rounds, python: python.into(), peers };
    let report = hugdrl_rl::bench::td3_bench(&cfg, |line| println!("{line}"))?;
    let body = report.to_string();
    print!("{body}");
    if let Some(path) = write {
        write_section(&path, "td3-bench", &body)?;
    }
    Ok(())
}
