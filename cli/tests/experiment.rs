//! `hugdrl experiment a --quick`: the protocol end to end, sharded into two
//! processes and merged, equal byte for byte to the unsharded run (runs are
//! deterministic); a report over a missing shard names what is missing.

use std::path::{Path, PathBuf};
use std::process::Command;

fn hugdrl(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_hugdrl")).args(args).output().expect("run hugdrl");
    assert!(
        out.status.success() || args.contains(&"report"),
        "hugdrl {args:?}:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hugdrl-cli-exp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn read(dir: &Path, f: &str) -> Vec<u8> {
    std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{}/{f}: {e}", dir.display()))
}

#[test]
fn a_sharded_quick_experiment_merges_to_the_unsharded_report() {
    let (whole, sharded) = (tmp("whole"), tmp("sharded"));
    let common = ["experiment", "a", "--quick", "--participants", "2", "--cohort-seed", "5"];
    let s = |d: &PathBuf| d.to_str().expect("utf-8 path").to_string();
    hugdrl(&[&common[..], &["--out", &s(&whole)]].concat());
    hugdrl(&[&common[..], &["--out", &s(&sharded), "--shard", "0/2"]].concat());
    let early = hugdrl(&["experiment", "report", &s(&sharded)]);
    let err = String::from_utf8_lossy(&early.stderr);
    assert!(!early.status.success() && err.contains("5 of 10 runs have no result yet"), "{err}");
    hugdrl(&[&common[..], &["--out", &s(&sharded), "--shard", "1/2"]].concat());
    hugdrl(&["experiment", "report", &s(&sharded)]);
    for f in ["report.md", "runs.csv", "reward.png"] {
        assert!(read(&whole, f) == read(&sharded, f), "{f} differs between the sharded and the whole run");
    }
    let report = String::from_utf8(read(&whole, "report.md")).expect("utf-8");
    assert!(report.contains("One-way ANOVA over the 5 arms: F(4, 5)"), "{report}");
    // The same directory with other settings is refused.
    let other = Command::new(env!("CARGO_BIN_EXE_hugdrl"))
        .args([&common[..4], &["3", "--out", &s(&whole)]].concat())
        .output()
        .expect("run hugdrl");
    assert!(!other.status.success() && String::from_utf8_lossy(&other.stderr).contains("made for other settings"));
    let zero = Command::new(env!("CARGO_BIN_EXE_hugdrl"))
        .args(["experiment", "a", "--participants", "0", "--out", &s(&tmp("zero"))])
        .output()
        .expect("run hugdrl");
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--participants 0"));
    std::fs::remove_dir_all(whole).unwrap();
    std::fs::remove_dir_all(sharded).unwrap();
}
