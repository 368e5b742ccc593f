//! `can-bridge`: SocketCAN ↔ iceoryx2, candump replay, vcan set-up.

use anyhow::Context as _;
use can_bridge::bridge::{install_stop_handler, Bridge, STOP};
use can_bridge::config::{BridgeConfig, Flush, Latency, RecordConfig, DEFAULT_MAX_BYTES};
use can_bridge::link;
use can_bridge::port::{self, CanPort};
use can_bridge::replay::{parse_map, replay, ReplayConfig};
use can_bridge::shm;
use clap::{Parser, Subcommand};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::Ordering;

/// How long `replay --to-shm` keeps its publisher after the last frame, ms:
/// far longer than an event-driven bridge takes to wake and receive (tens
/// of µs on the host, a few ms in the TCG VM, docs/benchmarks.md).
const SHM_LINGER_MS: u64 = 500;

#[derive(Parser, Debug)]
#[command(name = "can-bridge", version, about = "hugdrl's SocketCAN <-> iceoryx2 bridge", after_help = EXAMPLES)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

const EXAMPLES: &str = "The bridge, its configuration file and its logs: docs/can-bridge.md

Examples:
  can-bridge run --interface vcan0 --record logs/session.log
  can-bridge run --config bridge.toml
  can-bridge replay logs/session.log --map vcan0=can0 --speed 1
  can-bridge listen --count 100            # what a running bridge publishes on hugdrl/can/rx
  can-bridge vcan vcan0 --fd
  can-bridge link vcan0 down";

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the bridge until SIGINT/SIGTERM; prints its counters on exit.
    Run {
        /// TOML configuration (docs/can-bridge.md); the flags below override
        /// it, and without it their defaults apply.
        #[arg(long)]
        config: Option<PathBuf>,
        /// SocketCAN interface (required without --config).
        #[arg(long, value_parser = interface_name)]
        interface: Option<String>,
        /// candump log to record every frame into [default: none].
        #[arg(long)]
        record: Option<PathBuf>,
        /// Rotate the log beyond this many bytes (0: never) [default:
        /// 104857600].
        #[arg(long)]
        max_bytes: Option<u64>,
        /// Log frames with unconfigured ids too.
        #[arg(long)]
        record_foreign: bool,
        /// Publish every received frame on `<prefix>/can/rx`.
        #[arg(long)]
        raw_rx: bool,
        /// Also decode OBSERVATION (and stop encoding it) and encode GUIDANCE,
        /// for an ECU running on the host side of the bus.
        #[arg(long)]
        ecu_side: bool,
        /// iceoryx2 service prefix [default: hugdrl].
        #[arg(long)]
        prefix: Option<String>,
        /// How the event loop waits: `event` (block on the socket and the
        /// tx event) or `poll` (spin: lowest latency, one core busy)
        /// [default: event].
        #[arg(long)]
        latency: Option<Latency>,
        /// The socket's receive queue in bytes (`rx_buffer_bytes`; 0: the
        /// kernel's default) [default: 33554432].
        #[arg(long)]
        rx_buffer_bytes: Option<u32>,
        /// CPUs the bridge runs on, e.g. `0` or `0,1` (`cpus`; the same CPU
        /// as its clients saves a cross-CPU wake-up per hand-over)
        /// [default: any].
        #[arg(long, value_delimiter = ',')]
        cpus: Option<Vec<usize>>,
        /// Print the counters (log errors and unrecorded frames among them)
        /// to stderr every this many seconds (`health_every_s`; 0: on exit
        /// only) [default: 0].
        #[arg(long)]
        health_every_s: Option<u32>,
    },
    /// Replay a candump log with its timing (like canplayer).
    Replay {
        /// The log.
        log: PathBuf,
        /// Interface mapping FROM=TO (repeatable).
        #[arg(long)]
        map: Vec<String>,
        /// Only replay mapped interfaces.
        #[arg(long)]
        only_mapped: bool,
        /// Speed factor (0: no delays).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Publish on `<prefix>/can/tx` (the bridge sends them) instead of
        /// opening the interfaces.
        #[arg(long)]
        to_shm: bool,
        /// iceoryx2 service prefix.
        #[arg(long, default_value = "hugdrl")]
        prefix: String,
        /// With `--to-shm`: keep the publisher this long after the last
        /// frame, ms, so that subscribers receive it (iceoryx2 drops the
        /// samples of a publisher that has gone before they were received).
        #[arg(long, default_value_t = SHM_LINGER_MS)]
        linger_ms: u64,
    },
    /// Print the frames a running bridge publishes on `<prefix>/can/rx`
    /// (`raw_rx = true`) as candump `-L` lines, like candump reading shared
    /// memory instead of a socket; blocks on the bridge's `rx_event`. Stops
    /// after `--count` frames or on SIGINT/SIGTERM.
    Listen {
        /// iceoryx2 service prefix.
        #[arg(long, default_value = "hugdrl")]
        prefix: String,
        /// The interface name written into each line (the payload carries
        /// none).
        #[arg(long, default_value = "vcan0")]
        interface: String,
        /// Stop after this many frames (0: until stopped).
        #[arg(long, default_value_t = 0)]
        count: u64,
    },
    /// Create a vcan interface and bring it up (needs CAP_NET_ADMIN).
    Vcan {
        /// Name.
        #[arg(value_parser = interface_name)]
        name: String,
        /// Set the CAN FD MTU.
        #[arg(long)]
        fd: bool,
    },
    /// Bring an interface up or down.
    Link {
        /// Name.
        #[arg(value_parser = interface_name)]
        name: String,
        /// up or down.
        state: String,
    },
    /// Remove stale iceoryx2 resources of crashed processes.
    Clean,
    /// Download a signed image into an ECU over UDS on ISO-TP (what `hugdrl
    /// flash` does, for a machine without hugdrl; docs/ecu-update.md).
    Flash {
        /// The signed image (blob + Ed25519 signature).
        image: std::path::PathBuf,
        /// Interface (the project's ISO-TP), `isotp:IFACE` (the kernel's ISO-TP sockets), or an slcan line (`slcan:/dev/ttyACM0`, `slcan:unix:PATH`, `slcan:tcp:HOST:PORT`).
        #[arg(long, default_value = "vcan0", value_parser = flash_link)]
        interface: String,
        /// The inactive slot: a or b.
        #[arg(long, default_value = "b")]
        slot: String,
        /// The ECU's SecurityAccess secret (hex).
        #[arg(long, default_value = "0")]
        secret: String,
        /// CAN FD frames of 64 bytes.
        #[arg(long)]
        fd: bool,
    },
    /// Latency figures: `shm` (one iceoryx2 hop per payload, poll and event
    /// waits, each after the atomic baseline and iceoryx2's own benchmark;
    /// loan-ahead against `send_copy` in `--rounds`; a hop's steps on one
    /// thread), `rtt` (round trips
    /// through a running bridge and an echoing canfdtest DUT) or
    /// `rtt-socket` (the same round trips from a plain SocketCAN client on
    /// `--interface`, no bridge).
    Bench {
        /// shm, rtt or rtt-socket.
        what: String,
        /// Samples.
        #[arg(long, default_value_t = 20_000)]
        n: usize,
        /// iceoryx2 service prefix (rtt).
        #[arg(long, default_value = "hugdrl")]
        prefix: String,
        /// How the rtt client waits for the echo: `event` (blocks on the
        /// bridge's rx event) or `poll` (spins on the subscriber; pair it
        /// with a bridge run with `--latency poll`).
        #[arg(long, default_value = "event")]
        wait: Latency,
        /// CAN interface (rtt-socket).
        #[arg(long, default_value = "vcan0", value_parser = interface_name)]
        interface: String,
        /// Rounds of the publish comparison (shm): each times the atomic
        /// baseline, iceoryx2's own benchmark, a `SteeringSample` hop
        /// published loan-ahead and one published with `send_copy`, `--n`
        /// samples each.
        #[arg(long, default_value_t = 5)]
        rounds: usize,
        /// CPUs the rtt / rtt-socket client runs on, e.g. `0` (as the
        /// bridge's `--cpus`; default: the scheduler's choice).
        #[arg(long, value_delimiter = ',')]
        cpus: Option<Vec<usize>>,
    },
}

/// `--interface` and the interface arguments: a name Linux takes.
fn interface_name(s: &str) -> Result<String, String> {
    link::check_interface_name(s)?;
    Ok(s.to_owned())
}

/// `flash --interface`: an interface name, `isotp:` and one, or `slcan:`
/// and a line.
fn flash_link(s: &str) -> Result<String, String> {
    if s.strip_prefix("slcan:").is_some_and(|spec| !spec.is_empty()) {
        return Ok(s.to_owned());
    }
    interface_name(s.strip_prefix("isotp:").unwrap_or(s))?;
    Ok(s.to_owned())
}

fn main() -> std::process::ExitCode {
    can_bridge::exit::run_main("can-bridge", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Run {
            config,
            interface,
            record,
            max_bytes,
            record_foreign,
            raw_rx,
            ecu_side,
            prefix,
            latency,
            rx_buffer_bytes,
            cpus,
            health_every_s,
        } => {
            let mut cfg = match &config {
                Some(p) => BridgeConfig::load(p)?,
                None => {
                    BridgeConfig::for_interface(interface.as_deref().context("--interface or --config is required")?)
                }
            };
            if let Some(i) = interface {
                cfg.interface = i;
            }
            if let Some(path) = record {
                cfg.record =
                    Some(RecordConfig { path, max_bytes: DEFAULT_MAX_BYTES, flush: Flush::Frame, foreign: false });
            }
            if let Some(r) = &mut cfg.record {
                if let Some(m) = max_bytes {
                    r.max_bytes = m;
                }
                r.foreign |= record_foreign;
            }
            cfg.raw_rx |= raw_rx;
            if let Some(p) = prefix {
                cfg.service_prefix = p;
            }
            if let Some(l) = latency {
                cfg.latency = l;
            }
            if let Some(b) = rx_buffer_bytes {
                cfg.rx_buffer_bytes = b;
            }
            if let Some(c) = cpus {
                cfg.cpus = c;
            }
            if let Some(h) = health_every_s {
                cfg.health_every_s = h;
            }
            if ecu_side {
                use can_bridge::config::MessageKind as K;
                cfg.decode = vec![K::Steering, K::Observation];
                cfg.encode = vec![K::Guidance];
            }
            install_stop_handler();
            let mut bridge = Bridge::new(cfg.clone()).context("starting the bridge")?;
            if !bridge.is_open() {
                eprintln!("can-bridge: {} not available yet; retrying every 100 ms", cfg.interface);
            }
            eprintln!("can-bridge: {} <-> iceoryx2 {}/*", cfg.interface, cfg.service_prefix);
            bridge.run()?;
            eprintln!("can-bridge: stopped: {}", bridge.stats());
            Ok(())
        }
        Cmd::Replay { log, map, only_mapped, speed, to_shm, prefix, linger_ms } => {
            let cfg = ReplayConfig { map: parse_map(&map)?, only_mapped, speed };
            let file = std::io::BufReader::new(
                std::fs::File::open(&log).with_context(|| format!("opening {}", log.display()))?,
            );
            install_stop_handler();
            let stats = if to_shm {
                let node = shm::node("can-replay")?;
                let names = shm::Names { prefix };
                let mut publisher = shm::loan_ahead::<shm::RawFrame>(&node, &names.of(shm::service::RAW_TX))?;
                let notifier = shm::notifier(&node, &names.of(shm::service::TX_EVENT))?;
                let stats = replay(file, &cfg, |_, f| {
                    anyhow::ensure!(!STOP.load(Ordering::SeqCst), "stopped by a signal");
                    let ok = publisher.send(*f).is_ok();
                    let _ = notifier.notify();
                    Ok(ok)
                });
                // The publisher (and its samples) must outlive the
                // subscribers' receive: iceoryx2 rejects the samples of a
                // publisher that has gone (its PR #365), and a bridge
                // starved of CPU may not have received them yet.
                std::thread::sleep(std::time::Duration::from_millis(linger_ms));
                drop(publisher);
                stats
            } else {
                let mut ports: HashMap<String, CanPort> = HashMap::new();
                replay(file, &cfg, |iface, f| {
                    anyhow::ensure!(!STOP.load(Ordering::SeqCst), "stopped by a signal");
                    if !ports.contains_key(iface) {
                        link::check_interface_name(iface).map_err(|e| anyhow::anyhow!("{iface:?}: {e}"))?;
                        let port = CanPort::open(iface).map_err(|e| match e.to_string() {
                            m if m.contains(iface) => anyhow::anyhow!(m),
                            m => anyhow::anyhow!("interface {iface}: {m}"),
                        })?;
                        ports.insert(iface.to_owned(), port);
                    }
                    Ok(ports.get(iface).is_some_and(|p| p.send(f).is_ok()))
                })
            }
            .with_context(|| format!("replaying {}", log.display()))?;
            eprintln!(
                "can-bridge replay: sent {} skipped {} failed {} max late {} us",
                stats.sent, stats.skipped, stats.failed, stats.max_late_us
            );
            if stats.xl_skipped > 0 {
                eprintln!("can-bridge replay: {} CAN XL frames not sent (no CAN XL socket)", stats.xl_skipped);
            }
            if stats.log_dropped > 0 {
                eprintln!(
                    "can-bridge replay: the log says {} frames were dropped when it was recorded",
                    stats.log_dropped
                );
            }
            anyhow::ensure!(stats.failed == 0, "{} frames could not be sent", stats.failed);
            Ok(())
        }
        Cmd::Listen { prefix, interface, count } => listen(&prefix, &interface, count),
        Cmd::Vcan { name, fd } => link::create_vcan(&name, fd),
        Cmd::Flash { image, interface, slot, secret, fd } => {
            use can_bridge::diag;
            let slot = diag::parse_slot(&slot).with_context(|| format!("--slot {slot:?}: expected a or b"))?;
            let secret = diag::parse_secret(&secret)
                .with_context(|| format!("--secret {secret:?}: expected up to 8 hex digits"))?;
            let bytes = std::fs::read(&image).with_context(|| format!("reading {}", image.display()))?;
            let r = diag::open_tester(&interface, fd)
                .with_context(|| format!("--interface {interface}"))?
                .flash(&bytes, slot, secret, |_, _| {})
                .with_context(|| format!("flashing {} over {interface}", image.display()))?;
            println!(
                "flashed {} bytes into slot {slot:?} in {} blocks, {} frames, {:.3} s: checked and activated",
                r.bytes,
                r.blocks,
                r.frames,
                r.elapsed.as_secs_f64()
            );
            Ok(())
        }
        Cmd::Link { name, state } => match state.as_str() {
            "up" => link::set_link(&name, true),
            "down" => link::set_link(&name, false),
            other => anyhow::bail!("link state {other:?}: expected up or down"),
        },
        Cmd::Bench { what, n, prefix, wait, interface, rounds, cpus } => {
            if let Some(c) = cpus {
                anyhow::ensure!(what != "shm", "--cpus: bench shm places its own threads");
                can_bridge::affinity::pin_current_thread(&c).context("--cpus")?;
            }
            use can_bridge::bench::{atomic_hop, bridge_rtt, hop_latency, hop_steps, Publish};
            use can_bridge::shm::{GuidanceMsg, ObservationMsg, RawFrame, SteeringSample};
            use iceoryx2::prelude::ZeroCopySend;
            match what.as_str() {
                "shm" => {
                    use can_bridge::bench::{iceoryx2_reference_hop, Percentiles, REFERENCE_PAYLOAD_BYTES};
                    /// One `hop NAME WAIT PUBLISH MEDIAN P99 MEAN N BASELINE
                    /// REFERENCE` line (ns; `-` where a figure does not exist).
                    fn print_hop(name: &str, mode: &str, how: &str, p: &Percentiles, base: f64, reference: f64) {
                        let ns = |v: f64| if v.is_nan() { "-".to_owned() } else { format!("{v:.0}") };
                        println!(
                            "hop {name} {mode} {how} {} {} {} {} {} {}",
                            ns(p.median_ns),
                            ns(p.p99_ns),
                            ns(p.mean_ns),
                            p.n,
                            ns(base),
                            ns(reference)
                        );
                    }
                    /// The two floors timed right before a row: the atomic
                    /// baseline and iceoryx2's own benchmark, because the
                    /// machine's hand-off cost drifts within a run
                    /// (docs/benchmarks.md).
                    fn floors(n: usize) -> anyhow::Result<(f64, f64)> {
                        let base = atomic_hop(n).median_ns;
                        Ok((base, iceoryx2_reference_hop(n, REFERENCE_PAYLOAD_BYTES)?))
                    }
                    fn row<T>(name: &str, n: usize, event: bool, how: Publish) -> anyhow::Result<()>
                    where
                        T: Copy + Default + std::fmt::Debug + ZeroCopySend + Send + 'static,
                    {
                        let (base, reference) = floors(n)?;
                        let p = hop_latency::<T>(name, n, event, how)?;
                        print_hop(name, if event { "event" } else { "poll" }, how.name(), &p, base, reference);
                        Ok(())
                    }
                    let (base, reference) = floors(n)?;
                    print_hop("atomic-baseline", "poll", "-", &atomic_hop(n), base, reference);
                    // iceoryx2's benchmark has a mean only (no clock read
                    // inside its loop).
                    let (base, reference) = floors(n)?;
                    let own = Percentiles { median_ns: f64::NAN, p99_ns: f64::NAN, mean_ns: reference, n };
                    print_hop("iceoryx2-benchmark", "poll", "loan-ahead", &own, base, reference);
                    let la = Publish::LoanAhead;
                    for event in [false, true] {
                        row::<SteeringSample>("SteeringSample", n, event, la)?;
                        row::<GuidanceMsg>("GuidanceMsg", n, event, la)?;
                        row::<ObservationMsg>("ObservationMsg", n, event, la)?;
                        row::<RawFrame>("RawFrame", n, event, la)?;
                    }
                    row::<SteeringSample>("SteeringSample", n, false, Publish::SendCopy)?;
                    // Neighbours in time: the two ways of publishing in turn.
                    for r in 1..=rounds {
                        let (base, reference) = floors(n)?;
                        let ahead = hop_latency::<SteeringSample>("round-la", n, false, la)?.median_ns;
                        let copy = hop_latency::<SteeringSample>("round-sc", n, false, Publish::SendCopy)?.median_ns;
                        println!(
                            "round {r} baseline {base:.0} reference {reference:.0} loan-ahead {ahead:.0} send_copy {copy:.0}"
                        );
                    }
                    for (name, s) in [
                        ("SteeringSample", hop_steps::<SteeringSample>("SteeringSample", n)?),
                        ("RawFrame", hop_steps::<RawFrame>("RawFrame", n)?),
                    ] {
                        println!(
                            "steps {name} loan {:.0} send {:.0} receive {:.0} release {:.0} empty-receive {:.0} clock {:.0}",
                            s.loan_ns, s.send_ns, s.receive_ns, s.release_ns, s.empty_receive_ns, s.clock_ns
                        );
                    }
                }
                "rtt" => {
                    let r = bridge_rtt(&prefix, n, wait == Latency::Poll)?;
                    let mode = if wait == Latency::Poll { "poll" } else { "event" };
                    let (p, e) = (r.round_trip, r.echo_to_client);
                    println!("rtt bridge {:.0} {:.0} {:.0} {} {mode}", p.median_ns, p.p99_ns, p.mean_ns, p.n);
                    println!(
                        "echo-to-client bridge {:.0} {:.0} {:.0} {} {mode}",
                        e.median_ns, e.p99_ns, e.mean_ns, e.n
                    );
                }
                "rtt-socket" => {
                    let r = can_bridge::bench::socket_rtt(&interface, n)?;
                    let (p, e) = (r.round_trip, r.echo_to_client);
                    println!("rtt socket {:.0} {:.0} {:.0} {} blocking", p.median_ns, p.p99_ns, p.mean_ns, p.n);
                    println!(
                        "echo-to-client socket {:.0} {:.0} {:.0} {} blocking",
                        e.median_ns, e.p99_ns, e.mean_ns, e.n
                    );
                }
                other => anyhow::bail!("bench {other:?}: expected shm, rtt or rtt-socket"),
            }
            Ok(())
        }
        Cmd::Clean => {
            let n = shm::clean_stale_nodes()?;
            eprintln!("can-bridge: cleaned {n} dead iceoryx2 nodes");
            Ok(())
        }
    }
}

/// `can-bridge listen`: every frame of `<prefix>/can/rx` to stdout as a
/// candump line, written (and so safe from a kill) once per wake-up.
fn listen(prefix: &str, interface: &str, count: u64) -> anyhow::Result<()> {
    use std::io::Write as _;
    install_stop_handler();
    // A client that crashed before this one left its node behind: say so.
    let (node, cleaned) = shm::node_after_cleanup("can-listen")?;
    if cleaned > 0 {
        eprintln!("can-bridge listen: cleaned {cleaned} dead iceoryx2 nodes");
    }
    let names = shm::Names { prefix: prefix.into() };
    let sub = shm::subscriber::<shm::RawFrame>(&node, &names.of(shm::service::RAW_RX))?;
    let rx_event = shm::listener(&node, &names.of(shm::service::RX_EVENT))?;
    eprintln!("can-bridge listen: {prefix}/{} -> stdout", shm::service::RAW_RX);
    let mut out = std::io::stdout().lock();
    let mut line = Vec::with_capacity(256);
    let mut seen = 0_u64;
    while !STOP.load(Ordering::SeqCst) && (count == 0 || seen < count) {
        // Woken by the bridge after it publishes; the timeout bounds how
        // long a stop request waits.
        let _ = rx_event.timed_wait(|_| {}, std::time::Duration::from_millis(100));
        line.clear();
        while count == 0 || seen < count {
            match sub.receive() {
                Ok(Some(sample)) => {
                    port::append_log_line(&mut line, interface, sample.payload());
                    seen += 1;
                }
                Ok(None) => break,
                Err(e) => anyhow::bail!("receiving on {prefix}/{}: {e:?}", shm::service::RAW_RX),
            }
        }
        out.write_all(&line).and_then(|()| out.flush()).context("writing to stdout")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn run_help_states_the_configuration_defaults() {
        let mut cmd = Cli::command();
        let run = cmd.find_subcommand_mut("run").expect("run");
        let help = run.render_long_help().to_string().split_whitespace().collect::<Vec<_>>().join(" ");
        let d = BridgeConfig::for_interface("vcan0");
        for want in [
            format!("[default: {DEFAULT_MAX_BYTES}]"),
            format!("[default: {}]", d.rx_buffer_bytes),
            format!("[default: {}]", d.service_prefix),
            "[default: event]".to_owned(),
        ] {
            assert!(help.contains(&want), "{want} not in: {help}");
        }
        assert!(Cli::command().render_long_help().to_string().contains("docs/can-bridge.md"));
    }
}
