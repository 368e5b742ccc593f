//! `cargo run --release -p hugdrl-tests --bin bridge-bench [-- --write docs/benchmarks.md]`
//!
//! The bridge's figures: one iceoryx2 hop per payload on the host (with a
//! spinning-atomic ping-pong as the same run's baseline), then in the HIL VM
//! the round trip through the bridge against can-utils' `canfdtest` doing
//! the same round trip, and sustained load at classic and CAN FD bus
//! saturation with the frames counted on both sides.

use anyhow::{Context, Result};
use host::bench::replace_section;
use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

fn hops(text: &str) -> Vec<(String, String, f64, f64)> {
    text.lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f.first() == Some(&"hop") && f.len() >= 5).then(|| {
                (f[1].to_owned(), f[2].to_owned(), f[3].parse().unwrap_or(f64::NAN), f[4].parse().unwrap_or(f64::NAN))
            })
        })
        .collect()
}

/// busybox `time` output: `real\t0m 1.23s`.
fn real_s(text: &str) -> Option<f64> {
    let l = text.lines().find(|l| l.trim_start().starts_with("real"))?;
    let v = l.split_whitespace().skip(1).collect::<String>();
    let (m, s) = v.split_once('m')?;
    Some(m.parse::<f64>().ok()? * 60.0 + s.trim_end_matches('s').parse::<f64>().ok()?)
}

/// One round of the VM's round-trip bench: `canfdtest` alone (µs per
/// frame), then the plain socket client and the bridge's two modes
/// (median, p99, mean in ns, and the count).
struct RttRound {
    canfdtest_us: f64,
    socket: Vec<f64>,
    event: Vec<f64>,
    poll: Vec<f64>,
    n: f64,
}

impl RttRound {
    /// The figures of client `which`: 0 the socket client, 1 the bridge in
    /// `event` mode, 2 in `poll` mode.
    fn client(&self, which: usize) -> &[f64] {
        match which {
            0 => &self.socket,
            1 => &self.event,
            _ => &self.poll,
        }
    }
}

fn main() -> Result<()> {
    let write = std::env::args().skip_while(|a| a != "--write").nth(1);
    let repo = hugdrl_tests::ecu::repo();
    let status = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(&repo)
        .args(["build", "--quiet", "--locked", "--release", "-p", "can-bridge", "--bin", "can-bridge"])
        .status()?;
    anyhow::ensure!(status.success(), "building can-bridge failed");
    let out = Command::new(repo.join("target/release/can-bridge")).args(["bench", "shm", "--n", "50000"]).output()?;
    let host_hops = hops(&String::from_utf8_lossy(&out.stdout));
    anyhow::ensure!(!host_hops.is_empty(), "no hop figures: {}", String::from_utf8_lossy(&out.stderr));

    let dir = repo.join("target/hil/bench");
    let _ = std::fs::remove_dir_all(&dir);
    let status = Command::new("bash").arg(repo.join("tests/hil/run-vm.sh")).arg(&dir).arg("bench").status()?;
    anyhow::ensure!(status.success(), "the HIL VM bench failed (see {})", dir.display());
    let b = dir.join("bench");
    let read = |p: &str| std::fs::read_to_string(b.join(p)).with_context(|| format!("{}/{p}", b.display()));
    let vm_hops = hops(&read("shm.txt")?);
    // One round: canfdtest, the socket client, then the bridge in event and
    // in poll mode, each "rtt CLIENT MEDIAN_NS P99_NS MEAN_NS N MODE".
    let rtt_of = |file: &str| -> Result<Vec<f64>> {
        Ok(read(file)?.split_whitespace().skip(2).take(4).map(|v| v.parse().unwrap_or(f64::NAN)).collect())
    };
    let mut rounds = Vec::new();
    for i in 1.. {
        if !b.join(format!("rtt.{i}.txt")).exists() {
            break;
        }
        let socket = rtt_of(&format!("rtt_socket.{i}.txt"))?;
        let event = rtt_of(&format!("rtt.{i}.txt"))?;
        let poll = rtt_of(&format!("rtt_poll.{i}.txt"))?;
        let n = event.get(3).copied().unwrap_or(0.0);
        let canfdtest_s =
            real_s(&read(&format!("canfdtest_time.{i}.txt"))?).with_context(|| format!("canfdtest time, round {i}"))?;
        rounds.push(RttRound { canfdtest_us: canfdtest_s * 1e6 / n.max(1.0), socket, event, poll, n });
    }
    anyhow::ensure!(!rounds.is_empty(), "no round-trip rounds in {}", b.display());

    let mut body = String::new();
    let _ = writeln!(body, "Measured by `cargo run --release -p hugdrl-tests --bin bridge-bench`.\n");
    let _ = writeln!(body, "**One iceoryx2 hop** (publish → receive, half a ping-pong between two threads with their own nodes on `ipc` services; 50 000 samples on the host, 20 000 in the VM). Target: ≤ 1 µs median in `poll` mode.\n");
    let _ = writeln!(
        body,
        "| payload | wait | host median | host p99 | VM (TCG) median | VM p99 |\n|---|---|---|---|---|---|"
    );
    for (name, mode, med, p99) in &host_hops {
        let vm = vm_hops.iter().find(|v| &v.0 == name && &v.1 == mode);
        let _ = writeln!(
            body,
            "| {name} | {mode} | {:.2} µs | {:.2} µs | {} | {} |",
            med / 1e3,
            p99 / 1e3,
            vm.map_or("–".into(), |v| format!("{:.2} µs", v.2 / 1e3)),
            vm.map_or("–".into(), |v| format!("{:.2} µs", v.3 / 1e3)),
        );
    }
    let _ = writeln!(body, "\n`atomic-baseline` is two threads handing one atomic back and forth: the machine's floor for a cross-core hand-off in the same run.\n");
    let n_rtt = rounds[0].n;
    let _ = writeln!(
        body,
        "**Round trip through the bridge** in the VM (TCG, 2 vCPUs): a frame published on `hugdrl/can/tx`, sent by the bridge, echoed by `canfdtest`'s DUT, received by the bridge and published on `hugdrl/can/rx`. {} rounds, each timing {n_rtt:.0} round trips of `canfdtest -g -f 1` alone, of a plain SocketCAN client (`can-bridge bench rtt-socket`: send, `poll(2)`, read; no bridge), then of the bridge in `event` mode and in `poll` mode, all against the same DUT; a ratio is a mean over another's mean in the same round, and each row is the round with its median ratio to `canfdtest`. Target: ratio to `canfdtest` ≤ 1.2×.\n",
        rounds.len()
    );
    let _ = writeln!(
        body,
        "| client | mean | median | p99 | ratio to canfdtest | every round | target ≤ 1.2× | ratio to the socket client | every round |\n|---|---|---|---|---|---|---|---|---|"
    );
    let mean_of = |v: &[f64]| v.get(2).copied().unwrap_or(f64::NAN) / 1e3;
    for (label, which) in [
        ("plain SocketCAN client, no bridge", 0),
        ("bridge, `event` (block on the socket and iceoryx2 events; the default)", 1),
        ("bridge, `poll` (`--latency poll`: bridge and client spin)", 2),
    ] {
        let to_canfdtest = |r: &RttRound| mean_of(r.client(which)) / r.canfdtest_us;
        let to_socket = |r: &RttRound| mean_of(r.client(which)) / mean_of(&r.socket);
        let list = |f: &dyn Fn(&RttRound) -> f64| {
            let mut v: Vec<f64> = rounds.iter().map(f).collect();
            v.sort_by(f64::total_cmp);
            v.iter().map(|x| format!("{x:.2}×")).collect::<Vec<_>>().join(", ")
        };
        let mut order: Vec<&RttRound> = rounds.iter().collect();
        order.sort_by(|x, y| to_canfdtest(x).total_cmp(&to_canfdtest(y)));
        let mid = order[order.len() / 2];
        let r = mid.client(which);
        let ratio = to_canfdtest(mid);
        let (vs_socket, every_socket) = if which == 0 {
            ("–".to_owned(), "–".to_owned())
        } else {
            (format!("{:.2}×", to_socket(mid)), list(&to_socket))
        };
        let _ = writeln!(
            body,
            "| {label} | {:.0} µs | {:.0} µs | {:.0} µs | {ratio:.2}× | {} | {} | {vs_socket} | {every_socket} |",
            mean_of(r),
            r.first().copied().unwrap_or(f64::NAN) / 1e3,
            r.get(1).copied().unwrap_or(f64::NAN) / 1e3,
            list(&to_canfdtest),
            if ratio <= 1.2 { "met" } else { "**not met**" }
        );
    }
    let canfdtest: Vec<String> = rounds.iter().map(|r| format!("{:.0}", r.canfdtest_us)).collect();
    let _ = writeln!(
        body,
        "\n`canfdtest` took {} µs per frame in the {} rounds. Its generator sleeps 1 ms after each frame it sends (3 ms after every 33rd, `millisleep` in can-utils' `canfdtest.c`) and reads its own frame back before the DUT's, so its time per frame is mostly sleep: the socket client is the stricter floor. In `poll` mode the bridge and the client each keep a vCPU busy, so that row is the bridge's lowest latency at the price of two cores, not an equal-CPU comparison. In `event` mode a round trip takes four scheduler wake-ups (bridge, DUT, bridge, client) where the socket client's takes two (DUT, client).\n",
        canfdtest.join(", "),
        rounds.len()
    );
    let _ = writeln!(
        body,
        "**Sustained load** (cangen → vcan0, the bridge recording every frame with its default 8 MiB receive queue, `candump -r 16777216 -L` alongside as the reference):\n"
    );
    let _ = writeln!(body, "| traffic | frames (candump) | logged by the bridge | lost | duration | rate | logs identical |\n|---|---|---|---|---|---|---|");
    for (name, label) in [
        ("classic", "classic 8-byte, target 8 000 frames/s (1 Mbit/s; `cangen -g 1 -c 240`)"),
        ("fd", "CAN FD 64-byte BRS, target 6 600 frames/s (`cangen -g 1 -c 60`)"),
        ("classic-max", "classic 8-byte, `cangen -g 0` (as fast as it sends: beyond a bus's rate)"),
        ("fd-max", "CAN FD 64-byte BRS, `cangen -g 0`"),
    ] {
        let counts = read(&format!("{name}.counts.txt"))?;
        let nums: Vec<u64> = counts.split_whitespace().filter_map(|w| w.parse().ok()).collect();
        let (dumped, logged) = (nums.first().copied().unwrap_or(0), nums.get(1).copied().unwrap_or(0));
        let secs = real_s(&read(&format!("{name}.time.txt"))?).unwrap_or(f64::NAN);
        let _ = writeln!(
            body,
            "| {label} | {dumped} | {logged} | {} | {secs:.1} s | {:.0} frames/s | {} |",
            dumped.saturating_sub(logged),
            dumped as f64 / secs,
            if counts.contains("identical") { "yes" } else { "no" }
        );
    }
    let _ = writeln!(
        body,
        "\nThe VM's TCG emulation is several times slower than the host; absolute VM times are not a real bus's."
    );
    println!("{body}");
    if let Some(path) = write {
        let p = Path::new(&path);
        let doc = std::fs::read_to_string(p).unwrap_or_default();
        host::io::write_atomic(p, replace_section(&doc, "bridge-bench", &body).as_bytes())?;
        println!("wrote {path}");
    }
    Ok(())
}
