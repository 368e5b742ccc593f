//! # can-log
//!
//! CAN bus logs as the people who log cars write them, read and written
//! without the bus: the bridge records with it, replay and fine-tuning read
//! with it, and its readers are fuzzed on their own (no SocketCAN, no shared
//! memory in this crate).
//!
//! * [`candump`]: can-utils `candump -L` text (classic, FD and XL frames,
//!   error frames, drop notices).
//! * [`asc`]: Vector ASC (CANoe, CANalyzer, python-can), read and written.

pub mod asc;
pub mod candump;
mod lines;

pub use lines::{shown, LogError, OnError, ParseError, MAX_KEPT, MAX_LINE_BYTES};
