//! `docs/hugdrl.dbc` against the Rust codec: frames emitted by firmware-core
//! (edge values and a seeded random sweep over every field's range) are
//! decoded by cantools (from PyPI; the README test command installs it), and
//! every signal must match the physical value the Rust side encoded.

use firmware_core::authority::{Authority, Faults};
use firmware_core::e2e::Protector;
use firmware_core::wire::{
    ClassicFrame, FdFrame, FdFrameBuf, Frame, GuidanceRepr, ObservationRepr, PolicyFaults, PolicyStatusRepr,
    SteeringRepr, UpdateResult, UpdateStatus, GUIDANCE, MAX_FEATURES, OBSERVATION, POLICY_STATUS, STEERING,
};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    /// Integer in lo..=hi.
    fn int(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % (hi - lo + 1) as u64) as i64
    }
}

fn record(out: &mut String, id: u16, data: &[u8], expect: &[(String, f64)]) {
    let hex: String = data.iter().map(|b| format!("{b:02x}")).collect();
    let fields: Vec<String> = expect.iter().map(|(k, v)| format!("\"{k}\": {v:?}")).collect();
    writeln!(out, "{{\"id\": {id}, \"data\": \"{hex}\", \"expect\": {{{}}}}}", fields.join(", ")).unwrap();
}

fn e2e_fields(prefix: &str, data: &[u8]) -> Vec<(String, f64)> {
    vec![(format!("{prefix}Crc"), f64::from(data[0])), (format!("{prefix}Counter"), f64::from(data[1] & 0x0F))]
}

fn b(x: bool) -> f64 {
    f64::from(u8::from(x))
}

fn frames() -> String {
    let mut out = String::new();
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);

    let mut p = Protector::new(STEERING.data_ids);
    for k in 0..300 {
        let (angle, rate) = match k {
            0 => (-7800, -30_000),
            1 => (7800, 30_000),
            2 => (0, 0),
            _ => (rng.int(-7800, 7800), rng.int(-30_000, 30_000)),
        };
        let r = SteeringRepr {
            angle_deg: angle as f32 * 0.1,
            rate_dps: rate as f32 * 0.1,
            angle_valid: rng.next() & 1 == 1,
            rate_valid: rng.next() & 1 == 1,
        };
        let f: ClassicFrame = r.to_frame(&mut p).unwrap();
        let back = SteeringRepr::from_frame(&f).unwrap();
        let mut e = e2e_fields("Steering", f.data());
        e.extend([
            ("SteeringAngleValid".into(), b(back.angle_valid)),
            ("SteeringRateValid".into(), b(back.rate_valid)),
            ("SteeringAngle".into(), f64::from(back.angle_deg)),
            ("SteeringRate".into(), f64::from(back.rate_dps)),
        ]);
        record(&mut out, STEERING.id, f.data(), &e);
    }

    let mut p = Protector::new(GUIDANCE.data_ids);
    for k in 0..300 {
        let (applied, agent) = match k {
            0 => (-1350, 1350),
            1 => (1350, -1350),
            _ => (rng.int(-1350, 1350), rng.int(-1350, 1350)),
        };
        let r = GuidanceRepr {
            applied_angle_deg: applied as f32 * 0.1,
            agent_angle_deg: agent as f32 * 0.1,
            intervention: rng.next() & 1 == 1,
            authority: Authority::from_code(rng.int(0, 2) as u8).unwrap(),
            transferring: rng.next() & 1 == 1,
            faults: Faults::from_bits(rng.int(0, 63) as u8).unwrap(),
            step: rng.int(0, 255) as u8,
        };
        let f: ClassicFrame = r.to_frame(&mut p).unwrap();
        let mut e = e2e_fields("Guidance", f.data());
        e.extend([
            ("Intervention".into(), b(r.intervention)),
            ("Authority".into(), f64::from(r.authority.code())),
            ("Transferring".into(), b(r.transferring)),
            ("AppliedAngle".into(), f64::from(r.applied_angle_deg)),
            ("AgentAngle".into(), f64::from(r.agent_angle_deg)),
            ("Faults".into(), f64::from(r.faults.bits())),
            ("ControlStep".into(), f64::from(r.step)),
        ]);
        record(&mut out, GUIDANCE.id, f.data(), &e);
    }

    let mut p = Protector::new(OBSERVATION.data_ids);
    for k in 0..200 {
        let n = if k == 0 { MAX_FEATURES } else { rng.int(0, MAX_FEATURES as i64) as usize };
        let feats: Vec<f32> = (0..n)
            .map(|j| match (k, j) {
                (0, 0) => -128.0,
                (0, 1) => 32767.0 / 256.0,
                _ => rng.int(-32768, 32767) as f32 / 256.0,
            })
            .collect();
        let mut r = ObservationRepr::new(rng.int(0, 255) as u8, rng.next() as u32, &feats).unwrap();
        r.episode_start = rng.next() & 1 == 1;
        r.terminal = rng.next() & 1 == 1;
        let f: FdFrameBuf = r.to_frame(&mut p).unwrap();
        let mut e = e2e_fields("Observation", f.data());
        e.extend([
            ("EpisodeStart".into(), b(r.episode_start)),
            ("Terminal".into(), b(r.terminal)),
            ("Layout".into(), f64::from(r.layout)),
            ("FeatureCount".into(), n as f64),
            ("SimStep".into(), f64::from(r.step)),
        ]);
        for j in 0..MAX_FEATURES {
            e.push((format!("Feature_{j}"), f64::from(r.features().get(j).copied().unwrap_or(0.0))));
        }
        record(&mut out, OBSERVATION.id, f.data(), &e);
    }

    let mut p = Protector::new(POLICY_STATUS.data_ids);
    for _ in 0..200 {
        let r = PolicyStatusRepr {
            loaded: rng.next() & 1 == 1,
            weights_id: rng.next() as u32,
            format_version: rng.next() as u16,
            weights_crc: rng.next() as u32,
            inference_time_us: rng.next() as u16,
            faults: PolicyFaults::from_bits(rng.int(0, 15) as u8).unwrap(),
            update: UpdateStatus {
                result: UpdateResult::from_code(rng.int(0, 6) as u8).unwrap(),
                events: rng.int(0, 15) as u8,
            },
        };
        let f: FdFrameBuf = r.to_frame(&mut p).unwrap();
        let mut e = e2e_fields("PolicyStatus", f.data());
        e.extend([
            ("PolicyLoaded".into(), b(r.loaded)),
            ("WeightsId".into(), f64::from(r.weights_id)),
            ("FormatVersion".into(), f64::from(r.format_version)),
            ("WeightsCrc".into(), f64::from(r.weights_crc)),
            ("InferenceTime".into(), f64::from(r.inference_time_us)),
            ("PolicyFaults".into(), f64::from(r.faults.bits())),
            ("UpdateResult".into(), f64::from(r.update.result as u8)),
            ("UpdateEvents".into(), f64::from(r.update.events)),
        ]);
        record(&mut out, POLICY_STATUS.id, f.data(), &e);
    }
    out
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

#[test]
fn cantools_decodes_what_rust_emits() {
    let dir = repo().join("target").join("dbc-check");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("frames.jsonl");
    std::fs::write(&path, frames()).unwrap();
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(&python)
        .arg(repo().join("tests/scripts/check_dbc.py"))
        .arg(repo().join("docs/hugdrl.dbc"))
        .arg(&path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e} (the README test command installs python3 and cantools)"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "cantools check failed (is cantools installed? `python3 -m pip install cantools`)\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains(" 0 mismatches"), "{stdout}");
    println!("{stdout}");
}

#[test]
fn the_dbc_lists_every_message_with_its_id_and_length() {
    let dbc = std::fs::read_to_string(repo().join("docs/hugdrl.dbc")).unwrap();
    for spec in firmware_core::wire::MESSAGES {
        let line = format!("BO_ {} {}: {} ", spec.id, spec.message.name(), spec.len);
        assert!(dbc.contains(&line), "missing `{line}`");
    }
    // FD messages are marked as such.
    for spec in [&OBSERVATION, &POLICY_STATUS] {
        assert!(dbc.contains(&format!("BA_ \"VFrameFormat\" BO_ {} 14;", spec.id)));
    }
    let _ = <FdFrameBuf as FdFrame>::new(OBSERVATION.can_id(), &[0; 64]).unwrap();
}
