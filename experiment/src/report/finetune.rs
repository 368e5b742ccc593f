//! Experiment D's sections: the base level, the reward in the guided
//! fine-tuning stage and after it, the lengths and successes after it, each
//! arm against each by the paired t-test (the same participant).

use super::{grouped_table, write_metric, Section, Test};
use crate::run::{Plan, RunResult};
use std::fmt::Write as _;

/// The paper's Experiment D (Results; Fig. 5b): mean episodic reward and SD
/// during the guided fine-tuning stage and after it (no test printed; its
/// scale is the paper's own, only the ordering can agree).
pub const PAPER_D_GUIDED: [(&str, f64, f64); 3] =
    [("hug-drl", 1.02, 0.36), ("ia-rl", 1.06, 0.08), ("hi-rl", 1.03, 0.10)];
/// See [`PAPER_D_GUIDED`].
pub const PAPER_D_POST: [(&str, f64, f64); 3] = [("hug-drl", 0.92, 0.35), ("ia-rl", 0.76, 0.50), ("hi-rl", 0.19, 1.01)];

/// Writes experiment D's sections.
pub(super) fn write(md: &mut String, plan: &Plan, results: &[RunResult], arms: &[String]) {
    if let Some((spec, base)) = plan.runs.iter().zip(results).find(|(s, _)| s.base.is_none()) {
        let _ = writeln!(
            md,
            "## The base\n\nTD3 without a human (`{}`), {} steps, {} episodes: mean episode reward over its last tenth \
             {:.2} (the base level), mean episode length {:.1} steps. Every fine-tuning run starts from its \
             networks, {}.\n",
            spec.id,
            base.steps,
            base.episodes,
            base.asymptotic_reward,
            base.mean_length,
            if plan.runs.iter().any(|r| r.fresh_replay) {
                "with an empty replay buffer (`--fresh-replay`): it learns from its own transitions alone"
            } else {
                "with its replay buffer (the fine-tuning's transitions join the base's)"
            }
        );
    }
    let tuned: Vec<String> = arms.iter().filter(|a| a.as_str() != "base").cloned().collect();
    let groups: Vec<(String, Vec<String>)> = tuned.iter().map(|a| (a.clone(), vec![a.clone()])).collect();
    let sections: [Section; 5] = [
        (
            "mean episode reward, fine-tuning stage (guided episodes)",
            |r| r.finetune.as_ref().map_or(f64::NAN, |s| s.guided_episode_reward),
            &PAPER_D_GUIDED,
            None,
        ),
        (
            "mean episode reward after fine-tuning (no human)",
            |r| r.finetune.as_ref().map_or(f64::NAN, |s| s.post_episode_reward),
            &PAPER_D_POST,
            None,
        ),
        (
            "mean episode length after fine-tuning (steps)",
            |r| r.finetune.as_ref().map_or(f64::NAN, |s| s.post_length),
            &[],
            None,
        ),
        (
            "success after fine-tuning (share of episodes reaching the finish, %)",
            |r| r.finetune.as_ref().map_or(f64::NAN, |s| 100.0 * s.post_success),
            &[],
            None,
        ),
        ("intervention rate in the fine-tuning stage (guided steps, %)", |r| 100.0 * r.intervention_rate, &[], None),
    ];
    for (name, get, paper, _) in sections {
        write_metric(md, &grouped_table(name, &groups, plan, results, get), paper, Test::PairedAll);
    }
}
