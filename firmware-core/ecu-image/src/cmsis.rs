//! ARM's CMSIS-NN kernels on the blob's own integers (the `cmsis-nn`
//! feature): the peer `ecu-bench --against cmsis-nn` measures firmware-core
//! against, in the same image, on the same inputs. Dense layers go through
//! `arm_fully_connected_per_channel_s8`, convolutions through
//! `arm_convolve_wrapper_s8` (the kernel CMSIS-NN chooses for the shape),
//! max pooling through `arm_max_pool_s8`, all with the blob's weights,
//! biases and per-channel multipliers and shifts, and the action head's sum
//! through `arm_nn_mat_mult_nt_t_s8_s32` (int8 operands, an int32 result).
//! A LUT runs firmware-core's kernel (CMSIS-NN has no int8 table lookup) and
//! Flatten is a copy, on both sides, as are the input's quantisation and the
//! action mapping (the head's f32 tanh).

use crate::run::Io;
use core::ffi::c_void;
use firmware_core::policy::fast::{self, WORK_WORDS};
use firmware_core::policy::format::Layer;
use firmware_core::policy::kernels::{self, ConvGeom, Requant, Shape};
use firmware_core::policy::{Policy, Scratch};

/// i32 words for all layers' biases, multipliers and shifts (the paper
/// CNN's 471 channels take 1 413).
pub const PARAM_WORDS: usize = 2048;
/// Layers of a planned network.
pub const MAX_LAYERS: usize = 12;

// CMSIS-NN's types (Include/arm_nn_types.h).
#[repr(C)]
struct Context {
    buf: *mut c_void,
    size: i32,
}
#[repr(C)]
#[derive(Clone, Copy)]
struct Tile {
    w: i32,
    h: i32,
}
#[repr(C)]
#[derive(Clone, Copy)]
struct Activation {
    min: i32,
    max: i32,
}
#[repr(C)]
struct FcParams {
    input_offset: i32,
    filter_offset: i32,
    output_offset: i32,
    activation: Activation,
}
#[repr(C)]
struct ConvParams {
    input_offset: i32,
    output_offset: i32,
    stride: Tile,
    padding: Tile,
    dilation: Tile,
    activation: Activation,
}
#[repr(C)]
struct PoolParams {
    stride: Tile,
    padding: Tile,
    activation: Activation,
}
#[repr(C)]
struct PerChannelQuant {
    multiplier: *const i32,
    shift: *const i32,
}
#[repr(C)]
struct Dims {
    n: i32,
    h: i32,
    w: i32,
    c: i32,
}

unsafe extern "C" {
    fn arm_fully_connected_per_channel_s8(
        ctx: *const Context,
        fc_params: *const FcParams,
        quant_params: *const PerChannelQuant,
        input_dims: *const Dims,
        input: *const i8,
        filter_dims: *const Dims,
        kernel: *const i8,
        bias_dims: *const Dims,
        bias: *const i32,
        output_dims: *const Dims,
        output: *mut i8,
    ) -> i32;
    fn arm_convolve_wrapper_s8(
        ctx: *const Context,
        conv_params: *const ConvParams,
        quant_params: *const PerChannelQuant,
        input_dims: *const Dims,
        input: *const i8,
        filter_dims: *const Dims,
        filter: *const i8,
        bias_dims: *const Dims,
        bias: *const i32,
        output_dims: *const Dims,
        output: *mut i8,
    ) -> i32;
    fn arm_convolve_wrapper_s8_get_buffer_size(
        conv_params: *const ConvParams,
        input_dims: *const Dims,
        filter_dims: *const Dims,
        output_dims: *const Dims,
    ) -> i32;
    fn arm_nn_mat_mult_nt_t_s8_s32(
        lhs: *const i8,
        rhs: *const i8,
        dst: *mut i32,
        lhs_rows: i32,
        rhs_rows: i32,
        rhs_cols: i32,
        lhs_offset: i32,
        dst_idx_offset: i32,
    ) -> i32;
    fn arm_max_pool_s8(
        ctx: *const Context,
        pool_params: *const PoolParams,
        input_dims: *const Dims,
        input: *const i8,
        filter_dims: *const Dims,
        output_dims: *const Dims,
        output: *mut i8,
    ) -> i32;
}

fn dims(n: usize, h: usize, w: usize, c: usize) -> Option<Dims> {
    let i = |v: usize| i32::try_from(v).ok();
    Some(Dims { n: i(n)?, h: i(h)?, w: i(w)?, c: i(c)? })
}

/// One planned layer: its input and output shapes, and for a dense or
/// convolution layer where its bias, multipliers and shifts start in the
/// words (each `outs` long, in that order), its offsets and clamp.
#[derive(Clone, Copy)]
struct Step<'a> {
    layer: Layer<'a>,
    input: Shape,
    output: Shape,
    in_zp: i8,
    words: usize,
}

/// A policy laid out for CMSIS-NN. The constructor checks every length the
/// calls rely on: each layer's weights are its shapes' product, its bias,
/// multipliers and shifts `outs` words each inside `words`, every tensor
/// fits the scratch's buffers and a convolution's CMSIS-NN buffer its work
/// space.
pub struct Plan<'a, 'w, const N: usize> {
    policy: Policy<'a, N>,
    words: &'w [i32],
    steps: [Option<Step<'a>>; MAX_LAYERS],
    /// The largest buffer a convolution asks CMSIS-NN for, bytes.
    pub buffer_bytes: usize,
}

impl<'a, 'w, const N: usize> Plan<'a, 'w, N> {
    /// The plan of `policy`, its parameters copied into `words`; `None`
    /// for a network it cannot lay out.
    pub fn new(policy: Policy<'a, N>, words: &'w mut [i32; PARAM_WORDS]) -> Option<Self> {
        let mut steps = [None; MAX_LAYERS];
        let mut used = 0_usize;
        let mut buffer_bytes = 0_usize;
        for (k, step) in steps.iter_mut().enumerate() {
            let Some((layer, input, in_zp)) = policy.layer(k) else { break };
            let output = match policy.layer(k + 1) {
                Some((_, next_input, _)) => next_input,
                None => output_of(&layer, input)?,
            };
            if input.len() > N || output.len() > N {
                return None;
            }
            let at = used;
            if let Layer::Dense { bias, multiplier, shift, weights, .. }
            | Layer::Conv2d { bias, multiplier, shift, weights, .. } = layer
            {
                let outs = output.c;
                let filter = match layer {
                    Layer::Dense { in_features, .. } => usize::from(in_features),
                    Layer::Conv2d { kernel, .. } => usize::from(kernel).pow(2).checked_mul(input.c)?,
                    _ => 0,
                };
                if weights.len() != outs.checked_mul(filter)? || bias.len() != 4 * outs || shift.len() != outs {
                    return None;
                }
                let span = words.get_mut(used..used.checked_add(outs.checked_mul(3)?)?)?;
                let (b, rest) = span.split_at_mut(outs);
                let (m, s) = rest.split_at_mut(outs);
                b.iter_mut().zip(bias.as_chunks::<4>().0).for_each(|(d, c)| *d = i32::from_le_bytes(*c));
                m.iter_mut().zip(multiplier.as_chunks::<4>().0).for_each(|(d, c)| *d = i32::from_le_bytes(*c));
                s.iter_mut().zip(shift).for_each(|(d, &c)| *d = i32::from(c.cast_signed()));
                used += 3 * outs;
            }
            if let Layer::Head { weights, .. } = layer {
                if weights.len() != input.len() {
                    return None;
                }
            }
            if let Layer::Conv2d { kernel, .. } = layer {
                let k = usize::from(kernel);
                let p = conv_params(in_zp, 0, false);
                let (i, f, o) = (
                    dims(1, input.h, input.w, input.c)?,
                    dims(output.c, k, k, input.c)?,
                    dims(1, output.h, output.w, output.c)?,
                );
                // SAFETY: a size query on four structs.
                let need = unsafe { arm_convolve_wrapper_s8_get_buffer_size(&p, &i, &f, &o) };
                let need = usize::try_from(need).ok()?;
                if need > 4 * WORK_WORDS {
                    return None;
                }
                buffer_bytes = buffer_bytes.max(need);
            }
            *step = Some(Step { layer, input, output, in_zp, words: at });
        }
        Some(Self { policy, words, steps, buffer_bytes })
    }

    /// Planned layers.
    pub fn layers(&self) -> usize {
        self.steps.iter().take_while(|s| s.is_some()).count()
    }

    /// One decision for `input` with CMSIS-NN's kernels in `scratch`, as
    /// `Policy::infer` makes it, each layer timed into `ticks`; the
    /// network's integer output (`Inference::output_q`) and the whole
    /// decision's ticks.
    pub fn run(
        &self,
        io: &mut impl Io,
        input: &[f32],
        scratch: &mut Scratch<N>,
        ticks: &mut [u32; MAX_LAYERS],
    ) -> Option<(i32, u32)> {
        let (mut a, mut b, work) = scratch.parts();
        let n = self.policy.input_len();
        io.start_ticks();
        self.policy.quantize_input(input, a.get_mut(..n)?).ok()?;
        let mut total = io.ticks();
        for (step, t) in self.steps.iter().zip(ticks.iter_mut()) {
            let Some(s) = step else { break };
            io.start_ticks();
            if let Layer::Head { weights, bias, .. } = s.layer {
                // The last layer (validated): its sum is the output.
                let sum = head_sum(s, &a[..], weights, bias)?;
                *t = io.ticks();
                io.start_ticks();
                let _ = self.policy.decide(sum);
                return Some((sum, total.saturating_add(*t).saturating_add(io.ticks())));
            }
            self.cmsis_layer(s, &a[..], &mut b[..], work)?;
            *t = io.ticks();
            total = total.saturating_add(*t);
            core::mem::swap(&mut a, &mut b);
        }
        io.start_ticks();
        let q = i32::from(*a.first()?);
        let _ = self.policy.decide(q);
        Some((q, total.saturating_add(io.ticks())))
    }

    fn params(&self, s: &Step<'_>) -> Option<(&[i32], &[i32], &[i32])> {
        let outs = s.output.c;
        let w = self.words.get(s.words..s.words.checked_add(3 * outs)?)?;
        let (bias, rest) = w.split_at(outs);
        let (mult, shift) = rest.split_at(outs);
        Some((bias, mult, shift))
    }

    fn cmsis_layer(&self, s: &Step<'_>, x: &[i8], y: &mut [i8], work: &mut [u32; WORK_WORDS]) -> Option<()> {
        let (i, o) = (s.input, s.output);
        let x = x.get(..i.len())?;
        let y = y.get_mut(..o.len())?;
        let status = match s.layer {
            Layer::Dense { in_features, weights, output, relu, .. } => {
                let (bias, mult, shift) = self.params(s)?;
                let (lo, hi) = clamp(output.zero_point, relu);
                let fc = FcParams {
                    input_offset: -i32::from(s.in_zp),
                    filter_offset: 0,
                    output_offset: i32::from(output.zero_point),
                    activation: Activation { min: lo, max: hi },
                };
                let q = PerChannelQuant { multiplier: mult.as_ptr(), shift: shift.as_ptr() };
                let ins = usize::from(in_features);
                let ctx = Context { buf: core::ptr::null_mut(), size: 0 };
                // SAFETY: CMSIS-NN reads `ins` bytes of `x`, `outs × ins`
                // of `weights` and `outs` words of `bias`, `mult` and
                // `shift`, and writes `outs` bytes of `y`: `new` checked
                // each length; on the Cortex-M4 (DSP, no MVE) the call uses
                // no context buffer.
                unsafe {
                    arm_fully_connected_per_channel_s8(
                        &ctx,
                        &fc,
                        &q,
                        &dims(1, 1, 1, ins)?,
                        x.as_ptr(),
                        &dims(ins, 1, 1, o.c)?,
                        weights.as_ptr().cast(),
                        &dims(1, 1, 1, o.c)?,
                        bias.as_ptr(),
                        &dims(1, 1, 1, o.c)?,
                        y.as_mut_ptr(),
                    )
                }
            }
            Layer::Conv2d { kernel, weights, output, relu, .. } => {
                let (bias, mult, shift) = self.params(s)?;
                let k = usize::from(kernel);
                let p = conv_params(s.in_zp, output.zero_point, relu);
                let q = PerChannelQuant { multiplier: mult.as_ptr(), shift: shift.as_ptr() };
                let ctx = Context { buf: work.as_mut_ptr().cast(), size: i32::try_from(4 * WORK_WORDS).ok()? };
                // SAFETY: as for the dense layer, with the filter `outs × k
                // × k × C_in` bytes and `y` the output shape's length
                // (`new`); the buffer CMSIS-NN asked for fits `work`
                // (`new` compared its size).
                unsafe {
                    arm_convolve_wrapper_s8(
                        &ctx,
                        &p,
                        &q,
                        &dims(1, i.h, i.w, i.c)?,
                        x.as_ptr(),
                        &dims(o.c, k, k, i.c)?,
                        weights.as_ptr().cast(),
                        &dims(1, 1, 1, o.c)?,
                        bias.as_ptr(),
                        &dims(1, o.h, o.w, o.c)?,
                        y.as_mut_ptr(),
                    )
                }
            }
            Layer::MaxPool2d { size } => {
                let z = i32::from(size);
                let p = PoolParams {
                    stride: Tile { w: z, h: z },
                    padding: Tile { w: 0, h: 0 },
                    activation: Activation { min: -128, max: 127 },
                };
                let ctx = Context { buf: core::ptr::null_mut(), size: 0 };
                let sz = usize::from(size);
                // SAFETY: reads the input shape's bytes of `x`, writes the
                // output shape's of `y` (both sliced to those lengths).
                unsafe {
                    arm_max_pool_s8(
                        &ctx,
                        &p,
                        &dims(1, i.h, i.w, i.c)?,
                        x.as_ptr(),
                        &dims(1, sz, sz, 1)?,
                        &dims(1, o.h, o.w, o.c)?,
                        y.as_mut_ptr(),
                    )
                }
            }
            Layer::Flatten => {
                y.copy_from_slice(x.get(..y.len())?);
                0
            }
            Layer::Lut { table, .. } => {
                kernels::lut(x, table, y);
                0
            }
            // `run` takes the head's sum itself.
            Layer::Head { .. } => return None,
        };
        (status == 0).then_some(())
    }

    /// The same decision through firmware-core's blocked-plan kernels layer
    /// by layer (a convolution with the 2×2 pooling after it fused, as the
    /// plan runs them; the pooling's row then counts nothing), each timed
    /// into `ticks`.
    pub fn run_ours(
        &self,
        io: &mut impl Io,
        input: &[f32],
        scratch: &mut Scratch<N>,
        ticks: &mut [u32; MAX_LAYERS],
    ) -> Option<i32> {
        let (mut a, mut b, work) = scratch.parts();
        let n = self.policy.input_len();
        self.policy.quantize_input(input, a.get_mut(..n)?).ok()?;
        let mut fused = false;
        for (k, t) in ticks.iter_mut().enumerate().take(self.layers()) {
            let s = self.steps.get(k).copied().flatten()?;
            if fused {
                fused = false;
                *t = 0;
                continue;
            }
            let pool_next =
                matches!(self.steps.get(k + 1), Some(Some(Step { layer: Layer::MaxPool2d { size: 2 }, .. })));
            let x = a.get(..s.input.len())?;
            io.start_ticks();
            match s.layer {
                Layer::Dense { in_features, weights, bias, multiplier, shift, output, relu, .. } => {
                    let rq = Requant { bias, multiplier, shift, out_zp: output.zero_point, relu };
                    let ins = usize::from(in_features);
                    fast::dense(x, s.in_zp, ins, weights, &rq, work, b.get_mut(..s.output.c)?);
                }
                Layer::Conv2d { out_channels, kernel, weights, bias, multiplier, shift, output, relu } => {
                    let rq = Requant { bias, multiplier, shift, out_zp: output.zero_point, relu };
                    let g = ConvGeom {
                        input: s.input,
                        out_channels: usize::from(out_channels),
                        kernel: usize::from(kernel),
                    };
                    fused = pool_next && fast::conv_pool2(x, s.in_zp, &g, weights, &rq, work, &mut b[..]);
                    if !fused {
                        fast::conv2d(x, s.in_zp, &g, weights, &rq, work, b.get_mut(..s.output.len())?);
                    }
                }
                Layer::MaxPool2d { size } => kernels::max_pool(x, s.input, usize::from(size), &mut b[..]),
                Layer::Flatten => b.get_mut(..x.len())?.copy_from_slice(x),
                Layer::Lut { table, .. } => kernels::lut(x, table, b.get_mut(..x.len())?),
                Layer::Head { weights, bias, .. } => {
                    let sum = kernels::head(x, s.in_zp, weights, bias);
                    *t = io.ticks();
                    return Some(sum);
                }
            }
            *t = io.ticks();
            core::mem::swap(&mut a, &mut b);
        }
        a.first().copied().map(i32::from)
    }
}

fn clamp(zp: i8, relu: bool) -> (i32, i32) {
    (if relu { i32::from(zp) } else { -128 }, 127)
}

fn conv_params(in_zp: i8, out_zp: i8, relu: bool) -> ConvParams {
    let (min, max) = clamp(out_zp, relu);
    ConvParams {
        input_offset: -i32::from(in_zp),
        output_offset: i32::from(out_zp),
        stride: Tile { w: 1, h: 1 },
        padding: Tile { w: 0, h: 0 },
        dilation: Tile { w: 1, h: 1 },
        activation: Activation { min, max },
    }
}

/// The head's sum `bias + Σ w·(x − zp)` by CMSIS-NN's int8 × int8 → int32
/// matrix product (one row of `x`, one column of weights).
fn head_sum(s: &Step<'_>, x: &[i8], weights: &[u8], bias: i32) -> Option<i32> {
    let n = s.input.len();
    let x = x.get(..n)?;
    if weights.len() != n {
        return None;
    }
    let mut acc = 0_i32;
    let rows = i32::try_from(n).ok()?;
    // SAFETY: with one row of `x` and one column, the kernel reads `n`
    // bytes of `x` and of `weights` (both checked above) and adds into the
    // one word `acc`, zeroed as it requires.
    let status = unsafe {
        arm_nn_mat_mult_nt_t_s8_s32(x.as_ptr(), weights.as_ptr().cast(), &mut acc, 1, rows, 1, -i32::from(s.in_zp), 1)
    };
    (status == 0).then_some(bias.wrapping_add(acc))
}

/// The last layer's output shape.
fn output_of(layer: &Layer<'_>, input: Shape) -> Option<Shape> {
    Some(match *layer {
        Layer::Dense { out_features, .. } => Shape { c: usize::from(out_features), h: 1, w: 1 },
        Layer::Head { .. } => Shape { c: 1, h: 1, w: 1 },
        Layer::Lut { .. } => input,
        _ => return None,
    })
}
