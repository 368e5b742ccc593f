//! `hugdrl log info`: what a CAN log holds, in any supported format.

use anyhow::{Context, Result};
use can_log::summary::{Summary, DEFAULT_GAP_MS};
use can_log::OnError;
use clap::Subcommand;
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
    },
}

pub fn run(cmd: LogCommand) -> Result<()> {
    match cmd {
        LogCommand::Info { file, gap_ms } => info(&file, gap_ms),
    }
}

fn info(file: &Path, gap_ms: f64) -> Result<()> {
    anyhow::ensure!(gap_ms.is_finite() && gap_ms > 0.0, "--gap-ms {gap_ms}: must be a positive number of ms");
    let (format, mut reader) =
        can_log::open::open(file, OnError::Skip).with_context(|| format!("opening {}", file.display()))?;
    let mut summary = Summary::new(gap_ms);
    for item in reader.by_ref() {
        let (_, record) = item.with_context(|| format!("reading {}", file.display()))?;
        summary.add(&record);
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
    Ok(())
}
