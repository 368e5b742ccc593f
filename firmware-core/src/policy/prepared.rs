//! The prepared plan: a dense network's weights extended once into RAM, so
//! that each decision spends its instructions on multiply-accumulates.
//!
//! [`super::Policy::prepare`] lends a [`super::Scratch`] to a
//! [`Prepared`](super::Prepared): the int8 weights of every dense layer are sign-extended
//! into 16-bit pairs in the part of the first activation buffer that the
//! network's tensors leave unused, interleaved with what each pair of output
//! rows needs. A decision then costs, per pair of rows and group of 8
//! inputs, one `LDM` of the input, two of the weights and eight `SMLAD`s
//! (11 instructions for 16 MACs), and per output row 5 instructions of
//! requantisation (two `SMLAL`s, a shift, an `SSAT`) and its share of a
//! store. The blocked plan of [`super::fast`] extends int8 weights
//! on the fly instead (two `SXTB16` per word), as it must for the paper CNN,
//! whose weights do not fit the RAM.
//!
//! ## What changes, exactly
//!
//! Nothing in the results: every output equals the TFLite reference
//! ([`super::kernels`]) bit for bit. Three rewrites of the arithmetic make
//! that cheap:
//!
//! * **Zero points folded into the bias.** A layer's input is stored as the
//!   int8 values themselves (no `− zp`), and the bias becomes
//!   `b − zp_in·Σᵢ wᵢ` (wrapping, as the accumulator is): the same i32
//!   accumulator, so each layer's requantisation can write the next layer's
//!   16-bit input directly.
//! * **One 64-bit multiply-add for TFLite's two roundings.** With
//!   `e = −shift ≥ 1`, `x = ⌊(acc·m + 2³⁰)/2³¹⌋` (gemmlowp's
//!   `SaturatingRoundingDoublingHighMul`, see [`super::quant`]) and
//!   `RoundingDivideByPOT(x, e) + zp = ⌊(x + 2^(e−1) − [x < 0] + zp·2^e)/2^e⌋`,
//!   the nested floors merge into
//!   `⌊(acc·m + K − [acc < 0]·2³¹) / 2^(31+e)⌋` with the per-channel constant
//!   `K = 2³⁰ + (2^(e−1) + zp·2^e)·2³¹`: two `SMLAL`s onto `K` (`acc·m`,
//!   and `[acc < 0]·(−2³¹)`) and an arithmetic shift of the high word by
//!   `e − 1`. (`[x < 0] = [acc < 0]`
//!   because `m ≥ 2³⁰`; where they differ, `acc = −1` with `m = 2³⁰` or
//!   `m = 0`, `x = 0` and both give `zp`.) The sum stays inside i64 for
//!   `e ≤ 23`.
//! * **ReLU by the int8 clamp.** A fused ReLU clamps at the output zero
//!   point; the plan takes ReLU layers whose zero point is −128 (what a
//!   calibrated ReLU output gets), where `SSAT` already is that clamp.
//!
//! A network the plan cannot take (a convolution or pooling, a table between
//! dense layers, a shift outside −23..=−1, a ReLU with another zero point,
//! a layer wider than 1024, or too little unused scratch) runs the blocked
//! plan unchanged; [`Prepared::is_prepared`](super::Prepared::is_prepared) says which.
//!
//! ## The weight stream
//!
//! Per layer, `in4 = ⌈in/4⌉` groups of four inputs: a leading group of four
//! when `in4` is odd (`tail`), then `g8 = ⌊in4/2⌋` groups of eight. The
//! input is `2·in4` words, word `k` = (x₂ₖ, x₂ₖ₊₁) (low halfword first),
//! zero-padded. Per pair of rows (r₀, r₁ = r₀ + 1, a row of zero weights
//! when the layer has an odd count), in the order the kernel reads it:
//!
//! | words | what |
//! |---|---|
//! | 2 | the folded biases of r₀, r₁ |
//! | 4 if `tail` | r₀'s first two words of weight pairs, then r₁'s |
//! | 8 per group of eight | r₀'s four words, then r₁'s |
//! | 8 | r₀: `K` low, `K` high, `m`, `e − 1`; then r₁'s |
//!
//! An action head after the last dense layer ([`Layer::Head`]) follows
//! the streams: its bias with the zero point folded in, then ⌈in/2⌉ words
//! of weight pairs, one `SMLAD` each against the input words.
#![cfg_attr(hugdrl_dsp, allow(unsafe_code))]

use super::format::{Layer, MAX_LAYERS};
use super::kernels::Requant;
use super::{fast, Checked, Inference, InputError};

/// Words of one input buffer of the plan (half the work area): layers of
/// up to 1024 inputs and outputs.
const X_WORDS: usize = fast::WORK_WORDS >> 1;

/// Largest shift magnitude `e` the merged rounding takes: `|acc·m| < 2⁶²`
/// and `|K| < 2^(39+e)` keep the 64-bit sum exact for `e ≤ 23`.
const MAX_E: u32 = 23;

/// One dense layer of the plan.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Step {
    /// First word of the layer's stream in the prepared region.
    start: usize,
    /// Words of the stream (pairs × words per pair).
    len: usize,
    /// `g8 << 1 | tail`, as the kernel takes it.
    ncode: usize,
}

/// A prepared network: where its layers' streams lie in the region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Plan {
    steps: [Step; MAX_LAYERS],
    count: usize,
    /// Index of the first layer after the last dense one (tables only).
    after: usize,
    /// The network ends in a [`Layer::Head`]: every dense step extends its
    /// output for the next, and the head's sum is taken from the last.
    head: bool,
    /// Where the head's words start: its bias with the input's zero point
    /// folded in (`b − zp·Σw`), then its weights as 16-bit pairs (one word
    /// per input word, a zero high half past an odd count).
    head_at: usize,
    /// Input normalisation: `2·inputs` words (offset, scale as f32 bits) at
    /// the region's start.
    norm_words: usize,
    /// Twice the inverse input scale: `(x − o)·s·inv2` is exactly twice the
    /// reference's `(x − o)·s·inv` wherever that matters (a power-of-two
    /// factor commutes with rounding; where either product leaves the
    /// normal range, both quantise to the same value), so it feeds
    /// [`super::quantize_doubled`] directly.
    inv2: f32,
}

/// Words per pair of rows of a layer with `ncode`.
const fn pair_words(ncode: usize) -> usize {
    let tail = ncode & 1;
    let g8 = ncode >> 1;
    // 2 + 4·tail + 8·g8 + 8; ncode < 2^11 (in ≤ 1024), no overflow.
    g8.wrapping_mul(8).wrapping_add(tail.wrapping_mul(4)).wrapping_add(10)
}

/// Words of a layer's input, all of which each pair of rows reads: 2·in4
/// (`ncode` is in4).
const fn input_words(ncode: usize) -> usize {
    ncode.wrapping_mul(2)
}

/// 16-bit pair word (low halfword first).
#[inline(always)]
fn pair(lo: i16, hi: i16) -> u32 {
    u32::from(lo.cast_unsigned()) | (u32::from(hi.cast_unsigned()) << 16)
}

/// The int8 weight of row `r`, input `i` (0 past the row or the layer).
#[inline]
fn weight(weights: &[u8], in_features: usize, r: usize, i: usize) -> i16 {
    if i >= in_features {
        return 0;
    }
    weights.get(r.saturating_mul(in_features).saturating_add(i)).map_or(0, |&w| i16::from(w.cast_signed()))
}

/// The requantisation words of one channel (`K` low, `K` high, `m`,
/// `e − 1`), or `None` where the merged rounding does not apply.
fn channel_words(multiplier: i32, shift: i8, zp: i8) -> Option<[u32; 4]> {
    let e = u32::from(shift.unsigned_abs());
    if shift >= 0 || e > MAX_E {
        return None;
    }
    let e1 = e.wrapping_sub(1);
    // K = 2^30 + (2^(e−1) + zp·2^e)·2^31; |K| < 2^(39+e) ≤ 2^62.
    let c = (1_i64 << e1).wrapping_add(i64::from(zp).wrapping_shl(e));
    let k = (1_i64 << 30).wrapping_add(c.wrapping_shl(31));
    let k = k.cast_unsigned();
    #[allow(clippy::cast_possible_truncation)] // the two halves of K
    Some([k as u32, (k >> 32) as u32, multiplier.cast_unsigned(), e1])
}

/// The merged requantisation (the kernel's epilogue, in Rust): the int8
/// output of `acc` for one channel's words.
#[cfg_attr(hugdrl_dsp, allow(dead_code))] // on ARMv7E-M the kernels do it
#[inline]
fn requant(acc: i32, t: &[u32; 4]) -> i16 {
    let [klo, khi, m, e1] = *t;
    let k = (i64::from(khi.cast_signed()) << 32) | i64::from(klo);
    // K − [acc < 0]·2^31 + acc·m, then the high word shifted by e − 1.
    let z = k
        .wrapping_add(i64::from(acc >> 31).wrapping_shl(31))
        .wrapping_add(i64::from(acc).wrapping_mul(i64::from(m.cast_signed())));
    #[allow(clippy::cast_possible_truncation)] // the high word
    let hi = (z >> 32) as i32;
    let y = hi >> (e1 & 31);
    #[allow(clippy::cast_possible_truncation)] // clamped to int8
    let q = y.clamp(-128, 127) as i16;
    q
}

/// Writes one dense layer's stream into `dst` (exactly `pairs·pair_words`
/// words); `None` where a channel does not fit the plan.
fn write_stream(
    weights: &[u8],
    in_features: usize,
    out_features: usize,
    rq: &Requant<'_>,
    in_zp: i8,
    ncode: usize,
    dst: &mut [u32],
) -> Option<()> {
    let tail = ncode & 1;
    let mut channels = rq.channels();
    let mut words = dst.iter_mut();
    let mut put = |v: u32| words.next().map(|w| *w = v);
    let mut r0 = 0_usize;
    while r0 < out_features {
        let r1 = r0.saturating_add(1);
        let rows = [r0, r1];
        let mut table = [[0_u32; 4]; 2];
        for (t, &r) in table.iter_mut().zip(&rows) {
            if r >= out_features {
                // The odd count's phantom row: zero weights, bias 0, m = 0.
                put(0)?;
                continue;
            }
            let c = channels.next()?;
            let sum =
                (0..in_features).fold(0_i32, |s, i| s.wrapping_add(i32::from(weight(weights, in_features, r, i))));
            put(c.bias.wrapping_sub(i32::from(in_zp).wrapping_mul(sum)).cast_unsigned())?;
            *t = channel_words(c.multiplier, c.shift, rq.out_zp)?;
        }
        let w = |r: usize, k: usize| -> u32 {
            if r >= out_features {
                return 0;
            }
            let i = k.saturating_mul(2);
            pair(weight(weights, in_features, r, i), weight(weights, in_features, r, i.saturating_add(1)))
        };
        // Word index k of the input (2·in4 words in all).
        let mut k = 0_usize;
        if tail == 1 {
            for &r in &rows {
                put(w(r, 0))?;
                put(w(r, 1))?;
            }
            k = 2;
        }
        while k < input_words(ncode) {
            for &r in &rows {
                for j in 0..4 {
                    put(w(r, k.saturating_add(j)))?;
                }
            }
            k = k.saturating_add(4);
        }
        for t in &table {
            for &v in t {
                put(v)?;
            }
        }
        r0 = r0.saturating_add(2);
    }
    Some(())
}

/// Builds the plan into `region` (the unused part of the scratch), or
/// `None` where the network or the space does not allow it.
pub(super) fn prepare(c: &Checked<'_>, region: &mut [u32]) -> Option<Plan> {
    let n_in = c.input_len();
    let norm_words = n_in.checked_mul(2)?;
    let inp = &c.model.input;
    {
        let norm = region.get_mut(..norm_words)?;
        let (offs, _) = inp.norm_offset.as_chunks::<4>();
        let (scales, _) = inp.norm_scale.as_chunks::<4>();
        for (i, d) in norm.chunks_exact_mut(2).enumerate() {
            // No normalisation arrays: (x − 0)·1 = x exactly.
            let o = offs.get(i).map_or(0.0, |b| f32::from_le_bytes(*b));
            let s = scales.get(i).map_or(1.0, |b| f32::from_le_bytes(*b));
            if let [a, b] = d {
                *a = o.to_bits();
                *b = s.to_bits();
            }
        }
    }
    let inv2 = c.inv_in_scale * 2.0;
    if !inv2.is_finite() {
        return None;
    }
    let mut plan =
        Plan { steps: [Step::default(); MAX_LAYERS], count: 0, after: 0, head: false, head_at: 0, norm_words, inv2 };
    let mut cursor = norm_words;
    let mut width = n_in;
    let mut seen_table = false;
    for (index, layer) in c.model.layers.iter().enumerate() {
        match *layer {
            Layer::Dense { in_features, out_features, weights, bias, multiplier, shift, output, relu } => {
                // A table between dense layers does not fit the plan.
                if seen_table {
                    return None;
                }
                let (i, o) = (usize::from(in_features), usize::from(out_features));
                if i != width || relu && output.zero_point != -128 {
                    return None;
                }
                // g8 << 1 | tail is in4 itself.
                let ncode = i.div_ceil(4);
                if input_words(ncode) > X_WORDS || o.div_ceil(2) > X_WORDS {
                    return None;
                }
                let len = o.div_ceil(2).checked_mul(pair_words(ncode))?;
                let end = cursor.checked_add(len)?;
                let rq = Requant { bias, multiplier, shift, out_zp: output.zero_point, relu };
                let in_zp = c.zps.get(index).copied().unwrap_or(0);
                write_stream(weights, i, o, &rq, in_zp, ncode, region.get_mut(cursor..end)?)?;
                let step = plan.steps.get_mut(plan.count)?;
                *step = Step { start: cursor, len, ncode };
                plan.count = plan.count.saturating_add(1);
                plan.after = index.saturating_add(1);
                cursor = end;
                width = o;
            }
            Layer::Flatten => {}
            Layer::Lut { .. } => seen_table = true,
            Layer::Head { weights, bias, .. } => {
                let i = weights.len();
                if seen_table || i != width {
                    return None;
                }
                let end = cursor.checked_add(i.div_ceil(2))?.checked_add(1)?;
                let words = region.get_mut(cursor..end)?;
                let zp = i32::from(c.zps.get(index).copied().unwrap_or(0));
                let sum_w = weights.iter().fold(0_i32, |a, &w| a.wrapping_add(i32::from(w.cast_signed())));
                let (first, rest) = words.split_first_mut()?;
                *first = bias.wrapping_sub(zp.wrapping_mul(sum_w)).cast_unsigned();
                for (k, d) in rest.iter_mut().enumerate() {
                    let at = k.wrapping_mul(2);
                    *d = pair(weight(weights, i, 0, at), weight(weights, i, 0, at.wrapping_add(1)));
                }
                plan.head = true;
                plan.head_at = cursor;
                cursor = end;
                width = 1;
            }
            Layer::Conv2d { .. } | Layer::MaxPool2d { .. } => return None,
        }
    }
    // The network ends in one value: the last dense layer has one row, or
    // the head follows it.
    (plan.count > 0 && width == 1).then_some(plan)
}

/// Sums and requantises the pairs of rows in `stream` against `x`, each
/// pair's two int8 outputs to `emit` (the portable model of the kernels,
/// and what runs off ARMv7E-M).
#[cfg(not(hugdrl_dsp))]
fn pairs(stream: &[u32], x: &[u32], ncode: usize, mut emit: impl FnMut(i16, i16)) {
    let smlad = |w: u32, x: u32, acc: i32| -> i32 {
        #[allow(clippy::cast_possible_truncation)] // halfwords
        let (wl, wh, xl, xh) = (w as i16, (w >> 16) as i16, x as i16, (x >> 16) as i16);
        acc.wrapping_add(i32::from(wl).wrapping_mul(i32::from(xl)))
            .wrapping_add(i32::from(wh).wrapping_mul(i32::from(xh)))
    };
    let tail = ncode & 1;
    let g8 = ncode >> 1;
    for p in stream.chunks_exact(pair_words(ncode)) {
        let mut ws = p.iter().copied();
        let mut xs = x.iter().copied();
        let mut a = [ws.next().unwrap_or(0).cast_signed(), ws.next().unwrap_or(0).cast_signed()];
        let groups = [(tail, 2_usize), (g8, 4)];
        for (count, width) in groups {
            for _ in 0..count {
                let mut xg = [0_u32; 4];
                for v in xg.iter_mut().take(width) {
                    *v = xs.next().unwrap_or(0);
                }
                for acc in &mut a {
                    for &xv in xg.iter().take(width) {
                        *acc = smlad(ws.next().unwrap_or(0), xv, *acc);
                    }
                }
            }
        }
        let mut t = [[0_u32; 4]; 2];
        for row in &mut t {
            for v in row.iter_mut() {
                *v = ws.next().unwrap_or(0);
            }
        }
        let [a0, a1] = a;
        let [t0, t1] = &t;
        emit(requant(a0, t0), requant(a1, t1));
    }
}

/// A layer's outputs as the next layer's input words (one per pair).
fn dense_ext(stream: &[u32], x: &[u32], ncode: usize, out: &mut [u32]) {
    let pw = pair_words(ncode);
    let n = (stream.len().checked_div(pw).unwrap_or(0)).min(out.len());
    let x_need = input_words(ncode);
    let (Some(stream), Some(out)) = (stream.get(..n.wrapping_mul(pw)), out.get_mut(..n)) else { return };
    if n == 0 || x.len() < x_need {
        return;
    }
    #[cfg(hugdrl_dsp)]
    {
        // SAFETY: `stream` holds n whole pairs (read up to its end), `x` the
        // x_need words each pair reads (word-aligned u32s, as LDM/LDRD
        // need), `out` n words; every callee-saved register is restored.
        unsafe {
            let end = stream.as_ptr().add(stream.len());
            kernel(ncode, false)(stream.as_ptr(), end, x.as_ptr(), ncode >> 2, out.as_mut_ptr().cast());
        }
    }
    #[cfg(not(hugdrl_dsp))]
    {
        let mut o = out.iter_mut();
        pairs(stream, x, ncode, |y0, y1| {
            if let Some(d) = o.next() {
                *d = pair(y0, y1);
            }
        });
    }
}

/// The last dense layer's single pair: its first row's int8 output.
fn dense_last(stream: &[u32], x: &[u32], ncode: usize) -> i8 {
    let pw = pair_words(ncode);
    let x_need = input_words(ncode);
    let Some(stream) = stream.get(..pw) else { return 0 };
    if x.len() < x_need {
        return 0;
    }
    let mut out = [0_i8; 2];
    #[cfg(hugdrl_dsp)]
    {
        // SAFETY: as in `dense_ext`, one pair; writes the two bytes of `out`.
        unsafe {
            let end = stream.as_ptr().add(pw);
            kernel(ncode, true)(stream.as_ptr(), end, x.as_ptr(), ncode >> 2, out.as_mut_ptr().cast());
        }
    }
    #[cfg(not(hugdrl_dsp))]
    {
        #[allow(clippy::cast_possible_truncation)] // int8 already
        pairs(stream, x, ncode, |y0, y1| out = [y0 as i8, y1 as i8]);
    }
    out.first().copied().unwrap_or(0)
}

/// Normalises and quantises the observation into the first layer's input
/// words (int8 values as halfwords, zero-padded to `x.len()`), exactly as
/// [`Checked::quantize_input`] does. Non-finite inputs are found without a
/// branch per value: a non-finite input makes its scaled value non-finite,
/// and `Σ v·0` is NaN exactly when some `v` is; only then are the inputs
/// searched for the first one.
fn quantize(c: &Checked<'_>, norm: &[u32], inv2: f32, input: &[f32], x: &mut [u32]) -> Result<(), InputError> {
    let n = c.input_len();
    if input.len() != n {
        return Err(InputError::Length { expected: n, found: input.len() });
    }
    let zp = i32::from(c.model.input.quant.zero_point);
    let (ins, odd) = input.as_chunks::<2>();
    let (norms, odd_norm) = norm.get(..n.wrapping_mul(2)).unwrap_or(&[]).as_chunks::<4>();
    let scaled = |x: f32, o: u32, s: u32| (x - f32::from_bits(o)) * f32::from_bits(s) * inv2;
    let q = |v2: f32| i16::from(super::quantize_doubled(v2, zp));
    let mut poison = 0.0_f32;
    let mut words = x.iter_mut();
    for (&[x0, x1], &[o0, s0, o1, s1]) in ins.iter().zip(norms) {
        let (v0, v1) = (scaled(x0, o0, s0), scaled(x1, o1, s1));
        poison += v0 * 0.0;
        poison += v1 * 0.0;
        if let Some(w) = words.next() {
            *w = pair(q(v0), q(v1));
        }
    }
    if let (Some(&x0), &[o0, s0]) = (odd.first(), odd_norm) {
        let v0 = scaled(x0, o0, s0);
        poison += v0 * 0.0;
        if let Some(w) = words.next() {
            *w = pair(q(v0), 0);
        }
    }
    for w in words {
        *w = 0;
    }
    if poison.is_nan() {
        if let Some(index) = input.iter().position(|v| !v.is_finite()) {
            return Err(InputError::NonFinite { index });
        }
    }
    Ok(())
}

/// One decision on the prepared plan.
pub(super) fn run(
    c: &Checked<'_>,
    plan: &Plan,
    region: &[u32],
    work: &mut [u32],
    input: &[f32],
) -> Result<Inference, InputError> {
    let (mut xa, rest) = work.split_at_mut(X_WORDS.min(work.len()));
    let mut xb = rest.get_mut(..X_WORDS).unwrap_or(&mut []);
    let first = plan.steps.first().copied().unwrap_or_default();
    quantize(
        c,
        region.get(..plan.norm_words).unwrap_or(&[]),
        plan.inv2,
        input,
        xa.get_mut(..input_words(first.ncode)).unwrap_or(&mut []),
    )?;
    let mut q = 0_i8;
    let last = if plan.head { usize::MAX } else { plan.count.saturating_sub(1) };
    for (i, s) in plan.steps.iter().take(plan.count).enumerate() {
        let stream = region.get(s.start..s.start.saturating_add(s.len)).unwrap_or(&[]);
        if i == last {
            q = dense_last(stream, xa, s.ncode);
        } else {
            dense_ext(stream, xa, s.ncode, xb);
            core::mem::swap(&mut xa, &mut xb);
        }
    }
    for layer in c.model.layers.iter().skip(plan.after) {
        match *layer {
            Layer::Lut { table, .. } => {
                q = table.get(usize::from(q.cast_unsigned() ^ 0x80)).copied().unwrap_or(0).cast_signed();
            }
            Layer::Head { weights, .. } => {
                let n = weights.len().div_ceil(2);
                let words = region.get(plan.head_at..plan.head_at.saturating_add(n).saturating_add(1)).unwrap_or(&[]);
                return Ok(c.finish(head_sum(words, xa)));
            }
            _ => {}
        }
    }
    Ok(c.finish(i32::from(q)))
}

/// The head's sum from its prepared words (the folded bias, then weight
/// pairs) and its input words: one `SMLAD` per pair of inputs, the same
/// integer as [`super::kernels::head`].
fn head_sum(words: &[u32], x: &[u32]) -> i32 {
    let Some((&bias, w)) = words.split_first() else { return 0 };
    w.iter().zip(x).fold(bias.cast_signed(), |acc, (&w, &x)| super::simd::smlad(w, x, acc))
}

// The kernels: AAPCS functions with every general register (r4–r11 saved),
// one per (leading group of four, odd group of eight, output kind):
//   void hugdrl_dense_<t><o>_<kind>(const u32 *w, const u32 *w_end,
//                                   const u32 *x, usize iters, void *out)
// `iters` pairs of groups of eight; `ext` writes one word per pair of rows
// (the next layer's input), `q8` two int8 bytes. Registers: r0 the stream,
// r1 the input, r2 the loop count, r3 the output, r4/r5 the two rows' sums,
// r6–r9 input words, r10–r12/lr weight words. The frame holds (x, iters,
// w_end) at sp, sp+4, sp+8. Per pair of rows and group of eight: 11
// instructions for 16 MACs; per pair of outputs 12 instructions of
// requantisation (the table's LDM, the −2³¹ constant, and per output two
// SMLALs, acc·m and [acc < 0]·(−2³¹), a shift and an SSAT), then the store.
#[cfg(hugdrl_dsp)]
core::arch::global_asm!(
    ".syntax unified",
    ".thumb",
    ".macro hugdrl_dense_group8",
    "    ldm r1!, {{r6, r7, r8, r9}}",
    "    ldm r0!, {{r10, r11, r12, lr}}",
    "    smlad r4, r10, r6, r4",
    "    smlad r4, r11, r7, r4",
    "    smlad r4, r12, r8, r4",
    "    smlad r4, lr, r9, r4",
    "    ldm r0!, {{r10, r11, r12, lr}}",
    "    smlad r5, r10, r6, r5",
    "    smlad r5, r11, r7, r5",
    "    smlad r5, r12, r8, r5",
    "    smlad r5, lr, r9, r5",
    ".endm",
    ".macro hugdrl_dense_fn name, tail, odd, q8",
    ".section .text.\\name,\"ax\",%progbits",
    ".global \\name",
    ".type \\name,%function",
    ".thumb_func",
    ".p2align 2",
    "\\name:",
    "    push {{r4-r11, lr}}",
    "    sub sp, #12",
    "    strd r2, r3, [sp]",
    "    str r1, [sp, #8]",
    "    ldr r3, [sp, #48]",
    "1:",
    "    ldrd r1, r2, [sp]",
    "    ldm r0!, {{r4, r5}}",
    ".if \\tail",
    "    ldrd r6, r7, [r1], #8",
    "    ldm r0!, {{r10, r11, r12, lr}}",
    "    smlad r4, r10, r6, r4",
    "    smlad r4, r11, r7, r4",
    "    smlad r5, r12, r6, r5",
    "    smlad r5, lr, r7, r5",
    ".endif",
    ".if \\odd",
    "    hugdrl_dense_group8",
    ".endif",
    "    cbz r2, 5f",
    "4:",
    "    hugdrl_dense_group8",
    "    hugdrl_dense_group8",
    "    subs r2, r2, #1",
    "    bne 4b",
    "5:",
    "    ldm r0!, {{r1, r2, r6, r7, r8, r9, r10, r11}}",
    "    mov r12, #0x80000000",
    "    lsr lr, r4, #31",
    "    smlal r1, r2, lr, r12",
    "    smlal r1, r2, r4, r6",
    "    asr r2, r2, r7",
    "    ssat r2, #8, r2",
    "    lsr lr, r5, #31",
    "    smlal r8, r9, lr, r12",
    "    smlal r8, r9, r5, r10",
    "    asr r9, r9, r11",
    "    ssat r9, #8, r9",
    ".if \\q8",
    "    strb r2, [r3], #1",
    "    strb r9, [r3], #1",
    ".else",
    "    pkhbt r2, r2, r9, lsl #16",
    "    str r2, [r3], #4",
    ".endif",
    "    ldr r1, [sp, #8]",
    "    cmp r0, r1",
    "    bne 1b",
    "    add sp, #12",
    "    pop {{r4-r11, pc}}",
    ".size \\name, . - \\name",
    ".endm",
    "hugdrl_dense_fn hugdrl_dense_00_ext, 0, 0, 0",
    "hugdrl_dense_fn hugdrl_dense_01_ext, 0, 1, 0",
    "hugdrl_dense_fn hugdrl_dense_10_ext, 1, 0, 0",
    "hugdrl_dense_fn hugdrl_dense_11_ext, 1, 1, 0",
    "hugdrl_dense_fn hugdrl_dense_00_q8, 0, 0, 1",
    "hugdrl_dense_fn hugdrl_dense_01_q8, 0, 1, 1",
    "hugdrl_dense_fn hugdrl_dense_10_q8, 1, 0, 1",
    "hugdrl_dense_fn hugdrl_dense_11_q8, 1, 1, 1",
    ".purgem hugdrl_dense_fn",
    ".purgem hugdrl_dense_group8",
    ".text",
);

#[cfg(hugdrl_dsp)]
type DenseKernel = unsafe extern "C" fn(*const u32, *const u32, *const u32, usize, *mut u8);

#[cfg(hugdrl_dsp)]
unsafe extern "C" {
    fn hugdrl_dense_00_ext(w: *const u32, w_end: *const u32, x: *const u32, iters: usize, out: *mut u8);
    fn hugdrl_dense_01_ext(w: *const u32, w_end: *const u32, x: *const u32, iters: usize, out: *mut u8);
    fn hugdrl_dense_10_ext(w: *const u32, w_end: *const u32, x: *const u32, iters: usize, out: *mut u8);
    fn hugdrl_dense_11_ext(w: *const u32, w_end: *const u32, x: *const u32, iters: usize, out: *mut u8);
    fn hugdrl_dense_00_q8(w: *const u32, w_end: *const u32, x: *const u32, iters: usize, out: *mut u8);
    fn hugdrl_dense_01_q8(w: *const u32, w_end: *const u32, x: *const u32, iters: usize, out: *mut u8);
    fn hugdrl_dense_10_q8(w: *const u32, w_end: *const u32, x: *const u32, iters: usize, out: *mut u8);
    fn hugdrl_dense_11_q8(w: *const u32, w_end: *const u32, x: *const u32, iters: usize, out: *mut u8);
}

/// The kernel for a layer's `ncode` (`in4`) and output kind.
#[cfg(hugdrl_dsp)]
fn kernel(ncode: usize, q8: bool) -> DenseKernel {
    match (ncode & 3, q8) {
        (0, false) => hugdrl_dense_00_ext,
        (2, false) => hugdrl_dense_01_ext,
        (1, false) => hugdrl_dense_10_ext,
        (_, false) => hugdrl_dense_11_ext,
        (0, true) => hugdrl_dense_00_q8,
        (2, true) => hugdrl_dense_01_q8,
        (1, true) => hugdrl_dense_10_q8,
        (_, true) => hugdrl_dense_11_q8,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// TFLite's requantisation with the output zero point and the int8 clamp.
    fn reference(acc: i32, m: i32, shift: i8, zp: i8) -> i16 {
        let v = super::super::quant::multiply_by_quantized_multiplier(acc, m, shift).saturating_add(i32::from(zp));
        v.clamp(-128, 127) as i16
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]
        /// The merged rounding equals TFLite's two roundings for every
        /// accumulator, valid multiplier, shift −23..=−1 and zero point.
        #[test]
        fn merged_rounding_is_tflites(acc in any::<i32>(), m in (1_i32 << 30)..=i32::MAX, e in 1_u8..=23, zp in any::<i8>()) {
            let shift = -(e as i8);
            let t = channel_words(m, shift, zp).unwrap();
            prop_assert_eq!(requant(acc, &t), reference(acc, m, shift, zp));
        }

        /// Accumulators near the rounding boundaries (small |acc|, exact
        /// halves after the shift).
        #[test]
        fn merged_rounding_at_the_edges(acc in -70_000_i32..70_000, m in prop_oneof![Just(1_i32 << 30), Just(i32::MAX), (1_i32 << 30)..=i32::MAX], e in 1_u8..=23, zp in any::<i8>()) {
            let shift = -(e as i8);
            let t = channel_words(m, shift, zp).unwrap();
            prop_assert_eq!(requant(acc, &t), reference(acc, m, shift, zp));
        }
    }

    #[test]
    fn merged_rounding_with_a_zero_multiplier_and_extremes() {
        for e in 1_u8..=23 {
            for zp in [-128_i8, -1, 0, 5, 127] {
                for acc in [i32::MIN, i32::MIN + 1, -2, -1, 0, 1, i32::MAX] {
                    for m in [0, 1 << 30, (1 << 30) + 1, i32::MAX] {
                        let t = channel_words(m, -(e as i8), zp).unwrap();
                        assert_eq!(requant(acc, &t), reference(acc, m, -(e as i8), zp), "{acc} {m} {e} {zp}");
                    }
                }
            }
        }
        assert!(channel_words(1 << 30, 0, 0).is_none());
        assert!(channel_words(1 << 30, 3, 0).is_none());
        assert!(channel_words(1 << 30, -24, 0).is_none());
    }
}
