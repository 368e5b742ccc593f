//! A process killed with SIGKILL leaves iceoryx2 resources behind; the next
//! start cleans them and opens the same services. `can-bridge listen` holds
//! a node and a subscriber of the bridge's prefix, and needs no SocketCAN.

use std::process::Command;
use std::time::Duration;

#[test]
fn a_crashed_peer_is_cleaned_up_on_restart() {
    let prefix = format!("hugdrl-stale-{}", std::process::id());
    let mut child = Command::new(env!("CARGO_BIN_EXE_can-bridge"))
        .args(["listen", "--prefix", &prefix])
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start can-bridge");
    std::thread::sleep(Duration::from_millis(1500));
    assert!(child.try_wait().expect("wait").is_none(), "listen waits for frames");
    child.kill().expect("SIGKILL");
    let _ = child.wait();
    let cleaned = can_bridge::shm::clean_stale_nodes().expect("list nodes");
    assert!(cleaned >= 1, "the killed listener's node was not found dead");
    let mut cfg = can_bridge::config::BridgeConfig::for_interface("hugdrlnone0");
    cfg.service_prefix = prefix;
    let b = can_bridge::bridge::Bridge::detached(cfg).expect("the same services open again");
    assert!(!b.is_open());
}
