//! The wire layer: hugdrl's CAN frames as views over byte buffers.
//!
//! In the manner of smoltcp's `wire` module, each message has
//!
//! * a **packet view** (`Steering<T>`, `Guidance<T>`, …) over any
//!   `T: AsRef<[u8]>` with a checked constructor (`new_checked` checks the
//!   length) and raw field accessors, and setters when `T: AsMut<[u8]>`;
//! * a **representation** (`SteeringRepr`, …) in physical units with
//!   `parse` (checks every field's range, names the field on error) and
//!   `emit` (the exact inverse: `emit(parse(bytes)) == bytes` for every
//!   payload that parses).
//!
//! E2E protection (CRC byte 0, alive counter in the low nibble of byte 1) is
//! applied by [`crate::e2e::Protector`] and checked by
//! [`crate::e2e::Receiver`]; `parse`/`emit` leave those bits alone.
//!
//! All multi-byte signals are **Intel byte order** (little endian). The byte
//! tables, rates and receiver behaviour are in `docs/frames.md`; a DBC with
//! the same layouts is `docs/hugdrl.dbc`.
//!
//! Classic frames go through [`embedded_can::Frame`], so the same codec runs
//! over `socketcan::CanFrame` on Linux and over a HAL's frame type on an
//! MCU. CAN FD frames go through this module's [`FdFrame`] trait.

pub mod guidance;
pub mod observation;
pub mod policy_status;
pub mod steering;

pub use embedded_can::{ExtendedId, Frame, Id, StandardId};
pub use guidance::{AuthorityCode, Guidance, GuidanceRepr};
pub use observation::{Observation, ObservationRepr, MAX_FEATURES};
pub use policy_status::{PolicyFaults, PolicyStatus, PolicyStatusRepr, UpdateResult, UpdateStatus};
pub use steering::{Steering, SteeringRepr};

use crate::e2e::{DataIdList, Protector, ReceiverConfig};

/// The four hugdrl messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Message {
    /// Human handwheel angle sensor → ECU.
    Steering,
    /// ECU → vehicle/simulator: applied command and authority.
    Guidance,
    /// Simulator/perception → ECU: compact policy observation (CAN FD).
    Observation,
    /// ECU → diagnostics: loaded policy and inference time (CAN FD).
    PolicyStatus,
}

impl Message {
    /// The name used in `docs/frames.md` and the DBC.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Steering => "STEERING",
            Self::Guidance => "GUIDANCE",
            Self::Observation => "OBSERVATION",
            Self::PolicyStatus => "POLICY_STATUS",
        }
    }

    /// The message's static description.
    #[must_use]
    pub const fn spec(self) -> &'static MessageSpec {
        match self {
            Self::Steering => &STEERING,
            Self::Guidance => &GUIDANCE,
            Self::Observation => &OBSERVATION,
            Self::PolicyStatus => &POLICY_STATUS,
        }
    }
}

impl core::fmt::Display for Message {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Static description of one message: identifier, length, rate, E2E.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MessageSpec {
    /// Which message.
    pub message: Message,
    /// 11-bit standard identifier.
    pub id: u16,
    /// Payload length in bytes (fixed; Profile 2 protects fixed lengths).
    pub len: usize,
    /// Sent as a CAN FD frame (with bit-rate switch).
    pub fd: bool,
    /// Nominal transmission period in microseconds (for the control-rate
    /// messages: at 50 Hz; at 20 Hz training it is 50 000 µs).
    pub period_us: u32,
    /// E2E Profile 2 DataID list.
    pub data_ids: DataIdList,
    /// Receiver time-out in check cycles (one cycle per nominal period).
    pub timeout_cycles: u16,
    /// Largest accepted counter step (1 = no frame may be lost).
    pub max_delta_counter: u8,
}

impl MessageSpec {
    /// The identifier as an `embedded-can` id.
    #[must_use]
    pub fn can_id(&self) -> Id {
        match StandardId::new(self.id) {
            Some(id) => Id::Standard(id),
            None => Id::Standard(StandardId::ZERO),
        }
    }

    /// The E2E receiver configuration for this message.
    #[must_use]
    pub const fn receiver_config(&self) -> ReceiverConfig {
        ReceiverConfig {
            ids: self.data_ids,
            length: self.len,
            max_delta_counter: self.max_delta_counter,
            timeout_cycles: self.timeout_cycles,
        }
    }
}

/// STEERING: 0x0C1, classic, 8 bytes, 100 Hz, DataIDs 0x10‥0x1F, time-out
/// 10 cycles (100 ms), up to 2 lost frames accepted.
pub const STEERING: MessageSpec = MessageSpec {
    message: Message::Steering,
    id: 0x0C1,
    len: 8,
    fd: false,
    period_us: 10_000,
    data_ids: DataIdList::sequential(0x10),
    timeout_cycles: 10,
    max_delta_counter: 3,
};

/// GUIDANCE: 0x1A0, classic, 8 bytes, at the control rate (50 Hz test,
/// 20 Hz training), DataIDs 0x20‥0x2F, time-out 5 cycles.
pub const GUIDANCE: MessageSpec = MessageSpec {
    message: Message::Guidance,
    id: 0x1A0,
    len: 8,
    fd: false,
    period_us: 20_000,
    data_ids: DataIdList::sequential(0x20),
    timeout_cycles: 5,
    max_delta_counter: 2,
};

/// OBSERVATION: 0x3A0, CAN FD, 64 bytes, at the control rate, DataIDs
/// 0x30‥0x3F, time-out 5 cycles.
pub const OBSERVATION: MessageSpec = MessageSpec {
    message: Message::Observation,
    id: 0x3A0,
    len: 64,
    fd: true,
    period_us: 20_000,
    data_ids: DataIdList::sequential(0x30),
    timeout_cycles: 5,
    max_delta_counter: 2,
};

/// POLICY_STATUS: 0x3F0, CAN FD, 16 bytes, 10 Hz, DataIDs 0x40‥0x4F,
/// time-out 5 cycles.
pub const POLICY_STATUS: MessageSpec = MessageSpec {
    message: Message::PolicyStatus,
    id: 0x3F0,
    len: 16,
    fd: true,
    period_us: 100_000,
    data_ids: DataIdList::sequential(0x40),
    timeout_cycles: 5,
    max_delta_counter: 3,
};

/// All messages, in identifier order.
pub const MESSAGES: [&MessageSpec; 4] = [&STEERING, &GUIDANCE, &OBSERVATION, &POLICY_STATUS];

/// A payload could not be decoded. Every variant names the message, and the
/// field where one is at fault (the field names are the DBC's signal names).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The frame's identifier is not the message's.
    #[error("{message}: CAN id 0x{found:X} is not 0x{expected:X}")]
    WrongId {
        /// Message expected.
        message: Message,
        /// Its identifier.
        expected: u32,
        /// Identifier received (extended ids with bit 31 set).
        found: u32,
    },
    /// Remote frame, or classic where FD is expected (or the reverse).
    #[error("{message}: wrong frame format ({reason})")]
    WrongFormat {
        /// Message expected.
        message: Message,
        /// What was wrong.
        reason: &'static str,
    },
    /// The payload does not have the message's length.
    #[error("{message}: payload is {found} bytes, expected {expected}")]
    WrongLength {
        /// Message expected.
        message: Message,
        /// Its length in bytes.
        expected: usize,
        /// Length received.
        found: usize,
    },
    /// A field's raw value is outside its documented range.
    #[error("{message}.{field}: raw value {raw} outside {min}..={max}")]
    OutOfRange {
        /// Message.
        message: Message,
        /// Field (DBC signal name).
        field: &'static str,
        /// Raw value received.
        raw: i64,
        /// Smallest valid raw value.
        min: i64,
        /// Largest valid raw value.
        max: i64,
    },
    /// Reserved bits are not zero (a different format revision).
    #[error("{message}.{field}: reserved bits set (0x{raw:X})")]
    Reserved {
        /// Message.
        message: Message,
        /// Field holding the reserved bits.
        field: &'static str,
        /// The offending bits.
        raw: u32,
    },
}

/// A representation could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// A value is NaN or infinite.
    #[error("{message}.{field}: value is not finite")]
    NotFinite {
        /// Message.
        message: Message,
        /// Field (DBC signal name).
        field: &'static str,
    },
    /// A value is outside the field's range.
    #[error("{message}.{field}: {value} outside {min}..={max} {unit}")]
    OutOfRange {
        /// Message.
        message: Message,
        /// Field (DBC signal name).
        field: &'static str,
        /// Value given.
        value: f32,
        /// Smallest encodable value.
        min: f32,
        /// Largest encodable value.
        max: f32,
        /// Physical unit.
        unit: &'static str,
    },
    /// The buffer is shorter than the message.
    #[error("{message}: buffer is {found} bytes, need {expected}")]
    BufferTooShort {
        /// Message.
        message: Message,
        /// Length needed.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// The frame type refused the identifier or data.
    #[error("{message}: the frame type refused the payload")]
    FrameConstruction {
        /// Message.
        message: Message,
    },
}

/// A scaled fixed-point signal: `physical = raw × scale`, raw in
/// `min_raw..=max_raw`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Signal {
    pub message: Message,
    pub name: &'static str,
    pub scale: f32,
    pub min_raw: i64,
    pub max_raw: i64,
    pub unit: &'static str,
}

impl Signal {
    pub(crate) fn check_raw(&self, raw: i64) -> Result<i64, DecodeError> {
        if raw < self.min_raw || raw > self.max_raw {
            Err(DecodeError::OutOfRange {
                message: self.message,
                field: self.name,
                raw,
                min: self.min_raw,
                max: self.max_raw,
            })
        } else {
            Ok(raw)
        }
    }

    /// Raw values are at most 16 bits, so exact in f32 (the ECU's FPU is
    /// single precision).
    #[allow(clippy::cast_precision_loss)]
    pub(crate) fn physical(&self, raw: i64) -> f32 {
        raw as f32 * self.scale
    }

    /// The value as the frame carries it: rounded to the signal's step,
    /// range-checked, back in physical units (what `emit` then `parse` give).
    pub(crate) fn quantize(&self, value: f32) -> Result<f32, EncodeError> {
        Ok(self.physical(self.raw_from(value)?))
    }

    /// Rounds to the nearest raw step (ties away from zero) and checks range.
    #[allow(clippy::cast_precision_loss, clippy::cast_possible_truncation)]
    pub(crate) fn raw_from(&self, value: f32) -> Result<i64, EncodeError> {
        if !value.is_finite() {
            return Err(EncodeError::NotFinite { message: self.message, field: self.name });
        }
        let raw = libm::roundf(value / self.scale);
        if raw < self.min_raw as f32 || raw > self.max_raw as f32 {
            return Err(EncodeError::OutOfRange {
                message: self.message,
                field: self.name,
                value,
                min: self.physical(self.min_raw),
                max: self.physical(self.max_raw),
                unit: self.unit,
            });
        }
        // In range of i64 by the check above.
        Ok(raw as i64)
    }
}

pub(crate) fn byte(buf: &[u8], i: usize) -> u8 {
    buf.get(i).copied().unwrap_or(0)
}

pub(crate) fn set_byte(buf: &mut [u8], i: usize, v: u8) {
    if let Some(b) = buf.get_mut(i) {
        *b = v;
    }
}

pub(crate) fn le_u16(buf: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([byte(buf, i), byte(buf, i.saturating_add(1))])
}

pub(crate) fn le_i16(buf: &[u8], i: usize) -> i16 {
    i16::from_le_bytes([byte(buf, i), byte(buf, i.saturating_add(1))])
}

pub(crate) fn le_u32(buf: &[u8], i: usize) -> u32 {
    let mut b = [0_u8; 4];
    for (k, slot) in b.iter_mut().enumerate() {
        *slot = byte(buf, i.saturating_add(k));
    }
    u32::from_le_bytes(b)
}

pub(crate) fn set_le_bytes(buf: &mut [u8], i: usize, bytes: &[u8]) {
    for (k, &v) in bytes.iter().enumerate() {
        set_byte(buf, i.saturating_add(k), v);
    }
}

pub(crate) fn check_len(message: Message, len: usize, found: usize) -> Result<(), DecodeError> {
    if found == len {
        Ok(())
    } else {
        Err(DecodeError::WrongLength { message, expected: len, found })
    }
}

pub(crate) fn check_buffer(message: Message, len: usize, found: usize) -> Result<(), EncodeError> {
    if found >= len {
        Ok(())
    } else {
        Err(EncodeError::BufferTooShort { message, expected: len, found })
    }
}

/// The raw 32-bit value of an identifier (extended ids with bit 31 set, as
/// Linux `can_id` has `CAN_EFF_FLAG`).
#[must_use]
pub fn raw_id(id: Id) -> u32 {
    match id {
        Id::Standard(s) => u32::from(s.as_raw()),
        Id::Extended(e) => e.as_raw() | 0x8000_0000,
    }
}

/// Checks that a classic frame carries `spec`'s message and returns its payload.
///
/// # Errors
/// [`DecodeError::WrongId`], [`DecodeError::WrongFormat`] for remote frames
/// or an FD message, [`DecodeError::WrongLength`].
pub fn classic_payload<'f, F: Frame>(spec: &MessageSpec, frame: &'f F) -> Result<&'f [u8], DecodeError> {
    check_id(spec, frame.id())?;
    if frame.is_remote_frame() {
        return Err(DecodeError::WrongFormat { message: spec.message, reason: "remote frame" });
    }
    if spec.fd {
        return Err(DecodeError::WrongFormat { message: spec.message, reason: "classic frame for a CAN FD message" });
    }
    check_len(spec.message, spec.len, frame.data().len())?;
    Ok(frame.data())
}

/// Checks that an FD frame carries `spec`'s message and returns its payload.
///
/// # Errors
/// As [`classic_payload`].
pub fn fd_payload<'f, F: FdFrame>(spec: &MessageSpec, frame: &'f F) -> Result<&'f [u8], DecodeError> {
    check_id(spec, frame.id())?;
    if !spec.fd {
        return Err(DecodeError::WrongFormat { message: spec.message, reason: "CAN FD frame for a classic message" });
    }
    check_len(spec.message, spec.len, frame.data().len())?;
    Ok(frame.data())
}

/// E2E-protects a classic payload and builds the frame.
pub(crate) fn encode_classic<F: Frame>(
    spec: &MessageSpec,
    buf: &mut [u8],
    protector: &mut Protector,
) -> Result<F, EncodeError> {
    let refused = EncodeError::FrameConstruction { message: spec.message };
    protector.protect(buf).map_err(|_| refused)?;
    F::new(spec.can_id(), buf).ok_or(refused)
}

/// E2E-protects a CAN FD payload and builds the frame.
pub(crate) fn encode_fd<F: FdFrame>(
    spec: &MessageSpec,
    buf: &mut [u8],
    protector: &mut Protector,
) -> Result<F, EncodeError> {
    let refused = EncodeError::FrameConstruction { message: spec.message };
    protector.protect(buf).map_err(|_| refused)?;
    F::new(spec.can_id(), buf).ok_or(refused)
}

fn check_id(spec: &MessageSpec, id: Id) -> Result<(), DecodeError> {
    if id == spec.can_id() {
        Ok(())
    } else {
        Err(DecodeError::WrongId { message: spec.message, expected: u32::from(spec.id), found: raw_id(id) })
    }
}

/// A CAN FD frame. `embedded-can` has no FD trait; this one is just enough
/// for hugdrl's codecs to run over any FD frame type (Linux `CanFdFrame`, an
/// MCU driver's buffer).
pub trait FdFrame: Sized {
    /// Builds a frame; `None` if `data` is not a valid CAN FD length
    /// (0‥8, 12, 16, 20, 24, 32, 48, 64 bytes).
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self>;
    /// The identifier.
    fn id(&self) -> Id;
    /// The payload.
    fn data(&self) -> &[u8];
    /// Bit-rate switch flag.
    fn is_brs(&self) -> bool;
    /// Error-state indicator flag.
    fn is_esi(&self) -> bool;
}

/// Valid CAN FD payload lengths, indexed by DLC 0‥15.
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// The DLC (0‥15) of a CAN FD payload length, or `None` if not a valid length.
#[must_use]
pub fn fd_dlc(len: usize) -> Option<u8> {
    FD_LENGTHS.iter().position(|&l| l == len).and_then(|p| u8::try_from(p).ok())
}

/// A classic CAN frame held in 8 bytes of storage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ClassicFrame {
    id: Id,
    remote: bool,
    dlc: u8,
    data: [u8; 8],
}

impl ClassicFrame {
    /// The payload bytes.
    #[must_use]
    pub fn payload(&self) -> &[u8] {
        self.data.get(..usize::from(self.dlc)).unwrap_or(&[])
    }
}

impl Frame for ClassicFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut buf = [0_u8; 8];
        buf.get_mut(..data.len())?.copy_from_slice(data);
        Some(Self { id: id.into(), remote: false, dlc: u8::try_from(data.len()).ok()?, data: buf })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        if dlc > 8 {
            return None;
        }
        Some(Self { id: id.into(), remote: true, dlc: u8::try_from(dlc).ok()?, data: [0; 8] })
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        self.remote
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        usize::from(self.dlc)
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            self.payload()
        }
    }
}

/// A CAN FD frame held in 64 bytes of storage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FdFrameBuf {
    id: Id,
    len: u8,
    brs: bool,
    esi: bool,
    data: [u8; 64],
}

impl FdFrameBuf {
    /// Sets the bit-rate switch flag.
    #[must_use]
    pub const fn with_brs(mut self, brs: bool) -> Self {
        self.brs = brs;
        self
    }
}

impl FdFrame for FdFrameBuf {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        fd_dlc(data.len())?;
        let mut buf = [0_u8; 64];
        buf.get_mut(..data.len())?.copy_from_slice(data);
        Some(Self { id: id.into(), len: u8::try_from(data.len()).ok()?, brs: true, esi: false, data: buf })
    }

    fn id(&self) -> Id {
        self.id
    }

    fn data(&self) -> &[u8] {
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }

    fn is_brs(&self) -> bool {
        self.brs
    }

    fn is_esi(&self) -> bool {
        self.esi
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_unique_and_priority_ordered() {
        for w in MESSAGES.windows(2) {
            assert!(w[0].id < w[1].id);
        }
        let mut all = std::vec::Vec::new();
        for m in MESSAGES {
            all.extend_from_slice(&m.data_ids.0);
        }
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), 64, "DataIDs distinct across messages");
        assert!(fd_dlc(OBSERVATION.len).is_some() && fd_dlc(POLICY_STATUS.len).is_some());
    }

    #[test]
    fn classic_frame_trait() {
        let f = <ClassicFrame as Frame>::new(StandardId::new(0x0C1).unwrap(), &[1, 2, 3]).unwrap();
        assert_eq!((f.dlc(), f.data()), (3, &[1_u8, 2, 3][..]));
        assert!(<ClassicFrame as Frame>::new(StandardId::ZERO, &[0; 9]).is_none());
        let r = ClassicFrame::new_remote(StandardId::new(0x0C1).unwrap(), 8).unwrap();
        assert!(r.is_remote_frame());
        assert!(matches!(classic_payload(&STEERING, &r), Err(DecodeError::WrongFormat { .. })));
        let e = <ClassicFrame as Frame>::new(ExtendedId::new(0x0C1).unwrap(), &[0; 8]).unwrap();
        assert!(matches!(classic_payload(&STEERING, &e), Err(DecodeError::WrongId { found: 0x8000_00C1, .. })));
        assert!(<FdFrameBuf as FdFrame>::new(StandardId::ZERO, &[0; 13]).is_none());
        assert!(<FdFrameBuf as FdFrame>::new(StandardId::ZERO, &[0; 12]).is_some());
    }
}
