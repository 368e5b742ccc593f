//! The vcan hardware-in-the-loop suite: boots the HIL VM
//! (`tests/hil/run-vm.sh`, a Debian kernel with the CAN modules under QEMU
//! TCG), which runs `tests/hil/suite.sh` with the real `can-bridge`, `ecu`
//! and `hil-sim` binaries and can-utils, and checks what came back.

use can_log::candump::{CanId, LogFrame, OnError, Reader};
use hugdrl_tests::hil::{read_rows, StepRow};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn repo() -> PathBuf {
    hugdrl_tests::ecu::repo()
}

/// Runs the VM once for all tests of this file.
fn results() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = repo().join("target/hil/results");
        let _ = std::fs::remove_dir_all(&dir);
        let status = Command::new("bash")
            .arg(repo().join("tests/hil/run-vm.sh"))
            .arg(&dir)
            .status()
            .expect("running tests/hil/run-vm.sh");
        let log = std::fs::read_to_string(dir.join("suite.log")).unwrap_or_default();
        assert!(status.success(), "HIL suite failed ({status}); suite log:\n{log}");
        dir
    })
}

fn frames(path: &Path) -> Vec<LogFrame> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Reader::new(text.as_bytes(), OnError::Fail)
        .map(|r| r.unwrap_or_else(|e| panic!("{}: {e}", path.display())).1.frame)
        .collect()
}

fn text(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// What a closed loop's failure needs to be read: the longest gap between
/// STEERING frames in the bridge's recording (a late sender) and the ECU's
/// counts (frames lost or refused).
fn loop_context(dir: &Path) -> String {
    let log = text(&dir.join("bridge.log"));
    let times: Vec<u64> = Reader::new(log.as_bytes(), OnError::Skip)
        .filter_map(|r| r.ok())
        .filter(|(_, r)| matches!(r.frame, LogFrame::Data { id: CanId::Standard(0x0C1), .. }))
        .map(|(_, r)| hugdrl_session::record_us(&r))
        .collect();
    let gap_ms = times.windows(2).map(|w| (w[1] - w[0]) / 1000).max().unwrap_or(0);
    format!("longest STEERING gap {gap_ms} ms; ecu.out:\n{}", text(&dir.join("ecu.out")))
}

#[test]
fn interop_with_can_utils() {
    let d = results().join("interop");
    let dumped = frames(&d.join("candump.log"));
    let bridged = frames(&d.join("bridge.log"));
    // 9 frames from cansend, 5 sent by the bridge from shared memory.
    assert_eq!(dumped.len(), 14, "candump -L saw {dumped:?}");
    assert_eq!(bridged, dumped, "the bridge's log and candump's differ");
    let sent = frames(&d.join("tx.log"));
    assert_eq!(&dumped[9..], &sent[..], "what the bridge sent is what candump recorded");
    assert!(text(&d.join("bridge.out")).contains("bridge exit 0"));
}

#[test]
fn closed_loop_equals_the_in_process_episode() {
    let r = results();
    let expected = read_rows(&r.join("prepared/expected.csv"), false).expect("expected rows");
    let closed = read_rows(&r.join("loop/closed_loop.csv"), false).expect("closed-loop rows");
    let ecu = read_rows(&r.join("loop/ecu.csv"), true).expect("ECU trace");
    assert!(expected.len() >= 100, "{} steps", expected.len());
    assert!(expected.iter().filter(|s| s.intervention).count() >= 10, "the episode has interventions");
    for (name, got) in [("closed loop", &closed), ("ECU trace", &ecu)] {
        for (a, b) in expected.iter().zip(got.iter()) {
            assert_eq!(a, b, "{name}: step {} differs; {}", a.step, loop_context(&r.join("loop")));
        }
        assert_eq!(expected.len(), got.len(), "{name}: episode length");
    }
    assert!(text(&r.join("loop/sim.out")).contains("sim exit 0"));
}

#[test]
fn ecu_reaches_the_documented_state_on_faults_and_recovers() {
    let r = results().join("faults");
    let ecu: Vec<StepRow> = read_rows(&r.join("ecu.csv"), true).expect("ECU trace");
    let timeout = ecu.iter().filter(|s| s.faults & 0x01 != 0).collect::<Vec<_>>();
    assert!(!timeout.is_empty(), "no STEERING_TIMEOUT while the steering stopped");
    assert!(timeout.iter().all(|s| !s.intervention && s.authority == 0), "I = 0 and the agent drives on a time-out");
    assert!(ecu.iter().any(|s| s.faults & 0x02 != 0), "bad-CRC frames show STEERING_INVALID");
    let tail = &ecu[ecu.len().saturating_sub(20)..];
    assert!(ecu.len() > 60 && tail.iter().all(|s| s.faults & 0x01 == 0), "recovered after the gap");
    assert!(text(&r.join("sim.out")).contains("sim exit 0"));
}

#[test]
fn bridge_survives_the_interface_going_down_and_up_and_a_bus_off() {
    let d = results().join("updown");
    let logged = frames(&d.join("bridge.log"));
    let data = |i: u64| LogFrame::Data {
        id: can_log::candump::CanId::Standard(0x0C1),
        data: i.to_be_bytes().to_vec(),
        len8_dlc: None,
    };
    let busoff = LogFrame::Error { class: can_bridge::bridge::CAN_ERR_BUSOFF, data: vec![0; 8] };
    let want: Vec<LogFrame> = (0_u64..40).map(data).chain([busoff]).chain((40..50).map(data)).collect();
    assert_eq!(logged, want, "every frame sent while up is logged, in order, the bus-off error frame with them");
    let out = text(&d.join("bridge.out"));
    assert!(out.contains("bridge exit 0"), "{out}");
    // The bus-off counted, and every frame received (40 + 1 + 10).
    assert!(out.contains("error_frames 1 bus_off 1"), "{out}");
    assert!(out.contains("rx 51 "), "{out}");
}

#[test]
fn the_bridge_outlives_a_shared_memory_client_killed_with_sigkill() {
    let d = results().join("client");
    let data = |i: u64| LogFrame::Data {
        id: can_log::candump::CanId::Standard(0x0C1),
        data: i.to_be_bytes().to_vec(),
        len8_dlc: None,
    };
    let range = |r: std::ops::Range<u64>| r.map(data).collect::<Vec<_>>();
    // The killed client had printed what it received before the kill.
    assert_eq!(frames(&d.join("a.log")), range(0..10));
    // Its successor found its node dead, cleaned it, and received every
    // frame sent after it subscribed (no history: none from before).
    let b_err = text(&d.join("b.err"));
    assert!(b_err.contains("cleaned 1 dead iceoryx2 nodes"), "{b_err}");
    assert!(b_err.contains("client exit 0"), "{b_err}");
    assert_eq!(frames(&d.join("b.log")), range(20..30));
    // The bridge kept publishing and logging throughout.
    assert_eq!(frames(&d.join("bridge.log")), range(0..30));
    let out = text(&d.join("bridge.out"));
    assert!(out.contains("bridge exit 0") && out.contains("rx 30 "), "{out}");
}

#[test]
fn a_killed_bridge_has_logged_a_gapless_run_of_frames() {
    let d = results().join("kill");
    let dumped = frames(&d.join("candump.log"));
    let bridged = frames(&d.join("bridge.log"));
    assert!(!bridged.is_empty() && bridged.len() < dumped.len(), "{} of {}", bridged.len(), dumped.len());
    let start = dumped.iter().position(|f| *f == bridged[0]).expect("first logged frame on the bus");
    assert_eq!(&dumped[start..start + bridged.len()], &bridged[..], "the log has a gap");
}

#[test]
fn a_session_recorded_over_vcan_rebuilds_exactly_on_the_host() {
    use hugdrl_sim::ObsKind;
    let r = results();
    // The bridge's recording of the closed loop is a session log.
    let dir = r.join("loop-session");
    std::fs::create_dir_all(&dir).expect("dir");
    std::fs::copy(r.join("loop/bridge.log"), dir.join("session.log")).expect("log");
    std::fs::copy(r.join("prepared/manifest.toml"), dir.join("manifest.toml")).expect("manifest");
    let norm = hugdrl_rl::train::driving_normaliser(ObsKind::Compact, 1);
    let sim = hugdrl_sim::SimConfig::default();
    let (m, eps, issues) =
        hugdrl_session::finetune::rebuild(&dir, &Default::default(), sim, ObsKind::Compact, &norm).expect("rebuild");
    // Every state hashed as recorded (rebuild checks each step), all steps.
    assert_eq!(eps.len(), 1);
    assert!(eps[0].complete, "{issues:?}");
    assert_eq!(eps[0].steps.len(), m.episodes[0].steps as usize);
    let expected = read_rows(&r.join("prepared/expected.csv"), false).expect("rows");
    for (s, e) in eps[0].steps.iter().zip(&expected) {
        assert_eq!(s.human, e.intervention, "step {}", e.step);
    }
    assert_eq!(issues.intervention_mismatches, vec![], "I recomputed from the vcan log");
    assert!(issues.foreign > 0, "POLICY_STATUS frames are foreign to a session");
}

/// The shortest gap between two 0x7E0 frames of a candump log with no 0x7E8
/// frame (a flow control) between them, µs.
/// Every POLICY_STATUS payload of a candump log, in order.
fn status_bytes(log: &Path) -> Vec<Vec<u8>> {
    frames(log)
        .into_iter()
        .filter_map(|f| match f {
            LogFrame::Data { data, .. } | LogFrame::Fd { data, .. } if data.len() == 16 => Some(data),
            _ => None,
        })
        .collect()
}

fn wire_gap_us(log: &str) -> u128 {
    let mut last: Option<u128> = None;
    let mut min = u128::MAX;
    for line in log.lines() {
        let mut w = line.split_whitespace();
        let (Some(t), Some(_), Some(frame)) = (w.next(), w.next(), w.next()) else { continue };
        let t = parse_time(t);
        if frame.starts_with("7E0#") {
            if let Some(l) = last {
                min = min.min((t - l) / 1000);
            }
            last = Some(t);
        } else {
            last = None;
        }
    }
    min
}

/// `(secs.frac)` as nanoseconds.
fn parse_time(t: &str) -> u128 {
    let inner = t.trim_start_matches('(').trim_end_matches(')');
    let (s, f) = inner.split_once('.').unwrap_or_else(|| panic!("time {t}"));
    let frac: u128 = format!("{f:0<9}").parse().unwrap_or_else(|e| panic!("time {t}: {e}"));
    s.parse::<u128>().unwrap_or_else(|e| panic!("time {t}: {e}")) * 1_000_000_000 + frac
}

#[test]
fn a_full_disk_loses_log_lines_not_frames_and_names_the_gap() {
    let d = results().join("full");
    let sent: usize = text(&d.join("sent")).trim().parse().expect("frames sent");
    let dumped = frames(&d.join("candump.log"));
    assert_eq!(dumped.len(), sent, "candump saw every frame");
    assert_eq!(frames(&d.join("listen.log")), dumped, "the bridge published every frame while its disk was full");
    let log = text(&d.join("bridge.log"));
    let logged: Vec<_> = Reader::new(log.as_bytes(), OnError::Fail).map(|r| r.expect("a whole line").1).collect();
    // One gap: a run of the bus's frames that the log lacks, nothing else.
    let first_missing = logged.iter().zip(&dumped).position(|(a, b)| a.frame != *b).expect("a gap");
    let gap = dumped.len() - logged.len();
    assert!(gap >= 20, "{gap} frames missing");
    assert_eq!(
        logged[first_missing..].iter().map(|r| &r.frame).collect::<Vec<_>>(),
        dumped[first_missing + gap..].iter().collect::<Vec<_>>()
    );
    let out = text(&d.join("bridge.out"));
    assert!(out.contains("No space left on device (os error 28): frames from ("), "{out}");
    let notice = out.lines().find(|l| l.contains("recording again")).unwrap_or_else(|| panic!("{out}"));
    let (_, tail) =
        notice.split_once(&format!("recording again; {gap} frames from ")).unwrap_or_else(|| panic!("{notice}"));
    let (t1, t2) = tail.trim_end_matches(" were not recorded").split_once(" to ").unwrap_or_else(|| panic!("{notice}"));
    let (t1, t2) = (parse_time(t1), parse_time(t2));
    assert!(t1 <= t2, "{notice}");
    assert!(
        logged[first_missing - 1].timestamp.as_nanos() < t1,
        "{notice}: the gap starts after the last logged frame"
    );
    assert!(logged[first_missing].timestamp.as_nanos() > t2, "{notice}: the gap ends before the next logged frame");
    assert!(out.contains(&format!("unrecorded {gap} ")), "{out}");
    // The health lines show the gap while the bridge runs.
    assert!(out.lines().any(|l| l.starts_with("can-bridge: health: ") && !l.contains("log_errors 0 ")), "{out}");
    assert!(out.contains(&format!("rx {sent} ")) && out.contains("bridge exit 0"), "{out}");
}

/// Weights over CAN in the VM: the kernel's ISO-TP sockets (can-utils'
/// `isotpsend`/`isotprecv`) talk to the `ecu`'s endpoint, a single frame
/// and a request in first and consecutive frames; a forged image is refused
/// and the running ECU keeps its weights; a signed one is downloaded,
/// checked and activated, and POLICY_STATUS carries its weights id; faults
/// on the bus (a stall, a reset, a lost, a repeated and a flipped frame, a
/// WAIT storm, no SecurityAccess) each end their download as documented,
/// counted in POLICY_STATUS, the active weights driving on.
#[test]
fn new_weights_reach_the_running_ecu_over_can() {
    let d = results().join("flash");
    let isotp: Vec<String> = text(&d.join("isotp.txt"))
        .lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>().join(" ").to_uppercase())
        .filter(|l| !l.is_empty())
        .collect();
    assert_eq!(isotp, ["50 03 00 32 01 F4", "7F 34 13"], "the kernel's ISO-TP received");
    let forged = text(&d.join("forged.out"));
    assert!(forged.contains("its signature does not verify") && forged.contains("exit 1"), "{forged}");
    let good = text(&d.join("good.out"));
    assert!(good.contains("checked and activated") && good.contains("exit 0"), "{good}");
    let id = text(&results().join("flash-id")).trim().to_string();
    let ecu = text(&d.join("ecu.out"));
    assert!(ecu.contains(&format!("slot B active: weights id {id}")), "{ecu}");
    let ids: Vec<String> = frames(&d.join("status.log"))
        .iter()
        .filter_map(|f| match f {
            LogFrame::Data { data, .. } | LogFrame::Fd { data, .. } if data.len() >= 6 => {
                Some(format!("{:08x}", u32::from_le_bytes([data[2], data[3], data[4], data[5]])))
            }
            _ => None,
        })
        .collect();
    assert!(ids.len() > 10, "POLICY_STATUS frames: {ids:?}");
    assert_ne!(ids.first(), Some(&id), "the loop's weights first");
    // Then the third image through the kernel's ISO-TP sockets, into slot A.
    let kernel = text(&d.join("kernel.out"));
    assert!(kernel.contains("checked and activated") && kernel.contains("exit 0"), "{kernel}");
    let third = text(&results().join("flash-third-id")).trim().to_string();
    assert!(ecu.contains(&format!("slot A active: weights id {third}")), "{ecu}");
    let at = ids.iter().position(|i| *i == id).expect("the second weights drove");
    assert!(ids[at..].contains(&third), "the third weights after the second: {ids:?}");
    assert_eq!(ids.last(), Some(&third), "the kernel-flashed weights last");
    // Downloads broken off between the two: slot B drove through both.
    let until = at + ids[at..].iter().position(|i| *i == third).unwrap();
    assert!(ids[at..until].iter().all(|i| *i == id), "the second weights until the third: {ids:?}");
    for (file, fault) in
        [("stall.out", "stalled after one consecutive frame of block 2"), ("reset.out", "ECUReset answered [51, 01]")]
    {
        let out = text(&d.join(file));
        let refused = "after the fault: TransferData: the ECU refused with 0x7F";
        assert!(out.contains(fault) && out.contains(refused) && out.contains("exit 0"), "{out}");
    }
    // Faults on the bus, each answered as documented (docs/ecu-update.md):
    // a lost or repeated consecutive frame leaves the tester without the
    // next flow control (N_Bs), a flipped bit fails the signature check, a
    // WAIT storm ends at N_WFTmax, a download without SecurityAccess is
    // refused with 0x33; a blob broken before it was signed fails the
    // blob's check.
    for (fault, told) in [
        ("lose-cf", "LoseCf: TransferData: ISO-TP: no flow control within N_Bs"),
        ("repeat-cf", "RepeatCf: TransferData: ISO-TP: no flow control within N_Bs"),
        ("flip-bit", "FlipBit: the ECU's check refused the image: its signature does not verify"),
        ("wait-storm", "WaitStorm: TransferData: ISO-TP: 11 WAIT flow controls in a row"),
        ("locked", "Locked: RequestDownload: the ECU refused with 0x33 securityAccessDenied"),
    ] {
        let out = text(&d.join(format!("{fault}.out")));
        assert!(out.contains(told) && out.contains("exit 0"), "{fault}: {out}");
    }
    let broken = text(&d.join("broken.out"));
    assert!(broken.contains("the blob fails its CRC or layout checks") && broken.contains("exit 1"), "{broken}");
    // The storm was on the bus, under the ECU's response id.
    let uds = text(&d.join("uds.log"));
    let storm = uds.lines().filter(|l| l.ends_with(" vcan0 7E8#310000CCCCCCCCCC")).count();
    assert_eq!(storm, 16, "WAIT flow controls on the bus");
    // POLICY_STATUS byte 15 (the last update event, its count in the high
    // nibble): the forged image refused (2), the second activated (1), the
    // stalled message (6, at N_Cr) and its download dropped at S3 (4), the
    // reset's dropped download (4); the lost frame (6) and its download
    // dropped by the next tester's session (4), the repeated frame (6) and
    // its download dropped (4), the flipped bit (2), the storm's message at
    // N_Cr (6) and its download dropped (4), the download without
    // SecurityAccess (5), the blob broken before it was signed (3); the
    // third activated (1). The
    // status goes out every 100 ms: an event the next one follows sooner
    // (a dropped download and the next tester's fault, a few requests
    // apart) may not be seen; the suite pauses after each fault so that
    // every fault's own event is.
    let mut updates: Vec<u8> = status_bytes(&d.join("status.log")).iter().map(|b| b[15]).collect();
    updates.dedup();
    let all = [0x00, 0x12, 0x21, 0x36, 0x44, 0x54, 0x66, 0x74, 0x86, 0x94, 0xA2, 0xB6, 0xC4, 0xD5, 0xE3, 0xF1];
    let mut rest = all.iter();
    assert!(updates.iter().all(|u| rest.any(|a| a == u)), "{updates:02X?} in the order of {all:02X?}");
    for seen in [0x12, 0x21, 0x36, 0x44, 0x54, 0x66, 0x86, 0xA2, 0xB6, 0xD5, 0xE3, 0xF1] {
        assert!(updates.contains(&seen), "{seen:02X} missing from {updates:02X?}");
    }
    assert!(
        ecu.contains(
            "UdsStats { negative: 4, wrong_keys: 0, failed_checks: 3, activations: 2, dropped: 5 }, 4 ISO-TP errors"
        ) && ecu.contains("last update event Activated (15 so far"),
        "{ecu}"
    );
    // Restarted with the same slots: slot A's image drives from the start.
    let status_ids = |log: &str| -> Vec<String> {
        frames(&d.join(log))
            .iter()
            .filter_map(|f| match f {
                LogFrame::Data { data, .. } | LogFrame::Fd { data, .. } if data.len() >= 6 => {
                    Some(format!("{:08x}", u32::from_le_bytes([data[2], data[3], data[4], data[5]])))
                }
                _ => None,
            })
            .collect()
    };
    let restart = text(&d.join("restart.out"));
    assert!(restart.contains("ecu: slot A of /tmp/slots drives (activated before)"), "{restart}");
    let after = status_ids("restart.log");
    assert!(!after.is_empty() && after.iter().all(|i| *i == third), "{after:?}");
    // One byte of slot A damaged: the check at start refuses it, and slot B,
    // activated before it (the boot record's other copy), drives.
    let damaged = text(&d.join("damaged-a.out"));
    let refused = "/tmp/slots/slot-a.bin: the image's signature does not verify under the ECU's key";
    assert!(
        damaged.contains(refused) && damaged.contains("ecu: slot B of /tmp/slots drives (activated before)"),
        "{damaged}"
    );
    let after = status_ids("damaged-a.log");
    assert!(!after.is_empty() && after.iter().all(|i| *i == id), "the weights activated before: {after:?}");
    // Slot B damaged as well: --policy drives.
    let damaged = text(&d.join("damaged-b.out"));
    assert!(damaged.contains("no recorded slot checks: --policy drives instead"), "{damaged}");
    let after = status_ids("damaged-b.log");
    assert!(!after.is_empty() && after.iter().all(|i| *i == ids[0]), "the start-up weights: {after:?}");
    // Two testers at once: neither breaks the ECU. Whatever a tester is
    // told, only the signed second image can drive, and it drives once a
    // tester has finished.
    let outs = ["tester1.out", "tester2.out"].map(|f| text(&d.join(f)));
    for o in &outs {
        assert!((o.contains("checked and activated") && o.contains("exit 0")) || o.contains("exit 1"), "{o}");
    }
    let finished = outs.iter().filter(|o| o.contains("exit 0")).count();
    let two = status_ids("two.log");
    assert!(two.len() > 10 && two.iter().all(|i| *i == ids[0] || *i == id), "{two:?}\n{}\n{}", outs[0], outs[1]);
    if finished > 0 {
        assert_eq!(two.last(), Some(&id), "{}\n{}", outs[0], outs[1]);
    }
    println!("two testers at once: {finished} of 2 finished; weights {:?} last", two.last());
}

/// A policy replaced between two episodes of a running closed loop: the
/// bridge and the simulator stay up, the ECU takes the signed download
/// between the episodes, the first episode is the start-up policy's and the
/// second the flashed one's (every GUIDANCE's agent action equal to the
/// in-process reference of that policy), and the bridge's recording of both
/// rebuilds on the host as a two-episode session, every state as logged.
#[test]
fn a_policy_flashed_between_episodes_drives_the_next_one() {
    use hugdrl_sim::ObsKind;
    let r = results();
    let d = r.join("swap");
    let before = read_rows(&r.join("prepared/expected.csv"), false).expect("the start-up policy's episode");
    let after = read_rows(&r.join("prepared-swap/expected.csv"), false).expect("the flashed policy's episode");
    // The same spawn and participant: the two policies command differently.
    assert_ne!(before[0].agent_raw, after[0].agent_raw, "the policies differ at step 0");
    let flash = text(&d.join("flash.out"));
    assert!(flash.contains("checked and activated") && flash.contains("exit 0"), "{flash}");
    let id = text(&r.join("flash-id")).trim().to_string();
    let ecu_out = text(&d.join("ecu.out"));
    assert!(ecu_out.contains(&format!("slot B active: weights id {id}")), "{ecu_out}");
    for (ep, want) in [(1, &before), (2, &after)] {
        let got = read_rows(&d.join(format!("{ep}/closed_loop.csv")), false).expect("closed-loop rows");
        assert_eq!(got.len(), want.len(), "episode {ep}: length");
        for (a, b) in want.iter().zip(&got) {
            assert_eq!(a, b, "episode {ep}: step {} differs; {}", a.step, loop_context(&d));
        }
        assert!(text(&d.join(format!("{ep}/sim.out"))).contains("sim exit 0"));
    }
    // The ECU's trace: both episodes, one after the other.
    let trace = read_rows(&d.join("ecu.csv"), true).expect("ECU trace");
    let both: Vec<StepRow> = before.iter().chain(after.iter()).copied().collect();
    assert_eq!(trace, both, "the ECU's trace is the two reference episodes");
    // Nothing lost from the log: the bridge's recording is a session of two
    // episodes that rebuilds step for step (each state hashed as logged, I
    // recomputed from the logged steering and agent commands).
    let dir = r.join("swap-session");
    std::fs::create_dir_all(&dir).expect("dir");
    std::fs::copy(d.join("bridge.log"), dir.join("session.log")).expect("log");
    let load = |p: &str| hugdrl_session::Manifest::load(&r.join(p).join("manifest.toml")).expect("manifest");
    let mut m = load("prepared");
    let mut second = load("prepared-swap").episodes.remove(0);
    second.index = 1;
    m.episodes.push(second);
    std::fs::write(dir.join("manifest.toml"), toml::to_string(&m).expect("toml")).expect("manifest");
    let norm = hugdrl_rl::train::driving_normaliser(ObsKind::Compact, 1);
    let (m, eps, issues) = hugdrl_session::finetune::rebuild(
        &dir,
        &Default::default(),
        hugdrl_sim::SimConfig::default(),
        ObsKind::Compact,
        &norm,
    )
    .expect("rebuild");
    assert_eq!(eps.len(), 2);
    for (e, want) in eps.iter().zip([&before, &after]) {
        assert!(e.complete, "episode {}: {issues:?}", e.index);
        assert_eq!(e.steps.len(), m.episodes[e.index as usize].steps as usize);
        assert!(e.steps.iter().zip(want.iter()).all(|(s, w)| s.human == w.intervention), "episode {}", e.index);
    }
    assert_eq!(issues.intervention_mismatches, vec![], "I recomputed from the vcan log");
    assert!(text(&d.join("bridge.out")).contains("bridge exit 0"));
}

/// firmware-core's ISO-TP and the kernel's, each way, classic and CAN FD,
/// block sizes 0/1/8 and STmin 0/5 ms announced by the receiver: the
/// message arrives whole, the flow controls come as often as the block
/// size says, and a 5 ms STmin is kept by the sender.
#[test]
fn iso_tp_interoperates_with_the_kernels() {
    let d = results().join("isotp");
    let msg: String = text(&d.join("msg.txt")).split_whitespace().collect::<Vec<_>>().join(" ");
    assert_eq!(msg.split(' ').count(), 300);
    let field = |line: &str, after: &str| -> u64 {
        let i = line.find(after).unwrap_or_else(|| panic!("no {after:?} in {line:?}")) + after.len();
        line[i..].split_whitespace().next().unwrap().parse().unwrap()
    };
    for bs in [0_u64, 1, 8] {
        for st in [0_u64, 5] {
            for ll in ["classic", "fd"] {
                let case = format!("bs {bs}, STmin {st} ms, {ll}");
                // The kernel sends, firmware-core receives.
                let k2f = text(&d.join(format!("k2f.{bs}.{st}.{ll}.txt")));
                let mut lines = k2f.lines();
                assert_eq!(lines.next().unwrap_or(""), msg, "{case}: kernel → firmware-core\n{k2f}");
                let stats = lines.next().unwrap_or("");
                assert!(k2f.contains("exit 0"), "{case}\n{k2f}");
                let (frames, fcs, gap) =
                    (field(stats, "bytes in "), field(stats, "frames; "), field(stats, "min gap "));
                let cfs = frames - 1;
                let want_fcs = 1 + (cfs - 1).checked_div(bs).unwrap_or(0);
                assert_eq!(fcs, want_fcs, "{case}: flow controls sent\n{k2f}");
                if st == 5 && bs != 1 {
                    // The kernel's receive times of the frames.
                    assert!(gap >= 4_900, "{case}: the kernel kept STmin: {gap} us\n{k2f}");
                }
                // firmware-core sends, the kernel receives.
                let got = text(&d.join(format!("f2k.{bs}.{st}.{ll}.txt")));
                let got: String = got.split_whitespace().collect::<Vec<_>>().join(" ").to_uppercase();
                assert_eq!(got, msg, "{case}: firmware-core → kernel");
                let send = text(&d.join(format!("f2k.{bs}.{st}.{ll}.send")));
                assert!(send.contains("exit 0"), "{case}\n{send}");
                let (frames, fcs) = (field(&send, "bytes in "), field(&send, "frames; "));
                let cfs = frames - 1;
                let want_fcs = 1 + (cfs - 1).checked_div(bs).unwrap_or(0);
                assert_eq!(fcs, want_fcs, "{case}: flow controls received\n{send}");
                assert_eq!(
                    frames,
                    if ll == "fd" { 1 + (300 - 62_u64).div_ceil(63) } else { 1 + (300 - 6_u64).div_ceil(7) },
                    "{case}"
                );
                // On the wire (candump's kernel times): STmin runs from each
                // write's return (Sender::confirm), so a sender descheduled
                // between its poll and its write still keeps it.
                if st == 5 && bs != 1 {
                    let wire = text(&d.join(format!("f2k.{bs}.{st}.{ll}.wire")));
                    let gap = wire_gap_us(&wire);
                    assert!(gap >= 4_900, "{case}: firmware-core kept STmin on the wire: {gap} us\n{wire}");
                }
            }
        }
    }
}
