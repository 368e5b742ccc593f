//! Reading and writing whole logs, a line at a time.

use super::{format_entry, format_record, parse_entry, DropCount, Entry, Record};
use crate::lines::{Line, Lines, Skips};
pub use crate::lines::{LogError, OnError, ParseError, MAX_KEPT, MAX_LINE_BYTES};
use std::io::{BufRead, Write};

/// Reads a log's entries with their line numbers. As an iterator it gives
/// the frames and keeps the drop notices ([`Reader::drops`]); blank lines
/// are counted ([`Reader::blank_lines`]).
#[derive(Debug)]
pub struct Reader<R> {
    pub(super) lines: Lines<R>,
    on_error: OnError,
    skips: Skips,
    drops: Vec<(usize, DropCount)>,
    drop_notices: usize,
    dropped_frames: u64,
    blank: usize,
}

impl<R: BufRead> Reader<R> {
    /// A reader over `input`.
    pub fn new(input: R, on_error: OnError) -> Self {
        Self {
            lines: Lines::new(input),
            on_error,
            skips: Skips::default(),
            drops: Vec::new(),
            drop_notices: 0,
            dropped_frames: 0,
            blank: 0,
        }
    }

    /// The first [`MAX_KEPT`] lines skipped, with why.
    #[must_use]
    pub fn skipped(&self) -> &[(usize, ParseError)] {
        &self.skips.kept
    }

    /// Lines skipped so far.
    #[must_use]
    pub fn skipped_count(&self) -> usize {
        self.skips.count
    }

    /// The first [`MAX_KEPT`] drop notices read through the iterator, with
    /// their lines.
    #[must_use]
    pub fn drops(&self) -> &[(usize, DropCount)] {
        &self.drops
    }

    /// Drop notices read through the iterator.
    #[must_use]
    pub fn drop_notices(&self) -> usize {
        self.drop_notices
    }

    /// Frames the log says were lost: the sum of its drop notices.
    #[must_use]
    pub fn dropped_frames(&self) -> u64 {
        self.dropped_frames
    }

    /// Blank lines so far.
    #[must_use]
    pub fn blank_lines(&self) -> usize {
        self.blank
    }

    /// Lines read so far.
    #[must_use]
    pub fn lines_read(&self) -> usize {
        self.lines.line
    }

    /// The next entry, a frame or a drop notice, with its line number.
    pub fn next_entry(&mut self) -> Option<Result<(usize, Entry), LogError>> {
        loop {
            let parsed = match self.lines.next_line()? {
                Err(e) => return Some(Err(e)),
                Ok(Line::Bad(e)) => Err(e),
                Ok(Line::Text(t)) if t.trim().is_empty() => {
                    self.blank += 1;
                    continue;
                }
                Ok(Line::Text(t)) => parse_entry(t),
            };
            let line = self.lines.line;
            match parsed {
                Ok(e) => return Some(Ok((line, e))),
                Err(e) if self.on_error == OnError::Skip => self.skips.push(line, e),
                Err(source) => return Some(Err(LogError::Parse { line, source })),
            }
        }
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<(usize, Record), LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            match self.next_entry()? {
                Ok((line, Entry::Frame(r))) => return Some(Ok((line, r))),
                Ok((line, Entry::Drops(d))) => {
                    self.drop_notices += 1;
                    self.dropped_frames = self.dropped_frames.saturating_add(d.dropped);
                    if self.drops.len() < MAX_KEPT {
                        self.drops.push((line, d));
                    }
                }
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// Writes records, one line each; `flush_each` flushes after every line (so
/// a killed process loses nothing already written).
#[derive(Debug)]
pub struct Writer<W: Write> {
    out: W,
    flush_each: bool,
}

impl<W: Write> Writer<W> {
    /// A writer over `out`.
    pub fn new(out: W, flush_each: bool) -> Self {
        Self { out, flush_each }
    }

    /// Writes one record.
    ///
    /// # Errors
    /// I/O errors.
    pub fn write(&mut self, r: &Record) -> std::io::Result<()> {
        writeln!(self.out, "{}", format_record(r))?;
        self.flushed()
    }

    /// Writes one entry (a frame or a drop notice).
    ///
    /// # Errors
    /// I/O errors.
    pub fn write_entry(&mut self, e: &Entry) -> std::io::Result<()> {
        writeln!(self.out, "{}", format_entry(e))?;
        self.flushed()
    }

    fn flushed(&mut self) -> std::io::Result<()> {
        if self.flush_each {
            self.out.flush()?;
        }
        Ok(())
    }

    /// The inner writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}
