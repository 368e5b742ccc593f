//! A network's forward and backward pass as one candle custom op (CPU).
//!
//! candle's autograd makes a graph node of every matmul, bias add, ReLU,
//! reshape and concatenation, allocates every intermediate, and computes
//! every gradient it can reach, wanted or not: conv1's input gradient (the
//! input is data) and the critic's whole input gradient in the actor step
//! (only the action column is needed). A TD3 update makes seven network
//! passes, so on the compact networks that bookkeeping is most of the time.
//!
//! Here one network is one node. The forward pass keeps its activations on
//! a [`Tape`] drawn from a per-network pool (the buffers are reused, not
//! page-faulted in again every update); the backward pass computes what the
//! graph asks for and nothing else — weight gradients only when the
//! parameters are tracked (not for a frozen critic or a target network),
//! input gradients only for the input columns that are tracked. Matrix
//! products go to `gemm`, the kernel candle's own CPU matmul calls;
//! convolutions are direct register-blocked loops (one batch slice per
//! thread, built for AVX-512 where the CPU has it).
//! The loss around the node stays candle's autograd.
//!
//! Layouts are [`Net`](super::nn::Net)'s: one flat parameter vector, per
//! parametrised layer W then b; dense W `[in, out]` row-major, conv W
//! `[out, in, k, k]`; activations per sample contiguous (NCHW).

use super::nn::{Head, LayerSpec, NnError};
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Storage, Tensor};
use gemm::Parallelism;
use rayon::prelude::*;
use std::ops::Range;
use std::sync::{Arc, Mutex};

/// Smallest product m·n·k (multiply-accumulates) that `gemm` splits over
/// threads: below it the hand-off costs more than it saves (measured with
/// `hugdrl bench td3`: the compact networks' 128×256×256 products run
/// fastest on one thread, the image critic's 128×3601×256 on two).
const PAR_MACS: usize = 1 << 23;

/// A strided matrix view over a slice.
#[derive(Clone, Copy)]
struct View<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> View<'a> {
    /// Row-major `rows × cols`.
    fn rm(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self { data, rows, cols, row_stride: cols, col_stride: 1 }
    }

    /// The transpose (no copy).
    fn t(self) -> Self {
        Self { rows: self.cols, cols: self.rows, row_stride: self.col_stride, col_stride: self.row_stride, ..self }
    }

    /// Every element the view names lies inside `data`.
    fn fits(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride < self.data.len()
    }
}

/// `dst` (row-major `a.rows × b.cols`) = a·b, or `dst + a·b` if `acc`.
fn matmul(dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>, threads: usize) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert!(b.rows == k && dst.len() >= m * n && a.fits() && b.fits(), "engine: matmul extents");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !acc {
            dst[..m * n].fill(0.0);
        }
        return;
    }
    let par = if threads > 1 && m * n * k >= PAR_MACS { Parallelism::Rayon(threads) } else { Parallelism::None };
    // SAFETY: the assertion above bounds every element gemm reads (a, b:
    // `fits`) and writes (dst: m·n row-major elements, `dst.len() >= m·n`);
    // `dst` is a unique borrow, so it aliases neither input.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            acc,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

/// One layer of a [`Plan`] with its shapes and parameter offsets.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Step {
    Dense { inputs: usize, outputs: usize, relu: bool, wo: usize, bo: usize },
    Conv { cin: usize, cout: usize, k: usize, h: usize, w: usize, oh: usize, ow: usize, wo: usize, bo: usize },
    Pool { c: usize, h: usize, w: usize, size: usize, oh: usize, ow: usize },
}

impl Step {
    fn in_len(&self) -> usize {
        match *self {
            Step::Dense { inputs, .. } => inputs,
            Step::Conv { cin, h, w, .. } => cin * h * w,
            Step::Pool { c, h, w, .. } => c * h * w,
        }
    }

    fn out_len(&self) -> usize {
        match *self {
            Step::Dense { outputs, .. } => outputs,
            Step::Conv { cout, oh, ow, .. } => cout * oh * ow,
            Step::Pool { c, oh, ow, .. } => c * oh * ow,
        }
    }

    fn relu(&self) -> bool {
        match *self {
            Step::Dense { relu, .. } => relu,
            Step::Conv { .. } => true,
            Step::Pool { .. } => false,
        }
    }

    fn has_params(&self) -> bool {
        !matches!(self, Step::Pool { .. })
    }
}

/// A network's layers resolved to shapes and parameter offsets.
#[derive(Debug)]
pub struct Plan {
    steps: Vec<Step>,
    head: Head,
    in_len: usize,
    n_params: usize,
}

impl Plan {
    /// Resolves `specs` for an input of shape `[C, H, W]`.
    ///
    /// # Errors
    /// [`NnError::Spec`] when a layer does not fit its input.
    pub fn new(specs: &[LayerSpec], head: Head, input_shape: [usize; 3]) -> Result<Self, NnError> {
        let [mut c, mut h, mut w] = input_shape;
        let mut off = 0;
        let mut steps = Vec::new();
        for (i, s) in specs.iter().enumerate() {
            match *s {
                LayerSpec::Dense { inputs, outputs, relu } => {
                    if inputs != c * h * w {
                        return Err(NnError::Spec(format!("layer {i}: dense of {inputs} inputs after {c}×{h}×{w}")));
                    }
                    steps.push(Step::Dense { inputs, outputs, relu, wo: off, bo: off + inputs * outputs });
                    off += inputs * outputs + outputs;
                    (c, h, w) = (outputs, 1, 1);
                }
                LayerSpec::Conv { in_channels, out_channels, kernel } => {
                    if in_channels != c || kernel == 0 || kernel > h || kernel > w {
                        return Err(NnError::Spec(format!(
                            "layer {i}: conv {in_channels}→{out_channels} k{kernel} after {c}×{h}×{w}"
                        )));
                    }
                    let (oh, ow) = (h + 1 - kernel, w + 1 - kernel);
                    let wn = out_channels * in_channels * kernel * kernel;
                    steps.push(Step::Conv {
                        cin: c,
                        cout: out_channels,
                        k: kernel,
                        h,
                        w,
                        oh,
                        ow,
                        wo: off,
                        bo: off + wn,
                    });
                    off += wn + out_channels;
                    (c, h, w) = (out_channels, oh, ow);
                }
                LayerSpec::MaxPool { size } => {
                    if size == 0 || size > h || size > w {
                        return Err(NnError::Spec(format!("layer {i}: pool {size} after {c}×{h}×{w}")));
                    }
                    steps.push(Step::Pool { c, h, w, size, oh: h / size, ow: w / size });
                    (h, w) = (h / size, w / size);
                }
                // Activations are contiguous per sample: flattening moves nothing.
                LayerSpec::Flatten => (c, h, w) = (c * h * w, 1, 1),
            }
        }
        let [c0, h0, w0] = input_shape;
        Ok(Self { steps, head, in_len: c0 * h0 * w0, n_params: off })
    }

    /// Parameters the flat vector holds.
    #[must_use]
    pub fn n_params(&self) -> usize {
        self.n_params
    }

    /// Outputs per sample.
    #[must_use]
    pub fn out_len(&self) -> usize {
        self.steps.last().map_or(self.in_len, Step::out_len)
    }

    /// Forward pass of `batch` samples whose input rows are the row-wise
    /// concatenation of `parts` (each `batch × width`, row-major); the
    /// activations stay on `tape`, the head's output is returned.
    ///
    /// # Panics
    /// When the parts' widths do not add up to the input length or `theta`
    /// is not [`n_params`](Self::n_params) long (the ops check both first).
    pub fn forward<'t>(
        &self,
        theta: &[f32],
        parts: &[&[f32]],
        batch: usize,
        tape: &'t mut Tape,
        threads: usize,
    ) -> &'t [f32] {
        assert_eq!(theta.len(), self.n_params, "engine: parameter count");
        tape.batch = batch;
        tape.acts.resize_with(self.steps.len() + 1, Vec::new);
        tape.argmax.resize_with(self.steps.len(), Vec::new);
        let Some(input) = tape.acts.first_mut() else { unreachable!("acts has steps + 1 entries") };
        resize(input, batch * self.in_len);
        let widths: Vec<usize> = parts.iter().map(|p| p.len() / batch.max(1)).collect();
        assert_eq!(widths.iter().sum::<usize>(), self.in_len, "engine: input width");
        for (r, row) in input.chunks_exact_mut(self.in_len).enumerate() {
            let mut at = 0;
            for (p, &wd) in parts.iter().zip(&widths) {
                row[at..at + wd].copy_from_slice(&p[r * wd..(r + 1) * wd]);
                at += wd;
            }
        }
        for (i, step) in self.steps.iter().enumerate() {
            let (done, todo) = tape.acts.split_at_mut(i + 1);
            let (x, out) = (&done[i], &mut todo[0]);
            resize(out, batch * step.out_len());
            match *step {
                Step::Dense { inputs, outputs, wo, bo, .. } => {
                    let bias = &theta[bo..bo + outputs];
                    for row in out.chunks_exact_mut(outputs) {
                        row.copy_from_slice(bias);
                    }
                    let wt = View::rm(&theta[wo..wo + inputs * outputs], inputs, outputs);
                    matmul(out, true, View::rm(x, batch, inputs), wt, threads);
                }
                Step::Conv { .. } => conv_forward(step, theta, x, out, threads),
                Step::Pool { .. } => pool_forward(step, x, out, &mut tape.argmax[i], threads),
            }
            // (A convolution applies its ReLU itself.)
            if step.relu() && !matches!(step, Step::Conv { .. }) {
                out.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
        let z = tape.acts.last().map_or(&[][..], Vec::as_slice);
        tape.y.clear();
        match self.head {
            Head::Linear => tape.y.extend_from_slice(z),
            Head::Alpha => tape.y.extend(z.iter().map(|v| 0.5 + 0.5 * v.tanh())),
        }
        &tape.y
    }

    /// Backward pass of the forward on `tape` for output gradient `dy`
    /// (`batch × out_len`): the gradient of the input columns `dx_cols`
    /// (`batch × dx_cols.len()`, empty range for none) and, if
    /// `want_theta`, of the parameters.
    ///
    /// # Panics
    /// When `dy` or `theta` do not fit the tape (the ops check first).
    pub fn backward(
        &self,
        theta: &[f32],
        tape: &mut Tape,
        dy: &[f32],
        dx_cols: Range<usize>,
        want_theta: bool,
        threads: usize,
    ) -> (Vec<f32>, Option<Vec<f32>>) {
        let batch = tape.batch;
        assert!(dy.len() == tape.y.len() && theta.len() == self.n_params, "engine: backward extents");
        assert!(dx_cols.end <= self.in_len, "engine: input columns");
        let mut dtheta = if want_theta { vec![0.0_f32; self.n_params] } else { Vec::new() };
        let want_dx = !dx_cols.is_empty();
        // The lowest step whose input gradient anyone needs, +1.
        let first_param = self.steps.iter().position(Step::has_params).unwrap_or(self.steps.len());
        let stop = if want_dx {
            0
        } else if want_theta {
            first_param
        } else {
            return (Vec::new(), None);
        };
        let [mut g, mut gin] = std::mem::take(&mut tape.grads);
        // Through the head: α = ½ + ½·tanh z ⇒ dα/dz = ½·(1 − tanh² z).
        g.clear();
        match self.head {
            Head::Linear => g.extend_from_slice(dy),
            Head::Alpha => g.extend(dy.iter().zip(&tape.y).map(|(d, y)| {
                let t = 2.0 * y - 1.0;
                d * 0.5 * (1.0 - t * t)
            })),
        }
        for (i, step) in self.steps.iter().enumerate().rev() {
            if i < stop {
                break;
            }
            let (x, out) = (&tape.acts[i], &tape.acts[i + 1]);
            if step.relu() {
                // A select, not a branch: the loop vectorises.
                g.iter_mut().zip(out).for_each(|(g, o)| *g = if *o > 0.0 { *g } else { 0.0 });
            }
            let need_in = i > stop || (i == 0 && want_dx);
            match *step {
                Step::Dense { inputs, outputs, wo, bo, .. } => {
                    if want_theta {
                        let (dw, db) = dtheta[wo..bo + outputs].split_at_mut(inputs * outputs);
                        matmul(dw, false, View::rm(x, batch, inputs).t(), View::rm(&g, batch, outputs), threads);
                        for row in g.chunks_exact(outputs) {
                            db.iter_mut().zip(row).for_each(|(d, v)| *d += v);
                        }
                    }
                    if need_in {
                        // Only the wanted columns of the first layer's input.
                        let cols = if i == 0 { dx_cols.clone() } else { 0..inputs };
                        let wsub =
                            View::rm(&theta[wo + cols.start * outputs..wo + cols.end * outputs], cols.len(), outputs);
                        resize(&mut gin, batch * cols.len());
                        matmul(&mut gin, false, View::rm(&g, batch, outputs), wsub.t(), threads);
                        if i == 0 {
                            tape.grads = [g, Vec::new()];
                            return (gin, want_theta.then_some(dtheta));
                        }
                    }
                }
                Step::Conv { .. } => {
                    resize(&mut gin, batch * step.in_len());
                    conv_backward(
                        step,
                        theta,
                        x,
                        &g,
                        need_in,
                        want_theta.then_some(&mut dtheta[..]),
                        &mut gin,
                        threads,
                    );
                }
                Step::Pool { .. } => {
                    resize(&mut gin, batch * step.in_len());
                    gin.fill(0.0);
                    let (il, ol) = (step.in_len(), step.out_len());
                    for ((gi, go), idx) in
                        gin.chunks_exact_mut(il).zip(g.chunks_exact(ol)).zip(tape.argmax[i].chunks_exact(ol))
                    {
                        for (v, &j) in go.iter().zip(idx) {
                            gi[j as usize] += v;
                        }
                    }
                }
            }
            if need_in {
                std::mem::swap(&mut g, &mut gin);
            }
        }
        // Reached only when the input gradient went through a conv or pool
        // first layer (g now holds the whole input gradient) or was not wanted.
        let dx = if want_dx {
            let w = self.in_len;
            g.chunks_exact(w).flat_map(|row| row[dx_cols.clone()].iter().copied()).collect()
        } else {
            Vec::new()
        };
        tape.grads = [g, gin];
        (dx, want_theta.then_some(dtheta))
    }
}

/// Sets `v`'s length to `n` (new elements 0; the caller overwrites all).
fn resize(v: &mut Vec<f32>, n: usize) {
    if v.len() != n {
        v.resize(n, 0.0);
    }
}

/// Samples per thread's slice of a batch of `batch`.
fn chunk(batch: usize, threads: usize) -> usize {
    batch.div_ceil(threads.max(1)).max(1)
}

/// Valid stride-1 convolution plus bias, then ReLU, of a batch, computed
/// directly (im2col + gemm copied every input pixel k² times and gemm
/// packed it again: on the paper CNN's 6-channel layers that cost more than
/// the arithmetic). One batch slice per thread.
fn conv_forward(step: &Step, theta: &[f32], x: &[f32], out: &mut [f32], threads: usize) {
    let Step::Conv { cin, cout, k, wo, bo, .. } = *step else { return };
    let (il, ol) = (step.in_len(), step.out_len());
    let wm = &theta[wo..wo + cout * cin * k * k];
    let bias = &theta[bo..bo + cout];
    let c = chunk(x.len() / il.max(1), threads);
    out.par_chunks_mut(c * ol).zip(x.par_chunks(c * il)).for_each(|(o, x)| {
        for (os, xs) in o.chunks_exact_mut(ol).zip(x.chunks_exact(il)) {
            conv_direct(step, wm, bias, xs, os, true);
        }
    });
}

/// One sample: `out[c][oy][ox] = b[c] + Σ W[c][ci][ky][kx]·x[ci][oy + ky][ox + kx]`.
fn conv_direct(step: &Step, wm: &[f32], bias: &[f32], xs: &[f32], os: &mut [f32], relu: bool) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F (checked on the line above).
        unsafe { conv_direct_avx512(step, wm, bias, xs, os, relu) };
        return;
    }
    if relu {
        conv_direct_kernel::<false, true>(step, wm, bias, xs, os);
    } else {
        conv_direct_kernel::<false, false>(step, wm, bias, xs, os);
    }
}

/// [`conv_direct_kernel`] compiled for AVX-512 (the crate's baseline is SSE2).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn conv_direct_avx512(step: &Step, wm: &[f32], bias: &[f32], xs: &[f32], os: &mut [f32], relu: bool) {
    if relu {
        conv_direct_kernel::<true, true>(step, wm, bias, xs, os);
    } else {
        conv_direct_kernel::<true, false>(step, wm, bias, xs, os);
    }
}

/// `FUSED`: multiply-adds as FMA instructions; `RELU`: max(0, ·) on the way out.
/// Tiles output rows into blocks of `CB` channels × `NB` columns, whose
/// `CB·NB` accumulators stay in registers over all `cin·k²` taps (6 × 32
/// = 12 AVX-512 vectors: enough independent FMA chains to hide their
/// latency). Columns past the last full block are covered by one block
/// ending at the row's end (it recomputes a few columns); channels past the
/// last full block by one-channel blocks.
#[inline(always)]
fn conv_direct_kernel<const FUSED: bool, const RELU: bool>(
    step: &Step,
    wm: &[f32],
    bias: &[f32],
    xs: &[f32],
    os: &mut [f32],
) {
    let Step::Conv { cout, oh, ow, .. } = *step else { return };
    for oy in 0..oh {
        let mut c0 = 0;
        while c0 < cout {
            let cb = channel_block(cout - c0);
            let mut x0 = 0;
            while x0 < ow {
                // Whole 32-column blocks, then one block of 16 (or 32)
                // columns ending at the row's end.
                let left = ow - x0;
                let (nb, at) = if left >= 32 {
                    (32, x0)
                } else if left <= 16 && ow >= 16 {
                    (16, ow - 16)
                } else if ow >= 32 {
                    (32, ow - 32)
                } else if ow >= 16 {
                    (16, ow - 16)
                } else {
                    (0, x0)
                };
                match (cb, nb) {
                    (6, 32) => conv_block::<6, 32, FUSED, RELU>(step, wm, bias, xs, os, c0, oy, at),
                    (4, 32) => conv_block::<4, 32, FUSED, RELU>(step, wm, bias, xs, os, c0, oy, at),
                    (1, 32) => conv_block::<1, 32, FUSED, RELU>(step, wm, bias, xs, os, c0, oy, at),
                    (6, 16) => conv_block::<6, 16, FUSED, RELU>(step, wm, bias, xs, os, c0, oy, at),
                    (4, 16) => conv_block::<4, 16, FUSED, RELU>(step, wm, bias, xs, os, c0, oy, at),
                    (1, 16) => conv_block::<1, 16, FUSED, RELU>(step, wm, bias, xs, os, c0, oy, at),
                    _ => {
                        // Rows narrower than 16: one column at a time.
                        for c in c0..c0 + cb {
                            for ox in 0..ow {
                                conv_block::<1, 1, FUSED, RELU>(step, wm, bias, xs, os, c, oy, ox);
                            }
                        }
                        break;
                    }
                }
                x0 = at + nb;
            }
            c0 += cb;
        }
    }
}

/// Channels `c0..c0 + CB`, row `oy`, columns `x0..x0 + NB` of one sample.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn conv_block<const CB: usize, const NB: usize, const FUSED: bool, const RELU: bool>(
    step: &Step,
    wm: &[f32],
    bias: &[f32],
    xs: &[f32],
    os: &mut [f32],
    c0: usize,
    oy: usize,
    x0: usize,
) {
    let Step::Conv { cin, k, h, w, oh, ow, .. } = *step else { return };
    let taps = cin * k * k;
    let mut acc = [[0.0_f32; NB]; CB];
    for (j, a) in acc.iter_mut().enumerate() {
        a.fill(bias[c0 + j]);
    }
    let wb = &wm[c0 * taps..(c0 + CB) * taps];
    for ci in 0..cin {
        for ky in 0..k {
            let xrow = &xs[ci * h * w + (oy + ky) * w + x0..][..k - 1 + NB];
            for kx in 0..k {
                let t = (ci * k + ky) * k + kx;
                let xv: &[f32; NB] = xrow[kx..kx + NB].try_into().unwrap_or(&[0.0; NB]);
                for (j, a) in acc.iter_mut().enumerate() {
                    let wv = wb[j * taps + t];
                    for (a, x) in a.iter_mut().zip(xv) {
                        // A fused multiply-add only where the CPU has one
                        // (elsewhere mul_add is a libm call per element).
                        *a = if FUSED { x.mul_add(wv, *a) } else { *a + x * wv };
                    }
                }
            }
        }
    }
    // The ReLU that follows every convolution, applied on the way out.
    for (j, a) in acc.iter().enumerate() {
        for (o, v) in os[((c0 + j) * oh + oy) * ow + x0..][..NB].iter_mut().zip(a) {
            *o = if RELU { v.max(0.0) } else { *v };
        }
    }
}

/// The convolution's weight and bias gradients (into `dtheta`) and, if
/// `need_in`, its input gradient `gin`, from the output gradient `g` (ReLU
/// already applied). One batch slice per thread, each with its own
/// accumulators, summed at the end.
///
/// The input gradient is the full correlation of `g` with the flipped,
/// channel-transposed kernel: a valid convolution of `g` zero-padded by
/// k − 1 on every side, run by the forward kernel.
#[allow(clippy::too_many_arguments)]
fn conv_backward(
    step: &Step,
    theta: &[f32],
    x: &[f32],
    g: &[f32],
    need_in: bool,
    dtheta: Option<&mut [f32]>,
    gin: &mut [f32],
    threads: usize,
) {
    let Step::Conv { cin, cout, k, h, w, oh, ow, wo, bo } = *step else { return };
    let taps = cin * k * k;
    let (il, ol) = (step.in_len(), step.out_len());
    let want_theta = dtheta.is_some();
    let wm = &theta[wo..wo + cout * taps];
    // W′[ci][c][ky][kx] = W[c][ci][k−1−ky][k−1−kx], and the padded-g step.
    let (flip, full) = if need_in {
        let mut f = vec![0.0_f32; cout * taps];
        for c in 0..cout {
            for ci in 0..cin {
                for ky in 0..k {
                    for kx in 0..k {
                        f[((ci * cout + c) * k + ky) * k + kx] =
                            wm[((c * cin + ci) * k + (k - 1 - ky)) * k + (k - 1 - kx)];
                    }
                }
            }
        }
        let (ph, pw) = (oh + 2 * (k - 1), ow + 2 * (k - 1));
        (f, Step::Conv { cin: cout, cout: cin, k, h: ph, w: pw, oh: h, ow: w, wo: 0, bo: 0 })
    } else {
        (Vec::new(), step.clone())
    };
    let zeros = vec![0.0_f32; cin];
    let batch = x.len() / il.max(1);
    let c = chunk(batch, threads);
    let (dw, db) = gin
        .par_chunks_mut(c * il)
        .zip(x.par_chunks(c * il))
        .zip(g.par_chunks(c * ol))
        .map(|((gi, x), g)| {
            let mut dw = vec![0.0_f32; if want_theta { cout * taps } else { 0 }];
            let mut db = vec![0.0_f32; if want_theta { cout } else { 0 }];
            let mut pads = Pads::default();
            for ((gis, xs), gs) in gi.chunks_exact_mut(il).zip(x.chunks_exact(il)).zip(g.chunks_exact(ol)) {
                if want_theta {
                    conv_weight_grad(step, xs, gs, &mut pads, &mut dw);
                    for (d, row) in db.iter_mut().zip(gs.chunks_exact(oh * ow)) {
                        *d += row.iter().sum::<f32>();
                    }
                }
                if need_in {
                    let Step::Conv { h: ph, w: pw, .. } = full else { continue };
                    pads.full.clear();
                    pads.full.resize(cout * ph * pw, 0.0);
                    for cc in 0..cout {
                        for oy in 0..oh {
                            let dst = &mut pads.full[(cc * ph + oy + k - 1) * pw + k - 1..][..ow];
                            dst.copy_from_slice(&gs[(cc * oh + oy) * ow..][..ow]);
                        }
                    }
                    conv_direct(&full, &flip, &zeros, &pads.full, gis, false);
                }
            }
            (dw, db)
        })
        .reduce(
            || (Vec::new(), Vec::new()),
            |(mut a, mut b), (c, d)| {
                if a.is_empty() {
                    return (c, d);
                }
                a.iter_mut().zip(&c).for_each(|(x, y)| *x += y);
                b.iter_mut().zip(&d).for_each(|(x, y)| *x += y);
                (a, b)
            },
        );
    if let Some(dt) = dtheta {
        if !dw.is_empty() {
            dt[wo..wo + cout * taps].copy_from_slice(&dw);
            dt[bo..bo + cout].copy_from_slice(&db);
        }
    }
}

/// Zero-padded copies of one sample's input and output gradient (reused).
#[derive(Default)]
struct Pads {
    x: Vec<f32>,
    g: Vec<f32>,
    full: Vec<f32>,
}

/// Channels per register block with `left` channels to go: 6 (or 4)
/// keep enough independent FMA chains in flight; the rest one by one.
fn channel_block(left: usize) -> usize {
    if left >= 6 {
        6
    } else if left >= 4 {
        4
    } else {
        1
    }
}

/// Lanes of one weight-gradient accumulator (an AVX-512 vector).
const WG_LANES: usize = 16;

/// One sample's `dW[c][ci][ky][kx] += Σ_oy,ox g[c][oy][ox]·x[ci][oy + ky][ox + kx]`.
fn conv_weight_grad(step: &Step, xs: &[f32], gs: &[f32], pads: &mut Pads, dw: &mut [f32]) {
    let Step::Conv { cin, k, h, w, oh, ow, .. } = *step else { return };
    // Rows padded to whole vectors: g with zeros past ow (so the products
    // past the row's end vanish), x wide enough for every shifted window.
    let owp = ow.div_ceil(WG_LANES) * WG_LANES;
    let wp = owp + k - 1;
    let cout = gs.len() / (oh * ow).max(1);
    pads.g.clear();
    pads.g.resize(cout * oh * owp, 0.0);
    for (dst, src) in pads.g.chunks_exact_mut(owp).zip(gs.chunks_exact(ow)) {
        dst[..ow].copy_from_slice(src);
    }
    pads.x.clear();
    pads.x.resize(cin * h * wp, 0.0);
    for (dst, src) in pads.x.chunks_exact_mut(wp).zip(xs.chunks_exact(w)) {
        dst[..w].copy_from_slice(src);
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F (checked on the line above).
        unsafe { weight_grad_avx512(step, &pads.x, &pads.g, owp, wp, dw) };
        return;
    }
    weight_grad_kernel(step, &pads.x, &pads.g, owp, wp, dw);
}

/// The weight gradient with AVX-512 intrinsics: blocks of 6 (or 4, or 1)
/// channels × 2 taps, their 16-lane accumulators in registers over all rows.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn weight_grad_avx512(step: &Step, xp: &[f32], gp: &[f32], owp: usize, wp: usize, dw: &mut [f32]) {
    let Step::Conv { cin, cout, k, h, oh, .. } = *step else { return };
    let taps = cin * k * k;
    // Every load below reads 16 floats at most `WG_LANES` before these ends.
    assert!(xp.len() >= cin * h * wp && gp.len() >= cout * oh * owp && dw.len() >= cout * taps && owp + k - 1 <= wp);
    let mut c0 = 0;
    while c0 < cout {
        let cb = channel_block(cout - c0);
        for ci in 0..cin {
            for ky in 0..k {
                let mut kx = 0;
                while kx < k {
                    let two = kx + 1 < k;
                    // SAFETY: the assertion above bounds every offset these
                    // blocks load from (rows of xp up to kx + 1 + owp ≤ wp,
                    // rows of gp up to owp) and store to (dw[c·taps + t]).
                    unsafe {
                        match cb {
                            6 => wg_block_avx512::<6>(xp, gp, dw, (taps, k, h, oh, owp, wp), (c0, ci, ky, kx), two),
                            4 => wg_block_avx512::<4>(xp, gp, dw, (taps, k, h, oh, owp, wp), (c0, ci, ky, kx), two),
                            _ => wg_block_avx512::<1>(xp, gp, dw, (taps, k, h, oh, owp, wp), (c0, ci, ky, kx), two),
                        }
                    }
                    kx += 2;
                }
            }
        }
        c0 += cb;
    }
}

/// # Safety
/// The caller has checked the extents ([`weight_grad_avx512`]) and the CPU has AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn wg_block_avx512<const CB: usize>(
    xp: &[f32],
    gp: &[f32],
    dw: &mut [f32],
    (taps, k, h, oh, owp, wp): (usize, usize, usize, usize, usize, usize),
    (c0, ci, ky, kx): (usize, usize, usize, usize),
    two: bool,
) {
    use std::arch::x86_64::{_mm512_fmadd_ps, _mm512_loadu_ps, _mm512_reduce_add_ps, _mm512_setzero_ps};
    let mut a0 = [_mm512_setzero_ps(); CB];
    let mut a1 = [_mm512_setzero_ps(); CB];
    let (x, g) = (xp.as_ptr(), gp.as_ptr());
    for oy in 0..oh {
        let xrow = (ci * h + oy + ky) * wp + kx;
        for xb in (0..owp).step_by(WG_LANES) {
            // SAFETY (all loads): within xp and gp by the caller's check.
            let x0 = unsafe { _mm512_loadu_ps(x.add(xrow + xb)) };
            let x1 = unsafe { _mm512_loadu_ps(x.add(xrow + xb + usize::from(two))) };
            for j in 0..CB {
                let gv = unsafe { _mm512_loadu_ps(g.add(((c0 + j) * oh + oy) * owp + xb)) };
                a0[j] = _mm512_fmadd_ps(gv, x0, a0[j]);
                a1[j] = _mm512_fmadd_ps(gv, x1, a1[j]);
            }
        }
    }
    let t = (ci * k + ky) * k + kx;
    for j in 0..CB {
        dw[(c0 + j) * taps + t] += _mm512_reduce_add_ps(a0[j]);
        if two {
            dw[(c0 + j) * taps + t + 1] += _mm512_reduce_add_ps(a1[j]);
        }
    }
}

/// The portable weight gradient (CPUs without AVX-512), in the same blocks
/// as [`weight_grad_avx512`]: `CB` channels × 2 neighbouring taps (kx,
/// kx + 1), their accumulators over all rows reduced once per block.
fn weight_grad_kernel(step: &Step, xp: &[f32], gp: &[f32], owp: usize, wp: usize, dw: &mut [f32]) {
    let Step::Conv { cin, cout, k, h, oh, .. } = *step else { return };
    let dims = (cin, k, h, oh, owp, wp);
    let mut c0 = 0;
    while c0 < cout {
        let cb = channel_block(cout - c0);
        for ci in 0..cin {
            for ky in 0..k {
                let mut kx = 0;
                while kx < k {
                    let at = (c0, ci, ky, kx);
                    match (cb, kx + 1 < k) {
                        (6, true) => wg_block::<6, 2>(xp, gp, dw, dims, at),
                        (4, true) => wg_block::<4, 2>(xp, gp, dw, dims, at),
                        (_, true) => wg_block::<1, 2>(xp, gp, dw, dims, at),
                        (6, false) => wg_block::<6, 1>(xp, gp, dw, dims, at),
                        (4, false) => wg_block::<4, 1>(xp, gp, dw, dims, at),
                        (_, false) => wg_block::<1, 1>(xp, gp, dw, dims, at),
                    }
                    kx += 2;
                }
            }
        }
        c0 += cb;
    }
}

/// dW of channels `c0..c0 + CB` at the `TB` taps (ci, ky, kx..kx + TB).
#[inline(always)]
fn wg_block<const CB: usize, const TB: usize>(
    xp: &[f32],
    gp: &[f32],
    dw: &mut [f32],
    (cin, k, h, oh, owp, wp): (usize, usize, usize, usize, usize, usize),
    (c0, ci, ky, kx): (usize, usize, usize, usize),
) {
    const L: usize = WG_LANES;
    let mut acc = [[[0.0_f32; L]; TB]; CB];
    for oy in 0..oh {
        let xrow = &xp[(ci * h + oy + ky) * wp..][..wp];
        for xb in (0..owp).step_by(L) {
            let mut xv = [[0.0_f32; L]; TB];
            for (t, v) in xv.iter_mut().enumerate() {
                v.copy_from_slice(&xrow[kx + t + xb..kx + t + xb + L]);
            }
            for (j, a) in acc.iter_mut().enumerate() {
                let gv: &[f32; L] = gp[((c0 + j) * oh + oy) * owp + xb..][..L].try_into().unwrap_or(&[0.0; L]);
                for (a, x) in a.iter_mut().zip(&xv) {
                    for ((a, g), x) in a.iter_mut().zip(gv).zip(x) {
                        *a += g * x;
                    }
                }
            }
        }
    }
    let taps = cin * k * k;
    for (j, a) in acc.iter().enumerate() {
        for (t, a) in a.iter().enumerate() {
            dw[(c0 + j) * taps + (ci * k + ky) * k + kx + t] += a.iter().sum::<f32>();
        }
    }
}

/// Max pooling (window = stride, floor); the argmax of every output (the
/// first maximum in row-major order, as PyTorch) is kept for the backward
/// pass. One batch slice per thread.
fn pool_forward(step: &Step, x: &[f32], out: &mut [f32], argmax: &mut Vec<u32>, threads: usize) {
    let Step::Pool { c, h, w, size, oh, ow } = *step else { return };
    let (il, ol) = (step.in_len(), step.out_len());
    argmax.resize(out.len(), 0);
    let per = chunk(out.len() / ol.max(1), threads);
    out.par_chunks_mut(per * ol).zip(x.par_chunks(per * il)).zip(argmax.par_chunks_mut(per * ol)).for_each(
        |((o, x), am)| {
            for ((os, xs), am) in o.chunks_exact_mut(ol).zip(x.chunks_exact(il)).zip(am.chunks_exact_mut(ol)) {
                for ch in 0..c {
                    for oy in 0..oh {
                        let base = ch * h * w + oy * size * w;
                        let (orow, arow) = (&mut os[(ch * oh + oy) * ow..][..ow], &mut am[(ch * oh + oy) * ow..][..ow]);
                        if size == 2 {
                            let (r0, r1) = (&xs[base..base + 2 * ow], &xs[base + w..base + w + 2 * ow]);
                            for (ox, (o, a)) in orow.iter_mut().zip(arow.iter_mut()).enumerate() {
                                // The first maximum of (r0[2x], r0[2x+1], r1[2x], r1[2x+1]).
                                let (p, q) = (r0[2 * ox], r0[2 * ox + 1]);
                                let (r, s) = (r1[2 * ox], r1[2 * ox + 1]);
                                let (m1, i1) = if q > p { (q, 1) } else { (p, 0) };
                                let (m2, i2) = if s > r { (s, w + 1) } else { (r, w) };
                                let (m, i) = if m2 > m1 { (m2, i2) } else { (m1, i1) };
                                *o = m;
                                *a = (base + 2 * ox + i) as u32;
                            }
                        } else {
                            for (ox, (o, a)) in orow.iter_mut().zip(arow.iter_mut()).enumerate() {
                                let mut best = f32::NEG_INFINITY;
                                let mut at = base + ox * size;
                                for dy in 0..size {
                                    let j0 = base + dy * w + ox * size;
                                    for (dx, &v) in xs[j0..j0 + size].iter().enumerate() {
                                        if v > best {
                                            best = v;
                                            at = j0 + dx;
                                        }
                                    }
                                }
                                *o = best;
                                *a = at as u32;
                            }
                        }
                    }
                }
            }
        },
    );
}

/// The activations and gradient buffers of one forward/backward pair.
#[derive(Debug, Default)]
pub struct Tape {
    batch: usize,
    /// The input, then every step's output.
    acts: Vec<Vec<f32>>,
    /// Per pooling step, the argmax of every output.
    argmax: Vec<Vec<u32>>,
    /// The head's output.
    y: Vec<f32>,
    grads: [Vec<f32>; 2],
}

/// Tapes of finished passes, handed to the next ones.
#[derive(Debug, Default)]
pub struct TapePool(Mutex<Vec<Tape>>);

/// Tapes a pool keeps (a TD3 update has at most six passes of one network alive).
const POOL_TAPES: usize = 8;

impl TapePool {
    fn take(&self) -> Tape {
        self.0.lock().ok().and_then(|mut v| v.pop()).unwrap_or_default()
    }

    fn give(&self, t: Tape) {
        if let Ok(mut v) = self.0.lock() {
            if v.len() < POOL_TAPES {
                v.push(t);
            }
        }
    }
}

/// One network pass as a candle node: `(x, θ) → y` ([`CustomOp2`]) or
/// `(s, a, θ) → y` with input rows `[s | a]` ([`CustomOp3`], the critics).
#[derive(Debug)]
pub struct NetOp {
    plan: Arc<Plan>,
    pool: Arc<TapePool>,
    tape: Mutex<Option<Tape>>,
    /// Width of the first input part (the rest is the second's).
    split: Mutex<usize>,
}

impl NetOp {
    /// A pass of `plan` with tapes from `pool`.
    #[must_use]
    pub fn new(plan: Arc<Plan>, pool: Arc<TapePool>) -> Self {
        Self { plan, pool, tape: Mutex::new(None), split: Mutex::new(0) }
    }

    fn fwd(
        &self,
        parts: &[(&CpuStorage, &Layout)],
        theta: (&CpuStorage, &Layout),
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let theta = contiguous(theta.0, theta.1)?;
        if theta.len() != self.plan.n_params {
            return Err(msg(format!("{} parameters for a network of {}", theta.len(), self.plan.n_params)));
        }
        let batch = parts.first().map_or(0, |(_, l)| l.dims().first().copied().unwrap_or(0));
        let mut slices = Vec::with_capacity(parts.len());
        let mut width = 0;
        for (s, l) in parts {
            if l.dims().first().copied() != Some(batch) {
                return Err(msg(format!("input parts of {:?} and {batch} rows", l.dims())));
            }
            let d = contiguous(s, l)?;
            width += d.len() / batch.max(1);
            slices.push(d);
        }
        if width != self.plan.in_len {
            return Err(msg(format!("input of {width} columns for a network of {}", self.plan.in_len)));
        }
        if let Ok(mut s) = self.split.lock() {
            *s = slices.first().map_or(0, |d| d.len() / batch.max(1));
        }
        let mut tape = self.pool.take();
        let y = self.plan.forward(theta, &slices, batch, &mut tape, threads()).to_vec();
        if let Ok(mut t) = self.tape.lock() {
            *t = Some(tape);
        }
        Ok((CpuStorage::F32(y), Shape::from((batch, self.plan.out_len()))))
    }

    /// Input-column gradients for the tracked parts and the parameter
    /// gradient if θ is tracked.
    fn bwd_parts(
        &self,
        tracked: &[bool],
        theta: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Vec<Option<Tensor>>, Option<Tensor>)> {
        let split = self.split.lock().map(|s| *s).unwrap_or(0);
        let widths = [split, self.plan.in_len - split];
        let want_theta = theta.track_op();
        // The column range spanning every tracked part.
        let mut cols: Option<Range<usize>> = None;
        let mut at = 0;
        for (&t, &w) in tracked.iter().zip(&widths) {
            if t {
                cols = Some(cols.map_or(at..at + w, |c| c.start..at + w));
            }
            at += w;
        }
        let cols = cols.unwrap_or(0..0);
        let dy = grad.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let (theta_guard, theta_layout) = theta.storage_and_layout();
        let Storage::Cpu(theta_storage) = &*theta_guard else { return Err(msg("parameters not on the CPU".into())) };
        let theta_data = contiguous(theta_storage, theta_layout)?;
        let mut guard = self.tape.lock().map_err(|_| msg("tape lock poisoned".into()))?;
        let tape = guard.as_mut().ok_or_else(|| msg("backward before forward".into()))?;
        if dy.len() != tape.y.len() {
            return Err(msg(format!("output gradient of {} values for {}", dy.len(), tape.y.len())));
        }
        let batch = tape.batch;
        let (dx, dtheta) = self.plan.backward(theta_data, tape, &dy, cols.clone(), want_theta, threads());
        drop(guard);
        let dev = theta.device();
        let mut out = Vec::new();
        let mut at = 0;
        for (&t, &w) in tracked.iter().zip(&widths) {
            if t {
                let lo = at - cols.start;
                let part: Vec<f32> =
                    dx.chunks_exact(cols.len().max(1)).flat_map(|row| row[lo..lo + w].iter().copied()).collect();
                out.push(Some(Tensor::from_vec(part, (batch, w), dev)?));
            } else {
                out.push(None);
            }
            at += w;
        }
        let dtheta = dtheta.map(|d| Tensor::from_vec(d, theta.shape(), dev)).transpose()?;
        Ok((out, dtheta))
    }
}

impl Drop for NetOp {
    fn drop(&mut self) {
        if let Some(t) = self.tape.get_mut().ok().and_then(Option::take) {
            self.pool.give(t);
        }
    }
}

fn msg(s: String) -> candle_core::Error {
    candle_core::Error::Msg(format!("network engine: {s}"))
}

fn contiguous<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => data.get(a..b).ok_or_else(|| msg("layout outside its storage".into())),
        None => Err(msg(format!("non-contiguous input {:?}", l.dims()))),
    }
}

/// Threads for one pass: candle's setting (RAYON_NUM_THREADS, else the
/// cores), or one for a pass that already runs on a pool thread (the twin
/// critics, side by side: see `Agent::update`).
fn threads() -> usize {
    if rayon::current_thread_index().is_some() {
        1
    } else {
        candle_core::utils::get_num_threads()
    }
}

impl CustomOp2 for NetOp {
    fn name(&self) -> &'static str {
        "hugdrl-net"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.fwd(&[(s1, l1)], (s2, l2))
    }

    fn bwd(
        &self,
        x: &Tensor,
        theta: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (mut dx, dtheta) = self.bwd_parts(&[x.track_op()], theta, grad)?;
        Ok((dx.pop().flatten(), dtheta))
    }
}

impl CustomOp3 for NetOp {
    fn name(&self) -> &'static str {
        "hugdrl-net-pair"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.fwd(&[(s1, l1), (s2, l2)], (s3, l3))
    }

    fn bwd(
        &self,
        s: &Tensor,
        a: &Tensor,
        theta: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (mut d, dtheta) = self.bwd_parts(&[s.track_op(), a.track_op()], theta, grad)?;
        let da = d.pop().flatten();
        let ds = d.pop().flatten();
        Ok((ds, da, dtheta))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: View<'_>, b: View<'_>) -> Vec<f32> {
        let mut c = vec![0.0; a.rows * b.cols];
        for i in 0..a.rows {
            for j in 0..b.cols {
                for k in 0..a.cols {
                    c[i * b.cols + j] +=
                        a.data[i * a.row_stride + k * a.col_stride] * b.data[k * b.row_stride + j * b.col_stride];
                }
            }
        }
        c
    }

    #[test]
    fn matmul_matches_the_definition_for_transposed_views_and_accumulation() {
        let mut x = 1_u32;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (x % 2001) as f32 / 1000.0 - 1.0
        };
        let a: Vec<f32> = (0..5 * 7).map(|_| next()).collect();
        let b: Vec<f32> = (0..7 * 3).map(|_| next()).collect();
        let bt: Vec<f32> = (0..3 * 7).map(|_| next()).collect();
        for (av, bv) in [
            (View::rm(&a, 5, 7), View::rm(&b, 7, 3)),
            (View::rm(&a, 5, 7), View::rm(&bt, 3, 7).t()),
            (View::rm(&a, 7, 5).t(), View::rm(&b, 7, 3)),
        ] {
            let want = naive(av, bv);
            let mut got = vec![f32::NAN; want.len()];
            matmul(&mut got, false, av, bv, 1);
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() < 1e-5, "{g} vs {w}");
            }
            let mut acc = vec![1.0; want.len()];
            matmul(&mut acc, true, av, bv, 2);
            for (g, w) in acc.iter().zip(&want) {
                assert!((g - (w + 1.0)).abs() < 1e-5, "accumulated {g} vs {}", w + 1.0);
            }
        }
    }

    #[test]
    fn a_layer_that_does_not_fit_its_input_is_refused() {
        let specs = [LayerSpec::Dense { inputs: 3, outputs: 2, relu: true }];
        let e = Plan::new(&specs, Head::Linear, [4, 1, 1]).expect_err("3 inputs after 4");
        assert!(e.to_string().contains("layer 0"), "{e}");
        let specs = [LayerSpec::Conv { in_channels: 1, out_channels: 2, kernel: 7 }];
        assert!(Plan::new(&specs, Head::Linear, [1, 6, 6]).is_err(), "a 7×7 kernel on 6×6");
    }
}
