//! `hugdrl train | eval | export`: flags map one-to-one onto
//! [`TrainConfig`] fields; a TOML file (`--config`) gives the base values and
//! flags override them.

use anyhow::{Context, Result};
use clap::Args;
use hugdrl_rl::config::{EnvKind, TrainConfig};
use hugdrl_rl::eval::{evaluate, overall_success, table, EvalConfig, Int8Policy};
use hugdrl_rl::job;
use hugdrl_rl::td3::{Method, OmegaVariant};
use hugdrl_rl::train::{device, Trainer};
use hugdrl_sim::human::{GuidanceMode, Proficiency, Qualification};
use hugdrl_sim::reward::Shaping;
use hugdrl_sim::ObsKind;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Training flags; each overrides one field of the configuration.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// TOML file with a `TrainConfig` (fields as in the run's config.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory (checkpoint, CSV, plots, blob, evaluation).
    #[arg(long, default_value = "out/train")]
    pub out: PathBuf,
    /// Continue from OUT/checkpoint.bin with the run's settings (read from
    /// OUT/config.toml; flags may only raise --max-steps or --episodes).
    #[arg(long)]
    pub resume: bool,
    /// Start over in an --out that already holds a run (its files are
    /// replaced as training writes them).
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// Train on CUDA device 0 (needs a build with --features cuda).
    #[arg(long)]
    pub cuda: bool,
    /// Threads for tensor operations (0: every core; the compact networks'
    /// twin critics run side by side). RAYON_NUM_THREADS, if set, wins.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Evaluation episodes per test scenario.
    #[arg(long, default_value_t = hugdrl_rl::eval::EVAL_EPISODES)]
    pub eval_episodes: u32,
    /// Environment.
    #[arg(long, value_enum)]
    pub env: Option<EnvKind>,
    /// Learning method.
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// Observation of the driving networks.
    #[arg(long, value_enum)]
    pub observation: Option<ObsKind>,
    /// Training scenario.
    #[arg(long)]
    pub scenario: Option<usize>,
    /// A non-proficient participant.
    #[arg(long)]
    pub non_proficient: bool,
    /// A participant without a driving licence.
    #[arg(long)]
    pub unqualified: bool,
    /// Guidance mode.
    #[arg(long, value_enum)]
    pub mode: Option<GuidanceMode>,
    /// Reward shaping.
    #[arg(long, value_enum)]
    pub shaping: Option<Shaping>,
    /// Survival reward per step (0: Eq. 14 as printed).
    #[arg(long)]
    pub alive_bonus: Option<f64>,
    /// Success reward.
    #[arg(long)]
    pub success_bonus: Option<f64>,
    /// τ1, road-side cost weight.
    #[arg(long)]
    pub tau_side: Option<f64>,
    /// τ2, front-distance cost weight.
    #[arg(long)]
    pub tau_front: Option<f64>,
    /// τ3, smoothness cost weight.
    #[arg(long)]
    pub tau_smooth: Option<f64>,
    /// τ4, failure cost weight.
    #[arg(long)]
    pub tau_fail: Option<f64>,
    /// θ of the front-distance normalisation, 1/m.
    #[arg(long)]
    pub theta_front: Option<f64>,
    /// θ of the road-side distance normalisation, 1/m (Eq. 15; the
    /// authors': 2).
    #[arg(long)]
    pub theta_side: Option<f64>,
    /// τ_lane, weight of the lane-centre cost (not in Eq. 14; 0 = the paper).
    #[arg(long)]
    pub tau_lane: Option<f64>,
    /// Probability of removing each obstacle vehicle per training episode.
    #[arg(long)]
    pub obstacle_dropout: Option<f64>,
    /// Ego speed of each training episode uniform within ± this of the
    /// scenario's, m/s (spawn augmentation).
    #[arg(long)]
    pub ego_speed_jitter: Option<f64>,
    /// Each vehicle's speed plus a uniform draw in [0, this), m/s, kept 2 m/s
    /// below the ego's (spawn augmentation).
    #[arg(long)]
    pub traffic_speed: Option<f64>,
    /// Probability of moving each vehicle to the other lane per training
    /// episode (spawn augmentation).
    #[arg(long)]
    pub lane_flip: Option<f64>,
    /// Probability of turning each vehicle into a motorcycle or a bus per
    /// training episode (spawn augmentation).
    #[arg(long)]
    pub kind_swap: Option<f64>,
    /// Each pedestrian's walking speed uniform within ± this of the
    /// scenario's, m/s (spawn augmentation).
    #[arg(long)]
    pub ped_speed_jitter: Option<f64>,
    /// Each pedestrian's trigger distance uniform within ± this of the
    /// scenario's, m (spawn augmentation).
    #[arg(long)]
    pub ped_trigger_jitter: Option<f64>,
    /// Each pedestrian of the training scenario appears with at least this
    /// probability (spawn augmentation; 0: as the scenario says).
    #[arg(long)]
    pub ped_presence: Option<f64>,
    /// Each vehicle's position along the road within ± this of the
    /// scenario's, m, keeping `MIN_SPAWN_GAP_M` (15 m) from the ego's start
    /// and from other vehicles in its lane (spawn augmentation).
    #[arg(long)]
    pub position_jitter: Option<f64>,
    /// Keep only augmented spawns the lane-choice oracle solves (redraw the
    /// others); `false` trains on every draw.
    #[arg(long)]
    pub solvable_spawns: Option<bool>,
    /// Mirror each sampled replay transition left to right with this
    /// probability before an update (observations, and α to 1 − α); 0: off.
    #[arg(long)]
    pub mirror: Option<f64>,
    /// Episode limit.
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Environment-step limit.
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Supervised pre-initialisation of the actor (pre-trained start).
    #[arg(long)]
    pub pretrain: bool,
    /// Quantisation-aware training: the actor computes with its weights on
    /// the int8 export's grid and its activations rounded on learned
    /// ranges (gradients straight through), so the exported policy is the
    /// one trained.
    #[arg(long)]
    pub quant_aware: bool,
    /// Checkpoint every N episodes.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Replay capacity.
    #[arg(long)]
    pub buffer: Option<usize>,
    /// Minibatch size.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Actor learning rate.
    #[arg(long)]
    pub lr_actor: Option<f32>,
    /// Critic learning rate.
    #[arg(long)]
    pub lr_critic: Option<f32>,
    /// Discount γ.
    #[arg(long)]
    pub gamma: Option<f32>,
    /// Polyak τ.
    #[arg(long)]
    pub tau: Option<f32>,
    /// Target smoothing noise σ (α units).
    #[arg(long)]
    pub policy_noise: Option<f32>,
    /// Target smoothing noise clip (α units).
    #[arg(long)]
    pub noise_clip: Option<f32>,
    /// Actor update delay d.
    #[arg(long)]
    pub policy_delay: Option<u32>,
    /// Steps n of the stored returns (n-step TD targets; the paper: 1).
    #[arg(long)]
    pub n_step: Option<usize>,
    /// Initial exploration σ (α units).
    #[arg(long)]
    pub explore_sd_start: Option<f32>,
    /// Final exploration σ (α units).
    #[arg(long)]
    pub explore_sd_end: Option<f32>,
    /// Exploration decay per step.
    #[arg(long)]
    pub explore_decay: Option<f32>,
    /// Steps before learning.
    #[arg(long)]
    pub learning_starts: Option<usize>,
    /// Updates per environment step.
    #[arg(long)]
    pub updates_per_step: Option<u32>,
    /// CAPS spatial smoothness weight λ_S in the actor loss (0: off).
    #[arg(long)]
    pub smooth_weight: Option<f32>,
    /// CAPS σ_S: the perturbation of the normalised observation.
    #[arg(long)]
    pub smooth_sd: Option<f32>,
    /// Actor hidden widths, e.g. 64,64.
    #[arg(long, value_delimiter = ',')]
    pub actor_hidden: Option<Vec<usize>>,
    /// Critic hidden widths, e.g. 256,256 (Fujimoto et al.'s).
    #[arg(long, value_delimiter = ',')]
    pub critic_hidden: Option<Vec<usize>>,
    /// Hug-DRL ω_I variant.
    #[arg(long, value_enum)]
    pub omega: Option<OmegaVariant>,
    /// λ of Eq. 9.
    #[arg(long)]
    pub lambda: Option<f32>,
    /// IA-RL's fixed ω (and the authors-code blend weight).
    #[arg(long)]
    pub fixed_weight: Option<f32>,
    /// Upper bound on ω_I (0: none).
    #[arg(long)]
    pub omega_max: Option<f32>,
    /// Policy-gradient scale κ / mean|Q1| against the imitation term
    /// (TD3+BC's normalisation; 2.5 there; 0: Eq. 10 as printed).
    #[arg(long)]
    pub q_norm: Option<f32>,
    /// Demonstration episodes.
    #[arg(long)]
    pub demo_episodes: Option<u32>,
    /// Demonstration steering noise σ (α units).
    #[arg(long)]
    pub demo_noise: Option<f32>,
    /// Imitation learning rate.
    #[arg(long)]
    pub il_lr: Option<f32>,
    /// Imitation gradient steps on the demonstrations.
    #[arg(long)]
    pub il_steps: Option<u32>,
    /// DAgger's β.
    #[arg(long)]
    pub dagger_beta: Option<f32>,
    /// DAgger gradient steps per episode.
    #[arg(long)]
    pub dagger_steps: Option<u32>,
}

/// Every configuration flag and the [`TrainConfig`] field it sets, once:
/// the table generates the overrides ([`TrainArgs::config`]) and the
/// defaults that `--help` shows ([`with_defaults`]).
macro_rules! flag_fields {
    ($($flag:ident => $($field:ident).+;)*) => {
        impl TrainArgs {
            /// Sets each field whose flag was given.
            fn apply_flags(&self, c: &mut TrainConfig) {
                $(if let Some(v) = self.$flag.clone() {
                    c.$($field).+ = v;
                })*
            }
        }

        /// (flag, field path in `config.toml`) for every configuration flag.
        pub const FLAG_FIELDS: &[(&str, &str)] = &[$((stringify!($flag), stringify!($($field).+))),*];
    };
}

flag_fields! {
    env => env;
    method => method;
    observation => observation;
    scenario => scenario;
    mode => guidance_mode;
    shaping => reward.shaping;
    alive_bonus => reward.alive_per_step;
    success_bonus => reward.tau_success;
    tau_side => reward.tau_side;
    tau_front => reward.tau_front;
    tau_smooth => reward.tau_smooth;
    tau_fail => reward.tau_fail;
    theta_front => reward.theta_front_per_m;
    theta_side => reward.theta_side_per_m;
    tau_lane => reward.tau_lane;
    obstacle_dropout => augment.obstacle_dropout;
    ego_speed_jitter => augment.ego_speed_jitter_mps;
    traffic_speed => augment.traffic_speed_mps;
    lane_flip => augment.lane_flip;
    kind_swap => augment.kind_swap;
    ped_speed_jitter => augment.ped_speed_jitter_mps;
    ped_trigger_jitter => augment.ped_trigger_jitter_m;
    ped_presence => augment.ped_presence;
    position_jitter => augment.position_jitter_m;
    solvable_spawns => augment.solvable_only;
    mirror => mirror;
    episodes => episodes;
    max_steps => max_steps;
    seed => seed;
    checkpoint_every => checkpoint_every;
    buffer => td3.buffer;
    batch => td3.batch;
    lr_actor => td3.lr_actor;
    lr_critic => td3.lr_critic;
    gamma => td3.gamma;
    tau => td3.tau;
    policy_noise => td3.policy_noise;
    noise_clip => td3.noise_clip;
    policy_delay => td3.policy_delay;
    n_step => td3.n_step;
    explore_sd_start => td3.explore_sd_start;
    explore_sd_end => td3.explore_sd_end;
    explore_decay => td3.explore_decay;
    learning_starts => td3.learning_starts;
    updates_per_step => td3.updates_per_step;
    smooth_weight => td3.smooth_weight;
    smooth_sd => td3.smooth_sd;
    actor_hidden => td3.actor_hidden;
    critic_hidden => td3.critic_hidden;
    omega => guidance.omega;
    lambda => guidance.lambda;
    fixed_weight => guidance.fixed_weight;
    omega_max => guidance.omega_max;
    q_norm => guidance.q_norm;
    demo_episodes => imitation.demo_episodes;
    demo_noise => imitation.demo_noise;
    il_lr => imitation.lr;
    il_steps => imitation.steps;
    dagger_beta => imitation.dagger_beta;
    dagger_steps => imitation.dagger_steps;
}

impl TrainArgs {
    /// The configuration: the file (or the defaults for the environment),
    /// then every given flag.
    ///
    /// # Errors
    /// An unreadable or invalid TOML file, named with the parser's line.
    pub fn config(&self) -> Result<TrainConfig> {
        // A resume's base is the run's own configuration.
        let run_config = self.out.join(job::files::CONFIG);
        let file = match &self.config {
            Some(p) => Some(p.clone()),
            None if self.resume && run_config.exists() => Some(run_config),
            None => None,
        };
        let mut c = match &file {
            Some(p) => read_config(p)?,
            None if self.env == Some(EnvKind::Pendulum) => TrainConfig::pendulum(),
            None if self.observation == Some(ObsKind::Image) => TrainConfig::image(),
            None => TrainConfig::default(),
        };
        if self.non_proficient {
            c.proficiency = Proficiency::NonProficient;
        }
        if self.unqualified {
            c.qualification = Qualification::Unqualified;
        }
        c.pretrain |= self.pretrain;
        c.quant_aware |= self.quant_aware;
        self.apply_flags(&mut c);
        Ok(c)
    }
}

/// A [`TrainConfig`] from a TOML file (a run's config.toml).
///
/// # Errors
/// An unreadable file, or TOML that is not a configuration, named with the
/// parser's line.
pub fn read_config(path: &std::path::Path) -> Result<TrainConfig> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// The value at `path` (dotted) of a configuration's TOML form.
fn toml_at(c: &TrainConfig, path: &str) -> Option<String> {
    let mut v = toml::Value::try_from(c).ok()?;
    for key in path.split('.') {
        v = v.get(key.trim())?.clone();
    }
    Some(match v {
        toml::Value::String(s) => s,
        // An `f32` field widened to f64: print it as the f32 it is.
        toml::Value::Float(x) if f64::from(x as f32) == x => (x as f32).to_string(),
        // As the flag takes it: `--critic-hidden 128,128`.
        toml::Value::Array(a) => a.iter().map(ToString::to_string).collect::<Vec<_>>().join(","),
        other => other.to_string(),
    })
}

/// `hugdrl train`'s arguments with each configuration flag's default (and
/// the pendulum's and the image networks' defaults, where they differ)
/// added to its help.
#[must_use]
pub fn with_defaults(mut cmd: clap::Command) -> clap::Command {
    let driving = TrainConfig::default();
    let others = [("--env pendulum", TrainConfig::pendulum()), ("--observation image", TrainConfig::image())];
    for &(flag, path) in FLAG_FIELDS {
        let path: String = path.chars().filter(|c| !c.is_whitespace()).collect();
        let Some(d) = toml_at(&driving, &path) else { continue };
        let mut note = format!("[default: {d}");
        for (when, c) in &others {
            // The observation flag's own help names its values.
            match toml_at(c, &path) {
                Some(v) if v != d && path != "observation" => {
                    let _ = write!(note, "; with {when}: {v}");
                }
                _ => {}
            }
        }
        note.push(']');
        cmd = cmd.mut_arg(flag, |a| {
            let help = a.get_help().map(ToString::to_string).unwrap_or_default();
            let a = a.help(format!("{help} {note}"));
            match a.get_long_help().map(ToString::to_string) {
                Some(long) => a.long_help(format!("{long}\n\n{note}")),
                None => a,
            }
        });
    }
    cmd
}

fn progress_bar(c: &TrainConfig) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(c.max_steps);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} {bar:30} {pos}/{len} steps, ETA {eta} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Episodes between the plain progress lines written where stderr is no
/// terminal (a log file, CI, Slurm), after one for the first episode run: the
/// bar draws nothing there.
pub const PLAIN_PROGRESS_EPISODES: u64 = 25;

/// The progress message: recent reward, success and ω_I.
fn progress_message(st: &hugdrl_rl::checkpoint::TrainState) -> String {
    let tail: Vec<_> = st.log.iter().rev().take(20).collect();
    let n = tail.len().max(1) as f64;
    let reward = tail.iter().map(|l| l.metrics.reward).sum::<f64>() / n;
    let success = tail.iter().filter(|l| l.metrics.success).count() as f64 / n;
    let omega = tail.iter().map(|l| f64::from(l.omega_mean)).sum::<f64>() / n;
    format!("ep {} | last 20: reward {reward:.2}, success {:.0} %, ω {omega:.3}", st.episode, 100.0 * success)
}

/// Why training into `out` without `--resume` or `--force` would mix two
/// runs: the files of one already there.
fn holds_a_run(out: &Path) -> Option<&'static str> {
    [job::files::CHECKPOINT, job::files::EPISODES, job::files::POLICY].into_iter().find(|f| out.join(f).exists())
}

/// The configuration's first setting out of range, named by its flag (and
/// its `config.toml` field).
///
/// # Errors
/// That setting.
pub fn check(c: &hugdrl_rl::config::TrainConfig) -> Result<()> {
    let Err(e) = c.validate() else { return Ok(()) };
    let flag = FLAG_FIELDS.iter().find(|(_, f)| f.replace(' ', "") == e.field).map(|(flag, _)| flag.replace('_', "-"));
    match flag {
        Some(flag) => anyhow::bail!("--{flag} {}: {} (config.toml: {})", e.value, e.rule, e.field),
        None => anyhow::bail!("config.toml: {e}"),
    }
}

/// `hugdrl train`.
///
/// # Errors
/// Everything the job can fail with.
pub fn train(args: &TrainArgs) -> Result<()> {
    let config = args.config()?;
    check(&config)?;
    anyhow::ensure!(args.eval_episodes >= 1, "--eval-episodes 0: must be at least 1 (the evaluation of the policy)");
    if args.resume {
        let ckpt = args.out.join(job::files::CHECKPOINT);
        anyhow::ensure!(
            ckpt.exists(),
            "--resume: {} does not exist (nothing to resume in --out {})",
            ckpt.display(),
            args.out.display()
        );
        let st = hugdrl_rl::checkpoint::load_checkpoint(&ckpt)?;
        eprintln!("resuming {} at step {} of {}, episode {}", ckpt.display(), st.steps, config.max_steps, st.episode);
    } else if let Some(file) = holds_a_run(&args.out) {
        anyhow::ensure!(
            args.force,
            "--out {} already holds a run ({file}); --resume continues it, --force starts over in it",
            args.out.display()
        );
    }
    hugdrl_rl::train::set_tensor_threads(args.threads);
    let dev = device(args.cuda)?;
    let eval = EvalConfig { episodes: args.eval_episodes, ..EvalConfig::default() };
    println!(
        "training {:?} on {:?} ({}), seed {}, up to {} episodes / {} steps → {}",
        config.method,
        config.env,
        job::observation_name(config.observation),
        config.seed,
        config.episodes,
        config.max_steps,
        args.out.display()
    );
    let bar = progress_bar(&config);
    let plain = !std::io::IsTerminal::is_terminal(&std::io::stderr());
    let t0 = std::time::Instant::now();
    let mut started = false;
    let report = job::run(config.clone(), &args.out, args.resume, &eval, &dev, &mut |st| {
        bar.set_position(st.steps);
        bar.set_message(progress_message(st));
        if plain && (!std::mem::replace(&mut started, true) || st.episode.is_multiple_of(PLAIN_PROGRESS_EPISODES)) {
            let rate = st.steps as f64 / t0.elapsed().as_secs_f64().max(1e-9);
            eprintln!("step {}/{} ({:.0} steps/s) {}", st.steps, st.config.max_steps, rate, progress_message(st));
        }
    })?;
    bar.finish_and_clear();
    println!("{report}");
    Ok(())
}

/// `hugdrl export`: the actor of a checkpoint to an int8 blob.
///
/// # Errors
/// Reading the checkpoint or writing the blob.
pub fn export(checkpoint: &Path, out: &Path) -> Result<()> {
    let t = Trainer::resume(checkpoint, &candle_core::Device::Cpu)?;
    let net = t.float_policy();
    let (blob, q) = job::export(&net, &t.state, out)?;
    println!("{}: {} bytes; {q}", out.display(), blob.len());
    Ok(())
}

/// `hugdrl eval`: a checkpoint's float actor or an int8 blob over scenarios
/// 1–5; for a checkpoint also `weight_noise` copies of the float actor with
/// int8-sized weight noise ([`hugdrl_policy::with_rounding_noise`], seeds
/// 1, 2, …) and the spread of their success.
///
/// # Errors
/// Reading the policy, `--weight-noise` with a blob, or evaluation failures.
pub fn eval(policy: &Path, cfg: &EvalConfig, weight_noise: u32) -> Result<()> {
    let bytes = std::fs::read(policy).with_context(|| format!("reading {}", policy.display()))?;
    if hugdrl_rl::checkpoint::is_checkpoint(&bytes) {
        let t = Trainer::resume(policy, &candle_core::Device::Cpu)?;
        let mut net = t.float_policy();
        if let Some(sat) = t.actor_saturation(hugdrl_rl::train::SATURATION_STATES)? {
            println!("actor: {sat}");
        }
        let obs = t.state.config.observation;
        let mut rows = vec![("float".to_string(), evaluate(&mut net, obs, cfg)?)];
        for k in 1..=u64::from(weight_noise) {
            let mut noisy = hugdrl_policy::with_rounding_noise(&net, k);
            rows.push((format!("noise {k}"), evaluate(&mut noisy, obs, cfg)?));
        }
        let refs: Vec<(&str, &[_])> = rows.iter().map(|(n, r)| (n.as_str(), r.as_slice())).collect();
        print!("{}", table(&refs));
        if weight_noise > 0 {
            let s: Vec<f64> = rows[1..].iter().map(|(_, r)| 100.0 * overall_success(r)).collect();
            let (mean, sd) = hugdrl_experiment::stats::mean_sd(&s);
            let (lo, hi) = s.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
            let sd = if sd.is_finite() { format!(" (SD {sd:.1})") } else { String::new() };
            println!(
                "float {:.1} %; with int8-sized weight noise ({weight_noise} copies): mean {mean:.1} %{sd}, {lo:.1} – {hi:.1} %",
                100.0 * overall_success(&rows[0].1)
            );
        }
    } else {
        anyhow::ensure!(
            weight_noise == 0,
            "--weight-noise {weight_noise}: {} is an int8 blob; the noise is added to a checkpoint's float actor",
            policy.display()
        );
        let mut p = Int8Policy::new(&bytes).with_context(|| format!("{}", policy.display()))?;
        let obs = if p.input_len() == hugdrl_sim::IMAGE_LEN { ObsKind::Image } else { ObsKind::Compact };
        print!("{}", table(&[("int8", &evaluate(&mut p, obs, cfg)?)]));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Flags that choose how a run is executed or where it writes, not what
    /// it trains: they map to no [`TrainConfig`] field.
    const RUN_FLAGS: &[&str] = &["config", "out", "resume", "force", "cuda", "threads", "eval_episodes"];

    /// Presence flags: each sets one field when given.
    const PRESENCE_FLAGS: &[&str] = &["non_proficient", "unqualified", "pretrain", "quant_aware"];

    #[derive(clap::Parser)]
    struct Wrap {
        #[command(flatten)]
        args: TrainArgs,
    }

    #[test]
    fn every_flag_maps_to_one_field_whose_default_help_shows() {
        let cmd = with_defaults(Wrap::command());
        let mut fields = std::collections::BTreeSet::new();
        for a in cmd.get_arguments() {
            let id = a.get_id().as_str();
            if id == "help" || RUN_FLAGS.contains(&id) || PRESENCE_FLAGS.contains(&id) {
                continue;
            }
            let Some(&(_, path)) = FLAG_FIELDS.iter().find(|(f, _)| *f == id) else {
                panic!("--{id} maps to no configuration field");
            };
            let path: String = path.chars().filter(|c| !c.is_whitespace()).collect();
            assert!(fields.insert(path.clone()), "two flags set {path}");
            assert!(toml_at(&TrainConfig::default(), &path).is_some(), "--{id}: no field {path} in config.toml");
            let help = a.get_help().map(ToString::to_string).unwrap_or_default();
            assert!(help.contains("[default: "), "--{id}'s help shows no default: {help}");
        }
        assert_eq!(fields.len(), FLAG_FIELDS.len());
    }

    #[test]
    fn every_default_help_shows_parses_back_to_the_default() {
        for &(flag, path) in FLAG_FIELDS {
            let path: String = path.chars().filter(|c| !c.is_whitespace()).collect();
            let shown = toml_at(&TrainConfig::default(), &path).unwrap();
            let long = format!("--{}", flag.replace('_', "-"));
            let args = <Wrap as clap::Parser>::try_parse_from(["x", &long, &shown])
                .unwrap_or_else(|e| panic!("{long} {shown}: {e}"))
                .args;
            assert!(args.config().unwrap() == TrainConfig::default(), "{long} {shown} changes the configuration");
        }
    }

    #[test]
    fn flags_override_the_file_which_overrides_the_defaults() {
        let dir = hugdrl_sim::io::scratch_dir("cli-config").unwrap();
        let file = dir.join("c.toml");
        std::fs::write(&file, "seed = 7\nmax_steps = 1234\n[augment]\nlane_flip = 0.9\n").unwrap();
        let parse = |extra: &[&str]| {
            let mut argv = vec!["x", "--config", file.to_str().unwrap()];
            argv.extend_from_slice(extra);
            <Wrap as clap::Parser>::parse_from(argv).args.config().unwrap()
        };
        let c = parse(&[]);
        assert_eq!((c.seed, c.max_steps, c.augment.lane_flip), (7, 1234, 0.9));
        assert_eq!(c.td3.gamma, TrainConfig::default().td3.gamma, "unset fields keep the defaults");
        let c = parse(&["--seed", "3", "--lane-flip", "0.1"]);
        assert_eq!((c.seed, c.max_steps, c.augment.lane_flip), (3, 1234, 0.1));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn the_image_networks_default_to_their_own_actor_rate() {
        let parse = |argv: &[&str]| <Wrap as clap::Parser>::parse_from(argv).args.config().unwrap();
        let c = parse(&["x", "--observation", "image"]);
        assert_eq!((c.observation, c.td3.lr_actor), (ObsKind::Image, hugdrl_rl::config::IMAGE_LR_ACTOR));
        let mut compact = c.clone();
        (compact.observation, compact.td3.lr_actor) = (ObsKind::Compact, TrainConfig::default().td3.lr_actor);
        assert_eq!(job::first_difference(&compact, &TrainConfig::default()), None, "nothing else differs");
        assert_eq!(parse(&["x", "--observation", "image", "--lr-actor", "0.0003"]).td3.lr_actor, 3e-4);
        assert_eq!(parse(&["x", "--observation", "compact"]).td3.lr_actor, TrainConfig::default().td3.lr_actor);
        let help = with_defaults(Wrap::command()).render_long_help().to_string();
        assert!(help.contains("with --observation image: 0.00005]"), "{help}");
    }
}
