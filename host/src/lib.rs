//! # host
//!
//! The hugdrl trainer and the `hugdrl` CLI live here: the driving simulator,
//! simulated participants, TD3/Hug-DRL and its baselines on candle-core,
//! evaluation, int8 export and fine-tuning from CAN logs. They run the
//! control path of `firmware-core` (intervention detector and authority
//! switch) exactly as the ECU does.
//!
//! This crate holds no code yet: the simulator and trainer issues fill it.
//! Its place in the workspace is fixed so that the layout and CI are final.
