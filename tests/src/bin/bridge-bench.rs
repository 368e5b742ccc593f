//! `cargo run --release -p hugdrl-tests --bin bridge-bench [-- --write docs/benchmarks.md]`
//!
//! The bridge's figures: one iceoryx2 hop per payload on the host (with a
//! spinning-atomic ping-pong as the same run's baseline), then in the HIL VM
//! the round trip through the bridge against can-utils' `canfdtest` doing
//! the same round trip, and sustained load at classic and CAN FD bus
//! saturation with the frames counted on both sides.

use anyhow::{Context, Result};
use can_bridge::bench::{HOP_REFERENCE_RATIO_TARGET, HOP_TARGET_NS};
use hugdrl_sim::io::replace_section;
use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

/// One `hop NAME WAIT PUBLISH MEDIAN P99 MEAN N BASELINE REFERENCE` line
/// of `can-bridge bench shm` (ns; BASELINE: the atomic hop just before it;
/// REFERENCE: iceoryx2's own benchmark just before it; `-`, read as NaN,
/// where a figure does not exist).
struct Hop {
    name: String,
    wait: String,
    publish: String,
    median: f64,
    p99: f64,
    mean: f64,
    baseline: f64,
    reference: f64,
}

fn hops(text: &str) -> Vec<Hop> {
    let num = |f: Option<&&str>| f.and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
    text.lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f.first() == Some(&"hop") && f.len() >= 9).then(|| Hop {
                name: f[1].to_owned(),
                wait: f[2].to_owned(),
                publish: f[3].to_owned(),
                median: num(f.get(4)),
                p99: num(f.get(5)),
                mean: num(f.get(6)),
                baseline: num(f.get(8)),
                reference: num(f.get(9)),
            })
        })
        .collect()
}

/// The `round R baseline B reference X loan-ahead L send_copy C` lines
/// (ns).
fn publish_rounds(text: &str) -> Vec<[f64; 4]> {
    text.lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f.first() == Some(&"round") && f.len() >= 10)
                .then(|| [3, 5, 7, 9].map(|i| f[i].parse().unwrap_or(f64::NAN)))
        })
        .collect()
}

/// `v` ns as µs with two decimals, or `–` where it does not exist.
fn us(v: f64) -> String {
    if v.is_nan() {
        "–".into()
    } else {
        format!("{:.2} µs", v / 1e3)
    }
}

/// The `steps NAME loan L send S receive R release D empty-receive E clock
/// C` line of `name` as (step, ns) pairs.
fn steps(text: &str, name: &str) -> Vec<(String, f64)> {
    text.lines()
        .find(|l| l.starts_with(&format!("steps {name} ")))
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().skip(2).collect();
            f.chunks(2).filter_map(|c| Some((c.first()?.to_string(), c.get(1)?.parse().ok()?))).collect()
        })
        .unwrap_or_default()
}

/// The MEDIAN P99 MEAN N (ns) of the first `KIND CLIENT MEDIAN P99 MEAN N
/// MODE` line of `text` (`rtt`, `echo-to-client`); empty without one.
fn figures(text: &str, kind: &str) -> Vec<f64> {
    text.lines()
        .find(|l| l.split_whitespace().next() == Some(kind))
        .map(|l| l.split_whitespace().skip(2).take(4).map(|v| v.parse().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

/// busybox `time` output: `real\t0m 1.23s`.
fn real_s(text: &str) -> Option<f64> {
    let l = text.lines().find(|l| l.trim_start().starts_with("real"))?;
    let v = l.split_whitespace().skip(1).collect::<String>();
    let (m, s) = v.split_once('m')?;
    Some(m.parse::<f64>().ok()? * 60.0 + s.trim_end_matches('s').parse::<f64>().ok()?)
}

/// One round of the VM's round-trip bench: `canfdtest` alone (µs per
/// frame), the plain socket client and the bridge's two modes with the
/// scheduler's placement, then `canfdtest`, the socket client and the
/// `event` bridge all on vCPU 0.
struct RttRound {
    canfdtest_us: f64,
    canfdtest_cpu0_us: f64,
    /// Per client (see [`RttRound::CLIENTS`]): the round trip's and the
    /// echo-to-client part's median, p99, mean (ns) and count.
    clients: [(Vec<f64>, Vec<f64>); 5],
    n: f64,
}

impl RttRound {
    /// The clients' files, in the order of `clients`, and whether they ran
    /// on vCPU 0.
    const CLIENTS: [(&'static str, bool); 5] =
        [("rtt_socket", false), ("rtt", false), ("rtt_poll", false), ("rtt_socket_cpu0", true), ("rtt_cpu0", true)];

    /// The round-trip figures of client `which`.
    fn client(&self, which: usize) -> &[f64] {
        &self.clients[which].0
    }

    /// `canfdtest`'s µs per frame with the placement of client `which`.
    fn canfdtest_for(&self, which: usize) -> f64 {
        if Self::CLIENTS[which].1 {
            self.canfdtest_cpu0_us
        } else {
            self.canfdtest_us
        }
    }

    /// The index of the socket client with the placement of client `which`.
    fn socket_of(which: usize) -> usize {
        if Self::CLIENTS[which].1 {
            3
        } else {
            0
        }
    }

    /// The socket client with the placement of client `which`.
    fn socket_for(&self, which: usize) -> &[f64] {
        self.client(Self::socket_of(which))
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
    let host_text = String::from_utf8_lossy(&out.stdout).into_owned();
    let host_hops = hops(&host_text);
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
    // (round trip, echo to client) of one client's file.
    let rtt_of = |file: &str| -> Result<(Vec<f64>, Vec<f64>)> {
        let text = read(file)?;
        Ok((figures(&text, "rtt"), figures(&text, "echo-to-client")))
    };
    let mut rounds = Vec::new();
    for i in 1.. {
        if !b.join(format!("rtt.{i}.txt")).exists() {
            break;
        }
        let [c0, c1, c2, c3, c4] = RttRound::CLIENTS.map(|(file, _)| rtt_of(&format!("{file}.{i}.txt")));
        let clients = [c0?, c1?, c2?, c3?, c4?];
        let n = clients[1].0.get(3).copied().unwrap_or(0.0);
        let per_frame = |file: &str| -> Result<f64> {
            let s = real_s(&read(&format!("{file}.{i}.txt"))?).with_context(|| format!("{file}, round {i}"))?;
            Ok(s * 1e6 / n.max(1.0))
        };
        rounds.push(RttRound {
            canfdtest_us: per_frame("canfdtest_time")?,
            canfdtest_cpu0_us: per_frame("canfdtest_time_cpu0")?,
            clients,
            n,
        });
    }
    anyhow::ensure!(!rounds.is_empty(), "no round-trip rounds in {}", b.display());

    let mut body = String::new();
    let _ = writeln!(body, "Measured by `cargo run --release -p hugdrl-tests --bin bridge-bench`.\n");
    let _ = writeln!(
        body,
        "**One iceoryx2 hop** (publish → receive, half a ping-pong between two threads with their own nodes on `ipc` services; 50 000 samples a row on the host, 20 000 in the VM). Targets, in `poll` mode: a median of at most {:.0} µs (the issue's), and a mean of at most {:.0}× that of iceoryx2's own benchmark run right before the row (the same target as a ratio to a baseline of the same run: the issue's 1 µs over iceoryx2's published 0.1–0.2 µs, the stricter end). `loan-ahead` publishes as the bridge does (`shm::LoanAhead`: the sample for the next send is loaned right after a send); `send_copy` loans on every send. Each host row is preceded by two floors, because this machine's cross-core hand-off cost changes within a run: the atomic baseline (two threads handing one atomic back and forth) and iceoryx2's publish-subscribe benchmark (`benchmarks/publish-subscribe` of the iceoryx2 repository, rebuilt in `can_bridge::bench::iceoryx2_reference_hop`: one publisher and one subscriber, buffer 1, threads pinned to CPUs 0 and 1, an {}-byte payload that is never touched, a mean over the whole run).\n",
        HOP_TARGET_NS / 1e3,
        HOP_REFERENCE_RATIO_TARGET,
        can_bridge::bench::REFERENCE_PAYLOAD_BYTES,
    );
    let _ = writeln!(
        body,
        "| payload | wait | publish | host median | host p99 | host mean | atomic baseline before it | iceoryx2's benchmark before it | mean ÷ benchmark | target ≤ {:.0} µs median | target ≤ {:.0}× benchmark | VM (TCG) median | VM p99 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        HOP_TARGET_NS / 1e3,
        HOP_REFERENCE_RATIO_TARGET,
    );
    for h in &host_hops {
        let vm = vm_hops.iter().find(|v| v.name == h.name && v.wait == h.wait && v.publish == h.publish);
        let floor = h.name == "atomic-baseline" || h.name == "iceoryx2-benchmark";
        let judged = h.wait == "poll" && !floor;
        let ratio = h.mean / h.reference;
        let verdict = |met: bool| {
            if !judged {
                "–"
            } else if met {
                "met"
            } else {
                "**not met**"
            }
        };
        let _ = writeln!(
            body,
            "| {} | {} | {} | {} | {} | {} | {:.0} ns | {} | {} | {} | {} | {} | {} |",
            h.name,
            h.wait,
            h.publish,
            us(h.median),
            us(h.p99),
            us(h.mean),
            h.baseline,
            us(h.reference),
            if floor { "–".into() } else { format!("{ratio:.2}") },
            verdict(h.median <= HOP_TARGET_NS),
            verdict(ratio <= HOP_REFERENCE_RATIO_TARGET),
            vm.map_or("–".into(), |v| us(v.median)),
            vm.map_or("–".into(), |v| us(v.p99)),
        );
    }
    let host_rounds = publish_rounds(&host_text);
    if !host_rounds.is_empty() {
        let _ = writeln!(
            body,
            "\n**Loan-ahead against `send_copy`** (`SteeringSample`, `poll`; {} rounds on the host, each the atomic baseline and iceoryx2's benchmark (a mean), then a hop of each kind, medians):\n",
            host_rounds.len()
        );
        let _ = writeln!(
            body,
            "| round | atomic baseline | iceoryx2's benchmark | loan-ahead | send_copy | loan-ahead ÷ send_copy |\n|---|---|---|---|---|---|"
        );
        for (i, [b, rf, la, sc]) in host_rounds.iter().enumerate() {
            let _ =
                writeln!(body, "| {} | {b:.0} ns | {} | {} | {} | {:.2} |", i + 1, us(*rf), us(*la), us(*sc), la / sc);
        }
    }
    let st = steps(&host_text, "SteeringSample");
    if !st.is_empty() {
        let get = |k: &str| st.iter().find(|(n, _)| n == k).map_or(f64::NAN, |(_, v)| *v);
        let _ = writeln!(
            body,
            "\n**One hop's steps on one thread** (`SteeringSample`, no hand-off between cores; means of 50 000 with the {:.0} ns of a clock read taken out): loan and write {:.0} ns, send {:.0} ns, receive {:.0} ns, release {:.0} ns; a `receive` that finds nothing (one poll of a spinning subscriber) {:.0} ns.",
            get("clock"),
            get("loan"),
            get("send"),
            get("receive"),
            get("release"),
            get("empty-receive"),
        );
    }
    let _ = writeln!(body);
    let n_rtt = rounds[0].n;
    let _ = writeln!(
        body,
        "**Round trip through the bridge** in the VM (TCG, 2 vCPUs): a frame published on `hugdrl/can/tx`, sent by the bridge, echoed by `canfdtest`'s DUT, received by the bridge and published on `hugdrl/can/rx`. {} rounds, each timing {n_rtt:.0} round trips of `canfdtest -g -f 1` alone, of a plain SocketCAN client (`can-bridge bench rtt-socket`: send, `poll(2)`, read; no bridge), then of the bridge in `event` mode and in `poll` mode, all against the same DUT and placed by the scheduler; then `canfdtest` (generator and DUT under `taskset -c 0`), the socket client and the `event` bridge again with every process on vCPU 0 (the bridge and the clients with `--cpus 0`). A ratio is a mean over another's mean in the same round and placement, and each row is the round with its median ratio to `canfdtest`. \"After the echo reached vcan0\" is the median time from the echo's kernel receive timestamp (`SO_TIMESTAMPNS`, as the DUT's frame enters vcan0) to the client holding it: for the bridge its wake-up, read, publish and notify and the client's wake-up, for the socket client its own wake-up and read; the rest of the round trip is the way out and the DUT. Target: ratio to `canfdtest` ≤ 1.2×.\n",
        rounds.len()
    );
    let _ = writeln!(
        body,
        "| client | mean | median | p99 | of the median, after the echo reached vcan0 | ratio to canfdtest | every round | target ≤ 1.2× | ratio to the socket client | every round |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    let mean_of = |v: &[f64]| v.get(2).copied().unwrap_or(f64::NAN) / 1e3;
    for (label, which) in [
        ("plain SocketCAN client, no bridge", 0),
        ("bridge, `event` (block on the socket and iceoryx2 events; the default)", 1),
        ("bridge, `poll` (`--latency poll`: bridge and client spin)", 2),
        ("plain SocketCAN client, all on vCPU 0", 3),
        ("bridge, `event`, all on vCPU 0 (`--cpus 0`)", 4),
    ] {
        let to_canfdtest = |r: &RttRound| mean_of(r.client(which)) / r.canfdtest_for(which);
        let to_socket = |r: &RttRound| mean_of(r.client(which)) / mean_of(r.socket_for(which));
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
        let (vs_socket, every_socket) = if RttRound::socket_of(which) == which {
            ("–".to_owned(), "–".to_owned())
        } else {
            (format!("{:.2}×", to_socket(mid)), list(&to_socket))
        };
        let median = r.first().copied().unwrap_or(f64::NAN);
        let echo = mid.clients[which].1.first().copied().unwrap_or(f64::NAN);
        let _ = writeln!(
            body,
            "| {label} | {:.0} µs | {:.0} µs | {:.0} µs | {:.0} µs ({:.0} %) | {ratio:.2}× | {} | {} | {vs_socket} | {every_socket} |",
            mean_of(r),
            median / 1e3,
            r.get(1).copied().unwrap_or(f64::NAN) / 1e3,
            echo / 1e3,
            100.0 * echo / median,
            list(&to_canfdtest),
            if ratio <= 1.2 { "met" } else { "**not met**" }
        );
    }
    let canfdtest: Vec<String> = rounds.iter().map(|r| format!("{:.0}", r.canfdtest_us)).collect();
    let canfdtest_cpu0: Vec<String> = rounds.iter().map(|r| format!("{:.0}", r.canfdtest_cpu0_us)).collect();
    let _ = writeln!(
        body,
        "\n`canfdtest` took {} µs per frame in the {} rounds ({} on vCPU 0). Its generator sleeps 1 ms after each frame it sends (3 ms after every 33rd, `millisleep` in can-utils' `canfdtest.c`) and reads its own frame back before the DUT's, so its time per frame is mostly sleep: the socket client is the stricter floor. In `poll` mode the bridge and the client each keep a vCPU busy, so that row is the bridge's lowest latency at the price of two cores, not an equal-CPU comparison. In `event` mode a round trip takes four scheduler wake-ups (bridge, DUT, bridge, client) where the socket client's takes two (DUT, client). Placed by the scheduler, a wake-up can land on the other vCPU, which must then leave its idle loop (an inter-processor interrupt, and under TCG a host thread to wake, late when the host is busy); on vCPU 0 each is a context switch on one vCPU.\n",
        canfdtest.join(", "),
        rounds.len(),
        canfdtest_cpu0.join(", ")
    );
    let _ = writeln!(
        body,
        "**Sustained load** (cangen → vcan0, the bridge recording every frame with its default {} MiB receive queue, `candump -r 33554432 -L` alongside as the reference):\n",
        can_bridge::config::DEFAULT_RX_BUFFER_BYTES >> 20
    );
    let _ = writeln!(body, "| traffic | frames (candump) | logged by the bridge | lost | duration | rate | logs identical | target: no frame lost, at the bus's rate or above |\n|---|---|---|---|---|---|---|---|");
    for (name, label, target_rate) in [
        ("classic", "classic 8-byte for 60 s, target 8 000 frames/s (1 Mbit/s; `cangen -g 1 -c 1000`)", 8000.0),
        ("fd", "CAN FD 64-byte BRS for 60 s, target 6 600 frames/s (`cangen -g 1 -c 400`)", 6600.0),
        ("classic-max", "classic 8-byte, `cangen -g 0` for 25 s (as fast as it sends)", 0.0),
        ("fd-max", "CAN FD 64-byte BRS, `cangen -g 0` for 25 s", 0.0),
    ] {
        let counts = read(&format!("{name}.counts.txt"))?;
        let nums: Vec<u64> = counts.split_whitespace().filter_map(|w| w.parse().ok()).collect();
        let (dumped, logged) = (nums.first().copied().unwrap_or(0), nums.get(1).copied().unwrap_or(0));
        let secs = real_s(&read(&format!("{name}.time.txt"))?).unwrap_or(f64::NAN);
        let rate = dumped as f64 / secs;
        let identical = counts.contains("identical");
        let met = identical && dumped > 0 && dumped == logged && rate >= target_rate;
        let _ = writeln!(
            body,
            "| {label} | {dumped} | {logged} | {} | {secs:.1} s | {rate:.0} frames/s | {} | {} |",
            dumped.saturating_sub(logged),
            if identical { "yes" } else { "no" },
            if met { "met" } else { "**not met**" }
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
        hugdrl_sim::io::write_atomic(p, replace_section(&doc, "bridge-bench", &body).as_bytes())?;
        println!("wrote {path}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hop_lines_read_missing_figures_as_nan_and_rounds_read_the_reference() {
        let text = "hop iceoryx2-benchmark poll loan-ahead - - 534 50000 70 534\n\
                    hop SteeringSample poll loan-ahead 572 716 596 50000 70 501\n\
                    hop short line\n\
                    round 1 baseline 70 reference 502 loan-ahead 606 send_copy 746\n";
        let h = hops(text);
        assert_eq!(h.len(), 2);
        assert!(h[0].median.is_nan() && h[0].p99.is_nan());
        assert_eq!((h[0].mean, h[0].reference), (534.0, 534.0));
        assert_eq!(
            (h[1].name.as_str(), h[1].median, h[1].mean, h[1].baseline, h[1].reference),
            ("SteeringSample", 572.0, 596.0, 70.0, 501.0)
        );
        assert_eq!(publish_rounds(text), vec![[70.0, 502.0, 606.0, 746.0]]);
        assert_eq!((us(f64::NAN), us(1234.0)), ("–".to_owned(), "1.23 µs".to_owned()));
        let rtt =
            "rtt bridge 1407590 3977390 1603788 2000 event\necho-to-client bridge 607860 1252920 670937 2000 event\n";
        assert_eq!(figures(rtt, "rtt"), vec![1407590.0, 3977390.0, 1603788.0, 2000.0]);
        assert_eq!(figures(rtt, "echo-to-client"), vec![607860.0, 1252920.0, 670937.0, 2000.0]);
        assert!(figures("rtt socket 1 2 3 4 blocking\n", "echo-to-client").is_empty());
    }

    #[test]
    fn a_client_on_vcpu_0_is_compared_with_canfdtest_and_the_socket_client_on_vcpu_0() {
        let client = |mean: f64| (vec![0.0, 0.0, mean, 2000.0], Vec::new());
        let r = RttRound {
            canfdtest_us: 1600.0,
            canfdtest_cpu0_us: 1800.0,
            clients: [client(300.0), client(1000.0), client(500.0), client(350.0), client(900.0)],
            n: 2000.0,
        };
        for (which, canfdtest, socket) in
            [(0, 1600.0, 300.0), (1, 1600.0, 300.0), (2, 1600.0, 300.0), (3, 1800.0, 350.0), (4, 1800.0, 350.0)]
        {
            assert_eq!(r.canfdtest_for(which), canfdtest, "client {which}");
            assert_eq!(r.socket_for(which)[2], socket, "client {which}");
        }
        assert_eq!(r.client(4)[2], 900.0);
        assert_eq!(RttRound::CLIENTS[4], ("rtt_cpu0", true));
    }
}
