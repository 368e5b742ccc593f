//! Vector ASC, the text log of CANoe, CANalyzer and python-can.
//!
//! ```text
//! date Wed Dec 23 03:40:01.123 2026
//! base hex  timestamps absolute
//! internal events logged
//! Begin Triggerblock Wed Dec 23 03:40:01.123 2026
//!    0.000000 Start of measurement
//!    0.001000 1  123             Rx   d 8 11 22 33 44 55 66 77 88
//!    0.002000 2  1ABCDEFx        Tx   r 4
//!    0.003000 1  ErrorFrame
//!    0.004000 CANFD   1 Rx      3A0                                  1 0 d 32 00 … 0    0     3000 0 0 0 0 0
//! End TriggerBlock
//! ```
//!
//! Times count from the trigger block's date (the header's `date` where a
//! block has none), which is read as UTC: ASC writes the logger's local time
//! without a zone. `timestamps relative` counts each event from the one
//! before. `base dec` reads identifiers and data in decimal. Channel N
//! becomes interface `can{N-1}` unless a name is given
//! ([`AscReader::with_interfaces`]). Lines that are not CAN frames (the
//! header, comments, statistics, chip states, J1939, "Start of
//! measurement") are counted ([`AscReader::other_lines`]); a frame line that
//! cannot be read is an error with its line and character column, or
//! skipped and counted.

mod time;
mod write;

pub use time::{format_date, parse_date};
pub use write::{AscWriteError, AscWriter};

use crate::candump::{CanId, Direction, LogFrame, Record, Timestamp, CAN_EFF_MASK, CAN_SFF_MASK, FD_LENGTHS};
use crate::lines::{column_of, shown, Line, Lines, Skips};
use crate::{LogError, OnError, ParseError};
use std::collections::HashMap;
use std::io::BufRead;

/// The CAN FD message flags of an ASC `CANFD` line (and of BLF's
/// CAN_FD_MESSAGE_64): EDL, the frame is CAN FD.
pub const FD_FLAG_EDL: u32 = 0x1000;
/// Bit rate switch.
pub const FD_FLAG_BRS: u32 = 0x2000;
/// Error state indicator.
pub const FD_FLAG_ESI: u32 = 0x4000;
/// A remote frame (classic frames logged on a `CANFD` line).
pub const FD_FLAG_RTR: u32 = 0x0010;

/// The number base of identifiers and data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Base {
    Hex,
    Dec,
}

/// Reads an ASC log's CAN frames as [`Record`]s, with their line numbers.
#[derive(Debug)]
pub struct AscReader<R> {
    lines: Lines<R>,
    on_error: OnError,
    skips: Skips,
    state: State,
    other: usize,
}

/// What the header and the lines so far set.
#[derive(Debug)]
struct State {
    base: Base,
    relative: bool,
    start_ns: Option<u128>,
    last_ns: u128,
    interfaces: HashMap<u32, String>,
}

/// A token of a line and its byte offset.
type Tok<'a> = (usize, &'a str);

struct At {
    byte: usize,
    reason: String,
}

fn at(byte: usize, reason: impl Into<String>) -> At {
    At { byte, reason: reason.into() }
}

fn tokens(line: &str) -> Vec<Tok<'_>> {
    // One allocation for a CANFD line of 64 bytes and its tail.
    let mut out = Vec::with_capacity(96);
    let mut start = None;
    for (i, c) in line.char_indices() {
        match (c.is_whitespace(), start) {
            (true, Some(s)) => {
                out.push((s, &line[s..i]));
                start = None;
            }
            (false, None) => start = Some(i),
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, &line[s..]));
    }
    out
}

/// `S.FFFFFF` (1 to 9 decimals) as nanoseconds and the decimals' count.
fn seconds(t: &str) -> Option<(u128, usize)> {
    let (s, f) = t.split_once('.')?;
    if s.is_empty() || f.is_empty() || f.len() > 9 || !s.bytes().chain(f.bytes()).all(|c| c.is_ascii_digit()) {
        return None;
    }
    let secs: u128 = s.parse().ok()?;
    let frac: u128 = f.parse().ok()?;
    Some((secs * 1_000_000_000 + frac * 10_u128.pow(9 - f.len() as u32), f.len()))
}

/// The classic DLC → length mapping of CAN FD (python-can's `dlc2len`).
fn dlc_len(dlc: u32) -> usize {
    FD_LENGTHS[dlc.min(15) as usize]
}

impl<R: BufRead> AscReader<R> {
    /// A reader over `input`.
    pub fn new(input: R, on_error: OnError) -> Self {
        Self {
            lines: Lines::new(input),
            on_error,
            skips: Skips::default(),
            state: State { base: Base::Hex, relative: false, start_ns: None, last_ns: 0, interfaces: HashMap::new() },
            other: 0,
        }
    }

    /// Names channel N's interface (the default is `can{N-1}`).
    #[must_use]
    pub fn with_interfaces(mut self, names: HashMap<u32, String>) -> Self {
        self.state.interfaces = names;
        self
    }

    /// The first [`crate::MAX_KEPT`] lines skipped, with why.
    #[must_use]
    pub fn skipped(&self) -> &[(usize, ParseError)] {
        &self.skips.kept
    }

    /// Lines skipped.
    #[must_use]
    pub fn skipped_count(&self) -> usize {
        self.skips.count
    }

    /// Lines that are not CAN frames (header, comments, other events, blank).
    #[must_use]
    pub fn other_lines(&self) -> usize {
        self.other
    }

    /// Lines read.
    #[must_use]
    pub fn lines_read(&self) -> usize {
        self.lines.line
    }

    /// The measurement's start (the trigger block's date), once read.
    #[must_use]
    pub fn start(&self) -> Option<Timestamp> {
        self.state.start_ns.map(|ns| Timestamp::from_nanos(u64::try_from(ns).unwrap_or(u64::MAX), 6))
    }
}

impl State {
    fn interface(&mut self, channel: u32) -> String {
        self.interfaces.entry(channel).or_insert_with(|| format!("can{}", channel - 1)).clone()
    }

    /// A header line: its settings taken; `true` if it was one.
    fn header(&mut self, line: &str) -> Result<bool, At> {
        let t = tokens(line);
        let word = |k: usize| t.get(k).map_or(String::new(), |x| x.1.to_ascii_lowercase());
        match word(0).as_str() {
            "date" => {
                let text = line[t.get(1).map_or(line.len(), |x| x.0)..].trim();
                self.start_ns = self.start_ns.or(Some(parse_date(text).map_err(|r| at(t[0].0, r))?));
            }
            "begin" if word(1) == "triggerblock" => {
                if let Some(d) = t.get(2) {
                    self.start_ns = Some(parse_date(line[d.0..].trim()).map_err(|r| at(d.0, r))?);
                }
                self.last_ns = 0;
            }
            "base" => {
                self.base = match word(1).as_str() {
                    "hex" => Base::Hex,
                    "dec" => Base::Dec,
                    other => {
                        let byte = t.get(1).map_or(line.len(), |x| x.0);
                        return Err(at(byte, format!("base '{}' is neither hex nor dec", shown(other))));
                    }
                };
                if word(2) == "timestamps" {
                    self.relative = word(3) == "relative";
                }
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    fn number(&self, tok: Tok<'_>, what: &str) -> Result<u32, At> {
        let radix = if self.base == Base::Hex { 16 } else { 10 };
        u32::from_str_radix(tok.1, radix).map_err(|_| at(tok.0, format!("{what} '{}' is not a number", shown(tok.1))))
    }

    fn id(&self, tok: Tok<'_>) -> Result<CanId, At> {
        let (text, ext) = match tok.1.strip_suffix(['x', 'X']) {
            Some(t) => (t, true),
            None => (tok.1, false),
        };
        let v = self.number((tok.0, text), "identifier")?;
        match ext {
            true if v <= CAN_EFF_MASK => Ok(CanId::Extended(v)),
            false if v <= CAN_SFF_MASK => Ok(CanId::Standard(v as u16)),
            true => Err(at(tok.0, format!("extended identifier 0x{v:X} exceeds 29 bits"))),
            false => Err(at(tok.0, format!("standard identifier 0x{v:X} exceeds 0x7FF (an extended one ends in x)"))),
        }
    }

    fn bytes(&self, toks: &[Tok<'_>], n: usize, after: usize) -> Result<Vec<u8>, At> {
        if toks.len() < n {
            let byte = toks.last().map_or(after, |t| t.0 + t.1.len());
            return Err(at(byte, format!("{n} data bytes expected, {} found", toks.len())));
        }
        toks[..n]
            .iter()
            .map(|t| {
                let v = self.number(*t, "data byte")?;
                u8::try_from(v).map_err(|_| at(t.0, format!("data byte {v} exceeds 255")))
            })
            .collect()
    }

    /// A classic frame after `time channel`: `ID Rx|Tx d DLC bytes…` or `ID Rx|Tx r [DLC]`.
    fn classic(&self, t: &[Tok<'_>]) -> Result<(LogFrame, Direction), At> {
        let id = self.id(t[0])?;
        let dir = direction(t[1])?;
        let kind = t.get(2).ok_or_else(|| at(t[1].0 + t[1].1.len(), "'d' or 'r' expected after the direction"))?;
        let dlc = t.get(3).map(|d| self.number(*d, "DLC")).transpose()?;
        if dlc.is_some_and(|d| d > 15) {
            return Err(at(t[3].0, "a DLC is 0 to F"));
        }
        match kind.1 {
            "r" | "R" => {
                let dlc = dlc.unwrap_or(0) as u8;
                let (len, len8_dlc) = if dlc > 8 { (8, Some(dlc)) } else { (dlc, None) };
                Ok((LogFrame::Remote { id, len, len8_dlc }, dir))
            }
            "d" | "D" => {
                let dlc = dlc.ok_or_else(|| at(kind.0 + 1, "a DLC expected after 'd'"))?;
                let n = dlc_len(dlc).min(8);
                let data = self.bytes(&t[4..], n, t[3].0 + t[3].1.len())?;
                let len8_dlc = (dlc > 8).then_some(dlc as u8);
                Ok((LogFrame::Data { id, data, len8_dlc }, dir))
            }
            other => Err(at(kind.0, format!("'{}' is neither d (data) nor r (remote)", shown(other)))),
        }
    }

    /// A `CANFD` line after `time CANFD`: `channel dir ID [name] BRS ESI DLC
    /// DataLength bytes… duration length flags …`.
    fn fd(&self, t: &[Tok<'_>], end: usize) -> Result<(u32, LogFrame, Direction), At> {
        let field = |k: usize, what: &str| t.get(k).copied().ok_or_else(|| at(end, format!("{what} expected")));
        let channel = channel(field(0, "a channel")?)?;
        let dir = direction(field(1, "Rx or Tx")?)?;
        let id_tok = field(2, "an identifier")?;
        if id_tok.1.eq_ignore_ascii_case("errorframe") {
            return Ok((channel, LogFrame::Error { class: 0, data: Vec::new() }, dir));
        }
        let id = self.id(id_tok)?;
        // A symbolic name stands between the identifier and BRS where the
        // logger had a database.
        let k = if t.get(3).is_some_and(|x| x.1.bytes().all(|c| c.is_ascii_digit())) { 3 } else { 4 };
        let flag = |k: usize, what: &str| -> Result<bool, At> {
            match field(k, what)? {
                (_, "0") => Ok(false),
                (_, "1") => Ok(true),
                (b, o) => Err(at(b, format!("{what} '{}' is neither 0 nor 1", shown(o)))),
            }
        };
        let (brs, esi) = (flag(k, "BRS")?, flag(k + 1, "ESI")?);
        let dlc_tok = field(k + 2, "a DLC")?;
        let dlc = u32::from_str_radix(dlc_tok.1, 16)
            .ok()
            .filter(|d| *d <= 15)
            .ok_or_else(|| at(dlc_tok.0, format!("DLC '{}' is not 0 to f", shown(dlc_tok.1))))?;
        let dl_tok = field(k + 3, "a data length")?;
        let dl: usize = dl_tok
            .1
            .parse()
            .ok()
            .filter(|n| FD_LENGTHS.contains(n))
            .ok_or_else(|| at(dl_tok.0, format!("data length '{}' is not a CAN FD length", shown(dl_tok.1))))?;
        let data = self.bytes(&t[k + 4..], dl, dl_tok.0 + dl_tok.1.len())?;
        // duration, length, then the flags (hex).
        let flags = match t.get(k + 4 + dl + 2) {
            Some(f) => u32::from_str_radix(f.1, 16)
                .map_err(|_| at(f.0, format!("message flags '{}' are not hex", shown(f.1))))?,
            None => FD_FLAG_EDL,
        };
        if flags & FD_FLAG_EDL == 0 {
            // A classic frame on a CANFD line.
            if flags & FD_FLAG_RTR != 0 {
                let len = dlc.min(8) as u8;
                return Ok((channel, LogFrame::Remote { id, len, len8_dlc: (dlc > 8).then_some(dlc as u8) }, dir));
            }
            if dl > 8 {
                return Err(at(dl_tok.0, format!("a classic frame (no EDL flag) has {dl} bytes")));
            }
            let len8_dlc = (dlc > 8 && dl == 8).then_some(dlc as u8);
            return Ok((channel, LogFrame::Data { id, data, len8_dlc }, dir));
        }
        if dlc_len(dlc) != dl {
            return Err(at(dl_tok.0, format!("data length {dl} does not match DLC {dlc:X} ({} bytes)", dlc_len(dlc))));
        }
        let flags = crate::candump::FD_FLAG_FDF | u8::from(brs) | u8::from(esi) << 1;
        Ok((channel, LogFrame::Fd { id, flags, data }, dir))
    }

    /// An event line: a frame, `None` for another event.
    fn event(&mut self, line: &str) -> Result<Option<Record>, At> {
        let t = tokens(line);
        let Some((rel_ns, decimals)) = t.first().and_then(|x| seconds(x.1)) else {
            return if self.header(line)? { Ok(None) } else { Err(at(0, "")) };
        };
        let Some(second) = t.get(1) else { return Ok(None) };
        let (channel, frame, direction) = if second.1 == "CANFD" {
            self.fd(&t[2..], line.len())?
        } else if second.1.bytes().all(|c| c.is_ascii_digit()) {
            let channel = channel(*second)?;
            match t.get(2) {
                Some(x) if x.1.eq_ignore_ascii_case("errorframe") => {
                    (channel, LogFrame::Error { class: 0, data: Vec::new() }, Direction::Rx)
                }
                Some(_) if t.get(3).is_some_and(|d| d.1 == "Rx" || d.1 == "Tx") => {
                    let (f, d) = self.classic(&t[2..])?;
                    (channel, f, d)
                }
                _ => return Ok(None),
            }
        } else {
            return Ok(None);
        };
        let ns = if self.relative { self.last_ns + rel_ns } else { rel_ns };
        self.last_ns = ns;
        let abs = self.start_ns.unwrap_or(0) + ns;
        // Nanoseconds where the line, the date or an earlier relative time had them.
        let digits = if decimals > 6 || !abs.is_multiple_of(1000) { 9 } else { 6 };
        let timestamp = Timestamp::from_nanos(u64::try_from(abs).unwrap_or(u64::MAX), digits);
        let direction = Some(direction);
        Ok(Some(Record { timestamp, interface: self.interface(channel), frame, direction }))
    }
}

fn channel(tok: Tok<'_>) -> Result<u32, At> {
    tok.1
        .parse()
        .ok()
        .filter(|c| *c >= 1)
        .ok_or_else(|| at(tok.0, format!("channel '{}' is not a number from 1", shown(tok.1))))
}

fn direction(tok: Tok<'_>) -> Result<Direction, At> {
    match tok.1 {
        "Rx" => Ok(Direction::Rx),
        "Tx" | "TxRq" => Ok(Direction::Tx),
        o => Err(at(tok.0, format!("direction '{}' is neither Rx nor Tx", shown(o)))),
    }
}

impl<R: BufRead> Iterator for AscReader<R> {
    type Item = Result<(usize, Record), LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let parsed = match self.lines.next_line()? {
                Err(e) => return Some(Err(e)),
                Ok(Line::Bad(e)) => Err(e),
                Ok(Line::Text(text)) => match self.state.event(text) {
                    Ok(Some(r)) => Ok(r),
                    Ok(None) => {
                        self.other += 1;
                        continue;
                    }
                    // Not an event and not a header: a comment or another
                    // line of a logger's own.
                    Err(e) if e.reason.is_empty() => {
                        self.other += 1;
                        continue;
                    }
                    Err(e) => Err(ParseError { column: column_of(text, e.byte), reason: e.reason }),
                },
            };
            let line = self.lines.line;
            match parsed {
                Ok(r) => return Some(Ok((line, r))),
                Err(e) if self.on_error == OnError::Skip => self.skips.push(line, e),
                Err(source) => return Some(Err(LogError::Parse { line, source })),
            }
        }
    }
}

#[cfg(test)]
mod tests;
