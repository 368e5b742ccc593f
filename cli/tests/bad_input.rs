//! Bad input to the `hugdrl` binary: each case exits non-zero within a time
//! bound, with a message that names the flag, and without a panic.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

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
];

#[test]
fn each_bad_input_names_its_flag_quickly_and_nothing_panics() {
    let out = std::env::temp_dir().join(format!("hugdrl-bad-{}", std::process::id()));
    for (args, names) in CASES {
        let t = Instant::now();
        let mut child = Command::new(env!("CARGO_BIN_EXE_hugdrl"))
            .args(*args)
            .arg("--out")
            .arg(&out)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if t.elapsed() > Duration::from_secs(30) {
                let _ = child.kill();
                panic!("hugdrl {args:?} still running after 30 s");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        assert!(!status.success(), "hugdrl {args:?} was accepted");
        assert!(!err.contains("panicked"), "hugdrl {args:?} panicked: {err}");
        assert!(err.contains(names), "hugdrl {args:?}: the message should name {names:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_closed_pipe_ends_the_process_quietly() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hugdrl"))
        .args(["sim", "guide", "--episodes", "2000"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the first line (`… | head -0`).
    drop(child.stdout.take());
    let t = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(t.elapsed() < Duration::from_secs(120), "still running with its reader gone");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(status.code(), Some(141), "128 + SIGPIPE, as a Unix tool ends: {err}");
}

#[test]
fn a_live_session_without_a_bridge_says_so_instead_of_claiming_a_human() {
    let dir = std::env::temp_dir().join(format!("hugdrl-live-nobody-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let hugdrl = || Command::new(env!("CARGO_BIN_EXE_hugdrl"));
    let st = hugdrl()
        .args(["train", "--max-steps", "300", "--episodes", "50", "--eval-episodes", "1", "--out"])
        .arg(dir.join("base"))
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let prefix = format!("hugdrl-nobody-{}", std::process::id());
    let out = hugdrl()
        .args(["session", "--human", "live", "--episodes", "1", "--max-steps", "10", "--prefix", &prefix, "--policy"])
        .arg(dir.join("base").join("policy.hgdl"))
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
