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
//! * [`blf`]: Vector BLF, binary, read and written.
//! * [`dbc`]: a signal of a car's own DBC, decoded from logged frames.
//! * [`open`](mod@open): one reader front for every format.
//! * [`summary`]: what a log holds (`hugdrl log info`).

pub mod asc;
pub mod blf;
pub mod candump;
pub mod dbc;
mod lines;
pub mod open;
pub mod summary;

pub use lines::{shown, LogError, OnError, ParseError, MAX_KEPT, MAX_LINE_BYTES};

#[cfg(test)]
mod strategies;
