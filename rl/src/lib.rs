//! # hugdrl-rl
//!
//! Reinforcement and imitation learning: TD3 with the Hug-DRL actor loss
//! and the paper's baselines ([`td3`]), replay ([`replay`]), what the
//! trainer steps ([`mod@env`]: the driving chain and Pendulum-v1), the
//! training loop with resumable checkpoints ([`train`]), evaluation
//! ([`eval`]), the main job's export and report ([`job`]), plots ([`plot`])
//! and the update's benchmark ([`mod@bench`]).

#![deny(unsafe_code)]

pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod env;
pub mod error;
pub mod eval;
pub mod job;
pub mod learner;
pub mod log;
pub mod plot;
pub mod replay;
pub mod td3;
pub mod train;
