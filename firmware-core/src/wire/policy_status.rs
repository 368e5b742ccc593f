//! POLICY_STATUS (0x3F0): which policy the ECU runs and how fast, CAN FD,
//! 16 bytes, 10 Hz.
//!
//! | byte | bits | signal | raw type | scale | range |
//! |---|---|---|---|---|---|
//! | 0 | 0‥7 | `PolicyStatusCrc` | u8 | E2E P02 CRC-8H2F | |
//! | 1 | 0‥3 | `PolicyStatusCounter` | u4 | alive counter | 0‥15 |
//! | 1 | 4 | `PolicyLoaded` | bit | a validated weight blob is in use | |
//! | 1 | 5‥7 | reserved | | must be 0 | |
//! | 2‥5 | | `WeightsId` | u32 LE | blob id (provenance hash) | |
//! | 6‥7 | | `FormatVersion` | u16 LE | weight-blob format version | |
//! | 8‥11 | | `WeightsCrc` | u32 LE | the blob's CRC-32 | |
//! | 12‥13 | | `InferenceTime` | u16 LE | 1 µs/bit, saturating | 0‥65 535 µs |
//! | 14 | 0‥3 | `PolicyFaults` | bits | [`PolicyFaults`] | 4‥7 reserved |
//! | 15 | 0‥3 | `UpdateResult` | u4 | [`UpdateResult`], the last software-update event | 0‥6 |
//! | 15 | 4‥7 | `UpdateEvents` | u4 | update events since start-up, mod 16 | 0‥15 |

use super::{
    byte, check_buffer, check_len, encode_fd, fd_payload, le_u16, le_u32, set_byte, set_le_bytes, DecodeError,
    EncodeError, FdFrame, Message, POLICY_STATUS,
};
use crate::e2e::Protector;

/// Byte offsets.
pub mod field {
    /// Counter and flags.
    pub const COUNTER_FLAGS: usize = 1;
    /// Weights id.
    pub const WEIGHTS_ID: usize = 2;
    /// Format version.
    pub const FORMAT_VERSION: usize = 6;
    /// Weights CRC.
    pub const WEIGHTS_CRC: usize = 8;
    /// Inference time.
    pub const INFERENCE_TIME: usize = 12;
    /// Fault bits.
    pub const FAULTS: usize = 14;
    /// Update result and event count.
    pub const UPDATE: usize = 15;
}

const FLAG_LOADED: u8 = 0x10;
const FLAG_RESERVED: u8 = 0xE0;

crate::flags_u8! {
    /// Policy fault bits (POLICY_STATUS byte 14; bits 4–7 reserved).
    pub struct PolicyFaults {
        /// No weight blob loaded.
        NO_POLICY = 1 << 0;
        /// A blob was offered and failed validation (magic, version, CRC, shapes).
        BLOB_INVALID = 1 << 1;
        /// Inference took longer than the control period.
        OVERRUN = 1 << 2;
        /// The observation was rejected (E2E, layout, range).
        INPUT_INVALID = 1 << 3;
    }
}

/// The last software-update event, POLICY_STATUS byte 15 bits 0‥3: why the
/// active slot still drives after a refused or broken download, or that new
/// weights do (ISO 14229 downloads, [`crate::uds`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(u8)]
pub enum UpdateResult {
    /// No update event since start-up.
    #[default]
    None = 0,
    /// New weights drive (activated at a control-step boundary).
    Activated = 1,
    /// An image's signature did not verify under the ECU's key.
    SignatureRefused = 2,
    /// An image's blob failed its CRC or layout checks.
    BlobRefused = 3,
    /// A download ended before its transfer exit (ECUReset, a session
    /// change, S3).
    Dropped = 4,
    /// A SecurityAccess key was wrong, or a download was requested
    /// without SecurityAccess.
    AccessRefused = 5,
    /// A diagnostic request's ISO-TP message failed (a lost or repeated
    /// consecutive frame, N_Cr).
    TransportFailed = 6,
}

impl UpdateResult {
    /// The largest code.
    pub const MAX: u8 = 6;

    /// The result of a 4-bit code; `None` for 7‥15 (reserved).
    #[must_use]
    pub const fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0 => Self::None,
            1 => Self::Activated,
            2 => Self::SignatureRefused,
            3 => Self::BlobRefused,
            4 => Self::Dropped,
            5 => Self::AccessRefused,
            6 => Self::TransportFailed,
            _ => return None,
        })
    }
}

/// POLICY_STATUS byte 15: the last update event and how many there have
/// been (mod 16), so that a monitor sees each one, a repeated refusal too.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UpdateStatus {
    /// The last event.
    pub result: UpdateResult,
    /// Events since start-up, mod 16 (0‥15).
    pub events: u8,
}

impl UpdateStatus {
    /// No event yet.
    pub const NONE: Self = Self { result: UpdateResult::None, events: 0 };

    /// Records one event.
    pub fn record(&mut self, result: UpdateResult) {
        self.result = result;
        self.events = self.events.wrapping_add(1) & 0x0F;
    }

    /// The wire byte.
    #[must_use]
    pub const fn to_byte(self) -> u8 {
        (self.events & 0x0F) << 4 | self.result as u8
    }

    /// The status of a wire byte; the reserved result code otherwise.
    ///
    /// # Errors
    /// The result nibble when it is reserved (7‥15).
    pub const fn from_byte(b: u8) -> Result<Self, u8> {
        match UpdateResult::from_code(b & 0x0F) {
            Some(result) => Ok(Self { result, events: b >> 4 }),
            None => Err(b & 0x0F),
        }
    }
}

/// A view of a POLICY_STATUS payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PolicyStatus<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> PolicyStatus<T> {
    /// Wraps a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps a buffer of exactly 16 bytes.
    ///
    /// # Errors
    /// [`DecodeError::WrongLength`].
    pub fn new_checked(buffer: T) -> Result<Self, DecodeError> {
        check_len(Message::PolicyStatus, POLICY_STATUS.len, buffer.as_ref().len())?;
        Ok(Self { buffer })
    }

    /// Alive counter.
    pub fn counter(&self) -> u8 {
        byte(self.buffer.as_ref(), field::COUNTER_FLAGS) & 0x0F
    }

    /// Weights id.
    pub fn weights_id(&self) -> u32 {
        le_u32(self.buffer.as_ref(), field::WEIGHTS_ID)
    }

    /// Format version.
    pub fn format_version(&self) -> u16 {
        le_u16(self.buffer.as_ref(), field::FORMAT_VERSION)
    }

    /// Weights CRC-32.
    pub fn weights_crc(&self) -> u32 {
        le_u32(self.buffer.as_ref(), field::WEIGHTS_CRC)
    }

    /// Inference time, µs.
    pub fn inference_time_us(&self) -> u16 {
        le_u16(self.buffer.as_ref(), field::INFERENCE_TIME)
    }
}

/// A POLICY_STATUS message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PolicyStatusRepr {
    /// A validated blob is in use.
    pub loaded: bool,
    /// Blob id.
    pub weights_id: u32,
    /// Blob format version.
    pub format_version: u16,
    /// Blob CRC-32.
    pub weights_crc: u32,
    /// Last inference time, µs (saturating at 65 535).
    pub inference_time_us: u16,
    /// Faults.
    pub faults: PolicyFaults,
    /// The last software-update event.
    pub update: UpdateStatus,
}

impl PolicyStatusRepr {
    /// Parses a view (E2E bits are not checked here).
    ///
    /// # Errors
    /// [`DecodeError`] naming the field.
    pub fn parse<T: AsRef<[u8]>>(p: &PolicyStatus<T>) -> Result<Self, DecodeError> {
        let buf = p.buffer.as_ref();
        check_len(Message::PolicyStatus, POLICY_STATUS.len, buf.len())?;
        let reserved =
            |field, raw: u8| DecodeError::Reserved { message: Message::PolicyStatus, field, raw: u32::from(raw) };
        let flags = byte(buf, field::COUNTER_FLAGS);
        if flags & FLAG_RESERVED != 0 {
            return Err(reserved("PolicyStatusFlags", flags & FLAG_RESERVED));
        }
        let raw_faults = byte(buf, field::FAULTS);
        let faults =
            PolicyFaults::from_bits(raw_faults).ok_or(reserved("PolicyFaults", raw_faults & !PolicyFaults::ALL.0))?;
        let update = UpdateStatus::from_byte(byte(buf, field::UPDATE)).map_err(|raw| DecodeError::OutOfRange {
            message: Message::PolicyStatus,
            field: "UpdateResult",
            raw: i64::from(raw),
            min: 0,
            max: i64::from(UpdateResult::MAX),
        })?;
        Ok(Self {
            loaded: flags & FLAG_LOADED != 0,
            weights_id: p.weights_id(),
            format_version: p.format_version(),
            weights_crc: p.weights_crc(),
            inference_time_us: p.inference_time_us(),
            faults,
            update,
        })
    }

    /// Writes every field except CRC and counter.
    ///
    /// # Errors
    /// [`EncodeError::BufferTooShort`].
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut PolicyStatus<T>) -> Result<(), EncodeError> {
        check_buffer(Message::PolicyStatus, POLICY_STATUS.len, p.buffer.as_ref().len())?;
        let buf = p.buffer.as_mut();
        let mut flags = byte(buf, field::COUNTER_FLAGS) & 0x0F;
        if self.loaded {
            flags |= FLAG_LOADED;
        }
        set_byte(buf, field::COUNTER_FLAGS, flags);
        set_le_bytes(buf, field::WEIGHTS_ID, &self.weights_id.to_le_bytes());
        set_le_bytes(buf, field::FORMAT_VERSION, &self.format_version.to_le_bytes());
        set_le_bytes(buf, field::WEIGHTS_CRC, &self.weights_crc.to_le_bytes());
        set_le_bytes(buf, field::INFERENCE_TIME, &self.inference_time_us.to_le_bytes());
        set_byte(buf, field::FAULTS, self.faults.bits());
        set_byte(buf, field::UPDATE, self.update.to_byte());
        Ok(())
    }

    /// Encodes and E2E-protects a CAN FD frame.
    ///
    /// # Errors
    /// [`EncodeError`].
    pub fn to_frame<F: FdFrame>(&self, protector: &mut Protector) -> Result<F, EncodeError> {
        let mut buf = [0_u8; 16];
        self.emit(&mut PolicyStatus::new_unchecked(&mut buf[..]))?;
        encode_fd(&POLICY_STATUS, &mut buf, protector)
    }

    /// Decodes a CAN FD frame (no E2E check).
    ///
    /// # Errors
    /// [`DecodeError`].
    pub fn from_frame<F: FdFrame>(frame: &F) -> Result<Self, DecodeError> {
        Self::parse(&PolicyStatus::new_checked(fd_payload(&POLICY_STATUS, frame)?)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::FdFrameBuf;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn round_trip_over_whole_range(
            loaded: bool, id: u32, ver: u16, crc: u32, t: u16, faults in 0_u8..16, result in 0_u8..7, events in 0_u8..16,
        ) {
            let r = PolicyStatusRepr {
                loaded, weights_id: id, format_version: ver, weights_crc: crc,
                inference_time_us: t, faults: PolicyFaults::from_bits(faults).unwrap(),
                update: UpdateStatus { result: UpdateResult::from_code(result).unwrap(), events },
            };
            let f: FdFrameBuf = r.to_frame(&mut Protector::new(POLICY_STATUS.data_ids)).unwrap();
            prop_assert_eq!(PolicyStatusRepr::from_frame(&f).unwrap(), r);
        }

        #[test]
        fn arbitrary_bytes(b in proptest::array::uniform16(any::<u8>())) {
            if let Ok(r) = PolicyStatusRepr::parse(&PolicyStatus::new_unchecked(&b[..])) {
                let mut out = b;
                r.emit(&mut PolicyStatus::new_unchecked(&mut out[..])).unwrap();
                prop_assert_eq!(out, b);
            }
        }
    }

    #[test]
    fn the_update_byte_carries_the_last_event_and_the_count() {
        let mut u = UpdateStatus::NONE;
        assert_eq!(u.to_byte(), 0x00);
        u.record(UpdateResult::SignatureRefused);
        u.record(UpdateResult::Dropped);
        u.record(UpdateResult::SignatureRefused);
        assert_eq!(u.to_byte(), 0x32);
        for _ in 0..14 {
            u.record(UpdateResult::Activated);
        }
        assert_eq!(u.to_byte(), 0x11, "the count wraps at 16");
        let mut b = [0_u8; 16];
        b[field::COUNTER_FLAGS] = FLAG_LOADED;
        b[field::UPDATE] = 0x26;
        let r = PolicyStatusRepr::parse(&PolicyStatus::new_unchecked(&b[..])).unwrap();
        assert_eq!(r.update, UpdateStatus { result: UpdateResult::TransportFailed, events: 2 });
        b[field::UPDATE] = 0x27;
        let e = PolicyStatusRepr::parse(&PolicyStatus::new_unchecked(&b[..])).unwrap_err();
        assert_eq!(std::format!("{e}"), "POLICY_STATUS.UpdateResult: raw value 7 outside 0..=6");
    }
}
