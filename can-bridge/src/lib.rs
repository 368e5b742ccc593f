//! # can-bridge
//!
//! SocketCAN (vcan or a real bus) ↔ iceoryx2 shared memory for hugdrl's
//! STEERING, GUIDANCE and OBSERVATION frames, candump log reading, writing
//! and replay, and the `ecu` process (firmware-core on Linux). The frame
//! codecs are `firmware_core::wire`, shared with the ECU.
//!
//! This crate holds no code yet: the can-bridge issue fills it. Its place in
//! the workspace is fixed so that the layout and CI are final.
