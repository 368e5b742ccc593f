//! Evaluation of a float or int8 policy over the unseen scenarios 1–5 with
//! randomised spawns, at the paper's 50 Hz test rate, without a human: the
//! metrics of the paper's Fig. 6 (success rate, mean |yaw rate|, mean
//! |lateral acceleration|).

use crate::error::Result;
use hugdrl_policy::FloatNet;
use hugdrl_sim::scenario::Scenario;
use hugdrl_sim::{episode_seed, observe_env, Normaliser, ObsKind, SpawnAugment};
use hugdrl_sim::{Env, Outcome, SimConfig, TEST_HZ};
use serde::Serialize;

/// Randomised spawns per test scenario of the default evaluation. One
/// episode takes a few milliseconds (100 spawns of five scenarios: under a
/// second), so the estimate is cheap to make precise: with 20 spawns per
/// scenario an 80 % success rate over the five has a binomial standard
/// error of 4 points, with 100 of 1.8, and "int8 within 1 point of float"
/// means within 5 episodes, not within 1.
pub const EVAL_EPISODES: u32 = 100;

/// Evaluation settings.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalConfig {
    /// Scenarios (paper: 1–5).
    pub scenarios: Vec<usize>,
    /// Randomised episodes per scenario.
    pub episodes: u32,
    /// Control rate, Hz (paper's testing: 50).
    pub control_hz: f64,
    /// Spawn seed base.
    pub seed: u64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self { scenarios: vec![1, 2, 3, 4, 5], episodes: EVAL_EPISODES, control_hz: TEST_HZ, seed: 0x4556_414c }
    }
}

/// One scenario's results.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ScenarioResult {
    /// Scenario index.
    pub scenario: usize,
    /// Episodes run.
    pub episodes: u32,
    /// Successful episodes.
    pub successes: u32,
    /// Collisions with vehicles.
    pub vehicle_collisions: u32,
    /// Collisions with pedestrians.
    pub pedestrian_collisions: u32,
    /// Road departures.
    pub off_road: u32,
    /// Time limits.
    pub time_limits: u32,
    /// Mean over episodes of the mean |yaw rate|, rad/s.
    pub mean_abs_yaw_rate_rps: f64,
    /// Mean over episodes of the mean |lateral acceleration|, m/s².
    pub mean_abs_lat_acc_mps2: f64,
    /// Mean episodic reward.
    pub mean_reward: f64,
}

impl ScenarioResult {
    /// Success rate in [0, 1].
    #[must_use]
    pub fn success_rate(&self) -> f64 {
        f64::from(self.successes) / f64::from(self.episodes.max(1))
    }
}

/// Overall success rate of a set of results.
#[must_use]
pub fn overall_success(r: &[ScenarioResult]) -> f64 {
    let (s, n) = r.iter().fold((0, 0), |(s, n), x| (s + x.successes, n + x.episodes));
    f64::from(s) / f64::from(n.max(1))
}

/// A steering policy on raw (unnormalised) observations.
pub trait Steer {
    /// α ∈ [0, 1] for observation `obs`.
    ///
    /// # Errors
    /// Policy failures (an int8 input out of range, say).
    fn alpha(&mut self, obs: &[f32]) -> Result<f32>;
}

impl Steer for FloatNet {
    fn alpha(&mut self, obs: &[f32]) -> Result<f32> {
        Ok(FloatNet::alpha(self, obs))
    }
}

/// The firmware-core int8 policy from a blob (the ECU's code).
#[derive(Debug)]
pub struct Int8Policy<'a> {
    policy: firmware_core::policy::Policy<'a, 18_000>,
    scratch: Box<firmware_core::policy::Scratch<18_000>>,
}

impl<'a> Int8Policy<'a> {
    /// Validates `blob`.
    ///
    /// # Errors
    /// The blob's validation error.
    pub fn new(blob: &'a [u8]) -> Result<Self> {
        let policy = firmware_core::policy::Policy::from_bytes(blob)?;
        Ok(Self { policy, scratch: Box::new(firmware_core::policy::Scratch::new()) })
    }

    /// Input elements.
    #[must_use]
    pub fn input_len(&self) -> usize {
        self.policy.input_len()
    }
}

impl Steer for Int8Policy<'_> {
    fn alpha(&mut self, obs: &[f32]) -> Result<f32> {
        Ok(self.policy.infer(obs, &mut self.scratch)?.alpha)
    }
}

/// Runs `policy` over `cfg`'s scenarios; `observation` selects the input.
///
/// # Errors
/// Scenario loading or policy failures.
pub fn evaluate(policy: &mut dyn Steer, observation: ObsKind, cfg: &EvalConfig) -> Result<Vec<ScenarioResult>> {
    evaluate_augmented(policy, observation, cfg, &SpawnAugment::default())
}

/// [`evaluate`] on spawns changed by `augment` after each reset: a policy
/// on the training scenario with its run's augmentation
/// ([`crate::config::TrainConfig::augment`]), at the test rate and on the
/// evaluation's seeds, measures how well it learned the training task
/// itself (docs/training.md).
///
/// # Errors
/// Scenario loading or policy failures.
pub fn evaluate_augmented(
    policy: &mut dyn Steer,
    observation: ObsKind,
    cfg: &EvalConfig,
    augment: &SpawnAugment,
) -> Result<Vec<ScenarioResult>> {
    let mut out = Vec::new();
    let mut obs = Vec::new();
    let none = Normaliser::default();
    for &sc in &cfg.scenarios {
        let scenario = Scenario::built_in(sc)?;
        let sim = SimConfig { control_hz: cfg.control_hz, ..SimConfig::default() };
        let mut env = Env::new(scenario, sim)?;
        let mut r = ScenarioResult { scenario: sc, ..ScenarioResult::default() };
        for k in 0..u64::from(cfg.episodes) {
            let seed = episode_seed(cfg.seed ^ ((sc as u64) << 32), k);
            env.reset(seed);
            augment.apply_env(&mut env, seed)?;
            loop {
                observe_env(&env, observation, &none, &mut obs);
                let a = policy.alpha(&obs)?;
                let s = env.step(f64::from(if a.is_finite() { a.clamp(0.0, 1.0) } else { 0.5 }))?;
                if s.terminated || s.truncated {
                    break;
                }
            }
            let e = env.episode_stats();
            r.episodes += 1;
            r.mean_abs_yaw_rate_rps += e.mean_abs_yaw_rate_rps;
            r.mean_abs_lat_acc_mps2 += e.mean_abs_lat_acc_mps2;
            r.mean_reward += e.reward;
            match env.world().done {
                Some(Outcome::Success) => r.successes += 1,
                Some(Outcome::CollisionVehicle) => r.vehicle_collisions += 1,
                Some(Outcome::CollisionPedestrian) => r.pedestrian_collisions += 1,
                Some(Outcome::OffRoad) => r.off_road += 1,
                Some(Outcome::TimeLimit) | None => r.time_limits += 1,
            }
        }
        let n = f64::from(r.episodes.max(1));
        r.mean_abs_yaw_rate_rps /= n;
        r.mean_abs_lat_acc_mps2 /= n;
        r.mean_reward /= n;
        out.push(r);
    }
    Ok(out)
}

/// A Markdown table of results for one or more policies.
#[must_use]
pub fn table(rows: &[(&str, &[ScenarioResult])]) -> String {
    let mut s = String::from(
        "| policy | scenario | success | vehicle hit | pedestrian hit | off road | time limit | mean abs yaw rate (rad/s) | mean abs lat. acc. (m/s²) | mean reward |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (name, res) in rows {
        for r in *res {
            s.push_str(&format!(
                "| {name} | {} | {}/{} ({:.0} %) | {} | {} | {} | {} | {:.4} | {:.4} | {:.2} |\n",
                r.scenario,
                r.successes,
                r.episodes,
                100.0 * r.success_rate(),
                r.vehicle_collisions,
                r.pedestrian_collisions,
                r.off_road,
                r.time_limits,
                r.mean_abs_yaw_rate_rps,
                r.mean_abs_lat_acc_mps2,
                r.mean_reward
            ));
        }
        s.push_str(&format!("| {name} | **all** | **{:.1} %** | | | | | | | |\n", 100.0 * overall_success(res)));
    }
    s
}
