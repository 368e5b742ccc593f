//! Bad input to the `hugdrl` binary: each case exits non-zero within a time
//! bound, with a message that names the flag, and without a panic.

use std::process::Stdio;
use std::time::Duration;

mod common;
use common::{hugdrl, quick_policy, wait_within, wait_within_peak};

/// The most memory a refused input may take, KiB: parsing and refusing
/// needs none of a run's buffers (a replay buffer alone is tens of MB).
const BAD_INPUT_PEAK_KIB: u64 = 256 * 1024;

/// (arguments, what the message must name).
const CASES: &[(&[&str], &str)] = &[
    (&["train", "--gamma", "2"], "--gamma 2"),
    (&["train", "--buffer", "0"], "--buffer 0"),
    (&["train", "--batch", "0"], "--batch 0"),
    (&["train", "--max-steps", "0"], "--max-steps 0"),
    (&["train", "--episodes", "0"], "--episodes 0"),
    (&["train", "--eval-episodes", "0"], "--eval-episodes 0"),
    (&["train", "--obstacle-dropout", "2"], "--obstacle-dropout 2"),
    (&["train", "--lr-actor", "nan"], "--lr-actor NaN"),
    (&["train", "--actor-hidden", "0"], "--actor-hidden [0]"),
    (&["train", "--tau", "0"], "--tau 0"),
    (&["train", "--policy-delay", "0"], "--policy-delay 0"),
    (&["train", "--mirror", "1.5"], "--mirror 1.5"),
    (&["drive", "--policy", "/nonexistent/policy.hgdl"], "--policy"),
    (&["drive", "--policy", "/dev/null", "--input", "bogus"], "--input \"bogus\""),
    (
        &["finetune", "--checkpoint", "c.bin", "--session", "s", "--steering-signal", "car.dbc"],
        "'car.dbc' is not FILE.dbc:MESSAGE.SIGNAL",
    ),
    (
        &["finetune", "--checkpoint", "c.bin", "--session", "s", "--steering-signal", "/nonexistent/car.dbc:A.B"],
        "--steering-signal /nonexistent/car.dbc:A.B",
    ),
    (
        &["finetune", "--checkpoint", "c.bin", "--session", "s", "--steering-signal", DBC_NO_MESSAGE],
        "no message LWI_02 (messages: LWI_01, CHASSIS_X, MUXED)",
    ),
    (
        &[
            "finetune",
            "--checkpoint",
            "c.bin",
            "--session",
            "s",
            "--steering-signal",
            DBC_ANGLE,
            "--steering-counter",
            "MUXED.Page",
        ],
        "the counter MUXED.Page is not in the angle's message LWI_01",
    ),
    (&["finetune", "--checkpoint", "c.bin", "--session", "s", "--steering-sign", "A.B"], "--steering-signal"),
];

const DBC_NO_MESSAGE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/car.dbc:LWI_02.LWI_Lenkradwinkel");
const DBC_ANGLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/car.dbc:LWI_01.LWI_Lenkradwinkel");

#[test]
fn each_bad_input_names_its_flag_quickly_and_nothing_panics() {
    let out = hugdrl_sim::io::scratch_dir("bad").expect("scratch dir").join("out");
    for (args, names) in CASES {
        let mut child =
            hugdrl().args(*args).arg("--out").arg(&out).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        let (status, peak_kib) = wait_within_peak(&mut child, Duration::from_secs(30), &format!("hugdrl {args:?}"));
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        assert!(!status.success(), "hugdrl {args:?} was accepted");
        assert!(peak_kib < BAD_INPUT_PEAK_KIB, "hugdrl {args:?} took {peak_kib} KiB to refuse");
        assert!(!err.contains("panicked"), "hugdrl {args:?} panicked: {err}");
        assert!(err.contains(names), "hugdrl {args:?}: the message should name {names:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn scenario_values_far_outside_their_ranges_are_refused_at_once() {
    let dir = hugdrl_sim::io::scratch_dir("bad-scenario").expect("scratch dir");
    let base = hugdrl_sim::scenario::Scenario::built_in_text(0).expect("scenario 0");
    for (from, to, key) in [
        ("finish_x_m = 130.0", "finish_x_m = 1e300", "episode.finish_x_m = 1e300"),
        ("time_limit_s = 40.0", "time_limit_s = 1e308", "episode.time_limit_s = 1e308"),
        ("speed_mps = 5.0", "speed_mps = 1e30", "ego.speed_mps = 1e30"),
    ] {
        assert!(base.contains(from), "scenario 0 has no {from:?}");
        let file = dir.join("s.toml");
        let text = base.replacen(from, to, 1);
        std::fs::write(&file, &text).unwrap();
        let line = 1 + text.lines().position(|l| l == to).unwrap();
        let subs = [
            &["sim", "check"][..],
            &["sim", "audit"],
            &["sim", "guide", "--episodes", "1"],
            &["sim", "render", "--out"],
        ];
        for sub in subs {
            let mut cmd = hugdrl();
            cmd.args(sub);
            if sub.contains(&"--out") {
                cmd.arg(dir.join("render"));
            }
            let mut child =
                cmd.arg("--scenario-file").arg(&file).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
            let (status, peak_kib) = wait_within_peak(&mut child, Duration::from_secs(20), &format!("{sub:?} {to}"));
            let mut err = String::new();
            std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
            assert!(!status.success() && !err.contains("panicked"), "{sub:?} {to}: {err}");
            assert!(err.contains(&format!("s.toml:{line}: {key}")), "{sub:?} {to}: {err}");
            assert!(peak_kib < BAD_INPUT_PEAK_KIB, "{sub:?} {to} took {peak_kib} KiB");
        }
    }
}

#[test]
fn a_closed_pipe_ends_the_process_quietly() {
    let mut child = hugdrl()
        .args(["sim", "guide", "--episodes", "2000"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the first line (`… | head -0`).
    drop(child.stdout.take());
    let status = wait_within(&mut child, Duration::from_secs(120), "hugdrl sim guide with its reader gone");
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(status.code(), Some(141), "128 + SIGPIPE, as a Unix tool ends: {err}");
}

#[test]
fn a_live_session_without_a_bridge_says_so_instead_of_claiming_a_human() {
    let dir = hugdrl_sim::io::scratch_dir("live-nobody").expect("scratch dir");
    let (_, blob) = quick_policy(&dir.join("base"));
    let prefix = format!("hugdrl-nobody-{}", std::process::id());
    let out = hugdrl()
        .args(["session", "--human", "live", "--episodes", "1", "--max-steps", "10", "--prefix", &prefix, "--policy"])
        .arg(&blob)
        .arg("--out")
        .arg(dir.join("session"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no STEERING sample") && err.contains(&prefix), "{err}");
    let m = std::fs::read_to_string(dir.join("session").join("manifest.toml")).unwrap();
    assert!(m.contains("human = false") && !m.contains("human = true"), "{m}");
    let _ = std::fs::remove_dir_all(&dir);
}
