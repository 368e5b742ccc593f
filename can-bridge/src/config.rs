//! The bridge's TOML configuration.
//!
//! ```toml
//! interface = "vcan0"          # SocketCAN interface (vcan or a real bus)
//! service_prefix = "hugdrl"    # iceoryx2 service names: hugdrl/steering, ...
//! decode = ["steering", "guidance", "policy_status"]   # CAN → shared memory
//! encode = ["observation"]                             # shared memory → CAN
//! raw_rx = false               # publish every received frame on hugdrl/can/rx
//! raw_tx = true                # send frames published on hugdrl/can/tx
//! latency = "event"            # "event": block on iceoryx2 events; "poll": spin
//! rx_buffer_bytes = 33554432   # the socket's receive queue (SO_RCVBUF), bytes
//! cpus = [0]                   # CPUs the bridge runs on (sched_setaffinity); [] : any
//! health_every_s = 0           # counters to stderr every N s (0: on exit only)
//!
//! [record]                     # candump -L log of every frame the bridge sees
//! path = "bridge.log"
//! max_bytes = 104857600        # rotate to bridge.1.log, bridge.2.log, ... beyond this
//! flush = "frame"              # "frame": a write(2) per receive batch, before publishing; "batch": per wake-up
//! foreign = false              # also log frames whose id is not configured
//!
//! [messages.steering]          # any of steering, guidance, observation, policy_status
//! id = 0x0C1
//! data_id_base = 0x10          # E2E Profile 2 DataIDs base..base+15
//! period_ms = 10
//! timeout_cycles = 10
//! max_delta_counter = 3
//! ```
//!
//! Unknown keys are refused, and errors name the file and the line.

use firmware_core::e2e::{DataIdList, ReceiverConfig};
use firmware_core::wire::{self, MessageSpec};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A message the bridge knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MessageKind {
    /// STEERING (wheel → ECU).
    Steering,
    /// GUIDANCE (ECU → vehicle/simulator).
    Guidance,
    /// OBSERVATION (simulator → ECU).
    Observation,
    /// POLICY_STATUS (ECU → diagnostics).
    PolicyStatus,
}

impl MessageKind {
    /// firmware-core's specification (default id, length, period, DataIDs).
    #[must_use]
    pub fn spec(self) -> &'static MessageSpec {
        match self {
            Self::Steering => &wire::STEERING,
            Self::Guidance => &wire::GUIDANCE,
            Self::Observation => &wire::OBSERVATION,
            Self::PolicyStatus => &wire::POLICY_STATUS,
        }
    }
}

/// How the event loop waits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Latency {
    /// Block in an iceoryx2 `WaitSet` on the CAN socket and the tx event.
    #[default]
    Event,
    /// Poll the socket and the services in a loop (lowest latency, one core).
    Poll,
}

impl std::str::FromStr for Latency {
    type Err = String;

    /// The configuration file's spelling: `event` or `poll`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "event" => Ok(Self::Event),
            "poll" => Ok(Self::Poll),
            other => Err(format!("{other:?}: expected event or poll")),
        }
    }
}

/// When the log is handed to the kernel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Flush {
    /// One `write(2)` per frame, before the frame is published: a killed
    /// bridge has logged every frame it acted on.
    #[default]
    Frame,
    /// One `write(2)` per wake-up (all frames drained in it).
    Batch,
}

/// Longest accepted message period, ms: a cyclic message slower than
/// 0.1 Hz is no control message, and the E2E time-out counts in periods.
pub const PERIOD_MAX_MS: u32 = 10_000;

/// Per-message settings (defaults: `docs/frames.md`). Each value is checked
/// while parsing, so that an error carries the key's line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MessageConfig {
    /// 11-bit identifier.
    pub id: u16,
    /// First E2E DataID (the list is base, base+1, …, base+15).
    pub data_id_base: u8,
    /// Nominal period, 1 to [`PERIOD_MAX_MS`] ms (the ECU's clock counts in
    /// it: 0 would stop it).
    #[serde(deserialize_with = "period_ms")]
    pub period_ms: u32,
    /// E2E receiver time-out, in periods, at least 1 (0 would time out at
    /// the first late frame).
    #[serde(deserialize_with = "timeout_cycles")]
    pub timeout_cycles: u16,
    /// Largest accepted counter step, 1 to 15 (E2E Profile 2's counter
    /// runs modulo 16: a step of 0 is a repetition, 16 a full turn).
    #[serde(deserialize_with = "max_delta_counter")]
    pub max_delta_counter: u8,
}

fn in_range<'de, D, T>(d: D, key: &str, range: std::ops::RangeInclusive<T>, why: &str) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de> + PartialOrd + std::fmt::Display,
{
    let v = T::deserialize(d)?;
    if range.contains(&v) {
        Ok(v)
    } else {
        Err(serde::de::Error::custom(format!("{key} = {v}: expected {} to {} ({why})", range.start(), range.end())))
    }
}

fn period_ms<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    in_range(d, "period_ms", 1..=PERIOD_MAX_MS, "ms")
}

fn timeout_cycles<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u16, D::Error> {
    in_range(d, "timeout_cycles", 1..=u16::MAX, "periods without a usable frame")
}

fn max_delta_counter<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u8, D::Error> {
    let top = firmware_core::e2e::COUNTER_MODULO - 1;
    in_range(d, "max_delta_counter", 1..=top, "the alive counter runs modulo 16")
}

fn interface<'de, D: serde::Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    let name = String::deserialize(d)?;
    crate::link::check_interface_name(&name)
        .map_err(|e| serde::de::Error::custom(format!("interface {name:?}: {e}")))?;
    Ok(name)
}

fn non_empty<'de, D: serde::Deserializer<'de>>(d: D, key: &str) -> Result<String, D::Error> {
    let s = String::deserialize(d)?;
    if s.is_empty() {
        return Err(serde::de::Error::custom(format!("{key} cannot be empty")));
    }
    Ok(s)
}

fn prefix<'de, D: serde::Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    non_empty(d, "service_prefix")
}

fn node<'de, D: serde::Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    non_empty(d, "node_name")
}

fn log_path<'de, D: serde::Deserializer<'de>>(d: D) -> Result<PathBuf, D::Error> {
    let p = PathBuf::deserialize(d)?;
    if p.as_os_str().is_empty() {
        return Err(serde::de::Error::custom("path cannot be empty"));
    }
    Ok(p)
}

impl MessageConfig {
    /// The defaults of firmware-core's specification.
    #[must_use]
    pub fn default_for(kind: MessageKind) -> Self {
        let s = kind.spec();
        Self {
            id: s.id,
            data_id_base: s.data_ids.for_counter(0),
            period_ms: s.period_us / 1000,
            timeout_cycles: s.timeout_cycles,
            max_delta_counter: s.max_delta_counter,
        }
    }

    /// The DataID list.
    #[must_use]
    pub const fn data_ids(&self) -> DataIdList {
        DataIdList::sequential(self.data_id_base)
    }

    /// E2E receiver settings for a message of length `len`.
    #[must_use]
    pub const fn receiver(&self, len: usize) -> ReceiverConfig {
        ReceiverConfig {
            ids: self.data_ids(),
            length: len,
            max_delta_counter: self.max_delta_counter,
            timeout_cycles: self.timeout_cycles,
        }
    }
}

/// The four messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Messages {
    /// STEERING.
    pub steering: MessageConfig,
    /// GUIDANCE.
    pub guidance: MessageConfig,
    /// OBSERVATION.
    pub observation: MessageConfig,
    /// POLICY_STATUS.
    pub policy_status: MessageConfig,
}

impl Default for Messages {
    fn default() -> Self {
        Self {
            steering: MessageConfig::default_for(MessageKind::Steering),
            guidance: MessageConfig::default_for(MessageKind::Guidance),
            observation: MessageConfig::default_for(MessageKind::Observation),
            policy_status: MessageConfig::default_for(MessageKind::PolicyStatus),
        }
    }
}

impl Messages {
    /// The settings of one message.
    #[must_use]
    pub fn get(&self, kind: MessageKind) -> &MessageConfig {
        match kind {
            MessageKind::Steering => &self.steering,
            MessageKind::Guidance => &self.guidance,
            MessageKind::Observation => &self.observation,
            MessageKind::PolicyStatus => &self.policy_status,
        }
    }

    /// Which message has this 11-bit id (extended ids are never ours).
    #[must_use]
    pub fn by_id(&self, can_id: u32) -> Option<MessageKind> {
        if can_id & (can_log::candump::CAN_EFF_FLAG | crate::port::CAN_RTR_FLAG | can_log::candump::CAN_ERR_FLAG) != 0 {
            return None;
        }
        [MessageKind::Steering, MessageKind::Guidance, MessageKind::Observation, MessageKind::PolicyStatus]
            .into_iter()
            .find(|&k| u32::from(self.get(k).id) == can_id)
    }
}

/// The candump recording.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordConfig {
    /// Log file (`candump -L` format).
    #[serde(deserialize_with = "log_path")]
    pub path: PathBuf,
    /// Rotate beyond this many bytes (0: never).
    #[serde(default = "default_max_bytes")]
    pub max_bytes: u64,
    /// Flush policy.
    #[serde(default)]
    pub flush: Flush,
    /// Also log frames whose id is not configured.
    #[serde(default)]
    pub foreign: bool,
}

/// A log file's size before it rotates, bytes (100 MiB).
pub const DEFAULT_MAX_BYTES: u64 = 100 << 20;

fn default_max_bytes() -> u64 {
    DEFAULT_MAX_BYTES
}

/// The bridge configuration.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// SocketCAN interface (a Linux interface name: 1 to 15 bytes).
    #[serde(deserialize_with = "interface")]
    pub interface: String,
    /// iceoryx2 service prefix.
    #[serde(default = "default_prefix", deserialize_with = "prefix")]
    pub service_prefix: String,
    /// iceoryx2 node name.
    #[serde(default = "default_node", deserialize_with = "node")]
    pub node_name: String,
    /// Messages decoded from CAN into shared memory.
    #[serde(default = "default_decode")]
    pub decode: Vec<MessageKind>,
    /// Messages taken from shared memory, E2E-protected and sent.
    #[serde(default = "default_encode")]
    pub encode: Vec<MessageKind>,
    /// Publish every received frame on `can/rx`.
    #[serde(default)]
    pub raw_rx: bool,
    /// Send frames published on `can/tx`.
    #[serde(default = "yes")]
    pub raw_tx: bool,
    /// Wait strategy.
    #[serde(default)]
    pub latency: Latency,
    /// The socket's receive queue, bytes (`SO_RCVBUFFORCE`, or `SO_RCVBUF`
    /// capped by `net.core.rmem_max` without `CAP_NET_ADMIN`; the kernel
    /// doubles the value for its bookkeeping): what absorbs a stall of the
    /// bridge at bus saturation. 0 keeps the kernel's default (about 200
    /// frames), as `candump -r` does.
    #[serde(default = "default_rx_buffer")]
    pub rx_buffer_bytes: u32,
    /// CPUs the bridge's thread may run on (`sched_setaffinity(2)`, applied
    /// by [`crate::bridge::Bridge::new`]); empty: the scheduler's choice.
    /// The same CPU as the clients it serves saves a cross-CPU wake-up at
    /// each hand-over ([`crate::affinity`]).
    #[serde(default, deserialize_with = "cpu_list")]
    pub cpus: Vec<usize>,
    /// Recording (none: no log).
    #[serde(default)]
    pub record: Option<RecordConfig>,
    /// Print the counters to stderr every this many seconds, a health line
    /// a supervisor or a person can watch (0: only on exit).
    #[serde(default)]
    pub health_every_s: u32,
    /// Message ids, DataIDs, rates and time-outs.
    #[serde(default)]
    pub messages: Messages,
}

/// 32 MiB: about 40 000 queued frames (a socket buffer holds each frame with
/// its `sk_buff`, some 800 bytes), 5 s of a saturated 1 Mbit/s classic bus:
/// enough to ride out a stall of the log's storage or of the CPU. At 8 MiB
/// (1.2 s) the bridge lost 2 179 of 507 852 frames in a 60 s benchmark row
/// while the VM's 2 vCPUs, shared with the load generator and `candump`,
/// fell behind (docs/benchmarks.md). The kernel takes memory for it only
/// while frames wait.
pub const DEFAULT_RX_BUFFER_BYTES: u32 = 32 << 20;

/// `cpus`: every CPU within what a CPU set holds, refused while parsing so
/// that the error carries the line.
fn cpu_list<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<usize>, D::Error> {
    let cpus = Vec::<usize>::deserialize(d)?;
    match cpus.iter().find(|&&cpu| cpu >= crate::affinity::MAX_CPUS) {
        Some(&cpu) => {
            Err(serde::de::Error::custom(format!("cpus: {}", crate::affinity::AffinityError::OutOfRange { cpu })))
        }
        None => Ok(cpus),
    }
}

fn default_rx_buffer() -> u32 {
    DEFAULT_RX_BUFFER_BYTES
}
fn default_prefix() -> String {
    "hugdrl".into()
}
fn default_node() -> String {
    "can-bridge".into()
}
fn default_decode() -> Vec<MessageKind> {
    vec![MessageKind::Steering, MessageKind::Guidance, MessageKind::PolicyStatus]
}
fn default_encode() -> Vec<MessageKind> {
    vec![MessageKind::Observation]
}
fn yes() -> bool {
    true
}

impl BridgeConfig {
    /// Defaults for `interface`.
    #[must_use]
    pub fn for_interface(interface: &str) -> Self {
        Self {
            interface: interface.into(),
            service_prefix: default_prefix(),
            node_name: default_node(),
            decode: default_decode(),
            encode: default_encode(),
            raw_rx: false,
            raw_tx: true,
            latency: Latency::Event,
            rx_buffer_bytes: DEFAULT_RX_BUFFER_BYTES,
            cpus: Vec::new(),
            health_every_s: 0,
            record: None,
            messages: Messages::default(),
        }
    }

    /// Parses TOML text; `origin` names the file in errors.
    ///
    /// # Errors
    /// Syntax, unknown keys, wrong types, or a message both decoded and
    /// encoded; the message names `origin` and the line.
    pub fn parse(text: &str, origin: &str) -> anyhow::Result<Self> {
        let cfg: Self = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(0, |s| text[..s.start.min(text.len())].matches('\n').count() + 1);
            anyhow::anyhow!("{origin}:{line}: {}", e.message())
        })?;
        for k in &cfg.decode {
            anyhow::ensure!(!cfg.encode.contains(k), "{origin}: {k:?} is both decoded and encoded");
        }
        let ids: Vec<u16> =
            [MessageKind::Steering, MessageKind::Guidance, MessageKind::Observation, MessageKind::PolicyStatus]
                .iter()
                .map(|&k| cfg.messages.get(k).id)
                .collect();
        for (i, a) in ids.iter().enumerate() {
            anyhow::ensure!(*a <= 0x7FF, "{origin}: message id 0x{a:X} is not an 11-bit id");
            anyhow::ensure!(!ids[i + 1..].contains(a), "{origin}: two messages share id 0x{a:X}");
        }
        Ok(cfg)
    }

    /// Reads a TOML file.
    ///
    /// # Errors
    /// I/O or [`BridgeConfig::parse`].
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_frame_spec() {
        let c = BridgeConfig::parse("interface = \"vcan0\"\n", "t.toml").expect("valid");
        assert_eq!(c, BridgeConfig::for_interface("vcan0"));
        assert_eq!(c.messages.steering.id, 0x0C1);
        assert_eq!(c.messages.by_id(0x3A0), Some(MessageKind::Observation));
        assert_eq!(c.messages.by_id(0x3A0 | can_log::candump::CAN_EFF_FLAG), None);
    }

    #[test]
    fn errors_name_the_file_and_line() {
        let e = BridgeConfig::parse("interface = \"vcan0\"\n\n[record]\npath = \"x\"\nbogus = 1\n", "b.toml")
            .expect_err("unknown key");
        let s = e.to_string();
        assert!(s.starts_with("b.toml:5:"), "{s}");
        let e = BridgeConfig::parse("interface = \"v\"\n[messages.guidance]\nid = 0x0C1\ndata_id_base = 1\nperiod_ms = 1\ntimeout_cycles = 1\nmax_delta_counter = 1\n", "c.toml")
            .expect_err("duplicate id");
        assert!(e.to_string().contains("share id 0xC1"), "{e}");
        let e = BridgeConfig::parse("interface = \"v\"\nencode = [\"steering\"]\n", "d.toml").expect_err("both");
        assert!(e.to_string().contains("both"), "{e}");
        let e = BridgeConfig::parse("interface = \"v\"\n\ncpus = [0, 4096]\n", "e.toml").expect_err("no such CPU");
        assert!(e.to_string().starts_with("e.toml:3: cpus: CPU 4096"), "{e}");
        let c = BridgeConfig::parse("interface = \"v\"\ncpus = [1, 0]\n", "f.toml").expect("valid");
        assert_eq!(c.cpus, vec![1, 0]);
    }

    #[test]
    fn values_that_cannot_work_are_refused_at_their_line() {
        let message = |key: &str, v: &str| {
            let mut keys = vec![
                ("id", "0x0C1"),
                ("data_id_base", "16"),
                ("period_ms", "10"),
                ("timeout_cycles", "10"),
                ("max_delta_counter", "3"),
            ];
            for k in &mut keys {
                if k.0 == key {
                    k.1 = v;
                }
            }
            let body: String = keys.iter().map(|(k, v)| format!("{k} = {v}\n")).collect();
            format!("interface = \"vcan0\"\n[messages.steering]\n{body}")
        };
        for (key, v, line) in [
            ("period_ms", "0", 5),
            ("period_ms", "10001", 5),
            ("timeout_cycles", "0", 6),
            ("max_delta_counter", "0", 7),
            ("max_delta_counter", "16", 7),
        ] {
            let e = BridgeConfig::parse(&message(key, v), "m.toml").expect_err(key).to_string();
            assert!(e.starts_with(&format!("m.toml:{line}: {key} = {v}: expected")), "{e}");
        }
        assert!(BridgeConfig::parse(&message("period_ms", "10000"), "m.toml").is_ok());
        for (text, want) in [
            ("interface = \"\"\n", "t.toml:1: interface \"\": an interface name cannot be empty"),
            (
                "interface = \"vcan0123456789ab\"\n",
                "t.toml:1: interface \"vcan0123456789ab\": an interface name has at most 15",
            ),
            ("interface = \"vcan 0\"\n", "t.toml:1: interface \"vcan 0\": an interface name cannot be"),
            ("interface = \"vcan0\"\nservice_prefix = \"\"\n", "t.toml:2: service_prefix cannot be empty"),
            ("interface = \"vcan0\"\nnode_name = \"\"\n", "t.toml:2: node_name cannot be empty"),
            ("interface = \"vcan0\"\n[record]\npath = \"\"\n", "t.toml:3: path cannot be empty"),
        ] {
            let e = BridgeConfig::parse(text, "t.toml").expect_err(text).to_string();
            assert!(e.starts_with(want), "{e}");
        }
    }
}
