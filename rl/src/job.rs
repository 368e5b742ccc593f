//! The whole job of `hugdrl train`: train (or resume), write the log, the
//! plots and the checkpoint, export the int8 blob, and evaluate the float
//! and the int8 policy on the test scenarios.

use super::eval::{evaluate, overall_success, table, EvalConfig, Int8Policy, ScenarioResult};
use super::plot::{heatmap_png, line_chart_png, line_chart_svg, mean_sd, Series};
use crate::checkpoint::TrainState;
use crate::config::{EnvKind, TrainConfig};
use crate::error::{Result, RlError};
use crate::log::EpisodeLog;
use crate::train::{Saturation, Trainer, SATURATION_STATES};
use candle_core::Device;
use hugdrl_policy::{calibration_set, compare, quantize, FloatNet, QuantReport};
use hugdrl_sim::io::write_atomic;
use hugdrl_sim::math as M;
use hugdrl_sim::ObsKind;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// File names inside a run directory.
pub mod files {
    /// Resolved configuration.
    pub const CONFIG: &str = "config.toml";
    /// Resumable checkpoint.
    pub const CHECKPOINT: &str = "checkpoint.bin";
    /// Per-episode log.
    pub const EPISODES: &str = "episodes.csv";
    /// The int8 policy.
    pub const POLICY: &str = "policy.hgdl";
    /// Evaluation table.
    pub const EVAL: &str = "eval.md";
}

/// What a finished job reports.
#[derive(Clone, Debug)]
pub struct JobReport {
    /// Run directory.
    pub dir: PathBuf,
    /// Episodes trained.
    pub episodes: u64,
    /// Environment steps.
    pub steps: u64,
    /// Float-vs-int8 agreement (driving only).
    pub quant: Option<QuantReport>,
    /// The actor's saturation on its replay at the end (none without one).
    pub saturation: Option<Saturation>,
    /// Float policy evaluation.
    pub float_eval: Vec<ScenarioResult>,
    /// Int8 policy evaluation.
    pub int8_eval: Vec<ScenarioResult>,
    /// Pendulum: mean return of the last 10 training episodes and of 10
    /// deterministic evaluation episodes.
    pub pendulum: Option<(f64, f64)>,
    /// Seconds of training in this invocation.
    pub train_s: f64,
    /// Evaluation spawns per scenario.
    pub eval_episodes: u32,
}

impl std::fmt::Display for JobReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "trained {} episodes, {} steps in {:.0} s; wrote {}/{{{},{},reward.png,length.png,{}}}",
            self.episodes,
            self.steps,
            self.train_s,
            self.dir.display(),
            files::CHECKPOINT,
            files::EPISODES,
            files::POLICY
        )?;
        if let Some((train_mean, eval_mean)) = self.pendulum {
            write!(f, "\npendulum: mean return of the last 10 training episodes {train_mean:.1}, of 10 noise-free episodes {eval_mean:.1}")?;
        }
        if let Some(sat) = self.saturation {
            write!(f, "\nactor: {sat}")?;
        }
        if let Some(q) = self.quant {
            write!(f, "\nint8 export: {q}")?;
        }
        if !self.float_eval.is_empty() {
            write!(
                f,
                "\n\nevaluation on scenarios 1–5 ({} randomised spawns each, 50 Hz, no human):\n\n",
                self.eval_episodes
            )?;
            write!(f, "{}", table(&[("float", &self.float_eval), ("int8", &self.int8_eval)]))?;
            write!(
                f,
                "\nsuccess: float {:.1} %, int8 {:.1} % (tables in {}/{})",
                100.0 * overall_success(&self.float_eval),
                100.0 * overall_success(&self.int8_eval),
                self.dir.display(),
                files::EVAL
            )?;
        }
        Ok(())
    }
}

/// Writes `episodes.csv` atomically.
///
/// # Errors
/// I/O.
pub fn write_log(path: &Path, log: &[EpisodeLog]) -> Result<()> {
    let mut s = String::from(EpisodeLog::HEADER);
    s.push('\n');
    for l in log {
        s.push_str(&l.csv());
        s.push('\n');
    }
    Ok(write_atomic(path, s.as_bytes())?)
}

/// Reads the reward and length columns of an `episodes.csv`.
///
/// # Errors
/// I/O, or a malformed line, named by file and line number.
pub fn read_log(path: &Path) -> Result<Vec<EpisodeLog>> {
    let text = std::fs::read_to_string(path).map_err(|source| RlError::Io {
        what: "reading",
        path: path.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |k: usize, name: &'static str| -> Result<f64> {
            f.get(k).and_then(|v| v.parse::<f64>().ok()).ok_or_else(|| RlError::Log {
                path: path.to_path_buf(),
                line: i + 1,
                column: k + 1,
                name,
            })
        };
        let mut l = EpisodeLog { episode: num(0, "episode")? as u64, ..EpisodeLog::default() };
        l.metrics.reward = num(2, "reward")?;
        l.metrics.length = num(3, "length")? as u32;
        l.metrics.success = num(4, "success")? > 0.5;
        out.push(l);
    }
    Ok(out)
}

/// Reward and length curves (10-episode moving average) of one or more
/// runs, mean ± SD across them, as PNG and SVG.
///
/// # Errors
/// I/O.
pub fn write_curves(dir: &Path, label: &str, runs: &[&[EpisodeLog]]) -> Result<()> {
    for (name, get) in [
        ("reward", (|l: &EpisodeLog| l.metrics.reward) as fn(&EpisodeLog) -> f64),
        ("length", |l: &EpisodeLog| f64::from(l.metrics.length)),
    ] {
        let vals: Vec<Vec<f64>> = runs.iter().map(|r| r.iter().map(get).collect()).collect();
        let (mean, sd) = mean_sd(&vals, 10);
        let x: Vec<f64> = (0..mean.len()).map(|i| i as f64).collect();
        let series = [Series { label: label.to_string(), x, mean, sd: if runs.len() > 1 { sd } else { Vec::new() } }];
        let runs_note = if runs.len() > 1 { format!(", {} runs, mean ± SD", runs.len()) } else { String::new() };
        let (title, ylabel) = match name {
            "reward" => (format!("Episode reward{runs_note} (10-episode moving average)"), "reward per episode"),
            _ => (format!("Episode length{runs_note} (10-episode moving average)"), "length (steps of 50 ms)"),
        };
        let png = line_chart_png(&title, "episode", ylabel, &series)
            .map_err(|source| RlError::Plot { what: "a plot", source })?;
        write_atomic(&dir.join(format!("{name}.png")), &png)?;
        let svg = line_chart_svg(&title, "episode", ylabel, &series)
            .map_err(|source| RlError::Plot { what: "a plot", source })?;
        write_atomic(&dir.join(format!("{name}.svg")), svg.as_bytes())?;
    }
    Ok(())
}

/// Episodes per scenario 0–5 that the exported policy drives itself to
/// add its own states to the calibration set (every third step). Measured
/// on the eight seeds of the main job (docs/weights.md): with 10 instead of
/// 3 the mean float-vs-int8 error stayed (1.81° against 1.78°), the largest
/// fell from 14.8° to 11.0° on average, and the int8 success came within
/// 0.6 points of float on all eight seeds (with 3: seven, seed 1 −1.2).
pub const EXPORT_POLICY_EPISODES: u64 = 10;

/// Quantises `net` with a calibration set from the simulator, writes the
/// blob, and compares it with the float net on a separate set.
///
/// # Errors
/// I/O or a blob that does not validate.
pub fn export(net: &FloatNet, state: &TrainState, path: &Path) -> Result<(Vec<u8>, QuantReport)> {
    let kind = if net.input_shape[1] > 1 { ObsKind::Image } else { ObsKind::Compact };
    let (n_cal, n_test) = if kind == ObsKind::Image { (200, 100) } else { (3000, 2000) };
    // The guided lane-keeper set and the states the policy itself visits:
    // a trained actor's activations span more than the scripted driver's.
    let mut calib = calibration_set(kind, n_cal, 3, state.config.seed ^ 0xCA11);
    // (Vector policies only: the float CNN forward is too slow for rollouts.)
    if kind == ObsKind::Compact {
        calib.extend(policy_states(net, kind, EXPORT_POLICY_EPISODES, 3, state.config.seed ^ 0xCA12)?);
    }
    let mut test = calibration_set(kind, n_test, 7, state.config.seed ^ 0x7E57);
    if kind == ObsKind::Compact {
        test.extend(policy_states(net, kind, 2, 7, state.config.seed ^ 0x7E58)?);
    }
    let mut q = quantize(net, &calib);
    let method = format!("{:?}", state.config.method).to_lowercase();
    q.provenance = (method, state.config.seed, state.steps, weights_id(state));
    let blob = q.to_blob();
    let report = compare::<18_000>(net, &blob, &test)?;
    write_atomic(path, &blob)?;
    Ok((blob, report))
}

/// The weights' identity a blob exported from `state` carries (and a
/// session's manifest records as `policy_id`): CRC-32 of the actor's
/// parameters as trained.
#[must_use]
pub fn weights_id(state: &TrainState) -> u32 {
    firmware_core::crc::crc32(
        &state.agent.nets.first().into_iter().flatten().flatten().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>(),
    )
}

/// Raw observations every `stride`-th step of `episodes` episodes per
/// scenario 0–5 driven by `net` alone at 20 Hz.
///
/// # Errors
/// Scenario loading.
pub fn policy_states(net: &FloatNet, kind: ObsKind, episodes: u64, stride: usize, seed: u64) -> Result<Vec<Vec<f32>>> {
    use hugdrl_sim::{scenario::Scenario, Env, SimConfig};
    let obs_kind = kind;
    let none = hugdrl_sim::Normaliser::default();
    let mut out = Vec::new();
    let mut obs = Vec::new();
    for sc in 0..6 {
        let mut env = Env::new(Scenario::built_in(sc)?, SimConfig::default())?;
        for k in 0..episodes {
            env.reset(hugdrl_sim::episode_seed(seed ^ sc as u64, k));
            let mut t = 0;
            loop {
                hugdrl_sim::observe_env(&env, obs_kind, &none, &mut obs);
                if t % stride.max(1) == 0 {
                    out.push(obs.clone());
                }
                t += 1;
                let s = env.step(f64::from(net.alpha(&obs)))?;
                if s.terminated || s.truncated {
                    break;
                }
            }
        }
    }
    Ok(out)
}

/// The first setting (dotted path, as in `config.toml`) whose value differs
/// between two configurations, with both values.
#[must_use]
pub fn first_difference(a: &TrainConfig, b: &TrainConfig) -> Option<(String, String, String)> {
    fn walk(path: &str, a: &toml::Value, b: &toml::Value) -> Option<(String, String, String)> {
        match (a, b) {
            (toml::Value::Table(x), toml::Value::Table(y)) => {
                let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                keys.into_iter().find_map(|k| {
                    let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => walk(&p, u, v),
                        (u, v) => Some((p, show(u), show(v))),
                    }
                })
            }
            _ if a == b => None,
            _ => Some((path.to_owned(), value(a), value(b))),
        }
    }
    // An `f32` field widened to f64 prints as the f32 it is.
    fn value(v: &toml::Value) -> String {
        match v {
            toml::Value::Float(x) if f64::from(*x as f32) == *x => (*x as f32).to_string(),
            other => other.to_string(),
        }
    }
    fn show(v: Option<&toml::Value>) -> String {
        v.map_or_else(|| "(none)".into(), value)
    }
    let (x, y) = (toml::Value::try_from(a).ok()?, toml::Value::try_from(b).ok()?);
    walk("", &x, &y)
}

/// Trains in `dir` (resuming from its checkpoint if `resume`), then exports
/// and evaluates. `progress` is called after every episode.
///
/// # Errors
/// Training, I/O or evaluation failures.
pub fn run(
    config: TrainConfig,
    dir: &Path,
    resume: bool,
    eval: &EvalConfig,
    device: &Device,
    progress: &mut dyn FnMut(&TrainState),
) -> Result<JobReport> {
    std::fs::create_dir_all(dir).map_err(|source| RlError::Io { what: "creating", path: dir.to_path_buf(), source })?;
    hugdrl_sim::io::remove_stale_temporaries(dir).map_err(|source| RlError::Io {
        what: "cleaning",
        path: dir.to_path_buf(),
        source,
    })?;
    let ckpt = dir.join(files::CHECKPOINT);
    let mut trainer = if resume {
        let mut t = Trainer::resume(&ckpt, device)?;
        // A larger budget extends the run; every other setting must match.
        let budget = |c: &TrainConfig| TrainConfig { max_steps: 0, episodes: 0, ..c.clone() };
        if let Some((field, trained, asked)) = first_difference(&budget(&t.state.config), &budget(&config)) {
            let diff = Box::new(crate::error::ResumeDiff { config: dir.join(files::CONFIG), field, trained, asked });
            return Err(RlError::Resume { checkpoint: ckpt, diff });
        }
        if config.max_steps < t.state.steps {
            return Err(RlError::ResumeShorter { checkpoint: ckpt, trained: t.state.steps, asked: config.max_steps });
        }
        t.state.config = config.clone();
        t
    } else {
        Trainer::new(config.clone(), device)?
    };
    let cfg_text = toml::to_string(&config)?;
    write_atomic(&dir.join(files::CONFIG), cfg_text.as_bytes())?;
    trainer.set_checkpoint(ckpt);
    let t0 = std::time::Instant::now();
    let log_path = dir.join(files::EPISODES);
    trainer.run(&mut |st: &TrainState| {
        progress(st);
        if st.config.checkpoint_every > 0 && st.episode.is_multiple_of(st.config.checkpoint_every) {
            let _ = write_log(&log_path, &st.log);
        }
    })?;
    let train_s = t0.elapsed().as_secs_f64();
    let st = &trainer.state;
    write_log(&log_path, &st.log)?;
    if !st.log.is_empty() {
        write_curves(dir, st.config.method.display_name(), &[&st.log])?;
    }
    let net = trainer.float_policy();
    let mut report = JobReport {
        dir: dir.to_path_buf(),
        episodes: st.episode,
        steps: st.steps,
        quant: None,
        saturation: trainer.actor_saturation(SATURATION_STATES)?,
        float_eval: Vec::new(),
        int8_eval: Vec::new(),
        pendulum: None,
        train_s,
        eval_episodes: eval.episodes,
    };
    match st.config.env {
        EnvKind::Pendulum => {
            let tail: Vec<f64> = st.log.iter().rev().take(10).map(|l| l.metrics.reward).collect();
            let train_mean = tail.iter().sum::<f64>() / tail.len().max(1) as f64;
            let eval_mean = pendulum_eval(&trainer, 10)?;
            report.pendulum = Some((train_mean, eval_mean));
            let blob = hugdrl_policy::quantize(&net, &pendulum_calibration()).to_blob();
            write_atomic(&dir.join(files::POLICY), &blob)?;
        }
        EnvKind::Driving => {
            let (blob, q) = export(&net, st, &dir.join(files::POLICY))?;
            report.quant = Some(q);
            let mut float = net.clone();
            report.float_eval = evaluate(&mut float, st.config.observation, eval)?;
            let mut int8 = Int8Policy::new(&blob)?;
            report.int8_eval = evaluate(&mut int8, st.config.observation, eval)?;
            write_eval(dir, &report)?;
        }
    }
    Ok(report)
}

/// Writes `eval.md` and the success heat map.
///
/// # Errors
/// I/O.
pub fn write_eval(dir: &Path, r: &JobReport) -> Result<()> {
    let mut md = String::from("# Evaluation\n\n");
    md.push_str("Randomised spawns, 50 Hz, no human.");
    if let Some(q) = &r.quant {
        let _ = write!(md, " The exported blob: {q} (held out: guided drives and the policy's own).");
    }
    if let Some(sat) = &r.saturation {
        let _ = write!(md, " The actor at the end of training: {sat}.");
    }
    md.push_str("\n\n");
    md.push_str(&table(&[("float", &r.float_eval), ("int8", &r.int8_eval)]));
    write_atomic(&dir.join(files::EVAL), md.as_bytes())?;
    let cols: Vec<String> =
        r.float_eval.iter().map(|s| format!("scenario {}", s.scenario)).chain(["all".to_string()]).collect();
    let row = |e: &[ScenarioResult]| -> Vec<f64> {
        e.iter().map(ScenarioResult::success_rate).chain([overall_success(e)]).collect()
    };
    let png = heatmap_png(
        "Success rate, randomised spawns at 50 Hz",
        &["float".to_string(), "int8".to_string()],
        &cols,
        &[row(&r.float_eval), row(&r.int8_eval)],
    )
    .map_err(|source| RlError::Plot { what: "the heat map", source })?;
    write_atomic(&dir.join("success.png"), &png)?;
    Ok(())
}

/// Pendulum observations for the quantiser's calibration: a grid of angles
/// and speeds.
#[must_use]
pub fn pendulum_calibration() -> Vec<Vec<f32>> {
    let mut v = Vec::new();
    for i in 0..64 {
        for j in 0..17 {
            let th = -std::f32::consts::PI + 2.0 * std::f32::consts::PI * i as f32 / 63.0;
            let w = -8.0 + j as f32;
            v.push(vec![M::cosf(th), M::sinf(th), w]);
        }
    }
    v
}

/// Mean return of `episodes` deterministic (noise-free) pendulum episodes.
///
/// # Errors
/// Network failures.
pub fn pendulum_eval(t: &Trainer, episodes: u64) -> Result<f64> {
    use super::env::{Pendulum, RlEnv};
    let mut env = Pendulum::new();
    let mut obs = Vec::new();
    let mut total = 0.0;
    for k in 0..episodes {
        env.reset(k, 0x5045_4e44 + k)?;
        loop {
            env.observe(&mut obs);
            let a = t.agent.act(&obs)?;
            if env.step(a, crate::env::Control::Switch)?.truncated {
                break;
            }
        }
        total += env.metrics().reward;
    }
    Ok(total / episodes.max(1) as f64)
}

/// Whether `o` is the compact observation (for messages).
#[must_use]
pub fn observation_name(o: ObsKind) -> &'static str {
    match o {
        ObsKind::Compact => "compact vector",
        ObsKind::Image => "semantic image",
    }
}
