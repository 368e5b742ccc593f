//! slcan: CAN frames as text lines on a serial link (the Lawicel CANUSB
//! protocol, with the CAN FD commands of the CANable 2 firmware), the form
//! a USB–CAN adapter speaks and the ECU image's UART carries under QEMU,
//! whose board has no CAN controller.
//!
//! | line | meaning |
//! |---|---|
//! | `tIIILDD…` / `TIIIIIIIILDD…` | classic data frame, 11- / 29-bit id, DLC L (0–8), data in hex |
//! | `rIIIL` / `RIIIIIIIIL` | remote frame |
//! | `dIIILDD…` / `DIIIIIIIILDD…` | CAN FD frame without bit-rate switch, DLC L in hex (9–F: 12–64 bytes) |
//! | `bIIILDD…` / `BIIIIIIIILDD…` | CAN FD frame with bit-rate switch |
//! | `O`, `C` | open, close the channel |
//! | `Sn`, `Yn` | nominal bit rate (S0 10 k … S8 1 M), FD data bit rate |
//! | `Zn` | time stamps off (0) or on (1): 4 hex digits of ms after each frame |
//! | `V`, `N`, `F` | version, serial number, status flags |
//!
//! Every line ends in CR; the adapter answers a command with CR (done) or
//! BEL (refused). Lines are parsed without their CR ([`LineReader`] splits
//! a byte stream).

use crate::isotp::FD_LENGTHS;

/// Longest line: `D`, 8 id digits, the DLC, 64 data bytes, a time stamp.
pub const MAX_LINE: usize = 1 + 8 + 1 + 2 * 64 + 4;
/// A command's acknowledgement.
pub const ACK: u8 = b'\r';
/// A refused command.
pub const NACK: u8 = 0x07;

/// Why a line is not slcan.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SlcanError {
    /// An empty line.
    #[error("slcan: empty line")]
    Empty,
    /// The first character names no command.
    #[error("slcan: unknown command {0:?}")]
    UnknownCommand(char),
    /// A character that is not a hex digit.
    #[error("slcan: column {column}: {found:?} is not a hex digit")]
    NotHex {
        /// 0-based column of the line.
        column: usize,
        /// What was there.
        found: char,
    },
    /// A DLC the frame kind does not have.
    #[error("slcan: DLC {0:X} is not a length of this frame kind")]
    Dlc(u8),
    /// An identifier over 11 (0x7FF) or 29 bits.
    #[error("slcan: id {0:#X} does not fit its width")]
    IdRange(u32),
    /// The line's length is not what its command and DLC say.
    #[error("slcan: {found} characters where the command needs {expected}")]
    Length {
        /// Characters the line should have (without a time stamp).
        expected: usize,
        /// Characters it has.
        found: usize,
    },
    /// A command's argument out of its range (`S9`, `Z2`).
    #[error("slcan: {command}{value:X}: argument out of range")]
    Argument {
        /// The command.
        command: char,
        /// Its argument.
        value: u8,
    },
    /// A line longer than [`MAX_LINE`], or an output buffer too small.
    #[error("slcan: line over {MAX_LINE} characters")]
    TooLong,
}

/// A CAN or CAN FD frame.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    /// Identifier.
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Remote frame (classic only, no data).
    pub remote: bool,
    /// CAN FD.
    pub fd: bool,
    /// CAN FD bit-rate switch.
    pub brs: bool,
    data: [u8; 64],
    len: u8,
}

impl core::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "CanFrame({:#X}{}, {:02X?})", self.id, if self.fd { " FD" } else { "" }, self.data())
    }
}

impl CanFrame {
    /// A data frame: classic for up to 8 bytes, CAN FD with bit-rate switch
    /// for more. `None` for an id over its width or a length CAN FD lacks.
    #[must_use]
    pub fn new(id: u32, extended: bool, data: &[u8]) -> Option<Self> {
        let fd = data.len() > 8;
        if (fd && !FD_LENGTHS.contains(&data.len())) || id > max_id(extended) {
            return None;
        }
        let mut bytes = [0_u8; 64];
        bytes.iter_mut().zip(data).for_each(|(d, s)| *d = *s);
        Some(Self { id, extended, remote: false, fd, brs: fd, data: bytes, len: u8::try_from(data.len()).ok()? })
    }

    /// Its data bytes.
    #[must_use]
    pub fn data(&self) -> &[u8] {
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }
}

/// One parsed line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Line {
    /// A frame (and its time stamp, ms, where the line has one).
    Frame(CanFrame, Option<u16>),
    /// `O`.
    Open,
    /// `C`.
    Close,
    /// `Sn`: the nominal bit rate's index.
    Bitrate(u8),
    /// `Yn`: the FD data bit rate's index.
    DataBitrate(u8),
    /// `Zn`.
    Timestamps(bool),
    /// `V`, `N` or `F`: a query answered with its own line.
    Query(u8),
}

const fn max_id(extended: bool) -> u32 {
    if extended {
        0x1FFF_FFFF
    } else {
        0x7FF
    }
}

fn hex_value(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c.wrapping_sub(b'0')),
        b'a'..=b'f' => Some(c.wrapping_sub(b'a').wrapping_add(10)),
        b'A'..=b'F' => Some(c.wrapping_sub(b'A').wrapping_add(10)),
        _ => None,
    }
}

/// The value of `line[from..from + n]` as hex digits.
fn hex(line: &[u8], from: usize, n: usize) -> Result<u32, SlcanError> {
    let mut v = 0_u32;
    for column in from..from.saturating_add(n) {
        let c = *line.get(column).ok_or(SlcanError::Length { expected: from.saturating_add(n), found: line.len() })?;
        let d = hex_value(c).ok_or(SlcanError::NotHex { column, found: char::from(c) })?;
        v = v.wrapping_shl(4) | u32::from(d);
    }
    Ok(v)
}

/// Bytes of a DLC: classic 0–8, CAN FD 0–8 then 12 … 64.
fn dlc_len(dlc: u8, fd: bool) -> Option<usize> {
    match dlc {
        0..=8 => Some(usize::from(dlc)),
        9..=15 if fd => FD_LENGTHS.get(usize::from(dlc.wrapping_sub(9))).copied(),
        _ => None,
    }
}

/// The DLC of a length (classic and CAN FD).
fn len_dlc(len: usize) -> Option<u8> {
    if len <= 8 {
        return u8::try_from(len).ok();
    }
    let i = FD_LENGTHS.iter().position(|&l| l == len)?;
    u8::try_from(i).ok().map(|i| i.wrapping_add(9))
}

/// Parses one line (without its CR).
///
/// # Errors
/// [`SlcanError`], naming the column or the field.
pub fn parse(line: &[u8]) -> Result<Line, SlcanError> {
    let (&cmd, rest) = line.split_first().ok_or(SlcanError::Empty)?;
    let (extended, remote, fd, brs) = match cmd {
        b't' => (false, false, false, false),
        b'T' => (true, false, false, false),
        b'r' => (false, true, false, false),
        b'R' => (true, true, false, false),
        b'd' => (false, false, true, false),
        b'D' => (true, false, true, false),
        b'b' => (false, false, true, true),
        b'B' => (true, false, true, true),
        b'O' | b'C' | b'V' | b'N' | b'F' => {
            if !rest.is_empty() {
                return Err(SlcanError::Length { expected: 1, found: line.len() });
            }
            return Ok(match cmd {
                b'O' => Line::Open,
                b'C' => Line::Close,
                q => Line::Query(q),
            });
        }
        b'S' | b'Y' | b'Z' => {
            if line.len() != 2 {
                return Err(SlcanError::Length { expected: 2, found: line.len() });
            }
            let n = u8::try_from(hex(line, 1, 1)?).unwrap_or(u8::MAX);
            return match cmd {
                b'S' if n <= 8 => Ok(Line::Bitrate(n)),
                b'Y' => Ok(Line::DataBitrate(n)),
                b'Z' if n <= 1 => Ok(Line::Timestamps(n == 1)),
                _ => Err(SlcanError::Argument { command: char::from(cmd), value: n }),
            };
        }
        c => return Err(SlcanError::UnknownCommand(char::from(c))),
    };
    let id_digits = if extended { 8 } else { 3 };
    let id = hex(line, 1, id_digits)?;
    if id > max_id(extended) {
        return Err(SlcanError::IdRange(id));
    }
    let dlc_at = id_digits.saturating_add(1);
    let dlc = u8::try_from(hex(line, dlc_at, 1)?).unwrap_or(u8::MAX);
    let len = dlc_len(dlc, fd).ok_or(SlcanError::Dlc(dlc))?;
    let data_at = dlc_at.saturating_add(1);
    let end = if remote { data_at } else { data_at.saturating_add(len.saturating_mul(2)) };
    let stamp = match line.len().checked_sub(end) {
        Some(0) => None,
        Some(4) => Some(u16::try_from(hex(line, end, 4)?).unwrap_or(u16::MAX)),
        _ => return Err(SlcanError::Length { expected: end, found: line.len() }),
    };
    let mut frame = CanFrame { id, extended, remote, fd, brs, data: [0; 64], len: 0 };
    frame.len = u8::try_from(len).unwrap_or(64);
    if !remote {
        for (i, b) in frame.data.iter_mut().take(len).enumerate() {
            *b = u8::try_from(hex(line, data_at.saturating_add(i.saturating_mul(2)), 2)?).unwrap_or(0);
        }
    }
    Ok(Line::Frame(frame, stamp))
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// Writes `frame` as a line with its CR into `out`; returns its length.
///
/// # Errors
/// [`SlcanError::TooLong`] if `out` cannot hold it; [`SlcanError::Dlc`]
/// for a length no DLC has.
pub fn emit(frame: &CanFrame, out: &mut [u8]) -> Result<usize, SlcanError> {
    let cmd = match (frame.fd, frame.brs, frame.remote, frame.extended) {
        (true, true, _, false) => b'b',
        (true, true, _, true) => b'B',
        (true, false, _, false) => b'd',
        (true, false, _, true) => b'D',
        (false, _, true, false) => b'r',
        (false, _, true, true) => b'R',
        (false, _, false, false) => b't',
        (false, _, false, true) => b'T',
    };
    let dlc = len_dlc(frame.data().len()).ok_or(SlcanError::Dlc(frame.len))?;
    let mut w = Writer { out, n: 0 };
    w.put(cmd)?;
    let id_digits: u32 = if frame.extended { 8 } else { 3 };
    for k in (0..id_digits).rev() {
        w.digit(frame.id.wrapping_shr(k.wrapping_mul(4)))?;
    }
    w.digit(u32::from(dlc))?;
    if !frame.remote {
        for &b in frame.data() {
            w.digit(u32::from(b >> 4))?;
            w.digit(u32::from(b))?;
        }
    }
    w.put(b'\r')?;
    Ok(w.n)
}

struct Writer<'a> {
    out: &'a mut [u8],
    n: usize,
}

impl Writer<'_> {
    fn put(&mut self, c: u8) -> Result<(), SlcanError> {
        *self.out.get_mut(self.n).ok_or(SlcanError::TooLong)? = c;
        self.n = self.n.saturating_add(1);
        Ok(())
    }
    fn digit(&mut self, v: u32) -> Result<(), SlcanError> {
        let c = *HEX.get(usize::try_from(v & 0xF).unwrap_or(0)).unwrap_or(&b'0');
        self.put(c)
    }
}

/// Splits a byte stream into lines at CR (a LF after it is skipped).
#[derive(Clone, Debug)]
pub struct LineReader {
    buf: [u8; MAX_LINE],
    len: usize,
    overlong: bool,
    ready: bool,
}

impl Default for LineReader {
    fn default() -> Self {
        Self::new()
    }
}

/// What one byte completed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pushed {
    /// Nothing yet.
    Pending,
    /// A whole line: [`LineReader::line`].
    Line,
    /// A line over [`MAX_LINE`] ended; it is dropped.
    TooLong,
}

impl LineReader {
    /// An empty reader.
    #[must_use]
    pub const fn new() -> Self {
        Self { buf: [0; MAX_LINE], len: 0, overlong: false, ready: false }
    }

    /// Takes one byte.
    pub fn push(&mut self, byte: u8) -> Pushed {
        if core::mem::take(&mut self.ready) {
            self.len = 0;
        }
        match byte {
            b'\r' => {
                if core::mem::take(&mut self.overlong) {
                    self.len = 0;
                    return Pushed::TooLong;
                }
                self.ready = true;
                Pushed::Line
            }
            b'\n' if self.len == 0 => Pushed::Pending,
            _ => {
                if self.overlong {
                    return Pushed::Pending;
                }
                if let Some(slot) = self.buf.get_mut(self.len) {
                    *slot = byte;
                    self.len = self.len.saturating_add(1);
                } else {
                    self.overlong = true;
                }
                Pushed::Pending
            }
        }
    }

    /// The line [`Pushed::Line`] announced (until the next
    /// [`LineReader::push`], which starts a new one).
    #[must_use]
    pub fn line(&self) -> &[u8] {
        if self.ready {
            self.buf.get(..self.len).unwrap_or(&[])
        } else {
            &[]
        }
    }
}

#[cfg(test)]
mod tests;
