//! firmware-core's frame codecs with the configured ids and DataIDs, between
//! [`RawFrame`]s and the shared-memory payloads.
//!
//! The layouts are `firmware_core::wire` (the ECU's own code); only the
//! identifier and the E2E DataID list come from the configuration.

use crate::config::MessageConfig;
use crate::port::raw_from_parts;
use crate::shm::{e2e_code, GuidanceMsg, ObservationMsg, PolicyStatusMsg, RawFrame, SteeringSample};
use firmware_core::authority::{Authority, Faults};
use firmware_core::e2e::{E2eError, E2eStatus, Protector, Receiver};
use firmware_core::wire::guidance::{Guidance, GuidanceRepr};
use firmware_core::wire::observation::{Observation, ObservationRepr};
use firmware_core::wire::policy_status::{PolicyFaults, PolicyStatus, PolicyStatusRepr, UpdateStatus};
use firmware_core::wire::steering::{Steering, SteeringRepr};
use firmware_core::wire::{DecodeError, EncodeError};

/// The E2E outcome of a frame as `(e2e_code, lost)`.
#[must_use]
pub fn status_code(s: E2eStatus) -> (u8, u8) {
    match s {
        E2eStatus::Ok => (e2e_code::OK, 0),
        E2eStatus::OkSomeLost { lost } => (e2e_code::OK_SOME_LOST, lost),
        E2eStatus::Initial | E2eStatus::NoNewData | E2eStatus::Timeout => (e2e_code::INITIAL, 0),
        E2eStatus::Repeated => (e2e_code::REPEATED, 0),
        E2eStatus::WrongSequence { .. } => (e2e_code::WRONG_SEQUENCE, 0),
        E2eStatus::Error(E2eError::WrongCrc { .. }) => (e2e_code::WRONG_CRC, 0),
        E2eStatus::Error(_) => (e2e_code::WRONG_LENGTH, 0),
    }
}

fn counter(p: &[u8]) -> u8 {
    p.get(1).copied().unwrap_or(0) & 0x0F
}

/// Decodes a STEERING payload; the E2E receiver is advanced by one frame.
#[must_use]
pub fn decode_steering(p: &[u8], rx: &mut Receiver, time_ns: u64) -> SteeringSample {
    let (mut e2e, lost) = status_code(rx.check(Some(p)));
    let mut s = SteeringSample { time_ns, counter: counter(p), e2e, lost, ..SteeringSample::default() };
    match Steering::new_checked(p).and_then(|v| SteeringRepr::parse(&v)) {
        Ok(r) => {
            s.angle_deg = r.angle_deg;
            s.rate_dps = r.rate_dps;
            s.angle_valid = u8::from(r.angle_valid);
            s.rate_valid = u8::from(r.rate_valid);
        }
        Err(_) if e2e != e2e_code::WRONG_CRC && e2e != e2e_code::WRONG_LENGTH => e2e = e2e_code::DECODE_ERROR,
        Err(_) => {}
    }
    s.e2e = e2e;
    s
}

/// Decodes a GUIDANCE payload.
#[must_use]
pub fn decode_guidance(p: &[u8], rx: &mut Receiver, time_ns: u64) -> GuidanceMsg {
    let (mut e2e, _) = status_code(rx.check(Some(p)));
    let mut g = GuidanceMsg { time_ns, counter: counter(p), e2e, ..GuidanceMsg::default() };
    match Guidance::new_checked(p).and_then(|v| GuidanceRepr::parse(&v)) {
        Ok(r) => {
            g.applied_angle_deg = r.applied_angle_deg;
            g.agent_angle_deg = r.agent_angle_deg;
            g.intervention = u8::from(r.intervention);
            g.authority = r.authority.code();
            g.transferring = u8::from(r.transferring);
            g.faults = r.faults.bits();
            g.step = r.step;
        }
        Err(_) if e2e != e2e_code::WRONG_CRC && e2e != e2e_code::WRONG_LENGTH => e2e = e2e_code::DECODE_ERROR,
        Err(_) => {}
    }
    g.e2e = e2e;
    g
}

/// Decodes an OBSERVATION payload.
#[must_use]
pub fn decode_observation(p: &[u8], rx: &mut Receiver, time_ns: u64) -> (ObservationMsg, u8) {
    let (mut e2e, _) = status_code(rx.check(Some(p)));
    let mut o = ObservationMsg { time_ns, ..ObservationMsg::default() };
    match Observation::new_checked(p).and_then(|v| ObservationRepr::parse(&v)) {
        Ok(r) => {
            o.sim_step = r.step;
            o.layout = r.layout;
            o.count = r.features().len() as u8;
            o.episode_start = u8::from(r.episode_start);
            o.terminal = u8::from(r.terminal);
            for (d, s) in o.features.iter_mut().zip(r.features()) {
                *d = *s;
            }
        }
        Err(_) if e2e != e2e_code::WRONG_CRC && e2e != e2e_code::WRONG_LENGTH => e2e = e2e_code::DECODE_ERROR,
        Err(_) => {}
    }
    (o, e2e)
}

/// Decodes a POLICY_STATUS payload.
#[must_use]
pub fn decode_policy_status(p: &[u8], rx: &mut Receiver, time_ns: u64) -> PolicyStatusMsg {
    let (mut e2e, _) = status_code(rx.check(Some(p)));
    let mut m = PolicyStatusMsg { time_ns, counter: counter(p), e2e, ..PolicyStatusMsg::default() };
    match PolicyStatus::new_checked(p).and_then(|v| PolicyStatusRepr::parse(&v)) {
        Ok(r) => {
            m.loaded = u8::from(r.loaded);
            m.weights_id = r.weights_id;
            m.format_version = r.format_version;
            m.weights_crc = r.weights_crc;
            m.inference_time_us = r.inference_time_us;
            m.faults = r.faults.bits();
            m.update = r.update.to_byte();
        }
        Err(_) if e2e != e2e_code::WRONG_CRC && e2e != e2e_code::WRONG_LENGTH => e2e = e2e_code::DECODE_ERROR,
        Err(_) => {}
    }
    m.e2e = e2e;
    m
}

/// Why a payload could not be encoded.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// A field is out of range or not finite.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// A field does not decode (enumeration value, reserved bits).
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// An enumerated field has no meaning.
    #[error("{0}")]
    Invalid(&'static str),
}

fn protect(buf: &mut [u8], prot: &mut Protector, cfg: &MessageConfig, fd: bool) -> RawFrame {
    // Every hugdrl payload is at least 8 bytes: protect cannot fail.
    let _ = prot.protect(buf);
    let id =
        embedded_can::Id::Standard(embedded_can::StandardId::new(cfg.id).unwrap_or(embedded_can::StandardId::ZERO));
    raw_from_parts(id, buf, fd, fd)
}

/// Encodes and protects a STEERING frame.
///
/// # Errors
/// [`CodecError`] for a value out of range; nothing is sent then.
pub fn encode_steering(s: &SteeringSample, prot: &mut Protector, cfg: &MessageConfig) -> Result<RawFrame, CodecError> {
    let repr = SteeringRepr {
        angle_deg: s.angle_deg,
        rate_dps: s.rate_dps,
        angle_valid: s.angle_valid != 0,
        rate_valid: s.rate_valid != 0,
    };
    let mut buf = [0_u8; 8];
    repr.emit(&mut Steering::new_unchecked(&mut buf[..]))?;
    Ok(protect(&mut buf, prot, cfg, false))
}

/// Encodes and protects a GUIDANCE frame.
///
/// # Errors
/// [`CodecError`] for a value out of range or an unknown authority.
pub fn encode_guidance(g: &GuidanceMsg, prot: &mut Protector, cfg: &MessageConfig) -> Result<RawFrame, CodecError> {
    let repr = GuidanceRepr {
        applied_angle_deg: g.applied_angle_deg,
        agent_angle_deg: g.agent_angle_deg,
        intervention: g.intervention != 0,
        authority: Authority::from_code(g.authority).ok_or(CodecError::Invalid("GUIDANCE.Authority: code 3"))?,
        transferring: g.transferring != 0,
        faults: Faults::from_bits(g.faults).ok_or(CodecError::Invalid("GUIDANCE.Faults: reserved bits set"))?,
        step: g.step,
    };
    guidance_frame(&repr, prot, cfg)
}

/// Encodes and protects a GUIDANCE frame from its representation.
///
/// # Errors
/// [`CodecError`] for a value out of range.
pub fn guidance_frame(repr: &GuidanceRepr, prot: &mut Protector, cfg: &MessageConfig) -> Result<RawFrame, CodecError> {
    let mut buf = [0_u8; 8];
    repr.emit(&mut Guidance::new_unchecked(&mut buf[..]))?;
    Ok(protect(&mut buf, prot, cfg, false))
}

/// The observation representation of a shared-memory message.
///
/// # Errors
/// [`CodecError`] for a count above 28 or a feature outside ±127.996.
pub fn observation_repr(o: &ObservationMsg) -> Result<ObservationRepr, CodecError> {
    let n = usize::from(o.count).min(o.features.len());
    let mut repr = ObservationRepr::new(o.layout, o.sim_step, &o.features[..n])?;
    repr.episode_start = o.episode_start != 0;
    repr.terminal = o.terminal != 0;
    Ok(repr)
}

/// Encodes and protects an OBSERVATION frame (CAN FD with BRS).
///
/// # Errors
/// [`CodecError`].
pub fn encode_observation(
    o: &ObservationMsg,
    prot: &mut Protector,
    cfg: &MessageConfig,
) -> Result<RawFrame, CodecError> {
    let repr = observation_repr(o)?;
    let mut buf = [0_u8; 64];
    repr.emit(&mut Observation::new_unchecked(&mut buf[..]))?;
    Ok(protect(&mut buf, prot, cfg, true))
}

/// Encodes and protects a POLICY_STATUS frame (CAN FD with BRS).
///
/// # Errors
/// [`CodecError`].
pub fn policy_status_frame(
    repr: &PolicyStatusRepr,
    prot: &mut Protector,
    cfg: &MessageConfig,
) -> Result<RawFrame, CodecError> {
    let mut buf = [0_u8; 16];
    repr.emit(&mut PolicyStatus::new_unchecked(&mut buf[..]))?;
    Ok(protect(&mut buf, prot, cfg, true))
}

/// A policy-status representation from the shared-memory message.
///
/// # Errors
/// Reserved fault bits.
pub fn policy_status_repr(m: &PolicyStatusMsg) -> Result<PolicyStatusRepr, CodecError> {
    Ok(PolicyStatusRepr {
        loaded: m.loaded != 0,
        weights_id: m.weights_id,
        format_version: m.format_version,
        weights_crc: m.weights_crc,
        inference_time_us: m.inference_time_us,
        faults: PolicyFaults::from_bits(m.faults)
            .ok_or(CodecError::Invalid("POLICY_STATUS.PolicyFaults: reserved bits"))?,
        update: UpdateStatus::from_byte(m.update)
            .map_err(|_| CodecError::Invalid("POLICY_STATUS.UpdateResult: reserved code"))?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{MessageConfig, MessageKind};
    use crate::port::payload;

    #[test]
    fn encode_then_decode_is_identity_at_wire_resolution() {
        let cfg = MessageConfig::default_for(MessageKind::Steering);
        let mut prot = Protector::new(cfg.data_ids());
        let mut rx = Receiver::new(cfg.receiver(8));
        let s = SteeringSample { angle_deg: -12.3, rate_dps: 100.0, angle_valid: 1, ..SteeringSample::default() };
        for k in 0..3 {
            let f = encode_steering(&s, &mut prot, &cfg).expect("encodes");
            let d = decode_steering(payload(&f), &mut rx, 7);
            assert_eq!(d.angle_deg, -12.3);
            assert_eq!(d.angle_valid, 1);
            assert_eq!(d.counter, k);
            assert_eq!(d.e2e, if k == 0 { e2e_code::INITIAL } else { e2e_code::OK });
        }
        let mut f = encode_steering(&s, &mut prot, &cfg).expect("encodes");
        f.data[3] ^= 0x10;
        assert_eq!(decode_steering(payload(&f), &mut rx, 0).e2e, e2e_code::WRONG_CRC);

        let ocfg = MessageConfig::default_for(MessageKind::Observation);
        let mut oprot = Protector::new(ocfg.data_ids());
        let mut orx = Receiver::new(ocfg.receiver(64));
        let mut o = ObservationMsg { sim_step: 42, layout: 1, count: 3, episode_start: 1, ..ObservationMsg::default() };
        o.features[..3].copy_from_slice(&[1.5, -2.25, 100.0]);
        let f = encode_observation(&o, &mut oprot, &ocfg).expect("encodes");
        assert_eq!(f.len, 64);
        let (d, _) = decode_observation(payload(&f), &mut orx, 0);
        assert_eq!((d.sim_step, d.count, d.episode_start, d.terminal), (42, 3, 1, 0));
        assert_eq!(&d.features[..3], &[1.5, -2.25, 100.0]);
        o.features[0] = f32::NAN;
        assert!(encode_observation(&o, &mut oprot, &ocfg).is_err());
    }
}
