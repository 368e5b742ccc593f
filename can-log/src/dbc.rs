//! A signal of a car's own DBC, decoded from logged frames: the handwheel
//! angle of a VW-style `LWI_01.LWI_Lenkradwinkel` with its sign bit
//! `LWI_VZ_Lenkradwinkel`, a Motorola signed angle, a multiplexed one.
//!
//! The DBC is parsed by the `can-dbc` crate; decoding follows the DBC
//! semantics cantools implements (and `tests/tests/dbc_car.rs` checks
//! against it): Intel (`@1`) signals start at their least significant bit,
//! Motorola (`@0`) at their most significant in the sawtooth numbering; `-`
//! signals are two's complement; `SIG_VALTYPE_` 1 and 2 are IEEE floats;
//! physical = raw × factor + offset. A multiplexed signal (`m3`) is present
//! only when its message's multiplexor switch reads its value (extended
//! multiplexing, `SG_MUL_VAL_`, by its ranges).

use crate::candump::{CanId, LogFrame};
use can_dbc::{ByteOrder, Dbc, MessageId, MultiplexIndicator, SignalExtendedValueType, ValueType};
use std::path::{Path, PathBuf};

/// A DBC or a signal in it could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The DBC.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is no DBC (the parser's message names the line and column).
    #[error("{path}: {reason}")]
    Parse {
        /// The DBC.
        path: PathBuf,
        /// The parser's words.
        reason: String,
    },
    /// No such message or signal, or one that cannot be decoded.
    #[error("{path}: {reason}")]
    Signal {
        /// The DBC.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A `FILE.dbc:MESSAGE.SIGNAL` argument of the wrong shape.
    #[error("'{0}' is not FILE.dbc:MESSAGE.SIGNAL")]
    Spec(String),
}

/// A parsed DBC and where it came from.
#[derive(Debug, Clone)]
pub struct DbcFile {
    /// The file.
    pub path: PathBuf,
    /// Its contents.
    pub dbc: Dbc,
}

impl DbcFile {
    /// Reads and parses `path` (UTF-8, or Windows-1252 as Vector's tools
    /// write it).
    ///
    /// # Errors
    /// [`DbcError::Io`], [`DbcError::Parse`].
    pub fn load(path: &Path) -> Result<Self, DbcError> {
        let bytes = std::fs::read(path).map_err(|source| DbcError::Io { path: path.to_path_buf(), source })?;
        let text = match String::from_utf8(bytes) {
            Ok(t) => t,
            Err(e) => can_dbc::decode_cp1252(e.as_bytes()).map(|c| c.into_owned()).unwrap_or_default(),
        };
        Self::parse(path, &text)
    }

    /// Parses DBC text named `path` in errors.
    ///
    /// # Errors
    /// [`DbcError::Parse`].
    pub fn parse(path: &Path, text: &str) -> Result<Self, DbcError> {
        let dbc =
            Dbc::try_from(text).map_err(|e| DbcError::Parse { path: path.to_path_buf(), reason: e.to_string() })?;
        Ok(Self { path: path.to_path_buf(), dbc })
    }

    /// The decoder of `MESSAGE.SIGNAL`.
    ///
    /// # Errors
    /// [`DbcError::Signal`]: no such message or signal, a signal wider than
    /// 64 bits or past its message's end, a multiplexor that cannot be found.
    pub fn signal(&self, spec: &str) -> Result<SignalDecoder, DbcError> {
        let err = |reason: String| DbcError::Signal { path: self.path.clone(), reason };
        let (message, signal) = spec.split_once('.').ok_or_else(|| err(format!("'{spec}' is not MESSAGE.SIGNAL")))?;
        let m = self.dbc.messages.iter().find(|m| m.name == message).ok_or_else(|| {
            let names: Vec<&str> = self.dbc.messages.iter().map(|m| m.name.as_str()).take(12).collect();
            err(format!("no message {message} (messages: {})", names.join(", ")))
        })?;
        let s = m.signals.iter().find(|s| s.name == signal).ok_or_else(|| {
            let names: Vec<&str> = m.signals.iter().map(|s| s.name.as_str()).collect();
            err(format!("message {message} has no signal {signal} (signals: {})", names.join(", ")))
        })?;
        let bits = |s: &can_dbc::Signal| -> Result<Bits, DbcError> {
            let b = Bits {
                start: u32::try_from(s.start_bit).map_err(|_| err(format!("{}: start bit {}", s.name, s.start_bit)))?,
                size: u32::try_from(s.size).map_err(|_| err(format!("{}: size {}", s.name, s.size)))?,
                motorola: s.byte_order == ByteOrder::BigEndian,
            };
            if b.size == 0 || b.size > 64 {
                return Err(err(format!("{}.{}: {} bits (1 to 64 decoded)", message, s.name, b.size)));
            }
            match b.last_byte() {
                Some(last) if u64::from(last) < m.size.max(1) => Ok(b),
                _ => Err(err(format!("{}.{}: bits past the message's {} bytes", message, s.name, m.size))),
            }
        };
        let kind = match self.dbc.extended_value_type_for_signal(m.id, signal) {
            Some(SignalExtendedValueType::IEEEfloat32Bit) => Kind::F32,
            Some(SignalExtendedValueType::IEEEdouble64bit) => Kind::F64,
            _ if s.value_type == ValueType::Signed => Kind::Signed,
            _ => Kind::Unsigned,
        };
        let mux = match s.multiplexer_indicator {
            MultiplexIndicator::MultiplexedSignal(v) | MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => {
                let ext = self.dbc.extended_multiplex.iter().find(|x| x.message_id == m.id && x.signal_name == signal);
                let (switch_name, ranges) = match ext {
                    Some(x) => (
                        x.multiplexor_signal_name.as_str(),
                        x.mappings.iter().map(|r| (r.min_value, r.max_value)).collect(),
                    ),
                    None => {
                        let sw = m
                            .signals
                            .iter()
                            .find(|x| {
                                matches!(
                                    x.multiplexer_indicator,
                                    MultiplexIndicator::Multiplexor
                                        | MultiplexIndicator::MultiplexorAndMultiplexedSignal(_)
                                ) && x.name != signal
                            })
                            .ok_or_else(|| err(format!("{spec} is multiplexed but {message} has no multiplexor")))?;
                        (sw.name.as_str(), vec![(v, v)])
                    }
                };
                let sw = m
                    .signals
                    .iter()
                    .find(|x| x.name == switch_name)
                    .ok_or_else(|| err(format!("{spec}: no multiplexor {switch_name}")))?;
                Some(Mux { switch: bits(sw)?, name: switch_name.to_string(), ranges })
            }
            _ => None,
        };
        Ok(SignalDecoder {
            message: m.name.clone(),
            name: s.name.clone(),
            id: match m.id {
                MessageId::Standard(v) => CanId::Standard(v),
                MessageId::Extended(v) => CanId::Extended(v),
            },
            bits: bits(s)?,
            kind,
            factor: s.factor,
            offset: s.offset,
            unit: s.unit.clone(),
            mux,
        })
    }
}

/// Where a signal's bits are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Bits {
    start: u32,
    size: u32,
    motorola: bool,
}

impl Bits {
    /// The positions (byte × 8 + bit, bit 0 the byte's least significant),
    /// most significant first.
    fn positions(self) -> impl Iterator<Item = u32> {
        let mut pos = self.start;
        let mut k = 0;
        std::iter::from_fn(move || {
            if k == self.size {
                return None;
            }
            k += 1;
            if self.motorola {
                let here = pos;
                pos = if pos.is_multiple_of(8) { pos + 15 } else { pos.wrapping_sub(1) };
                Some(here)
            } else {
                Some(self.start + self.size - k)
            }
        })
    }

    /// The last byte the signal touches (`None` if a Motorola signal runs
    /// off the frame's start).
    fn last_byte(self) -> Option<u32> {
        if self.motorola {
            self.positions().map(|p| p / 8).max()
        } else {
            Some((self.start + self.size - 1) / 8)
        }
    }

    /// The raw bits, if `data` holds them.
    fn raw(self, data: &[u8]) -> Option<u64> {
        let mut v = 0_u64;
        for p in self.positions() {
            let byte = *data.get(p as usize / 8)?;
            v = (v << 1) | u64::from(byte >> (p % 8) & 1);
        }
        Some(v)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Unsigned,
    Signed,
    F32,
    F64,
}

#[derive(Clone, Debug, PartialEq)]
struct Mux {
    switch: Bits,
    name: String,
    ranges: Vec<(u64, u64)>,
}

/// One signal of one message, decoded from frames.
#[derive(Clone, Debug, PartialEq)]
pub struct SignalDecoder {
    /// The message's name.
    pub message: String,
    /// The signal's name.
    pub name: String,
    /// The message's identifier.
    pub id: CanId,
    bits: Bits,
    kind: Kind,
    /// Physical value per raw unit.
    pub factor: f64,
    /// Physical value at raw 0.
    pub offset: f64,
    /// The DBC's unit.
    pub unit: String,
    mux: Option<Mux>,
}

impl SignalDecoder {
    /// The raw value of the signal in a frame's payload; `None` if the
    /// payload is too short or the multiplexor selects another signal.
    #[must_use]
    pub fn raw(&self, data: &[u8]) -> Option<u64> {
        if let Some(m) = &self.mux {
            let v = m.switch.raw(data)?;
            if !m.ranges.iter().any(|&(lo, hi)| (lo..=hi).contains(&v)) {
                return None;
            }
        }
        self.bits.raw(data)
    }

    /// The physical value in a frame's payload.
    #[must_use]
    pub fn decode(&self, data: &[u8]) -> Option<f64> {
        let raw = self.raw(data)?;
        let n = self.bits.size;
        let v = match self.kind {
            Kind::Unsigned => raw as f64,
            Kind::Signed if n == 64 => raw as i64 as f64,
            Kind::Signed => ((raw << (64 - n)) as i64 >> (64 - n)) as f64,
            Kind::F32 => f64::from(f32::from_bits(raw as u32)),
            Kind::F64 => f64::from_bits(raw),
        };
        Some(v * self.factor + self.offset)
    }

    /// The physical value if `frame` is this signal's message.
    #[must_use]
    pub fn decode_frame(&self, frame: &LogFrame) -> Option<f64> {
        match frame {
            LogFrame::Data { id, data, .. } | LogFrame::Fd { id, data, .. } if *id == self.id => self.decode(data),
            _ => None,
        }
    }

    /// The multiplexor's name and values selecting this signal, if any.
    #[must_use]
    pub fn multiplexed_by(&self) -> Option<(&str, &[(u64, u64)])> {
        self.mux.as_ref().map(|m| (m.name.as_str(), m.ranges.as_slice()))
    }

    /// The signal's width in bits.
    #[must_use]
    pub fn bits(&self) -> u32 {
        self.bits.size
    }
}

/// Splits `FILE.dbc:MESSAGE.SIGNAL` at its last `:` (a Windows path keeps
/// its drive's).
///
/// # Errors
/// [`DbcError::Spec`].
pub fn split_spec(arg: &str) -> Result<(PathBuf, String), DbcError> {
    let (file, signal) = arg.rsplit_once(':').ok_or_else(|| DbcError::Spec(arg.into()))?;
    if file.is_empty() || !signal.contains('.') || signal.starts_with('.') || signal.ends_with('.') {
        return Err(DbcError::Spec(arg.into()));
    }
    Ok((PathBuf::from(file), signal.to_string()))
}

#[cfg(test)]
mod tests;
