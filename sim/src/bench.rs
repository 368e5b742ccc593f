//! Simulator throughput: control steps per second on one core, for the
//! vector and the image observation. Figures go to `docs/benchmarks.md`
//! (between markers, [`crate::io::replace_section`]), written atomically.

use crate::agents::lane_keeper;
use crate::scenario::Scenario;
use crate::{Env, ObsKind, SimConfig, IMAGE_LEN, OBS_DIM};
use std::time::Instant;

/// Result of one measurement.
#[derive(Clone, Copy, Debug)]
pub struct Throughput {
    /// Control steps per second (median of the repetitions).
    pub steps_per_s: f64,
    /// Smallest and largest of the repetitions.
    pub range: (f64, f64),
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
                    ObsKind::Compact => {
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

/// The simulator's throughput on both observations, as `hugdrl bench sim`
/// writes it into `docs/benchmarks.md` (Markdown).
#[derive(Clone, Copy, Debug)]
pub struct SimBenchReport {
    /// The compact vector.
    pub vector: Throughput,
    /// The semantic image.
    pub image: Throughput,
    /// Repetitions per observation.
    pub repetitions: usize,
    /// Logical cores of the machine (one is used).
    pub cores: usize,
}

/// Measures both observations for `seconds` × `repetitions` each.
#[must_use]
pub fn sim_bench(seconds: f64, repetitions: usize) -> SimBenchReport {
    SimBenchReport {
        vector: sim_throughput(ObsKind::Compact, seconds, repetitions),
        image: sim_throughput(ObsKind::Image, seconds, repetitions),
        repetitions,
        cores: std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
    }
}

impl std::fmt::Display for SimBenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (v, i) = (self.vector, self.image);
        write!(
            f,
            "| observation | steps/s on one core (median) | range over {} runs | target |\n|---|---|---|---|\n\
             | compact vector (27 features) | {:.0} | {:.0} – {:.0} | ≥ 1 000 000 |\n\
             | semantic image (45×80) | {:.0} | {:.0} – {:.0} | ≥ 50 000 |\n\n\
             Measured with `cargo run --release -p hugdrl -- bench sim --write docs/benchmarks.md` \
             on a machine with {} logical cores (one used). A step is one 20 Hz control step \
             (5 physics substeps), the reward and the observation.\n",
            self.repetitions, v.steps_per_s, v.range.0, v.range.1, i.steps_per_s, i.range.0, i.range.1, self.cores
        )
    }
}
