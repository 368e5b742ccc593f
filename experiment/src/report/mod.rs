//! An experiment's `report.md`, `runs.csv` and figures from its runs'
//! results, each table beside the paper's figures with a column saying
//! whether the ordering and the significance agree.

use crate::run::{collect, run_dir, Plan, RunResult};
use crate::stats::{
    kruskal_wallis, mann_whitney_u, one_way_anova, paired_comparisons, paired_t_test, Anova, MwuMethod, TestResult,
};
use crate::ExperimentError;
use hugdrl_rl::plot::{line_chart_png, mean_sd, Series};
use hugdrl_sim::io::write_atomic;
use std::fmt::Write as _;
use std::path::Path;

mod finetune;
mod scenarios;

pub use finetune::{PAPER_D_GUIDED, PAPER_D_POST};
pub use scenarios::{INT8_TOLERANCE_POINTS, PAPER_F_LAT_ACC, PAPER_F_SUCCESS};

/// Significance level of every test in the reports.
pub const ALPHA: f64 = 0.05;

/// The paper's Experiment A (Results; Supplementary Tables 2–3): mean step
/// reward and episode length, mean and SD per method, and the ANOVA's F.
pub const PAPER_A_REWARD: [(&str, f64, f64); 4] =
    [("hug-drl", -0.488, 0.031), ("ia-rl", -0.550, 0.022), ("hi-rl", -0.586, 0.018), ("td3", -0.597, 0.041)];
/// See [`PAPER_A_REWARD`].
pub const PAPER_A_LENGTH: [(&str, f64, f64); 4] =
    [("hug-drl", 85.1, 5.2), ("ia-rl", 78.0, 8.4), ("hi-rl", 81.5, 7.3), ("td3", 64.1, 9.5)];
/// The paper's F statistics (printed as F(4,36)) for reward and length.
pub const PAPER_A_F: (f64, f64) = (27.99, 14.04);

/// The paper's Experiment B (Results; Fig. 4c–e): intervention rate by step,
/// %, and the mean step reward of the guided and the non-guided episodes,
/// continuous against intermittent (the p-values it prints: 0.85 and
/// 0.064, neither significant; no test for the rates).
pub const PAPER_B_RATE: [(&str, f64, f64); 2] = [("continuous", 25.0, 8.3), ("intermittent", 14.9, 2.8)];
/// See [`PAPER_B_RATE`].
pub const PAPER_B_GUIDED: [(&str, f64, f64); 2] = [("continuous", -0.03, 0.41), ("intermittent", 0.07, 0.25)];
/// See [`PAPER_B_RATE`].
pub const PAPER_B_UNGUIDED: [(&str, f64, f64); 2] = [("continuous", -0.26, 0.18), ("intermittent", -0.42, 0.14)];

/// The paper's Experiment C (Results; Fig. 4f): mean step reward of the
/// guided, the non-guided episodes and the whole session, proficient
/// against non-proficient (whole session: p = 0.11, not significant).
pub const PAPER_C_GUIDED: [(&str, f64, f64); 2] = [("proficient", -0.03, 0.41), ("non-proficient", -0.46, 0.42)];
/// See [`PAPER_C_GUIDED`].
pub const PAPER_C_UNGUIDED: [(&str, f64, f64); 2] = [("proficient", -0.26, 0.18), ("non-proficient", -0.49, 0.18)];
/// See [`PAPER_C_GUIDED`].
pub const PAPER_C_OVERALL: [(&str, f64, f64); 2] = [("proficient", -0.21, 0.14), ("non-proficient", -0.48, 0.17)];

/// The paper's Experiment E (Results; Supplementary Fig. 5): the episodic
/// reward with and without pre-initialisation (M = −0.53 and −0.64,
/// p = 0.005; no SD printed) and the episode length under the three
/// shaping schemes (55.4, 57.2, 61.0; "no significant influence").
pub const PAPER_E_REWARD: [(&str, f64, f64); 2] =
    [("pre-initialised", -0.53, f64::NAN), ("cold-start", -0.64, f64::NAN)];
/// See [`PAPER_E_REWARD`].
pub const PAPER_E_LENGTH: [(&str, f64, f64); 3] =
    [("none", 55.4, f64::NAN), ("potential", 57.2, f64::NAN), ("ngu", 61.0, f64::NAN)];

/// A metric of a report: its name, how a run gives it, the paper's means and
/// SDs, and the paper's p.
type Section = (&'static str, fn(&RunResult) -> f64, &'static [(&'static str, f64, f64)], Option<f64>);

/// The test a metric's arms are compared with.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Test {
    /// One-way ANOVA with Holm-adjusted pairs; the paper's F (NaN: none
    /// printed) and whether the paper found the difference significant
    /// (None: it did not say).
    Anova { paper_f: f64, paper_significant: Option<bool> },
    /// Mann-Whitney U between the first two arms; the paper's p, if printed.
    MannWhitney { paper_p: Option<f64> },
    /// Kruskal-Wallis over the arms; the paper's p, if printed.
    Kruskal { paper_p: Option<f64> },
    /// The paired t-test between the first two arms (run k of one against
    /// run k of the other: the same participant); the paper's p.
    Paired { paper_p: Option<f64> },
    /// The paired t-test between every two arms, raw and Holm-adjusted.
    PairedAll,
}

/// A p-value as reports print it.
fn p_text(p: f64) -> String {
    if p >= 1e-3 {
        format!("{p:.3}")
    } else {
        format!("{p:.2e}")
    }
}

/// A mean that may be undefined (no updates, no cap).
fn or_dash(v: f64, text: String) -> String {
    if v.is_finite() {
        text
    } else {
        "—".into()
    }
}

/// One metric over the arms: mean, SD, n per arm, and the ANOVA.
#[derive(Clone, Debug)]
pub struct MetricTable {
    /// The metric.
    pub name: &'static str,
    /// (arm, mean, SD, n).
    pub arms: Vec<(String, f64, f64, usize)>,
    /// The ANOVA over the arms (None with fewer than two runs per arm).
    pub anova: Option<Anova>,
    /// Mann-Whitney U between the first two arms (None: not computable).
    pub mwu: Option<TestResult>,
    /// Kruskal-Wallis over all the arms (None: not computable).
    pub kruskal: Option<TestResult>,
    /// The paired t-test between the first two arms (None: not computable).
    pub paired: Option<TestResult>,
    /// Each arm's values, in the plan's run order (participant order).
    pub values: Vec<Vec<f64>>,
}

fn table(
    name: &'static str,
    arms: &[String],
    plan: &Plan,
    results: &[RunResult],
    get: fn(&RunResult) -> f64,
) -> MetricTable {
    let groups: Vec<(String, Vec<String>)> = arms.iter().map(|a| (a.clone(), vec![a.clone()])).collect();
    grouped_table(name, &groups, plan, results, get)
}

/// [`table`] over groups of arms (a label and the arms it pools).
fn grouped_table(
    name: &'static str,
    groups: &[(String, Vec<String>)],
    plan: &Plan,
    results: &[RunResult],
    get: fn(&RunResult) -> f64,
) -> MetricTable {
    let per_run: Vec<f64> = results.iter().map(get).collect();
    grouped_values(name, groups, plan, &per_run)
}

/// [`grouped_table`] of one value per run of the plan, in its order.
fn grouped_values(name: &'static str, groups: &[(String, Vec<String>)], plan: &Plan, per_run: &[f64]) -> MetricTable {
    let values: Vec<Vec<f64>> = groups
        .iter()
        .map(|(_, members)| {
            // A run without the section (no non-guided episode, say) has no value.
            plan.runs
                .iter()
                .zip(per_run)
                .filter(|(s, _)| members.contains(&s.arm))
                .map(|(_, v)| *v)
                .filter(|v| v.is_finite())
                .collect()
        })
        .collect();
    let refs: Vec<&[f64]> = values.iter().map(Vec::as_slice).collect();
    MetricTable {
        name,
        arms: groups
            .iter()
            .zip(&values)
            .map(|((label, _), g)| {
                let (m, sd) = crate::stats::mean_sd(g);
                (label.clone(), m, sd, g.len())
            })
            .collect(),
        anova: one_way_anova(&refs).ok(),
        mwu: match refs.as_slice() {
            [a, b, ..] => mann_whitney_u(a, b, MwuMethod::Auto).ok(),
            _ => None,
        },
        kruskal: kruskal_wallis(&refs).ok(),
        paired: match refs.as_slice() {
            [a, b, ..] => paired_t_test(a, b).ok(),
            _ => None,
        },
        values,
    }
}

/// The results of one arm's runs, in the plan's order.
fn arm_results<'a>(plan: &Plan, results: &'a [RunResult], arm: &str) -> Vec<&'a RunResult> {
    plan.runs.iter().zip(results).filter(|(s, _)| s.arm == arm).map(|(_, r)| r).collect()
}

/// The arms in the plan's order.
fn arms(plan: &Plan) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for r in &plan.runs {
        if !v.contains(&r.arm) {
            v.push(r.arm.clone());
        }
    }
    v
}

/// Arms ordered best first by a table's means (higher is better).
fn ordering(t: &MetricTable, among: &[&str]) -> Vec<String> {
    let mut v: Vec<(String, f64)> =
        t.arms.iter().filter(|a| among.contains(&a.0.as_str())).map(|a| (a.0.clone(), a.1)).collect();
    v.sort_by(|a, b| b.1.total_cmp(&a.1));
    v.into_iter().map(|a| a.0).collect()
}

/// The table saying whether the ordering (where the paper gives one) and
/// the significance (where the paper tested) agree with the paper's.
fn agreement(
    md: &mut String,
    t: &MetricTable,
    (ours, theirs, ordered): (&[String], &[String], bool),
    (sig, paper_sig): (bool, Option<bool>),
) {
    if !ordered && paper_sig.is_none() {
        return;
    }
    let yes = |b: bool| if b { "yes" } else { "no" };
    let _ = writeln!(md, "\n| ordering, highest mean first | this run | paper | agrees |\n|---|---|---|---|");
    if ordered {
        let _ =
            writeln!(md, "| {} | {} | {} | {} |", t.name, ours.join(" > "), theirs.join(" > "), yes(ours == theirs));
    }
    if let Some(ps) = paper_sig {
        let _ = writeln!(md, "| significance at p < {ALPHA} | {} | {} | {} |", yes(sig), yes(ps), yes(sig == ps));
    }
}

fn write_metric(md: &mut String, t: &MetricTable, paper: &[(&str, f64, f64)], test: Test) {
    let _ = writeln!(md, "### {}\n", t.name);
    let _ = writeln!(md, "| arm | n | mean | SD | paper mean | paper SD |\n|---|---|---|---|---|---|");
    for (a, m, sd, n) in &t.arms {
        let p = paper.iter().find(|p| p.0 == a);
        let (pm, psd) =
            p.map_or(("—".into(), "—".into()), |p| (format!("{}", p.1), or_dash(p.2, format!("{}", p.2))));
        let _ = writeln!(
            md,
            "| {a} | {n} | {} | {} | {pm} | {psd} |",
            or_dash(*m, format!("{m:.4}")),
            or_dash(*sd, format!("{sd:.4}"))
        );
    }
    let names: Vec<&str> = paper.iter().map(|p| p.0).collect();
    let ours = ordering(t, &names);
    let mut theirs: Vec<(&str, f64)> = paper.iter().map(|p| (p.0, p.1)).collect();
    theirs.sort_by(|a, b| b.1.total_cmp(&a.1));
    let theirs: Vec<String> = theirs.into_iter().map(|p| p.0.to_string()).collect();
    let _ = writeln!(md);
    let rank_test = match test {
        Test::MannWhitney { paper_p } => Some((t.mwu, paper_p, "Mann-Whitney U", "U")),
        Test::Kruskal { paper_p } => Some((t.kruskal, paper_p, "Kruskal-Wallis H", "H")),
        Test::Paired { paper_p } => Some((t.paired, paper_p, "Paired t-test", "t")),
        Test::Anova { .. } => None,
        Test::PairedAll => {
            write_paired_all(md, t, (&ours, &theirs, !paper.is_empty()));
            return;
        }
    };
    if let Some((result, paper_p, test_name, stat)) = rank_test {
        let paper_sig = paper_p.map(|p| p < ALPHA);
        let over = if matches!(test, Test::MannWhitney { .. } | Test::Paired { .. }) && t.arms.len() >= 2 {
            format!("{} against {}, two-sided", t.arms[0].0, t.arms[1].0)
        } else {
            format!("over the {} groups, tie-corrected", t.arms.len())
        };
        match &result {
            Some(r) => {
                let sig = r.p < ALPHA;
                let _ = writeln!(
                    md,
                    "{test_name} ({over}): {stat} = {}, p = {} ({}); paper: {}.",
                    // U counts pairs (a half with ties); t and H are real.
                    if stat == "U" { format!("{}", r.statistic) } else { format!("{:.3}", r.statistic) },
                    p_text(r.p),
                    if sig { "significant" } else { "not significant" },
                    paper_p.map_or("no test printed".to_string(), |p| format!("p = {p}"))
                );
                agreement(md, t, (&ours, &theirs, !paper.is_empty()), (sig, paper_sig));
            }
            None => {
                let _ = writeln!(md, "No {test_name}: each group needs a value, and the values some spread.");
            }
        }
        let _ = writeln!(md);
        return;
    }
    let Test::Anova { paper_f, paper_significant } = test else { return };
    let paper_text = match (paper_f.is_finite(), paper_significant) {
        (true, Some(s)) => format!("F(4,36) = {paper_f} ({})", if s { "significant" } else { "not significant" }),
        (_, Some(true)) => "significant".into(),
        (_, Some(false)) => "not significant".into(),
        (_, None) => "no test printed".into(),
    };
    match &t.anova {
        Some(a) => {
            let sig = a.p < ALPHA;
            let _ = writeln!(
                md,
                "One-way ANOVA over the {} arms: F({}, {}) = {:.3}, p = {} ({}); paper: {paper_text}.",
                t.arms.len(),
                a.df_between,
                a.df_within,
                a.f,
                p_text(a.p),
                if sig { "significant" } else { "not significant" }
            );
            agreement(md, t, (&ours, &theirs, !paper.is_empty()), (sig, paper_significant));
            let _ = writeln!(md, "\nPairwise Student t-tests:\n");
            write_pairs(md, t, &a.pairs);
        }
        None => {
            let _ = writeln!(md, "No ANOVA: each arm needs at least two runs with some spread.");
        }
    }
    let _ = writeln!(md);
}

/// A table of pairwise comparisons: the difference of the means, t, the raw
/// and the Holm-adjusted p.
fn write_pairs(md: &mut String, t: &MetricTable, pairs: &[crate::stats::Pair]) {
    let _ = writeln!(md, "| pair | difference | t | p | p (Holm) |\n|---|---|---|---|---|");
    for p in pairs {
        let _ = writeln!(
            md,
            "| {} − {} | {:.4} | {:.3} | {} | {} |",
            t.arms[p.i].0,
            t.arms[p.j].0,
            p.diff,
            p.t,
            p_text(p.p),
            p_text(p.p_holm)
        );
    }
}

/// Paired t-tests between every two arms (run k against run k: the same
/// participant), raw and Holm-adjusted, and the ordering beside the paper's.
fn write_paired_all(md: &mut String, t: &MetricTable, order: (&[String], &[String], bool)) {
    let refs: Vec<&[f64]> = t.values.iter().map(Vec::as_slice).collect();
    let pairs = paired_comparisons(&refs);
    if pairs.is_empty() {
        let _ = writeln!(
            md,
            "No paired t-test: each arm needs two or more participants, and the differences some spread.\n"
        );
        return;
    }
    let _ = writeln!(
        md,
        "Paired t-tests (participant k under one arm against the same participant under the other), two-sided:\n"
    );
    write_pairs(md, t, &pairs);
    agreement(md, t, order, (false, None));
    let _ = writeln!(md);
}

/// Writes `report.md`, `runs.csv` and `reward.png` for the experiment in
/// `dir` from its runs, and gives back the report's text.
///
/// # Errors
/// A missing or different plan, missing runs (named), I/O.
pub fn write_report(dir: &Path) -> Result<String, ExperimentError> {
    let (plan, results) = collect(dir)?;
    let arms = arms(&plan);
    let runs_text = if plan.experiment == "d" {
        let tuned = plan.runs.iter().filter(|r| r.base.is_some());
        format!(
            "a base run of {} steps and {} fine-tuning runs of {} episodes",
            plan.runs.first().map_or(0, |r| r.config.max_steps),
            tuned.clone().count(),
            tuned.map(|r| r.config.episodes).next().unwrap_or(0)
        )
    } else {
        format!("{} runs of {} steps each", plan.runs.len(), plan.runs.first().map_or(0, |r| r.config.max_steps))
    };
    let mut md = format!(
        "# Experiment {}: {} preset{}\n\n{} participant{} (cohort seed {}), {runs_text}. \
         Generated by `hugdrl experiment report`; the numbers beside ours are the paper's.\n\n",
        plan.experiment.to_uppercase(),
        plan.preset.name(),
        if plan.quick { ", quick (a smoke test: too short to learn; no ordering is expected)" } else { "" },
        plan.cohort.participants.len(),
        if plan.cohort.participants.len() == 1 { "" } else { "s" },
        plan.cohort.seed,
    );
    let mut heat = None;
    if plan.experiment == "d" {
        finetune::write(&mut md, &plan, &results, &arms);
    } else if plan.experiment == "f" {
        heat = Some(scenarios::write(&mut md, &plan, &results, &arms));
    } else if plan.experiment == "b" {
        let rate = table("intervention rate by step (%)", &arms, &plan, &results, |r| 100.0 * r.step_intervention_rate);
        write_metric(&mut md, &rate, &PAPER_B_RATE, Test::MannWhitney { paper_p: None });
        let by_episode =
            table("intervention rate by episode (%)", &arms, &plan, &results, |r| 100.0 * r.episode_intervention_rate);
        write_metric(&mut md, &by_episode, &[], Test::MannWhitney { paper_p: None });
        let guided = table("mean step reward, human-guided episodes", &arms, &plan, &results, |r| r.guided_step_reward);
        write_metric(&mut md, &guided, &PAPER_B_GUIDED, Test::MannWhitney { paper_p: Some(0.85) });
        let unguided =
            table("mean step reward, non-guided episodes", &arms, &plan, &results, |r| r.unguided_step_reward);
        write_metric(&mut md, &unguided, &PAPER_B_UNGUIDED, Test::MannWhitney { paper_p: Some(0.064) });
        let overall = table("mean step reward, the whole session", &arms, &plan, &results, |r| r.mean_step_reward);
        write_metric(&mut md, &overall, &[], Test::MannWhitney { paper_p: None });
    } else if plan.experiment == "e" {
        let g = |label: &str, members: &[&str]| (label.to_string(), members.iter().map(|m| m.to_string()).collect());
        let _ = writeln!(md, "## Pre-initialisation\n");
        let init = vec![g("pre-initialised", &["pre-initialised"]), g("cold-start", &["cold-start"])];
        let reward = grouped_table("mean step reward over the session", &init, &plan, &results, |r| r.mean_step_reward);
        write_metric(&mut md, &reward, &PAPER_E_REWARD, Test::Paired { paper_p: Some(0.005) });
        let length = grouped_table("mean episode length (steps)", &init, &plan, &results, |r| r.mean_length);
        write_metric(&mut md, &length, &[], Test::Paired { paper_p: None });
        let _ = writeln!(md, "## Reward shaping\n");
        let shaping = vec![g("none", &["pre-initialised"]), g("potential", &["potential"]), g("ngu", &["ngu"])];
        let length = grouped_table("mean episode length (steps)", &shaping, &plan, &results, |r| r.mean_length);
        write_metric(
            &mut md,
            &length,
            &PAPER_E_LENGTH,
            Test::Anova { paper_f: f64::NAN, paper_significant: Some(false) },
        );
        // The share of the session's episodes that reached the goal: the
        // measure the three rewards share (each arm's step reward includes
        // its own shaping term, so the step rewards are not comparable).
        let mut success = Vec::with_capacity(plan.runs.len());
        for s in &plan.runs {
            let log = hugdrl_rl::job::read_log(&run_dir(dir, &s.id).join("episodes.csv"))
                .map_err(|source| ExperimentError::Run { id: s.id.clone(), source: Box::new(source) })?;
            let n = log.len().max(1) as f64;
            success.push(100.0 * log.iter().filter(|l| l.metrics.success).count() as f64 / n);
        }
        let share = grouped_values("episodes reaching the goal (% of the session's)", &shaping, &plan, &success);
        write_metric(&mut md, &share, &[], Test::Anova { paper_f: f64::NAN, paper_significant: None });
        let reward = grouped_table(
            "mean step reward over the session, each arm's own reward (its shaping term included: not comparable across arms)",
            &shaping,
            &plan,
            &results,
            |r| r.mean_step_reward,
        );
        write_metric(&mut md, &reward, &[], Test::Anova { paper_f: f64::NAN, paper_significant: None });
    } else if plan.experiment == "c" {
        let g = |label: &str, members: &[&str]| (label.to_string(), members.iter().map(|m| m.to_string()).collect());
        let np = ["non-proficient-qualified", "non-proficient-unqualified"];
        let pro = vec![g("proficient", &["proficient"]), g("non-proficient", &np)];
        let qual =
            vec![g("qualified", &["non-proficient-qualified"]), g("unqualified", &["non-proficient-unqualified"])];
        let sections: [Section; 3] = [
            ("mean step reward, human-guided episodes", |r| r.guided_step_reward, &PAPER_C_GUIDED, None),
            ("mean step reward, non-guided episodes", |r| r.unguided_step_reward, &PAPER_C_UNGUIDED, None),
            ("mean step reward, the whole session", |r| r.mean_step_reward, &PAPER_C_OVERALL, Some(0.11)),
        ];
        let _ = writeln!(md, "## Proficient against non-proficient participants\n");
        for (name, get, paper, paper_p) in sections {
            write_metric(
                &mut md,
                &grouped_table(name, &pro, &plan, &results, get),
                paper,
                Test::MannWhitney { paper_p },
            );
        }
        let _ = writeln!(md, "## Qualified against unqualified (non-proficient) participants\n");
        for (name, get, _, _) in sections {
            write_metric(
                &mut md,
                &grouped_table(name, &qual, &plan, &results, get),
                &[],
                Test::MannWhitney { paper_p: None },
            );
        }
        let _ = writeln!(md, "## Against TD3 without a human (the paper's Supplementary Tables 5–6)\n");
        let with_td3 = vec![g("td3", &["td3"]), g("proficient", &["proficient"]), g("non-proficient", &np)];
        let overall =
            grouped_table("mean step reward, the whole session", &with_td3, &plan, &results, |r| r.mean_step_reward);
        write_metric(&mut md, &overall, &[], Test::Kruskal { paper_p: None });
    } else {
        let reward = table("mean step reward over the session", &arms, &plan, &results, |r| r.mean_step_reward);
        let length = table("mean episode length (steps)", &arms, &plan, &results, |r| r.mean_length);
        let asym = table("asymptotic reward (mean episode reward, last tenth)", &arms, &plan, &results, |r| {
            r.asymptotic_reward
        });
        write_metric(
            &mut md,
            &reward,
            &PAPER_A_REWARD,
            Test::Anova { paper_f: PAPER_A_F.0, paper_significant: Some(true) },
        );
        write_metric(
            &mut md,
            &length,
            &PAPER_A_LENGTH,
            Test::Anova { paper_f: PAPER_A_F.1, paper_significant: Some(true) },
        );
        let _ = writeln!(md, "### {}\n\n| arm | n | mean | SD |\n|---|---|---|---|", asym.name);
        for (a, m, sd, n) in &asym.arms {
            let _ = writeln!(md, "| {a} | {n} | {m:.3} | {sd:.3} |");
        }
    }
    let cap = plan.runs.first().map_or(0.0, |r| r.config.guidance.omega_max);
    let _ = writeln!(
        md,
        "\n### ω_I and interventions\n\nω_I's cap (`--omega-max`): {}.\n\n| arm | ω_I mean (runs' mean) | episodes where ω_I hit its cap | intervention rate (guided steps) |\n|---|---|---|---|",
        if cap > 0.0 && cap.is_finite() { format!("{cap}") } else { "none".into() }
    );
    for a in &arms {
        let rs = arm_results(&plan, &results, a);
        let m = |f: fn(&RunResult) -> f64| {
            crate::stats::mean_sd(&rs.iter().map(|r| f(r)).filter(|v| v.is_finite()).collect::<Vec<_>>()).0
        };
        let omega = m(|r| r.omega_mean);
        let capped = m(|r| r.omega_cap_share);
        let _ = writeln!(
            md,
            "| {a} | {} | {} | {:.1} % |",
            or_dash(omega, format!("{omega:.4}")),
            or_dash(omega, format!("{:.1} %", 100.0 * capped)),
            100.0 * m(|r| r.intervention_rate)
        );
    }
    let mut csv = String::from(
        "id,arm,participant,episodes,steps,mean_step_reward,mean_length,asymptotic_reward,intervention_rate,\
         step_intervention_rate,episode_intervention_rate,guided_step_reward,unguided_step_reward,omega_mean,omega_cap_share\n",
    );
    for (s, r) in plan.runs.iter().zip(&results) {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{:.6},{:.3},{:.4},{:.5},{:.5},{:.5},{:.6},{:.6},{:.6},{:.5}",
            s.id,
            s.arm,
            s.participant,
            r.episodes,
            r.steps,
            r.mean_step_reward,
            r.mean_length,
            r.asymptotic_reward,
            r.intervention_rate,
            r.step_intervention_rate,
            r.episode_intervention_rate,
            r.guided_step_reward,
            r.unguided_step_reward,
            r.omega_mean,
            r.omega_cap_share
        );
    }
    write_atomic(&dir.join("runs.csv"), csv.as_bytes())?;
    if let Some(rows) = &heat {
        let scenarios: Vec<usize> =
            results.first().map(|r| r.tests.iter().map(|s| s.scenario).collect()).unwrap_or_default();
        write_atomic(&dir.join("success.png"), &scenarios::heat_map(rows, &scenarios)?)?;
    }
    // D's curves are its 30 fine-tuning episodes one by one, without the base.
    let (curve_arms, window): (Vec<String>, usize) = if plan.experiment == "d" {
        (arms.iter().filter(|a| a.as_str() != "base").cloned().collect(), 1)
    } else {
        (arms.clone(), 10)
    };
    write_atomic(&dir.join("reward.png"), &reward_curves(dir, &plan, &curve_arms, window)?)?;
    let _ = writeln!(md, "\n![reward per episode, mean ± SD over the runs of each arm](reward.png)");
    write_atomic(&dir.join("report.md"), md.as_bytes())?;
    Ok(md)
}

/// Episode reward (a `window`-episode moving average), mean ± SD over each
/// arm's runs.
fn reward_curves(dir: &Path, plan: &Plan, arms: &[String], window: usize) -> Result<Vec<u8>, ExperimentError> {
    let mut series = Vec::new();
    for a in arms {
        let mut runs = Vec::new();
        for s in plan.runs.iter().filter(|s| &s.arm == a) {
            let log = hugdrl_rl::job::read_log(&run_dir(dir, &s.id).join("episodes.csv"))
                .map_err(|source| ExperimentError::Run { id: s.id.clone(), source: Box::new(source) })?;
            runs.push(log.iter().map(|l| l.metrics.reward).collect::<Vec<f64>>());
        }
        let shortest = runs.iter().map(Vec::len).min().unwrap_or(0);
        if shortest == 0 {
            // Vanilla-IL trains offline: no episodes to draw.
            continue;
        }
        runs.iter_mut().for_each(|r| r.truncate(shortest));
        let (mean, sd) = mean_sd(&runs, window);
        series.push(Series { label: arm_label(a), x: (0..mean.len()).map(|i| i as f64).collect(), mean, sd });
    }
    let title = format!("Episode reward, mean ± SD over each arm's runs ({window}-episode moving average)");
    line_chart_png(&title, "episode", "reward per episode", &series)
        .map_err(|source| ExperimentError::Plot { what: "reward.png", source })
}

/// An arm's name in plots: a method as the paper writes it ("Hug-DRL"),
/// other arms as they are named.
pub(super) fn arm_label(arm: &str) -> String {
    use hugdrl_rl::td3::Method;
    if arm == "hug-drl-authors" {
        return "Hug-DRL (authors' ω_I)".into();
    }
    [Method::HugDrl, Method::IaRl, Method::HiRl, Method::Td3, Method::VanillaIl, Method::Dagger]
        .into_iter()
        .find(|m| m.display_name().to_lowercase() == arm)
        .map_or_else(|| arm.to_string(), |m| m.display_name().to_string())
}
