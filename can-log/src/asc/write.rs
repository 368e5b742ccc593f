//! Writing ASC as python-can's `ASCWriter` does, which CANoe reads.

use super::{format_date, FD_FLAG_BRS, FD_FLAG_EDL, FD_FLAG_ESI};
use crate::candump::{CanId, Direction, LogFrame, Record, Timestamp};
use crate::lines::channel_of;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::Write;

/// A record ASC cannot hold, or the file cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum AscWriteError {
    /// I/O.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The interface has no channel number.
    #[error("interface {0:?} has no ASC channel: name it canN or vcanN (channel N+1), or map it")]
    NoChannel(String),
    /// Before the measurement's start.
    #[error("a frame at {at_ns} ns is before the measurement's start at {start_ns} ns")]
    Earlier {
        /// The frame's time.
        at_ns: u128,
        /// The start.
        start_ns: u128,
    },
    /// A CAN XL frame (not written: the python-can ASC dialect has none).
    #[error("a CAN XL frame on {0} has no ASC form here")]
    Xl(String),
}

/// Writes records as ASC lines, times relative to a start.
#[derive(Debug)]
pub struct AscWriter<W: Write> {
    out: W,
    start_ns: u128,
    channels: HashMap<String, u32>,
}

/// `{: 9.6f}` of Python: a space for the sign, 9 characters at least.
fn time_text(ns: u128, nine: bool) -> String {
    let (s, f) = (ns / 1_000_000_000, ns % 1_000_000_000);
    let t = if nine { format!(" {s}.{f:09}") } else { format!(" {s}.{:06}", f / 1000) };
    format!("{t:>9}")
}

impl<W: Write> AscWriter<W> {
    /// A writer whose measurement starts at `start` (rounded down to the
    /// millisecond, the resolution of an ASC date); writes the header.
    ///
    /// # Errors
    /// I/O errors.
    pub fn new(mut out: W, start: Timestamp) -> std::io::Result<Self> {
        let start_ns = start.as_nanos() / 1_000_000 * 1_000_000;
        let date = format_date(start_ns);
        write!(
            out,
            "date {date}\nbase hex  timestamps absolute\ninternal events logged\nBegin Triggerblock {date}\n{} Start of measurement\n",
            time_text(0, false)
        )?;
        Ok(Self { out, start_ns, channels: HashMap::new() })
    }

    /// Names the channel of interfaces not called `canN` or `vcanN`.
    #[must_use]
    pub fn with_channels(mut self, channels: HashMap<String, u32>) -> Self {
        self.channels = channels;
        self
    }

    /// Writes one record.
    ///
    /// # Errors
    /// [`AscWriteError`].
    pub fn write(&mut self, r: &Record) -> Result<(), AscWriteError> {
        let channel = self
            .channels
            .get(&r.interface)
            .copied()
            .or_else(|| channel_of(&r.interface))
            .ok_or_else(|| AscWriteError::NoChannel(r.interface.clone()))?;
        let at_ns = r.timestamp.as_nanos();
        let rel = at_ns.checked_sub(self.start_ns).ok_or(AscWriteError::Earlier { at_ns, start_ns: self.start_ns })?;
        let dir = if r.direction == Some(Direction::Tx) { "Tx" } else { "Rx" };
        let id = |id: &CanId| match id {
            CanId::Standard(v) => format!("{v:X}"),
            CanId::Extended(v) => format!("{v:X}x"),
        };
        let hex = |data: &[u8]| data.iter().map(|b| format!("{b:02X}")).collect::<Vec<_>>().join(" ");
        let mut line = time_text(rel, r.timestamp.digits == 9);
        line.push(' ');
        match &r.frame {
            LogFrame::Data { id: i, data, len8_dlc } => {
                let dlc = len8_dlc.map_or(data.len(), usize::from);
                let _ = write!(line, "{channel}  {:<15} {dir:<4} d {dlc:x} {}", id(i), hex(data));
            }
            LogFrame::Remote { id: i, len, len8_dlc } => {
                let _ = write!(line, "{channel}  {:<15} {dir:<4} r {:x}", id(i), len8_dlc.unwrap_or(*len));
            }
            // A classic error line has no direction: a sent one goes on a
            // CANFD line, which has.
            LogFrame::Error { .. } if dir == "Tx" => {
                let _ = write!(line, "CANFD {channel:>3} Tx   ErrorFrame");
            }
            LogFrame::Error { .. } => {
                let _ = write!(line, "{channel}  ErrorFrame");
            }
            LogFrame::Fd { id: i, flags, data } => {
                let (brs, esi) = (flags & crate::candump::FD_FLAG_BRS != 0, flags & crate::candump::FD_FLAG_ESI != 0);
                let fd_flags = FD_FLAG_EDL | if brs { FD_FLAG_BRS } else { 0 } | if esi { FD_FLAG_ESI } else { 0 };
                let dlc = crate::candump::FD_LENGTHS.iter().position(|&n| n == data.len()).unwrap_or(15);
                let _ = write!(
                    line,
                    "CANFD {channel:>3} {dir:<4} {:>8}  {:>32} {} {} {dlc:x} {:>2} {} {:>8} {:>4} {fd_flags:>8X} {:>8} {:>8} {:>8} {:>8} {:>8}",
                    id(i),
                    "",
                    u8::from(brs),
                    u8::from(esi),
                    data.len(),
                    hex(data),
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0
                );
            }
            LogFrame::Xl(_) => return Err(AscWriteError::Xl(r.interface.clone())),
        }
        writeln!(self.out, "{}", line.trim_end())?;
        Ok(())
    }

    /// Ends the trigger block; the inner writer.
    ///
    /// # Errors
    /// I/O errors.
    pub fn finish(mut self) -> std::io::Result<W> {
        writeln!(self.out, "End TriggerBlock")?;
        self.out.flush()?;
        Ok(self.out)
    }
}
