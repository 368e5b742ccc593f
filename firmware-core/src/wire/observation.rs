//! OBSERVATION (0x3A0): the compact policy observation, CAN FD, 64 bytes
//! (BRS), at the control rate.
//!
//! | byte | bits | signal | raw type | scale | range |
//! |---|---|---|---|---|---|
//! | 0 | 0‥7 | `ObservationCrc` | u8 | E2E P02 CRC-8H2F | |
//! | 1 | 0‥3 | `ObservationCounter` | u4 | alive counter | 0‥15 |
//! | 1 | 4 | `EpisodeStart` | bit | first step of an episode | |
//! | 1 | 5 | `Terminal` | bit | episode ended at this step | |
//! | 1 | 6‥7 | reserved | | must be 0 | |
//! | 2 | | `Layout` | u8 | feature-layout id (which features, in which units) | |
//! | 3 | | `FeatureCount` | u8 | features in use | 0‥28 |
//! | 4‥7 | | `SimStep` | u32 LE | simulator step index | |
//! | 8+2k‥9+2k | | `Feature_k` | i16 LE | 1/256 per bit (Q7.8) | ±127.996 |
//!
//! Features past `FeatureCount` must be 0. What each feature means (and its
//! unit) is given by the `Layout` id, which the policy blob names too, so an
//! ECU never runs a policy on an observation it was not trained on.

use super::{
    byte, check_buffer, check_len, encode_fd, fd_payload, le_i16, le_u32, set_byte, set_le_bytes, DecodeError,
    EncodeError, FdFrame, Message, Signal, OBSERVATION,
};
use crate::e2e::Protector;

/// Most features one frame carries.
pub const MAX_FEATURES: usize = 28;

/// Byte offsets.
pub mod field {
    /// Counter and flags.
    pub const COUNTER_FLAGS: usize = 1;
    /// Layout id.
    pub const LAYOUT: usize = 2;
    /// Feature count.
    pub const COUNT: usize = 3;
    /// Simulator step.
    pub const STEP: usize = 4;
    /// First feature.
    pub const FEATURES: usize = 8;
}

const FLAG_EPISODE_START: u8 = 0x10;
const FLAG_TERMINAL: u8 = 0x20;
const FLAG_RESERVED: u8 = 0xC0;

pub(crate) const FEATURE: Signal = Signal {
    message: Message::Observation,
    name: "Feature",
    scale: 1.0 / 256.0,
    min_raw: i16::MIN as i64,
    max_raw: i16::MAX as i64,
    unit: "feature unit",
};

/// A view of an OBSERVATION payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Observation<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Observation<T> {
    /// Wraps a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps a buffer of exactly 64 bytes.
    ///
    /// # Errors
    /// [`DecodeError::WrongLength`].
    pub fn new_checked(buffer: T) -> Result<Self, DecodeError> {
        check_len(Message::Observation, OBSERVATION.len, buffer.as_ref().len())?;
        Ok(Self { buffer })
    }

    /// Alive counter.
    pub fn counter(&self) -> u8 {
        byte(self.buffer.as_ref(), field::COUNTER_FLAGS) & 0x0F
    }

    /// Layout id.
    pub fn layout(&self) -> u8 {
        byte(self.buffer.as_ref(), field::LAYOUT)
    }

    /// Raw feature count.
    pub fn raw_count(&self) -> u8 {
        byte(self.buffer.as_ref(), field::COUNT)
    }

    /// Simulator step.
    pub fn step(&self) -> u32 {
        le_u32(self.buffer.as_ref(), field::STEP)
    }

    /// Raw feature `k` (Q7.8).
    pub fn raw_feature(&self, k: usize) -> i16 {
        le_i16(self.buffer.as_ref(), feature_offset(k))
    }
}

fn feature_offset(k: usize) -> usize {
    field::FEATURES.saturating_add(k.saturating_mul(2))
}

/// An OBSERVATION in physical units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObservationRepr {
    /// Feature-layout id.
    pub layout: u8,
    /// Simulator step index.
    pub step: u32,
    /// First step of an episode.
    pub episode_start: bool,
    /// The episode ended at this step.
    pub terminal: bool,
    count: u8,
    features: [f32; MAX_FEATURES],
}

impl ObservationRepr {
    /// An observation of `features` (at most [`MAX_FEATURES`], each within
    /// ±127.996 and finite).
    ///
    /// # Errors
    /// [`EncodeError`] naming the count or the first bad feature.
    pub fn new(layout: u8, step: u32, features: &[f32]) -> Result<Self, EncodeError> {
        let count = u8::try_from(features.len()).ok().filter(|&c| usize::from(c) <= MAX_FEATURES).ok_or(
            EncodeError::OutOfRange {
                message: Message::Observation,
                field: "FeatureCount",
                #[allow(clippy::cast_precision_loss)]
                value: features.len() as f32,
                min: 0.0,
                max: 28.0,
                unit: "features",
            },
        )?;
        let mut all = [0.0_f32; MAX_FEATURES];
        for (slot, &v) in all.iter_mut().zip(features) {
            FEATURE.raw_from(v)?;
            *slot = v;
        }
        Ok(Self { layout, step, episode_start: false, terminal: false, count, features: all })
    }

    /// The features in use.
    #[must_use]
    pub fn features(&self) -> &[f32] {
        self.features.get(..usize::from(self.count)).unwrap_or(&[])
    }

    /// Parses a view (E2E bits are not checked here).
    ///
    /// # Errors
    /// [`DecodeError`] naming the field.
    #[allow(clippy::cast_possible_truncation)]
    pub fn parse<T: AsRef<[u8]>>(p: &Observation<T>) -> Result<Self, DecodeError> {
        let buf = p.buffer.as_ref();
        check_len(Message::Observation, OBSERVATION.len, buf.len())?;
        let flags = byte(buf, field::COUNTER_FLAGS);
        if flags & FLAG_RESERVED != 0 {
            return Err(DecodeError::Reserved {
                message: Message::Observation,
                field: "ObservationFlags",
                raw: u32::from(flags & FLAG_RESERVED),
            });
        }
        let count = p.raw_count();
        if usize::from(count) > MAX_FEATURES {
            return Err(DecodeError::OutOfRange {
                message: Message::Observation,
                field: "FeatureCount",
                raw: i64::from(count),
                min: 0,
                #[allow(clippy::cast_possible_wrap)]
                max: MAX_FEATURES as i64,
            });
        }
        let mut features = [0.0_f32; MAX_FEATURES];
        for (k, slot) in features.iter_mut().enumerate() {
            let raw = p.raw_feature(k);
            if k < usize::from(count) {
                *slot = FEATURE.physical(i64::from(raw));
            } else if raw != 0 {
                return Err(DecodeError::Reserved {
                    message: Message::Observation,
                    field: "Feature",
                    raw: u32::from(raw.cast_unsigned()),
                });
            }
        }
        Ok(Self {
            layout: p.layout(),
            step: p.step(),
            episode_start: flags & FLAG_EPISODE_START != 0,
            terminal: flags & FLAG_TERMINAL != 0,
            count,
            features,
        })
    }

    /// Writes every field except CRC and counter.
    ///
    /// # Errors
    /// [`EncodeError`] naming the field; nothing is written then.
    #[allow(clippy::cast_possible_truncation)]
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut Observation<T>) -> Result<(), EncodeError> {
        check_buffer(Message::Observation, OBSERVATION.len, p.buffer.as_ref().len())?;
        let mut raw = [0_i16; MAX_FEATURES];
        let count = usize::from(self.count).min(MAX_FEATURES);
        for (r, &v) in raw.iter_mut().zip(self.features.iter()).take(count) {
            *r = FEATURE.raw_from(v)? as i16;
        }
        let buf = p.buffer.as_mut();
        let mut flags = byte(buf, field::COUNTER_FLAGS) & 0x0F;
        if self.episode_start {
            flags |= FLAG_EPISODE_START;
        }
        if self.terminal {
            flags |= FLAG_TERMINAL;
        }
        set_byte(buf, field::COUNTER_FLAGS, flags);
        set_byte(buf, field::LAYOUT, self.layout);
        #[allow(clippy::cast_possible_truncation)]
        set_byte(buf, field::COUNT, count as u8);
        set_le_bytes(buf, field::STEP, &self.step.to_le_bytes());
        for (k, r) in raw.iter().enumerate() {
            set_le_bytes(buf, feature_offset(k), &r.to_le_bytes());
        }
        Ok(())
    }

    /// Encodes and E2E-protects a CAN FD frame.
    ///
    /// # Errors
    /// [`EncodeError`].
    pub fn to_frame<F: FdFrame>(&self, protector: &mut Protector) -> Result<F, EncodeError> {
        let mut buf = [0_u8; 64];
        self.emit(&mut Observation::new_unchecked(&mut buf[..]))?;
        encode_fd(&OBSERVATION, &mut buf, protector)
    }

    /// Decodes a CAN FD frame (no E2E check).
    ///
    /// # Errors
    /// [`DecodeError`].
    pub fn from_frame<F: FdFrame>(frame: &F) -> Result<Self, DecodeError> {
        Self::parse(&Observation::new_checked(fd_payload(&OBSERVATION, frame)?)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::FdFrameBuf;
    use proptest::prelude::*;

    #[test]
    fn round_trip_and_limits() {
        let mut r = ObservationRepr::new(1, 123_456, &[0.5, -3.25, 100.0, 1.0 / 256.0]).unwrap();
        r.terminal = true;
        let f: FdFrameBuf = r.to_frame(&mut Protector::new(OBSERVATION.data_ids)).unwrap();
        assert_eq!(f.data().len(), 64);
        assert!(f.is_brs());
        assert_eq!(ObservationRepr::from_frame(&f).unwrap(), r);
        assert!(matches!(
            ObservationRepr::new(1, 0, &[0.0; 29]),
            Err(EncodeError::OutOfRange { field: "FeatureCount", .. })
        ));
        assert!(matches!(ObservationRepr::new(1, 0, &[128.0]), Err(EncodeError::OutOfRange { field: "Feature", .. })));
        assert!(matches!(
            ObservationRepr::new(1, 0, &[f32::NAN]),
            Err(EncodeError::NotFinite { field: "Feature", .. })
        ));
        let mut b = [0_u8; 64];
        b[3] = 2;
        b[8 + 2 * 5] = 1;
        assert!(matches!(
            ObservationRepr::parse(&Observation::new_unchecked(&b[..])),
            Err(DecodeError::Reserved { field: "Feature", .. })
        ));
        b[3] = 29;
        assert!(matches!(
            ObservationRepr::parse(&Observation::new_unchecked(&b[..])),
            Err(DecodeError::OutOfRange { field: "FeatureCount", raw: 29, .. })
        ));
    }

    proptest! {
        #[test]
        fn round_trip_over_whole_range(raw in proptest::collection::vec(any::<i16>(), 0..=MAX_FEATURES),
                                       layout: u8, step: u32, flags in 0_u8..4, ctr in 0_u8..16) {
            let mut b = [0_u8; 64];
            b[1] = ctr | (flags << 4);
            b[2] = layout;
            b[3] = raw.len() as u8;
            b[4..8].copy_from_slice(&step.to_le_bytes());
            for (k, r) in raw.iter().enumerate() {
                b[8 + 2 * k..10 + 2 * k].copy_from_slice(&r.to_le_bytes());
            }
            let r = ObservationRepr::parse(&Observation::new_checked(&b[..]).unwrap()).unwrap();
            prop_assert_eq!(r.features().len(), raw.len());
            let mut out = [0xAA_u8; 64];
            out[0] = b[0];
            out[1] = ctr;
            r.emit(&mut Observation::new_unchecked(&mut out[..])).unwrap();
            prop_assert_eq!(out, b);
        }
    }
}
