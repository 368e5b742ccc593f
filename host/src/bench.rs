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

#[cfg(test)]
mod tests {
    #[test]
    fn sections_are_replaced_in_place() {
        let d = "# B\n<!-- x:start -->\nold\n<!-- x:end -->\ntail\n";
        assert_eq!(super::replace_section(d, "x", "new\n"), "# B\n<!-- x:start -->\nnew\n<!-- x:end -->\ntail\n");
        assert!(super::replace_section("# B\n", "y", "z\n").ends_with("<!-- y:start -->\nz\n<!-- y:end -->\n"));
    }
}
