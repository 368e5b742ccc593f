//! Calls every public entry point of firmware-core with opaque inputs.

use core::hint::black_box;
use firmware_core::authority::{Authority, AuthoritySwitch, Faults, SwitchConfig};
use firmware_core::boot::{self, BootRecord, RecordCopy, RecordStore, RECORD_LEN};
use firmware_core::control::ControlCore;
use firmware_core::crc::{crc32, crc8_h2f, Crc32, Crc8H2f};
use firmware_core::detector::{AngleRule, DetectorConfig, HandwheelSample, InterventionDetector};
use firmware_core::diag::Endpoint;
use firmware_core::e2e::{compute_crc, protect_with_counter, verify, DataIdList, Protector, Receiver};
use firmware_core::ed25519::{self, Ed25519Verifier};
use firmware_core::isotp::{self, IsoTpConfig, Pci, RxEvent, StMin, TxStep};
use firmware_core::slcan::{self, CanFrame, LineReader, Pushed};
use firmware_core::uds::{Slot, SlotStore, StoreError, UdsConfig, UdsServer};
use firmware_core::units;
use firmware_core::wire::{
    self, classic_payload, fd_dlc, fd_payload, raw_id, ClassicFrame, FdFrame, FdFrameBuf, Frame, Guidance,
    GuidanceRepr, Message, Observation, ObservationRepr, PolicyFaults, PolicyStatus, PolicyStatusRepr, Steering,
    SteeringRepr, MESSAGES,
};

/// Opaque input bytes: 64 bytes of frame data and the floats below.
static BYTES: [u8; 64] = [
    0x3C, 0x11, 0x85, 0xFF, 0xE8, 0x03, 0x00, 0x00, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, 0xFF, 0xFE, 0x80,
    0x7F, 0x00, 0x10, 0x20, 0x30, 0x40, 0x50, 0x60, 0x70, 0x80, 0x90, 0xA0, 0xB0, 0xC0, 0xD0, 0xE0, 0xF0, 0x0F, 0x1E,
    0x2D, 0x3C, 0x4B, 0x5A, 0x69, 0x78, 0x87, 0x96, 0xA5, 0xB4, 0xC3, 0xD2, 0xE1, 0xF0, 0x00, 0x00, 0x00, 0x00, 0x11,
    0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88,
];
static FLOATS: [f32; 8] = [0.0, -12.3, 450.0, f32::NAN, f32::INFINITY, 0.75, -1.0e30, 1.0e-30];

struct Mix(u32);

impl Mix {
    fn add(&mut self, v: u32) {
        self.0 = self.0.rotate_left(5) ^ black_box(v);
    }
    fn flag(&mut self, b: bool) {
        self.add(u32::from(b));
    }
    fn f(&mut self, x: f32) {
        self.add(x.to_bits());
    }
}

// Arrays, not slices: the contents are opaque but the lengths are known, so
// the exercise's own constant indexing has no bounds check to leave a panic.
fn bytes() -> &'static [u8; 64] {
    black_box(&BYTES)
}

fn floats() -> &'static [f32; 8] {
    black_box(&FLOATS)
}

/// Runs everything; the result depends on every call.
pub fn all() -> u32 {
    let mut m = Mix(0);
    units_and_crc(&mut m);
    e2e(&mut m);
    frames(&mut m);
    control(&mut m);
    policy(&mut m);
    iso_tp(&mut m);
    uds(&mut m);
    boot_record(&mut m);
    signature(&mut m);
    endpoint(&mut m);
    serial(&mut m);
    #[cfg(feature = "canary")]
    {
        // A reachable bounds-check panic: the proof's link must fail.
        let v: &[u8] = black_box(&BYTES[..]);
        m.add(u32::from(v[usize::from(v[0])]));
    }
    m.0
}

fn units_and_crc(m: &mut Mix) {
    for &x in floats() {
        m.f(units::alpha_from_angle_deg(x));
        m.f(units::alpha_from_angle_deg_saturating(x).unwrap_or(-1.0));
        m.f(units::angle_deg_from_alpha(x));
        m.f(units::alpha_rate_from_dps(x));
        m.f(units::clamp_finite(x, black_box(0.0), black_box(1.0)));
        m.f(units::clamp_finite(x, black_box(1.0), black_box(0.0)));
        let us = units::us_from_s(x);
        m.add(us as u32);
        m.add(units::s_from_us(us).to_bits() as u32);
    }
    let b = bytes();
    m.add(u32::from(crc8_h2f(b)));
    let b = &b[..];
    m.add(u32::from(Crc8H2f::default().update(b).update(b).finish()));
    m.add(crc32(b));
    m.add(Crc32::default().update(b).finish());
}

fn e2e(m: &mut Mix) {
    let ids = DataIdList::sequential(black_box(0x10));
    m.add(u32::from(ids.for_counter(black_box(200))));
    let b = bytes();
    m.add(u32::from(compute_crc(b, &ids).unwrap_or(0)));
    let mut buf = [0_u8; 64];
    let n = usize::from(black_box(b[0])) % 65;
    buf[..n].copy_from_slice(&b[..n]);
    let mut p = Protector::new(ids);
    p.set_next_counter(black_box(17));
    m.add(u32::from(p.next_counter()));
    m.add(u32::from(p.protect(&mut buf[..n]).unwrap_or(99)));
    m.flag(protect_with_counter(&mut buf[..n], &ids, black_box(3)).is_ok());
    m.add(u32::from(verify(&buf[..n], &ids, black_box(8)).unwrap_or(0xEE)));
    for spec in MESSAGES {
        let mut rx = Receiver::new(spec.receiver_config());
        for k in 0..(black_box(40_usize)) {
            let off = k % 16;
            let frame = if k % 7 == 3 { None } else { b.get(off..off + spec.len.min(48)) };
            let s = rx.check(frame);
            m.flag(s.is_usable());
        }
        rx.reset();
        m.add(rx.stats().ok ^ rx.stats().no_new_data ^ rx.stats().timeouts);
        m.add(u32::from(rx.last_counter().unwrap_or(16)));
        m.add(rx.config().length as u32);
        m.add(raw_id(spec.can_id()));
        m.add(u32::from(spec.message.name().len() as u8));
        m.add(spec.message.spec().period_us);
    }
}

fn frames(m: &mut Mix) {
    let b = bytes();
    let len8 = usize::from(black_box(b[1]) & 0x0F).min(8);
    let Some(id) = wire::StandardId::new(black_box(0x0C1)) else { return };
    let classic = <ClassicFrame as Frame>::new(id, &b[..len8]);
    let remote = ClassicFrame::new_remote(id, len8);
    let fd = <FdFrameBuf as FdFrame>::new(id, &b[..usize::from(b[2] & 0x3F)]).map(|f| f.with_brs(true));
    m.add(u32::from(fd_dlc(usize::from(b[3])).unwrap_or(0xF0)));

    // Every message: view accessors, parse, emit, to_frame, from_frame.
    if let Some(f) = classic.as_ref().or(remote.as_ref()) {
        m.flag(f.is_extended() || f.is_remote_frame());
        m.add(f.dlc() as u32);
        m.add(raw_id(f.id()));
        m.flag(classic_payload(&wire::STEERING, f).is_ok());
        m.flag(SteeringRepr::from_frame(f).is_ok());
        m.flag(GuidanceRepr::from_frame(f).is_ok());
    }
    if let Some(f) = fd.as_ref() {
        m.flag(f.is_brs() ^ f.is_esi());
        m.add(raw_id(f.id()));
        m.flag(fd_payload(&wire::OBSERVATION, f).is_ok());
        m.flag(ObservationRepr::from_frame(f).is_ok());
        m.flag(PolicyStatusRepr::from_frame(f).is_ok());
    }

    let v = Steering::new_unchecked(&b[..8]);
    m.add(u32::from(v.crc() ^ v.counter()) ^ u32::from(v.raw_angle() as u16) ^ u32::from(v.raw_rate() as u16));
    m.flag(v.angle_valid() ^ v.rate_valid());
    m.flag(Steering::new_checked(&b[..len8]).is_ok());
    let steering = SteeringRepr::parse(&v).unwrap_or(SteeringRepr {
        angle_deg: floats()[1],
        rate_dps: floats()[2],
        angle_valid: true,
        rate_valid: false,
    });
    let mut out = [0_u8; 64];
    let mut sv = Steering::new_unchecked(&mut out[..8]);
    m.flag(steering.emit(&mut sv).is_ok());
    sv.set_raw_angle(black_box(-5));
    sv.set_raw_rate(black_box(7));
    m.add(u32::from(sv.into_inner()[2]));
    let mut p = Protector::new(wire::STEERING.data_ids);
    m.flag(steering.to_frame::<ClassicFrame>(&mut p).is_ok());
    let bad = SteeringRepr { angle_deg: floats()[3], ..steering };
    m.flag(bad.to_frame::<ClassicFrame>(&mut p).is_ok());

    let g = Guidance::new_unchecked(&b[..8]);
    m.add(
        u32::from(g.counter() ^ g.raw_faults() ^ g.step()) ^ u32::from(g.raw_applied() as u16 ^ g.raw_agent() as u16),
    );
    m.flag(Guidance::new_checked(&b[..len8]).is_ok());
    if let Ok(r) = GuidanceRepr::parse(&g) {
        m.flag(r.emit(&mut Guidance::new_unchecked(&mut out[..8])).is_ok());
        m.flag(r.to_frame::<ClassicFrame>(&mut Protector::new(wire::GUIDANCE.data_ids)).is_ok());
    }

    let o = Observation::new_unchecked(&b[..]);
    m.add(u32::from(o.counter() ^ o.layout() ^ o.raw_count()) ^ o.step() ^ u32::from(o.raw_feature(3) as u16));
    m.flag(Observation::new_checked(&b[..usize::from(b[2]).min(64)]).is_ok());
    if let Ok(r) = ObservationRepr::parse(&o) {
        m.add(r.features().len() as u32);
    }
    let n = usize::from(black_box(b[9]) % 32);
    let feats = [floats()[5]; 32];
    if let Ok(mut r) = ObservationRepr::new(b[2], u32::from(b[3]), &feats[..n]) {
        r.episode_start = true;
        m.flag(r.emit(&mut Observation::new_unchecked(&mut out[..])).is_ok());
        m.flag(r.to_frame::<FdFrameBuf>(&mut Protector::new(wire::OBSERVATION.data_ids)).is_ok());
    }

    let s = PolicyStatus::new_unchecked(&b[..16]);
    m.add(s.weights_id() ^ u32::from(s.format_version()) ^ s.weights_crc() ^ u32::from(s.inference_time_us()));
    m.add(u32::from(s.counter()));
    m.flag(PolicyStatus::new_checked(&b[..len8]).is_ok());
    let faults = PolicyFaults::from_bits(b[4] & 0x0F).unwrap_or(PolicyFaults::NONE) | PolicyFaults::OVERRUN;
    m.flag(faults.contains(PolicyFaults::NO_POLICY));
    let r = PolicyStatusRepr::parse(&s).unwrap_or(PolicyStatusRepr {
        loaded: true,
        weights_id: 1,
        format_version: 1,
        weights_crc: 2,
        inference_time_us: 3,
        faults,
        update: wire::UpdateStatus::from_byte(b[7]).unwrap_or(wire::UpdateStatus::NONE),
    });
    m.flag(r.emit(&mut PolicyStatus::new_unchecked(&mut out[..16])).is_ok());
    m.flag(r.to_frame::<FdFrameBuf>(&mut Protector::new(wire::POLICY_STATUS.data_ids)).is_ok());
    m.add(u32::from(Message::PolicyStatus.name().len() as u8));
}

fn control(m: &mut Mix) {
    let f = floats();
    let b = bytes();
    let rule = if b[0] & 1 == 0 { Some(AngleRule::default()) } else { None };
    let dcfg = DetectorConfig { angle_rule: rule, activate_rate_dps: f[5] * 200.0, ..DetectorConfig::PAPER };
    m.flag(dcfg.validate().is_ok());
    m.f(DetectorConfig::rate_dps_from_paper(f[5], f[1]));
    let scfg = SwitchConfig { transfer_rate_limit_dps: Some(f[2]), ..SwitchConfig::PAPER };
    m.flag(scfg.validate().is_ok());

    if let Ok(mut d) = InterventionDetector::<16>::new(dcfg) {
        for (k, &byte) in b.iter().enumerate() {
            let t = (k as u64) * u64::from(byte);
            let det = d.update(HandwheelSample { timestamp_us: t, angle_deg: f[k % 8] }, Some(f[(k + 3) % 8]));
            m.flag(det.intervention);
            m.f(det.rate_dps.unwrap_or(0.0));
            m.flag(det.event.is_some() ^ det.rejected.is_some() ^ det.gap_reset);
        }
        m.flag(d.manual_release(black_box(5)).is_some());
        m.flag(d.is_active());
        m.add(d.stats().samples);
        m.f(d.last_sample().map_or(0.0, |s| s.angle_deg));
        m.f(d.config().release_rate_dps);
        d.reset();
    }

    if let Ok(mut s) = AuthoritySwitch::new(scfg) {
        for (k, &byte) in b.iter().enumerate() {
            let t = (k as u64) * 10_000 + u64::from(byte);
            m.flag(s.human_sample(t, f[k % 8]).is_ok());
            m.flag(s.agent_command(t, f[(k + 5) % 8]).is_ok());
            if byte & 4 != 0 {
                s.human_input_fault();
            }
            let out = s.step(t, byte & 1 != 0);
            m.f(out.alpha);
            m.f(out.angle_deg);
            m.add(u32::from(out.authority.code()) ^ u32::from(out.faults.bits()));
            m.flag(out.transferring ^ out.intervention);
            let g = GuidanceRepr::from_output(&out, Faults::POLICY_FAULT, byte);
            m.flag(g.to_frame::<ClassicFrame>(&mut Protector::new(wire::GUIDANCE.data_ids)).is_ok());
        }
        m.f(s.agent_alpha().unwrap_or(0.0));
        m.add(u32::from(s.authority().code()));
        m.f(s.config().alpha_high);
    }
    m.add(u32::from(Authority::from_code(b[5] & 3).map_or(9, Authority::code)));
    let faults = Faults::from_bits(b[6]).unwrap_or(Faults::NONE) | Faults::AGENT_STALE;
    m.flag(faults.contains(Faults::ALL) || faults.is_empty());

    if let Ok(mut c) = ControlCore::<16>::new(dcfg, scfg) {
        for (k, &byte) in b.iter().enumerate() {
            let t = (k as u64) * 20_000;
            let det = c.on_steering(HandwheelSample { timestamp_us: t, angle_deg: f[k % 8] * f32::from(byte) });
            m.flag(det.intervention);
            m.flag(c.on_agent(t, f[(k + 1) % 8]).is_ok());
            if byte == 0x80 {
                c.on_steering_fault();
                m.flag(c.manual_release(t).is_some());
            }
            m.f(c.step(t).alpha);
        }
        m.flag(c.detector().is_active());
        m.add(u32::from(c.switch().authority().code()));
    }
}

/// Opaque blob bytes: a small valid model is not needed to prove the
/// validation and inference paths panic-free; the bytes below reach the
/// parser, and `infer`/`infer_quantized` and the prepared plan run on
/// whatever validates.
static BLOB: [u8; 96] = [0; 96];

fn policy(m: &mut Mix) {
    use firmware_core::policy::quant;
    use firmware_core::policy::{Policy, Scratch};
    let b = black_box(&BLOB);
    let f = floats();
    let bytes = bytes();
    let mut blob = [0_u8; 96];
    blob.copy_from_slice(b);
    blob[..64].copy_from_slice(&bytes[..]);
    let n = usize::from(bytes[7]) % 97;
    match Policy::<64>::from_bytes(&blob[..n]) {
        Ok(p) => {
            let mut s = Scratch::<64>::new();
            m.add(p.input_len() as u32 ^ p.macs() as u32 ^ p.blob_crc() ^ p.provenance().weights_id);
            if let Ok(r) = p.infer(&f[..], &mut s) {
                m.f(r.alpha);
            }
            let mut q = [0_i8; 8];
            m.flag(p.quantize_input(&f[..], &mut q).is_ok());
            m.f(p.infer_quantized(&q, &mut s).angle_deg);
            m.add(p.model().layers.len() as u32 ^ p.kind() as u32);
            // The prepared plan: preparation and both of its kernels' paths.
            let mut prep = p.prepare(&mut s);
            m.flag(prep.is_prepared());
            if let Ok(r) = prep.infer(&f[..]) {
                m.f(r.alpha);
            }
            if let Ok(r) = prep.infer_with(&f[..], firmware_core::policy::Kernel::Portable) {
                m.f(r.angle_deg);
            }
        }
        Err(e) => m.flag(matches!(e, firmware_core::policy::BlobError::Crc { .. })),
    }
    for &x in f {
        let (mq, sh) = quant::quantize_multiplier(f64::from(x));
        m.add(mq as u32 ^ sh as u32);
        m.add(quant::multiply_by_quantized_multiplier(i32::from(bytes[3]) * 1000, mq, sh) as u32);
        m.flag(quant::valid_multiplier(mq, sh));
    }
    m.add(quant::rounding_divide_by_pot(i32::from(bytes[9]) - 128, u32::from(bytes[10] % 40)) as u32);
    m.add(quant::saturating_rounding_doubling_high_mul(i32::from(bytes[11]) << 24, i32::from(bytes[12]) << 23) as u32);
}

fn iso_tp(m: &mut Mix) {
    let b = bytes();
    let cfg = IsoTpConfig {
        tx_dl: black_box(64),
        block_size: black_box(b[2]) & 7,
        st_min: StMin::from_us(u32::from(black_box(b[3]))),
        ..IsoTpConfig::CLASSIC
    };
    m.flag(cfg.validate().is_ok());
    m.add(StMin(black_box(b[4])).as_us());
    let mut rx = isotp::Receiver::<512>::new(cfg);
    for k in 0..black_box(48_usize) {
        let off = k % 16;
        let frame = b.get(off..off + usize::from(b[k % 64] & 63)).unwrap_or(&[]);
        m.flag(Pci::parse(frame).is_ok());
        let step = rx.on_frame(k as u64, frame);
        m.flag(step.event == RxEvent::Complete || step.interrupted);
        m.add(step.send.map_or(0, |f| u32::from(f.data().first().copied().unwrap_or(0))));
        m.flag(rx.poll(k as u64 * 100_000).is_some());
        m.add(rx.message().len() as u32);
        m.flag(rx.busy());
    }
    let msg = b.get(..usize::from(black_box(b[5]) & 63)).unwrap_or(&[]);
    if let Ok(mut tx) = isotp::Sender::new(cfg, msg) {
        for k in 0..black_box(16_u64) {
            match tx.poll(k * 1000) {
                TxStep::Send(f) => {
                    m.add(u32::from(f.data().first().copied().unwrap_or(0)));
                    tx.confirm(black_box(k * 1000 + 700));
                }
                TxStep::AwaitFlowControl { until_us } | TxStep::Sleep { until_us } => m.add(until_us as u32),
                TxStep::Done => m.add(1),
                TxStep::Failed(_) => m.add(2),
            }
            m.flag(tx.on_flow_control(k * 1000, b.get(k as usize..k as usize + 3).unwrap_or(&[])).is_ok());
            m.add(tx.sent() as u32);
        }
    }
}

/// Two slots in RAM.
struct Slots([[u8; 256]; 2]);

impl Slots {
    fn slot(&mut self, slot: Slot) -> &mut [u8; 256] {
        let [a, b] = &mut self.0;
        match slot {
            Slot::A => a,
            Slot::B => b,
        }
    }
}

impl SlotStore for Slots {
    fn capacity(&self) -> usize {
        256
    }
    fn erase(&mut self, slot: Slot) -> Result<(), StoreError> {
        self.slot(slot).fill(0xFF);
        Ok(())
    }
    fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), StoreError> {
        let dst = self.slot(slot).get_mut(offset..).ok_or(StoreError)?;
        if data.len() > dst.len() {
            return Err(StoreError);
        }
        for (d, s) in dst.iter_mut().zip(data) {
            *d = *s;
        }
        Ok(())
    }
    fn read(&self, slot: Slot) -> &[u8] {
        let [a, b] = &self.0;
        match slot {
            Slot::A => a,
            Slot::B => b,
        }
    }
}

fn uds(m: &mut Mix) {
    let b = bytes();
    let key: [u8; 32] = black_box(*BYTES.first_chunk().unwrap_or(&[0; 32]));
    let mut s: UdsServer<Slots, Ed25519Verifier, 512> =
        UdsServer::new(UdsConfig::DEFAULT, Slots([[0; 256]; 2]), Ed25519Verifier::new(key), black_box(Slot::A));
    for k in 0..black_box(64_usize) {
        let off = k % 32;
        let req = b.get(off..off + usize::from(b[k % 64] & 31)).unwrap_or(&[]);
        let r = s.handle(k as u64 * 1000, req, black_box(k as u32));
        m.add(r.map_or(0, |r| u32::from(r.nrc().unwrap_or(0)) ^ r.data().len() as u32));
        s.poll(k as u64 * 1_000_000);
        m.add(s.take_activation().map_or(7, |(_, len)| len as u32));
    }
    m.flag(s.active() == Slot::B);
    m.add(s.stats.negative ^ s.stats.activations);
    m.flag(s.store().read(Slot::A).len() == 256);
}

/// Two record copies in RAM.
struct Records([[u8; RECORD_LEN]; 2]);

impl RecordStore for Records {
    fn read_copy(&self, copy: RecordCopy) -> &[u8] {
        let [a, b] = &self.0;
        match copy {
            RecordCopy::First => a,
            RecordCopy::Second => b,
        }
    }
    fn write_copy(&mut self, copy: RecordCopy, record: &[u8; RECORD_LEN]) -> Result<(), StoreError> {
        let [a, b] = &mut self.0;
        *match copy {
            RecordCopy::First => a,
            RecordCopy::Second => b,
        } = *record;
        Ok(())
    }
}

fn boot_record(m: &mut Mix) {
    let b = bytes();
    let key: [u8; 32] = black_box(*b.first_chunk().unwrap_or(&[0; 32]));
    let first: [u8; RECORD_LEN] = black_box(*b.first_chunk().unwrap_or(&[0; RECORD_LEN]));
    let second: [u8; RECORD_LEN] = black_box(*b.last_chunk().unwrap_or(&[0; RECORD_LEN]));
    let mut records = Records([first, second]);
    m.add(BootRecord::parse(b).map_or(1, |r| r.sequence ^ r.blob_len));
    let slot = if b[8] & 1 == 0 { Slot::A } else { Slot::B };
    m.add(boot::record_activation(&mut records, slot, usize::from(b[9]), u32::from(b[10])).map_or(3, |r| r.sequence));
    let mut slots = Slots([[0; 256]; 2]);
    for (k, chunk) in b.chunks(16).enumerate() {
        m.flag(slots.write(slot, k * 16, chunk).is_ok());
    }
    let choice = boot::choose::<_, _, _, 512>(&slots, &records, &Ed25519Verifier::new(key));
    m.add(choice.drive.map_or(5, |r| r.blob_crc));
    m.add(choice.blob(&slots).map_or(0, |s| s.len() as u32));
    m.flag(choice.refused.iter().flatten().count() == 1);
    m.add(u32::from(BootRecord { sequence: 1, slot, blob_len: 2, blob_crc: 3 }.emit()[b[11] as usize % RECORD_LEN]));
}

fn signature(m: &mut Mix) {
    let b = bytes();
    let key: [u8; 32] = black_box(*b.first_chunk().unwrap_or(&[0; 32]));
    let n = usize::from(b[3]);
    m.flag(ed25519::verify(&key, b.get(..n).unwrap_or(&[]), b));
}

fn endpoint(m: &mut Mix) {
    let b = bytes();
    let key: [u8; 32] = black_box(*b.first_chunk().unwrap_or(&[0; 32]));
    let server =
        UdsServer::new(UdsConfig::DEFAULT, Slots([[0; 256]; 2]), Ed25519Verifier::new(key), black_box(Slot::A));
    let mut e: Endpoint<Slots, Ed25519Verifier, 512, 300> = Endpoint::new(black_box(IsoTpConfig::CLASSIC), server);
    for k in 0..black_box(64_usize) {
        let off = k % 32;
        let frame = b.get(off..off + usize::from(b[k % 64] & 15)).unwrap_or(&[]);
        for f in e.on_frame(k as u64 * 1000, frame, black_box(k as u32)) {
            m.add(f.data().len() as u32);
        }
        e.poll(k as u64 * 1_000_000);
        m.flag(e.server.take_reset());
    }
    m.add(e.transport_errors);
}

fn serial(m: &mut Mix) {
    let b = bytes();
    let mut r = LineReader::new();
    let mut out = [0_u8; slcan::MAX_LINE + 1];
    for &byte in b.iter().chain(b.iter()) {
        if r.push(byte) == Pushed::Line {
            if let Ok(slcan::Line::Frame(f, _)) = slcan::parse(r.line()) {
                m.add(slcan::emit(&f, &mut out).map_or(0, |n| n as u32));
            }
        }
    }
    m.add(slcan::parse(b).map_or(1, |_| 2));
    let n = usize::from(b[5] & 63);
    if let Some(f) = CanFrame::new(u32::from(b[6]), b[7] & 1 == 1, b.get(..n).unwrap_or(&[])) {
        m.add(slcan::emit(&f, &mut out).map_or(0, |n| n as u32));
    }
}
