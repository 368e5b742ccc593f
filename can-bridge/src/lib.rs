//! # can-bridge
//!
//! SocketCAN (vcan or a real bus) ↔ iceoryx2 shared memory for hugdrl's
//! STEERING, GUIDANCE, OBSERVATION and POLICY_STATUS frames, candump log
//! reading, writing and replay, and the `ecu` process (firmware-core on
//! Linux). The frame layouts are `firmware_core::wire`, shared with the ECU.
//!
//! * candump logs: the `can-log` crate, shared with the trainer.
//! * [`shm`]: the `#[repr(C)]` payloads and service names other iceoryx2
//!   clients use.
//! * [`config`]: the bridge's TOML configuration.
//! * [`port`]: a SocketCAN port (the `socketcan` crate) and frame conversions.
//! * [`codec`]: firmware-core's codecs with configured ids and DataIDs.
//! * [`recorder`]: the bridge's rotating candump log and its flush policy.
//! * [`bridge`]: the event loop.
//! * [`affinity`]: the CPUs the bridge (or a client) runs on.
//! * [`replay`]: canplayer-style replay onto CAN or into shared memory.
//! * [`ecu`]: the ECU logic of the `ecu` binary.
//! * [`diag`]: UDS over ISO-TP, the ECU's end and the tester's (`hugdrl flash`).
//! * [`slots`]: the `ecu`'s weight slots on disk, kept across restarts.
//! * [`transport`]: the tester's frame links and message transports.
//! * [`kernel_isotp`]: the kernel's ISO-TP sockets as the tester's transport.
//! * [`slcan_link`]: a CAN link through an slcan serial line (a USB–CAN adapter, the ECU image's UART).
//! * [`bench`](mod@bench): latency figures (`can-bridge bench`).

pub mod affinity;
pub mod bench;
pub mod bridge;
pub mod codec;
pub mod config;
pub mod diag;
pub mod ecu;
pub mod exit;
pub mod kernel_isotp;
pub mod link;
pub mod port;
pub mod recorder;
pub mod replay;
pub mod sample_clock;
pub mod shm;
pub mod slcan_link;
pub mod slots;
pub mod transport;
