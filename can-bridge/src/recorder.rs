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

use crate::candump::{format_record, Record};
use crate::config::Flush;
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
    lines: u64,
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
        Ok(Self { base: base.to_path_buf(), max_bytes, flush, file, index, written, pending: Vec::new(), lines: 0 })
    }

    /// The file being written.
    #[must_use]
    pub fn current_path(&self) -> PathBuf {
        rotated_path(&self.base, self.index)
    }

    /// Lines written since opening.
    #[must_use]
    pub fn lines(&self) -> u64 {
        self.lines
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
        let mut result = Ok(());
        for item in items {
            let start = buf.len();
            line(&mut buf, item);
            let len = (buf.len() - start) as u64;
            if self.max_bytes > 0 && self.written + buf.len() as u64 > self.max_bytes && self.written + start as u64 > 0
            {
                // This line starts the next file: write what fits this one.
                let tail = buf.split_off(start);
                if let Err(e) = self.write_now(&buf).and_then(|()| self.rotate_for(len)) {
                    result = Err(e);
                    buf.clear();
                    break;
                }
                buf = tail;
            }
            n += 1;
        }
        if result.is_ok() && self.flush == Flush::Frame {
            result = self.write_now(&buf);
            buf.clear();
        }
        self.pending = buf;
        result?;
        self.lines += n;
        Ok(n)
    }

    fn write_now(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        if !bytes.is_empty() {
            self.file.write_all(bytes)?;
            self.written += bytes.len() as u64;
        }
        Ok(())
    }

    /// Writes pending lines ([`Flush::Batch`]).
    ///
    /// # Errors
    /// Writing failed.
    pub fn flush(&mut self) -> std::io::Result<()> {
        if !self.pending.is_empty() {
            self.file.write_all(&self.pending)?;
            self.written += self.pending.len() as u64;
            self.pending.clear();
        }
        Ok(())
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
    use crate::candump::{parse_line, CanId, LogFrame, Timestamp};

    fn rec(i: u32) -> Record {
        Record {
            timestamp: Timestamp { secs: 100 + u64::from(i), nanos: 1000 * i, digits: 6 },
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
