//! `hugdrl log info`: what a CAN log holds, in any supported format.

use anyhow::{Context, Result};
use can_log::candump::{CanId, LogFrame};
use can_log::dbc::{DbcFile, SignalDecoder};
use can_log::summary::{Summary, DEFAULT_GAP_MS};
use can_log::OnError;
use clap::Subcommand;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

#[derive(Subcommand)]
pub enum LogCommand {
    /// Frames per interface and id, time span, rates, gaps, error frames and
    /// what the logger lost, for a candump, Vector ASC or BLF log (docs/logs.md).
    ///
    /// Example: hugdrl log info out/session/session.log
    Info {
        /// The log (BLF by its signature, `.asc`: Vector ASC; otherwise by its first line).
        file: PathBuf,
        /// List silences on an interface longer than this, ms.
        #[arg(long, default_value_t = DEFAULT_GAP_MS)]
        gap_ms: f64,
        /// A DBC: decode every signal of its messages and list each one's
        /// values, minimum and maximum.
        #[arg(long)]
        dbc: Option<PathBuf>,
    },
}

pub fn run(cmd: LogCommand) -> Result<()> {
    match cmd {
        LogCommand::Info { file, gap_ms, dbc } => info(&file, gap_ms, dbc.as_deref()),
    }
}

/// One decoded signal's values.
struct Range {
    decoder: SignalDecoder,
    values: u64,
    min: f64,
    max: f64,
}

/// Every decodable signal's values, by its message's id.
type Ranges = HashMap<CanId, Vec<Range>>;

/// Decoders of every signal of a DBC, by message id; the signals that
/// cannot be decoded, with why.
fn decoders(path: &Path) -> Result<(Ranges, Vec<String>)> {
    let dbc = DbcFile::load(path).with_context(|| "--dbc")?;
    let mut by_id: HashMap<CanId, Vec<Range>> = HashMap::new();
    let mut unused = Vec::new();
    for m in &dbc.dbc.messages {
        for s in &m.signals {
            match dbc.signal(&format!("{}.{}", m.name, s.name)) {
                Ok(decoder) => by_id.entry(decoder.id).or_default().push(Range {
                    decoder,
                    values: 0,
                    min: f64::INFINITY,
                    max: f64::NEG_INFINITY,
                }),
                Err(e) => unused.push(e.to_string()),
            }
        }
    }
    Ok((by_id, unused))
}

fn info(file: &Path, gap_ms: f64, dbc: Option<&Path>) -> Result<()> {
    anyhow::ensure!(gap_ms.is_finite() && gap_ms > 0.0, "--gap-ms {gap_ms}: must be a positive number of ms");
    let (mut signals, unused) = match dbc {
        Some(p) => decoders(p)?,
        None => (HashMap::new(), Vec::new()),
    };
    let (format, mut reader) =
        can_log::open::open(file, OnError::Skip).with_context(|| format!("opening {}", file.display()))?;
    let mut summary = Summary::new(gap_ms);
    for item in reader.by_ref() {
        let (_, record) = item.with_context(|| format!("reading {}", file.display()))?;
        summary.add(&record);
        if let LogFrame::Data { id, data, .. } | LogFrame::Fd { id, data, .. } = &record.frame {
            for r in signals.get_mut(id).into_iter().flatten() {
                if let Some(v) = r.decoder.decode(data) {
                    r.values += 1;
                    r.min = r.min.min(v);
                    r.max = r.max.max(v);
                }
            }
        }
    }
    let unit = format.unit();
    println!("{}: {}, {} {unit}s", file.display(), format.name(), reader.lines_read());
    println!(
        "{unit}s skipped {}, other {unit}s {}, frames lost by the logger {} (in {} notice{})",
        reader.skipped_count(),
        reader.other_lines(),
        reader.dropped_frames(),
        reader.drop_notices(),
        if reader.drop_notices() == 1 { "" } else { "s" }
    );
    for (_, e) in reader.skipped().iter().take(5) {
        println!("  skipped: {e}");
    }
    if reader.skipped_count() > 5 {
        println!("  … and {} more", reader.skipped_count() - 5);
    }
    print!("{summary}");
    if let Some(path) = dbc {
        print_signals(path, signals, &unused);
    }
    Ok(())
}

fn print_signals(path: &Path, signals: Ranges, unused: &[String]) {
    let mut rows: Vec<Range> = signals.into_values().flatten().filter(|r| r.values > 0).collect();
    rows.sort_by(|a, b| (&a.decoder.message, &a.decoder.name).cmp(&(&b.decoder.message, &b.decoder.name)));
    println!("\nsignals of {} in the log: {}", path.display(), rows.len());
    if !rows.is_empty() {
        println!("{:<24} {:<28} {:>10} {:>14} {:>14}  unit", "message", "signal", "values", "min", "max");
    }
    for r in &rows {
        println!(
            "{:<24} {:<28} {:>10} {:>14} {:>14}  {}",
            r.decoder.message,
            r.decoder.name,
            r.values,
            format!("{:.6}", r.min).trim_end_matches('0').trim_end_matches('.'),
            format!("{:.6}", r.max).trim_end_matches('0').trim_end_matches('.'),
            r.decoder.unit
        );
    }
    for u in unused {
        println!("  not decoded: {u}");
    }
}
