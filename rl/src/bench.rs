//! The TD3 update's time, the figure `hugdrl bench td3` sets beside
//! PyTorch's and JAX's.

use crate::error::{Result, RlError};
use crate::replay::{Batch, Replay, Transition};
use crate::td3::{Agent, GuidanceConfig, Method, ObsShape, Td3Config};
use hugdrl_sim::rng::Rng;
use std::time::Instant;

/// Milliseconds per TD3 update (critic every call, actor and targets every
/// second) of hugdrl's Hug-DRL agent on a random replay minibatch of 128,
/// measured over `updates` updates after 5 warm-up updates.
///
/// # Errors
/// candle failures.
pub fn td3_update_ms(obs: ObsShape, updates: usize) -> Result<f64> {
    let mut rng = Rng::seed_from_u64(0);
    let device = candle_core::Device::Cpu;
    let mut agent =
        Agent::new(Method::HugDrl, Td3Config::default(), GuidanceConfig::default(), obs, &mut rng, &device)?;
    let d = obs.len();
    let mut replay = Replay::new(1024, d);
    for _ in 0..1024 {
        let s: Vec<f32> = (0..d).map(|_| rng.uniform() as f32).collect();
        let s2: Vec<f32> = (0..d).map(|_| rng.uniform() as f32).collect();
        replay.push(Transition {
            obs: &s,
            action: rng.uniform() as f32,
            reward: rng.normal() as f32,
            done: rng.chance(0.05),
            next_obs: &s2,
            human: rng.chance(0.3),
            steps: 1,
        });
    }
    let mut b = Batch::default();
    for _ in 0..5 {
        replay.sample_into(128, &mut rng, &mut b);
        agent.update(&b, 1, &mut rng)?;
    }
    let start = Instant::now();
    for _ in 0..updates.max(1) {
        replay.sample_into(128, &mut rng, &mut b);
        agent.update(&b, 1, &mut rng)?;
    }
    Ok(start.elapsed().as_secs_f64() * 1e3 / updates.max(1) as f64)
}

/// `hugdrl bench td3`: hugdrl's update against PyTorch's
/// (`scripts/td3_pytorch.py`) in interleaved rounds.
#[derive(Clone, Debug)]
pub struct Td3Bench {
    /// MLP updates per side and round.
    pub updates: usize,
    /// CNN updates per side and round.
    pub cnn_updates: usize,
    /// Rounds.
    pub rounds: usize,
    /// The Python with PyTorch.
    pub python: std::path::PathBuf,
    /// The reference script.
    pub script: std::path::PathBuf,
}

/// Per case, each round's (hugdrl ms, PyTorch ms).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Td3BenchReport {
    /// The compact MLP.
    pub mlp: Vec<(f64, f64)>,
    /// The paper CNN.
    pub cnn: Vec<(f64, f64)>,
    /// Updates per side and round (MLP, CNN).
    pub updates: (usize, usize),
    /// Logical cores.
    pub cores: usize,
}

/// The reference script's one line of output.
#[derive(serde::Deserialize)]
struct TorchTiming {
    ms_per_update: f64,
}

fn torch_ms(cfg: &Td3Bench, case: &str, n: usize, threads: usize) -> Result<f64> {
    let command = format!("{} {} --case {case}", cfg.python.display(), cfg.script.display());
    let failed = |message: String| RlError::Reference { command: command.clone(), message };
    let out = std::process::Command::new(&cfg.python)
        .arg(&cfg.script)
        .args(["--case", case, "--updates", &n.to_string()])
        .env("RAYON_NUM_THREADS", threads.to_string())
        .output()
        .map_err(|e| failed(format!("could not run: {e}")))?;
    if !out.status.success() {
        return Err(failed(String::from_utf8_lossy(&out.stderr).into_owned()));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().rev().find(|l| l.trim_start().starts_with('{')).unwrap_or_default();
    let t: TorchTiming =
        serde_json::from_str(line).map_err(|e| failed(format!("no ms_per_update in its output ({e}): {text}")))?;
    Ok(t.ms_per_update)
}

/// hugdrl's update in a pool of `threads` (as `hugdrl train` chooses: one
/// for the compact networks, every core for the CNN). The engine sizes its
/// passes from RAYON_NUM_THREADS, so it is set to the pool's size.
fn hugdrl_ms(threads: usize, obs: ObsShape, n: usize) -> Result<f64> {
    std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RlError::Reference { command: format!("a pool of {threads} threads"), message: e.to_string() })?;
    pool.install(|| td3_update_ms(obs, n))
}

/// Runs the rounds, reporting each through `log`.
///
/// # Errors
/// The Python side fails or prints no timing, or a network error.
pub fn td3_bench(cfg: &Td3Bench, mut log: impl FnMut(&str)) -> Result<Td3BenchReport> {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let rounds = cfg.rounds.max(1);
    log(&format!("TD3 update, batch 128, {cores} cores: hugdrl (candle) and PyTorch in this run, {rounds} rounds"));
    let mut r = Td3BenchReport { updates: (cfg.updates, cfg.cnn_updates), cores, ..Td3BenchReport::default() };
    for round in 1..=rounds {
        let h = hugdrl_ms(1, ObsShape::Vector(27), cfg.updates)?;
        let t = torch_ms(cfg, "mlp", cfg.updates, cores)?;
        log(&format!("round {round} MLP: hugdrl {h:.2} ms, PyTorch {t:.2} ms ({:.2}×)", t / h));
        r.mlp.push((h, t));
        let h = hugdrl_ms(cores, ObsShape::Image { rows: 45, cols: 80 }, cfg.cnn_updates)?;
        let t = torch_ms(cfg, "cnn", cfg.cnn_updates, cores)?;
        log(&format!("round {round} CNN: hugdrl {h:.1} ms, PyTorch {t:.1} ms ({:.2}×)", t / h));
        r.cnn.push((h, t));
    }
    Ok(r)
}

/// The round with the median ratio (PyTorch ÷ hugdrl), and every round's ratio.
fn median_round(v: &[(f64, f64)]) -> ((f64, f64), String) {
    let mut v = v.to_vec();
    v.sort_by(|a, b| (a.1 / a.0).total_cmp(&(b.1 / b.0)));
    let all = v.iter().map(|(h, t)| format!("{:.2}×", t / h)).collect::<Vec<_>>().join(", ");
    (v.get(v.len() / 2).copied().unwrap_or((f64::NAN, f64::NAN)), all)
}

impl std::fmt::Display for Td3BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ((mlp_h, mlp_t), mlp_all) = median_round(&self.mlp);
        let ((cnn_h, cnn_t), cnn_all) = median_round(&self.cnn);
        let verdict = |r: f64, target: f64| if r >= target { "met" } else { "not met" };
        let (cores, rounds, (updates, cnn_updates)) = (self.cores, self.mlp.len(), self.updates);
        write!(
            f,
            "| case | hugdrl (candle-core) ms/update | PyTorch ms/update | speed-up (PyTorch ÷ hugdrl) | every round | target | verdict |\n|---|---|---|---|---|---|---|\n\
             | compact MLP (actor 27-64-64-1, critics 28-256-256-1) | {mlp_h:.2} | {mlp_t:.2} | {:.2}× | {mlp_all} | ≥ 2× | {} |\n\
             | paper CNN (actor conv 6/16, critics 3601-256-256-256-1) | {cnn_h:.1} | {cnn_t:.1} | {:.2}× | {cnn_all} | ≥ 1.25× | {} |\n\n\
             Measured with `cargo run --release -p hugdrl -- bench td3 --write docs/benchmarks.md` on {cores} cores, \
             both implementations in the same run: {rounds} rounds, each timing hugdrl and then PyTorch on both cases \
             ({updates} MLP and {cnn_updates} CNN updates per side and round, after warm-up); the row is the round with \
             the median ratio. hugdrl on one thread for the MLP and {cores} for the CNN, PyTorch on its default of {cores}. \
             An update is one critic step on both critics plus, every second update, the actor step and the \
             Polyak averaging, as in `rl/src/td3.rs`; the reference is `scripts/td3_pytorch.py`.\n",
            mlp_t / mlp_h,
            verdict(mlp_t / mlp_h, 2.0),
            cnn_t / cnn_h,
            verdict(cnn_t / cnn_h, 1.25)
        )
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_reference_scripts_timing_line_parses() {
        let t: super::TorchTiming =
            serde_json::from_str(r#"{"case": "mlp", "ms_per_update": 1.25, "threads": 2}"#).unwrap();
        assert!((t.ms_per_update - 1.25).abs() < 1e-12);
    }
}
