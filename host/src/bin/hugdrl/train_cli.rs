//! `hugdrl train | eval | export`: flags map one-to-one onto
//! [`TrainConfig`] fields; a TOML file (`--config`) gives the base values and
//! flags override them.

use anyhow::{Context, Result};
use clap::Args;
use host::human::{GuidanceMode, Proficiency, Qualification};
use host::rl::env::Observation;
use host::rl::eval::{evaluate, overall_success, table, EvalConfig, Int8Policy};
use host::rl::job::{self, files};
use host::rl::td3::{Method, OmegaVariant};
use host::rl::train::{device, EnvKind, TrainConfig, Trainer};
use host::sim::reward::Shaping;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ShapingArg {
    /// Eq. 14 only.
    None,
    /// Potential-based progress shaping (Eq. 19–20).
    Potential,
    /// NGU-style novelty (Eq. 21).
    Ngu,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ModeArg {
    /// Every episode.
    Continuous,
    /// 30 of every 100 episodes.
    Intermittent,
}

/// Training flags; each overrides one field of the configuration.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// TOML file with a `TrainConfig` (fields as in the run's config.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory (checkpoint, CSV, plots, blob, evaluation).
    #[arg(long, default_value = "out/train")]
    pub out: PathBuf,
    /// Continue from OUT/checkpoint.bin (same settings required).
    #[arg(long)]
    pub resume: bool,
    /// Train on CUDA device 0 (needs a build with --features cuda).
    #[arg(long)]
    pub cuda: bool,
    /// Threads for tensor operations (0: one for the compact networks, whose
    /// per-operation threading overhead exceeds the gain (measured), every
    /// core for the image networks). RAYON_NUM_THREADS, if set, wins.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Evaluation episodes per test scenario.
    #[arg(long, default_value_t = host::rl::eval::EVAL_EPISODES)]
    pub eval_episodes: u32,
    /// Environment.
    #[arg(long, value_enum)]
    pub env: Option<EnvKind>,
    /// Learning method.
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// Observation of the driving networks.
    #[arg(long, value_enum)]
    pub observation: Option<Observation>,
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
    pub mode: Option<ModeArg>,
    /// Reward shaping.
    #[arg(long, value_enum)]
    pub shaping: Option<ShapingArg>,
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
    /// Critic hidden widths, e.g. 256,256.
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

macro_rules! set {
    ($dst:expr, $src:expr) => {
        if let Some(v) = $src.clone() {
            $dst = v;
        }
    };
}

impl TrainArgs {
    /// The configuration: the file (or the defaults for the environment),
    /// then every given flag.
    ///
    /// # Errors
    /// An unreadable or invalid TOML file, named with the parser's line.
    pub fn config(&self) -> Result<TrainConfig> {
        let mut c = match &self.config {
            Some(p) => {
                let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
                toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
            }
            None if self.env == Some(EnvKind::Pendulum) => TrainConfig::pendulum(),
            None => TrainConfig::default(),
        };
        set!(c.env, self.env);
        set!(c.method, self.method);
        set!(c.observation, self.observation);
        set!(c.scenario, self.scenario);
        if self.non_proficient {
            c.proficiency = Proficiency::NonProficient;
        }
        if self.unqualified {
            c.qualification = Qualification::Unqualified;
        }
        if let Some(m) = self.mode {
            c.guidance_mode = match m {
                ModeArg::Continuous => GuidanceMode::Continuous,
                ModeArg::Intermittent => GuidanceMode::Intermittent,
            };
        }
        if let Some(s) = self.shaping {
            c.reward.shaping = match s {
                ShapingArg::None => Shaping::None,
                ShapingArg::Potential => Shaping::Potential,
                ShapingArg::Ngu => Shaping::Ngu,
            };
        }
        set!(c.reward.alive_per_step, self.alive_bonus);
        set!(c.reward.tau_success, self.success_bonus);
        set!(c.reward.tau_side, self.tau_side);
        set!(c.reward.tau_front, self.tau_front);
        set!(c.reward.tau_smooth, self.tau_smooth);
        set!(c.reward.tau_fail, self.tau_fail);
        set!(c.reward.theta_front_per_m, self.theta_front);
        set!(c.reward.theta_side_per_m, self.theta_side);
        set!(c.reward.tau_lane, self.tau_lane);
        set!(c.obstacle_dropout, self.obstacle_dropout);
        set!(c.ego_speed_jitter_mps, self.ego_speed_jitter);
        set!(c.traffic_speed_mps, self.traffic_speed);
        set!(c.lane_flip, self.lane_flip);
        set!(c.kind_swap, self.kind_swap);
        set!(c.ped_speed_jitter_mps, self.ped_speed_jitter);
        set!(c.ped_trigger_jitter_m, self.ped_trigger_jitter);
        set!(c.ped_presence, self.ped_presence);
        set!(c.position_jitter_m, self.position_jitter);
        set!(c.solvable_spawns, self.solvable_spawns);
        set!(c.mirror, self.mirror);
        set!(c.episodes, self.episodes);
        set!(c.max_steps, self.max_steps);
        set!(c.seed, self.seed);
        c.pretrain |= self.pretrain;
        set!(c.checkpoint_every, self.checkpoint_every);
        let t = &mut c.td3;
        set!(t.buffer, self.buffer);
        set!(t.batch, self.batch);
        set!(t.lr_actor, self.lr_actor);
        set!(t.lr_critic, self.lr_critic);
        set!(t.gamma, self.gamma);
        set!(t.tau, self.tau);
        set!(t.policy_noise, self.policy_noise);
        set!(t.noise_clip, self.noise_clip);
        set!(t.policy_delay, self.policy_delay);
        set!(t.n_step, self.n_step);
        set!(t.explore_sd_start, self.explore_sd_start);
        set!(t.explore_sd_end, self.explore_sd_end);
        set!(t.explore_decay, self.explore_decay);
        set!(t.learning_starts, self.learning_starts);
        set!(t.updates_per_step, self.updates_per_step);
        set!(t.smooth_weight, self.smooth_weight);
        set!(t.smooth_sd, self.smooth_sd);
        set!(t.actor_hidden, self.actor_hidden);
        set!(t.critic_hidden, self.critic_hidden);
        let g = &mut c.guidance;
        set!(g.omega, self.omega);
        set!(g.lambda, self.lambda);
        set!(g.fixed_weight, self.fixed_weight);
        set!(g.omega_max, self.omega_max);
        set!(g.q_norm, self.q_norm);
        let i = &mut c.imitation;
        set!(i.demo_episodes, self.demo_episodes);
        set!(i.demo_noise, self.demo_noise);
        set!(i.lr, self.il_lr);
        set!(i.steps, self.il_steps);
        set!(i.dagger_beta, self.dagger_beta);
        set!(i.dagger_steps, self.dagger_steps);
        Ok(c)
    }
}

fn progress_bar(c: &TrainConfig) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(c.max_steps);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} {bar:30} {pos}/{len} steps, ETA {eta} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// `hugdrl train`.
///
/// # Errors
/// Everything the job can fail with.
pub fn train(args: &TrainArgs) -> Result<()> {
    let config = args.config()?;
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        let n = match (args.threads, config.observation, config.env) {
            (0, Observation::Compact, _) | (0, _, EnvKind::Pendulum) => 1,
            (0, Observation::Image, _) => std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
            (n, _, _) => n,
        };
        // Read by candle's CPU matmul on every call; set before any thread starts.
        std::env::set_var("RAYON_NUM_THREADS", n.to_string());
    }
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
    let report = job::run(config.clone(), &args.out, args.resume, &eval, &dev, &mut |st| {
        bar.set_position(st.steps);
        let tail: Vec<_> = st.log.iter().rev().take(20).collect();
        let n = tail.len().max(1) as f64;
        let reward = tail.iter().map(|l| l.metrics.reward).sum::<f64>() / n;
        let success = tail.iter().filter(|l| l.metrics.success).count() as f64 / n;
        let omega = tail.iter().map(|l| f64::from(l.omega_mean)).sum::<f64>() / n;
        bar.set_message(format!(
            "ep {} | last 20: reward {reward:.2}, success {:.0} %, ω {omega:.3}",
            st.episode,
            100.0 * success
        ));
    })?;
    bar.finish_and_clear();
    println!(
        "trained {} episodes, {} steps in {:.0} s; wrote {}/{{{},{},reward.png,length.png,{}}}",
        report.episodes,
        report.steps,
        report.train_s,
        report.dir.display(),
        files::CHECKPOINT,
        files::EPISODES,
        files::POLICY
    );
    if let Some((train_mean, eval_mean)) = report.pendulum {
        println!("pendulum: mean return of the last 10 training episodes {train_mean:.1}, of 10 noise-free episodes {eval_mean:.1}");
    }
    if let Some(q) = report.quant {
        println!(
            "int8 export: {} observations, float vs int8 |Δ| mean {:.3}°, max {:.3}° of handwheel angle",
            q.samples, q.mean_abs_deg, q.max_abs_deg
        );
    }
    if !report.float_eval.is_empty() {
        println!("\nevaluation on scenarios 1–5 ({} randomised spawns each, 50 Hz, no human):\n", eval.episodes);
        print!("{}", table(&[("float", &report.float_eval), ("int8", &report.int8_eval)]));
        println!(
            "\nsuccess: float {:.1} %, int8 {:.1} % (tables in {}/{})",
            100.0 * overall_success(&report.float_eval),
            100.0 * overall_success(&report.int8_eval),
            report.dir.display(),
            files::EVAL
        );
    }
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
    println!(
        "{}: {} bytes; float vs int8 on {} observations: mean |Δ| {:.3}°, max {:.3}° of handwheel angle",
        out.display(),
        blob.len(),
        q.samples,
        q.mean_abs_deg,
        q.max_abs_deg
    );
    Ok(())
}

/// `hugdrl eval`: a checkpoint's float actor or an int8 blob over scenarios 1–5.
///
/// # Errors
/// Reading the policy or evaluation failures.
pub fn eval(policy: &Path, cfg: &EvalConfig) -> Result<()> {
    let bytes = std::fs::read(policy).with_context(|| format!("reading {}", policy.display()))?;
    let (name, res) = if bytes.starts_with(b"HGDLCKP") {
        let t = Trainer::resume(policy, &candle_core::Device::Cpu)?;
        let mut net = t.float_policy();
        ("float", evaluate(&mut net, t.state.config.observation, cfg)?)
    } else {
        let mut p = Int8Policy::new(&bytes).with_context(|| format!("{}", policy.display()))?;
        let obs = if p.input_len() == host::sim::IMAGE_LEN { Observation::Image } else { Observation::Compact };
        ("int8", evaluate(&mut p, obs, cfg)?)
    };
    print!("{}", table(&[(name, &res)]));
    Ok(())
}
