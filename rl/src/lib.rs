//! # hugdrl-rl
//!
//! Reinforcement and imitation learning: TD3 with the Hug-DRL actor loss
//! and the paper's baselines ([`td3`]); what each method does at the points
//! of Algorithm 1 where they differ ([`learner`]); replay ([`replay`]); what
//! the trainer steps ([`mod@env`]: the driving chain and Pendulum-v1); one
//! run's settings ([`config`]); the training loop ([`train`]) with its log
//! ([`log`]) and resumable checkpoints ([`checkpoint`]); evaluation
//! ([`eval`]); the main job's export and report ([`job`]); plots ([`plot`]);
//! the update's benchmark ([`mod@bench`]); and the crate's errors
//! ([`error`]).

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
