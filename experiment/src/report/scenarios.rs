//! Experiment F's sections: every method's policies on the test scenarios
//! 1–5 (the success heat map of Fig. 6a), the dynamics in scenario 1
//! (Fig. 6b), and the int8 policies against their float ones.

use super::{arm_results, grouped_table, or_dash, write_metric, Test};
use crate::run::{Plan, RunResult};
use crate::ExperimentError;
use std::fmt::Write as _;

/// The paper's Experiment F (Results; Fig. 6a): success rate over the five
/// test scenarios per method, % (no SD or test printed).
pub const PAPER_F_SUCCESS: [(&str, f64, f64); 6] = [
    ("hug-drl", 100.0, f64::NAN),
    ("ia-rl", 65.3, f64::NAN),
    ("hi-rl", 76.9, f64::NAN),
    ("td3", 84.6, f64::NAN),
    ("vanilla-il", 73.1, f64::NAN),
    ("dagger", 84.6, f64::NAN),
];

/// The paper's Fig. 6b in its text: mean |lateral acceleration| in scenario
/// 1, m/s², Hug-DRL the smoothest, HI-RL the least ("the performances of
/// other baselines were roughly similar", not printed).
pub const PAPER_F_LAT_ACC: [(&str, f64, f64); 2] = [("hug-drl", 0.37, f64::NAN), ("hi-rl", 1.85, f64::NAN)];

/// How far an int8 policy's success rate may lie from its float policy's,
/// percentage points (the target: "within 1 point").
pub const INT8_TOLERANCE_POINTS: f64 = 1.0;

fn overall(r: &RunResult, f: fn(&crate::run::ScenarioScore) -> f64) -> f64 {
    if r.tests.is_empty() {
        return f64::NAN;
    }
    100.0 * r.tests.iter().map(f).sum::<f64>() / r.tests.len() as f64
}

fn in_scenario_1(r: &RunResult, f: fn(&crate::run::ScenarioScore) -> f64) -> f64 {
    r.tests.iter().find(|s| s.scenario == 1).map_or(f64::NAN, f)
}

/// Writes experiment F's sections; gives back the heat map's rows (arm, mean
/// success per scenario) for `success.png`.
pub(super) fn write(md: &mut String, plan: &Plan, results: &[RunResult], arms: &[String]) -> Vec<(String, Vec<f64>)> {
    let scenarios: Vec<usize> =
        results.first().map(|r| r.tests.iter().map(|s| s.scenario).collect()).unwrap_or_default();
    let episodes = plan.runs.first().and_then(|r| r.eval_episodes).unwrap_or(0);
    let _ = writeln!(
        md,
        "## Success per test scenario\n\nEach policy without a human at 50 Hz, {episodes} randomised spawns per scenario; \
         the mean over each method's policies (one per participant), % (the paper's Fig. 6a):\n"
    );
    let _ = write!(md, "| method |");
    for s in &scenarios {
        let _ = write!(md, " scenario {s} |");
    }
    let _ =
        writeln!(md, " all | worst policy, all | paper, all |\n|---|{}---|---|---|", "---|".repeat(scenarios.len()));
    let mut heat = Vec::new();
    for a in arms {
        let rs = arm_results(plan, results, a);
        let per: Vec<f64> = scenarios
            .iter()
            .map(|sc| {
                let v: Vec<f64> =
                    rs.iter().filter_map(|r| r.tests.iter().find(|s| s.scenario == *sc)).map(|s| s.success).collect();
                v.iter().sum::<f64>() / v.len().max(1) as f64
            })
            .collect();
        let all: Vec<f64> = rs.iter().map(|r| overall(r, |s| s.success)).collect();
        let mean = all.iter().sum::<f64>() / all.len().max(1) as f64;
        let worst = all.iter().copied().fold(f64::INFINITY, f64::min);
        let paper = PAPER_F_SUCCESS.iter().find(|p| p.0 == a).map_or("—".to_string(), |p| format!("{} %", p.1));
        let _ = write!(md, "| {a} |");
        for v in &per {
            let _ = write!(md, " {:.1} |", 100.0 * v);
        }
        let _ = writeln!(md, " {mean:.1} | {} | {paper} |", or_dash(worst, format!("{worst:.1}")));
        heat.push((a.clone(), per));
    }
    let _ = writeln!(md, "\n![success per method and scenario](success.png)\n");
    let groups: Vec<(String, Vec<String>)> = arms.iter().map(|a| (a.clone(), vec![a.clone()])).collect();
    let success =
        grouped_table("success over the test scenarios (%)", &groups, plan, results, |r| overall(r, |s| s.success));
    write_metric(md, &success, &PAPER_F_SUCCESS, Test::Anova { paper_f: f64::NAN, paper_significant: None });
    let _ = writeln!(md, "## Dynamics in scenario 1 (the paper's Fig. 6b)\n");
    let lat = grouped_table("mean abs lateral acceleration in scenario 1 (m/s²)", &groups, plan, results, |r| {
        in_scenario_1(r, |s| s.lat_acc_mps2)
    });
    write_metric(md, &lat, &PAPER_F_LAT_ACC, Test::Anova { paper_f: f64::NAN, paper_significant: None });
    let yaw = grouped_table("mean abs yaw rate in scenario 1 (rad/s)", &groups, plan, results, |r| {
        in_scenario_1(r, |s| s.yaw_rate_rps)
    });
    write_metric(md, &yaw, &[], Test::Anova { paper_f: f64::NAN, paper_significant: None });
    let _ = writeln!(
        md,
        "## int8 against float\n\nThe firmware-core int8 policy of each run (its exported `policy.hgdl`) on the same \
         spawns; target: within {INT8_TOLERANCE_POINTS} point of the float policy's success over the test scenarios.\n\n\
         | method | float, all (%) | int8, all (%) | mean abs difference (points) | largest (points) | policies within \
         {INT8_TOLERANCE_POINTS} point | all within {INT8_TOLERANCE_POINTS} point |\n\
         |---|---|---|---|---|---|---|"
    );
    for a in arms {
        let rs = arm_results(plan, results, a);
        let n = rs.len().max(1) as f64;
        let float = rs.iter().map(|r| overall(r, |s| s.success)).sum::<f64>() / n;
        let int8 = rs.iter().map(|r| overall(r, |s| s.int8_success)).sum::<f64>() / n;
        let diffs: Vec<f64> =
            rs.iter().map(|r| (overall(r, |s| s.int8_success) - overall(r, |s| s.success)).abs()).collect();
        let largest = diffs.iter().copied().fold(0.0, f64::max);
        let within = diffs.iter().filter(|&&d| within_tolerance(d)).count();
        let _ = writeln!(
            md,
            "| {a} | {float:.1} | {int8:.1} | {:.2} | {largest:.2} | {within} of {} | {} |",
            diffs.iter().sum::<f64>() / n,
            rs.len(),
            if within_tolerance(largest) { "yes" } else { "no" }
        );
    }
    let _ = writeln!(md);
    heat
}

/// Whether an int8 policy's success differs from its float one's by at most
/// [`INT8_TOLERANCE_POINTS`]. Differences are whole spawns (multiples of
/// 100 / spawns points), and one of exactly a point, summed and scaled in
/// f64, can come out a few ulps above it (1.000 000 000 000 01): the
/// comparison allows for that, far below a spawn.
fn within_tolerance(diff_points: f64) -> bool {
    diff_points <= INT8_TOLERANCE_POINTS * (1.0 + 1e-9)
}

/// The success heat map (methods × scenarios).
pub(super) fn heat_map(rows: &[(String, Vec<f64>)], scenarios: &[usize]) -> Result<Vec<u8>, ExperimentError> {
    let names: Vec<String> = rows.iter().map(|r| super::arm_label(&r.0)).collect();
    let cols: Vec<String> = scenarios.iter().map(|s| format!("scenario {s}")).collect();
    let values: Vec<Vec<f64>> = rows.iter().map(|r| r.1.clone()).collect();
    hugdrl_rl::plot::heatmap_png("Success rate, mean over each method's policies", &names, &cols, &values)
        .map_err(|source| ExperimentError::Plot { what: "success.png", source })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::ScenarioScore;

    fn scored(success: &[f64], int8: &[f64]) -> RunResult {
        let mut r: RunResult = toml::from_str(
            "id = \"x\"\nepisodes = 1\nsteps = 1\nmean_step_reward = 0.0\nmean_length = 1.0\nasymptotic_reward = 0.0\n\
             intervention_rate = 0.0\nstep_intervention_rate = 0.0\nepisode_intervention_rate = 0.0\n\
             guided_step_reward = 0.0\nunguided_step_reward = 0.0\nomega_cap_share = 0.0\nomega_mean = 0.0\n",
        )
        .expect("result");
        r.tests = success
            .iter()
            .zip(int8)
            .enumerate()
            .map(|(k, (&success, &int8_success))| ScenarioScore {
                scenario: k + 1,
                success,
                int8_success,
                yaw_rate_rps: 0.0,
                lat_acc_mps2: 0.0,
            })
            .collect();
        r
    }

    /// Five spawns of 500 are one point, within the target however the
    /// sum rounds; six are not.
    #[test]
    fn a_difference_of_exactly_one_point_is_within_it() {
        // Summed in f64 this difference is 1.000 000 000 000 007.
        let float = [0.23, 0.8, 0.92, 0.37, 0.15];
        let five = [0.23, 0.8, 0.87, 0.37, 0.15];
        let d = (overall(&scored(&float, &five), |s| s.int8_success) - overall(&scored(&float, &five), |s| s.success))
            .abs();
        assert!(d > INT8_TOLERANCE_POINTS && within_tolerance(d), "{d}");
        let six = [0.23, 0.8, 0.87, 0.36, 0.15];
        let d =
            (overall(&scored(&float, &six), |s| s.int8_success) - overall(&scored(&float, &six), |s| s.success)).abs();
        assert!(!within_tolerance(d), "{d}");
    }
}
