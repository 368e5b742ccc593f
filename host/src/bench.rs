//! Simulator throughput: control steps per second on one core, for the
//! vector and the image observation. Figures go to `docs/benchmarks.md`
//! (between markers), written atomically.

use crate::agents::lane_keeper;
use crate::sim::scenario::Scenario;
use crate::sim::{Env, SimConfig, IMAGE_LEN, OBS_DIM};
use std::time::Instant;

/// Result of one measurement.
#[derive(Clone, Copy, Debug)]
pub struct Throughput {
    /// Control steps per second (median of the repetitions).
    pub steps_per_s: f64,
    /// Smallest and largest of the repetitions.
    pub range: (f64, f64),
}

/// Which observation is produced every step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObsKind {
    /// The compact vector.
    Vector,
    /// The 45×80 semantic image.
    Image,
}

/// Steps scenario 0 at 20 Hz with the lane keeper for `seconds` per
/// repetition, resetting at episode ends, producing `obs` each step.
///
/// # Panics
/// If the built-in scenario fails to load (a build error).
#[must_use]
pub fn sim_throughput(obs: ObsKind, seconds: f64, repetitions: usize) -> Throughput {
    let mut env = Env::new(Scenario::built_in(0).expect("built-in"), SimConfig::default()).expect("valid config");
    let mut v = [0.0_f32; OBS_DIM];
    let mut img = Box::new([0.0_f32; IMAGE_LEN]);
    let mut rates = Vec::new();
    let mut seed = 0;
    let mut sink = 0.0_f32;
    for _ in 0..repetitions.max(1) {
        let start = Instant::now();
        let mut steps = 0_u64;
        env.reset(seed);
        while start.elapsed().as_secs_f64() < seconds {
            for _ in 0..256 {
                let a = lane_keeper(env.world());
                let s = env.step(a).expect("in range");
                match obs {
                    ObsKind::Vector => {
                        env.observe_vector(&mut v);
                        sink += v[0];
                    }
                    ObsKind::Image => {
                        env.render_image(&mut img);
                        sink += img[1000];
                    }
                }
                steps += 1;
                if s.terminated || s.truncated {
                    seed += 1;
                    env.reset(seed);
                }
            }
        }
        rates.push(steps as f64 / start.elapsed().as_secs_f64());
    }
    std::hint::black_box(sink);
    rates.sort_by(f64::total_cmp);
    Throughput { steps_per_s: rates[rates.len() / 2], range: (rates[0], rates[rates.len() - 1]) }
}

/// Replaces the text between `<!-- {tag}:start -->` and `<!-- {tag}:end -->`
/// in `doc` (appending the section if absent).
#[must_use]
pub fn replace_section(doc: &str, tag: &str, body: &str) -> String {
    let start = format!("<!-- {tag}:start -->");
    let end = format!("<!-- {tag}:end -->");
    match (doc.find(&start), doc.find(&end)) {
        (Some(a), Some(b)) if b > a => format!("{}{start}\n{body}{}", &doc[..a], &doc[b..]),
        _ => format!("{doc}\n{start}\n{body}{end}\n"),
    }
}

/// Milliseconds per TD3 update (critic every call, actor and targets every
/// second) of hugdrl's Hug-DRL agent on a random replay minibatch of 128,
/// measured over `updates` updates after 5 warm-up updates.
///
/// # Errors
/// candle failures.
#[cfg(feature = "train")]
pub fn td3_update_ms(obs: crate::rl::td3::ObsShape, updates: usize) -> anyhow::Result<f64> {
    use crate::rl::replay::{Batch, Replay, Transition};
    use crate::rl::td3::{Agent, GuidanceConfig, Method, Td3Config};
    use crate::rng::Rng;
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

#[cfg(test)]
mod tests {
    #[test]
    fn sections_are_replaced_in_place() {
        let d = "# B\n<!-- x:start -->\nold\n<!-- x:end -->\ntail\n";
        assert_eq!(super::replace_section(d, "x", "new\n"), "# B\n<!-- x:start -->\nnew\n<!-- x:end -->\ntail\n");
        assert!(super::replace_section("# B\n", "y", "z\n").ends_with("<!-- y:start -->\nz\n<!-- y:end -->\n"));
    }
}
