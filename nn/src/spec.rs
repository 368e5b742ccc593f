//! What a network is made of: its layers, its head, the paper's shapes, and
//! the errors of the network code.

use serde::{Deserialize, Serialize};

/// Errors of the network code.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// candle failed.
    #[error("tensor operation: {0}")]
    Candle(#[from] candle_core::Error),
    /// A layer does not fit its input.
    #[error("network layout: {0}")]
    Spec(String),
    /// A checkpointed parameter list does not fit the network.
    #[error("parameter {index}: {found} values, the network needs {expected}")]
    Shape {
        /// Parameter index.
        index: usize,
        /// Values in the checkpoint.
        found: usize,
        /// Values the network has.
        expected: usize,
    },
}

/// One layer of a [`Net`](crate::Net).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LayerSpec {
    /// y = x W + b, W stored `[in, out]`; ReLU after if `relu`.
    Dense {
        /// Inputs.
        inputs: usize,
        /// Outputs.
        outputs: usize,
        /// ReLU after.
        relu: bool,
    },
    /// Valid stride-1 convolution (NCHW), kernel `[out, in, k, k]`, ReLU after.
    Conv {
        /// Input channels.
        in_channels: usize,
        /// Output channels.
        out_channels: usize,
        /// Square kernel size.
        kernel: usize,
    },
    /// Max pooling, window = stride.
    MaxPool {
        /// Window.
        size: usize,
    },
    /// `[B, C, H, W]` → `[B, C·H·W]`.
    Flatten,
}

/// What the last layer's output becomes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Head {
    /// Unbounded (a critic's Q).
    Linear,
    /// α = 0.5 + 0.5·tanh(z) ∈ [0, 1] (an actor's steering action).
    Alpha,
}

/// Dense layers `inputs → hidden… → outputs`, ReLU between.
#[must_use]
pub fn mlp_specs(inputs: usize, hidden: &[usize], outputs: usize) -> Vec<LayerSpec> {
    let mut v = Vec::new();
    let mut prev = inputs;
    for &h in hidden {
        v.push(LayerSpec::Dense { inputs: prev, outputs: h, relu: true });
        prev = h;
    }
    v.push(LayerSpec::Dense { inputs: prev, outputs, relu: false });
    v
}

/// The paper's CNN actor body (Supp. Table 8; the authors' code):
/// 1×45×80 → conv 6@6×6 → pool 2 → conv 16@6×6 → pool 2 → 1792 → 256 →
/// 128 → 64 → 1.
#[must_use]
pub fn paper_cnn_specs() -> Vec<LayerSpec> {
    vec![
        LayerSpec::Conv { in_channels: 1, out_channels: 6, kernel: 6 },
        LayerSpec::MaxPool { size: 2 },
        LayerSpec::Conv { in_channels: 6, out_channels: 16, kernel: 6 },
        LayerSpec::MaxPool { size: 2 },
        LayerSpec::Flatten,
        LayerSpec::Dense { inputs: 1792, outputs: 256, relu: true },
        LayerSpec::Dense { inputs: 256, outputs: 128, relu: true },
        LayerSpec::Dense { inputs: 128, outputs: 64, relu: true },
        LayerSpec::Dense { inputs: 64, outputs: 1, relu: false },
    ]
}
