//! Sessions and fine-tuning: a session recorded in-process with a simulated
//! participant is rebuilt from its CAN log exactly, fine-tunes
//! deterministically, and survives the defects of real logs.

use hugdrl_rl::checkpoint::load_checkpoint;
use hugdrl_rl::config::{training_reward, TrainConfig};
use hugdrl_rl::td3::Method;
use hugdrl_rl::train::Trainer;
use hugdrl_session::finetune::{finetune, rebuild, FinetuneConfig, LogInput};
use hugdrl_sim::human::{GuidanceMode, ParticipantParams, Proficiency, Qualification, SimulatedParticipant};
use hugdrl_sim::ObsKind;
use hugdrl_sim::SimConfig;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn tmp(name: &str) -> PathBuf {
    hugdrl_sim::io::scratch_dir(&format!("ft-{name}")).expect("scratch dir")
}

fn plan(seed: u64, episodes: u64, max_steps: u32) -> hugdrl_session::SessionPlan {
    hugdrl_session::SessionPlan { scenario: 0, seed, episodes, sim: sim(), max_steps }
}

fn sim() -> SimConfig {
    SimConfig { reward: training_reward(), ..SimConfig::default() }
}

/// A short base run, its blob, and a two-episode session.
fn fixture() -> &'static (PathBuf, PathBuf) {
    static F: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tmp("base");
        // The step budget, not the episode count, ends it (as a real base
        // run ends): the fine-tune must lift it for its online stage.
        let cfg = TrainConfig { max_steps: 300, episodes: 50, seed: 5, ..TrainConfig::default() };
        let mut t = Trainer::new(cfg, &candle_core::Device::Cpu).expect("trainer");
        t.set_checkpoint(dir.join("checkpoint.bin"));
        t.run(&mut |_| {}).expect("base run");
        let (blob, _) = hugdrl_rl::job::export(&t.float_policy(), &t.state, &dir.join("policy.hgdl")).expect("export");
        let person = SimulatedParticipant::new(
            ParticipantParams::draw(Proficiency::Proficient, Qualification::Qualified, 3),
            GuidanceMode::Continuous,
            3,
        );
        let session = dir.join("session");
        hugdrl_session::record(&session, &blob, person, &plan(9, 2, u32::MAX)).expect("session");
        (dir.join("checkpoint.bin"), session)
    })
}

fn config(out: &Path) -> FinetuneConfig {
    let (base, session) = fixture();
    FinetuneConfig {
        session: session.clone(),
        input: LogInput::default(),
        base: base.clone(),
        out: out.to_path_buf(),
        method: Method::HugDrl,
        updates_per_transition: 1,
        fresh_replay: false,
        online_episodes: 1,
        eval_episodes: 1,
        seed: 4,
    }
}

#[test]
fn rebuilt_states_equal_the_recorded_ones_step_by_step() {
    let (base, session) = fixture();
    let norm = load_checkpoint(base).expect("base").norm;
    let (m, eps, issues) = rebuild(session, &LogInput::default(), sim(), ObsKind::Compact, &norm).expect("rebuild");
    assert_eq!(eps.len(), 2);
    for (e, r) in m.episodes.iter().zip(&eps) {
        assert!(r.complete, "episode {} complete", e.index);
        assert_eq!(r.steps.len(), e.steps as usize);
        for (k, s) in r.steps.iter().enumerate() {
            assert_eq!(format!("{:016x}", s.state_hash), e.state_hashes[k], "episode {} step {k}", e.index);
        }
    }
    assert!(eps.iter().flat_map(|e| &e.steps).any(|s| s.human), "the participant intervened");
    assert_eq!(issues.intervention_mismatches, vec![], "I recomputed from the log equals GUIDANCE's I");
    assert_eq!((issues.crc_errors, issues.foreign, issues.skipped.len()), (0, 0, 0));
}

#[test]
fn the_same_log_and_seed_give_identical_weights() {
    let a = tmp("a");
    let b = tmp("b");
    let ra = finetune(&config(&a), &candle_core::Device::Cpu).expect("fine-tune a");
    let rb = finetune(&config(&b), &candle_core::Device::Cpu).expect("fine-tune b");
    assert_eq!(ra.blob, rb.blob, "identical blobs");
    assert_eq!(std::fs::read(a.join("checkpoint.bin")).ok(), std::fs::read(b.join("checkpoint.bin")).ok());
    for f in ["finetune.csv", "finetune.png", "lengths.png", "report.md", "policy.hgdl"] {
        assert!(a.join(f).exists(), "{f} written");
    }
    assert!(ra.transitions > 0);
    // The base run ended at its step budget (300); the online stage still
    // drives whole episodes (no crash is possible within one 50 ms step).
    let online: Vec<_> = ra.rows.iter().filter(|r| r.stage == "online").collect();
    assert!(!online.is_empty() && online.iter().all(|r| r.length > 1), "online episodes: {online:?}");
}

#[test]
fn defects_of_real_logs_are_handled_and_counted() {
    let (base, session) = fixture();
    let norm = load_checkpoint(base).expect("base").norm;
    let dir = tmp("defects");
    std::fs::copy(session.join("manifest.toml"), dir.join("manifest.toml")).expect("manifest");
    let text = std::fs::read_to_string(session.join("session.log")).expect("log");
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let m = hugdrl_session::Manifest::load(&session.join("manifest.toml")).expect("manifest");
    // A foreign id, a CAN XL frame, the logger's own drop notice, a blank
    // line and a line that is not UTF-8 (written below).
    lines.insert(5, "(1700000000.000500) vcan0 7DF#0201".into());
    lines.insert(6, "(1700000000.000600) vcan0 45123#81:00:12345678#11223344".into());
    lines.insert(7, "DROPCOUNT: dropped 3 CAN frames on 'vcan0' socket (total drops 3)".into());
    lines.insert(8, String::new());
    lines.insert(9, "NOT-UTF8".into());
    // A STEERING frame with a broken CRC (byte 0).
    let i = lines.iter().position(|l| l.contains(" 0C1#") && l.starts_with("(1700000000.5")).expect("steering line");
    let mut bad = lines[i].clone();
    let h = bad.find('#').expect("#") + 1;
    let flipped = if &bad[h..h + 2] == "00" { "01" } else { "00" };
    bad.replace_range(h..h + 2, flipped);
    lines[i] = bad;
    // A repeated STEERING frame and two lines out of order.
    let j = lines.iter().position(|l| l.contains(" 0C1#") && l.starts_with("(1700000001.0")).expect("line");
    lines.insert(j + 1, lines[j].clone());
    lines.swap(j + 3, j + 4);
    // The GUIDANCE of step 10 of episode 1 is lost.
    let e1 = &m.episodes[1];
    let t = e1.start_us + 11 * m.period_us();
    let tag = format!("({}.{:06}) vcan0 1A0#", t / 1_000_000, t % 1_000_000);
    let g = lines.iter().position(|l| l.starts_with(&tag)).expect("guidance line");
    lines.remove(g);
    // A truncated last line.
    let last = lines.pop().expect("last");
    let mut out = lines.join("\n");
    out.push('\n');
    out.push_str(&last[..last.len() / 2]);
    let out = out.replace("NOT-UTF8", "(1700000000.000700) vcan\u{FFFD}0 7DF#00").replace('\u{FFFD}', "\u{0}");
    let mut bytes = out.into_bytes();
    let nul = bytes.iter().position(|&b| b == 0).expect("marker");
    bytes[nul] = 0xFF;
    std::fs::write(dir.join("session.log"), bytes).expect("write");

    let (_, eps, issues) = rebuild(&dir, &LogInput::default(), sim(), ObsKind::Compact, &norm).expect("still rebuilds");
    assert_eq!(issues.foreign, 1);
    assert_eq!(issues.xl_frames, 1);
    assert_eq!(issues.log_drops, [(8, 3, "vcan0".to_string())]);
    assert_eq!(issues.blank_lines, 1);
    assert_eq!(issues.crc_errors, 1);
    assert_eq!(issues.repeated, 1);
    assert!(issues.out_of_order >= 1);
    assert_eq!(issues.skipped.len(), 2, "{:?}", issues.skipped);
    assert_eq!(issues.skipped[0], (10, "column 25: byte 0xFF after '(1700000000.000700) vcan' is not UTF-8".into()));
    assert_eq!(issues.missing_guidance.len(), 1);
    assert_eq!(issues.missing_guidance[0].0, 1);
    assert_eq!(issues.missing_guidance[0].1, 10);
    assert!(eps[0].complete);
    assert!(!eps[1].complete && eps[1].steps.len() == 10);
}

#[test]
fn manifest_values_that_cannot_work_are_refused_at_their_line() {
    let (base, session) = fixture();
    let norm = load_checkpoint(base).expect("base").norm;
    let text = std::fs::read_to_string(session.join("manifest.toml")).expect("manifest");
    let line_of = |key: &str| 1 + text.lines().position(|l| l.starts_with(key)).expect(key);
    let first_hash = text.lines().find(|l| l.starts_with("state_hashes")).expect("hashes").to_owned();
    for (key, from, to, want) in [
        ("control_hz", "control_hz = 20.0", "control_hz = 0.0", "control_hz = 0: control rate 0 Hz"),
        ("control_hz", "control_hz = 20.0", "control_hz = 30.0", "control_hz = 30: control rate 30 Hz"),
        (
            "steering_period_us",
            "steering_period_us = 10000",
            "steering_period_us = 0",
            "steering_period_us = 0: expected 1000 to",
        ),
        ("state_hashes", "state_hashes = [\"", "state_hashes = [\"zz", "state_hashes[0] = \"zz"),
    ] {
        let dir = tmp(&format!("manifest-{key}-{}", to.len()));
        std::fs::copy(session.join("session.log"), dir.join("session.log")).expect("log");
        let line = if key == "state_hashes" { first_hash.replacen(from, to, 1) } else { to.to_owned() };
        let bad = if key == "state_hashes" { text.replacen(&first_hash, &line, 1) } else { text.replacen(from, to, 1) };
        assert_ne!(bad, text, "{key}: nothing replaced");
        std::fs::write(dir.join("manifest.toml"), bad).expect("write");
        let e = rebuild(&dir, &LogInput::default(), sim(), ObsKind::Compact, &norm).expect_err(key).to_string();
        let at = format!("{}:{}: {want}", dir.join("manifest.toml").display(), line_of(key));
        assert!(e.starts_with(&at), "{e}\nwanted {at}");
    }
}

#[test]
fn a_base_checkpoint_that_did_not_drive_the_session_is_refused() {
    let (_, session) = fixture();
    let dir = tmp("otherbase");
    let cfg = TrainConfig { max_steps: 200, episodes: 50, seed: 6, ..TrainConfig::default() };
    let mut t = Trainer::new(cfg, &candle_core::Device::Cpu).expect("trainer");
    t.set_checkpoint(dir.join("checkpoint.bin"));
    t.run(&mut |_| {}).expect("another run");
    let cfg = FinetuneConfig { base: dir.join("checkpoint.bin"), ..config(&dir.join("out")) };
    let e = finetune(&cfg, &candle_core::Device::Cpu).expect_err("another run's networks").to_string();
    assert!(e.starts_with(&format!("--checkpoint {}: its weights id is 0x", cfg.base.display())), "{e}");
    assert!(e.contains(&format!("session {} was driven by the policy with weights id 0x", session.display())), "{e}");
    assert!(!dir.join("out").exists(), "nothing written");
}

#[test]
fn a_log_that_cannot_be_aligned_says_where() {
    let (base, session) = fixture();
    let norm = load_checkpoint(base).expect("base").norm;
    let dir = tmp("noalign");
    std::fs::copy(session.join("manifest.toml"), dir.join("manifest.toml")).expect("manifest");
    let text = std::fs::read_to_string(session.join("session.log")).expect("log");
    // Every GUIDANCE frame's CRC broken: none usable.
    let broken: Vec<String> = text
        .lines()
        .map(|l| match l.split_once(" 1A0#") {
            Some((head, data)) => {
                format!("{head} 1A0#{}{}", if data.starts_with("00") { "FF" } else { "00" }, &data[2..])
            }
            None => l.to_owned(),
        })
        .collect();
    std::fs::write(dir.join("session.log"), broken.join("\n") + "\n").expect("write");
    let e = rebuild(&dir, &LogInput::default(), sim(), ObsKind::Compact, &norm).expect_err("no usable GUIDANCE");
    let s = format!("{e:#}");
    assert!(s.contains("no step could be aligned") && s.contains("1700000000"), "{s}");
    // No GUIDANCE at all, and no policy to recompute the agent's commands.
    let kept: Vec<&str> = text.lines().filter(|l| !l.contains(" 1A0#")).collect();
    std::fs::write(dir.join("session.log"), kept.join("\n") + "\n").expect("write");
    let e = rebuild(&dir, &LogInput::default(), sim(), ObsKind::Compact, &norm).expect_err("no GUIDANCE at all");
    assert!(e.to_string().contains("no GUIDANCE frame (id 0x1A0)"), "{e}");
}

#[test]
fn a_live_wheel_over_shared_memory_drives_a_real_time_session() {
    use can_bridge::shm::{self, e2e_code, service, SteeringSample};
    let (base, _) = fixture();
    let blob = std::fs::read(base.with_file_name("policy.hgdl")).expect("blob");
    let prefix = format!("hugdrl-live-{}", std::process::id());
    let wheel = hugdrl_session::LiveWheel::new(&prefix).expect("subscribe");
    // A wheel on the bus, as can-bridge publishes it: 100 Hz, a slow sweep,
    // from before the session's first reading (the session waits for its
    // first sample) until the session has ended, however late either of
    // them runs on a loaded machine.
    let p2 = prefix.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = std::sync::Arc::clone(&stop);
    let feeder = std::thread::spawn(move || {
        let node = shm::node("test-wheel").expect("node");
        let publ = shm::open_pubsub::<SteeringSample>(&node, &shm::Names { prefix: p2 }.of(service::STEERING))
            .expect("service")
            .publisher_builder()
            .create()
            .expect("publisher");
        for i in 0_u32.. {
            if stop2.load(std::sync::atomic::Ordering::SeqCst) {
                break;
            }
            let bad = i % 50 == 7;
            let s = SteeringSample {
                angle_deg: (i as f32 * 0.5).min(40.0),
                angle_valid: 1,
                e2e: if bad { e2e_code::WRONG_CRC } else { e2e_code::OK },
                ..SteeringSample::default()
            };
            let _ = publ.send_copy(s);
            if i == 0 {
                let _ = ready_tx.send(());
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
    });
    ready_rx.recv().expect("the wheel publishes");
    let dir = tmp("live");
    let t0 = std::time::Instant::now();
    let m = hugdrl_session::record(&dir, &blob, wheel, &plan(2, 1, 30)).expect("live session");
    let took = t0.elapsed();
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    feeder.join().expect("feeder");
    assert_eq!(m.episodes[0].steps, 30);
    assert!(took >= std::time::Duration::from_millis(1400), "30 steps at 20 Hz run in real time: {took:?}");
    // The log carries the wheel's angles (0.5° steps), and the session rebuilds.
    let log = std::fs::read_to_string(dir.join("session.log")).expect("log");
    assert!(log.lines().filter(|l| l.contains(" 0C1#")).count() > 100);
    let norm = load_checkpoint(base).expect("base").norm;
    let (_, eps, issues) = rebuild(&dir, &LogInput::default(), sim(), ObsKind::Compact, &norm).expect("rebuild");
    assert_eq!(eps[0].steps.len(), 30);
    assert_eq!(issues.intervention_mismatches, vec![]);
}

/// A session re-driven by its own recorded wheel (`hugdrl session --human
/// log --wheel-log DIR`) reproduces it step for step; a plain candump file of
/// it re-drives its first episode; a log whose STEERING frames all fail E2E
/// is refused.
#[test]
fn a_replayed_wheel_log_re_drives_the_session_exactly() {
    let (base, session) = fixture();
    let blob = std::fs::read(base.with_file_name("policy.hgdl")).expect("blob");
    let recorded = hugdrl_session::Manifest::load(&session.join("manifest.toml")).expect("manifest");
    let ids = hugdrl_session::FrameIds::default();
    let hz = sim().control_hz;

    let dir = tmp("replayed");
    let wheel = hugdrl_session::LoggedWheel::open(session, ids.steering, hz).expect("wheel from the session");
    assert!(wheel.counts.0 > 100, "samples used: {:?}", wheel.counts);
    let again = hugdrl_session::record(&dir, &blob, wheel, &plan(9, 2, u32::MAX)).expect("replayed session");
    assert_eq!(again.episodes.len(), recorded.episodes.len());
    for (a, b) in again.episodes.iter().zip(&recorded.episodes) {
        assert_eq!((a.steps, &a.outcome, a.human), (b.steps, &b.outcome, b.human), "episode {}", a.index);
        assert_eq!(a.state_hashes, b.state_hashes, "episode {}: states differ", a.index);
        assert_eq!(a.reward.to_bits(), b.reward.to_bits());
    }
    // The replayed session's own log carries the same steering.
    let steer = |p: &Path| -> Vec<String> {
        std::fs::read_to_string(p)
            .expect("log")
            .lines()
            .filter(|l| l.contains(&format!(" vcan0 {:03X}#", ids.steering)))
            .map(str::to_owned)
            .collect()
    };
    assert_eq!(steer(&dir.join("session.log")), steer(&session.join("session.log")));

    // A plain candump file: one stream; its first episode is re-driven.
    let plain = tmp("plain").join("wheel.log");
    std::fs::copy(session.join("session.log"), &plain).expect("copy");
    let wheel = hugdrl_session::LoggedWheel::open(&plain, ids.steering, hz).expect("wheel from a file");
    let one = hugdrl_session::record(&tmp("plain-out"), &blob, wheel, &plan(9, 1, u32::MAX)).expect("plain session");
    assert_eq!(one.episodes[0].state_hashes, recorded.episodes[0].state_hashes);

    // Cut at its silences (the episodes are 1000 s apart): each stretch
    // re-drives its episode; a session directory keeps its manifest's.
    let mut wheel = hugdrl_session::LoggedWheel::open(&plain, ids.steering, hz).expect("wheel from a file");
    assert_eq!(wheel.cut_at_gaps(1_000_000).expect("a plain log"), 2);
    let cut = hugdrl_session::record(&tmp("cut-out"), &blob, wheel, &plan(9, 3, u32::MAX)).expect("cut session");
    for (a, b) in cut.episodes.iter().zip(&recorded.episodes) {
        assert_eq!(a.state_hashes, b.state_hashes, "episode {}", a.index);
    }
    assert!(!cut.episodes[2].human, "no third stretch, no human");
    let mut dir_wheel = hugdrl_session::LoggedWheel::open(session, ids.steering, hz).expect("wheel");
    assert!(dir_wheel.cut_at_gaps(1_000_000).is_err());

    // Every STEERING frame's CRC broken: nothing to steer with.
    let broken: String = std::fs::read_to_string(&plain)
        .expect("log")
        .lines()
        .map(|l| {
            if l.contains(&format!(" vcan0 {:03X}#", ids.steering)) {
                let (head, data) = l.rsplit_once('#').expect("frame");
                format!("{head}#{}{}\n", if data.starts_with("00") { "FF" } else { "00" }, &data[2..])
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    let bad = tmp("broken").join("wheel.log");
    std::fs::write(&bad, broken).expect("write");
    let err = hugdrl_session::LoggedWheel::open(&bad, ids.steering, hz).expect_err("refused").to_string();
    assert!(err.contains("passed the E2E check"), "{err}");
}

/// A car's log: the session's drive as a BLF written by python-can whose
/// handwheel angle is only in a VW-style `LWI_01` (magnitude, sign bit,
/// alive counter; no STEERING, OBSERVATION or GUIDANCE), among other
/// traffic and with one frame sent twice, rebuilds to the same transitions
/// as the session's own candump log and fine-tunes to the same weights.
#[test]
fn a_car_blf_with_the_angle_in_its_dbc_signal_gives_the_sessions_transitions() {
    use can_log::candump::{parse_line, CanId, LogFrame};
    use firmware_core::wire::steering::{Steering, SteeringRepr};
    use hugdrl_session::steering::SignalSteering;
    use hugdrl_session::SteeringSource;
    let (base, session) = fixture();
    let norm = load_checkpoint(base).expect("base").norm;
    let blob = std::fs::read(base.with_file_name("policy.hgdl")).expect("blob");
    let dir = tmp("car");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");

    let text = std::fs::read_to_string(session.join("session.log")).expect("log");
    let mut frames: Vec<(u64, u16, [u8; 8])> = Vec::new();
    for line in text.lines() {
        let r = parse_line(line).expect("a session line");
        let LogFrame::Data { id: CanId::Standard(0x0C1), data, .. } = &r.frame else { continue };
        let s = SteeringRepr::parse(&Steering::new_checked(&data[..]).expect("frame")).expect("STEERING");
        let t = hugdrl_session::record_us(&r);
        let raw = (f64::from(s.angle_deg).abs() * 10.0).round() as u64;
        let v = u64::from(data[1] & 0x0F) << 8 | raw << 16 | u64::from(s.angle_deg < 0.0) << 29;
        frames.push((t, 0x086, v.to_le_bytes()));
        if frames.len().is_multiple_of(2) {
            frames.push((t + 3000, 0x0FD, [0x11, 0x22, 0, 0, 0, 0, 0, 0])); // a speed message
        }
    }
    let lwi = frames.iter().filter(|f| f.1 == 0x086).count();
    let foreign = frames.len() - lwi;
    // A frame sent twice (the counter repeats): not a second sample.
    let twice = frames.iter().filter(|f| f.1 == 0x086).nth(lwi / 2).copied().expect("a frame");
    frames.push((twice.0 + 1000, twice.1, twice.2));
    frames.sort_by_key(|f| f.0);
    let mut lines = String::new();
    for (t, id, d) in &frames {
        let hex: String = d.iter().map(|b| format!("{b:02X}")).collect();
        lines.push_str(&format!("({}.{:06}) can0 {id:03X}#{hex} R\n", t / 1_000_000, t % 1_000_000));
    }
    std::fs::write(dir.join("car.log"), lines).expect("write");
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let out = std::process::Command::new(&python)
        .arg(root.join("tests/scripts/check_logs.py"))
        .args(["write".as_ref(), dir.join("car.log").as_os_str(), dir.join("car.blf").as_os_str()])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e} (the README test command installs python-can)"));
    assert!(out.status.success(), "python-can: {}", String::from_utf8_lossy(&out.stderr));

    let dbc = root.join("tests/data/car.dbc");
    let signal = SignalSteering::load(
        &format!("{}:LWI_01.LWI_Lenkradwinkel", dbc.display()),
        Some("LWI_01.LWI_VZ_Lenkradwinkel"),
        Some("LWI_01.LWI_BZ"),
        1.0,
    )
    .expect("the DBC's signals");
    let car = LogInput {
        log: Some(dir.join("car.blf")),
        steering: SteeringSource::Signal(Box::new(signal)),
        policy: Some(blob.clone()),
    };
    let (_, own, _) = rebuild(session, &LogInput::default(), sim(), ObsKind::Compact, &norm).expect("own log");
    let (_, from_car, issues) = rebuild(session, &car, sim(), ObsKind::Compact, &norm).expect("car log");
    assert!(own.iter().flat_map(|e| &e.steps).any(|s| s.human), "the participant intervened");
    assert_eq!(from_car, own, "the same transitions");
    assert!(issues.detector_only);
    assert_eq!(issues.format, "Vector BLF");
    let n = issues.signal.expect("signal counts");
    assert_eq!((n.used, n.repeated, n.refused), (lwi as u64, 1, 0), "{n:?}");
    assert_eq!(issues.foreign, foreign);
    let steps: Vec<_> = own.iter().flat_map(|e| &e.steps).collect();
    println!(
        "{lwi} LWI_01 frames, {foreign} others; {} transitions equal, {} of them human",
        steps.len(),
        steps.iter().filter(|s| s.human).count()
    );

    // Fine-tuned from the car's log: the weights of the session's own.
    let ft_car = finetune(&FinetuneConfig { input: car.clone(), ..config(&tmp("car-ft")) }, &candle_core::Device::Cpu)
        .expect("fine-tune from the car's log");
    let ft_own = finetune(&config(&tmp("own-ft")), &candle_core::Device::Cpu).expect("fine-tune");
    assert_eq!(ft_car.transitions, ft_own.transitions);
    assert_eq!(ft_car.blob, ft_own.blob, "identical weights");

    // Without the deployed policy the agent's commands cannot be known; a
    // blob that did not drive the session is refused.
    let e = rebuild(session, &LogInput { policy: None, ..car.clone() }, sim(), ObsKind::Compact, &norm)
        .expect_err("no policy");
    assert!(e.to_string().contains("no GUIDANCE frame (id 0x1A0)"), "{e}");
    let mut other = blob;
    let last = other.len() - 1;
    other[last] ^= 1;
    let e = rebuild(session, &LogInput { policy: Some(other), ..car }, sim(), ObsKind::Compact, &norm)
        .expect_err("another blob");
    assert!(format!("{e}").contains("CRC") || format!("{e}").contains("crc"), "{e}");
}
