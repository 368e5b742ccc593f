//! # hugdrl-nn
//!
//! Feed-forward networks on candle-core for TD3: a [`Net`] is one flat
//! parameter vector mirrored on the host, its forward and backward pass one
//! candle custom op on the CPU ([`engine`]) over hand-written kernels
//! (`kernels`: `gemm` products, direct convolutions, pooling, and the
//! allocator settings their buffers want, [`keep_freed_memory`]), with
//! [`Adam`], Polyak averaging, and the conversion of an actor into the
//! [`hugdrl_policy::FloatNet`] the quantiser reads.
//!
//! `unsafe` is denied everywhere but the kernels, where each block's
//! precondition is a value its constructor checked.

#![deny(unsafe_code)]

pub mod engine;
#[allow(unsafe_code)]
mod kernels;
pub mod net;
pub mod pool;
pub mod spec;

pub use kernels::heap::keep_freed_memory;
pub use net::{Adam, Net};
pub use spec::{mlp_specs, paper_cnn_specs, Head, LayerSpec, NnError};
