//! The kernels under the network passes: matrix products through `gemm`,
//! direct register-blocked convolutions (built for AVX-512 or for AVX2 with
//! FMA where the CPU has them, portable otherwise), their weight and input
//! gradients, and max pooling. The crate's only `unsafe` code lives here.
//!
//! **The same bits on every CPU.** Each kernel sums in one fixed order, the
//! same for every instruction set: every output of a matrix product or a
//! convolution is a chain of fused multiply-adds in its reduction order
//! (the portable forms call `f32::mul_add`, a hardware FMA on aarch64 and
//! on x86-64 builds with FMA, libm's correctly rounded `fmaf` elsewhere);
//! the weight gradient's lanes are [`WG_LANES`] wide whatever the vector
//! width, and summed left to right; Adam has no fused operations at all.
//! No order depends on the vector width, the cache sizes or the thread
//! count, so a seed gives the same networks on any x86-64 CPU with FMA
//! (`kernels::tests` checks every instruction set the CPU has against the
//! portable form, bit for bit). `gemm` itself sums with plain
//! multiply-adds on CPUs without FMA (before Haswell and Piledriver):
//! there, results differ in the last bits.
//!
//! Layouts: dense W `[in, out]` row-major, conv W `[out, in, k, k]`,
//! activations per sample contiguous (NCHW).

use rayon::prelude::*;

/// Proof that this CPU executes AVX-512F: [`Avx512::detect`] is the only
/// way to make one, so a function that takes one may call code compiled
/// for AVX-512.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Avx512(());

#[cfg(target_arch = "x86_64")]
impl Avx512 {
    /// `Some` where the CPU has AVX-512F.
    pub(crate) fn detect() -> Option<Self> {
        std::arch::is_x86_feature_detected!("avx512f").then_some(Self(()))
    }
}

/// Proof that this CPU executes AVX2 and FMA: [`Avx2Fma::detect`] is the
/// only way to make one (most x86-64 CPUs without AVX-512 have both).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Avx2Fma(());

#[cfg(target_arch = "x86_64")]
impl Avx2Fma {
    /// `Some` where the CPU has AVX2 and FMA.
    pub(crate) fn detect() -> Option<Self> {
        (std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")).then_some(Self(()))
    }
}

/// The instruction set a kernel runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Isa {
    /// The crate's baseline (SSE2 on x86-64), no fused multiply-adds.
    Portable,
    /// AVX2 with fused multiply-adds (8 lanes).
    #[cfg(target_arch = "x86_64")]
    Avx2Fma(Avx2Fma),
    /// AVX-512F with fused multiply-adds (16 lanes).
    #[cfg(target_arch = "x86_64")]
    Avx512(Avx512),
}

impl Isa {
    /// The best this CPU has.
    pub(crate) fn detect() -> Self {
        Self::available().pop().unwrap_or(Self::Portable)
    }

    /// Every instruction set this CPU runs, the portable one first and the
    /// widest last.
    pub(crate) fn available() -> Vec<Self> {
        #[allow(unused_mut)]
        let mut v = vec![Self::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            v.extend(Avx2Fma::detect().map(Self::Avx2Fma));
            v.extend(Avx512::detect().map(Self::Avx512));
        }
        v
    }
}

/// One layer of a [`Plan`] with its shapes and parameter offsets.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum Step {
    Dense { inputs: usize, outputs: usize, relu: bool, wo: usize, bo: usize },
    Conv { cin: usize, cout: usize, k: usize, h: usize, w: usize, oh: usize, ow: usize, wo: usize, bo: usize },
    Pool { c: usize, h: usize, w: usize, size: usize, oh: usize, ow: usize },
}

impl Step {
    pub(crate) fn in_len(&self) -> usize {
        match *self {
            Step::Dense { inputs, .. } => inputs,
            Step::Conv { cin, h, w, .. } => cin * h * w,
            Step::Pool { c, h, w, .. } => c * h * w,
        }
    }

    pub(crate) fn out_len(&self) -> usize {
        match *self {
            Step::Dense { outputs, .. } => outputs,
            Step::Conv { cout, oh, ow, .. } => cout * oh * ow,
            Step::Pool { c, oh, ow, .. } => c * oh * ow,
        }
    }

    pub(crate) fn relu(&self) -> bool {
        match *self {
            Step::Dense { relu, .. } => relu,
            Step::Conv { .. } => true,
            Step::Pool { .. } => false,
        }
    }

    pub(crate) fn has_params(&self) -> bool {
        !matches!(self, Step::Pool { .. })
    }
}

/// Sets `v`'s length to `n` (new elements 0; the caller overwrites all).
pub(crate) fn resize(v: &mut Vec<f32>, n: usize) {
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
pub(crate) fn conv_forward(step: &Step, theta: &[f32], x: &[f32], out: &mut [f32], threads: usize) {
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
    conv_direct_on(Isa::detect(), step, wm, bias, xs, os, relu);
}

/// [`conv_direct`] on `isa` (the same sums on each: every output is one
/// chain of fused multiply-adds over its taps, from the bias).
fn conv_direct_on(isa: Isa, step: &Step, wm: &[f32], bias: &[f32], xs: &[f32], os: &mut [f32], relu: bool) {
    match (isa, relu) {
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx512(cpu), _) => conv_direct_avx512(cpu, step, wm, bias, xs, os, relu),
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx2Fma(cpu), _) => conv_direct_avx2(cpu, step, wm, bias, xs, os, relu),
        (Isa::Portable, true) => conv_direct_kernel::<true, true, true>(step, wm, bias, xs, os),
        (Isa::Portable, false) => conv_direct_kernel::<true, false, true>(step, wm, bias, xs, os),
    }
}

/// [`conv_direct_kernel`] compiled for AVX-512 (the crate's baseline is SSE2).
#[cfg(target_arch = "x86_64")]
fn conv_direct_avx512(_cpu: Avx512, step: &Step, wm: &[f32], bias: &[f32], xs: &[f32], os: &mut [f32], relu: bool) {
    #[target_feature(enable = "avx512f")]
    fn inner(step: &Step, wm: &[f32], bias: &[f32], xs: &[f32], os: &mut [f32], relu: bool) {
        if relu {
            conv_direct_kernel::<true, true, true>(step, wm, bias, xs, os);
        } else {
            conv_direct_kernel::<true, false, true>(step, wm, bias, xs, os);
        }
    }
    // SAFETY: an `Avx512` exists only where the CPU has AVX-512F.
    unsafe { inner(step, wm, bias, xs, os, relu) };
}

/// [`conv_direct_kernel`] compiled for AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
fn conv_direct_avx2(_cpu: Avx2Fma, step: &Step, wm: &[f32], bias: &[f32], xs: &[f32], os: &mut [f32], relu: bool) {
    #[target_feature(enable = "avx2,fma")]
    fn inner(step: &Step, wm: &[f32], bias: &[f32], xs: &[f32], os: &mut [f32], relu: bool) {
        if relu {
            conv_direct_kernel::<true, true, false>(step, wm, bias, xs, os);
        } else {
            conv_direct_kernel::<true, false, false>(step, wm, bias, xs, os);
        }
    }
    // SAFETY: an `Avx2Fma` exists only where the CPU has AVX2 and FMA.
    unsafe { inner(step, wm, bias, xs, os, relu) };
}

/// `FUSED`: multiply-adds fused (every caller: the sums are the same on
/// every CPU); `RELU`: max(0, ·) on the way
/// out; `WIDE`: 32-column blocks where a row has them (else 16, for AVX2).
/// Tiles output rows into blocks of `CB` channels × `NB` columns, whose
/// `CB·NB` accumulators stay in registers over all `cin·k²` taps (6 × 32
/// = 12 AVX-512 vectors: enough independent FMA chains to hide their
/// latency). Columns past the last full block are covered by one block
/// ending at the row's end (it recomputes a few columns); channels past the
/// last full block by one-channel blocks.
#[inline(always)]
fn conv_direct_kernel<const FUSED: bool, const RELU: bool, const WIDE: bool>(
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
                let (nb, at) = if !WIDE && ow >= 16 {
                    // 16 lanes × 6 channels = 12 accumulators of 8 lanes:
                    // AVX2's 16 registers hold them, 32 columns would spill.
                    if left >= 16 {
                        (16, x0)
                    } else {
                        (16, ow - 16)
                    }
                } else if left >= 32 {
                    (32, x0)
                } else if left <= 16 && ow >= 16 {
                    (16, ow - 16)
                } else if ow >= 32 {
                    (32, ow - 32)
                } else if ow >= 16 {
                    // 16 < left < 32 on a row narrower than 32: a block from
                    // here, then one ending at the row's end.
                    (16, x0)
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
                        // Fused: an FMA instruction where the CPU has one
                        // (elsewhere mul_add is libm's exact fmaf).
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
pub(crate) fn conv_backward(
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
    conv_weight_grad_on(Isa::detect(), step, xs, gs, pads, dw);
}

/// [`conv_weight_grad`] on `isa`.
fn conv_weight_grad_on(isa: Isa, step: &Step, xs: &[f32], gs: &[f32], pads: &mut Pads, dw: &mut [f32]) {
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
    weight_grad_on(isa, step, &pads.x, &pads.g, owp, wp, dw);
}

/// The padded weight gradient on `isa` (the same sums on each).
fn weight_grad_on(isa: Isa, step: &Step, xp: &[f32], gp: &[f32], owp: usize, wp: usize, dw: &mut [f32]) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512(cpu) => weight_grad_avx512(cpu, step, xp, gp, owp, wp, dw),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma(cpu) => weight_grad_avx2(cpu, step, xp, gp, owp, wp, dw),
        Isa::Portable => weight_grad_kernel(step, xp, gp, owp, wp, dw),
    }
}

/// [`weight_grad_kernel`] compiled for AVX2 and FMA (the same sums).
#[cfg(target_arch = "x86_64")]
fn weight_grad_avx2(_cpu: Avx2Fma, step: &Step, xp: &[f32], gp: &[f32], owp: usize, wp: usize, dw: &mut [f32]) {
    #[target_feature(enable = "avx2,fma")]
    fn inner(step: &Step, xp: &[f32], gp: &[f32], owp: usize, wp: usize, dw: &mut [f32]) {
        weight_grad_kernel(step, xp, gp, owp, wp, dw);
    }
    // SAFETY: an `Avx2Fma` exists only where the CPU has AVX2 and FMA.
    unsafe { inner(step, xp, gp, owp, wp, dw) };
}

/// The weight gradient with AVX-512 intrinsics: blocks of 6 (or 4, or 1)
/// channels × 2 taps, their 16-lane accumulators in registers over all rows.
#[cfg(target_arch = "x86_64")]
fn weight_grad_avx512(_cpu: Avx512, step: &Step, xp: &[f32], gp: &[f32], owp: usize, wp: usize, dw: &mut [f32]) {
    #[target_feature(enable = "avx512f")]
    fn inner(step: &Step, xp: &[f32], gp: &[f32], owp: usize, wp: usize, dw: &mut [f32]) {
        weight_grad_avx512_body(step, xp, gp, owp, wp, dw);
    }
    // SAFETY: an `Avx512` exists only where the CPU has AVX-512F.
    unsafe { inner(step, xp, gp, owp, wp, dw) };
}

/// [`weight_grad_avx512`]'s loop; its caller has AVX-512F enabled.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn weight_grad_avx512_body(step: &Step, xp: &[f32], gp: &[f32], owp: usize, wp: usize, dw: &mut [f32]) {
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
    use std::arch::x86_64::{_mm512_fmadd_ps, _mm512_loadu_ps, _mm512_setzero_ps, _mm512_storeu_ps};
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
    // The lanes summed left to right, as the portable kernel sums them (a
    // reduction tree would round differently).
    let lanes = |v| {
        let mut l = [0.0_f32; WG_LANES];
        // SAFETY: `l` holds 16 floats.
        unsafe { _mm512_storeu_ps(l.as_mut_ptr(), v) };
        l.iter().sum::<f32>()
    };
    for j in 0..CB {
        dw[(c0 + j) * taps + t] += lanes(a0[j]);
        if two {
            dw[(c0 + j) * taps + t + 1] += lanes(a1[j]);
        }
    }
}

/// The portable weight gradient (CPUs without AVX-512), in the same blocks
/// and sums as [`weight_grad_avx512`]: `CB` channels × 2 neighbouring taps
/// (kx, kx + 1), [`WG_LANES`] fused chains each over all rows, summed left
/// to right once per block. Inlined, so that [`weight_grad_avx2`] compiles
/// it for AVX2 and FMA.
#[inline(always)]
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
                        *a = g.mul_add(*x, *a);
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
pub(crate) fn pool_forward(step: &Step, x: &[f32], out: &mut [f32], argmax: &mut Vec<u32>, threads: usize) {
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

mod adam;
pub(crate) mod heap;
pub(crate) use adam::AdamStep;
pub(crate) mod matmul;
pub(crate) use matmul::{matmul, View};

#[cfg(test)]
mod tests;
