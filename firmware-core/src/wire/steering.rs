//! STEERING (0x0C1): the human's handwheel-angle sensor, classic CAN,
//! 8 bytes, 100 Hz typical.
//!
//! | byte | bits | signal | raw type | scale | range |
//! |---|---|---|---|---|---|
//! | 0 | 0‥7 | `SteeringCrc` | u8 | E2E P02 CRC-8H2F | |
//! | 1 | 0‥3 | `SteeringCounter` | u4 | alive counter | 0‥15 |
//! | 1 | 4 | `SteeringAngleValid` | bit | 1 = angle valid | |
//! | 1 | 5 | `SteeringRateValid` | bit | 1 = rate valid | |
//! | 1 | 6‥7 | reserved | | must be 0 | |
//! | 2‥3 | | `SteeringAngle` | i16 LE | 0.1 °/bit, + = left (ISO 8855) | ±780.0° |
//! | 4‥5 | | `SteeringRate` | i16 LE | 0.1 °/s per bit | ±3000.0 °/s |
//! | 6‥7 | | reserved | | must be 0 | |

use super::{
    byte, check_buffer, check_len, classic_payload, encode_classic, le_i16, set_byte, set_le_bytes, DecodeError,
    EncodeError, Frame, Message, Signal, STEERING,
};
use crate::e2e::Protector;

/// Byte offsets.
pub mod field {
    /// E2E CRC.
    pub const CRC: usize = 0;
    /// Alive counter (bits 0‥3) and flags (bits 4‥7).
    pub const COUNTER_FLAGS: usize = 1;
    /// Angle, i16 LE.
    pub const ANGLE: usize = 2;
    /// Rate, i16 LE.
    pub const RATE: usize = 4;
    /// Reserved bytes 6‥7.
    pub const RESERVED: usize = 6;
}

const FLAG_ANGLE_VALID: u8 = 0x10;
const FLAG_RATE_VALID: u8 = 0x20;
const FLAG_RESERVED: u8 = 0xC0;

/// Handwheel angle signal: 0.1 °/bit, ±780° (a passenger-car wheel turns
/// about ±2.2 turns; a G29 ±450°).
pub(crate) const ANGLE: Signal = Signal {
    message: Message::Steering,
    name: "SteeringAngle",
    scale: 0.1,
    min_raw: -7800,
    max_raw: 7800,
    unit: "deg",
};

/// Handwheel rate signal: 0.1 °/s per bit, ±3000 °/s.
pub(crate) const RATE: Signal = Signal {
    message: Message::Steering,
    name: "SteeringRate",
    scale: 0.1,
    min_raw: -30_000,
    max_raw: 30_000,
    unit: "deg/s",
};

/// A view of a STEERING payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Steering<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Steering<T> {
    /// Wraps a buffer without checking it (accessors of a short buffer read 0).
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps a buffer of exactly [`STEERING`]`.len` bytes.
    ///
    /// # Errors
    /// [`DecodeError::WrongLength`].
    pub fn new_checked(buffer: T) -> Result<Self, DecodeError> {
        check_len(Message::Steering, STEERING.len, buffer.as_ref().len())?;
        Ok(Self { buffer })
    }

    /// The underlying buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// E2E CRC byte.
    pub fn crc(&self) -> u8 {
        byte(self.buffer.as_ref(), field::CRC)
    }

    /// Alive counter, 0‥15.
    pub fn counter(&self) -> u8 {
        byte(self.buffer.as_ref(), field::COUNTER_FLAGS) & 0x0F
    }

    /// Angle-valid flag.
    pub fn angle_valid(&self) -> bool {
        byte(self.buffer.as_ref(), field::COUNTER_FLAGS) & FLAG_ANGLE_VALID != 0
    }

    /// Rate-valid flag.
    pub fn rate_valid(&self) -> bool {
        byte(self.buffer.as_ref(), field::COUNTER_FLAGS) & FLAG_RATE_VALID != 0
    }

    /// Raw angle, 0.1 °/bit.
    pub fn raw_angle(&self) -> i16 {
        le_i16(self.buffer.as_ref(), field::ANGLE)
    }

    /// Raw rate, 0.1 °/s per bit.
    pub fn raw_rate(&self) -> i16 {
        le_i16(self.buffer.as_ref(), field::RATE)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Steering<T> {
    fn set_flags(&mut self, angle_valid: bool, rate_valid: bool) {
        let buf = self.buffer.as_mut();
        let mut b = byte(buf, field::COUNTER_FLAGS) & 0x0F;
        if angle_valid {
            b |= FLAG_ANGLE_VALID;
        }
        if rate_valid {
            b |= FLAG_RATE_VALID;
        }
        set_byte(buf, field::COUNTER_FLAGS, b);
    }

    /// Sets the raw angle (0.1 °/bit).
    pub fn set_raw_angle(&mut self, raw: i16) {
        set_le_bytes(self.buffer.as_mut(), field::ANGLE, &raw.to_le_bytes());
    }

    /// Sets the raw rate (0.1 °/s per bit).
    pub fn set_raw_rate(&mut self, raw: i16) {
        set_le_bytes(self.buffer.as_mut(), field::RATE, &raw.to_le_bytes());
    }
}

/// A STEERING message in physical units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SteeringRepr {
    /// Handwheel angle in degrees, positive left; ±780°, 0.1° resolution.
    pub angle_deg: f32,
    /// Handwheel rate in degrees per second; ±3000 °/s, 0.1 °/s resolution.
    pub rate_dps: f32,
    /// The sensor vouches for the angle.
    pub angle_valid: bool,
    /// The sensor vouches for the rate.
    pub rate_valid: bool,
}

impl SteeringRepr {
    /// Parses a view (E2E bits are not checked here; see [`crate::e2e`]).
    ///
    /// # Errors
    /// [`DecodeError`] naming the field out of range or reserved bits set.
    #[allow(clippy::cast_possible_truncation)]
    pub fn parse<T: AsRef<[u8]>>(p: &Steering<T>) -> Result<Self, DecodeError> {
        let buf = p.buffer.as_ref();
        check_len(Message::Steering, STEERING.len, buf.len())?;
        let flags = byte(buf, field::COUNTER_FLAGS);
        if flags & FLAG_RESERVED != 0 {
            return Err(DecodeError::Reserved {
                message: Message::Steering,
                field: "SteeringFlags",
                raw: u32::from(flags & FLAG_RESERVED),
            });
        }
        let reserved = u32::from(le_i16(buf, field::RESERVED) as u16);
        if reserved != 0 {
            return Err(DecodeError::Reserved { message: Message::Steering, field: "SteeringReserved", raw: reserved });
        }
        let angle = ANGLE.check_raw(i64::from(p.raw_angle()))?;
        let rate = RATE.check_raw(i64::from(p.raw_rate()))?;
        Ok(Self {
            angle_deg: ANGLE.physical(angle),
            rate_dps: RATE.physical(rate),
            angle_valid: p.angle_valid(),
            rate_valid: p.rate_valid(),
        })
    }

    /// Writes every field except the CRC and counter; reserved bits are zeroed.
    ///
    /// # Errors
    /// [`EncodeError`] naming a value that is not finite or out of range;
    /// nothing is written then.
    #[allow(clippy::cast_possible_truncation)]
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut Steering<T>) -> Result<(), EncodeError> {
        check_buffer(Message::Steering, STEERING.len, p.buffer.as_ref().len())?;
        // Ranges are within i16 (checked by the signals' limits).
        let angle = ANGLE.raw_from(self.angle_deg)? as i16;
        let rate = RATE.raw_from(self.rate_dps)? as i16;
        p.set_flags(self.angle_valid, self.rate_valid);
        p.set_raw_angle(angle);
        p.set_raw_rate(rate);
        set_le_bytes(p.buffer.as_mut(), field::RESERVED, &[0, 0]);
        Ok(())
    }

    /// The message as a frame carries it (angle and rate at 0.1 resolution),
    /// without a buffer: what [`Self::emit`] then [`Self::parse`] give.
    ///
    /// # Errors
    /// [`EncodeError`] naming a value that is not finite or out of range.
    pub fn quantized(&self) -> Result<Self, EncodeError> {
        Ok(Self { angle_deg: ANGLE.quantize(self.angle_deg)?, rate_dps: RATE.quantize(self.rate_dps)?, ..*self })
    }

    /// Encodes and E2E-protects a classic frame.
    ///
    /// # Errors
    /// [`EncodeError`].
    pub fn to_frame<F: Frame>(&self, protector: &mut Protector) -> Result<F, EncodeError> {
        let mut buf = [0_u8; 8];
        self.emit(&mut Steering::new_unchecked(&mut buf[..]))?;
        encode_classic(&STEERING, &mut buf, protector)
    }

    /// Decodes a classic frame's identifier, format, length and fields (no
    /// E2E check).
    ///
    /// # Errors
    /// [`DecodeError`].
    pub fn from_frame<F: Frame>(frame: &F) -> Result<Self, DecodeError> {
        Self::parse(&Steering::new_checked(classic_payload(&STEERING, frame)?)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::e2e::{verify, Protector};
    use crate::wire::ClassicFrame;
    use proptest::prelude::*;

    #[test]
    fn known_bytes() {
        let r = SteeringRepr { angle_deg: -12.3, rate_dps: 100.0, angle_valid: true, rate_valid: false };
        let mut p = Protector::new(STEERING.data_ids);
        let f: ClassicFrame = r.to_frame(&mut p).unwrap();
        let d = f.data();
        assert_eq!(&d[1..], &[0x10, 0x85, 0xFF, 0xE8, 0x03, 0x00, 0x00]);
        assert_eq!(verify(d, &STEERING.data_ids, 8), Ok(0));
        assert_eq!(SteeringRepr::from_frame(&f).unwrap(), SteeringRepr { angle_deg: -12.3, ..r });
    }

    #[test]
    fn errors_name_the_field() {
        let mut b = [0_u8; 8];
        b[2..4].copy_from_slice(&7801_i16.to_le_bytes());
        let e = SteeringRepr::parse(&Steering::new_unchecked(&b[..])).unwrap_err();
        assert_eq!(
            e,
            DecodeError::OutOfRange {
                message: Message::Steering,
                field: "SteeringAngle",
                raw: 7801,
                min: -7800,
                max: 7800
            }
        );
        assert_eq!(std::format!("{e}"), "STEERING.SteeringAngle: raw value 7801 outside -7800..=7800");
        let r = SteeringRepr { angle_deg: f32::NAN, rate_dps: 0.0, angle_valid: true, rate_valid: true };
        let mut out = [0_u8; 8];
        assert_eq!(
            r.emit(&mut Steering::new_unchecked(&mut out[..])),
            Err(EncodeError::NotFinite { message: Message::Steering, field: "SteeringAngle" })
        );
        assert_eq!(out, [0; 8], "nothing written on error");
        assert!(Steering::new_checked(&b[..7]).is_err());
    }

    proptest! {
        /// `quantized` is what a frame carries: the bytes' round trip, to the bit.
        #[test]
        fn quantized_is_the_frames_round_trip(angle in -780.0_f32..=780.0, rate in -3000.0_f32..=3000.0) {
            let r = SteeringRepr { angle_deg: angle, rate_dps: rate, angle_valid: true, rate_valid: true };
            let mut b = [0_u8; 8];
            r.emit(&mut Steering::new_unchecked(&mut b[..])).unwrap();
            let parsed = SteeringRepr::parse(&Steering::new_checked(&b[..]).unwrap()).unwrap();
            let q = r.quantized().unwrap();
            prop_assert_eq!((q.angle_deg.to_bits(), q.rate_dps.to_bits()), (parsed.angle_deg.to_bits(), parsed.rate_dps.to_bits()));
        }

        /// Every raw value in range: emit(parse(bytes)) == bytes.
        #[test]
        fn round_trip_over_whole_range(angle in -7800_i16..=7800, rate in -30000_i16..=30000,
                                       av: bool, rv: bool, ctr in 0_u8..16, crc: u8) {
            let mut b = [0_u8; 8];
            b[0] = crc;
            b[1] = ctr | if av { 0x10 } else { 0 } | if rv { 0x20 } else { 0 };
            b[2..4].copy_from_slice(&angle.to_le_bytes());
            b[4..6].copy_from_slice(&rate.to_le_bytes());
            let r = SteeringRepr::parse(&Steering::new_checked(&b[..]).unwrap()).unwrap();
            let mut out = b;
            out[2..].fill(0xAA);
            r.emit(&mut Steering::new_unchecked(&mut out[..])).unwrap();
            prop_assert_eq!(out, b);
        }

        /// Every physical value in range is reproduced within half a step.
        #[test]
        fn physical_round_trip(angle in -780.0_f32..=780.0, rate in -3000.0_f32..=3000.0) {
            let r = SteeringRepr { angle_deg: angle, rate_dps: rate, angle_valid: true, rate_valid: true };
            let f: ClassicFrame = r.to_frame(&mut Protector::new(STEERING.data_ids)).unwrap();
            let back = SteeringRepr::from_frame(&f).unwrap();
            prop_assert!((back.angle_deg - angle).abs() <= 0.05 + 1e-3);
            prop_assert!((back.rate_dps - rate).abs() <= 0.05 + 1e-3);
        }

        /// Arbitrary bytes never panic, and whatever parses re-emits identically.
        #[test]
        fn arbitrary_bytes(b in proptest::array::uniform8(any::<u8>())) {
            if let Ok(r) = SteeringRepr::parse(&Steering::new_unchecked(&b[..])) {
                let mut out = b;
                r.emit(&mut Steering::new_unchecked(&mut out[..])).unwrap();
                prop_assert_eq!(out, b);
            }
        }
    }
}
