//! Vector ASC and BLF against python-can: python-can reads what `AscWriter`
//! and `BlfWriter` write, and `AscReader` and `BlfReader` read what
//! python-can's `ASCWriter` and `BLFWriter` write, frame for frame (the test
//! venv has python-can; `PYTHON` names its Python).

use can_log::asc::{AscReader, AscWriter};
use can_log::blf::{BlfReader, BlfWriter};
use can_log::candump::{format_record, parse_line, CanId, Direction, LogFrame, Record, Timestamp, FD_LENGTHS};
use can_log::OnError;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Frames of every kind python-can's ASC and BLF dialects hold: standard and
/// extended data frames of 0 to 8 bytes, remote frames, CAN FD of every
/// non-zero length with BRS and ESI, error frames, on three channels, both
/// directions. (Left out: a raw DLC above 8, which python-can reads as a
/// CAN FD length, and zero-length CAN FD frames, which it reads as remote.)
fn frames() -> Vec<Record> {
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    // The first frame on a whole millisecond above 100: python-can writes the
    // trigger block's milliseconds without zero padding.
    let mut t_us = 1_797_997_201_250_000_u64;
    let mut out = Vec::new();
    for k in 0..400_u64 {
        let r = next();
        let id = if r & 1 == 0 {
            CanId::Standard((r >> 8) as u16 & 0x7FF)
        } else {
            CanId::Extended((r >> 8) as u32 & 0x1FFF_FFFF)
        };
        let bytes = |n: usize| (0..n).map(|i| (r >> (i % 7 * 8)) as u8 ^ i as u8).collect::<Vec<u8>>();
        let frame = match k % 4 {
            0 | 1 => LogFrame::Data { id, data: bytes((r >> 40) as usize % 9), len8_dlc: None },
            2 if r & 2 == 0 => LogFrame::Remote { id, len: (r >> 40) as u8 % 9, len8_dlc: None },
            2 => LogFrame::Error { class: 0, data: vec![] },
            _ => LogFrame::Fd {
                id,
                flags: 4 | (r >> 44) as u8 & 3,
                data: bytes(FD_LENGTHS[1 + (r >> 48) as usize % 15]),
            },
        };
        let tx = r & 4 != 0 && !matches!(frame, LogFrame::Error { .. });
        out.push(Record {
            timestamp: Timestamp::from_micros(t_us),
            interface: format!("can{}", (r >> 56) % 3),
            frame,
            direction: Some(if tx { Direction::Tx } else { Direction::Rx }),
        });
        t_us += 1 + next() % 20_000;
    }
    out
}

fn python(args: &[&Path], mode: &str) -> String {
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/check_logs.py");
    let out = Command::new(&python)
        .env("TZ", "UTC")
        .arg(script)
        .arg(mode)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e} (the README test command installs python-can)"));
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "python-can {mode} failed (is python-can installed?)\n{text}");
    text
}

fn dir(name: &str) -> PathBuf {
    hugdrl_sim::io::scratch_dir(name).expect("scratch dir")
}

/// Asserts that `got` are the `want` records, frame for frame.
fn same_frames(got: &[Record], want: &[Record], who: &str) {
    assert_eq!(got.len(), want.len(), "frames {who} read");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(g, w, "frame {k}: {who} read {} for {}", format_record(g), format_record(w));
    }
}

/// python-can reads `log` (ours) in `d`; its frames must be `want`.
fn python_can_reads(d: &Path, log: &Path, want: &[Record]) {
    let back = d.join("python-can.log");
    println!("{}", python(&[log, &back], "read"));
    let text = std::fs::read_to_string(&back).expect("python-can's lines");
    let got: Vec<Record> = text.lines().map(|l| parse_line(l).unwrap_or_else(|e| panic!("{l}: {e}"))).collect();
    same_frames(&got, want, "python-can");
}

/// python-can writes `records` as `name` in `d`; returns the file.
fn python_can_writes(d: &Path, records: &[Record], name: &str) -> PathBuf {
    let lines: String = records.iter().map(|r| format_record(r) + "\n").collect();
    let src = d.join("frames.log");
    std::fs::write(&src, lines).expect("write");
    let out = d.join(name);
    println!("{}", python(&[&src, &out], "write"));
    out
}

#[test]
fn python_can_reads_what_we_write() {
    let d = dir("asc-to-python-can");
    let records = frames();
    let mut w = AscWriter::new(Vec::new(), records[0].timestamp).expect("header");
    for r in &records {
        w.write(r).expect("an ASC frame");
    }
    let asc = d.join("ours.asc");
    std::fs::write(&asc, w.finish().expect("end")).expect("write");
    python_can_reads(&d, &asc, &records);
}

#[test]
fn we_read_what_python_can_writes() {
    let d = dir("asc-from-python-can");
    let records = frames();
    let asc = python_can_writes(&d, &records, "python-can.asc");
    let file = std::io::BufReader::new(std::fs::File::open(&asc).expect("python-can's ASC"));
    let mut reader = AscReader::new(file, OnError::Fail);
    let got: Vec<Record> = reader.by_ref().map(|x| x.unwrap_or_else(|e| panic!("{e}")).1).collect();
    same_frames(&got, &records, "AscReader");
    assert_eq!(reader.skipped_count(), 0);
}

/// A record with its time rounded to the microsecond: python-can carries
/// times as float seconds, and its `BLFWriter` truncates to the nanosecond.
fn to_micros(mut r: Record) -> Record {
    r.timestamp = Timestamp::from_micros(u64::try_from((r.timestamp.as_nanos() + 500) / 1000).expect("a time"));
    r
}

#[test]
fn python_can_reads_the_blf_we_write() {
    let d = dir("blf-to-python-can");
    let records = frames();
    let mut w = BlfWriter::new(std::io::Cursor::new(Vec::new()), records[0].timestamp).expect("header");
    for r in &records {
        w.write(r).expect("a BLF frame");
    }
    let blf = d.join("ours.blf");
    std::fs::write(&blf, w.finish().expect("end").into_inner()).expect("write");
    python_can_reads(&d, &blf, &records);
}

#[test]
fn we_read_the_blf_python_can_writes() {
    let d = dir("blf-from-python-can");
    let records = frames();
    let blf = python_can_writes(&d, &records, "python-can.blf");
    let file = std::io::BufReader::new(std::fs::File::open(&blf).expect("python-can's BLF"));
    let mut reader = BlfReader::new(file, OnError::Fail);
    let got: Vec<Record> = reader.by_ref().map(|x| to_micros(x.unwrap_or_else(|e| panic!("{e}")).1)).collect();
    same_frames(&got, &records, "BlfReader");
    assert_eq!(reader.skipped_count(), 0);
    let h = reader.header().expect("a header");
    assert_eq!(h.objects as usize, records.len(), "python-can's object count");
    assert_eq!(h.start_ns, records[0].timestamp.as_nanos() / 1_000_000 * 1_000_000, "the start, to the ms");
}
