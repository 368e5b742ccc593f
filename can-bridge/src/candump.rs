//! can-utils log files (`candump -L`, the input of `canplayer`).
//!
//! One frame per line:
//!
//! ```text
//! (1436509052.249713) vcan0 123#DEADBEEF          classic, standard id (3 hex digits)
//! (1436509052.249713) vcan0 12345678#             extended id (8 hex digits), zero length
//! (1436509052.249713) vcan0 123#R                 remote frame; 123#R5: with length 5
//! (1436509052.249713) vcan0 123#1122334455667788_9   length 8 with raw DLC 9..F
//! (1436509052.249713) vcan0 123#R8_C             remote, length 8, raw DLC C
//! (1436509052.249713) vcan0 123##1DEADBEEF        CAN FD, flags nibble (1 BRS, 2 ESI, 4 FDF)
//! (1436509052.249713) vcan0 20000080#0000000000000000  error frame (CAN_ERR_FLAG set)
//! (1436509052.249713123) vcan0 123#00             9-digit (nanosecond) fraction
//! (1436509052.249713)  vcan0 123#00 R             padded interface, -x direction R/T
//! ```
//!
//! [`parse_line`] and [`format_record`] are exact inverses on canonical lines
//! (upper-case hex, no `.` separators, the fraction's digit count kept).
//! [`Reader`] reports a line it cannot take with its line number and reason,
//! or skips and counts such lines when asked.

use std::fmt::Write as _;
use std::io::{BufRead, Write};

/// `CAN_EFF_FLAG`: extended frame format.
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// `CAN_ERR_FLAG`: error frame.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// `CAN_EFF_MASK`: 29-bit identifier.
pub const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;
/// `CAN_SFF_MASK`: 11-bit identifier.
pub const CAN_SFF_MASK: u32 = 0x7FF;

/// A timestamp as written: seconds and a 6- or 9-digit fraction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Timestamp {
    /// Whole seconds.
    pub secs: u64,
    /// Nanoseconds within the second.
    pub nanos: u32,
    /// Digits of the fraction in the log: 6 (µs) or 9 (ns).
    pub digits: u8,
}

impl Timestamp {
    /// Microseconds since the epoch (rounded down).
    #[must_use]
    pub fn as_micros(&self) -> u64 {
        self.secs.saturating_mul(1_000_000).saturating_add(u64::from(self.nanos / 1000))
    }

    /// Nanoseconds since the epoch.
    #[must_use]
    pub fn as_nanos(&self) -> u128 {
        u128::from(self.secs) * 1_000_000_000 + u128::from(self.nanos)
    }
}

/// An identifier: 11-bit standard or 29-bit extended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CanId {
    /// 11-bit.
    Standard(u16),
    /// 29-bit.
    Extended(u32),
}

impl CanId {
    /// The raw value (without flags).
    #[must_use]
    pub fn raw(self) -> u32 {
        match self {
            Self::Standard(v) => u32::from(v),
            Self::Extended(v) => v,
        }
    }
}

/// One logged frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LogFrame {
    /// Classic data frame, 0–8 bytes; `len8_dlc` is a raw DLC 9–15 sent with 8 bytes.
    Data {
        /// Identifier.
        id: CanId,
        /// Payload.
        data: Vec<u8>,
        /// Raw DLC above 8, only with 8 bytes.
        len8_dlc: Option<u8>,
    },
    /// Classic remote frame.
    Remote {
        /// Identifier.
        id: CanId,
        /// Requested length 0–8.
        len: u8,
        /// Raw DLC above 8, only with length 8.
        len8_dlc: Option<u8>,
    },
    /// CAN FD frame.
    Fd {
        /// Identifier.
        id: CanId,
        /// Flags nibble: 1 BRS, 2 ESI, 4 FDF.
        flags: u8,
        /// Payload, a valid CAN FD length.
        data: Vec<u8>,
    },
    /// Error frame: the error class bits (`can_id` without `CAN_ERR_FLAG`) and data.
    Error {
        /// Error class (bits of `linux/can/error.h`).
        class: u32,
        /// Error details, up to 8 bytes.
        data: Vec<u8>,
    },
}

/// Traffic direction of `candump -x`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Received.
    Rx,
    /// Transmitted.
    Tx,
}

/// One log line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Record {
    /// When.
    pub timestamp: Timestamp,
    /// Interface name.
    pub interface: String,
    /// What.
    pub frame: LogFrame,
    /// Direction, if logged with `-x`.
    pub direction: Option<Direction>,
}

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
    /// I/O.
    #[error("line {line}: {source}")]
    Io {
        /// Line being read.
        line: usize,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Valid CAN FD payload lengths.
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

fn err(column: usize, reason: impl Into<String>) -> ParseError {
    ParseError { column, reason: reason.into() }
}

fn hex_nibble(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// Hex byte pairs (with optional `.` separators between bytes), up to `max`.
fn hex_bytes(s: &str, col: usize, max: usize) -> Result<Vec<u8>, ParseError> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'.' {
            i += 1;
            continue;
        }
        let hi = hex_nibble(b[i]).ok_or_else(|| err(col + i, format!("'{}' is not a hex digit", b[i] as char)))?;
        let lo = b
            .get(i + 1)
            .and_then(|&c| hex_nibble(c))
            .ok_or_else(|| err(col + i, "data has an odd number of hex digits"))?;
        out.push(hi << 4 | lo);
        if out.len() > max {
            return Err(err(col + i, format!("more than {max} data bytes")));
        }
        i += 2;
    }
    Ok(out)
}

fn parse_timestamp(s: &str) -> Result<Timestamp, ParseError> {
    let inner = s
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| err(1, "timestamp must be (seconds.fraction)"))?;
    let (secs, frac) = inner.split_once('.').ok_or_else(|| err(2, "timestamp has no '.'"))?;
    let secs: u64 = secs.parse().map_err(|_| err(2, format!("'{secs}' is not whole seconds")))?;
    let digits = frac.len();
    if !(digits == 6 || digits == 9) || !frac.bytes().all(|c| c.is_ascii_digit()) {
        return Err(err(2 + inner.find('.').unwrap_or(0) + 1, format!("fraction '{frac}' must be 6 or 9 digits")));
    }
    let v: u32 = frac.parse().map_err(|_| err(2, "bad fraction"))?;
    let nanos = if digits == 6 { v * 1000 } else { v };
    Ok(Timestamp { secs, nanos, digits: digits as u8 })
}

/// Parses one `candump -L` line.
///
/// # Errors
/// [`ParseError`] with the column and the reason.
pub fn parse_line(line: &str) -> Result<Record, ParseError> {
    let line = line.trim_end_matches(['\r', '\n']);
    let mut fields = Vec::new();
    let mut start = None;
    for (i, c) in line.char_indices() {
        match (c.is_ascii_whitespace(), start) {
            (true, Some(s)) => {
                fields.push((s, &line[s..i]));
                start = None;
            }
            (false, None) => start = Some(i),
            _ => {}
        }
    }
    if let Some(s) = start {
        fields.push((s, &line[s..]));
    }
    let (ts, ifc, frame, dir) = match fields.as_slice() {
        [t, i, f] => (t, i, f, None),
        [t, i, f, d] => (t, i, f, Some(d)),
        [] => return Err(err(1, "empty line")),
        _ => return Err(err(1, format!("expected '(time) interface frame [R|T]', found {} fields", fields.len()))),
    };
    let timestamp = parse_timestamp(ts.1).map_err(|e| err(ts.0 + e.column, e.reason))?;
    let direction = match dir {
        None => None,
        Some((_, "R")) => Some(Direction::Rx),
        Some((_, "T")) => Some(Direction::Tx),
        Some((c, other)) => return Err(err(c + 1, format!("direction '{other}' is not R or T"))),
    };
    let frame = parse_frame(frame.1).map_err(|e| err(frame.0 + e.column, e.reason))?;
    Ok(Record { timestamp, interface: ifc.1.to_string(), frame, direction })
}

/// Parses the `ID#...` part (columns relative to its start, 1-based).
///
/// # Errors
/// [`ParseError`].
pub fn parse_frame(s: &str) -> Result<LogFrame, ParseError> {
    let hash = s.find('#').ok_or_else(|| err(1, "no '#' between identifier and data"))?;
    let id_text = &s[..hash];
    if !id_text.bytes().all(|c| hex_nibble(c).is_some()) {
        return Err(err(1, format!("identifier '{id_text}' is not hex")));
    }
    let raw = u32::from_str_radix(id_text, 16).map_err(|_| err(1, format!("identifier '{id_text}' is not hex")))?;
    let rest = &s[hash + 1..];
    let col = hash + 2;
    let id = match id_text.len() {
        3 if raw <= CAN_SFF_MASK => CanId::Standard(raw as u16),
        3 => return Err(err(1, format!("standard identifier 0x{raw:X} exceeds 0x7FF"))),
        8 if raw & CAN_ERR_FLAG != 0 => {
            if rest.starts_with('#') {
                return Err(err(col, "an error frame cannot be CAN FD"));
            }
            let data = hex_bytes(rest, col, 8)?;
            return Ok(LogFrame::Error { class: raw & !CAN_ERR_FLAG & CAN_EFF_MASK, data });
        }
        8 if raw & !CAN_EFF_MASK == 0 => CanId::Extended(raw),
        8 => return Err(err(1, format!("extended identifier 0x{raw:X} has bits above 29"))),
        n => return Err(err(1, format!("identifier has {n} hex digits: 3 (standard) or 8 (extended)"))),
    };
    if let Some(fd) = rest.strip_prefix('#') {
        let flags = fd
            .bytes()
            .next()
            .and_then(hex_nibble)
            .ok_or_else(|| err(col + 1, "CAN FD frame needs a flags nibble after '##'"))?;
        let data = hex_bytes(&fd[1..], col + 2, 64)?;
        if !FD_LENGTHS.contains(&data.len()) {
            return Err(err(col + 2, format!("{} bytes is not a CAN FD length", data.len())));
        }
        return Ok(LogFrame::Fd { id, flags, data });
    }
    let (body, dlc) = match rest.split_once('_') {
        Some((b, d)) => {
            let v = (d.len() == 1)
                .then(|| hex_nibble(d.as_bytes()[0]))
                .flatten()
                .ok_or_else(|| err(col + b.len() + 1, format!("raw DLC '{d}' must be one hex digit")))?;
            if !(9..=15).contains(&v) {
                return Err(err(col + b.len() + 1, format!("raw DLC {v} must be 9..F (only for 8-byte frames)")));
            }
            (b, Some(v))
        }
        None => (rest, None),
    };
    if let Some(r) = body.strip_prefix('R') {
        let len = match r.as_bytes() {
            [] => 0,
            [c] if c.is_ascii_digit() && *c <= b'8' => c - b'0',
            _ => return Err(err(col + 1, format!("remote length '{r}' must be one digit 0..8"))),
        };
        if dlc.is_some() && len != 8 {
            return Err(err(col, "a raw DLC needs remote length 8"));
        }
        return Ok(LogFrame::Remote { id, len, len8_dlc: dlc });
    }
    let data = hex_bytes(body, col, 8)?;
    if dlc.is_some() && data.len() != 8 {
        return Err(err(col, "a raw DLC needs 8 data bytes"));
    }
    Ok(LogFrame::Data { id, data, len8_dlc: dlc })
}

fn push_id(out: &mut String, id: CanId) {
    let _ = match id {
        CanId::Standard(v) => write!(out, "{v:03X}#"),
        CanId::Extended(v) => write!(out, "{v:08X}#"),
    };
}

fn push_hex(out: &mut String, data: &[u8]) {
    for b in data {
        let _ = write!(out, "{b:02X}");
    }
}

/// The canonical `ID#...` text of a frame.
#[must_use]
pub fn format_frame(f: &LogFrame) -> String {
    let mut s = String::new();
    match f {
        LogFrame::Data { id, data, len8_dlc } => {
            push_id(&mut s, *id);
            push_hex(&mut s, data);
            if let Some(d) = len8_dlc {
                let _ = write!(s, "_{d:X}");
            }
        }
        LogFrame::Remote { id, len, len8_dlc } => {
            push_id(&mut s, *id);
            s.push('R');
            if *len > 0 {
                let _ = write!(s, "{len}");
            }
            if let Some(d) = len8_dlc {
                let _ = write!(s, "_{d:X}");
            }
        }
        LogFrame::Fd { id, flags, data } => {
            push_id(&mut s, *id);
            let _ = write!(s, "#{flags:X}");
            push_hex(&mut s, data);
        }
        LogFrame::Error { class, data } => {
            let _ = write!(s, "{:08X}#", class | CAN_ERR_FLAG);
            push_hex(&mut s, data);
        }
    }
    s
}

/// The canonical log line (without a newline).
#[must_use]
pub fn format_record(r: &Record) -> String {
    let frac = if r.timestamp.digits == 9 {
        format!("{:09}", r.timestamp.nanos)
    } else {
        format!("{:06}", r.timestamp.nanos / 1000)
    };
    let mut s = format!("({}.{frac}) {} {}", r.timestamp.secs, r.interface, format_frame(&r.frame));
    match r.direction {
        Some(Direction::Rx) => s.push_str(" R"),
        Some(Direction::Tx) => s.push_str(" T"),
        None => {}
    }
    s
}

/// What a [`Reader`] does with a line it cannot parse.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnError {
    /// Return the error (the caller decides).
    Fail,
    /// Skip the line and count it ([`Reader::skipped`]).
    Skip,
}

/// Reads records from a log, with line numbers.
#[derive(Debug)]
pub struct Reader<R> {
    input: R,
    line: usize,
    on_error: OnError,
    skipped: Vec<(usize, ParseError)>,
    buf: String,
}

impl<R: BufRead> Reader<R> {
    /// A reader over `input`.
    pub fn new(input: R, on_error: OnError) -> Self {
        Self { input, line: 0, on_error, skipped: Vec::new(), buf: String::new() }
    }

    /// Lines skipped so far, with why.
    #[must_use]
    pub fn skipped(&self) -> &[(usize, ParseError)] {
        &self.skipped
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<(usize, Record), LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            self.buf.clear();
            self.line += 1;
            match self.input.read_line(&mut self.buf) {
                Ok(0) => return None,
                Ok(_) => {}
                Err(source) => return Some(Err(LogError::Io { line: self.line, source })),
            }
            if self.buf.trim().is_empty() {
                continue;
            }
            match parse_line(&self.buf) {
                Ok(r) => return Some(Ok((self.line, r))),
                Err(e) if self.on_error == OnError::Skip => self.skipped.push((self.line, e)),
                Err(source) => return Some(Err(LogError::Parse { line: self.line, source })),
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

#[cfg(test)]
mod tests;
