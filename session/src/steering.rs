//! Where a log's handwheel angle comes from: this project's STEERING frames
//! (E2E-checked by their receiver), or any signal of the car's own DBC, such
//! as a VW-style `LWI_01.LWI_Lenkradwinkel` with its sign bit
//! `LWI_VZ_Lenkradwinkel` and alive counter `LWI_BZ`.
//!
//! Logs are read in any format `can_log::open` takes (candump, Vector ASC,
//! Vector BLF), skipping and counting what cannot be read, then sorted by time.

use crate::error::{Result, SessionError};
use crate::record_us;
use can_log::candump::{CanId, LogFrame, OnError, Record};
use can_log::dbc::{split_spec, DbcFile, SignalDecoder};
use can_log::open::{AnyReader, Format};
use std::path::Path;

/// A silence on a DBC signal's message longer than this restarts its counter
/// sequence (as an E2E receiver's time-out does) instead of counting the
/// frames in between as lost: 50 periods of a 100 Hz steering-angle sensor.
pub const SIGNAL_COUNTER_TIMEOUT_US: u64 = 500_000;

/// The handwheel angle of a log.
#[derive(Clone, Debug, Default)]
pub enum SteeringSource {
    /// This project's STEERING frames (the manifest's id), E2E-checked.
    #[default]
    Frames,
    /// A signal of a DBC.
    Signal(Box<SignalSteering>),
}

/// The handwheel angle as a DBC signal: `angle × scale`, negated while the
/// sign signal (if any) is non-zero, then carried as a STEERING frame would
/// carry it (0.1°, saturated at ±780°) like every handwheel reading in this
/// project; frames whose alive counter (if any) repeats are not used,
/// counter steps past one count the frames lost.
#[derive(Clone, Debug)]
pub struct SignalSteering {
    /// The angle, in degrees after the DBC's factor and offset.
    pub angle: SignalDecoder,
    /// A separate sign signal: non-zero means a negative angle. The latest
    /// value is held when it travels in another message.
    pub sign: Option<SignalDecoder>,
    /// An alive counter in the angle's message.
    pub counter: Option<SignalDecoder>,
    /// Handwheel degrees per signal unit (−1 where the car counts the other
    /// way round: this project's positive angle steers left).
    pub scale: f64,
}

/// What a DBC signal's frames gave.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SignalCounts {
    /// Frames that gave a sample.
    pub used: u64,
    /// Frames of the angle's message without a usable value: too short, the
    /// multiplexor on another page, no sign seen yet, not finite.
    pub refused: u64,
    /// Frames repeating the last counter value (not used).
    pub repeated: u64,
    /// Counter steps past one.
    pub jumps: u64,
    /// Frames lost by the counter steps.
    pub lost: u64,
}

impl SignalSteering {
    /// The angle signal `FILE.dbc:MESSAGE.SIGNAL`, with an optional sign and
    /// counter signal (`MESSAGE.SIGNAL`, in the same DBC; the counter in the
    /// angle's message).
    ///
    /// # Errors
    /// [`SessionError::Signal`] naming the argument and what is wrong.
    pub fn load(angle: &str, sign: Option<&str>, counter: Option<&str>, scale: f64) -> Result<Self> {
        let bad = |what: &'static str| move |source| SessionError::Signal { what, source };
        let (file, name) = split_spec(angle).map_err(bad("the steering signal"))?;
        let dbc = DbcFile::load(&file).map_err(bad("the steering signal"))?;
        let angle = dbc.signal(&name).map_err(bad("the steering signal"))?;
        let sign = sign.map(|s| dbc.signal(s)).transpose().map_err(bad("the steering sign"))?;
        let counter = counter.map(|s| dbc.signal(s)).transpose().map_err(bad("the steering counter"))?;
        if let Some(c) = counter.as_ref().filter(|c| c.id != angle.id) {
            return Err(SessionError::Content {
                path: file,
                message: format!(
                    "the counter {}.{} is not in the angle's message {}",
                    c.message, c.name, angle.message
                ),
            });
        }
        if !(scale.is_finite() && scale != 0.0) {
            return Err(SessionError::Content { path: file, message: format!("steering scale {scale}: not usable") });
        }
        Ok(Self { angle, sign, counter, scale })
    }

    /// Whether `id` carries one of the signals.
    #[must_use]
    pub fn uses(&self, id: CanId) -> bool {
        id == self.angle.id || self.sign.as_ref().is_some_and(|s| s.id == id)
    }

    /// `(log time µs, angle °)` of the records (in time order) that carry
    /// the angle.
    #[must_use]
    pub fn samples(&self, records: &[Record]) -> (Vec<(u64, f32)>, SignalCounts) {
        let mut out = Vec::new();
        let mut n = SignalCounts::default();
        let mut negative = None;
        let mut last_counter: Option<(u64, u64)> = None;
        for r in records {
            let (LogFrame::Data { id, data, .. } | LogFrame::Fd { id, data, .. }) = &r.frame else { continue };
            let t = record_us(r);
            // The sign first: in the angle's own message it belongs to it.
            if let Some(s) = self.sign.as_ref().filter(|s| s.id == *id) {
                if let Some(v) = s.decode(data) {
                    negative = Some(v != 0.0);
                }
            }
            if *id != self.angle.id {
                continue;
            }
            if let Some(c) = &self.counter {
                let Some(v) = c.raw(data) else {
                    n.refused += 1;
                    continue;
                };
                let recent = last_counter.filter(|&(_, at)| t.saturating_sub(at) <= SIGNAL_COUNTER_TIMEOUT_US);
                if let Some((last, _)) = recent {
                    let step = counter_step(last, v, c.bits());
                    if step == 0 {
                        n.repeated += 1;
                        continue;
                    }
                    if step > 1 {
                        n.jumps += 1;
                        n.lost += step - 1;
                    }
                }
                last_counter = Some((v, t));
            }
            let value = self.angle.decode(data).map(|a| a * self.scale);
            let value = match (self.sign.is_some(), negative) {
                (false, _) => value,
                (true, Some(neg)) => value.map(|a| if neg { -a.abs() } else { a.abs() }),
                (true, None) => None,
            };
            // As every handwheel reading here, through the STEERING codec
            // (0.1°, ±780°): the detector sees what the ECU would be sent.
            match value.and_then(|a| crate::wire_angle(a as f32)) {
                Some(a) => {
                    out.push((t, a));
                    n.used += 1;
                }
                None => n.refused += 1,
            }
        }
        (out, n)
    }
}

/// Counter steps from `last` to `now` modulo 2^bits.
fn counter_step(last: u64, now: u64, bits: u32) -> u64 {
    let mask = if bits >= 64 { u64::MAX } else { (1 << bits) - 1 };
    now.wrapping_sub(last) & mask
}

/// A log read whole, in time order, with what its reader skipped.
#[derive(Debug)]
pub struct ReadLog {
    /// The log's format.
    pub format: Format,
    /// Its frames, sorted by time.
    pub records: Vec<Record>,
    /// Records earlier than the one before (before sorting).
    pub out_of_order: usize,
    /// Lines (BLF: objects) read.
    pub lines: usize,
    /// The first skipped lines or objects: number and why.
    pub skipped: Vec<(usize, String)>,
    /// Lines or objects skipped in all.
    pub skipped_count: usize,
    /// The logger's drop notices (candump): line, frames lost, interface.
    pub drops: Vec<(usize, u64, String)>,
    /// Frames the logger says it lost.
    pub logger_lost: u64,
    /// Blank lines (candump).
    pub blank_lines: usize,
}

/// Reads `path` in its format, skipping what cannot be read.
///
/// # Errors
/// The file cannot be opened or read.
pub fn read_log(path: &Path) -> Result<ReadLog> {
    let io = |source| SessionError::Io { what: "reading", path: path.to_path_buf(), source };
    let (format, mut reader) = can_log::open::open(path, OnError::Skip).map_err(io)?;
    let mut records: Vec<Record> = Vec::new();
    let (mut last, mut out_of_order) = (0, 0);
    for item in reader.by_ref() {
        let (_, r) = item?;
        let t = record_us(&r);
        if t < last {
            out_of_order += 1;
        }
        last = last.max(t);
        records.push(r);
    }
    records.sort_by_key(record_us);
    let (skipped, drops, blank_lines) = match &reader {
        // candump's own words, without the line repeated.
        AnyReader::Candump(r) => (
            r.skipped().iter().map(|(l, e)| (*l, e.to_string())).collect(),
            r.drops().iter().map(|(l, d)| (*l, d.dropped, d.interface.clone())).collect(),
            r.blank_lines(),
        ),
        AnyReader::Asc(r) => (r.skipped().iter().map(|(l, e)| (*l, e.to_string())).collect(), Vec::new(), 0),
        AnyReader::Blf(_) => (reader.skipped(), Vec::new(), 0),
    };
    Ok(ReadLog {
        format,
        records,
        out_of_order,
        lines: reader.lines_read(),
        skipped,
        skipped_count: reader.skipped_count(),
        drops,
        logger_lost: reader.dropped_frames(),
        blank_lines,
    })
}

#[cfg(test)]
mod tests {
    use super::counter_step;

    #[test]
    fn counter_steps_wrap_at_the_signal_width() {
        assert_eq!(counter_step(14, 15, 4), 1);
        assert_eq!(counter_step(15, 0, 4), 1);
        assert_eq!(counter_step(15, 2, 4), 3);
        assert_eq!(counter_step(7, 7, 4), 0);
        assert_eq!(counter_step(u64::MAX, 0, 64), 1);
    }
}
