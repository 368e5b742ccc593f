//! # hugdrl-experiment
//!
//! The paper's experiments with simulated cohorts. [`stats`]: the tests its
//! tables report, as scipy.stats computes them.

#![deny(unsafe_code)]

pub mod stats;
