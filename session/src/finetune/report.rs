//! The fine-tune's report: `finetune.csv`, `finetune.png`, `lengths.png`,
//! `report.md`.

use super::LogIssues;
use crate::error::{Result, SessionError};
use std::fmt::Write as _;
use std::path::Path;

/// One evaluated or trained episode of the report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReportRow {
    /// `guided`, `online`, `base-eval`, `final-eval`.
    pub stage: &'static str,
    /// Episode within the stage.
    pub episode: u64,
    /// Episodic reward.
    pub reward: f64,
    /// Steps.
    pub length: u32,
    /// Success.
    pub success: bool,
    /// Steps with I = 1.
    pub human_steps: u32,
}

/// What a fine-tune produced.
#[derive(Clone, Debug)]
pub struct FinetuneReport {
    /// Rows.
    pub rows: Vec<ReportRow>,
    /// Log findings.
    pub issues: LogIssues,
    /// Transitions rebuilt from the session.
    pub transitions: usize,
    /// The new blob.
    pub blob: Vec<u8>,
    /// Mean noise-free reward of the base policy.
    pub base_level: f64,
    /// Mean noise-free reward after fine-tuning.
    pub final_level: f64,
}

impl std::fmt::Display for FinetuneReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let i = &self.issues;
        writeln!(
            f,
            "rebuilt {} transitions; log ({}): {} {}s, {} skipped, {} frames lost by the logger, {} foreign, {} CRC errors, {} repeated, {} out of order, {} steps without GUIDANCE, {} I mismatches",
            self.transitions,
            i.format,
            i.lines,
            i.unit,
            i.skipped_lines,
            i.logger_lost,
            i.foreign,
            i.crc_errors,
            i.repeated,
            i.out_of_order,
            i.missing_guidance.len(),
            i.intervention_mismatches.len()
        )?;
        if i.detector_only {
            writeln!(f, "no GUIDANCE in the log: I from the detector, the agent's commands from the deployed policy")?;
        }
        if let Some(n) = &i.signal {
            writeln!(
                f,
                "steering signal: {} samples, {} frames refused, {} repeated counters, {} frames lost by counter steps",
                n.used, n.refused, n.repeated, n.lost
            )?;
        }
        write!(
            f,
            "base level {:.2}, after fine-tuning {:.2} (mean noise-free episodic reward)",
            self.base_level, self.final_level
        )
    }
}

pub(super) fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0_usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Writes `finetune.csv`, `finetune.png`, `lengths.png` and `report.md`.
///
/// # Errors
/// I/O or encoding.
pub fn write_report(dir: &Path, r: &FinetuneReport) -> Result<()> {
    use hugdrl_rl::plot::{histogram_png, line_chart_png, Series};
    let mut csv = String::from("stage,episode,reward,length,success,human_steps\n");
    for x in &r.rows {
        let _ = writeln!(
            csv,
            "{},{},{:.4},{},{},{}",
            x.stage,
            x.episode,
            x.reward,
            x.length,
            u8::from(x.success),
            x.human_steps
        );
    }
    hugdrl_sim::io::write_atomic(&dir.join("finetune.csv"), csv.as_bytes())?;
    // Reward per fine-tuning episode: guided stage, then online; base level.
    let trained: Vec<&ReportRow> = r.rows.iter().filter(|x| x.stage == "guided" || x.stage == "online").collect();
    let xs: Vec<f64> = (0..trained.len()).map(|i| i as f64 + 1.0).collect();
    let series = vec![
        Series {
            label: "episodic reward".into(),
            x: xs.clone(),
            mean: trained.iter().map(|x| x.reward).collect(),
            sd: vec![],
        },
        Series { label: "base level".into(), x: xs.clone(), mean: vec![r.base_level; xs.len()], sd: vec![] },
        Series { label: "after fine-tuning".into(), x: xs.clone(), mean: vec![r.final_level; xs.len()], sd: vec![] },
    ];
    let png =
        line_chart_png("Fine-tuning: guided episodes, then without guidance", "episode", "reward per episode", &series)
            .map_err(|source| SessionError::Plot { what: "finetune.png", source })?;
    hugdrl_sim::io::write_atomic(&dir.join("finetune.png"), &png)?;
    // Episode lengths after fine-tuning (online and final evaluation).
    let lens: Vec<u32> =
        r.rows.iter().filter(|x| x.stage == "online" || x.stage == "final-eval").map(|x| x.length).collect();
    let max = lens.iter().copied().max().unwrap_or(1).max(1);
    let bins = 10_u32;
    let width = max.div_ceil(bins).max(1);
    let mut counts = vec![0_f64; bins as usize];
    for l in &lens {
        counts[((l / width) as usize).min(bins as usize - 1)] += 1.0;
    }
    let edges: Vec<(f64, f64, f64)> =
        (0..bins).map(|b| (f64::from(b * width), f64::from((b + 1) * width), counts[b as usize])).collect();
    let hist = histogram_png(
        "Episode lengths after fine-tuning (online and final evaluation)",
        "length (steps of 50 ms)",
        "episodes",
        &edges,
    )
    .map_err(|source| SessionError::Plot { what: "lengths.png", source })?;
    hugdrl_sim::io::write_atomic(&dir.join("lengths.png"), &hist)?;
    let i = &r.issues;
    let mut md = String::from("# Fine-tuning report\n\n");
    let _ = writeln!(md, "Transitions rebuilt from the session: {}.\n", r.transitions);
    let _ = writeln!(
        md,
        "Base level (noise-free, mean episodic reward): {:.2}; after fine-tuning: {:.2}.\n",
        r.base_level, r.final_level
    );
    let _ = writeln!(md, "## The log\n\n{}, read as {}.\n", i.format, i.unit);
    if i.detector_only {
        let _ = writeln!(
            md,
            "The log has no GUIDANCE frame (a car's log): I is the detector's on the logged handwheel, \
             the agent's command the deployed policy's on each rebuilt state, and the applied angle \
             the switch's (Eq. 2a) as the GUIDANCE frame would carry it.\n"
        );
    }
    if let Some(n) = &i.signal {
        let _ = writeln!(
            md,
            "The handwheel angle is a DBC signal: {} samples; {} frames of its message refused (no value, \
             no sign yet, not finite); {} repeated counters; {} counter jumps losing {} frames.\n",
            n.used, n.refused, n.repeated, n.jumps, n.lost
        );
    }
    let _ = writeln!(md, "| finding | count |\n|---|---|");
    let logger_lost = usize::try_from(i.logger_lost).unwrap_or(usize::MAX);
    for (name, n) in [
        ("lines (BLF: objects)", i.lines),
        ("blank lines", i.blank_lines),
        ("lines or objects skipped (unreadable)", i.skipped_lines),
        ("frames lost by the logger (its DROPCOUNT notices)", logger_lost),
        ("CAN XL frames (not read)", i.xl_frames),
        ("lines out of time order (sorted)", i.out_of_order),
        ("foreign ids", i.foreign),
        ("E2E CRC/length errors (dropped)", i.crc_errors),
        ("repeated counters (dropped)", i.repeated),
        ("counter jumps", i.sequence_jumps),
        ("frames lost (counter steps)", i.lost_frames),
        ("decode errors", i.decode_errors),
        ("gaps in the steering samples", i.steering_gaps),
        ("steps without a usable GUIDANCE", i.missing_guidance.len()),
        ("I mismatches (logged vs recomputed)", i.intervention_mismatches.len()),
    ] {
        let _ = writeln!(md, "| {name} | {n} |");
    }
    for (l, e) in &i.skipped {
        let _ = writeln!(md, "\n- {} {l} skipped: {e}", i.unit);
    }
    for (l, n, interface) in &i.log_drops {
        let _ = writeln!(md, "- line {l}: the logger dropped {n} frames on {interface}");
    }
    for (e, k, at, _) in i.missing_guidance.iter().map(|&(e, k, at)| (e, k, at, ())) {
        let _ = writeln!(
            md,
            "- episode {e} step {k}: no usable GUIDANCE at {}.{:06}; rebuilt up to it",
            at / 1_000_000,
            at % 1_000_000
        );
    }
    for (e, k, at, logged, re) in &i.intervention_mismatches {
        let _ = writeln!(
            md,
            "- episode {e} step {k} at {}.{:06}: GUIDANCE I = {logged}, recomputed {re}",
            at / 1_000_000,
            at % 1_000_000
        );
    }
    hugdrl_sim::io::write_atomic(&dir.join("report.md"), md.as_bytes())?;
    Ok(())
}
