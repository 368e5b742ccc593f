//! The blocked plan `Kernel::Dsp` runs: the same integer results as the
//! layer-by-layer TFLite reference ([`super::kernels`]), computed with fewer
//! instructions.
//!
//! * **Dense**: the input is extended once into 16-bit pairs
//!   ([`simd::Extended`], a partial last group included) and four weight
//!   rows at a time stream past it ([`simd::mac_4x1`]; the last rows, and a
//!   layer of one output, one by one against the input itself,
//!   [`simd::dot_1x1`]).
//! * **Conv2D followed by MaxPool2D(2)** runs fused: for each pooling window
//!   the four pixels' input patches are extended side by side, each filter
//!   meets all four at once ([`simd::max_mac_1x4`]), and only the window's
//!   largest accumulator is requantised. That is exact, not an
//!   approximation: TFLite's requantisation (positive Q31 multiplier,
//!   rounding shifts, zero point, clamp, fused ReLU) is monotone
//!   non-decreasing in the accumulator, so `max(requant(aᵢ)) =
//!   requant(max(aᵢ))`; the bias is added before it in both, and
//!   [`fusable`] admits a layer only when `accumulator + bias` cannot
//!   wrap. Pixels the floor-sized pooling would drop are never computed.
//!
//! A convolution that cannot be fused (no 2×2 pooling after it, a filter
//! whose length is not a multiple of 4, a bias with no headroom, too little
//! spare space) runs as one dense layer per pixel over its gathered patch
//! ([`conv2d`]), then the reference pooling; a dense layer whose input does
//! not fit the work area runs the reference kernel.

use super::kernels::{ConvGeom, Requant};
use super::simd;

/// Words of 16-bit-pair work space in a [`super::Scratch`]: the extended
/// input of a dense layer of up to 2048 inputs, or four interleaved patches
/// of a filter of up to 512 values (k·k·C_in).
pub const WORK_WORDS: usize = 1024;

/// Largest |accumulator| of a dot product of `len` terms: |w| ≤ 128,
/// |x − zp| ≤ 255.
fn max_accumulator(len: usize) -> i64 {
    i64::try_from(len).unwrap_or(i64::MAX).saturating_mul(128 * 255)
}

/// Whether a convolution can run fused with the 2×2 pooling after it:
/// its filter length is a multiple of 4, four extended patches fit the work
/// area and the extended weights `spare_words`, and every bias leaves
/// headroom (accumulator + bias stays inside i32, so taking the maximum
/// before adding the bias is exact).
#[must_use]
pub fn fusable(filter_len: usize, out_channels: usize, bias: &[u8], spare_words: usize) -> bool {
    if filter_len == 0
        || filter_len & 3 != 0
        || filter_len.saturating_mul(2) > WORK_WORDS
        || (filter_len >> 1).saturating_mul(out_channels) > spare_words
    {
        return false;
    }
    let limit = i64::from(i32::MAX).saturating_sub(max_accumulator(filter_len));
    let (words, _) = bias.as_chunks::<4>();
    words.iter().all(|b| i64::from(i32::from_le_bytes(*b)).saturating_abs() <= limit)
}

/// The word-aligned middle of a byte buffer, as words (its unused end lends
/// the blocked plan work space).
#[must_use]
pub fn words(buf: &mut [i8]) -> &mut [u32] {
    #[allow(unsafe_code)]
    // SAFETY: `align_to_mut` only hands out the correctly aligned middle;
    // every bit pattern is a valid u32 and a valid i8, so viewing the bytes
    // as words (and writing them) is sound.
    let (_, mid, _) = unsafe { buf.align_to_mut::<u32>() };
    mid
}

/// Fully connected layer on the blocked kernels. `x` has `in_features`
/// values; `work` holds the extended input (`2·⌈in_features/4⌉` words)
/// and at least 4 words more, or the reference kernel runs (as it does for
/// fewer than 4 inputs).
///
/// The rows' sums go to the rest of the work area a run at a time, then
/// the run is requantised in one pass: each loop keeps its few values in
/// registers. Each channel's requantisation is used once per call, so it
/// is read straight from the blob: a decoded table (the fused convolution's) pays
/// only where a channel meets many pixels.
pub fn dense(
    x: &[i8],
    in_zp: i8,
    in_features: usize,
    weights: &[u8],
    rq: &Requant<'_>,
    work: &mut [u32],
    out: &mut [i8],
) {
    let n = in_features;
    // A lone output meets the input once: nothing to extend.
    if let ([y], Some(c)) = (&mut *out, rq.channels().next()) {
        if let Some(a) = x.get(..n).and_then(|xs| simd::dot_1x1(weights, xs, in_zp)) {
            *y = requant_channel(rq, c, a, if rq.relu { i32::from(rq.out_zp) } else { -128 });
            return;
        }
    }
    let parts = work.split_at_mut_checked(simd::Extended::words_for(n)).and_then(|(e, sums)| {
        let xs = x.get(..n)?;
        let ext = simd::Extended::new(xs, in_zp, e)?;
        let whole = sums.len() & !3;
        Some((xs, ext, sums.get_mut(..whole).filter(|s| !s.is_empty())?))
    });
    let Some((xs, ext, sums)) = parts else {
        super::kernels::dense(x, in_zp, in_features, weights, rq, out);
        return;
    };
    let mut rows = weights;
    let mut first = 0_usize;
    for run in out.chunks_mut(sums.len()) {
        let Some(acc) = sums.get_mut(..run.len()) else { return };
        // Four rows at a time, then one by one.
        let (quads, rest) = acc.as_chunks_mut::<4>();
        for q in quads {
            if !simd::mac_4x1(rows, n, &ext, q) {
                return;
            }
            rows = rows.get(n.saturating_mul(4)..).unwrap_or(&[]);
        }
        for a in rest {
            let (row, next) = rows.split_at(n.min(rows.len()));
            let Some(sum) = simd::dot_1x1(row, xs, in_zp) else { return };
            *a = sum.cast_unsigned();
            rows = next;
        }
        requantise(&from_channel(rq, first), acc, run);
        first = first.saturating_add(run.len());
    }
}

/// The requantisation of channels `k..` of `rq`.
fn from_channel<'a>(rq: &Requant<'a>, k: usize) -> Requant<'a> {
    Requant {
        bias: rq.bias.get(k.saturating_mul(4)..).unwrap_or(&[]),
        multiplier: rq.multiplier.get(k.saturating_mul(4)..).unwrap_or(&[]),
        shift: rq.shift.get(k..).unwrap_or(&[]),
        ..*rq
    }
}

/// A run of sums, one per channel of `rq` in order, requantised into
/// `out`. Not inlined: alone, its loop keeps every value in a register.
#[inline(never)]
fn requantise(rq: &Requant<'_>, sums: &[u32], out: &mut [i8]) {
    let lo = if rq.relu { i32::from(rq.out_zp) } else { -128 };
    for ((y, a), c) in out.iter_mut().zip(sums).zip(rq.channels()) {
        *y = requant_channel(rq, c, a.cast_signed(), lo);
    }
}

/// [`Requant::apply`] for one channel read in place: for shift ≤ 0 (a real
/// multiplier below 1, as a trained layer's are) [`requant_row`]'s
/// arithmetic with the mask computed on the spot, otherwise `apply`.
#[inline(always)]
fn requant_channel(rq: &Requant<'_>, c: super::kernels::Channel, acc_without_bias: i32, lo: i32) -> i8 {
    if c.shift > 0 {
        return rq.apply(c, acc_without_bias);
    }
    // −31 ≤ shift (the blob's check), so the mask is the `min(31)`.
    let e = u32::from(c.shift.unsigned_abs()) & 31;
    let row = [c.bias.cast_unsigned(), c.multiplier.cast_unsigned(), e, 1_u32.wrapping_shl(e).wrapping_sub(1)];
    requant_row(&row, acc_without_bias, rq.out_zp, lo)
}

/// Convolution (valid, stride 1, OHWI weights, HWC activations) fused with
/// the 2×2 max pooling after it, writing the pooled tensor (⌊oh/2⌋ ×
/// ⌊ow/2⌋ × out_channels) at the start of `dst`. The rest of `dst` holds
/// the filters' extended weights and the requantisation table. Returns
/// `false`, writing nothing, when [`fusable`] refuses the layer (the
/// caller then runs the convolution and the pooling apart).
pub fn conv_pool2(
    x: &[i8],
    in_zp: i8,
    g: &ConvGeom,
    weights: &[u8],
    rq: &Requant<'_>,
    work: &mut [u32],
    dst: &mut [i8],
) -> bool {
    let (input, k) = (g.input, g.kernel);
    let oh = input.h.saturating_sub(k).saturating_add(1);
    let ow = input.w.saturating_sub(k).saturating_add(1);
    let (ph, pw) = (oh >> 1, ow >> 1);
    let row_len = k.saturating_mul(input.c);
    let filter_len = row_len.saturating_mul(k);
    let groups = filter_len >> 2;
    let off = simd::offset2(in_zp);
    let pooled = ph.saturating_mul(pw).saturating_mul(g.out_channels);
    let Some((out, rest)) = dst.split_at_mut_checked(pooled) else { return false };
    let spare = words(rest);
    if !fusable(filter_len, g.out_channels, rq.bias, spare.len()) {
        return false;
    }
    let Some(work) = work.get_mut(..groups.saturating_mul(8)) else { return false };
    // Weights extended once per layer into the spare words: each meets
    // every pooling window.
    let wlen = groups.saturating_mul(2);
    let (wspace, spare) = spare.split_at_mut(wlen.saturating_mul(g.out_channels).min(spare.len()));
    let Some(wext) = wspace.get_mut(..wlen.saturating_mul(g.out_channels)) else { return false };
    simd::extend_weights(weights, wext);
    let wext = &*wext;
    let table = requant_table(rq, spare);
    let stride = input.w.saturating_mul(input.c);
    let c_in = input.c;
    let max_base = (ph.saturating_sub(1).saturating_mul(2).saturating_mul(input.w))
        .saturating_add(pw.saturating_sub(1).saturating_mul(2))
        .saturating_mul(c_in);
    let gather = simd::WindowGather::new(x.len(), stride, c_in, k, row_len, max_base, in_zp);
    let mut patch = [0_i8; super::kernels::MAX_PATCH];
    let mut windows = out.chunks_exact_mut(g.out_channels.max(1));
    let (row_step, col_step) = (stride.wrapping_shl(1), c_in.wrapping_shl(1));
    let mut row_base = 0_usize;
    for _ in 0..ph {
        let mut base = row_base;
        for _ in 0..pw {
            if !gather.is_some_and(|gt| gt.window(x, base, work)) {
                // Other row shapes: gather each pixel's patch, then extend it.
                for (p, st) in [0, c_in, stride, stride.saturating_add(c_in)].into_iter().enumerate() {
                    let start = base.saturating_add(st);
                    for (ky, dst) in patch.chunks_exact_mut(row_len.max(1)).take(k).enumerate() {
                        let s = start.saturating_add(ky.saturating_mul(stride));
                        copy(x.get(s..s.saturating_add(row_len)).unwrap_or(&[]), dst);
                    }
                    let slot = work.get_mut(p.saturating_mul(2)..).unwrap_or(&mut []);
                    simd::extend(patch.get(..filter_len).unwrap_or(&[]), off, slot, 8);
                }
            }
            base = base.wrapping_add(col_step);
            let Some(px) = windows.next() else { return true };
            if let Some(table) = table {
                let lo = if rq.relu { i32::from(rq.out_zp) } else { -128 };
                for ((w, y), t) in wext.chunks_exact(wlen.max(1)).zip(px.iter_mut()).zip(table.as_chunks::<4>().0) {
                    *y = requant_row(t, simd::max_mac_1x4(w, work, groups), rq.out_zp, lo);
                }
            } else {
                for ((w, y), c) in wext.chunks_exact(wlen.max(1)).zip(px.iter_mut()).zip(rq.channels()) {
                    *y = rq.apply(c, simd::max_mac_1x4(w, work, groups));
                }
            }
        }
        row_base = row_base.wrapping_add(row_step);
    }
    true
}

/// Decodes a layer's requantisation into `dst` once, 4 words per channel
/// (bias, multiplier, right shift e, 2^e − 1), when every shift is ≤ 0 (a
/// real multiplier below 1, as a trained layer's are) and it fits; `None`
/// otherwise, and [`Requant::apply`] runs.
fn requant_table<'d>(rq: &Requant<'_>, dst: &'d mut [u32]) -> Option<&'d [u32]> {
    let n = rq.shift.len();
    let dst = dst.get_mut(..n.checked_mul(4)?)?;
    for (c, d) in rq.channels().zip(dst.chunks_exact_mut(4)) {
        if c.shift > 0 {
            return None;
        }
        let e = u32::from(c.shift.unsigned_abs()).min(31);
        if let [b, m, s, k] = d {
            *b = c.bias.cast_unsigned();
            *m = c.multiplier.cast_unsigned();
            *s = e;
            *k = 1_u32.wrapping_shl(e).wrapping_sub(1);
        }
    }
    Some(dst)
}

/// [`Requant::apply`] from a [`requant_table`] row: TFLite's
/// `MultiplyByQuantizedMultiplier` for shift ≤ 0 ([`super::quant::requantize`]
/// with the mask precomputed), the zero point, the clamp.
#[inline(always)]
fn requant_row(t: &[u32; 4], acc_without_bias: i32, out_zp: i8, lo: i32) -> i8 {
    let [b, m, e, mask] = *t;
    let acc = acc_without_bias.wrapping_add(b.cast_signed());
    #[allow(clippy::cast_possible_truncation)] // |acc·m + 2^30| < 2^62: fits after the shift
    let high = (i64::from(acc).wrapping_mul(i64::from(m.cast_signed())).wrapping_add(1 << 30) >> 31) as i32;
    let mask = mask.cast_signed();
    let threshold = (mask >> 1).wrapping_add(i32::from(high < 0));
    let q = high.wrapping_shr(e).wrapping_add(i32::from((high & mask) > threshold));
    // The int8 clamp first (one SSAT), then the fused ReLU's floor.
    i8::try_from(q.saturating_add(i32::from(out_zp)).clamp(-128, 127).max(lo)).unwrap_or(0)
}

/// Copies `src` into `dst` a word at a time (rows of a patch are short and
/// at any offset).
#[inline]
fn copy(src: &[i8], dst: &mut [i8]) {
    let (s4, st) = src.as_chunks::<4>();
    let (d4, dt) = dst.as_chunks_mut::<4>();
    for (d, s) in d4.iter_mut().zip(s4) {
        *d = *s;
    }
    for (d, s) in dt.iter_mut().zip(st) {
        *d = *s;
    }
}

/// Convolution without a pooling layer after it: each pixel's patch is one
/// dense layer over the patch ([`dense`]).
pub fn conv2d(x: &[i8], in_zp: i8, g: &ConvGeom, weights: &[u8], rq: &Requant<'_>, work: &mut [u32], out: &mut [i8]) {
    let (input, k) = (g.input, g.kernel);
    let oh = input.h.saturating_sub(k).saturating_add(1);
    let ow = input.w.saturating_sub(k).saturating_add(1);
    let row_len = k.saturating_mul(input.c);
    let filter_len = row_len.saturating_mul(k);
    let mut patch = [0_i8; super::kernels::MAX_PATCH];
    let Some(patch) = patch.get_mut(..filter_len) else { return };
    let mut pixels = out.chunks_exact_mut(g.out_channels.max(1));
    for oy in 0..oh {
        for ox in 0..ow {
            for (ky, dst) in patch.chunks_exact_mut(row_len.max(1)).enumerate() {
                let start = (oy.saturating_add(ky).saturating_mul(input.w).saturating_add(ox)).saturating_mul(input.c);
                copy(x.get(start..start.saturating_add(row_len)).unwrap_or(&[]), dst);
            }
            if let Some(px) = pixels.next() {
                dense(patch, in_zp, filter_len, weights, rq, work, px);
            }
        }
    }
}
