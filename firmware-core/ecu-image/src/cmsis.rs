//! ARM's CMSIS-NN kernels on the blob's own integers (the `cmsis-nn`
//! feature): the peer `ecu-bench --against cmsis-nn` measures firmware-core
//! against, in the same image, on the same inputs. A dense layer goes
//! through `arm_fully_connected_per_channel_s8` with the blob's weights,
//! biases and per-channel multipliers and shifts; a LUT through
//! firmware-core's own kernel (CMSIS-NN has no int8 table lookup, so both
//! sides pay the same for it), as do the input's quantisation and the
//! action mapping. Networks with other layers (the CNN) are not planned.

use crate::run::Io;
use core::ffi::c_void;
use firmware_core::policy::fast::{self, WORK_WORDS};
use firmware_core::policy::format::Layer;
use firmware_core::policy::{kernels, Policy};

/// i32 words for all layers' biases, multipliers and shifts.
pub const PARAM_WORDS: usize = 1024;
/// Largest tensor, bytes.
pub const TENSOR: usize = 256;
/// Layers of a planned network.
pub const MAX_LAYERS: usize = 12;

// CMSIS-NN's types (Include/arm_nn_types.h).
#[repr(C)]
struct Context {
    buf: *mut c_void,
    size: i32,
}
#[repr(C)]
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
}

/// One planned layer.
#[derive(Clone, Copy)]
enum Step<'a> {
    /// A dense layer: its weights, where its bias, multipliers and shifts
    /// start in the words (each `outs` long, in that order), the offsets
    /// and the clamp.
    Dense { weights: &'a [u8], ins: usize, outs: usize, words: usize, fc: (i32, i32, i32, i32) },
    /// A table lookup of `len` values.
    Lut { table: &'a [u8], len: usize },
}

/// A policy laid out for CMSIS-NN. The constructor checks every length the
/// calls rely on: a dense layer's weights are `outs × ins` bytes, its
/// bias, multipliers and shifts `outs` words each inside `words`, and
/// every tensor at most [`TENSOR`] bytes, the buffers [`Plan::run`] uses.
pub struct Plan<'a, 'w, const N: usize> {
    policy: Policy<'a, N>,
    words: &'w [i32],
    steps: [Option<Step<'a>>; MAX_LAYERS],
}

impl<'a, 'w, const N: usize> Plan<'a, 'w, N> {
    /// The plan of `policy`, its parameters copied into `words`; `None`
    /// for a network it does not cover.
    pub fn new(policy: Policy<'a, N>, words: &'w mut [i32; PARAM_WORDS]) -> Option<Self> {
        let mut steps = [None; MAX_LAYERS];
        let mut used = 0_usize;
        if policy.input_len() > TENSOR {
            return None;
        }
        for (k, step) in steps.iter_mut().enumerate() {
            let Some((layer, shape, in_zp)) = policy.layer(k) else { break };
            *step = Some(match layer {
                Layer::Dense { in_features, out_features, weights, bias, multiplier, shift, output, relu } => {
                    let (ins, outs) = (usize::from(in_features), usize::from(out_features));
                    if shape.len() != ins || outs > TENSOR || weights.len() != outs.checked_mul(ins)? {
                        return None;
                    }
                    let span = words.get_mut(used..used.checked_add(outs.checked_mul(3)?)?)?;
                    let (b, rest) = span.split_at_mut(outs);
                    let (m, s) = rest.split_at_mut(outs);
                    b.iter_mut().zip(bias.as_chunks::<4>().0).for_each(|(d, c)| *d = i32::from_le_bytes(*c));
                    m.iter_mut().zip(multiplier.as_chunks::<4>().0).for_each(|(d, c)| *d = i32::from_le_bytes(*c));
                    s.iter_mut().zip(shift).for_each(|(d, &c)| *d = i32::from(c.cast_signed()));
                    let zp = i32::from(output.zero_point);
                    let lo = if relu { zp } else { -128 };
                    let step = Step::Dense { weights, ins, outs, words: used, fc: (-i32::from(in_zp), zp, lo, 127) };
                    used += outs * 3;
                    step
                }
                Layer::Lut { table, .. } if shape.len() <= TENSOR => Step::Lut { table, len: shape.len() },
                _ => return None,
            });
        }
        Some(Self { policy, words, steps })
    }

    /// One decision for `input`, as `Policy::infer` makes it, each layer
    /// timed into `ticks`; the network's int8 output and its decision.
    pub fn run(&self, io: &mut impl Io, input: &[f32], ticks: &mut [u32; MAX_LAYERS]) -> Option<(i8, u32)> {
        let mut a = [0_i8; TENSOR];
        let mut b = [0_i8; TENSOR];
        let n = self.policy.input_len();
        io.start_ticks();
        self.policy.quantize_input(input, a.get_mut(..n)?).ok()?;
        let mut total = io.ticks();
        let mut len = n;
        for (step, t) in self.steps.iter().zip(ticks.iter_mut()) {
            let Some(step) = step else { break };
            io.start_ticks();
            match *step {
                Step::Dense { weights, ins, outs, words, fc: (input_offset, output_offset, min, max) } => {
                    let w = self.words.get(words..words + 3 * outs)?;
                    let (bias, rest) = w.split_at(outs);
                    let (mult, shift) = rest.split_at(outs);
                    let (x, y) = (a.get(..ins)?, b.get_mut(..outs)?);
                    let fc =
                        FcParams { input_offset, filter_offset: 0, output_offset, activation: Activation { min, max } };
                    let q = PerChannelQuant { multiplier: mult.as_ptr(), shift: shift.as_ptr() };
                    let d = |n, c| Dims { n, h: 1, w: 1, c };
                    let (ins32, outs32) = (i32::try_from(ins).ok()?, i32::try_from(outs).ok()?);
                    let ctx = Context { buf: core::ptr::null_mut(), size: 0 };
                    // SAFETY: CMSIS-NN reads `ins` bytes of `x`, `outs × ins`
                    // of `weights` and `outs` words of `bias`, `mult` and
                    // `shift`, and writes `outs` bytes of `y`: the slices
                    // have those lengths (`new` checked the weights, the
                    // words and TENSOR); on the Cortex-M4 (DSP, no MVE) it
                    // uses no context buffer.
                    let status = unsafe {
                        arm_fully_connected_per_channel_s8(
                            &ctx,
                            &fc,
                            &q,
                            &d(1, ins32),
                            x.as_ptr(),
                            &d(ins32, outs32),
                            weights.as_ptr().cast(),
                            &d(1, outs32),
                            bias.as_ptr(),
                            &d(1, outs32),
                            y.as_mut_ptr(),
                        )
                    };
                    if status != 0 {
                        return None;
                    }
                    len = outs;
                }
                Step::Lut { table, len: l } => {
                    kernels::lut(a.get(..l)?, table, b.get_mut(..l)?);
                    len = l;
                }
            }
            *t = io.ticks();
            total = total.saturating_add(*t);
            core::mem::swap(&mut a, &mut b);
        }
        io.start_ticks();
        let q = *a.get(..len)?.first()?;
        let _ = self.policy.decide(q);
        total = total.saturating_add(io.ticks());
        Some((q, total))
    }

    /// The same decision through firmware-core's blocked-plan kernels
    /// layer by layer (`fast::dense`, `kernels::lut`), each layer timed into
    /// `ticks`: where the blocked plan spends its instructions, beside
    /// CMSIS-NN's per layer.
    pub fn run_ours(&self, io: &mut impl Io, input: &[f32], ticks: &mut [u32; MAX_LAYERS]) -> Option<i8> {
        let mut a = [0_i8; TENSOR];
        let mut b = [0_i8; TENSOR];
        let mut work = [0_u32; WORK_WORDS];
        let n = self.policy.input_len();
        self.policy.quantize_input(input, a.get_mut(..n)?).ok()?;
        let mut len = n;
        for (k, t) in ticks.iter_mut().enumerate().take(self.layers()) {
            let (layer, _, in_zp) = self.policy.layer(k)?;
            io.start_ticks();
            match layer {
                Layer::Dense { in_features, out_features, weights, bias, multiplier, shift, output, relu } => {
                    let rq = kernels::Requant { bias, multiplier, shift, out_zp: output.zero_point, relu };
                    let (ins, outs) = (usize::from(in_features), usize::from(out_features));
                    fast::dense(a.get(..ins)?, in_zp, ins, weights, &rq, &mut work, b.get_mut(..outs)?);
                    len = outs;
                }
                Layer::Lut { table, .. } => kernels::lut(a.get(..len)?, table, b.get_mut(..len)?),
                _ => return None,
            }
            *t = io.ticks();
            core::mem::swap(&mut a, &mut b);
        }
        a.first().copied()
    }

    /// Planned layers.
    pub fn layers(&self) -> usize {
        self.steps.iter().take_while(|s| s.is_some()).count()
    }
}
