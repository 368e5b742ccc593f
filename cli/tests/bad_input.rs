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
