//! The bridge: one SocketCAN interface ↔ iceoryx2 services (see [`crate::shm`]).
//!
//! Each wake-up (an iceoryx2 `WaitSet` on the CAN socket, the `tx_event`
//! listener and a 100 ms interval, [`TX_SWEEP`]; or a spin in
//! [`Latency::Poll`] mode), for what woke it (all of it after the interval
//! and in poll mode):
//!
//! 1. every waiting frame is read with its kernel receive timestamp, logged
//!    (before anything else, see [`crate::recorder`]), published on `can/rx`
//!    if asked, and — for configured ids in `decode` — E2E-checked, decoded
//!    and published; then `rx_event` is notified once;
//! 2. every sample waiting on an `encode` service or `can/tx` is encoded,
//!    E2E-protected (its own alive counter per message), sent and logged;
//! 3. the interface is reopened if it disappeared (`ENODEV`); while it is
//!    down (`ENETDOWN`) frames to send are counted as failed, never queued
//!    for later (stale control frames must not reach a bus).
//!
//! Frames whose id is not configured are counted (`foreign`) and logged only
//! with `record.foreign = true`; they are never decoded or acted on.

use crate::codec;
use crate::config::{BridgeConfig, Latency, MessageKind};
use crate::port::{now_ns, payload, CanPort};
use crate::recorder::Recorder;
use crate::shm::{self, service, GuidanceMsg, Names, ObservationMsg, PolicyStatusMsg, RawFrame, SteeringSample};
use firmware_core::e2e::{Protector, Receiver};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What the bridge counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BridgeStats {
    /// Frames received.
    pub rx: u64,
    /// Frames sent.
    pub tx: u64,
    /// Frames that could not be sent (interface down, bad frame).
    pub tx_failed: u64,
    /// Received frames with an id that is not configured.
    pub foreign: u64,
    /// Decoded frames that failed E2E or decoding.
    pub e2e_errors: u64,
    /// Error frames seen.
    pub error_frames: u64,
    /// Bus-off error frames seen.
    pub bus_off: u64,
    /// Times the interface was found down.
    pub link_down: u64,
    /// Times the socket was reopened.
    pub reopened: u64,
    /// Lines logged.
    pub logged: u64,
    /// Writes of the log that failed (a full disk, an I/O error).
    pub log_errors: u64,
    /// Frames the log lost to those failures (bridged all the same).
    pub unrecorded: u64,
    /// Samples taken from shared memory that could not be encoded.
    pub encode_errors: u64,
}

impl std::fmt::Display for BridgeStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rx {} tx {} tx_failed {} foreign {} e2e_errors {} error_frames {} bus_off {} link_down {} reopened {} logged {} log_errors {} unrecorded {} encode_errors {}",
            self.rx,
            self.tx,
            self.tx_failed,
            self.foreign,
            self.e2e_errors,
            self.error_frames,
            self.bus_off,
            self.link_down,
            self.reopened,
            self.logged,
            self.log_errors,
            self.unrecorded,
            self.encode_errors
        )
    }
}

/// `CAN_ERR_BUSOFF` error class.
pub const CAN_ERR_BUSOFF: u32 = 0x40;

type Pub<T> = shm::LoanAhead<T>;
type Sub<T> = Subscriber<ipc::Service, T, ()>;

struct Ports {
    steering: Option<Pub<SteeringSample>>,
    guidance: Option<Pub<GuidanceMsg>>,
    policy_status: Option<Pub<PolicyStatusMsg>>,
    observation_rx: Option<Pub<ObservationMsg>>,
    raw_rx: Option<Pub<RawFrame>>,
    observation_tx: Option<Sub<ObservationMsg>>,
    steering_tx: Option<Sub<SteeringSample>>,
    guidance_tx: Option<Sub<GuidanceMsg>>,
    raw_tx: Option<Sub<RawFrame>>,
    rx_event: Notifier<ipc::Service>,
    tx_event: Listener<ipc::Service>,
}

/// The bridge.
pub struct Bridge {
    cfg: BridgeConfig,
    _node: Node<ipc::Service>,
    ports: Ports,
    port: Option<CanPort>,
    recorder: Option<Recorder>,
    rx: [Receiver; 4],
    prot: [Protector; 4],
    stats: BridgeStats,
    last_reopen: Instant,
    /// The frames of one receive call (kept to reuse its allocation).
    rx_batch: Vec<RawFrame>,
    /// When the shared-memory services were last drained.
    last_tx_drain: Instant,
    last_health: Instant,
}

/// The wait set's interval, and the longest a sample published without a
/// `tx_event` notification waits to be sent.
pub const TX_SWEEP: Duration = Duration::from_millis(100);

impl std::fmt::Debug for Bridge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bridge").field("interface", &self.cfg.interface).field("stats", &self.stats).finish()
    }
}

fn slot(k: MessageKind) -> usize {
    match k {
        MessageKind::Steering => 0,
        MessageKind::Guidance => 1,
        MessageKind::Observation => 2,
        MessageKind::PolicyStatus => 3,
    }
}

const KINDS: [MessageKind; 4] =
    [MessageKind::Steering, MessageKind::Guidance, MessageKind::Observation, MessageKind::PolicyStatus];

/// Set by SIGINT/SIGTERM (see [`install_stop_handler`]).
pub static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Makes SIGINT and SIGTERM set [`STOP`].
pub fn install_stop_handler() {
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

#[derive(Debug)]
struct FdHandle(iceoryx2::prelude::FileDescriptor);
impl FileDescriptorBased for FdHandle {
    fn file_descriptor(&self) -> &iceoryx2::prelude::FileDescriptor {
        &self.0
    }
}
impl SynchronousMultiplexing for FdHandle {}

fn io_fatal(e: &std::io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::ENODEV | libc::ENXIO | libc::EBADF))
}

impl Bridge {
    /// Restricts the calling thread (the one to call [`Bridge::run`]) to
    /// `cfg.cpus` when it names any, then opens the services, the log and
    /// the interface (a missing interface is retried by [`Bridge::run`],
    /// not an error).
    ///
    /// # Errors
    /// The CPU set, iceoryx2 or the log file failed, or the interface can
    /// never open (the kernel has no SocketCAN, or it is not CAN).
    pub fn new(cfg: BridgeConfig) -> anyhow::Result<Self> {
        Self::build(cfg, true)
    }

    /// A bridge that opens no interface: its services, receivers and log
    /// without a bus, for tests of the paths behind the socket (they hand
    /// it frames directly) on any kernel, one without SocketCAN too.
    ///
    /// # Errors
    /// As [`Bridge::new`], less the interface's.
    #[doc(hidden)]
    pub fn detached(cfg: BridgeConfig) -> anyhow::Result<Self> {
        Self::build(cfg, false)
    }

    fn build(cfg: BridgeConfig, attach: bool) -> anyhow::Result<Self> {
        if !cfg.cpus.is_empty() {
            crate::affinity::pin_current_thread(&cfg.cpus).map_err(|e| anyhow::anyhow!("cpus: {e}"))?;
        }
        let node = shm::node(&cfg.node_name)?;
        let names = Names { prefix: cfg.service_prefix.clone() };
        let dec = |k| cfg.decode.contains(&k);
        let enc = |k| cfg.encode.contains(&k);
        // A port only where the configuration asks for it.
        macro_rules! port {
            ($on:expr, $make:ident, $t:ty, $name:expr) => {
                if $on {
                    Some(shm::$make::<$t>(&node, &names.of($name))?)
                } else {
                    None
                }
            };
        }
        let ports = Ports {
            steering: port!(dec(MessageKind::Steering), loan_ahead, SteeringSample, service::STEERING),
            guidance: port!(dec(MessageKind::Guidance), loan_ahead, GuidanceMsg, service::GUIDANCE),
            policy_status: port!(dec(MessageKind::PolicyStatus), loan_ahead, PolicyStatusMsg, service::POLICY_STATUS),
            observation_rx: port!(dec(MessageKind::Observation), loan_ahead, ObservationMsg, service::OBSERVATION_RX),
            raw_rx: port!(cfg.raw_rx, loan_ahead, RawFrame, service::RAW_RX),
            observation_tx: port!(enc(MessageKind::Observation), subscriber, ObservationMsg, service::OBSERVATION),
            steering_tx: port!(enc(MessageKind::Steering), subscriber, SteeringSample, service::STEERING_TX),
            guidance_tx: port!(enc(MessageKind::Guidance), subscriber, GuidanceMsg, service::GUIDANCE_TX),
            raw_tx: port!(cfg.raw_tx, subscriber, RawFrame, service::RAW_TX),
            rx_event: shm::notifier(&node, &names.of(service::RX_EVENT))?,
            tx_event: shm::listener(&node, &names.of(service::TX_EVENT))?,
        };
        let recorder = match &cfg.record {
            Some(r) => Some(
                Recorder::open(&r.path, r.max_bytes, r.flush)
                    .map_err(|e| anyhow::anyhow!("log {}: {e}", r.path.display()))?,
            ),
            None => None,
        };
        let m = cfg.messages;
        let rx = KINDS.map(|k| Receiver::new(m.get(k).receiver(k.spec().len)));
        let prot = KINDS.map(|k| Protector::new(m.get(k).data_ids()));
        let port = if attach { open_port(&cfg)? } else { None };
        Ok(Self {
            cfg,
            _node: node,
            ports,
            port,
            recorder,
            rx,
            prot,
            stats: BridgeStats::default(),
            last_reopen: Instant::now(),
            rx_batch: Vec::with_capacity(crate::port::RX_BATCH),
            last_tx_drain: Instant::now(),
            last_health: Instant::now(),
        })
    }

    /// Counts so far.
    #[must_use]
    pub fn stats(&self) -> BridgeStats {
        self.stats
    }

    /// Whether the interface is open.
    #[must_use]
    pub fn is_open(&self) -> bool {
        self.port.is_some()
    }

    /// Logs frames (one write): every frame sent; of those `received`,
    /// every frame of a configured id and every error frame, foreign ids
    /// only when asked.
    fn log<'r>(&mut self, frames: impl IntoIterator<Item = &'r RawFrame>, received: bool) {
        let foreign_too = !received || self.cfg.record.as_ref().is_some_and(|r| r.foreign);
        let messages = &self.cfg.messages;
        if let Some(r) = &mut self.recorder {
            let loggable = frames.into_iter().filter(|raw| foreign_too || !is_foreign(messages, raw));
            let _ = r.log_frames(&self.cfg.interface, loggable);
            self.log_health();
        }
    }

    /// The log's counters into the stats, and its notices (a gap in the
    /// recording opened or closed) to stderr: the frames are bridged all
    /// the same, and the operator learns which were not recorded.
    fn log_health(&mut self) {
        if let Some(r) = &mut self.recorder {
            self.stats.logged = r.lines();
            self.stats.log_errors = r.failed_writes();
            self.stats.unrecorded = r.lost_lines();
            if let Some(notice) = r.take_notice() {
                eprintln!("can-bridge: log {notice}");
            }
        }
    }

    /// One batch of received frames: logged (one write), then each counted,
    /// decoded and published. Returns whether anything was published.
    fn receive(&mut self, batch: &[RawFrame]) -> bool {
        self.log(batch, true);
        let mut published = false;
        for raw in batch {
            published |= self.handle_rx(raw);
        }
        published
    }

    /// Counts, decodes and publishes one received frame (logged already).
    fn handle_rx(&mut self, raw: &RawFrame) -> bool {
        self.stats.rx += 1;
        let kind = self.cfg.messages.by_id(raw.can_id);
        let is_error = raw.can_id & can_log::candump::CAN_ERR_FLAG != 0;
        if is_error {
            self.stats.error_frames += 1;
            if raw.can_id & CAN_ERR_BUSOFF != 0 {
                self.stats.bus_off += 1;
            }
        }
        if is_foreign(&self.cfg.messages, raw) {
            self.stats.foreign += 1;
        }
        let mut published = false;
        if let Some(p) = &mut self.ports.raw_rx {
            published |= p.send(*raw).is_ok();
        }
        let Some(kind) = kind.filter(|k| self.cfg.decode.contains(k)) else { return published };
        let p = payload(raw);
        let rx = &mut self.rx[slot(kind)];
        let t = raw.time_ns;
        let ok = |e: u8| e <= shm::e2e_code::REPEATED;
        match kind {
            MessageKind::Steering => {
                let s = codec::decode_steering(p, rx, t);
                self.stats.e2e_errors += u64::from(!ok(s.e2e));
                if let Some(pb) = &mut self.ports.steering {
                    published |= pb.send(s).is_ok();
                }
            }
            MessageKind::Guidance => {
                let g = codec::decode_guidance(p, rx, t);
                self.stats.e2e_errors += u64::from(!ok(g.e2e));
                if let Some(pb) = &mut self.ports.guidance {
                    published |= pb.send(g).is_ok();
                }
            }
            MessageKind::PolicyStatus => {
                let m = codec::decode_policy_status(p, rx, t);
                self.stats.e2e_errors += u64::from(!ok(m.e2e));
                if let Some(pb) = &mut self.ports.policy_status {
                    published |= pb.send(m).is_ok();
                }
            }
            MessageKind::Observation => {
                let (o, e2e) = codec::decode_observation(p, rx, t);
                self.stats.e2e_errors += u64::from(!ok(e2e));
                if let Some(pb) = &mut self.ports.observation_rx {
                    published |= pb.send(o).is_ok();
                }
            }
        }
        published
    }

    fn send(&mut self, mut raw: RawFrame) {
        let Some(port) = &self.port else {
            self.stats.tx_failed += 1;
            return;
        };
        // Logged with the time the send was asked for: a reply to this frame
        // (received with a kernel timestamp) is then never logged before it.
        let asked_ns = now_ns();
        match port.send(&raw) {
            Ok(()) => {
                self.stats.tx += 1;
                raw.time_ns = asked_ns;
                self.log([&raw], false);
            }
            Err(e) => {
                self.stats.tx_failed += 1;
                if e.raw_os_error() == Some(libc::ENETDOWN) {
                    self.stats.link_down += 1;
                } else if io_fatal(&e) {
                    self.port = None;
                }
            }
        }
    }

    /// Reads every waiting frame (up to 4096 per pass), a batch of up to
    /// [`crate::port::RX_BATCH`] per system call, each batch logged before
    /// any of it is published. Returns whether anything was published.
    fn drain_can(&mut self) -> bool {
        let mut published = false;
        let mut batch = std::mem::take(&mut self.rx_batch);
        for _ in 0..4096 / crate::port::RX_BATCH {
            batch.clear();
            let Some(port) = self.port.as_mut() else { break };
            match port.recv_batch(&mut batch) {
                Ok(0) => break,
                Ok(got) => {
                    published |= self.receive(&batch);
                    // A short batch emptied the queue: another call would
                    // only return EAGAIN (one system call saved per wake-up).
                    if got < crate::port::RX_BATCH {
                        break;
                    }
                }
                Err(e) => {
                    if e.raw_os_error() == Some(libc::ENETDOWN) {
                        self.stats.link_down += 1;
                    } else if io_fatal(&e) {
                        self.port = None;
                    }
                    break;
                }
            }
        }
        self.rx_batch = batch;
        published
    }

    /// Sends everything waiting in the shared-memory services (after taking
    /// the `tx_event` notifications when `notified`).
    fn drain_tx(&mut self, notified: bool) {
        if notified {
            let _ = self.ports.tx_event.try_wait(|_| {});
        }
        self.last_tx_drain = Instant::now();
        let m = self.cfg.messages;
        macro_rules! drain {
            ($sub:ident, $kind:expr, $enc:path) => {
                loop {
                    let Some(sub) = &self.ports.$sub else { break };
                    let Ok(Some(sample)) = sub.receive() else { break };
                    let value = *sample.payload();
                    drop(sample);
                    match $enc(&value, &mut self.prot[slot($kind)], m.get($kind)) {
                        Ok(raw) => self.send(raw),
                        Err(_) => self.stats.encode_errors += 1,
                    }
                }
            };
        }
        drain!(observation_tx, MessageKind::Observation, codec::encode_observation);
        drain!(steering_tx, MessageKind::Steering, codec::encode_steering);
        drain!(guidance_tx, MessageKind::Guidance, codec::encode_guidance);
        while let Some(value) =
            self.ports.raw_tx.as_ref().and_then(|sub| sub.receive().ok().flatten().map(|s| *s.payload()))
        {
            self.send(value);
        }
    }

    fn housekeeping(&mut self) {
        if let Some(r) = &mut self.recorder {
            let _ = r.flush();
            self.log_health();
        }
        let every = u64::from(self.cfg.health_every_s);
        if every > 0 && self.last_health.elapsed() >= Duration::from_secs(every) {
            self.last_health = Instant::now();
            eprintln!("can-bridge: health: {}", self.stats);
        }
        if self.port.is_none() && self.last_reopen.elapsed() >= Duration::from_millis(100) {
            self.last_reopen = Instant::now();
            if let Ok(Some(p)) = open_port(&self.cfg) {
                self.port = Some(p);
                self.stats.reopened += 1;
            }
        }
    }

    /// One pass without waiting: read, publish, send, housekeeping.
    pub fn poll_once(&mut self) {
        self.serve(true, true);
    }

    /// One pass after a wake-up of the wait set: the socket is read only
    /// when it is readable and the `tx_event` listener only when notified,
    /// so that a round trip costs no system call that would return EAGAIN.
    /// The services are still drained at least every [`TX_SWEEP`] for
    /// clients that publish without notifying.
    fn serve(&mut self, can_ready: bool, tx_ready: bool) {
        if can_ready && self.drain_can() {
            let _ = self.ports.rx_event.notify();
        }
        if tx_ready || self.last_tx_drain.elapsed() >= TX_SWEEP {
            self.drain_tx(tx_ready);
        }
        self.housekeeping();
    }

    /// Runs until [`STOP`] is set.
    ///
    /// # Errors
    /// The iceoryx2 wait set failed.
    pub fn run(&mut self) -> anyhow::Result<()> {
        while !STOP.load(Ordering::SeqCst) {
            match self.cfg.latency {
                Latency::Poll => {
                    self.poll_once();
                    std::hint::spin_loop();
                }
                Latency::Event => self.run_event_session()?,
            }
        }
        self.housekeeping();
        Ok(())
    }

    /// Blocks on a wait set until the socket changes or a stop is asked.
    fn run_event_session(&mut self) -> anyhow::Result<()> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| anyhow::anyhow!("iceoryx2 wait set: {e:?}"))?;
        let fd = self.port.as_ref().map(std::os::fd::AsRawFd::as_raw_fd);
        let handle = fd.and_then(iceoryx2::prelude::FileDescriptor::non_owning_new).map(FdHandle);
        // SAFETY-free borrow juggling: the listener lives in self.ports; the
        // guard must not outlive this function, and self is only touched
        // after the wait returns.
        let listener_fd = FdHandle(
            iceoryx2::prelude::FileDescriptor::non_owning_new(unsafe {
                self.ports.tx_event.file_descriptor().native_handle()
            })
            .ok_or_else(|| anyhow::anyhow!("tx_event listener has no file descriptor"))?,
        );
        let g_can = match &handle {
            Some(h) => Some(waitset.attach_notification(h).map_err(|e| anyhow::anyhow!("attach CAN socket: {e:?}"))?),
            None => None,
        };
        let g_tx = waitset.attach_notification(&listener_fd).map_err(|e| anyhow::anyhow!("attach tx_event: {e:?}"))?;
        loop {
            if STOP.load(Ordering::SeqCst) {
                return Ok(());
            }
            let (mut can_ready, mut tx_ready) = (false, false);
            waitset
                .wait_and_process_once_with_timeout(
                    |id| {
                        can_ready |= g_can.as_ref().is_some_and(|g| id.has_event_from(g));
                        tx_ready |= id.has_event_from(&g_tx);
                        CallbackProgression::Continue
                    },
                    TX_SWEEP,
                )
                .map_err(|e| anyhow::anyhow!("iceoryx2 wait: {e:?}"))?;
            let was_open = self.port.as_ref().map(std::os::fd::AsRawFd::as_raw_fd);
            // After the interval (nothing woke it): everything, as in poll mode.
            let interval = !can_ready && !tx_ready;
            self.serve(can_ready || interval, tx_ready || interval);
            let now_open = self.port.as_ref().map(std::os::fd::AsRawFd::as_raw_fd);
            if was_open != now_open {
                // The socket went away or came back: rebuild the wait set.
                return Ok(());
            }
        }
    }
}

/// A frame whose id is not configured (error frames are not foreign): it
/// is counted, logged only when asked, never acted on.
fn is_foreign(messages: &crate::config::Messages, raw: &RawFrame) -> bool {
    messages.by_id(raw.can_id).is_none() && raw.can_id & can_log::candump::CAN_ERR_FLAG == 0
}

/// Opens the configured interface with its receive queue; `Ok(None)` while
/// it does not exist (retried by the bridge), an error where it never will
/// ([`crate::link::never_opens`]: no SocketCAN, not a CAN interface).
fn open_port(cfg: &BridgeConfig) -> anyhow::Result<Option<CanPort>> {
    let p = match CanPort::open(&cfg.interface) {
        Ok(p) => p,
        Err(e) if e.kind() == std::io::ErrorKind::Unsupported => {
            return Err(anyhow::anyhow!("interface {}: {e}", cfg.interface))
        }
        Err(_) => return Ok(None),
    };
    if let Err(e) = p.set_rx_buffer(cfg.rx_buffer_bytes) {
        eprintln!("can-bridge: {}: receive queue of {} bytes: {e}", cfg.interface, cfg.rx_buffer_bytes);
    }
    Ok(Some(p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Flush, MessageConfig, RecordConfig};

    fn bridge(tag: &str) -> (Bridge, std::path::PathBuf, String) {
        let prefix = format!("hugdrl-test-{tag}-{}", std::process::id());
        let dir = std::env::temp_dir().join(&prefix);
        let _ = std::fs::remove_dir_all(&dir);
        let mut cfg = BridgeConfig::for_interface("hugdrlnone0");
        cfg.service_prefix = prefix.clone();
        cfg.node_name = format!("bridge-{tag}");
        cfg.raw_rx = true;
        cfg.record = Some(RecordConfig { path: dir.join("b.log"), max_bytes: 0, flush: Flush::Frame, foreign: false });
        (Bridge::detached(cfg).expect("bridge without an interface"), dir, prefix)
    }

    #[test]
    fn decodes_configured_ids_counts_the_rest_and_logs_before_publishing() {
        let (mut b, dir, prefix) = bridge("rx");
        assert!(!b.is_open());
        let node = shm::node("test-client").expect("node");
        let names = Names { prefix };
        let sub = shm::open_pubsub::<SteeringSample>(&node, &names.of(service::STEERING))
            .expect("service")
            .subscriber_builder()
            .create()
            .expect("subscriber");
        let cfg = MessageConfig::default_for(MessageKind::Steering);
        let mut prot = Protector::new(cfg.data_ids());
        let mut batch = Vec::new();
        for k in 0..3 {
            let s = SteeringSample { angle_deg: 10.0 + k as f32, angle_valid: 1, ..SteeringSample::default() };
            let mut raw = codec::encode_steering(&s, &mut prot, &cfg).expect("encodes");
            raw.time_ns = 1_000_000_000 * (k + 1);
            batch.push(raw);
        }
        // The first two in one batch, the rest in another.
        assert!(b.receive(&batch[..2]));
        let foreign = RawFrame { can_id: 0x123, len: 2, ..RawFrame::default() };
        let busoff =
            RawFrame { can_id: can_log::candump::CAN_ERR_FLAG | CAN_ERR_BUSOFF, len: 8, ..RawFrame::default() };
        assert!(b.receive(&[batch[2], foreign, busoff]));
        let got: Vec<SteeringSample> =
            std::iter::from_fn(|| sub.receive().ok().flatten().map(|s| *s.payload())).collect();
        assert_eq!(got.len(), 3);
        assert_eq!(got[0].e2e, shm::e2e_code::INITIAL);
        assert_eq!(got[2].e2e, shm::e2e_code::OK);
        assert_eq!(got[2].angle_deg, 12.0);
        let st = b.stats();
        assert_eq!((st.rx, st.foreign, st.error_frames, st.bus_off), (5, 1, 1, 1));
        // 3 steering + the error frame; the foreign frame is counted, not logged.
        let log = std::fs::read_to_string(dir.join("b.log")).expect("log");
        assert_eq!(log.lines().count(), 4, "{log}");
        assert!(log.contains("0C1#"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn frames_to_send_while_the_interface_is_missing_are_counted_not_queued() {
        let (mut b, dir, prefix) = bridge("tx");
        let node = shm::node("test-tx").expect("node");
        let names = Names { prefix };
        let publ = shm::open_pubsub::<ObservationMsg>(&node, &names.of(service::OBSERVATION))
            .expect("service")
            .publisher_builder()
            .create()
            .expect("publisher");
        let mut o = ObservationMsg { count: 2, layout: 1, ..ObservationMsg::default() };
        o.features[0] = 1.0;
        publ.send_copy(o).expect("send");
        o.features[0] = f32::INFINITY;
        publ.send_copy(o).expect("send");
        b.poll_once();
        let st = b.stats();
        assert_eq!((st.tx, st.tx_failed, st.encode_errors), (0, 1, 1));
        b.poll_once();
        assert_eq!(b.stats().tx_failed, 1, "nothing was queued for later");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_bridge_runs_on_the_cpus_it_is_configured_for_and_refuses_a_missing_one() {
        // In a thread of its own: the set must not leak into other tests.
        std::thread::spawn(|| {
            let allowed = crate::affinity::current_thread_cpus().expect("getaffinity");
            let last = *allowed.last().expect("some CPU is allowed");
            let prefix = format!("hugdrl-test-cpus-{}", std::process::id());
            let mut cfg = BridgeConfig::for_interface("hugdrlnone0");
            cfg.service_prefix = prefix;
            cfg.node_name = "bridge-cpus".into();
            cfg.cpus = vec![last];
            let b = Bridge::detached(cfg.clone()).expect("bridge on an allowed CPU");
            assert_eq!(crate::affinity::current_thread_cpus().expect("getaffinity"), vec![last]);
            drop(b);
            crate::affinity::pin_current_thread(&allowed).expect("back to every CPU");
            let missing = crate::affinity::MAX_CPUS - 1;
            if !allowed.contains(&missing) {
                cfg.cpus = vec![missing];
                let Err(e) = Bridge::detached(cfg) else { panic!("a bridge on CPU {missing}, which is not there") };
                assert!(e.to_string().starts_with("cpus: sched_setaffinity([1023])"), "{e}");
            }
        })
        .join()
        .expect("the test thread");
    }
}
