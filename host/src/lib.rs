//! # host
//!
//! The hugdrl trainer side: the driving simulator ([`sim`]), simulated
//! participants ([`human`]) and the human-in-the-loop chain that joins them
//! with firmware-core's detector and authority switch ([`guided`]). The
//! trainer (TD3/Hug-DRL and baselines), evaluation and export come next.

pub mod agents;
pub mod bench;
pub mod gptq;
pub mod guided;
pub mod human;
pub mod io;
pub mod policy;
pub mod rl;
pub mod rng;
pub mod session;
pub mod sim;
