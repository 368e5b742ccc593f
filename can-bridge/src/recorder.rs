//! The bridge's candump log: every frame it sees, one `candump -L` line each,
//! rotated by size.
//!
//! **Flush policy.** With [`Flush::Frame`] the lines of the frames one
//! receive call returns (up to [`crate::port::RX_BATCH`], one
//! `recvmmsg(2)`) go to the kernel in one `write(2)` *before* any of them is
//! acted on or published, and a sent frame's line right after its send, so
//! a bridge killed at any instant (even with SIGKILL) has logged every frame
//! it published: the kernel owns the bytes once `write` returns. With
//! [`Flush::Batch`] the lines of one wake-up are written together at its end.
//! Neither calls `fsync`: a power loss can still lose the page cache.
//!
//! **Rotation.** When a file would exceed `max_bytes`, it is closed and the
//! next one is opened: `bridge.log`, `bridge.1.log`, `bridge.2.log`, … (a
//! line is never split between files).
//!
//! **Failed writes** (a full disk, an I/O error) lose the lines of that
//! write and nothing else: a partly written line is cut off again
//! (`ftruncate` to the last whole line), so the file stays a valid log, and
//! the lost lines are counted. Consecutive failures form one gap, whose
//! first and last frame times [`Recorder::take_notice`] reports when it
//! opens and again, with its count, when writing works again.

use crate::config::Flush;
use can_log::candump::{format_record, Record};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A rotating candump log writer.
#[derive(Debug)]
pub struct Recorder {
    base: PathBuf,
    max_bytes: u64,
    flush: Flush,
    file: File,
    index: u32,
    written: u64,
    pending: Vec<u8>,
    pending_lines: u64,
    accepted: u64,
    failed_writes: u64,
    lost_lines: u64,
    gap: Option<Gap>,
    notice: Option<String>,
}

/// Lines lost by consecutive failed writes: the frames' times as the lines
/// give them (candump's `(secs.frac)`).
#[derive(Clone, Debug, PartialEq, Eq)]
struct Gap {
    first: String,
    last: String,
    lines: u64,
}

/// The `(secs.frac)` time a candump `-L` line starts with.
fn line_time(line: &[u8]) -> String {
    let end = line.iter().position(|&b| b == b')').map_or(0, |i| i + 1);
    String::from_utf8_lossy(line.get(..end).unwrap_or_default()).into_owned()
}

/// The times of the first and the last line of `buf` (whole lines).
fn first_and_last(buf: &[u8]) -> (String, String) {
    let body = buf.strip_suffix(b"\n").unwrap_or(buf);
    let last = body.iter().rposition(|&b| b == b'\n').map_or(body, |i| &body[i + 1..]);
    (line_time(body), line_time(last))
}

/// The path of rotation `index` of `base` (`x.log`, `x.1.log`, …).
#[must_use]
pub fn rotated_path(base: &Path, index: u32) -> PathBuf {
    if index == 0 {
        return base.to_path_buf();
    }
    let stem = base.file_stem().map_or_else(|| "log".into(), |s| s.to_string_lossy().into_owned());
    let name = match base.extension() {
        Some(ext) => format!("{stem}.{index}.{}", ext.to_string_lossy()),
        None => format!("{stem}.{index}"),
    };
    base.with_file_name(name)
}

impl Recorder {
    /// Opens `base` for appending (an existing session continues in it).
    ///
    /// # Errors
    /// The file cannot be created.
    pub fn open(base: &Path, max_bytes: u64, flush: Flush) -> std::io::Result<Self> {
        if let Some(dir) = base.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        // Continue after the newest existing rotation.
        let mut index = 0;
        while rotated_path(base, index + 1).exists() {
            index += 1;
        }
        let path = rotated_path(base, index);
        let file = OpenOptions::new().create(true).append(true).open(&path)?;
        let written = file.metadata()?.len();
        Ok(Self {
            base: base.to_path_buf(),
            max_bytes,
            flush,
            file,
            index,
            written,
            pending: Vec::new(),
            pending_lines: 0,
            accepted: 0,
            failed_writes: 0,
            lost_lines: 0,
            gap: None,
            notice: None,
        })
    }

    /// The file being written.
    #[must_use]
    pub fn current_path(&self) -> PathBuf {
        rotated_path(&self.base, self.index)
    }

    /// Lines logged since opening: written, or pending with
    /// [`Flush::Batch`]; lost lines are not counted.
    #[must_use]
    pub fn lines(&self) -> u64 {
        self.accepted - self.lost_lines
    }

    /// Writes that failed since opening.
    #[must_use]
    pub fn failed_writes(&self) -> u64 {
        self.failed_writes
    }

    /// Lines lost by failed writes since opening.
    #[must_use]
    pub fn lost_lines(&self) -> u64 {
        self.lost_lines
    }

    /// What changed about the log's health since the last call, for the
    /// operator: a gap that opened (the error and the first frame not
    /// recorded) or one that closed (how many lines, from which frame time
    /// to which).
    pub fn take_notice(&mut self) -> Option<String> {
        self.notice.take()
    }

    /// Counts the lines of `buf` lost with error `e`, opening or widening
    /// the gap.
    fn lose(&mut self, buf: &[u8], lines: u64, e: &std::io::Error) {
        self.failed_writes += 1;
        if lines == 0 {
            return;
        }
        self.lost_lines += lines;
        let (first, last) = first_and_last(buf);
        match &mut self.gap {
            Some(g) => {
                g.last = last;
                g.lines += lines;
            }
            None => {
                self.notice =
                    Some(format!("{}: {e}: frames from {first} on are not recorded", self.current_path().display()));
                self.gap = Some(Gap { first, last, lines });
            }
        }
    }

    /// A write went through: closes the gap, if one is open.
    fn recovered(&mut self) {
        if let Some(g) = self.gap.take() {
            self.notice = Some(format!(
                "{}: recording again; {} frames from {} to {} were not recorded",
                self.current_path().display(),
                g.lines,
                g.first,
                g.last
            ));
        }
    }

    /// Logs one record.
    ///
    /// # Errors
    /// Writing failed.
    pub fn log(&mut self, record: &Record) -> std::io::Result<()> {
        self.log_all(std::iter::once(record)).map(|_| ())
    }

    /// Logs several records: with [`Flush::Frame`] in one `write(2)` (one
    /// per file where the batch crosses a rotation), before the call
    /// returns. Returns how many were logged.
    ///
    /// # Errors
    /// Writing failed.
    pub fn log_all<'r>(&mut self, records: impl IntoIterator<Item = &'r Record>) -> std::io::Result<u64> {
        self.log_lines(records, |buf, r| {
            buf.extend_from_slice(format_record(r).as_bytes());
            buf.push(b'\n');
        })
    }

    /// [`Recorder::log_all`] for frames received on `interface`, formatted
    /// without allocating ([`crate::port::append_log_line`]).
    ///
    /// # Errors
    /// Writing failed.
    pub fn log_frames<'r>(
        &mut self,
        interface: &str,
        frames: impl IntoIterator<Item = &'r crate::shm::RawFrame>,
    ) -> std::io::Result<u64> {
        self.log_lines(frames, |buf, raw| crate::port::append_log_line(buf, interface, raw))
    }

    /// Appends each item's line (with its newline) to one buffer, rotating
    /// between lines, and writes it ([`Flush::Frame`]) or keeps it pending
    /// ([`Flush::Batch`]).
    fn log_lines<T>(
        &mut self,
        items: impl IntoIterator<Item = T>,
        line: impl Fn(&mut Vec<u8>, T),
    ) -> std::io::Result<u64> {
        let mut n = 0;
        let mut buf = std::mem::take(&mut self.pending);
        let mut in_buf = std::mem::take(&mut self.pending_lines);
        let mut result = Ok(());
        for item in items {
            n += 1;
            let start = buf.len();
            line(&mut buf, item);
            let len = (buf.len() - start) as u64;
            if self.max_bytes > 0 && self.written + buf.len() as u64 > self.max_bytes && self.written + start as u64 > 0
            {
                // This line starts the next file: write what fits this one.
                let tail = buf.split_off(start);
                if let Err(e) = self.write_lines(&buf, in_buf).and_then(|()| self.rotate_for(len)) {
                    result = Err(e);
                }
                buf = tail;
                in_buf = 0;
            }
            in_buf += 1;
        }
        if self.flush == Flush::Frame {
            if let Err(e) = self.write_lines(&buf, in_buf) {
                result = Err(e);
            }
            buf.clear();
            in_buf = 0;
        }
        self.pending = buf;
        self.pending_lines = in_buf;
        self.accepted += n;
        result.map(|()| n)
    }

    /// Writes `lines` whole lines, or none of them: on an error the file is
    /// cut back to its last whole line and the lines are counted lost.
    fn write_lines(&mut self, bytes: &[u8], lines: u64) -> std::io::Result<()> {
        if bytes.is_empty() {
            return Ok(());
        }
        match self.file.write_all(bytes) {
            Ok(()) => {
                self.written += bytes.len() as u64;
                self.recovered();
                Ok(())
            }
            Err(e) => {
                // A partial line would make the rest of the file unreadable.
                let _ = self.file.set_len(self.written);
                self.lose(bytes, lines, &e);
                Err(e)
            }
        }
    }

    /// Writes pending lines ([`Flush::Batch`]).
    ///
    /// # Errors
    /// Writing failed (the lines are counted lost).
    pub fn flush(&mut self) -> std::io::Result<()> {
        let pending = std::mem::take(&mut self.pending);
        let lines = std::mem::take(&mut self.pending_lines);
        self.write_lines(&pending, lines)
    }

    fn rotate_for(&mut self, extra: u64) -> std::io::Result<()> {
        if self.max_bytes == 0 || self.written == 0 || self.written + extra <= self.max_bytes {
            return Ok(());
        }
        self.index += 1;
        self.file = OpenOptions::new().create(true).append(true).open(self.current_path())?;
        self.written = self.file.metadata()?.len();
        Ok(())
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.flush();
    }
}

/// Reads every rotation of a log in order.
///
/// # Errors
/// A file cannot be read.
pub fn read_all(base: &Path) -> std::io::Result<String> {
    let mut out = String::new();
    let mut index = 0;
    while rotated_path(base, index).exists() {
        out.push_str(&std::fs::read_to_string(rotated_path(base, index))?);
        index += 1;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_log::candump::{parse_line, CanId, LogFrame, Timestamp};

    fn rec(i: u32) -> Record {
        Record {
            timestamp: Timestamp::from_micros((100 + u64::from(i)) * 1_000_000 + u64::from(i)),
            interface: "vcan0".into(),
            frame: LogFrame::Data { id: CanId::Standard(0x0C1), data: i.to_le_bytes().to_vec(), len8_dlc: None },
            direction: None,
        }
    }

    #[test]
    fn rotates_without_splitting_lines_and_loses_nothing() {
        for flush in [Flush::Frame, Flush::Batch] {
            let dir = std::env::temp_dir().join(format!("hugdrl-rec-{}-{flush:?}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            let base = dir.join("bridge.log");
            let mut r = Recorder::open(&base, 200, flush).expect("open");
            for i in 0..20 {
                r.log(&rec(i)).expect("log");
            }
            // Batches too, crossing rotations.
            let batch: Vec<Record> = (20..50).map(rec).collect();
            assert_eq!(r.log_all(&batch[..13]).expect("log"), 13);
            assert_eq!(r.log_all(&batch[13..]).expect("log"), 17);
            assert_eq!(r.lines(), 50);
            drop(r);
            assert!(rotated_path(&base, 3).exists(), "{flush:?}: rotated");
            for idx in 0..4 {
                let len = std::fs::metadata(rotated_path(&base, idx)).expect("file").len();
                assert!(len <= 200, "{flush:?}: file {idx} has {len} bytes");
            }
            let all = read_all(&base).expect("read");
            let got: Vec<Record> = all.lines().map(|l| parse_line(l).expect("line")).collect();
            assert_eq!(got, (0..50).map(rec).collect::<Vec<_>>(), "{flush:?}");
            let _ = std::fs::remove_dir_all(&dir);
        }
    }

    #[test]
    fn a_full_disk_loses_only_the_lines_it_refused_and_says_which() {
        // /dev/full refuses every write with ENOSPC.
        let Ok(mut r) = Recorder::open(Path::new("/dev/full"), 0, Flush::Frame) else { return };
        let e = r.log_all(&[rec(1), rec(2)]).expect_err("ENOSPC");
        assert_eq!(e.raw_os_error(), Some(libc::ENOSPC));
        let notice = r.take_notice().expect("the gap is reported when it opens");
        assert!(notice.starts_with("/dev/full: No space left on device"), "{notice}");
        assert!(notice.ends_with("frames from (101.000001) on are not recorded"), "{notice}");
        r.log(&rec(3)).expect_err("still full");
        assert_eq!(r.take_notice(), None, "one notice per gap");
        assert_eq!((r.failed_writes(), r.lost_lines(), r.lines()), (2, 3, 0));
        let mut batch = Recorder::open(Path::new("/dev/full"), 0, Flush::Batch).expect("open");
        assert_eq!(batch.log_all(&[rec(4), rec(5)]).expect("pending"), 2);
        batch.flush().expect_err("ENOSPC");
        assert_eq!((batch.lost_lines(), batch.lines()), (2, 0));
        assert!(batch.take_notice().expect("gap").contains("from (104.000004) on"));
        std::mem::forget(batch);
    }

    #[test]
    fn a_gap_closes_when_writes_go_through_again() {
        let dir = std::env::temp_dir().join(format!("hugdrl-rec-gap-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let base = dir.join("g.log");
        let mut r = Recorder::open(&base, 0, Flush::Frame).expect("open");
        r.log(&rec(1)).expect("log");
        // The state a failed write leaves: a gap of two lines.
        let lost: Vec<u8> =
            [rec(2), rec(3)].iter().flat_map(|x| format!("{}\n", format_record(x)).into_bytes()).collect();
        r.lose(&lost, 2, &std::io::Error::from_raw_os_error(libc::ENOSPC));
        assert!(r.take_notice().expect("opened").contains("from (102.000002) on"));
        r.log(&rec(4)).expect("log");
        assert_eq!(
            r.take_notice().expect("closed"),
            format!(
                "{}: recording again; 2 frames from (102.000002) to (103.000003) were not recorded",
                base.display()
            )
        );
        let text = std::fs::read_to_string(&base).expect("read");
        assert_eq!(text.lines().count(), 2);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn frame_policy_hands_each_line_to_the_kernel_at_once() {
        let dir = std::env::temp_dir().join(format!("hugdrl-rec-now-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let base = dir.join("b.log");
        let mut r = Recorder::open(&base, 0, Flush::Frame).expect("open");
        r.log(&rec(1)).expect("log");
        // Without dropping or flushing: the line is already in the file.
        let text = std::fs::read_to_string(&base).expect("read");
        assert_eq!(text.lines().count(), 1);
        r.log_all(&[rec(2), rec(3), rec(4)]).expect("log");
        let text = std::fs::read_to_string(&base).expect("read");
        assert_eq!(text.lines().count(), 4);
        std::mem::forget(r);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
