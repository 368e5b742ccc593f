//! Reinforcement and imitation learning: TD3 with the Hug-DRL actor loss and
//! the paper's baselines ([`td3`]), replay ([`replay`]), networks on
//! candle-core ([`nn`], each pass one hand-written node of [`engine`] on the CPU), environments ([`mod@env`]), the training loop with
//! resumable checkpoints ([`train`]), evaluation ([`eval`]) and plots
//! ([`plot`]).

#[cfg(feature = "train")]
pub mod engine;
pub mod env;
pub mod eval;
#[cfg(feature = "train")]
pub mod finetune;
#[cfg(feature = "train")]
pub mod job;
#[cfg(feature = "train")]
pub mod nn;
pub mod plot;
pub mod replay;
#[cfg(feature = "train")]
pub mod td3;
#[cfg(feature = "train")]
pub mod train;
