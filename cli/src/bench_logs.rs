//! `hugdrl bench logs`: frames read per second on one core, candump, ASC
//! and BLF, against python-can's readers on the same files in the same run.

use anyhow::{bail, Context, Result};
use can_log::asc::{AscReader, AscWriter};
use can_log::blf::{BlfReader, BlfWriter};
use can_log::candump::{CanId, Direction, LogFrame, Reader, Record, Timestamp, Writer};
use can_log::OnError;
use std::fmt::Write as _;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The reading-speed target (issue: "≥ 1 M frames/s on one core").
pub const TARGET_FRAMES_PER_S: f64 = 1e6;

/// A bus like a car's: 8-byte classic frames on a dozen ids at 10 to 100 Hz,
/// a 64-byte FD frame in ten, extended ids in five.
fn traffic(n: usize) -> Vec<Record> {
    let mut state = 0x2545_F491_4F6C_DD1D_u64;
    let mut t_us = 1_797_997_201_250_000_u64;
    (0..n)
        .map(|k| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            t_us += 50 + state % 400;
            let data: Vec<u8> = state.to_le_bytes().to_vec();
            let frame = match k % 10 {
                0 => LogFrame::Fd { id: CanId::Standard(0x3A0), flags: 5, data: data.repeat(8) },
                1 | 6 => {
                    LogFrame::Data { id: CanId::Extended(0x18FE_F100 | (state >> 60) as u32), data, len8_dlc: None }
                }
                _ => LogFrame::Data { id: CanId::Standard(0x0C1 + (state >> 59) as u16), data, len8_dlc: None },
            };
            Record {
                timestamp: Timestamp::from_micros(t_us),
                interface: "can0".into(),
                frame,
                direction: Some(Direction::Rx),
            }
        })
        .collect()
}

fn write_files(dir: &Path, records: &[Record]) -> Result<(PathBuf, PathBuf, PathBuf)> {
    let dump = dir.join("bench.log");
    let mut w = Writer::new(std::io::BufWriter::new(std::fs::File::create(&dump)?), false);
    for r in records {
        w.write(r)?;
    }
    std::io::Write::flush(&mut w.into_inner())?;
    let asc = dir.join("bench.asc");
    let mut w = AscWriter::new(std::io::BufWriter::new(std::fs::File::create(&asc)?), records[0].timestamp)?;
    for r in records {
        w.write(r)?;
    }
    w.finish()?;
    let blf = dir.join("bench.blf");
    let mut w = BlfWriter::new(std::io::BufWriter::new(std::fs::File::create(&blf)?), records[0].timestamp)?;
    for r in records {
        w.write(r)?;
    }
    w.finish()?;
    Ok((dump, asc, blf))
}

/// Seconds to read every frame of `path`, and the frames.
fn ours(kind: &str, path: &Path) -> Result<(usize, f64)> {
    let input = BufReader::with_capacity(1 << 16, std::fs::File::open(path)?);
    let start = Instant::now();
    let n = if kind == "asc" {
        AscReader::new(input, OnError::Fail).map(|r| r.map(|_| ())).collect::<Result<Vec<()>, _>>()?.len()
    } else if kind == "blf" {
        BlfReader::new(input, OnError::Fail).map(|r| r.map(|_| ())).collect::<Result<Vec<()>, _>>()?.len()
    } else {
        Reader::new(input, OnError::Fail).map(|r| r.map(|_| ())).collect::<Result<Vec<()>, _>>()?.len()
    };
    Ok((n, start.elapsed().as_secs_f64()))
}

fn python_can(python: &str, kind: &str, path: &Path) -> Result<(usize, f64)> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/bench_logs.py");
    let out = std::process::Command::new(python)
        .arg(script)
        .arg(kind)
        .arg(path)
        .output()
        .with_context(|| format!("running {python} (python-can: scripts/setup.sh installs it under target/py)"))?;
    if !out.status.success() {
        bail!("python-can's {kind} reader failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut it = text.split_whitespace();
    let n = it.next().and_then(|v| v.parse().ok()).context("python-can printed no frame count")?;
    let s = it.next().and_then(|v| v.parse().ok()).context("python-can printed no time")?;
    Ok((n, s))
}

/// Runs the benchmark; the Markdown section it writes.
pub fn bench_logs(frames: usize, rounds: usize, python: &str) -> Result<String> {
    anyhow::ensure!(frames > 0 && rounds > 0, "--frames and --rounds must be at least 1");
    let dir = hugdrl_sim::io::scratch_dir("bench-logs")?;
    let records = traffic(frames);
    let (dump, asc, blf) = write_files(&dir, &records)?;
    let mut body = String::new();
    let _ = writeln!(
        body,
        "`hugdrl bench logs --frames {frames} --rounds {rounds}`: {frames} frames (8-byte classic on 17 ids, \
         a 64-byte FD frame in ten), read to the end; hugdrl on one thread, python-can's reader in the same run; \
         the median round.\n"
    );
    let _ = writeln!(
        body,
        "| format | file | hugdrl frames/s | python-can frames/s | hugdrl ÷ python-can | target ≥ 1 M frames/s |"
    );
    let _ = writeln!(body, "|---|---|---|---|---|---|");
    for (kind, path) in [("candump", &dump), ("asc", &asc), ("blf", &blf)] {
        let mut ratios = Vec::new();
        for round in 0..rounds {
            let (n, s) = ours(kind, path)?;
            let (pn, ps) = python_can(python, kind, path)?;
            anyhow::ensure!(n == frames && pn == frames, "{kind}: read {n} (python-can {pn}) of {frames} frames");
            println!(
                "{kind} round {}: hugdrl {:.0} frames/s, python-can {:.0} frames/s",
                round + 1,
                n as f64 / s,
                pn as f64 / ps
            );
            ratios.push((n as f64 / s, pn as f64 / ps));
        }
        ratios.sort_by(|a, b| (a.0 / a.1).total_cmp(&(b.0 / b.1)));
        let (r, p) = ratios[ratios.len() / 2];
        let size = std::fs::metadata(path)?.len() as f64 / 1e6;
        let met = if r >= TARGET_FRAMES_PER_S { "met" } else { "not met" };
        let _ =
            writeln!(body, "| {kind} | {size:.1} MB | {:.2} M | {:.3} M | {:.1}× | {met} |", r / 1e6, p / 1e6, r / p);
    }
    Ok(body)
}
