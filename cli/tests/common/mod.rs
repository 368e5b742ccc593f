//! Helpers the `hugdrl` binary's tests share.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The binary under test.
pub fn hugdrl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hugdrl"))
}

/// Waits for `child`; kills it and fails the test past `limit`.
pub fn wait_within(child: &mut Child, limit: Duration, what: &str) -> ExitStatus {
    wait_within_peak(child, limit, what).0
}

/// [`wait_within`], also giving the child's peak resident memory in KiB as
/// sampled every 20 ms (`VmHWM`, a high-water mark: a lower bound of the
/// peak that misses at most the last 20 ms of growth).
pub fn wait_within_peak(child: &mut Child, limit: Duration, what: &str) -> (ExitStatus, u64) {
    let t = Instant::now();
    let status = format!("/proc/{}/status", child.id());
    let mut peak_kib = 0;
    loop {
        if let Ok(s) = std::fs::read_to_string(&status) {
            if let Some(kib) = s
                .lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches(" kB").trim().parse::<u64>().ok())
            {
                peak_kib = peak_kib.max(kib);
            }
        }
        if let Some(s) = child.try_wait().unwrap() {
            return (s, peak_kib);
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            panic!("{what} still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A 300-step training run into `dir`: its checkpoint and blob.
pub fn quick_policy(dir: &Path) -> (PathBuf, PathBuf) {
    let st = hugdrl()
        .args(["train", "--max-steps", "300", "--episodes", "50", "--seed", "5", "--eval-episodes", "1", "--out"])
        .arg(dir)
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "hugdrl train");
    (dir.join("checkpoint.bin"), dir.join("policy.hgdl"))
}
