//! The TD3 update's time, the figure `hugdrl bench td3` sets beside
//! PyTorch's and JAX's, each at its best setting.

use crate::error::{Result, RlError};
use crate::replay::{Batch, Replay, Transition};
use crate::td3::{Agent, GuidanceConfig, Method, ObsShape, Td3Config};
use hugdrl_sim::rng::Rng;
use std::path::{Path, PathBuf};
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

/// A peer of `hugdrl bench td3`: a reference script under one setting.
#[derive(Clone, Debug, PartialEq)]
pub struct Peer {
    /// How the report names it ("PyTorch eager, 1 thread").
    pub name: String,
    /// The script (`scripts/td3_pytorch.py`, `scripts/td3_jax.py`).
    pub script: PathBuf,
    /// Its arguments besides `--case` and `--updates`.
    pub args: Vec<String>,
    /// Environment it runs with.
    pub env: Vec<(String, String)>,
}

/// The peers at their best settings on `cores` cores: PyTorch eager and
/// `torch.compile` at 1 and at every thread, the latter with OpenMP's
/// threads passive too (spinning ones ran 10–55× slower on a loaded
/// machine), and JAX's `jax.jit` at 1 and at every thread.
#[must_use]
pub fn peers(torch: &Path, jax: &Path, cores: usize) -> Vec<Peer> {
    let peer = |name: String, script: &Path, args: &[&str], passive: bool| Peer {
        name,
        script: script.to_path_buf(),
        args: args.iter().map(|a| (*a).to_string()).collect(),
        env: if passive { vec![("OMP_WAIT_POLICY".into(), "passive".into())] } else { Vec::new() },
    };
    let all = cores.to_string();
    let mut v = Vec::new();
    for (compile, label) in [(false, "PyTorch eager"), (true, "torch.compile")] {
        let c: &[&str] = if compile { &["--compile"] } else { &[] };
        v.push(peer(format!("{label}, 1 thread"), torch, &[&["--threads", "1"], c].concat(), false));
        if cores > 1 {
            v.push(peer(
                format!("{label}, {cores} threads"),
                torch,
                &[&["--threads", all.as_str()], c].concat(),
                false,
            ));
            v.push(peer(
                format!("{label}, {cores} threads, OMP_WAIT_POLICY=passive"),
                torch,
                &[&["--threads", all.as_str()], c].concat(),
                true,
            ));
        }
    }
    v.push(peer("JAX jax.jit, 1 thread".into(), jax, &["--threads", "1"], false));
    if cores > 1 {
        v.push(peer(format!("JAX jax.jit, {cores} threads"), jax, &[], false));
    }
    v
}

/// `hugdrl bench td3`: hugdrl's update against every peer in interleaved
/// rounds.
#[derive(Clone, Debug)]
pub struct Td3Bench {
    /// MLP updates per side and round.
    pub updates: usize,
    /// CNN updates per side and round.
    pub cnn_updates: usize,
    /// Rounds.
    pub rounds: usize,
    /// The Python with PyTorch and JAX.
    pub python: PathBuf,
    /// The peers.
    pub peers: Vec<Peer>,
}

/// One case's timings (NaN: the peer did not run, [`CaseTimes::failed`]
/// says why). A round times hugdrl before the first peer and after every
/// peer, so that each peer stands between two timings of hugdrl seconds
/// apart: this machine's speed drifts by up to 2× over a minute, and a
/// round of every peer takes a minute or two.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CaseTimes {
    /// hugdrl, per round: peers + 1 timings, the i-th just before peer i.
    pub hugdrl: Vec<Vec<f64>>,
    /// Per peer (in [`Td3Bench::peers`]' order), per round.
    pub peers: Vec<Vec<f64>>,
    /// Per peer, why it did not run (None: it ran).
    pub failed: Vec<Option<String>>,
}

/// What `hugdrl bench td3` measured.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Td3BenchReport {
    /// The peers' names.
    pub peers: Vec<String>,
    /// The compact MLP.
    pub mlp: CaseTimes,
    /// The paper CNN.
    pub cnn: CaseTimes,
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

fn peer_ms(python: &Path, peer: &Peer, case: &str, n: usize) -> Result<f64> {
    let command = format!("{} {} --case {case} {}", python.display(), peer.script.display(), peer.args.join(" "));
    let failed = |message: String| RlError::Reference { command: command.clone(), message };
    let out = std::process::Command::new(python)
        .arg(&peer.script)
        .args(["--case", case, "--updates", &n.to_string()])
        .args(&peer.args)
        .envs(peer.env.iter().map(|(k, v)| (k, v)))
        .output()
        .map_err(|e| failed(format!("could not run: {e}")))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(failed(err.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or_default().to_string()));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().rev().find(|l| l.trim_start().starts_with('{')).unwrap_or_default();
    let t: TorchTiming =
        serde_json::from_str(line).map_err(|e| failed(format!("no ms_per_update in its output ({e}): {text}")))?;
    Ok(t.ms_per_update)
}

/// hugdrl's update in a pool of `threads`, as `hugdrl train` sets it up
/// ([`set_tensor_threads`](crate::train::set_tensor_threads)). The engine
/// sizes its passes from RAYON_NUM_THREADS, so it is set to the pool's size.
fn hugdrl_ms(threads: usize, obs: ObsShape, n: usize) -> Result<f64> {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
    std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RlError::Reference { command: format!("a pool of {threads} threads"), message: e.to_string() })?;
    pool.install(|| td3_update_ms(obs, n))
}

/// Runs the rounds, reporting each through `log`. A peer that fails (its
/// package missing, say) is dropped with its reason, which the report prints.
///
/// # Errors
/// A network error on hugdrl's side.
pub fn td3_bench(cfg: &Td3Bench, mut log: impl FnMut(&str)) -> Result<Td3BenchReport> {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let rounds = cfg.rounds.max(1);
    log(&format!(
        "TD3 update, batch 128, {cores} cores: hugdrl and {} peer settings in this run, {rounds} rounds",
        cfg.peers.len()
    ));
    let n = cfg.peers.len();
    let empty = || CaseTimes { peers: vec![Vec::new(); n], failed: vec![None; n], ..CaseTimes::default() };
    let mut r = Td3BenchReport {
        peers: cfg.peers.iter().map(|p| p.name.clone()).collect(),
        mlp: empty(),
        cnn: empty(),
        updates: (cfg.updates, cfg.cnn_updates),
        cores,
    };
    let cases = [
        ("mlp", ObsShape::Vector(27), cores, cfg.updates),
        ("cnn", ObsShape::Image { rows: 45, cols: 80 }, cores, cfg.cnn_updates),
    ];
    for round in 1..=rounds {
        for (case, obs, threads, updates) in cases {
            let times = if case == "mlp" { &mut r.mlp } else { &mut r.cnn };
            let mut h = hugdrl_ms(threads, obs, updates)?;
            let mut around = vec![h];
            log(&format!("round {round} {case}: hugdrl {h:.2} ms"));
            for (i, peer) in cfg.peers.iter().enumerate() {
                if times.failed[i].is_some() {
                    times.peers[i].push(f64::NAN);
                    around.push(h);
                    continue;
                }
                match peer_ms(&cfg.python, peer, case, updates) {
                    Ok(t) => {
                        let after = hugdrl_ms(threads, obs, updates)?;
                        let beside = 0.5 * (h + after);
                        log(&format!(
                            "round {round} {case}: {} {t:.2} ms, hugdrl {after:.2} ms after it ({:.2}× hugdrl's \
                             mean beside it)",
                            peer.name,
                            t / beside
                        ));
                        times.peers[i].push(t);
                        h = after;
                        around.push(h);
                    }
                    Err(e) => {
                        log(&format!("round {round} {case}: {} failed: {e}", peer.name));
                        times.failed[i] = Some(e.to_string());
                        times.peers[i].push(f64::NAN);
                        around.push(h);
                    }
                }
            }
            times.hugdrl.push(around);
        }
    }
    Ok(r)
}

fn median(v: &[f64]) -> f64 {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else if v.len() % 2 == 1 {
        v[v.len() / 2]
    } else {
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    }
}

impl CaseTimes {
    /// Peer `i`'s ms in round `k` over the mean of hugdrl's two timings
    /// beside it (NaN where the peer did not run).
    #[must_use]
    pub fn ratio(&self, i: usize, k: usize) -> f64 {
        let t = self.peers.get(i).and_then(|p| p.get(k)).copied().unwrap_or(f64::NAN);
        let h = self.hugdrl.get(k).map_or(f64::NAN, |r| match (r.get(i), r.get(i + 1)) {
            (Some(a), Some(b)) => 0.5 * (a + b),
            _ => f64::NAN,
        });
        t / h
    }

    /// Peer `i`'s ratios, one per round.
    #[must_use]
    pub fn ratios(&self, i: usize) -> Vec<f64> {
        (0..self.hugdrl.len()).map(|k| self.ratio(i, k)).collect()
    }

    /// Each round's speed-up over its fastest peer: the smallest of the
    /// round's ratios.
    #[must_use]
    pub fn round_speedups(&self) -> Vec<f64> {
        (0..self.hugdrl.len())
            .map(|k| {
                (0..self.peers.len()).map(|i| self.ratio(i, k)).filter(|r| r.is_finite()).fold(f64::INFINITY, f64::min)
            })
            .filter(|x| x.is_finite())
            .collect()
    }

    /// The peer with the lowest median ratio.
    #[must_use]
    pub fn fastest(&self) -> Option<usize> {
        (0..self.peers.len())
            .filter(|&i| median(&self.ratios(i)).is_finite())
            .min_by(|&a, &b| median(&self.ratios(a)).total_cmp(&median(&self.ratios(b))))
    }

    /// hugdrl's median over every timing of every round.
    fn hugdrl_median(&self) -> f64 {
        median(&self.hugdrl.concat())
    }
}

/// Speed-up over the fastest peer that the targets ask for, both cases.
pub const TD3_SPEEDUP_TARGET: f64 = 1.5;

impl std::fmt::Display for Td3BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (cores, (updates, cnn_updates)) = (self.cores, self.updates);
        let cases = [
            (&*format!("compact MLP (actor 27-64-64-1, critics 28-256-256-1), hugdrl on {cores} threads"), &self.mlp),
            (
                &*format!("paper CNN (actor conv 6/16, critics 3601-256-256-256-1), hugdrl on {cores} threads"),
                &self.cnn,
            ),
        ];
        for (name, t) in cases {
            let h = t.hugdrl_median();
            writeln!(
                f,
                "**{name}**\n\n| implementation | ms/update, median | ÷ hugdrl beside it, median round |\n|---|---|---|"
            )?;
            writeln!(f, "| hugdrl | {h:.2} | 1.00 |")?;
            for (i, p) in self.peers.iter().enumerate() {
                match &t.failed[i] {
                    Some(why) => writeln!(f, "| {p} | not measured: {} | |", why.replace('|', "/"))?,
                    None => {
                        let m = median(&t.peers[i]);
                        writeln!(f, "| {p} | {m:.2} | {:.2} |", median(&t.ratios(i)))?;
                    }
                }
            }
            let speedups = t.round_speedups();
            let every = speedups.iter().map(|x| format!("{x:.2}×")).collect::<Vec<_>>().join(", ");
            let s = median(&speedups);
            match t.fastest() {
                Some(i) => writeln!(
                    f,
                    "\nFastest peer: {} ({:.2} ms, {:.2}× hugdrl beside it). hugdrl's speed-up over the fastest \
                     peer of each round: {s:.2}× by the median round (every round: {every}); target ≥ \
                     {TD3_SPEEDUP_TARGET}×: {}.\n",
                    self.peers[i],
                    median(&t.peers[i]),
                    median(&t.ratios(i)),
                    if s >= TD3_SPEEDUP_TARGET { "met" } else { "not met" }
                )?,
                None => writeln!(f, "\nNo peer ran.\n")?,
            }
        }
        writeln!(
            f,
            "Measured with `cargo run --release -p hugdrl -- bench td3 --python target/py-torch/bin/python --write \
             docs/benchmarks.md` (`scripts/bench-setup.sh` installs the peers) on {cores} cores, every implementation \
             in the same run: {} rounds on both cases, each timing hugdrl before the first peer and after every \
             peer, a peer's ratio taken over the mean of hugdrl's two timings beside it ({updates} MLP and \
             {cnn_updates} CNN updates a timing, after warm-up; a peer's compilation is outside its timing). An \
             update is one critic step on both critics plus, every second update, the actor step and the Polyak \
             averaging, as in `rl/src/td3.rs`; the peers are `scripts/td3_pytorch.py` and `scripts/td3_jax.py`.",
            self.mlp.hugdrl.len()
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

    /// A peer's ratio is over hugdrl's two timings beside it; the speed-up
    /// of a round is its smallest ratio among the peers that ran; the
    /// fastest peer is the one with the lowest median ratio.
    #[test]
    fn speedups_are_over_each_rounds_fastest_peer_against_hugdrl_beside_it() {
        let t = super::CaseTimes {
            // Round 2's machine slows down while peer 0 runs.
            hugdrl: vec![vec![1.0, 1.0, 1.0], vec![1.0, 3.0, 3.0], vec![1.0, 1.0, 1.0]],
            peers: vec![vec![3.0, 4.0, 3.0], vec![1.5, f64::NAN, 2.5]],
            failed: vec![None, None],
        };
        assert_eq!(t.ratio(0, 1), 2.0);
        assert!(t.ratio(1, 1).is_nan());
        assert_eq!(t.round_speedups(), vec![1.5, 2.0, 2.5]);
        assert_eq!(t.fastest(), Some(1));
        assert_eq!(t.hugdrl_median(), 1.0);
        let none = super::CaseTimes {
            hugdrl: vec![vec![1.0, 1.0]],
            peers: vec![vec![f64::NAN]],
            failed: vec![Some("x".into())],
        };
        assert!(none.round_speedups().is_empty() && none.fastest().is_none());
    }
}
