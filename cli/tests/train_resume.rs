//! `hugdrl train` end to end: a run killed with SIGKILL in the middle and
//! resumed ends with exactly the weights of an uninterrupted run; the
//! artefacts are written; bad resumes are refused with the file named.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn tmp(name: &str) -> PathBuf {
    hugdrl_sim::io::scratch_dir(&format!("train-{name}")).expect("scratch dir")
}

/// A small but real Hug-DRL run: scenario 0, the simulated participant,
/// small networks so the test takes seconds.
fn train(out: &Path, extra: &[&str]) -> Command {
    train_n(out, 8, extra)
}

fn train_n(out: &Path, episodes: u32, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_hugdrl"));
    c.args(["train", "--episodes", &episodes.to_string()]);
    c.args([
        "--checkpoint-every",
        "2",
        "--buffer",
        "20000",
        "--batch",
        "32",
        "--learning-starts",
        "64",
        "--actor-hidden",
        "16",
        "--critic-hidden",
        "32,32",
        "--mode",
        "continuous",
        "--eval-episodes",
        "1",
        "--seed",
        "7",
        "--out",
    ])
    .arg(out)
    .args(extra)
    .env("RAYON_NUM_THREADS", "1")
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    c
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn killed_and_resumed_run_ends_with_identical_weights() {
    let a = tmp("a");
    let out = train(&a, &[]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("trained 8 episodes") && text.contains("success: float"), "{text}");
    for f in [
        "checkpoint.bin",
        "episodes.csv",
        "policy.hgdl",
        "reward.png",
        "length.png",
        "eval.md",
        "success.png",
        "config.toml",
    ] {
        assert!(a.join(f).exists(), "{f} missing");
    }
    let csv = String::from_utf8_lossy(&read(&a.join("episodes.csv"))).into_owned();
    assert_eq!(csv.lines().count(), 9, "{csv}");

    // Kill -9 once the first checkpoint exists (mid-run), then resume.
    let b = tmp("b");
    let mut child = train(&b, &[]).spawn().unwrap();
    let t0 = Instant::now();
    while !b.join("checkpoint.bin").exists() {
        assert!(t0.elapsed() < Duration::from_secs(300), "no checkpoint appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
    let still_running = child.try_wait().unwrap().is_none();
    child.kill().unwrap(); // SIGKILL
    let _ = child.wait();
    assert!(still_running, "the run finished before it could be killed");
    assert_ne!(read(&b.join("checkpoint.bin")), read(&a.join("checkpoint.bin")), "killed after the end");
    // `--resume` alone: the settings come from the run's config.toml.
    let out = Command::new(env!("CARGO_BIN_EXE_hugdrl"))
        .args(["train", "--resume", "--out"])
        .arg(&b)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains(&format!("resuming {} at step ", b.join("checkpoint.bin").display())), "{err}");
    // Stderr is no terminal here: plain progress lines instead of the bar.
    assert!(err.lines().any(|l| l.starts_with("step ") && l.contains("last 20: reward")), "{err}");

    // Networks, optimiser moments, replay, RNG states, counters and the log.
    assert!(read(&a.join("checkpoint.bin")) == read(&b.join("checkpoint.bin")), "final checkpoints differ");
    assert_eq!(read(&a.join("policy.hgdl")), read(&b.join("policy.hgdl")));
    assert_eq!(read(&a.join("episodes.csv")), read(&b.join("episodes.csv")));

    // A resume with other settings is refused, naming the checkpoint and the setting.
    let out = train(&b, &["--resume", "--gamma", "0.9"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("checkpoint.bin"), "{err}");
    assert!(err.contains("trained with td3.gamma = 0.99") && err.contains("asks for 0.9"), "{err}");
    // Training again into a finished run's directory needs --resume or --force.
    let out = train(&b, &[]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("already holds a run (checkpoint.bin)"), "{err}");
    // A larger budget extends the run.
    let out = train_n(&b, 10, &["--resume"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = String::from_utf8_lossy(&read(&b.join("episodes.csv"))).into_owned();
    assert_eq!(csv.lines().count(), 11, "{csv}");

    // A corrupted checkpoint is refused with the CRC named.
    let mut bytes = read(&b.join("checkpoint.bin"));
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(b.join("checkpoint.bin"), &bytes).unwrap();
    let out = train(&b, &["--resume"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("checkpoint.bin") && err.contains("CRC"), "{err}");
}

#[test]
fn export_and_eval_read_a_checkpoint() {
    let d = tmp("export");
    let out = train_n(&d, 2, &["--method", "ia-rl"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = train_n(&d, 2, &["--method", "ia-rl", "--force"]).output().unwrap();
    assert!(out.status.success(), "--force starts over: {}", String::from_utf8_lossy(&out.stderr));
    let blob = d.join("again.hgdl");
    let out = Command::new(env!("CARGO_BIN_EXE_hugdrl"))
        .args(["export"])
        .arg(d.join("checkpoint.bin"))
        .arg("--out")
        .arg(&blob)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("float vs int8"), "{text}");
    assert_eq!(read(&blob), read(&d.join("policy.hgdl")), "export is deterministic");
    let out = Command::new(env!("CARGO_BIN_EXE_hugdrl")).args(["eval", "--episodes", "1"]).arg(&blob).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("| int8 | 5 |"), "{text}");
    // The float actor with two noisy copies, and their spread.
    let eval = |policy: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_hugdrl"))
            .args(["eval", "--episodes", "2", "--scenarios", "1", "--weight-noise", "2"])
            .arg(policy)
            .env("RUST_BACKTRACE", "0")
            .output()
            .unwrap()
    };
    let out = eval(&d.join("checkpoint.bin"));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        text.contains("| float | 1 |")
            && text.contains("| noise 2 | 1 |")
            && text.contains("with int8-sized weight noise (2 copies): mean"),
        "{text}"
    );
    // A blob has no float weights to move: refused, naming the flag and the file.
    let out = eval(&blob);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--weight-noise 2") && err.contains("again.hgdl"), "{err}");
}

#[test]
fn every_method_trains_and_writes_its_policy() {
    for method in ["hug-drl", "ia-rl", "hi-rl", "td3", "vanilla-il", "dagger"] {
        let d = tmp(method);
        let out = train_n(
            &d,
            2,
            &[
                "--method",
                method,
                "--demo-episodes",
                "1",
                "--il-steps",
                "20",
                "--dagger-steps",
                "5",
                "--omega",
                "authors-code",
            ],
        )
        .output()
        .unwrap();
        assert!(out.status.success(), "{method}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(d.join("policy.hgdl").exists() && d.join("eval.md").exists(), "{method}");
        let csv = String::from_utf8_lossy(&read(&d.join("episodes.csv"))).into_owned();
        // Vanilla-IL learns offline: no training episodes.
        let rows = if method == "vanilla-il" { 1 } else { 3 };
        assert_eq!(csv.lines().count(), rows, "{method}: {csv}");
        if method == "td3" {
            // No human in vanilla TD3.
            assert!(csv.lines().skip(1).all(|l| l.split(',').nth(7) == Some("0")), "{csv}");
        }
    }
    // The pretrained start and the pendulum run too.
    let d = tmp("pretrain");
    let out = train_n(&d, 1, &["--pretrain", "--demo-episodes", "1", "--il-steps", "20"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let d = tmp("pendulum");
    let out = train_n(&d, 2, &["--env", "pendulum"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("pendulum: mean return"), "{text}");
}
