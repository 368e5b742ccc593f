//! Scenario files generated at random: inside the documented ranges
//! (docs/simulator.md) each loads, an episode on it ends within its time
//! limit and the oracle of `hugdrl sim check` answers within its budget;
//! with one value outside, loading fails naming that key at its line.

use hugdrl_sim::scenario::{Scenario, ScenarioError, EGO_SPEED_MAX_MPS, FINISH_MAX_M, TIME_LIMIT_MAX_S, TRIGGER_MAX_M};
use hugdrl_sim::{Env, SimConfig};
use proptest::prelude::*;

#[derive(Clone, Debug)]
struct Vehicle {
    kind: &'static str,
    x_frac: f64,
    lane: &'static str,
    speed_frac: f64,
    x_jitter_m: f64,
}

#[derive(Clone, Debug)]
struct Pedestrian {
    x_frac: (f64, f64),
    side: &'static str,
    speed_mps: f64,
    trigger_distance_m: f64,
    probability: f64,
}

#[derive(Clone, Debug)]
struct Spec {
    speed_mps: f64,
    lane: &'static str,
    lateral_jitter_m: f64,
    heading_jitter_deg: f64,
    finish_x_m: f64,
    time_limit_s: f64,
    vehicles: Vec<Vehicle>,
    pedestrians: Vec<Pedestrian>,
}

impl Spec {
    fn toml(&self) -> String {
        let mut t = format!(
            "name = \"generated\"\ndescription = \"a property test's\"\n\n[ego]\nspeed_mps = {:?}\nlane = \"{}\"\n\
             lateral_jitter_m = {:?}\nheading_jitter_deg = {:?}\n\n[episode]\nfinish_x_m = {:?}\ntime_limit_s = {:?}\n",
            self.speed_mps,
            self.lane,
            self.lateral_jitter_m,
            self.heading_jitter_deg,
            self.finish_x_m,
            self.time_limit_s
        );
        // Everything between 5 m and the finish line.
        let at = |f: f64| 5.0 + 1e-3 + f * (self.finish_x_m - 5.0 - 2e-3);
        for v in &self.vehicles {
            t += &format!(
                "\n[[vehicle]]\nkind = \"{}\"\nx_m = {:?}\nlane = \"{}\"\nspeed_mps = {:?}\nx_jitter_m = {:?}\n",
                v.kind,
                at(v.x_frac),
                v.lane,
                v.speed_frac * self.speed_mps,
                v.x_jitter_m
            );
        }
        for p in &self.pedestrians {
            let (a, b) = (at(p.x_frac.0.min(p.x_frac.1)), at(p.x_frac.0.max(p.x_frac.1)));
            t += &format!(
                "\n[[pedestrian]]\nx_min_m = {a:?}\nx_max_m = {b:?}\nside = \"{}\"\nspeed_mps = {:?}\n\
                 trigger_distance_m = {:?}\nprobability = {:?}\n",
                p.side, p.speed_mps, p.trigger_distance_m, p.probability
            );
        }
        t
    }
}

fn vehicle() -> impl Strategy<Value = Vehicle> {
    (
        prop::sample::select(vec!["car", "motorcycle", "bus"]),
        0.0..1.0_f64,
        prop::sample::select(vec!["left", "right"]),
        0.0..0.999_f64,
        0.0..=10.0_f64,
    )
        .prop_map(|(kind, x_frac, lane, speed_frac, x_jitter_m)| Vehicle {
            kind,
            x_frac,
            lane,
            speed_frac,
            x_jitter_m,
        })
}

fn pedestrian() -> impl Strategy<Value = Pedestrian> {
    (
        (0.0..1.0_f64, 0.0..1.0_f64),
        prop::sample::select(vec!["left", "right", "random"]),
        0.05..=4.0_f64,
        0.0..=TRIGGER_MAX_M,
        0.0..=1.0_f64,
    )
        .prop_map(|(x_frac, side, speed_mps, trigger_distance_m, probability)| Pedestrian {
            x_frac,
            side,
            speed_mps,
            trigger_distance_m,
            probability,
        })
}

fn spec() -> impl Strategy<Value = Spec> {
    (
        0.5..=EGO_SPEED_MAX_MPS,
        prop::sample::select(vec!["left", "right"]),
        0.0..=1.5_f64,
        0.0..=20.0_f64,
        11.0..=FINISH_MAX_M,
        1.0..=TIME_LIMIT_MAX_S,
        prop::collection::vec(vehicle(), 0..4),
        prop::collection::vec(pedestrian(), 0..3),
    )
        .prop_map(
            |(
                speed_mps,
                lane,
                lateral_jitter_m,
                heading_jitter_deg,
                finish_x_m,
                time_limit_s,
                vehicles,
                pedestrians,
            )| {
                Spec {
                    speed_mps,
                    lane,
                    lateral_jitter_m,
                    heading_jitter_deg,
                    finish_x_m,
                    time_limit_s,
                    vehicles,
                    pedestrians,
                }
            },
        )
}

/// The 1-based line of `key = …` in `text`, from line `from`.
fn line_of(text: &str, key: &str, from: usize) -> usize {
    text.lines().enumerate().skip(from).find(|(_, l)| l.starts_with(&format!("{key} ="))).map_or(0, |(i, _)| i + 1)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn inside_the_ranges_a_scenario_loads_runs_and_is_checked(s in spec(), seed in 0..1000_u64) {
        let text = s.toml();
        let sc = Scenario::from_toml(&text, "gen.toml").map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        let mut env = Env::new(sc, SimConfig::default()).map_err(|e| TestCaseError::fail(e.to_string()))?;
        env.reset(seed);
        // Straight ahead until the episode ends: by its time limit at the latest.
        let limit = (s.time_limit_s * SimConfig::default().control_hz).ceil() as u64 + 1;
        let mut steps = 0_u64;
        loop {
            let st = env.step(0.5).map_err(|e| TestCaseError::fail(e.to_string()))?;
            steps += 1;
            if st.terminated || st.truncated {
                break;
            }
            prop_assert!(steps <= limit, "no end after {steps} steps (time limit {} s)", s.time_limit_s);
        }
        // The oracle answers (solved, unsolvable or undecided) within its budget.
        hugdrl_sim::oracle::feasibility(&mut env, seed, 1, 64).map_err(|e| TestCaseError::fail(e.to_string()))?;
    }

    #[test]
    fn one_value_outside_its_range_is_refused_at_its_line(s in spec(), which in 0..6_usize, big in prop::bool::ANY) {
        let text = s.toml();
        let (key, table, bad) = match which {
            0 => ("speed_mps", "[ego]", if big { EGO_SPEED_MAX_MPS * 1.01 } else { 0.0 }),
            1 => ("lateral_jitter_m", "[ego]", if big { 1.6 } else { -0.1 }),
            2 => ("heading_jitter_deg", "[ego]", if big { 20.5 } else { -1.0 }),
            3 => ("finish_x_m", "[episode]", if big { 1e300 } else { 10.0 }),
            4 => ("time_limit_s", "[episode]", if big { 1e308 } else { 0.0 }),
            _ => ("speed_mps", "[ego]", f64::NAN),
        };
        let start = text.lines().position(|l| l == table).expect("table");
        let line = line_of(&text, key, start);
        let bad_text: String = text
            .lines()
            .enumerate()
            .map(|(i, l)| if i + 1 == line { format!("{key} = {bad:?}\n").replace("NaN", "nan") } else { format!("{l}\n") })
            .collect();
        match Scenario::from_toml(&bad_text, "bad.toml") {
            Err(ScenarioError::Invalid { file, line: at, message }) => {
                prop_assert_eq!(file, "bad.toml");
                prop_assert_eq!(at, line, "{}", message);
                prop_assert!(message.contains(key), "{}", message);
            }
            other => prop_assert!(false, "{key} = {bad}: {other:?}\n{bad_text}"),
        }
    }
}
