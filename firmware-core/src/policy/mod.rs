//! int8 policy inference from a weight blob, with TFLite int8 semantics.
//!
//! ```text
//! blob (flash) ──Policy::from_bytes──► Policy (borrows the blob; validated)
//! observation ──normalise, quantise──► int8 ──layers──► int8 ──head: Σ, f32 tanh──► y ──► α, angle
//! ```
//!
//! * Symmetric int8 weights with one scale per output channel, asymmetric
//!   int8 activations with a zero point per tensor, int32 biases, and
//!   requantisation with a Q31 multiplier and shift using gemmlowp rounding
//!   ([`quant`]): TFLite's `FullyConnected`/`ConvPerChannel` reference
//!   kernels, which CMSIS-NN reproduces.
//! * Layers: Dense, Conv2D (valid, stride 1), MaxPool2D, ReLU (fused),
//!   Flatten, and either the output non-linearity as a 256-entry table
//!   (TFLite's int8 tanh/logistic LUT) or the action head (since format
//!   version 2: the last layer's int32 sum dequantised and its tanh in f32,
//!   so the action is not rounded to 256 levels).
//! * [`Policy::from_bytes`] checks everything before returning: length,
//!   CRC-32, magic, version, every layer's shapes against the previous
//!   layer's output, array lengths, quantisation parameters, and that the
//!   largest activation fits the scratch capacity `N`. After that inference
//!   cannot fail except for an input of the wrong length or a non-finite
//!   input, which [`Policy::infer`] reports.
//! * No allocation: the caller owns a [`Scratch<N>`] (two `N`-byte
//!   activation buffers and 4 KiB of work space). Weights are read in place
//!   from the blob.
//! * Three plans with the same results bit for bit: the TFLite reference
//!   kernels layer by layer (`Kernel::Portable`), the blocked plan of
//!   [`fast`] (`Kernel::Dsp`: SMLAD micro-kernels, convolution fused with
//!   2×2 pooling, weights read from the blob), and for a dense network the
//!   [`prepared`] plan ([`Policy::prepare`]: weights extended into the
//!   scratch once, the fastest on the ECU).

pub mod fast;
pub mod format;
pub mod kernels;
pub mod prepared;
pub mod quant;
pub mod simd;

use crate::crc::crc32;
use format::{Layer, Model, ModelKind, Provenance, FORMAT_VERSION, MAGIC, MAX_LAYERS, OLDEST_FORMAT_VERSION};
pub use kernels::Kernel;
use kernels::{Requant, Shape};

/// Buffers for inference: two activation buffers of `N` bytes (ping-pong)
/// and the blocked plan's [`fast::WORK_WORDS`] words of 16-bit-pair work
/// space (word-aligned). Lent to [`Policy::prepare`], the part of the first
/// buffer that the network's tensors leave unused holds the prepared
/// weights.
#[derive(Clone, Debug)]
pub struct Scratch<const N: usize> {
    a: [i8; N],
    b: [i8; N],
    work: [u32; fast::WORK_WORDS],
}

impl<const N: usize> Scratch<N> {
    /// Zeroed buffers.
    #[must_use]
    pub const fn new() -> Self {
        Self { a: [0; N], b: [0; N], work: [0; fast::WORK_WORDS] }
    }
}

impl<const N: usize> Scratch<N> {
    /// The two activation buffers and the work space, for code that runs
    /// another library's kernels in the same memory between decisions
    /// (`ecu-bench --against cmsis-nn`).
    pub fn parts(&mut self) -> (&mut [i8; N], &mut [i8; N], &mut [u32; fast::WORK_WORDS]) {
        (&mut self.a, &mut self.b, &mut self.work)
    }
}

impl<const N: usize> Default for Scratch<N> {
    fn default() -> Self {
        Self::new()
    }
}

/// Why a blob was refused. Nothing is loaded when any check fails.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BlobError {
    /// Shorter than the CRC trailer plus a header.
    #[error("weight blob: {0} bytes is too short")]
    TooShort(usize),
    /// The CRC-32 trailer does not match.
    #[error("weight blob: CRC-32 0x{stored:08X} stored, 0x{computed:08X} computed")]
    Crc {
        /// Trailer value.
        stored: u32,
        /// Computed over the rest.
        computed: u32,
    },
    /// postcard could not decode the model.
    #[error("weight blob: cannot decode the model: {0}")]
    Decode(postcard::Error),
    /// Bytes left between the model and the CRC.
    #[error("weight blob: {0} bytes after the model")]
    Trailing(usize),
    /// Not a hugdrl blob.
    #[error("weight blob: magic {0:02X?} is not \"HGDL\"")]
    Magic([u8; 4]),
    /// A format version this code does not read.
    #[error("weight blob: format version {found}, this reader supports {OLDEST_FORMAT_VERSION} to {FORMAT_VERSION}")]
    Version {
        /// Version in the blob.
        found: u16,
    },
    /// The input description is invalid.
    #[error("weight blob: input: {0}")]
    Input(&'static str),
    /// A layer is invalid.
    #[error("weight blob: layer {index}: {reason}")]
    Layer {
        /// Layer index from 0.
        index: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// The model must end in a single output value.
    #[error("weight blob: the network's output has {0} elements, expected 1")]
    Output(usize),
    /// The largest activation does not fit the scratch buffers.
    #[error("weight blob: needs {needed} bytes of scratch per buffer, capacity is {capacity}")]
    Scratch {
        /// Bytes needed.
        needed: usize,
        /// `N`.
        capacity: usize,
    },
    /// The action mapping is not finite.
    #[error("weight blob: action mapping is not finite")]
    Action,
}

/// An observation the policy cannot take.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum InputError {
    /// Wrong number of values.
    #[error("policy input: {found} values, expected {expected}")]
    Length {
        /// Expected.
        expected: usize,
        /// Given.
        found: usize,
    },
    /// NaN or infinite value.
    #[error("policy input: value {index} is not finite")]
    NonFinite {
        /// Index.
        index: usize,
    },
}

/// One decision.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inference {
    /// The network's integer output: the last int8 tensor's value, or for
    /// a network ending in a [`Layer::Head`] its int32 sum (what another
    /// implementation of the same integer kernels must reproduce).
    pub output_q: i32,
    /// The dequantised network output.
    pub y: f32,
    /// Steering action α ∈ [0, 1].
    pub alpha: f32,
    /// Handwheel angle, degrees, positive left.
    pub angle_deg: f32,
}

/// A validated policy borrowing its blob.
#[derive(Clone, Copy, Debug)]
pub struct Policy<'a, const N: usize> {
    checked: Checked<'a>,
}

/// What validation establishes, independent of the scratch capacity: the
/// decoded model and each tensor's shape and zero point. Inference runs
/// here, in code that is not generic over `N` (compiled once, with this
/// crate's optimisation settings, whichever crate instantiates `Policy`).
#[derive(Clone, Copy, Debug)]
struct Checked<'a> {
    model: Model<'a>,
    crc: u32,
    shapes: [Shape; MAX_LAYERS + 1],
    zps: [i8; MAX_LAYERS + 1],
    macs: u64,
    inv_in_scale: f32,
    /// Bytes of the largest tensor (per scratch buffer).
    needed: usize,
    out: OutputMap,
}

/// How the network's integer output becomes y, fixed by validation.
#[derive(Clone, Copy, Debug)]
enum OutputMap {
    /// y = scale·(q − zp) with the last Dense, Conv2d or Lut output's
    /// QParams (MaxPool2d and Flatten keep their input's; the input's for
    /// a network of neither).
    Dequantise(format::QParams),
    /// y = tanh(f32(q)·scale): the action head.
    Head(f32),
}

#[inline]
fn f32_at(b: &[u8], i: usize) -> f32 {
    let start = i.saturating_mul(4);
    match b.get(start..start.saturating_add(4)) {
        Some(&[a, b, c, d]) => f32::from_le_bytes([a, b, c, d]),
        _ => 0.0,
    }
}

fn check_q(q: format::QParams, index: usize) -> Result<(), BlobError> {
    check_scale(q.scale, index)
}

fn check_scale(scale: f32, index: usize) -> Result<(), BlobError> {
    if scale.is_finite() && scale > 0.0 {
        Ok(())
    } else {
        Err(BlobError::Layer { index, reason: "scale must be finite and > 0" })
    }
}

fn check_requant(index: usize, out: usize, bias: &[u8], mult: &[u8], shift: &[u8]) -> Result<(), BlobError> {
    let bad = |reason| Err(BlobError::Layer { index, reason });
    if bias.len() != out.saturating_mul(4) {
        return bad("bias length is not 4·out");
    }
    if mult.len() != out.saturating_mul(4) {
        return bad("multiplier length is not 4·out");
    }
    if shift.len() != out {
        return bad("shift length is not out");
    }
    for (m, &s) in mult.chunks_exact(4).zip(shift) {
        let m = i32::from_le_bytes([
            m.first().copied().unwrap_or(0),
            m.get(1).copied().unwrap_or(0),
            m.get(2).copied().unwrap_or(0),
            m.get(3).copied().unwrap_or(0),
        ]);
        if !quant::valid_multiplier(m, s.cast_signed()) {
            return bad("multiplier outside [2^30, 2^31) or shift outside -31..=30");
        }
    }
    Ok(())
}

/// TFLite's quantisation of one value: `v` rounded half away from zero
/// (`roundf`), plus `zp`, clamped to int8 ([`quantize_doubled`] of `2v`,
/// which is exact in f32).
#[inline(always)]
fn quantize_value(v: f32, zp: i32) -> i8 {
    quantize_doubled(v * 2.0, zp)
}

/// [`quantize_value`] of `v2 / 2`: the truncation `k` of `v2` (one
/// `VCVT`, saturating) decides the rounding, `(k + sign(k))/2` truncated
/// toward zero. `k` is clamped first (one `SSAT`) so that nothing wraps;
/// beyond ±2^15 the int8 clamp saturates anyway. NaN gives `zp`, as
/// `roundf` cast with saturation does.
#[inline(always)]
fn quantize_doubled(v2: f32, zp: i32) -> i8 {
    #[allow(clippy::cast_possible_truncation)] // the saturating float → int cast
    let k = (v2 as i32).clamp(-65_536, 65_535);
    let t = k.wrapping_add((k >> 31) | 1);
    let r = t.wrapping_add(i32::from(t < 0)) >> 1;
    i8::try_from(r.wrapping_add(zp).clamp(-128, 127)).unwrap_or(0)
}

/// Largest accumulator magnitude allowed: 2^31 / (127·255) terms keep i32 exact.
const MAX_DOT_LEN: usize = 65_000;

impl<'a> Checked<'a> {
    /// Every check of [`Policy::from_bytes`] but the scratch capacity.
    /// Inlined into the generic caller: validation runs once per boot, so it
    /// takes the optimisation settings of the image that instantiates
    /// `Policy` (the ECU image builds for size).
    #[inline(always)]
    fn from_bytes(bytes: &'a [u8]) -> Result<Self, BlobError> {
        let body_len = bytes.len().checked_sub(4).filter(|&n| n >= 8).ok_or(BlobError::TooShort(bytes.len()))?;
        let (body, trailer) = bytes.split_at_checked(body_len).ok_or(BlobError::TooShort(bytes.len()))?;
        let mut t = [0_u8; 4];
        t.copy_from_slice(trailer.get(..4).ok_or(BlobError::TooShort(bytes.len()))?);
        let stored = u32::from_le_bytes(t);
        let computed = crc32(body);
        if stored != computed {
            return Err(BlobError::Crc { stored, computed });
        }
        let (model, rest) = postcard::take_from_bytes::<Model<'a>>(body).map_err(BlobError::Decode)?;
        if !rest.is_empty() {
            return Err(BlobError::Trailing(rest.len()));
        }
        if model.magic != MAGIC {
            return Err(BlobError::Magic(model.magic));
        }
        if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&model.format_version) {
            return Err(BlobError::Version { found: model.format_version });
        }
        let a = model.action;
        if !(a.alpha_scale.is_finite() && a.alpha_offset.is_finite() && a.handwheel_range_deg.is_finite()) {
            return Err(BlobError::Action);
        }
        // Input.
        let inp = model.input;
        let [c, h, w] = inp.shape;
        let mut shape = Shape { c: usize::from(c), h: usize::from(h), w: usize::from(w) };
        if shape.is_empty() {
            return Err(BlobError::Input("shape has a zero dimension"));
        }
        if !(inp.quant.scale.is_finite() && inp.quant.scale > 0.0) {
            return Err(BlobError::Input("scale must be finite and > 0"));
        }
        for arr in [inp.norm_offset, inp.norm_scale] {
            if !(arr.is_empty() || arr.len() == shape.len().saturating_mul(4)) {
                return Err(BlobError::Input("normalisation arrays need 4 bytes per input element, or none"));
            }
            if (0..arr.len() >> 2).any(|i| !f32_at(arr, i).is_finite()) {
                return Err(BlobError::Input("normalisation values must be finite"));
            }
        }
        if inp.norm_offset.len() != inp.norm_scale.len() {
            return Err(BlobError::Input("normalisation offset and scale differ in length"));
        }
        let mut shapes = [Shape::default(); MAX_LAYERS + 1];
        let mut zps = [0_i8; MAX_LAYERS + 1];
        shapes[0] = shape;
        zps[0] = inp.quant.zero_point;
        let mut zp = inp.quant.zero_point;
        let mut needed = shape.len();
        let mut macs = 0_u64;
        let mut out = OutputMap::Dequantise(inp.quant);
        for (index, layer) in model.layers.iter().enumerate() {
            let bad = |reason| Err(BlobError::Layer { index, reason });
            match *layer {
                Layer::Dense { in_features, out_features, weights, bias, multiplier, shift, output, .. } => {
                    let (i, o) = (usize::from(in_features), usize::from(out_features));
                    if shape.h != 1 || shape.w != 1 || shape.c != i {
                        return bad("Dense input does not match the previous output (flatten first)");
                    }
                    if o == 0 || i == 0 || i > MAX_DOT_LEN {
                        return bad("Dense size out of range");
                    }
                    if weights.len() != i.saturating_mul(o) {
                        return bad("Dense weights length is not in·out");
                    }
                    check_requant(index, o, bias, multiplier, shift)?;
                    check_q(output, index)?;
                    macs = macs.saturating_add((i as u64).saturating_mul(o as u64));
                    shape = Shape { c: o, h: 1, w: 1 };
                    zp = output.zero_point;
                    out = OutputMap::Dequantise(output);
                }
                Layer::Conv2d { out_channels, kernel, weights, bias, multiplier, shift, output, .. } => {
                    let (o, k) = (usize::from(out_channels), usize::from(kernel));
                    if o == 0 || k == 0 || k > shape.h || k > shape.w {
                        return bad("Conv2d kernel larger than its input, or zero-sized");
                    }
                    let filter = k.saturating_mul(k).saturating_mul(shape.c);
                    if filter > kernels::MAX_PATCH {
                        return bad("Conv2d filter (k·k·C_in) larger than 1024");
                    }
                    if weights.len() != filter.saturating_mul(o) {
                        return bad("Conv2d weights length is not out·k·k·in");
                    }
                    check_requant(index, o, bias, multiplier, shift)?;
                    check_q(output, index)?;
                    let next = Shape {
                        c: o,
                        h: shape.h.saturating_sub(k).saturating_add(1),
                        w: shape.w.saturating_sub(k).saturating_add(1),
                    };
                    macs = macs.saturating_add((next.len() as u64).saturating_mul(filter as u64));
                    shape = next;
                    zp = output.zero_point;
                    out = OutputMap::Dequantise(output);
                }
                Layer::MaxPool2d { size } => {
                    let s = usize::from(size);
                    if s == 0 || s > shape.h || s > shape.w {
                        return bad("MaxPool2d size zero or larger than its input");
                    }
                    shape = Shape {
                        c: shape.c,
                        h: shape.h.checked_div(s).unwrap_or(0),
                        w: shape.w.checked_div(s).unwrap_or(0),
                    };
                }
                Layer::Flatten => shape = Shape { c: shape.len(), h: 1, w: 1 },
                Layer::Lut { table, output, .. } => {
                    if table.len() != 256 {
                        return bad("LUT table must have 256 entries");
                    }
                    check_q(output, index)?;
                    zp = output.zero_point;
                    out = OutputMap::Dequantise(output);
                }
                Layer::Head { weights, scale, .. } => {
                    let i = weights.len();
                    if model.format_version < 2 || index.saturating_add(1) != model.layers.len() {
                        return bad("Head must be the last layer of a version 2 blob");
                    }
                    if shape.h != 1 || shape.w != 1 || shape.c != i || i > MAX_DOT_LEN {
                        return bad("Head input does not match the previous output (flatten first)");
                    }
                    check_scale(scale, index)?;
                    macs = macs.saturating_add(i as u64);
                    shape = Shape { c: 1, h: 1, w: 1 };
                    out = OutputMap::Head(scale);
                }
            }
            needed = needed.max(shape.len());
            if let Some(s) = shapes.get_mut(index.saturating_add(1)) {
                *s = shape;
            }
            if let Some(z) = zps.get_mut(index.saturating_add(1)) {
                *z = zp;
            }
        }
        if shape.len() != 1 {
            return Err(BlobError::Output(shape.len()));
        }
        Ok(Self { model, crc: stored, shapes, zps, macs, inv_in_scale: 1.0 / inp.quant.scale, needed, out })
    }

    fn input_len(&self) -> usize {
        self.shapes[0].len()
    }

    /// [`Policy::quantize_input`].
    #[inline(never)]
    fn quantize_input(&self, input: &[f32], out: &mut [i8]) -> Result<(), InputError> {
        let n = self.input_len();
        if input.len() != n || out.len() < n {
            return Err(InputError::Length { expected: n, found: input.len() });
        }
        let inp = &self.model.input;
        let zp = i32::from(inp.quant.zero_point);
        let inv = self.inv_in_scale;
        // round(xn / scale) + zp clamped to int8.
        let q8 = |xn: f32| quantize_value(xn * inv, zp);
        if inp.norm_scale.is_empty() {
            for (i, (&x, q)) in input.iter().zip(out.iter_mut()).enumerate() {
                if !x.is_finite() {
                    return Err(InputError::NonFinite { index: i });
                }
                *q = q8(x);
            }
        } else {
            let (offs, _) = inp.norm_offset.as_chunks::<4>();
            let (scales, _) = inp.norm_scale.as_chunks::<4>();
            for (i, (((&x, q), o), s)) in input.iter().zip(out.iter_mut()).zip(offs).zip(scales).enumerate() {
                if !x.is_finite() {
                    return Err(InputError::NonFinite { index: i });
                }
                *q = q8((x - f32::from_le_bytes(*o)) * f32::from_le_bytes(*s));
            }
        }
        Ok(())
    }

    /// Runs the layers on the quantised input at the start of `a`,
    /// ping-ponging between `a` and `b` (each at least `needed` bytes).
    #[inline(never)]
    fn run(&self, a: &mut [i8], b: &mut [i8], work: &mut [u32], kernel: Kernel) -> Inference {
        let mut src_is_a = true;
        let mut head_sum = None;
        let blocked = kernel == Kernel::Dsp;
        let mut layers = self.model.layers.iter().enumerate().peekable();
        while let Some((index, layer)) = layers.next() {
            let input = self.shapes.get(index).copied().unwrap_or_default();
            let in_zp = self.zps.get(index).copied().unwrap_or(0);
            let (src, dst) = if src_is_a { (&*a, &mut *b) } else { (&*b, &mut *a) };
            let x = src.get(..input.len()).unwrap_or(&[]);
            let out_len = self.shapes.get(index.saturating_add(1)).map_or(0, Shape::len);
            // A convolution fused with the 2×2 pooling after it writes the
            // pooled tensor (the next layer's input) and skips the pooling.
            let pool_next = matches!(layers.peek(), Some((_, Layer::MaxPool2d { size: 2 })));
            if let (
                true,
                Layer::Conv2d { out_channels, kernel: k, weights, bias, multiplier, shift, output: q, relu },
            ) = (blocked && pool_next, *layer)
            {
                let rq = Requant { bias, multiplier, shift, out_zp: q.zero_point, relu };
                let geom = kernels::ConvGeom { input, out_channels: usize::from(out_channels), kernel: usize::from(k) };
                if fast::conv_pool2(x, in_zp, &geom, weights, &rq, work, dst) {
                    layers.next();
                    src_is_a = !src_is_a;
                    continue;
                }
            }
            let y = dst.get_mut(..out_len).unwrap_or(&mut []);
            match *layer {
                Layer::Dense { in_features, weights, bias, multiplier, shift, output: q, relu, .. } => {
                    let rq = Requant { bias, multiplier, shift, out_zp: q.zero_point, relu };
                    let n = usize::from(in_features);
                    if blocked {
                        fast::dense(x, in_zp, n, weights, &rq, work, y);
                    } else {
                        kernels::dense(x, in_zp, n, weights, &rq, y);
                    }
                }
                Layer::Conv2d { out_channels, kernel: k, weights, bias, multiplier, shift, output: q, relu } => {
                    let rq = Requant { bias, multiplier, shift, out_zp: q.zero_point, relu };
                    let geom =
                        kernels::ConvGeom { input, out_channels: usize::from(out_channels), kernel: usize::from(k) };
                    if blocked {
                        fast::conv2d(x, in_zp, &geom, weights, &rq, work, y);
                    } else {
                        kernels::conv2d(x, in_zp, &geom, weights, &rq, y);
                    }
                }
                Layer::MaxPool2d { size } => kernels::max_pool(x, input, usize::from(size), y),
                Layer::Flatten => {
                    // HWC order is already the flat order: copy through.
                    let n = y.len().min(x.len());
                    if let (Some(d), Some(s)) = (y.get_mut(..n), x.get(..n)) {
                        d.copy_from_slice(s);
                    }
                }
                Layer::Lut { table, .. } => kernels::lut(x, table, y),
                // The last layer (validated): its sum is the output.
                Layer::Head { weights, bias, .. } => {
                    head_sum = Some(kernels::head(x, in_zp, weights, bias));
                    break;
                }
            }
            src_is_a = !src_is_a;
        }
        let out = if src_is_a { a.first() } else { b.first() };
        self.finish(head_sum.unwrap_or_else(|| i32::from(out.copied().unwrap_or(0))))
    }

    /// The decision for the network's integer output `q` (an int8 value,
    /// or a [`Layer::Head`]'s sum): dequantised, mapped to α and the
    /// handwheel angle by the blob's action mapping. Not inlined: one copy
    /// serves every plan (flash is what the paper CNN's image lacks).
    #[inline(never)]
    fn finish(&self, q: i32) -> Inference {
        // The nearest f32 (exact for an int8 value).
        #[allow(clippy::cast_precision_loss)] // |sum| < 2^31, as specified
        let qf = q as f32;
        let y = match self.out {
            // f32(sum)·scale, then tanh, each rounded to f32.
            OutputMap::Head(scale) => kernels::tanh(qf * scale),
            OutputMap::Dequantise(oq) => oq.scale * (qf - f32::from(oq.zero_point)),
        };
        let a = self.model.action;
        let alpha = crate::units::clamp_finite(a.alpha_scale * y + a.alpha_offset, 0.0, 1.0);
        Inference { output_q: q, y, alpha, angle_deg: (0.5 - alpha) * 2.0 * a.handwheel_range_deg }
    }
}

impl<'a, const N: usize> Policy<'a, N> {
    /// Validates `bytes` and borrows it.
    ///
    /// # Errors
    /// [`BlobError`] naming the first failed check.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, BlobError> {
        let checked = Checked::from_bytes(bytes)?;
        if checked.needed > N {
            return Err(BlobError::Scratch { needed: checked.needed, capacity: N });
        }
        Ok(Self { checked })
    }

    /// The decoded model header (layers, quantisation, provenance).
    #[must_use]
    pub const fn model(&self) -> &Model<'a> {
        &self.checked.model
    }

    /// Which network.
    #[must_use]
    pub const fn kind(&self) -> ModelKind {
        self.checked.model.kind
    }

    /// Provenance.
    #[must_use]
    pub const fn provenance(&self) -> &Provenance<'a> {
        &self.checked.model.provenance
    }

    /// The blob's CRC-32 (POLICY_STATUS `WeightsCrc`).
    #[must_use]
    pub const fn blob_crc(&self) -> u32 {
        self.checked.crc
    }

    /// Number of input values.
    #[must_use]
    pub fn input_len(&self) -> usize {
        self.checked.input_len()
    }

    /// Multiply-accumulates per inference.
    #[must_use]
    pub const fn macs(&self) -> u64 {
        self.checked.macs
    }

    /// Layer `index` with its input's shape and zero point: what another
    /// library needs to run the same layer on the same integers
    /// (`ecu-bench --against cmsis-nn`). `None` past the last layer.
    #[must_use]
    pub fn layer(&self, index: usize) -> Option<(Layer<'a>, Shape, i8)> {
        let layer = *self.checked.model.layers.iter().nth(index)?;
        Some((layer, *self.checked.shapes.get(index)?, *self.checked.zps.get(index)?))
    }

    /// The decision for the network's integer output `q` (see
    /// [`Inference::output_q`]): dequantised and mapped by the blob's
    /// action mapping, as [`Policy::infer`] ends.
    #[must_use]
    pub fn decide(&self, q: i32) -> Inference {
        self.checked.finish(q)
    }

    /// Normalises and quantises an observation into `out` (length
    /// [`Policy::input_len`]), as inference does.
    ///
    /// # Errors
    /// [`InputError`].
    pub fn quantize_input(&self, input: &[f32], out: &mut [i8]) -> Result<(), InputError> {
        self.checked.quantize_input(input, out)
    }

    /// One decision for an observation.
    ///
    /// # Errors
    /// [`InputError`] for a wrong length or a non-finite value.
    pub fn infer(&self, input: &[f32], scratch: &mut Scratch<N>) -> Result<Inference, InputError> {
        self.infer_with(input, scratch, Kernel::DEFAULT)
    }

    /// [`Policy::infer`] with a chosen kernel (to compare or measure them;
    /// `Kernel::Dsp` runs the portable kernel where it is not available).
    ///
    /// # Errors
    /// [`InputError`].
    pub fn infer_with(&self, input: &[f32], scratch: &mut Scratch<N>, kernel: Kernel) -> Result<Inference, InputError> {
        let n = self.input_len();
        self.checked.quantize_input(input, scratch.a.get_mut(..n).unwrap_or(&mut []))?;
        Ok(self.run(scratch, kernel))
    }

    /// One decision for an already quantised input (length
    /// [`Policy::input_len`]; shorter inputs are zero-padded).
    pub fn infer_quantized(&self, input_q: &[i8], scratch: &mut Scratch<N>) -> Inference {
        let n = self.input_len();
        for (d, s) in scratch.a.iter_mut().take(n).zip(input_q.iter().chain(core::iter::repeat(&0))) {
            *d = *s;
        }
        self.run(scratch, Kernel::DEFAULT)
    }

    fn run(&self, scratch: &mut Scratch<N>, kernel: Kernel) -> Inference {
        let Scratch { a, b, work } = scratch;
        self.checked.run(a, b, work, kernel)
    }

    /// Lends `scratch` to this policy for good and prepares it: for a dense
    /// network whose weights fit the scratch's unused part, they are
    /// extended once into 16-bit pairs there ([`prepared`]), so that each
    /// decision costs fewer instructions. Call it at start-up: for the
    /// compact MLP it costs about 332 000 instructions on the Cortex-M4
    /// (some 50 decisions, once; `docs/benchmarks.md`).
    pub fn prepare<'s>(&self, scratch: &'s mut Scratch<N>) -> Prepared<'s, 'a, N> {
        let region = fast::words(scratch.a.get_mut(self.checked.needed..).unwrap_or(&mut []));
        let plan = prepared::prepare(&self.checked, region);
        Prepared { policy: *self, scratch, plan }
    }
}

/// A [`Policy`] with a [`Scratch`] lent to it by [`Policy::prepare`]: the
/// prepared plan where the network allows it, the blocked plan otherwise;
/// the same results as [`Policy::infer_with`] bit for bit either way.
pub struct Prepared<'s, 'a, const N: usize> {
    policy: Policy<'a, N>,
    scratch: &'s mut Scratch<N>,
    plan: Option<prepared::Plan>,
}

impl<const N: usize> core::fmt::Debug for Prepared<'_, '_, N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Prepared").field("policy", &self.policy).field("prepared", &self.plan.is_some()).finish()
    }
}

impl<'a, const N: usize> Prepared<'_, 'a, N> {
    /// Whether the prepared plan runs (a dense network that fits, see
    /// [`prepared`]); otherwise `Kernel::Dsp` runs the blocked plan.
    #[must_use]
    pub const fn is_prepared(&self) -> bool {
        self.plan.is_some()
    }

    /// The policy.
    #[must_use]
    pub const fn policy(&self) -> &Policy<'a, N> {
        &self.policy
    }

    /// One decision for an observation on the fastest plan.
    ///
    /// # Errors
    /// [`InputError`] for a wrong length or a non-finite value.
    pub fn infer(&mut self, input: &[f32]) -> Result<Inference, InputError> {
        self.infer_with(input, Kernel::DEFAULT)
    }

    /// One decision with a chosen kernel: `Kernel::Dsp` is the prepared
    /// plan where there is one, `Kernel::Portable` the TFLite reference.
    ///
    /// # Errors
    /// [`InputError`].
    pub fn infer_with(&mut self, input: &[f32], kernel: Kernel) -> Result<Inference, InputError> {
        match (&self.plan, kernel) {
            (Some(plan), Kernel::Dsp) => {
                let Scratch { a, work, .. } = &mut *self.scratch;
                let region = fast::words(a.get_mut(self.policy.checked.needed..).unwrap_or(&mut []));
                prepared::run(&self.policy.checked, plan, region, work, input)
            }
            _ => self.policy.infer_with(input, self.scratch, kernel),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests;
