//! Scenarios 0–5 as data files.
//!
//! Each scenario is a TOML file (`sim/scenarios/scenarioN.toml`, built in
//! and also loadable from any path, so users can copy and edit them). The
//! schema is documented in `docs/simulator.md`; [`Scenario::from_toml`]
//! rejects unknown keys and out-of-range values with the file name and line.

use serde::Deserialize;
use std::path::Path;
use toml::Spanned;

/// Road width in the paper: a two-lane road 7 m wide (Methods).
pub const ROAD_WIDTH_M: f64 = 7.0;
/// Lane width: half the road.
pub const LANE_WIDTH_M: f64 = ROAD_WIDTH_M / 2.0;

/// Which lane. The ego drives on the right; the left lane is for overtaking.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Lane {
    /// Right lane, centre y = −1.75 m.
    Right,
    /// Left lane, centre y = +1.75 m.
    Left,
}

impl Lane {
    /// Lane centre y, m.
    #[must_use]
    pub fn centre_y_m(self) -> f64 {
        match self {
            Self::Right => -LANE_WIDTH_M / 2.0,
            Self::Left => LANE_WIDTH_M / 2.0,
        }
    }

    /// The lane whose centre is nearest to `y_m`.
    #[must_use]
    pub fn nearest(y_m: f64) -> Self {
        if y_m >= 0.0 {
            Self::Left
        } else {
            Self::Right
        }
    }

    /// The other lane.
    #[must_use]
    pub fn other(self) -> Self {
        match self {
            Self::Right => Self::Left,
            Self::Left => Self::Right,
        }
    }
}

/// Obstacle vehicle kinds with their footprints (length × width, m).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum VehicleKind {
    /// Passenger car, 4.8 × 2.0 m.
    Car,
    /// Motorcycle, 2.2 × 0.9 m.
    Motorcycle,
    /// City bus, 12.0 × 2.55 m.
    Bus,
}

impl VehicleKind {
    /// Length and width, m.
    #[must_use]
    pub fn size_m(self) -> (f64, f64) {
        match self {
            Self::Car => (4.8, 2.0),
            Self::Motorcycle => (2.2, 0.9),
            Self::Bus => (12.0, 2.55),
        }
    }
}

/// The ego vehicle's start.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EgoSpec {
    /// Constant longitudinal speed, m/s.
    pub speed_mps: f64,
    /// Start lane.
    pub lane: Lane,
    /// Spawn randomisation: lateral offset uniform in ±this, m.
    #[serde(default)]
    pub lateral_jitter_m: f64,
    /// Spawn randomisation: heading uniform in ±this, degrees.
    #[serde(default)]
    pub heading_jitter_deg: f64,
}

/// When an episode ends.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeSpec {
    /// Finish line x, m (success once passed with every vehicle behind).
    pub finish_x_m: f64,
    /// Time limit, s (truncation, not termination).
    pub time_limit_s: f64,
}

/// An obstacle vehicle.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleSpec {
    /// Kind (sets its footprint).
    pub kind: VehicleKind,
    /// Start x of its centre, m.
    pub x_m: f64,
    /// Lane.
    pub lane: Lane,
    /// Constant speed along the road, m/s (0 = parked).
    pub speed_mps: f64,
    /// Spawn randomisation: x uniform in ±this, m.
    #[serde(default)]
    pub x_jitter_m: f64,
}

/// Which roadside a pedestrian starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// Starts on the left kerb and walks right.
    Left,
    /// Starts on the right kerb and walks left.
    Right,
    /// Chosen per episode.
    Random,
}

/// A pedestrian who crosses the road.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PedestrianSpec {
    /// Departure area along the road: x uniform in [x_min_m, x_max_m].
    pub x_min_m: f64,
    /// See `x_min_m`.
    pub x_max_m: f64,
    /// Starting kerb.
    pub side: Side,
    /// Walking speed, m/s.
    pub speed_mps: f64,
    /// Starts walking when the ego is this close (longitudinally), m.
    pub trigger_distance_m: f64,
    /// Fraction of episodes in which this pedestrian appears.
    #[serde(default = "one")]
    pub probability: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    description: String,
    ego: Spanned<EgoSpec>,
    episode: Spanned<EpisodeSpec>,
    #[serde(default)]
    vehicle: Vec<Spanned<VehicleSpec>>,
    #[serde(default)]
    pedestrian: Vec<Spanned<PedestrianSpec>>,
}

/// A validated scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// What it tests.
    pub description: String,
    /// Ego start.
    pub ego: EgoSpec,
    /// End conditions.
    pub episode: EpisodeSpec,
    /// Obstacle vehicles.
    pub vehicles: Vec<VehicleSpec>,
    /// Crossing pedestrians.
    pub pedestrians: Vec<PedestrianSpec>,
}

/// A scenario file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Reading the file failed.
    #[error("{file}: {source}")]
    Io {
        /// File.
        file: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Syntax, unknown key, wrong type, or a value out of range.
    #[error("{file}:{line}: {message}")]
    Invalid {
        /// File.
        file: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// No built-in scenario with that index.
    #[error("no built-in scenario {0} (there are 0 to 5)")]
    Unknown(usize),
}

const BUILT_IN: [(&str, &str); 6] = [
    ("scenario0.toml", include_str!("../scenarios/scenario0.toml")),
    ("scenario1.toml", include_str!("../scenarios/scenario1.toml")),
    ("scenario2.toml", include_str!("../scenarios/scenario2.toml")),
    ("scenario3.toml", include_str!("../scenarios/scenario3.toml")),
    ("scenario4.toml", include_str!("../scenarios/scenario4.toml")),
    ("scenario5.toml", include_str!("../scenarios/scenario5.toml")),
];

fn line_of(text: &str, offset: usize) -> usize {
    text.get(..offset.min(text.len())).map_or(1, |s| s.matches('\n').count() + 1)
}

/// Fastest ego a scenario may ask for, m/s (108 km/h: past a two-lane
/// road's limits; the built-in scenarios drive 5–12 m/s). Beyond it the
/// 100 Hz bicycle model's step grows past a car length.
pub const EGO_SPEED_MAX_MPS: f64 = 30.0;
/// Farthest finish line, m: the longest episode a person or a run can use
/// (the built-in roads end at 100–220 m); the simulator's road, the top view
/// and the time limit scale with it.
pub const FINISH_MAX_M: f64 = 2_000.0;
/// Longest time limit, s (the built-in scenarios use 30–45 s).
pub const TIME_LIMIT_MAX_S: f64 = 600.0;
/// Farthest a pedestrian may start walking ahead of the ego, m.
pub const TRIGGER_MAX_M: f64 = 200.0;

/// The line of `key = …` in the table that starts at `span` of `text` (the
/// key's own line, not the table's header): from there to the next header;
/// the span's line if the key is absent.
/// A value as an error shows it: plain where short, `1e300` where not.
fn show(x: f64) -> String {
    if x.is_finite() && x != 0.0 && !(1e-4..1e15).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        x.to_string()
    }
}

fn key_line(text: &str, span: &std::ops::Range<usize>, key: &str) -> usize {
    let table = text.get(span.start..).unwrap_or("");
    let mut offset = 0;
    for (i, l) in table.split_inclusive('\n').enumerate() {
        let t = l.trim_start();
        if i > 0 && t.starts_with('[') {
            break;
        }
        if t.strip_prefix(key).is_some_and(|rest| rest.trim_start().starts_with('=')) {
            return line_of(text, span.start + offset);
        }
        offset += l.len();
    }
    line_of(text, span.start)
}

impl Scenario {
    /// Built-in scenario `index` (0 = training, 1–5 = tests).
    ///
    /// # Errors
    /// [`ScenarioError::Unknown`] for an index above 5.
    pub fn built_in(index: usize) -> Result<Self, ScenarioError> {
        let (file, text) = BUILT_IN.get(index).ok_or(ScenarioError::Unknown(index))?;
        Self::from_toml(text, file)
    }

    /// The text of built-in scenario `index`, to copy and edit.
    #[must_use]
    pub fn built_in_text(index: usize) -> Option<&'static str> {
        BUILT_IN.get(index).map(|(_, t)| *t)
    }

    /// Loads a scenario file.
    ///
    /// # Errors
    /// [`ScenarioError`] with the file and line.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io { file: file.clone(), source })?;
        Self::from_toml(&text, &file)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    ///
    /// # Errors
    /// [`ScenarioError::Invalid`] naming the line and the field.
    pub fn from_toml(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let invalid = |line: usize, message: String| ScenarioError::Invalid { file: file.to_string(), line, message };
        let raw: RawScenario = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(1, |s| line_of(text, s.start));
            invalid(line, e.message().trim().to_string())
        })?;
        // `what` starts with the field's path (`ego.speed_mps = …`, `vehicle[2].x_m = …`):
        // the error names the line of that key.
        let check = |ok: bool, span: std::ops::Range<usize>, what: String| -> Result<(), ScenarioError> {
            if ok {
                return Ok(());
            }
            let path = what.split([' ', ':']).next().unwrap_or("");
            let key = path.rsplit('.').next().unwrap_or(path);
            Err(invalid(key_line(text, &span, key), what))
        };
        let ego_span = raw.ego.span();
        let ego = raw.ego.into_inner();
        check(
            ego.speed_mps.is_finite() && ego.speed_mps > 0.0 && ego.speed_mps <= EGO_SPEED_MAX_MPS,
            ego_span.clone(),
            format!("ego.speed_mps = {}: must be within (0, {EGO_SPEED_MAX_MPS}]", show(ego.speed_mps)),
        )?;
        check(
            (0.0..=1.5).contains(&ego.lateral_jitter_m),
            ego_span.clone(),
            format!("ego.lateral_jitter_m = {}: must be within 0..=1.5", show(ego.lateral_jitter_m)),
        )?;
        check(
            (0.0..=20.0).contains(&ego.heading_jitter_deg),
            ego_span,
            format!("ego.heading_jitter_deg = {}: must be within 0..=20", show(ego.heading_jitter_deg)),
        )?;
        let ep_span = raw.episode.span();
        let episode = raw.episode.into_inner();
        check(
            episode.finish_x_m.is_finite() && episode.finish_x_m > 10.0 && episode.finish_x_m <= FINISH_MAX_M,
            ep_span.clone(),
            format!("episode.finish_x_m = {}: must be within (10, {FINISH_MAX_M}]", show(episode.finish_x_m)),
        )?;
        check(
            episode.time_limit_s.is_finite() && episode.time_limit_s > 0.0 && episode.time_limit_s <= TIME_LIMIT_MAX_S,
            ep_span.clone(),
            format!("episode.time_limit_s = {}: must be within (0, {TIME_LIMIT_MAX_S}]", show(episode.time_limit_s)),
        )?;
        let mut vehicles = Vec::new();
        for (k, v) in raw.vehicle.into_iter().enumerate() {
            let span = v.span();
            let v = v.into_inner();
            check(
                v.x_m.is_finite() && v.x_m > 5.0,
                span.clone(),
                format!("vehicle[{k}].x_m = {}: must be > 5 (ahead of the ego)", show(v.x_m)),
            )?;
            check(
                v.x_m < episode.finish_x_m,
                span.clone(),
                format!(
                    "vehicle[{k}].x_m = {}: must be before episode.finish_x_m = {}",
                    show(v.x_m),
                    show(episode.finish_x_m)
                ),
            )?;
            check(
                v.speed_mps.is_finite() && v.speed_mps >= 0.0 && v.speed_mps < ego.speed_mps,
                span.clone(),
                format!(
                    "vehicle[{k}].speed_mps = {}: must be within 0..{} (slower than the ego, which must pass it)",
                    show(v.speed_mps),
                    show(ego.speed_mps)
                ),
            )?;
            check(
                (0.0..=10.0).contains(&v.x_jitter_m),
                span,
                format!("vehicle[{k}].x_jitter_m = {}: must be within 0..=10", show(v.x_jitter_m)),
            )?;
            vehicles.push(v);
        }
        let mut pedestrians = Vec::new();
        for (k, p) in raw.pedestrian.into_iter().enumerate() {
            let span = p.span();
            let p = p.into_inner();
            check(
                p.x_min_m.is_finite() && p.x_min_m > 5.0 && p.x_min_m <= p.x_max_m,
                span.clone(),
                format!(
                    "pedestrian[{k}].x_min_m = {}: must be > 5 and <= x_max_m = {}",
                    show(p.x_min_m),
                    show(p.x_max_m)
                ),
            )?;
            check(
                p.x_max_m < episode.finish_x_m,
                span.clone(),
                format!("pedestrian[{k}].x_max_m = {}: must be before the finish line", show(p.x_max_m)),
            )?;
            check(
                p.speed_mps.is_finite() && p.speed_mps > 0.0 && p.speed_mps <= 4.0,
                span.clone(),
                format!("pedestrian[{k}].speed_mps = {}: must be within (0, 4]", show(p.speed_mps)),
            )?;
            check(
                p.trigger_distance_m.is_finite() && (0.0..=TRIGGER_MAX_M).contains(&p.trigger_distance_m),
                span.clone(),
                format!(
                    "pedestrian[{k}].trigger_distance_m = {}: must be within 0..={TRIGGER_MAX_M}",
                    show(p.trigger_distance_m)
                ),
            )?;
            check(
                (0.0..=1.0).contains(&p.probability),
                span,
                format!("pedestrian[{k}].probability = {}: must be within 0..=1", show(p.probability)),
            )?;
            pedestrians.push(p);
        }
        Ok(Self { name: raw.name, description: raw.description, ego, episode, vehicles, pedestrians })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_built_in_scenarios_load() {
        for k in 0..6 {
            let s = Scenario::built_in(k).unwrap();
            assert!(s.name.contains(&format!("Scenario {k}")), "{}", s.name);
        }
        assert!(matches!(Scenario::built_in(6), Err(ScenarioError::Unknown(6))));
    }

    #[test]
    fn scenarios_match_the_paper() {
        let s0 = Scenario::built_in(0).unwrap();
        assert_eq!(s0.vehicles.len(), 3, "three obstacle vehicles");
        for v in &s0.vehicles {
            assert_eq!(s0.ego.speed_mps - v.speed_mps, 5.0, "relative speed +5 m/s");
        }
        assert_eq!(s0.pedestrians.len(), 2);
        assert!(s0.pedestrians.iter().all(|p| p.x_max_m > p.x_min_m), "random departure points");
        let s1 = Scenario::built_in(1).unwrap();
        assert!(s1.vehicles.is_empty() && s1.pedestrians.is_empty(), "empty freeway");
        let s2 = Scenario::built_in(2).unwrap();
        assert!(s2.vehicles.iter().all(|v| s2.ego.speed_mps - v.speed_mps == 3.0));
        let s4 = Scenario::built_in(4).unwrap();
        let rel: Vec<f64> = s4.vehicles.iter().map(|v| s4.ego.speed_mps - v.speed_mps).collect();
        assert_eq!(rel, vec![2.0, 4.0, 3.0]);
        assert!(s4.pedestrians.is_empty());
        let s5 = Scenario::built_in(5).unwrap();
        assert!(s5.vehicles.iter().any(|v| v.kind == VehicleKind::Motorcycle));
        assert!(s5.vehicles.iter().any(|v| v.kind == VehicleKind::Bus));
        assert!(s5.pedestrians.len() >= 2);
    }

    #[test]
    fn errors_name_file_and_line() {
        let base = Scenario::built_in_text(0).unwrap();
        let bad = base.replacen("speed_mps = 0.0", "speed_mps = -1.0", 1);
        let e = Scenario::from_toml(&bad, "s.toml").unwrap_err().to_string();
        // The key's own line, not its table's header.
        let header = bad.lines().position(|l| l.starts_with("[[vehicle]]")).unwrap();
        let line = header + bad.lines().skip(header).position(|l| l.starts_with("speed_mps")).unwrap() + 1;
        assert_eq!(e, format!("s.toml:{line}: vehicle[0].speed_mps = -1: must be within 0..5 (slower than the ego, which must pass it)"));
        // Values far outside the documented ranges, each at its key's line.
        for (from, to, names) in [
            (
                "finish_x_m = ",
                "finish_x_m = 1e300 #",
                "episode.finish_x_m = 1e300: must be within (10, 2000]".to_string(),
            ),
            (
                "time_limit_s = ",
                "time_limit_s = 1e308 #",
                "episode.time_limit_s = 1e308: must be within (0, 600]".to_string(),
            ),
            (
                "[ego]\nspeed_mps = ",
                "[ego]\nspeed_mps = 1e30 #",
                "ego.speed_mps = 1e30: must be within (0, 30]".to_string(),
            ),
            (
                "trigger_distance_m = ",
                "trigger_distance_m = 1e9 #",
                "pedestrian[0].trigger_distance_m = 1000000000: must be within 0..=200".into(),
            ),
        ] {
            let bad = base.replacen(from, to, 1);
            let e = Scenario::from_toml(&bad, "s.toml").unwrap_err().to_string();
            let key = to.split(" = ").next().unwrap().rsplit('\n').next().unwrap();
            let at = bad.find(&format!("{key} = {}", to.split(" = ").nth(1).unwrap())).unwrap();
            let line = bad[..at].matches('\n').count() + 1;
            assert_eq!(e, format!("s.toml:{line}: {names}"));
        }
        let typo = base.replacen("x_jitter_m", "x_jiter_m", 1);
        let e = Scenario::from_toml(&typo, "s.toml").unwrap_err().to_string();
        assert!(e.starts_with("s.toml:") && e.contains("x_jiter_m"), "{e}");
        let e = Scenario::from_toml("name = \"x\"\ndescription = \"y\"\n[ego]\nspeed_mps = \"fast\"\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("t.toml:4:"), "{e}");
    }
}
