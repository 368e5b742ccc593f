//! can-utils log files (`candump -L`, the input of `canplayer`).
//!
//! One entry per line:
//!
//! ```text
//! (1436509052.249713) vcan0 123#DEADBEEF          classic, standard id (3 hex digits)
//! (1436509052.249713) vcan0 12345678#             extended id (8 hex digits), zero length
//! (1436509052.249713) vcan0 123#R                 remote frame; 123#R5: with length 5
//! (1436509052.249713) vcan0 123#1122334455667788_9   length 8 with raw DLC 9..F
//! (1436509052.249713) vcan0 123#R8_C             remote, length 8, raw DLC C
//! (1436509052.249713) vcan0 123##1DEADBEEF        CAN FD, flags nibble (1 BRS, 2 ESI, 4 FDF)
//! (1436509052.249713) vcan0 20000080#0000000000000000  error frame (CAN_ERR_FLAG set)
//! (1436509052.249713) xl0 45123#81:00:12345678#1122   CAN XL: VCID 45, priority 123, flags, SDT, AF
//! (1436509052.249713123) vcan0 123#00             9-digit (nanosecond) fraction
//! (000.176276) vcan0 123#00                       `-t z`: seconds zero-padded, width kept
//! (1436509052.249713)  vcan0 123#00 R             padded interface, -x direction R/T
//! DROPCOUNT: dropped 3 CAN frames on 'vcan0' socket (total drops 7)
//! ```
//!
//! [`parse_entry`] and [`format_entry`] are exact inverses on canonical lines
//! (upper-case hex, no `.` separators, the seconds' width and the fraction's
//! digit count kept); [`parse_line`] and [`format_record`] are the same for
//! frame lines. Columns in errors count characters from 1 and point at the
//! offending one. [`Reader`] reports a line it cannot take with its line
//! number and reason, or skips and counts such lines when asked, and keeps
//! the drop counts a log reports.

mod read;

use crate::lines::column_of;
pub use crate::lines::shown;
pub use read::{LogError, OnError, ParseError, Reader, Writer, MAX_KEPT, MAX_LINE_BYTES};

use std::fmt::Write as _;

/// `CAN_EFF_FLAG`: extended frame format.
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// `CAN_ERR_FLAG`: error frame.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// `CAN_EFF_MASK`: 29-bit identifier.
pub const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;
/// `CAN_SFF_MASK`: 11-bit identifier.
pub const CAN_SFF_MASK: u32 = 0x7FF;
/// `CANXL_XLF`: set in every CAN XL frame's flags (`linux/can.h`).
pub const CANXL_XLF: u8 = 0x80;
/// `CANXL_SEC`: the Simple Extended Content bit.
pub const CANXL_SEC: u8 = 0x01;
/// `CANXL_RRS`: the Remote Request Substitution bit.
pub const CANXL_RRS: u8 = 0x02;
/// `CANXL_MAX_DLEN`: a CAN XL frame carries 1 to 2048 data bytes.
pub const CANXL_MAX_DLEN: usize = 2048;
/// `CANXL_PRIO_MASK`: the 11-bit priority (arbitration) field.
pub const CANXL_PRIO_MASK: u16 = 0x7FF;

/// A timestamp as written: seconds and a 6- or 9-digit fraction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Timestamp {
    /// Whole seconds.
    pub secs: u64,
    /// Nanoseconds within the second.
    pub nanos: u32,
    /// Digits of the fraction in the log: 6 (µs) or 9 (ns).
    pub digits: u8,
    /// The seconds' width where the log pads them with zeros (`-t z` writes
    /// `(000.176276)`, `-H` `(0000000000.000000)`); 1 where it does not, so
    /// that a parsed and a constructed timestamp of the same text are equal.
    pub secs_width: u8,
}

impl Timestamp {
    /// A microsecond timestamp written as the bridge writes it (6 digits,
    /// seconds unpadded).
    #[must_use]
    pub fn from_micros(us: u64) -> Self {
        Self { secs: us / 1_000_000, nanos: (us % 1_000_000) as u32 * 1000, digits: 6, secs_width: 1 }
    }

    /// A nanosecond time to be written with a `digits`-digit fraction (6
    /// rounds down to the microsecond when written), seconds unpadded.
    #[must_use]
    pub fn from_nanos(ns: u64, digits: u8) -> Self {
        Self { secs: ns / 1_000_000_000, nanos: (ns % 1_000_000_000) as u32, digits, secs_width: 1 }
    }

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

/// A CAN XL frame (`struct canxl_frame`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct XlFrame {
    /// The 11-bit priority, 0–0x7FF.
    pub prio: u16,
    /// The virtual CAN network id.
    pub vcid: u8,
    /// The flags byte as logged ([`CANXL_XLF`], [`CANXL_SEC`], [`CANXL_RRS`]).
    pub flags: u8,
    /// The SDU type.
    pub sdt: u8,
    /// The acceptance field.
    pub af: u32,
    /// 1 to [`CANXL_MAX_DLEN`] bytes.
    pub data: Vec<u8>,
}

impl XlFrame {
    /// The Simple Extended Content bit.
    #[must_use]
    pub fn sec(&self) -> bool {
        self.flags & CANXL_SEC != 0
    }

    /// The Remote Request Substitution bit.
    #[must_use]
    pub fn rrs(&self) -> bool {
        self.flags & CANXL_RRS != 0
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
    /// CAN XL frame: consumers of classic and FD frames skip it and count it.
    Xl(XlFrame),
}

/// Traffic direction of `candump -x`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Received.
    Rx,
    /// Transmitted.
    Tx,
}

/// One frame line.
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

/// candump's notice that the socket's receive queue overflowed
/// (`SO_RXQ_OVFL`): frames the bus carried that the log does not hold.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DropCount {
    /// Frames lost since the previous notice.
    pub dropped: u64,
    /// The interface (candump's name for it).
    pub interface: String,
    /// The socket's drops since it opened.
    pub total: u64,
}

/// One line of a log.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Entry {
    /// A frame.
    Frame(Record),
    /// A drop notice.
    Drops(DropCount),
}

/// CAN FD flags nibble of a log line: bit rate switch.
pub const FD_FLAG_BRS: u8 = 0x1;
/// Error state indicator.
pub const FD_FLAG_ESI: u8 = 0x2;
/// FD frame (the kernel sets it on every CAN FD frame it reports).
pub const FD_FLAG_FDF: u8 = 0x4;

/// Valid CAN FD payload lengths.
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// A problem at a byte offset of the line (0-based); [`parse_entry`] turns
/// it into a character column.
struct At {
    byte: usize,
    reason: String,
}

fn at(byte: usize, reason: impl Into<String>) -> At {
    At { byte, reason: reason.into() }
}

fn hex_nibble(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// The character starting at byte `i` of `s` (which is on a boundary).
fn char_at(s: &str, i: usize) -> String {
    s.get(i..).and_then(|t| t.chars().next()).map_or_else(String::new, |c| shown(&c.to_string()))
}

/// Hex byte pairs of `s` (starting at byte `base` of the line, with optional
/// `.` separators between bytes), up to `max`.
fn hex_bytes(s: &str, base: usize, max: usize) -> Result<Vec<u8>, At> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'.' {
            i += 1;
            continue;
        }
        let not_hex = |i: usize| at(base + i, format!("'{}' is not a hex digit", char_at(s, i)));
        let hi = hex_nibble(b[i]).ok_or_else(|| not_hex(i))?;
        let lo = match b.get(i + 1) {
            None | Some(b'.') => return Err(at(base + i, "data has an odd number of hex digits")),
            Some(&c) => hex_nibble(c).ok_or_else(|| not_hex(i + 1))?,
        };
        if out.len() == max {
            return Err(at(base + i, format!("more than {max} data bytes")));
        }
        out.push(hi << 4 | lo);
        i += 2;
    }
    Ok(out)
}

/// Exactly `n` hex digits of `s` at byte `base`, as a number.
fn hex_field(s: &str, base: usize, n: usize, what: &str) -> Result<u32, At> {
    if let Some(i) = s.bytes().position(|c| hex_nibble(c).is_none()) {
        return Err(at(base + i, format!("'{}' is not a hex digit ({what})", char_at(s, i))));
    }
    if s.len() != n {
        return Err(at(base, format!("{what} has {} hex digits, not {n}", s.len())));
    }
    u32::from_str_radix(s, 16).map_err(|_| at(base, format!("{what} is not hex")))
}

fn parse_timestamp(s: &str, base: usize) -> Result<Timestamp, At> {
    let inner = s
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| at(base, "timestamp must be (seconds.fraction)"))?;
    let (secs_text, frac) = inner.split_once('.').ok_or_else(|| at(base + 1, "timestamp has no '.'"))?;
    if let Some(i) = secs_text.bytes().position(|c| !c.is_ascii_digit()) {
        return Err(at(base + 1 + i, format!("'{}' in the seconds is not a digit", char_at(secs_text, i))));
    }
    let secs: u64 = secs_text
        .parse()
        .map_err(|_| at(base + 1, format!("seconds '{}' are not a 64-bit count", shown(secs_text))))?;
    let frac_at = base + 2 + secs_text.len();
    if let Some(i) = frac.bytes().position(|c| !c.is_ascii_digit()) {
        return Err(at(frac_at + i, format!("'{}' in the fraction is not a digit", char_at(frac, i))));
    }
    let digits = frac.len();
    if digits != 6 && digits != 9 {
        return Err(at(frac_at, format!("fraction '{frac}' must be 6 or 9 digits")));
    }
    let v: u32 = frac.parse().map_err(|_| at(frac_at, "bad fraction"))?;
    let nanos = if digits == 6 { v * 1000 } else { v };
    let padded = secs_text.len() > 1 && secs_text.starts_with('0');
    let secs_width = if padded { u8::try_from(secs_text.len()).unwrap_or(u8::MAX) } else { 1 };
    Ok(Timestamp { secs, nanos, digits: digits as u8, secs_width })
}

/// Fields a frame line has at most; more are only counted.
const MAX_FIELDS: usize = 4;

/// Whitespace-separated fields with their byte offsets (the first
/// [`MAX_FIELDS`], without allocating), and how many there are.
fn fields(line: &str) -> ([(usize, &str); MAX_FIELDS], usize) {
    let mut out = [(0, ""); MAX_FIELDS];
    let mut n = 0;
    let b = line.as_bytes();
    let mut i = 0;
    while i < b.len() {
        while i < b.len() && b[i].is_ascii_whitespace() {
            i += 1;
        }
        let s = i;
        while i < b.len() && !b[i].is_ascii_whitespace() {
            i += 1;
        }
        if i > s {
            if n < MAX_FIELDS {
                // ASCII whitespace never splits a UTF-8 sequence.
                out[n] = (s, &line[s..i]);
            }
            n += 1;
        }
    }
    (out, n)
}

/// Parses one line of a `candump -L` log: a frame or a drop notice.
///
/// # Errors
/// [`ParseError`] with the character column and the reason.
pub fn parse_entry(line: &str) -> Result<Entry, ParseError> {
    let line = line.trim_end_matches(['\r', '\n']);
    parse_at(line).map_err(|e| ParseError { column: column_of(line, e.byte), reason: e.reason })
}

/// Parses one frame line.
///
/// # Errors
/// [`ParseError`]; a drop notice is one too (it is not a frame).
pub fn parse_line(line: &str) -> Result<Record, ParseError> {
    match parse_entry(line)? {
        Entry::Frame(r) => Ok(r),
        Entry::Drops(_) => Err(ParseError { column: 1, reason: "a DROPCOUNT notice, not a frame".into() }),
    }
}

fn parse_at(line: &str) -> Result<Entry, At> {
    if let Some(rest) = line.strip_prefix(DROPCOUNT) {
        return parse_drops(rest, DROPCOUNT.len()).map(Entry::Drops);
    }
    let (f, n) = fields(line);
    let (ts, ifc, frame, dir) = match (n, &f) {
        (3, [t, i, fr, _]) => (t, i, fr, None),
        (4, [t, i, fr, d]) => (t, i, fr, Some(d)),
        (0, _) => return Err(at(0, "empty line")),
        _ => {
            let found = format!("found {n} fields in '{}'", shown(line));
            return Err(at(0, format!("expected '(time) interface frame [R|T]', {found}")));
        }
    };
    let timestamp = parse_timestamp(ts.1, ts.0)?;
    let direction = match dir {
        None => None,
        Some((_, "R")) => Some(Direction::Rx),
        Some((_, "T")) => Some(Direction::Tx),
        Some((c, other)) => return Err(at(*c, format!("direction '{}' is not R or T", shown(other)))),
    };
    let frame = frame_at(frame.1, frame.0)?;
    Ok(Entry::Frame(Record { timestamp, interface: ifc.1.to_string(), frame, direction }))
}

const DROPCOUNT: &str = "DROPCOUNT: dropped ";

/// `N CAN frame[s] on 'IF' socket (total drops M)` (after `DROPCOUNT: dropped `).
fn parse_drops(s: &str, base: usize) -> Result<DropCount, At> {
    let number = |s: &str, base: usize, what: &str| -> Result<(u64, usize), At> {
        let n = s.bytes().take_while(u8::is_ascii_digit).count();
        let v = s[..n].parse().map_err(|_| at(base, format!("{what} is not a count")))?;
        Ok((v, n))
    };
    let (dropped, n) = number(s, base, "the dropped frames")?;
    let rest = &s[n..];
    let word = if dropped == 1 { " CAN frame on '" } else { " CAN frames on '" };
    let after = rest.strip_prefix(word).ok_or_else(|| at(base + n, format!("expected \"{word}\"")))?;
    let name_at = base + n + word.len();
    let q = after.find("' socket (total drops ").ok_or_else(|| at(name_at, "expected \"' socket (total drops \""))?;
    let interface = after[..q].to_string();
    let tail_at = name_at + q + "' socket (total drops ".len();
    let tail = &after[q + "' socket (total drops ".len()..];
    let (total, m) = number(tail, tail_at, "the total")?;
    match &tail[m..] {
        ")" => {}
        t if t.starts_with(')') => return Err(at(tail_at + m + 1, format!("'{}' after the notice", shown(&t[1..])))),
        _ => return Err(at(tail_at + m, "expected ')' after the total")),
    }
    Ok(DropCount { dropped, interface, total })
}

/// Parses the `ID#...` part (columns relative to its start, 1-based).
///
/// # Errors
/// [`ParseError`].
pub fn parse_frame(s: &str) -> Result<LogFrame, ParseError> {
    frame_at(s, 0).map_err(|e| ParseError { column: column_of(s, e.byte), reason: e.reason })
}

fn frame_at(s: &str, base: usize) -> Result<LogFrame, At> {
    let hash = s.find('#').ok_or_else(|| at(base, "no '#' between identifier and data"))?;
    let id_text = &s[..hash];
    if let Some(i) = id_text.bytes().position(|c| hex_nibble(c).is_none()) {
        return Err(at(base + i, format!("'{}' in the identifier is not a hex digit", char_at(id_text, i))));
    }
    let raw = u32::from_str_radix(id_text, 16).unwrap_or(u32::MAX);
    let rest = &s[hash + 1..];
    let col = base + hash + 1;
    let id = match id_text.len() {
        3 if raw <= CAN_SFF_MASK => CanId::Standard(raw as u16),
        3 => return Err(at(base, format!("standard identifier 0x{raw:X} exceeds 0x7FF"))),
        5 => return xl_at(raw, rest, base, col).map(LogFrame::Xl),
        8 if raw & CAN_ERR_FLAG != 0 => {
            if rest.starts_with('#') {
                return Err(at(col, "an error frame cannot be CAN FD"));
            }
            let data = hex_bytes(rest, col, 8)?;
            return Ok(LogFrame::Error { class: raw & !CAN_ERR_FLAG & CAN_EFF_MASK, data });
        }
        8 if raw & !CAN_EFF_MASK == 0 => CanId::Extended(raw),
        8 => return Err(at(base, format!("extended identifier 0x{raw:X} has bits above 29"))),
        n => {
            return Err(at(
                base,
                format!("identifier has {n} hex digits: 3 (standard), 8 (extended) or 5 (CAN XL VCID and priority)"),
            ))
        }
    };
    if let Some(fd) = rest.strip_prefix('#') {
        let flags = fd
            .bytes()
            .next()
            .and_then(hex_nibble)
            .ok_or_else(|| at(col + 1, "CAN FD frame needs a flags nibble after '##'"))?;
        let data = hex_bytes(&fd[1..], col + 2, 64)?;
        if !FD_LENGTHS.contains(&data.len()) {
            return Err(at(col + 2, format!("{} bytes is not a CAN FD length", data.len())));
        }
        return Ok(LogFrame::Fd { id, flags, data });
    }
    let (body, dlc) = match rest.split_once('_') {
        Some((b, d)) => {
            let v = (d.len() == 1)
                .then(|| hex_nibble(d.as_bytes()[0]))
                .flatten()
                .ok_or_else(|| at(col + b.len() + 1, format!("raw DLC '{}' must be one hex digit", shown(d))))?;
            if !(9..=15).contains(&v) {
                return Err(at(col + b.len() + 1, format!("raw DLC {v} must be 9..F (only for 8-byte frames)")));
            }
            (b, Some(v))
        }
        None => (rest, None),
    };
    // can-utils' parse_canframe takes `r` as well as `R`.
    if let Some(r) = body.strip_prefix(['R', 'r']) {
        let len = match r.as_bytes() {
            [] => 0,
            [c] if c.is_ascii_digit() && *c <= b'8' => c - b'0',
            _ => return Err(at(col + 1, format!("remote length '{}' must be one digit 0..8", shown(r)))),
        };
        if dlc.is_some() && len != 8 {
            return Err(at(col, "a raw DLC needs remote length 8"));
        }
        return Ok(LogFrame::Remote { id, len, len8_dlc: dlc });
    }
    let data = hex_bytes(body, col, 8)?;
    if dlc.is_some() && data.len() != 8 {
        return Err(at(col, "a raw DLC needs 8 data bytes"));
    }
    Ok(LogFrame::Data { id, data, len8_dlc: dlc })
}

/// `FF:SS:AAAAAAAA#data` after a 5-digit `VVPPP#` (can-utils' lib.h).
fn xl_at(raw: u32, rest: &str, base: usize, col: usize) -> Result<XlFrame, At> {
    let prio = (raw & 0xFFF) as u16;
    if prio > CANXL_PRIO_MASK {
        return Err(at(base + 2, format!("CAN XL priority 0x{prio:X} exceeds 0x7FF")));
    }
    let parts: Vec<&str> = rest.splitn(3, ':').collect();
    let [flags_text, sdt_text, tail] = parts.as_slice() else {
        return Err(at(col, "CAN XL frame needs FLAGS:SDT:AF#data after the identifier"));
    };
    let flags = hex_field(flags_text, col, 2, "CAN XL flags")? as u8;
    let sdt_at = col + 3;
    let sdt = hex_field(sdt_text, sdt_at, 2, "CAN XL SDT")? as u8;
    let af_at = sdt_at + sdt_text.len() + 1;
    let (af_text, data_text) =
        tail.split_once('#').ok_or_else(|| at(af_at, "CAN XL frame needs '#' between the AF and the data"))?;
    let af = hex_field(af_text, af_at, 8, "CAN XL AF")?;
    let data_at = af_at + af_text.len() + 1;
    let data = hex_bytes(data_text, data_at, CANXL_MAX_DLEN)?;
    if data.is_empty() {
        return Err(at(data_at, "a CAN XL frame carries 1 to 2048 data bytes"));
    }
    Ok(XlFrame { prio, vcid: (raw >> 12) as u8, flags, sdt, af, data })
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
        LogFrame::Xl(x) => {
            let _ = write!(s, "{:02X}{:03X}#{:02X}:{:02X}:{:08X}#", x.vcid, x.prio, x.flags, x.sdt, x.af);
            push_hex(&mut s, &x.data);
        }
    }
    s
}

/// The canonical log line of a frame (without a newline).
#[must_use]
pub fn format_record(r: &Record) -> String {
    let t = &r.timestamp;
    let frac = if t.digits == 9 { format!("{:09}", t.nanos) } else { format!("{:06}", t.nanos / 1000) };
    let w = usize::from(t.secs_width);
    let mut s = format!("({:0w$}.{frac}) {} {}", t.secs, r.interface, format_frame(&r.frame));
    match r.direction {
        Some(Direction::Rx) => s.push_str(" R"),
        Some(Direction::Tx) => s.push_str(" T"),
        None => {}
    }
    s
}

/// candump's text of a drop notice.
#[must_use]
pub fn format_drops(d: &DropCount) -> String {
    let s = if d.dropped == 1 { "" } else { "s" };
    format!("{DROPCOUNT}{} CAN frame{s} on '{}' socket (total drops {})", d.dropped, d.interface, d.total)
}

/// The canonical text of a log line (without a newline).
#[must_use]
pub fn format_entry(e: &Entry) -> String {
    match e {
        Entry::Frame(r) => format_record(r),
        Entry::Drops(d) => format_drops(d),
    }
}

#[cfg(test)]
mod tests;
