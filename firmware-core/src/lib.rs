//! # firmware-core
//!
//! The control core that hugdrl's trainer, its CAN bridge and the ECU all run:
//! one intervention detector, one authority switch, one set of frame codecs.
//!
//! `#![no_std]`, no allocation, no panics: every entry point returns a value
//! or a typed error, and the `panic-proof` crate links a Cortex-M4F binary that
//! calls all of them with a panic handler that cannot link. Any reachable
//! panic therefore fails the build.
//!
//! | module | what it is | source |
//! |---|---|---|
//! | [`units`] | handwheel angle ↔ normalised action α, time stamps | paper, Methods, action space |
//! | [`detector`] | human-intervention detector (I(s_t)) | paper Eq. 22–23 |
//! | [`authority`] | control-authority switch with watchdogs | paper Eq. 2a |
//! | [`boot`] | the boot record: which weight slot drives after a reset, checked again at start | |
//! | [`control`] | detector + switch wired as every runtime uses them | |
//! | [`crc`] | CRC-8H2F (AUTOSAR), CRC-32 (IEEE) | AUTOSAR SWS CRC Library |
//! | [`ed25519`] | Ed25519 check of a signed weight image | RFC 8032 §5.1.7 |
//! | [`diag`] | the ECU's diagnostic endpoint: ISO-TP in front of the UDS server | |
//! | [`e2e`] | E2E Profile 2 protect / check state machine | AUTOSAR E2E Protocol Spec., Profile 2 |
//! | [`isotp`] | ISO-TP transport: single, first, consecutive and flow-control frames on CAN and CAN FD | ISO 15765-2 |
//! | [`policy`] | int8 policy inference from a checksummed weight blob | TFLite int8 scheme |
//! | [`slcan`] | CAN frames as text lines on a serial link | Lawicel CANUSB; CANable 2 for CAN FD |
//! | [`uds`] | UDS server: a signed weight download into A/B slots | ISO 14229-1 |
//! | [`wire`] | STEERING, GUIDANCE, OBSERVATION, POLICY_STATUS frames | `docs/frames.md` |
//!
//! Physical units are in every name: `angle_deg`, `rate_dps` (degrees per
//! second), `timestamp_us` (microseconds on a monotonic clock).
#![no_std]
// The panic lints guard the firmware; unit tests may assert and index.
#![cfg_attr(
    test,
    allow(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing,
        clippy::arithmetic_side_effects,
        clippy::integer_division,
        clippy::modulo_arithmetic,
        clippy::float_cmp,
        clippy::cast_possible_wrap,
        clippy::missing_panics_doc
    )
)]

#[cfg(test)]
extern crate std;

pub mod authority;
pub mod boot;
pub mod control;
pub mod crc;
pub mod detector;
pub mod diag;
pub mod e2e;
pub mod ed25519;
pub mod flags;
pub mod isotp;
pub mod policy;
pub mod slcan;
pub mod uds;
pub mod units;
pub mod wire;

pub use authority::{Authority, AuthoritySwitch, Faults, SwitchConfig, SwitchOutput};
pub use control::ControlCore;
pub use detector::{Detection, DetectorConfig, InterventionDetector};

/// A configuration parameter is invalid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("invalid configuration: {field} {reason}")]
pub struct ConfigError {
    /// The parameter (struct field name).
    pub field: &'static str,
    /// What is wrong with it.
    pub reason: &'static str,
}
