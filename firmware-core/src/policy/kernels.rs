//! Portable int8 kernels (TFLite reference semantics). Slices are walked
//! with iterators, so there is no index that can fail; shapes were validated
//! when the policy was loaded.

use super::quant::multiply_by_quantized_multiplier;

/// Per-output-channel requantisation parameters of one layer.
#[derive(Clone, Copy, Debug)]
pub struct Requant<'a> {
    /// `out` int32 biases, LE.
    pub bias: &'a [u8],
    /// `out` int32 multipliers, LE.
    pub multiplier: &'a [u8],
    /// `out` int8 shifts.
    pub shift: &'a [u8],
    /// Output zero point.
    pub out_zp: i8,
    /// Fused ReLU (clamp at the output zero point).
    pub relu: bool,
}

#[inline]
fn le_i32(b: &[u8], i: usize) -> i32 {
    let start = i.saturating_mul(4);
    match b.get(start..start.saturating_add(4)) {
        Some(&[a, b, c, d]) => i32::from_le_bytes([a, b, c, d]),
        _ => 0,
    }
}

/// One output channel's requantisation parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Channel {
    /// int32 bias.
    pub bias: i32,
    /// Q31 multiplier.
    pub multiplier: i32,
    /// Power-of-two shift.
    pub shift: i8,
}

impl<'a> Requant<'a> {
    /// The channels' parameters in order (read sequentially, without an
    /// index per channel).
    pub fn channels(&self) -> impl Iterator<Item = Channel> + 'a {
        let (b, _) = self.bias.as_chunks::<4>();
        let (m, _) = self.multiplier.as_chunks::<4>();
        b.iter().zip(m).zip(self.shift).map(|((b, m), &s)| Channel {
            bias: i32::from_le_bytes(*b),
            multiplier: i32::from_le_bytes(*m),
            shift: s.cast_signed(),
        })
    }

    /// The int8 output of a channel for the accumulator (without bias),
    /// with [`super::quant::requantize`] (the blocked plan's path).
    #[must_use]
    #[inline(always)]
    pub fn apply(&self, c: Channel, acc_without_bias: i32) -> i8 {
        let acc = acc_without_bias.wrapping_add(c.bias);
        let v = super::quant::requantize(acc, c.multiplier, c.shift).saturating_add(i32::from(self.out_zp));
        let lo = if self.relu { i32::from(self.out_zp) } else { -128 };
        // In −128..=127 after the clamp.
        i8::try_from(v.clamp(lo, 127)).unwrap_or(0)
    }
}

impl Requant<'_> {
    /// bias of channel `o`.
    #[must_use]
    pub fn bias(&self, o: usize) -> i32 {
        le_i32(self.bias, o)
    }

    /// The int8 output of channel `o` for the accumulator (without bias).
    #[must_use]
    #[inline]
    pub fn output(&self, o: usize, acc_without_bias: i32) -> i8 {
        let acc = acc_without_bias.wrapping_add(self.bias(o));
        let m = le_i32(self.multiplier, o);
        let s = self.shift.get(o).map_or(0, |&b| b.cast_signed());
        let v = multiply_by_quantized_multiplier(acc, m, s).saturating_add(i32::from(self.out_zp));
        let lo = if self.relu { i32::from(self.out_zp) } else { -128 };
        // In −128..=127 after the clamp.
        i8::try_from(v.clamp(lo, 127)).unwrap_or(0)
    }
}

/// Which plan inference runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// The layer-by-layer TFLite reference kernels in plain Rust.
    Portable,
    /// The blocked plan ([`super::fast`]): dual 16-bit SMLAD micro-kernels,
    /// convolution fused with the 2×2 pooling after it. On ARMv7E-M the
    /// micro-kernels are DSP instructions; on other targets exact Rust
    /// emulations of them (so the host can check the plan, slowly).
    Dsp,
}

impl Kernel {
    /// The fastest kernel this build has.
    pub const DEFAULT: Self = if cfg!(hugdrl_dsp) { Self::Dsp } else { Self::Portable };

    /// Whether this build runs the kernel natively (the DSP one only on
    /// ARMv7E-M; elsewhere it is emulated).
    #[must_use]
    pub const fn available(self) -> bool {
        match self {
            Self::Portable => true,
            Self::Dsp => cfg!(hugdrl_dsp),
        }
    }
}

/// Σ w·(x − zp) over two equal-length int8 vectors, computed as
/// Σ w·x − zp·Σ w (exact in i32 for the sizes a policy validates).
#[must_use]
pub fn dot(w: &[u8], x: &[i8], in_zp: i8) -> i32 {
    let mut acc = 0_i32;
    let mut sum_w = 0_i32;
    for (&wb, &xv) in w.iter().zip(x) {
        let wv = i32::from(wb.cast_signed());
        acc = acc.wrapping_add(wv.wrapping_mul(i32::from(xv)));
        sum_w = sum_w.wrapping_add(wv);
    }
    acc.wrapping_sub(i32::from(in_zp).wrapping_mul(sum_w))
}

/// The action head's sum `bias + Σ w·(x − zp)` ([`super::format::Layer::Head`]).
#[must_use]
pub fn head(x: &[i8], in_zp: i8, weights: &[u8], bias: i32) -> i32 {
    bias.wrapping_add(dot(weights, x, in_zp))
}

/// |z| is clamped here: tanh(9) = 1 − 3.0e-8, within 6e-8 of tanh beyond.
const TANH_SATURATE: f32 = 9.0;

/// The action head's tanh in f32, within 1.5e-7 of tanh (1.2e-7 at worst
/// on a 2⁻¹³ grid over ±10; α itself is an f32 near 0.5, ulp 6e-8):
/// tanh|z| = 1 − 2/(e^(2|z|) + 1), with e^x = 2^n·e^r, n = round(x·log₂e),
/// r = x − n·ln 2 in two parts (Cody and Waite), |r| ≤ 0.35, and e^r its
/// degree-7 Taylor polynomial (error < 5e-9). Cheaper in instructions and
/// flash on the ECU than libm's `tanhf`, whose `expm1f` is exact to the
/// ulp, which the action does not need (`docs/benchmarks.md`);
/// `docs/weights.md` specifies it step by step.
#[must_use]
pub fn tanh(z: f32) -> f32 {
    const LOG2_E: f32 = core::f32::consts::LOG2_E;
    // ln 2 = LN2_HI + LN2_LO, LN2_HI with 8 trailing zero bits, so n·LN2_HI is exact.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // The head's z is always finite; no branch for NaN or the tails.
    let x = 2.0 * libm::fabsf(z).min(TANH_SATURATE);
    #[allow(clippy::cast_possible_truncation)] // 0 ≤ x·log₂e + 0.5 < 27 (NaN: 0)
    let n = (x * LOG2_E + 0.5) as i32;
    #[allow(clippy::cast_precision_loss)] // n < 27
    let nf = n as f32;
    let r = (x - nf * LN2_HI) - nf * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (1.0 / 2.0
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    let two_n = f32::from_bits(u32::try_from(n.wrapping_add(127)).unwrap_or(127).wrapping_shl(23));
    let t = 1.0 - 2.0 / (p * two_n + 1.0);
    libm::copysignf(t, z)
}

/// Fully connected layer (TFLite `FullyConnected` reference).
pub fn dense(x: &[i8], in_zp: i8, in_features: usize, weights: &[u8], rq: &Requant<'_>, out: &mut [i8]) {
    for (o, (row, y)) in weights.chunks_exact(in_features.max(1)).zip(out.iter_mut()).enumerate() {
        *y = rq.output(o, dot(row, x, in_zp));
    }
}

/// Shape of an HWC tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Shape {
    /// Channels.
    pub c: usize,
    /// Height.
    pub h: usize,
    /// Width.
    pub w: usize,
}

impl Shape {
    /// Number of elements.
    #[must_use]
    pub const fn len(&self) -> usize {
        self.c.saturating_mul(self.h).saturating_mul(self.w)
    }

    /// Whether it has no elements.
    #[must_use]
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Geometry of a convolution.
#[derive(Clone, Copy, Debug)]
pub struct ConvGeom {
    /// Input shape.
    pub input: Shape,
    /// Output channels.
    pub out_channels: usize,
    /// Square kernel size.
    pub kernel: usize,
}

/// Largest filter (k·k·C_in) a convolution may have: its input patch is
/// gathered into a stack buffer of this size.
pub const MAX_PATCH: usize = 1024;

/// Valid-padding, stride-1 convolution, OHWI weights, HWC activations.
///
/// Each output pixel's input patch (k rows of k·C_in contiguous HWC values)
/// is gathered into a contiguous buffer in the weights' OHWI order; the
/// pixel's channels are then one fully connected layer over the patch
/// (TFLite `ConvPerChannel` computes the same sums).
pub fn conv2d(x: &[i8], in_zp: i8, g: &ConvGeom, weights: &[u8], rq: &Requant<'_>, out: &mut [i8]) {
    let (input, out_channels, k) = (g.input, g.out_channels, g.kernel);
    let oh = input.h.saturating_sub(k).saturating_add(1);
    let ow = input.w.saturating_sub(k).saturating_add(1);
    let row_len = k.saturating_mul(input.c);
    let filter_len = row_len.saturating_mul(k);
    let mut patch = [0_i8; MAX_PATCH];
    let Some(patch) = patch.get_mut(..filter_len) else { return };
    let mut pixels = out.chunks_exact_mut(out_channels.max(1));
    for oy in 0..oh {
        for ox in 0..ow {
            for (ky, dst) in patch.chunks_exact_mut(row_len.max(1)).enumerate() {
                let start = (oy.saturating_add(ky).saturating_mul(input.w).saturating_add(ox)).saturating_mul(input.c);
                // (Element-wise: `copy_from_slice` would keep a length-mismatch panic.)
                for (d, s) in dst.iter_mut().zip(x.get(start..).unwrap_or(&[])) {
                    *d = *s;
                }
            }
            if let Some(px) = pixels.next() {
                dense(patch, in_zp, filter_len, weights, rq, px);
            }
        }
    }
}

/// Max pooling with window = stride = `size`, floor output size.
pub fn max_pool(x: &[i8], input: Shape, size: usize, out: &mut [i8]) {
    let size = size.max(1);
    let (oh, ow) = (input.h.checked_div(size).unwrap_or(0), input.w.checked_div(size).unwrap_or(0));
    let mut dst = out.iter_mut();
    for oy in 0..oh {
        for ox in 0..ow {
            for c in 0..input.c {
                let mut m = i8::MIN;
                for dy in 0..size {
                    let y = oy.saturating_mul(size).saturating_add(dy);
                    for dx in 0..size {
                        let xx = ox.saturating_mul(size).saturating_add(dx);
                        let i =
                            (y.saturating_mul(input.w).saturating_add(xx)).saturating_mul(input.c).saturating_add(c);
                        m = m.max(x.get(i).copied().unwrap_or(i8::MIN));
                    }
                }
                if let Some(d) = dst.next() {
                    *d = m;
                }
            }
        }
    }
}

/// Elementwise table lookup.
pub fn lut(x: &[i8], table: &[u8], out: &mut [i8]) {
    for (y, &v) in out.iter_mut().zip(x) {
        let idx = usize::from(v.cast_unsigned() ^ 0x80); // q + 128
        *y = table.get(idx).copied().unwrap_or(0).cast_signed();
    }
}
