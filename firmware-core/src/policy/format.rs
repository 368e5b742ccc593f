//! The weight blob: a versioned, checksummed postcard message that is read
//! in place (zero-copy), so an ECU keeps the weights in flash.
//!
//! `blob = postcard(Model) ‖ CRC-32(postcard(Model)) as u32 little endian`.
//! Every array is a postcard byte string (`varint(len) ‖ bytes`) that the
//! policy borrows; multi-byte elements are little endian. The byte-level
//! specification is `docs/weights.md`.

use serde::{de, ser::SerializeSeq, Deserialize, Deserializer, Serialize, Serializer};

/// First four bytes of every blob.
pub const MAGIC: [u8; 4] = *b"HGDL";
/// The format version this code writes. Version 2 added [`Layer::Head`].
pub const FORMAT_VERSION: u16 = 2;
/// The oldest format version this code reads (version 1: no `Head`).
pub const OLDEST_FORMAT_VERSION: u16 = 1;
/// Most layers a model may have.
pub const MAX_LAYERS: usize = 12;

/// Which network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ModelKind {
    /// The compact MLP on the vector observation.
    Mlp,
    /// The paper's CNN actor on the 45×80 semantic image.
    Cnn,
}

/// Per-tensor affine quantisation: real = scale · (q − zero_point).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct QParams {
    /// Scale, > 0, finite.
    pub scale: f32,
    /// Zero point.
    pub zero_point: i8,
}

/// Where the weights came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance<'a> {
    /// Training algorithm (e.g. "hug-drl").
    pub algorithm: &'a str,
    /// Training seed.
    pub seed: u64,
    /// Environment steps trained.
    pub steps: u64,
    /// Identifier of these weights (sent in POLICY_STATUS `WeightsId`).
    pub weights_id: u32,
}

/// The input tensor and its normalisation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputSpec<'a> {
    /// Shape (channels, height, width); a vector is (n, 1, 1).
    pub shape: [u16; 3],
    /// OBSERVATION feature-layout id the policy expects (0: image input).
    pub layout_id: u8,
    /// Per-feature normalisation x' = (x − offset) · scale: `n` f32 offsets, LE.
    pub norm_offset: &'a [u8],
    /// `n` f32 scales, LE (`n` = number of input elements, or 0 for none).
    pub norm_scale: &'a [u8],
    /// Quantisation of the normalised input.
    pub quant: QParams,
}

/// Network output → action.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionMap {
    /// α = alpha_scale · y + alpha_offset, y the dequantised network output.
    pub alpha_scale: f32,
    /// See `alpha_scale`.
    pub alpha_offset: f32,
    /// Handwheel range: angle = (0.5 − α) · 2 · range, degrees.
    pub handwheel_range_deg: f32,
}

/// A layer. Weights are OHWI (TFLite's layout) and activations HWC.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Layer<'a> {
    /// Fully connected: `out[o] = requant(bias[o] + Σ_i w[o][i]·(x[i] − zp_in))`.
    Dense {
        /// Inputs.
        in_features: u16,
        /// Outputs.
        out_features: u16,
        /// `out·in` int8 weights, row-major (symmetric, per-output-channel scale).
        weights: &'a [u8],
        /// `out` int32 biases, LE (scale `s_in·s_w[o]`).
        bias: &'a [u8],
        /// `out` int32 Q31 multipliers, LE.
        multiplier: &'a [u8],
        /// `out` int8 shifts.
        shift: &'a [u8],
        /// Output quantisation.
        output: QParams,
        /// Fused ReLU.
        relu: bool,
    },
    /// 2-D convolution, valid padding, stride 1.
    Conv2d {
        /// Output channels.
        out_channels: u16,
        /// Square kernel size.
        kernel: u8,
        /// `out·k·k·in` int8 weights, OHWI.
        weights: &'a [u8],
        /// `out` int32 biases, LE.
        bias: &'a [u8],
        /// `out` int32 multipliers, LE.
        multiplier: &'a [u8],
        /// `out` int8 shifts.
        shift: &'a [u8],
        /// Output quantisation.
        output: QParams,
        /// Fused ReLU.
        relu: bool,
    },
    /// Max pooling, window = stride = `size`, floor (valid) output size.
    MaxPool2d {
        /// Window and stride.
        size: u8,
    },
    /// Reshape to a vector (HWC order).
    Flatten,
    /// Elementwise lookup table: out = table[q + 128] (int8 tanh / logistic,
    /// as TFLite's LUT kernels).
    Lut {
        /// 256 int8 entries.
        table: &'a [u8],
        /// Output quantisation.
        output: QParams,
        /// What the table computes (informational).
        function: LutFunction,
    },
    /// The action head, the network's last layer: one output
    /// `y = tanh(scale · (bias + Σ_i w[i]·(x[i] − zp_in)))` in f32
    /// ([`super::kernels::tanh`], within 1.5e-7 of tanh). The sum is
    /// dequantised instead of requantised to int8, so the action is not
    /// rounded to 256 levels (an int8 pre-tanh tensor moves α in steps of
    /// 0.0157 near straight ahead, 4.2° of handwheel).
    Head {
        /// One int8 weight per input (symmetric).
        weights: &'a [u8],
        /// The bias (scale `scale`).
        bias: i32,
        /// The sum's real scale `s_in·s_w`: finite, > 0.
        scale: f32,
    },
}

/// Function of a [`Layer::Lut`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LutFunction {
    /// tanh.
    Tanh,
    /// logistic σ.
    Sigmoid,
}

/// Up to [`MAX_LAYERS`] layers, stored without allocation; on the wire a
/// postcard sequence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayerTable<'a> {
    layers: [Option<Layer<'a>>; MAX_LAYERS],
    len: usize,
}

impl<'a> LayerTable<'a> {
    /// An empty table.
    #[must_use]
    pub const fn new() -> Self {
        Self { layers: [None; MAX_LAYERS], len: 0 }
    }

    /// Appends a layer; `Err` with the layer back if the table is full.
    ///
    /// # Errors
    /// The table holds [`MAX_LAYERS`] already.
    pub fn push(&mut self, layer: Layer<'a>) -> Result<(), Layer<'a>> {
        match self.layers.get_mut(self.len) {
            Some(slot) => {
                *slot = Some(layer);
                self.len = self.len.saturating_add(1);
                Ok(())
            }
            None => Err(layer),
        }
    }

    /// The layers in order.
    pub fn iter(&self) -> impl Iterator<Item = &Layer<'a>> {
        self.layers.iter().take(self.len).flatten()
    }

    /// Number of layers.
    #[must_use]
    pub const fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    #[must_use]
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl Default for LayerTable<'_> {
    fn default() -> Self {
        Self::new()
    }
}

impl Serialize for LayerTable<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.len))?;
        for l in self.iter() {
            seq.serialize_element(l)?;
        }
        seq.end()
    }
}

impl<'de: 'a, 'a> Deserialize<'de> for LayerTable<'a> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<'a>(core::marker::PhantomData<&'a ()>);
        impl<'de: 'a, 'a> de::Visitor<'de> for V<'a> {
            type Value = LayerTable<'a>;
            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str("at most 12 layers")
            }
            fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut t = LayerTable::new();
                while let Some(l) = seq.next_element::<Layer<'a>>()? {
                    t.push(l).map_err(|_| de::Error::custom("more than 12 layers"))?;
                }
                Ok(t)
            }
        }
        d.deserialize_seq(V(core::marker::PhantomData))
    }
}

/// The whole model (everything before the CRC trailer).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Model<'a> {
    /// [`MAGIC`].
    pub magic: [u8; 4],
    /// [`FORMAT_VERSION`].
    pub format_version: u16,
    /// Which network.
    pub kind: ModelKind,
    /// Provenance.
    #[serde(borrow)]
    pub provenance: Provenance<'a>,
    /// Input.
    #[serde(borrow)]
    pub input: InputSpec<'a>,
    /// Layers.
    #[serde(borrow)]
    pub layers: LayerTable<'a>,
    /// Output → action.
    pub action: ActionMap,
}
