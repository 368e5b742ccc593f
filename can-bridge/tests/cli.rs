//! Bad input to `can-bridge`: each a prompt, one-line error naming the
//! flag, file:line or interface, on a kernel with or without SocketCAN.

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs `can-bridge ARGS`, killed after 10 s (none of these may wait).
fn bridge(args: &[&str]) -> (Output, Duration) {
    let start = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_can-bridge"))
        .args(args)
        .env_remove("RUST_BACKTRACE")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start can-bridge");
    while child.try_wait().expect("wait").is_none() {
        if start.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    (child.wait_with_output().expect("output"), start.elapsed())
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn an_interface_that_can_never_open_stops_the_bridge_with_the_reason() {
    let (o, took) = bridge(&["run", "--interface", "lo", "--prefix", &format!("hugdrl-cli-lo-{}", std::process::id())]);
    let err = stderr(&o);
    assert!(took < Duration::from_secs(10), "still waiting after {took:?}: {err}");
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("lo is not a CAN interface (link type 772") || err.contains("this kernel has no SocketCAN"),
        "{err}"
    );
    assert_eq!(err.lines().filter(|l| l.starts_with("can-bridge: starting the bridge")).count(), 1, "{err}");
}

#[test]
fn bad_flags_and_configuration_values_are_named() {
    let (o, _) = bridge(&["run", "--interface", ""]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("invalid value '' for '--interface <INTERFACE>': an interface name cannot be empty"));
    let dir = std::env::temp_dir().join(format!("hugdrl-bridge-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let cfg = dir.join("b.toml");
    std::fs::write(
        &cfg,
        "interface = \"vcan0\"\n[messages.steering]\nid = 0x0C1\ndata_id_base = 16\nperiod_ms = 0\ntimeout_cycles = 10\nmax_delta_counter = 3\n",
    )
    .expect("write");
    let (o, _) = bridge(&["run", "--config", cfg.to_str().expect("utf-8")]);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(err.starts_with(&format!("can-bridge: {}:5: period_ms = 0: expected 1 to 10000", cfg.display())), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_replay_to_an_interface_that_does_not_open_stops_at_its_first_frame() {
    let dir = std::env::temp_dir().join(format!("hugdrl-replay-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let log = dir.join("r.log");
    let lines: String = (0..500).map(|i| format!("(1.{:06}) hugdrlno9 0C1#00\n", i * 10)).collect();
    std::fs::write(&log, lines).expect("write");
    let (o, _) = bridge(&["replay", log.to_str().expect("utf-8"), "--speed", "0"]);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert_eq!(err.lines().count(), 1, "one error, not one per frame: {err}");
    assert!(err.starts_with(&format!("can-bridge: replaying {}: line 1: ", log.display())), "{err}");
    assert!(err.contains("hugdrlno9"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
