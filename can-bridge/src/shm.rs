//! The iceoryx2 side of the bridge: `#[repr(C)]` payloads and service names.
//!
//! Every payload is a plain `#[repr(C)]` struct of fixed-size fields with
//! explicit padding, so that iceoryx2's C, C++ and Python bindings can read
//! it with the same layout (the `type_name` is what those clients declare).
//! Times are nanoseconds of `CLOCK_REALTIME` (the kernel's SocketCAN receive
//! timestamp, `SO_TIMESTAMPNS`, for received frames).
//!
//! | service (`publish_subscribe`) | payload | direction |
//! |---|---|---|
//! | `hugdrl/steering` | [`SteeringSample`] | CAN → shm |
//! | `hugdrl/guidance` | [`GuidanceMsg`] | CAN → shm |
//! | `hugdrl/policy_status` | [`PolicyStatusMsg`] | CAN → shm |
//! | `hugdrl/observation` | [`ObservationMsg`] | shm → CAN |
//! | `hugdrl/steering_tx` | [`SteeringSample`] | shm → CAN (a simulated wheel) |
//! | `hugdrl/guidance_tx` | [`GuidanceMsg`] | shm → CAN (an ECU on the host) |
//! | `hugdrl/can/rx` | [`RawFrame`] | CAN → shm, every frame |
//! | `hugdrl/can/tx` | [`RawFrame`] | shm → CAN, any id, sent as given |
//!
//! Two `event` services wake the other side instead of polling:
//! `hugdrl/rx_event` (the bridge notifies after publishing what it received)
//! and `hugdrl/tx_event` (a client notifies after publishing something to
//! send). The prefix `hugdrl` is the configuration's `service_prefix`.

use iceoryx2::prelude::*;

/// E2E outcome codes carried in the payloads (`e2e` fields).
pub mod e2e_code {
    /// CRC good, counter in sequence.
    pub const OK: u8 = 0;
    /// CRC good, some frames lost (`lost` says how many).
    pub const OK_SOME_LOST: u8 = 1;
    /// First frame after start or time-out (data not yet trusted).
    pub const INITIAL: u8 = 2;
    /// Same counter as the last frame.
    pub const REPEATED: u8 = 3;
    /// Counter jumped more than allowed.
    pub const WRONG_SEQUENCE: u8 = 4;
    /// CRC wrong.
    pub const WRONG_CRC: u8 = 5;
    /// Length wrong.
    pub const WRONG_LENGTH: u8 = 6;
    /// The payload failed to decode (a field out of range, a reserved bit).
    pub const DECODE_ERROR: u8 = 7;
}

/// A handwheel sample (STEERING frame) with its E2E status.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hugdrl_SteeringSample")]
pub struct SteeringSample {
    /// Kernel receive time, ns since the epoch (0 for a sample to send).
    pub time_ns: u64,
    /// Handwheel angle, degrees, positive left (0.1° resolution).
    pub angle_deg: f32,
    /// Handwheel rate, °/s (0.1 °/s resolution).
    pub rate_dps: f32,
    /// Alive counter 0‥15.
    pub counter: u8,
    /// 1: the sensor vouches for the angle.
    pub angle_valid: u8,
    /// 1: the sensor vouches for the rate.
    pub rate_valid: u8,
    /// [`e2e_code`] of this frame.
    pub e2e: u8,
    /// Frames lost before this one (with `OK_SOME_LOST`).
    pub lost: u8,
    /// Padding, 0.
    pub reserved: [u8; 3],
}

/// A GUIDANCE frame: what the ECU applied and why.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hugdrl_GuidanceMsg")]
pub struct GuidanceMsg {
    /// Kernel receive time, ns since the epoch.
    pub time_ns: u64,
    /// Applied handwheel angle, degrees, positive left.
    pub applied_angle_deg: f32,
    /// The agent's last valid command, degrees, positive left.
    pub agent_angle_deg: f32,
    /// I of Eq. 2a: 1 while the human's action is applied.
    pub intervention: u8,
    /// 0 Agent, 1 Human, 2 Hold.
    pub authority: u8,
    /// 1 during a rate-limited transfer.
    pub transferring: u8,
    /// GUIDANCE `Faults` bits (docs/frames.md).
    pub faults: u8,
    /// Control step counter (wrapping u8).
    pub step: u8,
    /// Alive counter.
    pub counter: u8,
    /// [`e2e_code`].
    pub e2e: u8,
    /// Padding, 0.
    pub reserved: u8,
}

/// Features of an OBSERVATION frame.
pub const MAX_FEATURES: usize = firmware_core::wire::observation::MAX_FEATURES;

/// An OBSERVATION frame (simulator or perception → ECU).
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hugdrl_ObservationMsg")]
pub struct ObservationMsg {
    /// Receive time (received) or 0 (to send), ns.
    pub time_ns: u64,
    /// Simulator step index.
    pub sim_step: u32,
    /// Feature-layout id.
    pub layout: u8,
    /// Features in use.
    pub count: u8,
    /// 1 on the first step of an episode.
    pub episode_start: u8,
    /// 1 when the episode ended at this step.
    pub terminal: u8,
    /// Features, unit per layout; Q7.8 on the wire (1/256 resolution).
    pub features: [f32; MAX_FEATURES],
}

impl Default for ObservationMsg {
    fn default() -> Self {
        Self {
            time_ns: 0,
            sim_step: 0,
            layout: 0,
            count: 0,
            episode_start: 0,
            terminal: 0,
            features: [0.0; MAX_FEATURES],
        }
    }
}

/// A POLICY_STATUS frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hugdrl_PolicyStatusMsg")]
pub struct PolicyStatusMsg {
    /// Receive time, ns.
    pub time_ns: u64,
    /// Blob id.
    pub weights_id: u32,
    /// The blob's CRC-32.
    pub weights_crc: u32,
    /// Weight-blob format version.
    pub format_version: u16,
    /// Inference time, µs (saturating).
    pub inference_time_us: u16,
    /// 1: a validated blob is in use.
    pub loaded: u8,
    /// `PolicyFaults` bits.
    pub faults: u8,
    /// Alive counter.
    pub counter: u8,
    /// [`e2e_code`].
    pub e2e: u8,
    /// POLICY_STATUS byte 15: the last update event (bits 0‥3) and their
    /// count mod 16 (bits 4‥7), `UpdateStatus::to_byte`.
    pub update: u8,
    /// Zero (explicit padding).
    pub reserved: [u8; 7],
}

/// Flag bits of [`RawFrame::flags`].
pub mod raw_flags {
    /// CAN FD frame.
    pub const FDF: u8 = 0x04;
    /// CAN FD bit-rate switch.
    pub const BRS: u8 = 0x01;
    /// CAN FD error-state indicator.
    pub const ESI: u8 = 0x02;
    /// Transmitted by this bridge (in `can/rx`: seen on the bus as sent).
    pub const TX: u8 = 0x80;
}

/// Any CAN frame, as SocketCAN carries it.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hugdrl_RawFrame")]
pub struct RawFrame {
    /// Receive time, ns (0 for a frame to send).
    pub time_ns: u64,
    /// SocketCAN id word: the id with `CAN_EFF_FLAG` (bit 31), `CAN_RTR_FLAG`
    /// (bit 30) and `CAN_ERR_FLAG` (bit 29).
    pub can_id: u32,
    /// Payload length (the requested length of a remote frame).
    pub len: u8,
    /// [`raw_flags`].
    pub flags: u8,
    /// Raw DLC 9‥15 of a classic frame with 8 bytes, else 0.
    pub len8_dlc: u8,
    /// Padding, 0.
    pub reserved: u8,
    /// Payload; bytes at `len` and above are 0.
    pub data: [u8; 64],
}

impl Default for RawFrame {
    fn default() -> Self {
        Self { time_ns: 0, can_id: 0, len: 0, flags: 0, len8_dlc: 0, reserved: 0, data: [0; 64] }
    }
}

/// Service names under a prefix.
#[derive(Clone, Debug)]
pub struct Names {
    /// The prefix (`hugdrl`).
    pub prefix: String,
}

impl Names {
    /// `prefix/suffix`.
    #[must_use]
    pub fn of(&self, suffix: &str) -> String {
        format!("{}/{}", self.prefix, suffix)
    }
}

/// Service suffixes.
pub mod service {
    /// Decoded STEERING received.
    pub const STEERING: &str = "steering";
    /// Decoded GUIDANCE received.
    pub const GUIDANCE: &str = "guidance";
    /// Decoded POLICY_STATUS received.
    pub const POLICY_STATUS: &str = "policy_status";
    /// OBSERVATION to send.
    pub const OBSERVATION: &str = "observation";
    /// OBSERVATION received (when the bridge is configured to decode it).
    pub const OBSERVATION_RX: &str = "observation_rx";
    /// STEERING to send.
    pub const STEERING_TX: &str = "steering_tx";
    /// GUIDANCE to send.
    pub const GUIDANCE_TX: &str = "guidance_tx";
    /// Every received frame.
    pub const RAW_RX: &str = "can/rx";
    /// Frames to send as given.
    pub const RAW_TX: &str = "can/tx";
    /// Event: the bridge published received data.
    pub const RX_EVENT: &str = "rx_event";
    /// Event: a client published data to send.
    pub const TX_EVENT: &str = "tx_event";
}

/// Subscriber queue depth of every service: 1 s of STEERING at 100 Hz plus
/// margin, so a client that wakes late loses nothing.
pub const QUEUE_DEPTH: usize = 256;

/// Opens (or creates) a publish-subscribe service with hugdrl's settings.
///
/// # Errors
/// iceoryx2's, as text with the service name.
pub fn open_pubsub<P: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
) -> anyhow::Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, P, ()>> {
    let sname: ServiceName = name.try_into().map_err(|e| anyhow::anyhow!("service name {name}: {e:?}"))?;
    node.service_builder(&sname)
        .publish_subscribe::<P>()
        .subscriber_max_buffer_size(QUEUE_DEPTH)
        .history_size(0)
        .max_publishers(8)
        .max_subscribers(16)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("iceoryx2 service {name}: {e:?}"))
}

/// Opens (or creates) an event service.
///
/// # Errors
/// iceoryx2's, as text with the service name.
pub fn open_event(
    node: &Node<ipc::Service>,
    name: &str,
) -> anyhow::Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
    let sname: ServiceName = name.try_into().map_err(|e| anyhow::anyhow!("service name {name}: {e:?}"))?;
    node.service_builder(&sname)
        .event()
        .max_notifiers(16)
        .max_listeners(16)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("iceoryx2 event service {name}: {e:?}"))
}

/// A publisher on the publish-subscribe service `name` ([`open_pubsub`]).
///
/// # Errors
/// iceoryx2's, with the service name.
pub fn publisher<P: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
) -> anyhow::Result<iceoryx2::port::publisher::Publisher<ipc::Service, P, ()>> {
    open_pubsub::<P>(node, name)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("publisher on {name}: {e:?}"))
}

/// Why [`LoanAhead::send`] failed.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// No sample could be loaned (every sample of the publisher's pool is
    /// held by subscribers or loaned).
    #[error("loaning a sample: {0:?}")]
    Loan(iceoryx2::port::LoanError),
    /// The loaned sample could not be delivered.
    #[error("sending a sample: {0:?}")]
    Send(iceoryx2::port::SendError),
}

/// A publisher that keeps its next sample loaned.
///
/// [`Self::send`] writes the value into the sample loaned beforehand, sends
/// it, and only then loans the next one. The loan (taking back the samples
/// subscribers have released and allocating a chunk) is the largest part of
/// an iceoryx2 publish: on the benchmark machine 220–250 of the 560–650 ns
/// that a loan, send, receive and release take on one thread (`can-bridge
/// bench shm`, `docs/benchmarks.md`). With the loan done after the send, it
/// falls in the time between two frames instead of between a frame's
/// arrival and its delivery. This is the way iceoryx2's own
/// publish-subscribe benchmark publishes. `Publisher::send_copy` loans
/// first.
///
/// One sample of the publisher's pool stays loaned while this lives.
pub struct LoanAhead<P: std::fmt::Debug + ZeroCopySend + 'static> {
    /// The sample the next [`Self::send`] fills (`None` after a failed
    /// loan: the next send loans first, as `send_copy` does).
    next: Option<iceoryx2::sample_mut_uninit::SampleMutUninit<ipc::Service, std::mem::MaybeUninit<P>, ()>>,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, P, ()>,
}

impl<P: std::fmt::Debug + ZeroCopySend + 'static> LoanAhead<P> {
    /// Wraps `publisher` and loans its first sample.
    #[must_use]
    pub fn new(publisher: iceoryx2::port::publisher::Publisher<ipc::Service, P, ()>) -> Self {
        let next = publisher.loan_uninit().ok();
        Self { next, publisher }
    }

    /// Publishes `value`, then loans the sample for the next call. Returns
    /// to how many subscribers it was delivered.
    ///
    /// # Errors
    /// No sample to send (the pool is exhausted), or iceoryx2 failed to
    /// deliver it.
    pub fn send(&mut self, value: P) -> Result<usize, PublishError> {
        let sample = match self.next.take() {
            Some(s) => s,
            None => self.publisher.loan_uninit().map_err(PublishError::Loan)?,
        };
        let delivered = sample.write_payload(value).send().map_err(PublishError::Send);
        self.next = self.publisher.loan_uninit().ok();
        delivered
    }

    /// The wrapped publisher.
    #[must_use]
    pub fn publisher(&self) -> &iceoryx2::port::publisher::Publisher<ipc::Service, P, ()> {
        &self.publisher
    }
}

impl<P: std::fmt::Debug + ZeroCopySend + 'static> std::fmt::Debug for LoanAhead<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoanAhead").field("loaned", &self.next.is_some()).finish_non_exhaustive()
    }
}

/// A [`LoanAhead`] publisher on the service `name` ([`publisher`]).
///
/// # Errors
/// iceoryx2's, with the service name.
pub fn loan_ahead<P: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
) -> anyhow::Result<LoanAhead<P>> {
    Ok(LoanAhead::new(publisher::<P>(node, name)?))
}

/// A subscriber on the publish-subscribe service `name` ([`open_pubsub`]).
///
/// # Errors
/// iceoryx2's, with the service name.
pub fn subscriber<P: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
) -> anyhow::Result<iceoryx2::port::subscriber::Subscriber<ipc::Service, P, ()>> {
    open_pubsub::<P>(node, name)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("subscriber on {name}: {e:?}"))
}

/// A notifier on the event service `name` ([`open_event`]).
///
/// # Errors
/// iceoryx2's, with the service name.
pub fn notifier(
    node: &Node<ipc::Service>,
    name: &str,
) -> anyhow::Result<iceoryx2::port::notifier::Notifier<ipc::Service>> {
    open_event(node, name)?.notifier_builder().create().map_err(|e| anyhow::anyhow!("notifier on {name}: {e:?}"))
}

/// A listener on the event service `name` ([`open_event`]).
///
/// # Errors
/// iceoryx2's, with the service name.
pub fn listener(
    node: &Node<ipc::Service>,
    name: &str,
) -> anyhow::Result<iceoryx2::port::listener::Listener<ipc::Service>> {
    open_event(node, name)?.listener_builder().create().map_err(|e| anyhow::anyhow!("listener on {name}: {e:?}"))
}

/// iceoryx2's global configuration, looked up once. Without a config file
/// iceoryx2 warns "No config file was loaded" at every start, though its
/// defaults are what hugdrl's services are sized for; that lookup runs with
/// the log level at `Error` unless `IOX2_LOG_LEVEL` asks for more (a file
/// that exists but cannot be read is reported then).
pub fn config() -> &'static Config {
    static LOOKED_UP: std::sync::Once = std::sync::Once::new();
    LOOKED_UP.call_once(|| {
        let asked = std::env::var_os("IOX2_LOG_LEVEL").is_some();
        if !asked {
            set_log_level(LogLevel::Error);
        }
        let _ = Config::global_config();
        set_log_level_from_env_or(LogLevel::Info);
    });
    Config::global_config()
}

/// Removes the shared-memory resources of iceoryx2 nodes whose process died
/// (a crashed peer), so that services can be opened again. Returns how many
/// dead nodes were cleaned.
///
/// # Errors
/// Listing the nodes failed.
pub fn clean_stale_nodes() -> anyhow::Result<usize> {
    let mut cleaned = 0;
    Node::<ipc::Service>::list(config(), |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("listing iceoryx2 nodes: {e:?}"))?;
    Ok(cleaned)
}

/// Creates an iceoryx2 node named `name`, after cleaning stale nodes.
///
/// # Errors
/// iceoryx2's.
pub fn node(name: &str) -> anyhow::Result<Node<ipc::Service>> {
    Ok(node_after_cleanup(name)?.0)
}

/// [`node`], also returning how many dead nodes it cleaned first (0 when
/// they could not be listed).
///
/// # Errors
/// iceoryx2's.
pub fn node_after_cleanup(name: &str) -> anyhow::Result<(Node<ipc::Service>, usize)> {
    let _ = config();
    let cleaned = clean_stale_nodes().unwrap_or(0);
    let nname: NodeName = name.try_into().map_err(|e| anyhow::anyhow!("node name {name}: {e:?}"))?;
    let node = NodeBuilder::new()
        .name(&nname)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("iceoryx2 node {name}: {e:?}"))?;
    Ok((node, cleaned))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loan_ahead_delivers_every_value_in_order_and_keeps_its_next_sample_loaned() {
        let node = node("test-loan-ahead").expect("node");
        let name = format!("hugdrl-test/{}/loan-ahead", std::process::id());
        // The first sample is loaned before the subscriber exists.
        let mut publ = loan_ahead::<SteeringSample>(&node, &name).expect("publisher");
        let sub = subscriber::<SteeringSample>(&node, &name).expect("subscriber");
        let mut got = Vec::new();
        // More sends than the pool holds: released samples are loaned again.
        for k in 0..3 * QUEUE_DEPTH as u64 {
            let delivered = publ.send(SteeringSample { time_ns: k, ..SteeringSample::default() }).expect("send");
            assert_eq!(delivered, 1);
            if k % 7 == 6 {
                got.extend(std::iter::from_fn(|| sub.receive().ok().flatten().map(|s| s.payload().time_ns)));
            }
            assert!(publ.next.is_some(), "send {k} loaned no next sample");
        }
        got.extend(std::iter::from_fn(|| sub.receive().ok().flatten().map(|s| s.payload().time_ns)));
        assert_eq!(got, (0..3 * QUEUE_DEPTH as u64).collect::<Vec<_>>());
    }

    #[test]
    fn payload_layouts_are_the_documented_c_layouts() {
        // docs/can-bridge.md: what C, C++ and Python clients declare.
        assert_eq!(std::mem::size_of::<SteeringSample>(), 24);
        assert_eq!(std::mem::size_of::<GuidanceMsg>(), 24);
        assert_eq!(std::mem::size_of::<PolicyStatusMsg>(), 32);
        assert_eq!(std::mem::size_of::<ObservationMsg>(), 128);
        assert_eq!(std::mem::size_of::<RawFrame>(), 80);
        assert_eq!(std::mem::align_of::<RawFrame>(), 8);
        assert_eq!(std::mem::offset_of!(ObservationMsg, features), 16);
        assert_eq!(std::mem::offset_of!(RawFrame, data), 16);
        assert_eq!(std::mem::offset_of!(SteeringSample, counter), 16);
    }
}
