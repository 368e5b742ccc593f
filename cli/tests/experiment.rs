//! `hugdrl experiment a --quick`: the protocol end to end in two shards; a
//! report over a missing shard names what is missing, a directory made with
//! other settings is refused. (That the merged shards equal an unsharded
//! run byte for byte is `tests/slurm/run.sh`'s check, on a Slurm array.)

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
    // Absent: each test's experiment creates it.
    let d = hugdrl_sim::io::scratch_dir(&format!("exp-{name}")).expect("scratch dir");
    std::fs::remove_dir(&d).expect("empty");
    d
}

fn read(dir: &Path, f: &str) -> Vec<u8> {
    std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{}/{f}: {e}", dir.display()))
}

#[test]
fn a_sharded_quick_experiment_reports_once_every_shard_is_done() {
    let sharded = tmp("sharded");
    let common = ["experiment", "a", "--quick", "--participants", "2", "--cohort-seed", "5"];
    let s = |d: &PathBuf| d.to_str().expect("utf-8 path").to_string();
    let first = hugdrl(&[&common[..], &["--out", &s(&sharded), "--shard", "0/2"]].concat());
    // Stderr is no terminal here: a plain line per finished run.
    let err = String::from_utf8_lossy(&first.stderr);
    assert!(err.contains("1/5 runs done (") && err.contains("5/5 runs done ("), "{err}");
    let early = hugdrl(&["experiment", "report", &s(&sharded)]);
    let err = String::from_utf8_lossy(&early.stderr);
    assert!(!early.status.success() && err.contains("5 of 10 runs have no result yet"), "{err}");
    hugdrl(&[&common[..], &["--out", &s(&sharded), "--shard", "1/2"]].concat());
    let merged = hugdrl(&["experiment", "report", &s(&sharded)]);
    assert!(merged.status.success(), "{}", String::from_utf8_lossy(&merged.stderr));
    assert!(!read(&sharded, "runs.csv").is_empty() && !read(&sharded, "reward.png").is_empty());
    let report = String::from_utf8(read(&sharded, "report.md")).expect("utf-8");
    assert!(report.contains("One-way ANOVA over the 5 arms: F(4, 5)"), "{report}");
    // The same directory with other settings is refused.
    let other = Command::new(env!("CARGO_BIN_EXE_hugdrl"))
        .args([&common[..4], &["3", "--out", &s(&sharded)]].concat())
        .output()
        .expect("run hugdrl");
    assert!(!other.status.success() && String::from_utf8_lossy(&other.stderr).contains("made for other settings"));
    let zero = Command::new(env!("CARGO_BIN_EXE_hugdrl"))
        .args(["experiment", "a", "--participants", "0", "--out", &s(&tmp("zero"))])
        .output()
        .expect("run hugdrl");
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--participants 0"));
    std::fs::remove_dir_all(sharded).unwrap();
}

#[test]
fn quick_experiments_b_c_and_e_compare_their_groups() {
    let cases: [(&str, &[&str]); 3] = [
        ("b", &["intervention rate by step", "Mann-Whitney U (continuous against intermittent", "paper: p = 0.85"]),
        (
            "c",
            &[
                "Mann-Whitney U (proficient against non-proficient",
                "paper: p = 0.11",
                "Kruskal-Wallis H (over the 3 groups",
            ],
        ),
        (
            "e",
            &[
                "Paired t-test (pre-initialised against cold-start",
                "paper: p = 0.005",
                "One-way ANOVA over the 3 arms",
                "episodes reaching the goal (% of the session's)",
            ],
        ),
    ];
    for (experiment, wanted) in cases {
        let dir = tmp(experiment);
        let d = dir.to_str().expect("utf-8 path");
        hugdrl(&["experiment", experiment, "--quick", "--participants", "2", "--out", d]);
        let report = String::from_utf8(read(&dir, "report.md")).expect("utf-8");
        for want in wanted {
            assert!(report.contains(want), "experiment {experiment}: {want} missing:\n{report}");
        }
        std::fs::remove_dir_all(dir).unwrap();
    }
}

#[test]
fn quick_experiment_d_fine_tunes_one_base_under_every_arm() {
    let dir = tmp("d");
    let d = dir.to_str().expect("utf-8 path");
    hugdrl(&["experiment", "d", "--quick", "--participants", "2", "--out", d]);
    let report = String::from_utf8(read(&dir, "report.md")).expect("utf-8");
    for want in [
        "a base run of 1000 steps and 6 fine-tuning runs of 12 episodes",
        "## The base",
        "mean episode reward after fine-tuning (no human)",
        "| hug-drl − ia-rl |",
        "| hug-drl | 2 |",
        "| 0.92 | 0.35 |",
    ] {
        assert!(report.contains(want), "{want} missing:\n{report}");
    }
    let csv = String::from_utf8(read(&dir, "runs.csv")).expect("utf-8");
    let header = csv.lines().next().unwrap().split(',').count();
    assert!(csv.lines().all(|l| l.split(',').count() == header), "{csv}");
    std::fs::remove_dir_all(dir).unwrap();
}

/// Experiment F takes A's finished runs (`--from`) and reports what training
/// them again would: runs are deterministic.
#[test]
fn quick_experiment_f_tests_experiment_a_policies_float_and_int8() {
    let (a, adopted, fresh) = (tmp("f-a"), tmp("f-adopted"), tmp("f-fresh"));
    let s = |d: &PathBuf| d.to_str().expect("utf-8 path").to_string();
    let common = ["--quick", "--participants", "1", "--cohort-seed", "9"];
    hugdrl(&[&["experiment", "a"][..], &common, &["--out", &s(&a)]].concat());
    let out = hugdrl(&[&["experiment", "f"][..], &common, &["--out", &s(&adopted), "--from", &s(&a)]].concat());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("4 of 6 runs taken from"), "{err}");
    hugdrl(&[&["experiment", "f"][..], &common, &["--out", &s(&fresh)]].concat());
    assert_eq!(read(&adopted, "report.md"), read(&fresh, "report.md"));
    assert_eq!(read(&adopted, "success.png"), read(&fresh, "success.png"));
    let report = String::from_utf8(read(&fresh, "report.md")).expect("utf-8");
    for want in ["| scenario 5 |", "| dagger |", "| vanilla-il |", "## int8 against float", "(m/s²)", "| 100 % |"] {
        assert!(report.contains(want), "{want} missing:\n{report}");
    }
    for d in [a, adopted, fresh] {
        std::fs::remove_dir_all(d).unwrap();
    }
}
