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
//! | 15 | | reserved | | must be 0 | |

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
    /// Reserved byte.
    pub const RESERVED: usize = 15;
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
        let r15 = byte(buf, field::RESERVED);
        if r15 != 0 {
            return Err(reserved("PolicyStatusReserved", r15));
        }
        Ok(Self {
            loaded: flags & FLAG_LOADED != 0,
            weights_id: p.weights_id(),
            format_version: p.format_version(),
            weights_crc: p.weights_crc(),
            inference_time_us: p.inference_time_us(),
            faults,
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
        set_byte(buf, field::RESERVED, 0);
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
        fn round_trip_over_whole_range(loaded: bool, id: u32, ver: u16, crc: u32, t: u16, faults in 0_u8..16) {
            let r = PolicyStatusRepr {
                loaded, weights_id: id, format_version: ver, weights_crc: crc,
                inference_time_us: t, faults: PolicyFaults::from_bits(faults).unwrap(),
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
}
