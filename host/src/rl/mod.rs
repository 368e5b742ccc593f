//! Reinforcement and imitation learning: TD3 with the Hug-DRL actor loss and
//! the paper's baselines ([`td3`]), replay ([`replay`]), networks on
//! candle-core ([`nn`]), environments ([`mod@env`]), the training loop with
//! resumable checkpoints ([`train`]), evaluation ([`eval`]) and plots
//! ([`plot`]).

pub mod env;
pub mod eval;
pub mod job;
pub mod nn;
pub mod plot;
pub mod replay;
pub mod td3;
pub mod train;
