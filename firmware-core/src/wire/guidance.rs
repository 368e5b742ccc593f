//! GUIDANCE (0x1A0): the ECU's applied command, classic CAN, 8 bytes, at
//! the control rate (20 Hz training, 50 Hz testing).
//!
//! | byte | bits | signal | raw type | scale | range |
//! |---|---|---|---|---|---|
//! | 0 | 0‥7 | `GuidanceCrc` | u8 | E2E P02 CRC-8H2F | |
//! | 1 | 0‥3 | `GuidanceCounter` | u4 | alive counter | 0‥15 |
//! | 1 | 4 | `Intervention` | bit | I of Eq. 2a | |
//! | 1 | 5‥6 | `Authority` | u2 | 0 agent, 1 human, 2 hold | 0‥2 |
//! | 1 | 7 | `Transferring` | bit | rate-limited transfer in progress | |
//! | 2‥3 | | `AppliedAngle` | i16 LE | 0.1 °/bit, + = left | ±135.0° |
//! | 4‥5 | | `AgentAngle` | i16 LE | 0.1 °/bit, + = left | ±135.0° |
//! | 6 | 0‥5 | `Faults` | bits | [`Faults`] | 6‥7 reserved |
//! | 7 | | `ControlStep` | u8 | control step counter, wrapping | |

use super::{
    byte, check_buffer, check_len, classic_payload, encode_classic, le_i16, set_byte, set_le_bytes, DecodeError,
    EncodeError, Frame, Message, Signal, GUIDANCE,
};
use crate::authority::{Authority, Faults, SwitchOutput};
use crate::e2e::Protector;
use crate::units::angle_deg_from_alpha;

/// Byte offsets.
pub mod field {
    /// Counter and flags.
    pub const COUNTER_FLAGS: usize = 1;
    /// Applied angle.
    pub const APPLIED: usize = 2;
    /// Agent angle.
    pub const AGENT: usize = 4;
    /// Fault bits.
    pub const FAULTS: usize = 6;
    /// Control step.
    pub const STEP: usize = 7;
}

/// The wire code of [`Authority`] (re-exported for DBC users).
pub type AuthorityCode = Authority;

const FLAG_INTERVENTION: u8 = 0x10;
const AUTHORITY_SHIFT: u8 = 5;
const AUTHORITY_MASK: u8 = 0x60;
const FLAG_TRANSFERRING: u8 = 0x80;

pub(crate) const APPLIED: Signal =
    Signal { message: Message::Guidance, name: "AppliedAngle", scale: 0.1, min_raw: -1350, max_raw: 1350, unit: "deg" };

pub(crate) const AGENT: Signal = Signal { name: "AgentAngle", ..APPLIED };

/// A view of a GUIDANCE payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Guidance<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Guidance<T> {
    /// Wraps a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps a buffer of exactly 8 bytes.
    ///
    /// # Errors
    /// [`DecodeError::WrongLength`].
    pub fn new_checked(buffer: T) -> Result<Self, DecodeError> {
        check_len(Message::Guidance, GUIDANCE.len, buffer.as_ref().len())?;
        Ok(Self { buffer })
    }

    /// Alive counter.
    pub fn counter(&self) -> u8 {
        byte(self.buffer.as_ref(), field::COUNTER_FLAGS) & 0x0F
    }

    /// Raw applied angle, 0.1 °/bit.
    pub fn raw_applied(&self) -> i16 {
        le_i16(self.buffer.as_ref(), field::APPLIED)
    }

    /// Raw agent angle, 0.1 °/bit.
    pub fn raw_agent(&self) -> i16 {
        le_i16(self.buffer.as_ref(), field::AGENT)
    }

    /// Raw fault bits.
    pub fn raw_faults(&self) -> u8 {
        byte(self.buffer.as_ref(), field::FAULTS)
    }

    /// Control step (wrapping).
    pub fn step(&self) -> u8 {
        byte(self.buffer.as_ref(), field::STEP)
    }
}

/// A GUIDANCE message in physical units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GuidanceRepr {
    /// Applied handwheel angle (Eq. 2a output), degrees, ±135°, 0.1°.
    pub applied_angle_deg: f32,
    /// The agent's last valid command, degrees, ±135°, 0.1°.
    pub agent_angle_deg: f32,
    /// I of Eq. 2a.
    pub intervention: bool,
    /// Who drives.
    pub authority: Authority,
    /// A rate-limited transfer is in progress.
    pub transferring: bool,
    /// Faults.
    pub faults: Faults,
    /// Control step counter (wrapping at 256), for aligning logs to steps.
    pub step: u8,
}

impl GuidanceRepr {
    /// The frame content for a switch output. `extra` faults (observation,
    /// policy) are added by the ECU.
    #[must_use]
    pub fn from_output(out: &SwitchOutput, extra: Faults, step: u8) -> Self {
        Self {
            applied_angle_deg: out.angle_deg,
            agent_angle_deg: out.agent_alpha.map_or(0.0, angle_deg_from_alpha),
            intervention: out.intervention,
            authority: out.authority,
            transferring: out.transferring,
            faults: out.faults | extra,
            step,
        }
    }

    /// Parses a view (E2E bits are not checked here).
    ///
    /// # Errors
    /// [`DecodeError`] naming the field.
    #[allow(clippy::cast_possible_truncation)]
    pub fn parse<T: AsRef<[u8]>>(p: &Guidance<T>) -> Result<Self, DecodeError> {
        let buf = p.buffer.as_ref();
        check_len(Message::Guidance, GUIDANCE.len, buf.len())?;
        let flags = byte(buf, field::COUNTER_FLAGS);
        let code = (flags & AUTHORITY_MASK) >> AUTHORITY_SHIFT;
        let authority = Authority::from_code(code).ok_or(DecodeError::OutOfRange {
            message: Message::Guidance,
            field: "Authority",
            raw: i64::from(code),
            min: 0,
            max: 2,
        })?;
        let faults = Faults::from_bits(p.raw_faults()).ok_or(DecodeError::Reserved {
            message: Message::Guidance,
            field: "Faults",
            raw: u32::from(p.raw_faults() & !Faults::ALL.bits()),
        })?;
        let applied = APPLIED.check_raw(i64::from(p.raw_applied()))?;
        let agent = AGENT.check_raw(i64::from(p.raw_agent()))?;
        Ok(Self {
            applied_angle_deg: APPLIED.physical(applied),
            agent_angle_deg: AGENT.physical(agent),
            intervention: flags & FLAG_INTERVENTION != 0,
            authority,
            transferring: flags & FLAG_TRANSFERRING != 0,
            faults,
            step: p.step(),
        })
    }

    /// Writes every field except CRC and counter.
    ///
    /// # Errors
    /// [`EncodeError`] naming the field; nothing is written then.
    #[allow(clippy::cast_possible_truncation)]
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut Guidance<T>) -> Result<(), EncodeError> {
        check_buffer(Message::Guidance, GUIDANCE.len, p.buffer.as_ref().len())?;
        let applied = APPLIED.raw_from(self.applied_angle_deg)? as i16;
        let agent = AGENT.raw_from(self.agent_angle_deg)? as i16;
        let buf = p.buffer.as_mut();
        let mut flags = byte(buf, field::COUNTER_FLAGS) & 0x0F;
        flags |= self.authority.code() << AUTHORITY_SHIFT;
        if self.intervention {
            flags |= FLAG_INTERVENTION;
        }
        if self.transferring {
            flags |= FLAG_TRANSFERRING;
        }
        set_byte(buf, field::COUNTER_FLAGS, flags);
        set_le_bytes(buf, field::APPLIED, &applied.to_le_bytes());
        set_le_bytes(buf, field::AGENT, &agent.to_le_bytes());
        set_byte(buf, field::FAULTS, self.faults.bits());
        set_byte(buf, field::STEP, self.step);
        Ok(())
    }

    /// The message as a frame carries it (both angles at 0.1°), without a
    /// buffer: what [`Self::emit`] then [`Self::parse`] give.
    ///
    /// # Errors
    /// [`EncodeError`] naming an angle that is not finite or beyond ±135°.
    pub fn quantized(&self) -> Result<Self, EncodeError> {
        Ok(Self {
            applied_angle_deg: APPLIED.quantize(self.applied_angle_deg)?,
            agent_angle_deg: AGENT.quantize(self.agent_angle_deg)?,
            ..*self
        })
    }

    /// Encodes and E2E-protects a classic frame.
    ///
    /// # Errors
    /// [`EncodeError`].
    pub fn to_frame<F: Frame>(&self, protector: &mut Protector) -> Result<F, EncodeError> {
        let mut buf = [0_u8; 8];
        self.emit(&mut Guidance::new_unchecked(&mut buf[..]))?;
        encode_classic(&GUIDANCE, &mut buf, protector)
    }

    /// Decodes a classic frame (no E2E check).
    ///
    /// # Errors
    /// [`DecodeError`].
    pub fn from_frame<F: Frame>(frame: &F) -> Result<Self, DecodeError> {
        Self::parse(&Guidance::new_checked(classic_payload(&GUIDANCE, frame)?)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::ClassicFrame;
    use proptest::prelude::*;

    #[test]
    fn known_bytes() {
        let r = GuidanceRepr {
            applied_angle_deg: 27.0,
            agent_angle_deg: -1.5,
            intervention: true,
            authority: Authority::Human,
            transferring: false,
            faults: Faults::AGENT_INVALID,
            step: 200,
        };
        let mut p = Protector::new(GUIDANCE.data_ids);
        p.set_next_counter(5);
        let f: ClassicFrame = r.to_frame(&mut p).unwrap();
        assert_eq!(&f.data()[1..], &[0x35, 0x0E, 0x01, 0xF1, 0xFF, 0x08, 200]);
        assert_eq!(GuidanceRepr::from_frame(&f).unwrap(), r);
    }

    #[test]
    fn bad_fields_are_named() {
        let mut b = [0_u8; 8];
        b[1] = 0x60;
        assert!(matches!(
            GuidanceRepr::parse(&Guidance::new_unchecked(&b[..])),
            Err(DecodeError::OutOfRange { field: "Authority", raw: 3, .. })
        ));
        b[1] = 0;
        b[6] = 0x80;
        assert!(matches!(
            GuidanceRepr::parse(&Guidance::new_unchecked(&b[..])),
            Err(DecodeError::Reserved { field: "Faults", raw: 0x80, .. })
        ));
    }

    proptest! {
        /// `quantized` is what a frame carries: the bytes' round trip, to the bit.
        #[test]
        fn quantized_is_the_frames_round_trip(applied in -135.0_f32..=135.0, agent in -135.0_f32..=135.0) {
            let r = GuidanceRepr {
                applied_angle_deg: applied,
                agent_angle_deg: agent,
                intervention: true,
                authority: Authority::Human,
                transferring: false,
                faults: Faults::NONE,
                step: 9,
            };
            let mut b = [0_u8; 8];
            r.emit(&mut Guidance::new_unchecked(&mut b[..])).unwrap();
            let parsed = GuidanceRepr::parse(&Guidance::new_checked(&b[..]).unwrap()).unwrap();
            let q = r.quantized().unwrap();
            prop_assert_eq!(q.applied_angle_deg.to_bits(), parsed.applied_angle_deg.to_bits());
            prop_assert_eq!(q.agent_angle_deg.to_bits(), parsed.agent_angle_deg.to_bits());
        }
    }

    proptest! {
        #[test]
        fn round_trip_over_whole_range(applied in -1350_i16..=1350, agent in -1350_i16..=1350,
                                       flags in 0_u8..16, auth in 0_u8..3, faults in 0_u8..64, step: u8, ctr in 0_u8..16) {
            let mut b = [0_u8; 8];
            b[1] = ctr | ((flags & 1) << 4) | (auth << 5) | ((flags & 2) << 6);
            b[2..4].copy_from_slice(&applied.to_le_bytes());
            b[4..6].copy_from_slice(&agent.to_le_bytes());
            b[6] = faults;
            b[7] = step;
            let r = GuidanceRepr::parse(&Guidance::new_checked(&b[..]).unwrap()).unwrap();
            let mut out = [0_u8; 8];
            out[0] = b[0];
            out[1] = ctr;
            r.emit(&mut Guidance::new_unchecked(&mut out[..])).unwrap();
            prop_assert_eq!(out, b);
        }

        #[test]
        fn arbitrary_bytes(b in proptest::array::uniform8(any::<u8>())) {
            if let Ok(r) = GuidanceRepr::parse(&Guidance::new_unchecked(&b[..])) {
                let mut out = b;
                r.emit(&mut Guidance::new_unchecked(&mut out[..])).unwrap();
                prop_assert_eq!(out, b);
            }
        }
    }
}
