//! What every text log reader shares: lines read within a bounded buffer,
//! the errors that name a line and a character column, and the skipped
//! lines kept and counted.

use std::fmt::Write as _;
use std::io::BufRead;

/// The longest line a reader takes: a CAN XL frame's 2048 bytes with `.`
/// separators (6 143 characters) and a generous header. A longer line is
/// reported (or skipped) without being held in memory.
pub const MAX_LINE_BYTES: usize = 8192;

/// Skipped lines and notices a reader keeps with their line numbers; past
/// these it only counts, so that memory stays bounded on any input.
pub const MAX_KEPT: usize = 1000;

/// Characters of a line's text shown in an error (the rest elided).
const SHOWN_CHARS: usize = 40;

/// Why a line was not taken.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("column {column}: {reason}")]
pub struct ParseError {
    /// 1-based character column where the problem starts.
    pub column: usize,
    /// What is wrong.
    pub reason: String,
}

/// A line of a log file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// Syntax.
    #[error("line {line}: {source}")]
    Parse {
        /// 1-based line number.
        line: usize,
        /// The problem.
        source: ParseError,
    },
    /// A binary log's object (BLF).
    #[error(transparent)]
    Object(#[from] crate::blf::ObjectError),
    /// I/O.
    #[error("line {line}: {source}")]
    Io {
        /// Line being read.
        line: usize,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// What a reader does with a line it cannot parse.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnError {
    /// Return the error (the caller decides).
    Fail,
    /// Skip the line and count it.
    Skip,
}

/// Text of a line quoted in a message: control characters (NUL among
/// them) escaped, at most 40 characters (`SHOWN_CHARS`).
#[must_use]
pub fn shown(s: &str) -> String {
    let mut out = String::new();
    for (k, c) in s.chars().enumerate() {
        if k == SHOWN_CHARS {
            out.push('…');
            break;
        }
        if c.is_control() {
            let _ = write!(out, "\\u{{{:X}}}", u32::from(c));
        } else {
            out.push(c);
        }
    }
    out
}

/// The 1-based character column of byte `byte` of `line`.
#[must_use]
pub(crate) fn column_of(line: &str, byte: usize) -> usize {
    line.char_indices().take_while(|(i, _)| *i < byte).count() + 1
}

/// One line: its text (without the newline and a trailing `\r`), or why it
/// has none.
pub(crate) enum Line<'a> {
    Text(&'a str),
    Bad(ParseError),
}

/// Lines of a log, each held within [`MAX_LINE_BYTES`].
#[derive(Debug)]
pub(crate) struct Lines<R> {
    input: R,
    /// Lines read so far.
    pub(crate) line: usize,
    pub(crate) buf: Vec<u8>,
}

impl<R: BufRead> Lines<R> {
    pub(crate) fn new(input: R) -> Self {
        Self { input, line: 0, buf: Vec::new() }
    }

    /// Bytes of the next line in `buf` (at most [`MAX_LINE_BYTES`] kept), and
    /// how many it had; `None` at the end.
    fn read_raw(&mut self) -> std::io::Result<Option<usize>> {
        self.buf.clear();
        let mut seen = 0_usize;
        loop {
            let chunk = match self.input.fill_buf() {
                Ok(c) => c,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if chunk.is_empty() {
                return Ok((seen > 0).then_some(seen));
            }
            let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
                Some(i) => (i + 1, true),
                None => (chunk.len(), false),
            };
            let body = if done { take - 1 } else { take };
            let room = MAX_LINE_BYTES.saturating_sub(self.buf.len());
            self.buf.extend_from_slice(&chunk[..body.min(room)]);
            seen += body;
            self.input.consume(take);
            if done {
                return Ok(Some(seen));
            }
        }
    }

    /// The next line, numbered in [`Lines::line`].
    pub(crate) fn next_line(&mut self) -> Option<Result<Line<'_>, LogError>> {
        let seen = match self.read_raw() {
            Ok(Some(n)) => n,
            Ok(None) => return None,
            Err(source) => return Some(Err(LogError::Io { line: self.line + 1, source })),
        };
        self.line += 1;
        if seen > MAX_LINE_BYTES {
            let reason = format!("line of {seen} bytes is longer than {MAX_LINE_BYTES}");
            return Some(Ok(Line::Bad(ParseError { column: 1, reason })));
        }
        Some(Ok(match std::str::from_utf8(&self.buf) {
            Ok(text) => Line::Text(text.trim_end_matches('\r')),
            Err(e) => {
                let good = std::str::from_utf8(&self.buf[..e.valid_up_to()]).unwrap_or_default();
                let bad = self.buf.get(e.valid_up_to()).copied().unwrap_or(0);
                Line::Bad(ParseError {
                    column: good.chars().count() + 1,
                    reason: format!("byte 0x{bad:02X} after '{}' is not UTF-8", shown(good)),
                })
            }
        }))
    }
}

/// Lines a reader skipped: the first [`MAX_KEPT`] with why, and a count.
#[derive(Debug, Default)]
pub(crate) struct Skips {
    pub(crate) kept: Vec<(usize, ParseError)>,
    pub(crate) count: usize,
}

impl Skips {
    pub(crate) fn push(&mut self, line: usize, e: ParseError) {
        self.count += 1;
        if self.kept.len() < MAX_KEPT {
            self.kept.push((line, e));
        }
    }
}

/// The 1-based channel number of interface `canN` or `vcanN`: N + 1 (ASC
/// and BLF count channels from 1).
pub(crate) fn channel_of(name: &str) -> Option<u32> {
    let n = name.strip_prefix("vcan").or_else(|| name.strip_prefix("can"))?;
    (!n.is_empty() && n.bytes().all(|c| c.is_ascii_digit())).then(|| n.parse::<u32>().ok()).flatten()?.checked_add(1)
}
