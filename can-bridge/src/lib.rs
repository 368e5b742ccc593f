//! # can-bridge
//!
//! SocketCAN (vcan or a real bus) ↔ iceoryx2 shared memory for hugdrl's
//! STEERING, GUIDANCE and OBSERVATION frames, candump log reading, writing
//! and replay, and the `ecu` process (firmware-core on Linux). The frame
//! codecs are `firmware_core::wire`, shared with the ECU.
//!
//! Built so far: [`candump`], the reader and writer of can-utils log files
//! that the bridge (recording, replay) and the trainer (fine-tuning from CAN
//! logs) share. The SocketCAN/iceoryx2 bridge and the `ecu` process are the
//! can-bridge issue's remaining work.

pub mod candump;
