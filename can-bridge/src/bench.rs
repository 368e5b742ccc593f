//! Latency figures of the bridge (`can-bridge bench …`, written to
//! `docs/benchmarks.md` by `tests/src/bin/bridge-bench.rs`).
//!
//! * [`hop_latency`]: one iceoryx2 hop (publish → receive) for a payload,
//!   measured as half a ping-pong round trip between two threads with their
//!   own nodes and ports on `ipc` services (shared memory, as between
//!   processes). `poll`: the receivers spin on `receive`; `event`: they
//!   block on the event service, as the bridge does by default. Either
//!   side publishes loan-ahead (as the bridge does) or with `send_copy`
//!   ([`Publish`]).
//! * [`hop_steps`]: the same hop's steps on one thread (loan, send,
//!   receive, release, an empty poll): its code without the hand-off
//!   between cores.
//! * [`atomic_hop`]: the machine's floor for that hand-off.
//! * [`iceoryx2_reference_hop`]: iceoryx2's own publish-subscribe
//!   benchmark, run in the same process: what iceoryx2 itself achieves on
//!   this machine at this moment, the reference of the hop target
//!   ([`HOP_TARGET_NS`], [`HOP_REFERENCE_RATIO_TARGET`]).
//! * [`bridge_rtt`]: a frame published on `can/tx`, sent by a running
//!   bridge, echoed by a peer on the bus (can-utils' `canfdtest` DUT: id+1,
//!   data+1), received by the bridge and published on `can/rx`.
//! * [`socket_rtt`]: the same round trip from a plain SocketCAN client (no
//!   bridge, no iceoryx2): the floor the bridge's round trip is compared
//!   with. `canfdtest -g` cannot be that floor: its generator sleeps 1 ms
//!   after every frame it sends (3 ms after every 33rd), so its time per
//!   frame is mostly those sleeps.

use crate::shm::{self, service, RawFrame};
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// The hop target: median ≤ 1 µs in `poll` mode, ns.
pub const HOP_TARGET_NS: f64 = 1000.0;

/// The same target as a ratio to iceoryx2's own benchmark in the same run
/// (the guide's form of a speed target): the issue sets 1 µs against
/// iceoryx2's published 0.1–0.2 µs per hop, and 1 µs ÷ 0.2 µs = 5 is the
/// stricter of the two ratios. Compared like for like: the hop's mean over
/// [`iceoryx2_reference_hop`]'s mean (it has no other figure).
pub const HOP_REFERENCE_RATIO_TARGET: f64 = 5.0;

/// Round trips ([`bridge_rtt`], [`socket_rtt`]), ns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoundTrips {
    /// Send to echo received, by the client's clock.
    pub round_trip: Percentiles,
    /// The part of it after the echo reached the CAN interface: from the
    /// echo's kernel receive timestamp (`SO_TIMESTAMPNS`, taken as the DUT's
    /// frame enters vcan0) to the client holding it. For the bridge: its
    /// wake-up, read, publish and notify, and the client's wake-up; for the
    /// socket client its own wake-up and read. Both clocks are
    /// `CLOCK_REALTIME`.
    pub echo_to_client: Percentiles,
}

/// Median and 99th percentile, ns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Percentiles {
    /// Median.
    pub median_ns: f64,
    /// 99th percentile.
    pub p99_ns: f64,
    /// Mean.
    pub mean_ns: f64,
    /// Samples.
    pub n: usize,
}

/// Percentiles of `v` (sorted in place).
#[must_use]
pub fn percentiles(v: &mut [f64]) -> Percentiles {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v.get(((v.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(f64::NAN);
    Percentiles {
        median_ns: at(0.5),
        p99_ns: at(0.99),
        mean_ns: v.iter().sum::<f64>() / v.len().max(1) as f64,
        n: v.len(),
    }
}

/// How a benchmark's sender publishes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Publish {
    /// [`shm::LoanAhead`]: the sample loaned after the previous send, as
    /// the bridge publishes (and iceoryx2's own benchmark).
    LoanAhead,
    /// `Publisher::send_copy`: a loan on every send, before the copy.
    SendCopy,
}

impl Publish {
    /// The name the benchmark prints.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::LoanAhead => "loan-ahead",
            Self::SendCopy => "send_copy",
        }
    }
}

/// A publisher of either kind.
enum Sender<T: std::fmt::Debug + ZeroCopySend + 'static> {
    LoanAhead(shm::LoanAhead<T>),
    SendCopy(iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>),
}

impl<T: Copy + std::fmt::Debug + ZeroCopySend + 'static> Sender<T> {
    fn new(node: &Node<ipc::Service>, name: &str, how: Publish) -> anyhow::Result<Self> {
        Ok(match how {
            Publish::LoanAhead => Self::LoanAhead(shm::loan_ahead::<T>(node, name)?),
            Publish::SendCopy => Self::SendCopy(shm::publisher::<T>(node, name)?),
        })
    }

    fn send(&mut self, v: T) -> anyhow::Result<()> {
        match self {
            Self::LoanAhead(p) => p.send(v).map(|_| ())?,
            Self::SendCopy(p) => p.send_copy(v).map(|_| ()).map_err(|e| anyhow::anyhow!("send_copy: {e:?}"))?,
        }
        Ok(())
    }
}

/// One iceoryx2 hop for payload `T`: half the round trip of `n` ping-pongs
/// after 1000 warm-up ones. Each side publishes as `how` says; the echo
/// sends the payload it received before it releases the received sample.
///
/// # Errors
/// iceoryx2 failures.
pub fn hop_latency<T>(tag: &str, n: usize, event: bool, how: Publish) -> anyhow::Result<Percentiles>
where
    T: Copy + Default + std::fmt::Debug + ZeroCopySend + Send + 'static,
{
    let ping = format!("hugdrl-bench/{tag}/{}/ping", std::process::id());
    let pong = format!("hugdrl-bench/{tag}/{}/pong", std::process::id());
    let total = n + 1000;
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
    let (p1, p2) = (ping.clone(), pong.clone());
    let echo = std::thread::spawn(move || -> anyhow::Result<()> {
        let node = shm::node("bench-echo")?;
        let sub = shm::subscriber::<T>(&node, &p1)?;
        let mut publ = Sender::<T>::new(&node, &p2, how)?;
        let ev_in = shm::listener(&node, &format!("{p1}.ev"))?;
        let ev_out = shm::notifier(&node, &format!("{p2}.ev"))?;
        let _ = ready_tx.send(());
        let mut done = 0;
        while done < total {
            if event {
                let _ = ev_in.timed_wait(|_| {}, Duration::from_millis(100));
            }
            while let Ok(Some(s)) = sub.receive() {
                publ.send(*s.payload())?;
                if event {
                    let _ = ev_out.notify();
                }
                drop(s);
                done += 1;
            }
        }
        Ok(())
    });
    let node = shm::node("bench-ping")?;
    let mut publ = Sender::<T>::new(&node, &ping, how)?;
    let sub = shm::subscriber::<T>(&node, &pong)?;
    let ev_out = shm::notifier(&node, &format!("{ping}.ev"))?;
    let ev_in = shm::listener(&node, &format!("{pong}.ev"))?;
    ready_rx.recv_timeout(Duration::from_secs(10)).map_err(|_| anyhow::anyhow!("echo thread did not start"))?;
    // Both sides connected: iceoryx2 connects ports on the next send/receive.
    std::thread::sleep(Duration::from_millis(50));
    let mut hops = Vec::with_capacity(n);
    for i in 0..total {
        let t0 = Instant::now();
        publ.send(T::default())?;
        if event {
            let _ = ev_out.notify();
        }
        let deadline = t0 + Duration::from_secs(2);
        // Spinning reads the clock only every 1024 empty polls, so that
        // the echo is seen at the next poll and not after a clock read.
        let mut polls = 0_u32;
        loop {
            if let Ok(Some(s)) = sub.receive() {
                drop(s);
                break;
            }
            polls = polls.wrapping_add(1);
            if event || polls.is_multiple_of(1024) {
                anyhow::ensure!(Instant::now() < deadline, "no echo within 2 s");
            }
            if event {
                let _ = ev_in.timed_wait(|_| {}, Duration::from_millis(100));
            }
        }
        if i >= 1000 {
            hops.push(t0.elapsed().as_nanos() as f64 / 2.0);
        }
    }
    echo.join().map_err(|_| anyhow::anyhow!("echo thread panicked"))??;
    Ok(percentiles(&mut hops))
}

/// Payload of [`iceoryx2_reference_hop`], bytes: iceoryx2's benchmark's
/// default (`--payload-size 8192`).
pub const REFERENCE_PAYLOAD_BYTES: usize = 8192;

/// iceoryx2's own publish-subscribe benchmark (`benchmarks/publish-subscribe`
/// in the iceoryx2 repository, its `ipc::Service` run), rebuilt here so that
/// it runs in the same process, on the same cores and in the same minute as
/// the bridge's hops: the reference the issue's "iceoryx2 publishes
/// 0.1–0.2 µs per hop" comes from, measured on this machine. As upstream:
/// services `a2b` and `b2a` with one publisher, one subscriber, buffer 1,
/// no history and safe overflow; a `payload_bytes` slice that neither side
/// ever writes or reads (so no payload cache line moves); participant 1
/// pinned to CPU 0 and participant 2 to CPU 1; 1 sends its sample, loans the
/// next, spins on `receive`; 2 loans, spins on `receive` (dropping the
/// sample at once), sends; `n` round trips, no clock read inside the loop,
/// the result the mean `elapsed / (2 n)`. Not taken from upstream: its
/// thread priority 255 (needs a real-time scheduler this benchmark does not
/// ask for) and its service names (names of each call's own here, so that
/// runs do not meet).
///
/// # Errors
/// iceoryx2 failures.
pub fn iceoryx2_reference_hop(n: usize, payload_bytes: usize) -> anyhow::Result<f64> {
    use core::mem::MaybeUninit;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::sync::Barrier;
    type Bytes = [MaybeUninit<u8>];
    let err = |e: &dyn std::fmt::Debug| anyhow::anyhow!("iceoryx2 reference benchmark: {e:?}");
    // Names of this call's own: per process, and per call within it.
    static CALLS: AtomicUsize = AtomicUsize::new(0);
    let call = CALLS.fetch_add(1, Ordering::Relaxed);
    let node = shm::node("bench-reference")?;
    let service = |dir: &str| -> anyhow::Result<_> {
        let name = format!("hugdrl-bench/reference/{}/{call}/{dir}", std::process::id());
        let sname: ServiceName = name.as_str().try_into().map_err(|e| err(&e))?;
        node.service_builder(&sname)
            .publish_subscribe::<Bytes>()
            .max_publishers(1)
            .max_subscribers(1)
            .history_size(0)
            .subscriber_max_buffer_size(1)
            .enable_safe_overflow(true)
            .create()
            .map_err(|e| err(&e))
    };
    let (a2b, b2a) = (service("a2b")?, service("b2a")?);
    let cpus = std::thread::available_parallelism().map_or(1, usize::from);
    let ready = Barrier::new(3);
    let go = Barrier::new(3);
    // A participant that failed still reaches both barriers and raises
    // `failed`, so that the other one stops waiting for it (it leaves with
    // `Ok`); the failure's own error is reported after the run. Polling a
    // flag that nobody writes keeps its cache line in both cores: no cost
    // the benchmark could see.
    let failed = AtomicBool::new(false);
    let participant_run = |first: bool| -> anyhow::Result<()> {
        if cpus >= 2 {
            // As upstream: a best effort (a machine with one CPU runs it too).
            let _ = crate::affinity::pin_current_thread(&[usize::from(!first)]);
        }
        let (out, inp) = if first { (&a2b, &b2a) } else { (&b2a, &a2b) };
        // iceoryx2 may panic on a payload it cannot size (an overflow):
        // caught here, before the barriers, it is an error like the others.
        let ports = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            out.publisher_builder()
                .initial_max_slice_len(payload_bytes)
                .create()
                .map_err(|e| err(&e))
                .and_then(|p| Ok((p, inp.subscriber_builder().create().map_err(|e| err(&e))?)))
        }))
        .unwrap_or_else(|_| Err(anyhow::anyhow!("iceoryx2 panicked creating the ports for {payload_bytes} bytes")));
        ready.wait();
        go.wait();
        let (publ, sub) = ports?;
        // SAFETY: the elements are `MaybeUninit<u8>`, for which every byte
        // (initialised or not) is a valid value; nothing reads them.
        let loan = || publ.loan_slice_uninit(payload_bytes).map(|s| unsafe { s.assume_init() }).map_err(|e| err(&e));
        // Whether the other participant's sample arrived (`false`: it failed).
        let wait = || -> anyhow::Result<bool> {
            while sub.receive().map_err(|e| err(&e))?.is_none() {
                if failed.load(Ordering::Relaxed) {
                    return Ok(false);
                }
            }
            Ok(true)
        };
        if first {
            let mut sample = loan()?;
            for _ in 0..n {
                sample.send().map_err(|e| err(&e))?;
                sample = loan()?;
                if !wait()? {
                    break;
                }
            }
        } else {
            for _ in 0..n {
                let sample = loan()?;
                if !wait()? {
                    break;
                }
                sample.send().map_err(|e| err(&e))?;
            }
        }
        Ok(())
    };
    let participant = |first: bool| -> anyhow::Result<()> {
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| participant_run(first)))
            .unwrap_or_else(|_| Err(anyhow::anyhow!("participant {} panicked", 2 - usize::from(first))));
        if run.is_err() {
            failed.store(true, Ordering::Relaxed);
        }
        run
    };
    std::thread::scope(|scope| {
        let one = scope.spawn(|| participant(true));
        let two = scope.spawn(|| participant(false));
        ready.wait();
        let start = Instant::now();
        go.wait();
        let r1 = one.join().map_err(|_| anyhow::anyhow!("participant 1 panicked"))?;
        let r2 = two.join().map_err(|_| anyhow::anyhow!("participant 2 panicked"))?;
        let elapsed = start.elapsed();
        r1?;
        r2?;
        Ok(elapsed.as_nanos() as f64 / (2.0 * n.max(1) as f64))
    })
}

/// Mean time of each step of one hop on a single thread (no hand-off
/// between cores), ns, with the cost of reading the clock taken out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HopSteps {
    /// `loan_uninit` and writing the payload into the loaned sample.
    pub loan_ns: f64,
    /// `send` of the loaned sample.
    pub send_ns: f64,
    /// `receive` of the sample by the subscriber.
    pub receive_ns: f64,
    /// Dropping the received sample (returning it to the publisher).
    pub release_ns: f64,
    /// One `receive` that finds nothing (what each poll of a spinning
    /// subscriber costs).
    pub empty_receive_ns: f64,
    /// One `Instant::now`, taken out of each step above.
    pub clock_ns: f64,
}

/// What the steps of a hop cost without the hand-off between cores: one
/// publisher and one subscriber of one service on one thread, each step
/// timed with a clock read around it, `n` iterations after 1000 warm-up
/// ones, means with the clock read's own mean subtracted.
///
/// # Errors
/// iceoryx2 failures, or a sample that did not arrive.
pub fn hop_steps<T>(tag: &str, n: usize) -> anyhow::Result<HopSteps>
where
    T: Copy + Default + std::fmt::Debug + ZeroCopySend + Send + 'static,
{
    let name = format!("hugdrl-bench/{tag}/{}/steps", std::process::id());
    let node = shm::node("bench-steps")?;
    let publ = shm::publisher::<T>(&node, &name)?;
    let sub = shm::subscriber::<T>(&node, &name)?;
    let err = |e: &dyn std::fmt::Debug| anyhow::anyhow!("{e:?}");
    let mut sum = [0_u128; 5];
    for i in 0..n + 1000 {
        let t0 = Instant::now();
        let sample = publ.loan_uninit().map_err(|e| err(&e))?.write_payload(T::default());
        let t1 = Instant::now();
        sample.send().map_err(|e| err(&e))?;
        let t2 = Instant::now();
        let received = sub.receive().map_err(|e| err(&e))?;
        let t3 = Instant::now();
        anyhow::ensure!(received.is_some(), "the sample did not arrive");
        drop(received);
        let t4 = Instant::now();
        let nothing = sub.receive().map_err(|e| err(&e))?;
        let t5 = Instant::now();
        anyhow::ensure!(nothing.is_none(), "a sample arrived twice");
        if i >= 1000 {
            for (s, (a, b)) in sum.iter_mut().zip([(t0, t1), (t1, t2), (t2, t3), (t3, t4), (t4, t5)]) {
                *s += (b - a).as_nanos();
            }
        }
    }
    let t0 = Instant::now();
    for _ in 0..n {
        std::hint::black_box(Instant::now());
    }
    let clock_ns = t0.elapsed().as_nanos() as f64 / n.max(1) as f64;
    let mean = |s: u128| s as f64 / n.max(1) as f64 - clock_ns;
    Ok(HopSteps {
        loan_ns: mean(sum[0]),
        send_ns: mean(sum[1]),
        receive_ns: mean(sum[2]),
        release_ns: mean(sum[3]),
        empty_receive_ns: mean(sum[4]),
        clock_ns,
    })
}

/// The same ping-pong over one shared atomic (two threads spinning): the
/// machine's floor for handing a cache line between cores, the baseline
/// the iceoryx2 hop is compared with in the same run.
#[must_use]
pub fn atomic_hop(n: usize) -> Percentiles {
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::Arc;
    let flag = Arc::new(AtomicU64::new(0));
    let total = (n + 1000) as u64;
    let f2 = Arc::clone(&flag);
    let echo = std::thread::spawn(move || {
        for i in 0..total {
            while f2.load(Ordering::Acquire) != 2 * i + 1 {
                std::hint::spin_loop();
            }
            f2.store(2 * i + 2, Ordering::Release);
        }
    });
    let mut hops = Vec::with_capacity(n);
    for i in 0..total {
        let t0 = Instant::now();
        flag.store(2 * i + 1, Ordering::Release);
        while flag.load(Ordering::Acquire) != 2 * i + 2 {
            std::hint::spin_loop();
        }
        if i >= 1000 {
            hops.push(t0.elapsed().as_nanos() as f64 / 2.0);
        }
    }
    let _ = echo.join();
    percentiles(&mut hops)
}

/// Round trips through a running bridge (with `raw_rx`) and an echoing peer
/// (`canfdtest` DUT): sends id `0x77` and waits for id `0x78`. `poll`: spin
/// on the subscriber and notify nobody (for a bridge in `Latency::Poll`,
/// which spins on the tx service); otherwise wake the bridge with the tx
/// event and block on the rx event.
///
/// # Errors
/// iceoryx2 failures or a lost echo.
pub fn bridge_rtt(prefix: &str, n: usize, poll: bool) -> anyhow::Result<RoundTrips> {
    let node = shm::node("bench-rtt")?;
    let names = shm::Names { prefix: prefix.into() };
    let publ = shm::publisher::<RawFrame>(&node, &names.of(service::RAW_TX))?;
    let tx_ev = shm::notifier(&node, &names.of(service::TX_EVENT))?;
    let sub = shm::subscriber::<RawFrame>(&node, &names.of(service::RAW_RX))?;
    let rx_ev = shm::listener(&node, &names.of(service::RX_EVENT))?;
    std::thread::sleep(Duration::from_millis(200));
    time_round_trips(
        n,
        |f| {
            publ.send_copy(f).map_err(|e| anyhow::anyhow!("{e:?}"))?;
            if !poll {
                let _ = tx_ev.notify();
            }
            Ok(())
        },
        || {
            if poll {
                std::hint::spin_loop();
            } else {
                let _ = rx_ev.timed_wait(|_| {}, Duration::from_millis(50));
            }
            while let Ok(Some(s)) = sub.receive() {
                if s.payload().can_id == PONG_ID {
                    return Ok(Some(s.payload().time_ns));
                }
            }
            Ok(None)
        },
        || {
            if poll {
                // The bridge's wake-ups, unread while spinning (outside the timing).
                let _ = rx_ev.try_wait(|_| {});
            }
        },
    )
}

/// Round trips from a plain SocketCAN client on `interface` to an echoing
/// peer (`canfdtest` DUT): sends id `0x77`, blocks in `poll(2)` until the
/// socket is readable and reads until id `0x78` arrives. No bridge and no
/// iceoryx2: two scheduler wake-ups per round trip (the DUT, this client).
///
/// # Errors
/// The socket failed or an echo was lost.
pub fn socket_rtt(interface: &str, n: usize) -> anyhow::Result<RoundTrips> {
    let port = crate::port::CanPort::open(interface).map_err(|e| anyhow::anyhow!("{interface}: {e}"))?;
    time_round_trips(
        n,
        |f| port.send(&f).map_err(|e| anyhow::anyhow!("{interface}: send: {e}")),
        || {
            port.wait_readable(Duration::from_millis(50)).map_err(|e| anyhow::anyhow!("{interface}: poll: {e}"))?;
            while let Some(r) = port.recv().map_err(|e| anyhow::anyhow!("{interface}: recv: {e}"))? {
                if r.can_id == PONG_ID {
                    return Ok(Some(r.time_ns));
                }
            }
            Ok(None)
        },
        || {},
    )
}

/// The id a round trip sends (`canfdtest`'s ping).
const PING_ID: u32 = 0x77;
/// The id its DUT echoes with (ping + 1).
const PONG_ID: u32 = 0x78;
/// Untimed round trips before the timed ones.
const WARM_UP: usize = 100;
/// How long an echo may take before the round trip counts as lost.
const ECHO_TIMEOUT: Duration = Duration::from_secs(2);

/// Times `n` round trips after [`WARM_UP`] untimed ones: each `send`s a
/// [`PING_ID`] frame carrying its index and calls `echoed` (one bounded
/// wait and read) until it reports the [`PONG_ID`] echo; `between` runs
/// after each, outside the timing.
fn time_round_trips(
    n: usize,
    mut send: impl FnMut(RawFrame) -> anyhow::Result<()>,
    mut echoed: impl FnMut() -> anyhow::Result<Option<u64>>,
    mut between: impl FnMut(),
) -> anyhow::Result<RoundTrips> {
    let mut rtts = Vec::with_capacity(n);
    let mut to_client = Vec::with_capacity(n);
    for i in 0..n + WARM_UP {
        let mut f = RawFrame { can_id: PING_ID, len: 8, ..RawFrame::default() };
        f.data[..8].copy_from_slice(&(i as u64).to_le_bytes());
        let t0 = Instant::now();
        send(f)?;
        let echo_ns = loop {
            if let Some(t) = echoed()? {
                break t;
            }
            anyhow::ensure!(t0.elapsed() < ECHO_TIMEOUT, "round trip {i}: no echo within {ECHO_TIMEOUT:?}");
        };
        let rtt = t0.elapsed();
        let now_ns = crate::port::now_ns();
        if i >= WARM_UP {
            rtts.push(rtt.as_nanos() as f64);
            to_client.push(now_ns.saturating_sub(echo_ns) as f64);
        }
        between();
    }
    Ok(RoundTrips { round_trip: percentiles(&mut rtts), echo_to_client: percentiles(&mut to_client) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iceoryx2_reference_benchmark_completes_its_round_trips_and_reports_a_mean_per_hop() {
        // Few round trips: under a loaded test run the two spinning
        // participants may share a CPU and wait out time slices.
        let mean_ns = iceoryx2_reference_hop(500, 64).expect("reference benchmark");
        assert!(mean_ns.is_finite() && mean_ns > 1.0, "{mean_ns} ns");
    }

    #[test]
    fn iceoryx2_reference_benchmark_that_cannot_size_its_payload_fails_instead_of_hanging() {
        let e = iceoryx2_reference_hop(10, usize::MAX / 4).expect_err("no segment holds that payload");
        assert!(e.to_string().contains("iceoryx2"), "{e}");
    }

    #[test]
    fn percentiles_of_a_known_set() {
        let mut v: Vec<f64> = (1..=101).rev().map(f64::from).collect();
        let p = percentiles(&mut v);
        assert_eq!((p.median_ns, p.p99_ns, p.mean_ns, p.n), (51.0, 100.0, 51.0, 101));
    }
}
