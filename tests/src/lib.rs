//! Cross-crate integration and hardware-in-the-loop tests of hugdrl, and the
//! harnesses they share.
//!
//! The tests live in `tests/tests/*.rs`; helper scripts they run are in
//! `tests/scripts/`; [`ecu`] builds the Cortex-M4F ECU image and runs it in
//! QEMU (the bit-exact test and the `ecu-bench` benchmark both use it).

pub mod ecu;
pub mod hil;
pub mod peer;
