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
    let t = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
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
