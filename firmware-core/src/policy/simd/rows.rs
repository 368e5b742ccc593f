//! The dense layer's micro-kernels: int8 weight rows, read in place.
//!
//! * [`mac_4x1`]: four rows against one input extended once
//!   ([`Extended`]); per group of four inputs one `LDRD` of the input's
//!   pair and, per row, `LDR`, two `SXTB16`, two `SMLAD`s: 21 instructions
//!   for 16 MACs.
//! * [`dot_1x1`]: one row against the int8 input itself, 8 instructions for
//!   4 MACs and nothing extended: a layer of one output (the policy's
//!   action) and the 1–3 rows past a layer's blocks of four. A kernel for
//!   those rows on the extended input (6 instructions per group) would save
//!   a few hundred instructions on a layer of thousands of inputs and cost
//!   flash, which the paper CNN lacks (docs/benchmarks.md).
//!
//! Weights are used once each in a dense layer, so their extension (3
//! instructions per 4 weights) cannot be shared; the input's is shared by
//! every row.
//!
//! ## A length that is not a multiple of 4
//!
//! The last `t = n mod 4` inputs are one more group, not `t` scalar MACs:
//! its weight word is the row's last four bytes (`n − 4 ..= n − 1`, inside
//! the row), so it starts `4 − t` bytes before the end of the last whole
//! group, and its extended input is the window `x[n−4..n]` with the `4 − t`
//! values the last whole group already holds set to zero. [`mac_4x1`] steps
//! each row pointer back by that overlap and runs the group once more (5
//! instructions per row and a compare, where scalar code takes about 7 per
//! input); [`dot_1x1`] adds the same word after its loop.
#![cfg_attr(hugdrl_dsp, allow(unsafe_code))]

use super::{offset2, smlad, sxtab16, sxtab16_ror8, sxtb16};

/// How far a partial last group's word reaches back into the last whole
/// group: 0 for a length that is a multiple of 4, else `4 − n mod 4`.
const fn overlap_of(n: usize) -> usize {
    (4_usize.wrapping_sub(n & 3)) & 3
}

/// The input's last four values as a word, the `overlap` that the last
/// whole group already holds replaced by the zero point (x − zp = 0 there).
fn tail_word(x: &[i8], zp: i8, overlap: usize) -> Option<u32> {
    let last = u32::from_le_bytes(x.last_chunk::<4>()?.map(i8::cast_unsigned));
    let keep = u32::MAX.wrapping_shl(8_u32.wrapping_mul(u32::try_from(overlap).ok()?));
    Some((last & keep) | (u32::from_le_bytes([zp.cast_unsigned(); 4]) & !keep))
}

/// `acc` plus the four MACs of a weight word against the extended pair
/// `(e, o)` of four inputs.
#[inline(always)]
fn mac_word(acc: i32, w: u32, e: u32, o: u32) -> i32 {
    smlad(sxtb16(w.rotate_right(8)), o, smlad(sxtb16(w), e, acc))
}

/// One input of `n ≥ 4` int8 values extended into the 16-bit-pair layout
/// (`⌈n/4⌉` groups of 2 words, see [`super`]), its partial last group, if
/// any, with the overlapping values zeroed. [`mac_4x1`] reads exactly `n`
/// bytes of every row against it.
#[derive(Clone, Copy, Debug)]
pub struct Extended<'a> {
    words: &'a [u32],
    /// Whole groups (≥ 1).
    groups: usize,
    /// 0, or `4 − n mod 4`: how far the tail group's weight word reaches
    /// back into the last whole group.
    overlap: usize,
}

impl<'a> Extended<'a> {
    /// Words an input of `n` values takes extended: `2·⌈n/4⌉`.
    #[must_use]
    pub const fn words_for(n: usize) -> usize {
        n.div_ceil(4).saturating_mul(2)
    }

    /// Extends `x` (all of it) with zero point `zp` into `work`; `None` when
    /// `x` has fewer than 4 values or `work` fewer than `2·⌈n/4⌉` words.
    #[must_use]
    pub fn new(x: &[i8], zp: i8, work: &'a mut [u32]) -> Option<Self> {
        let n = x.len();
        let groups = n >> 2;
        if groups == 0 {
            return None;
        }
        let len = Self::words_for(n);
        let words = work.get_mut(..len)?;
        let off = offset2(zp);
        // [`super::extend`] with stride 2 does the same, but its strided
        // chunks cost the paper CNN 16 bytes of its last 470 of flash.
        let (quads, _) = x.as_chunks::<4>();
        for (q, d) in quads.iter().zip(words.chunks_exact_mut(2)) {
            let v = u32::from_le_bytes(q.map(i8::cast_unsigned));
            if let [e, o] = d {
                *e = sxtab16(off, v);
                *o = sxtab16_ror8(off, v);
            }
        }
        let overlap = overlap_of(n);
        if let (1..=3, Some(v), Some([e, o])) =
            (overlap, tail_word(x, zp, overlap), words.get_mut(len.wrapping_sub(2)..))
        {
            *e = sxtab16(off, v);
            *o = sxtab16_ror8(off, v);
        }
        Some(Self { words, groups, overlap })
    }

    /// The number of inputs, `n`: the bytes each row must hold.
    #[must_use]
    pub fn inputs(&self) -> usize {
        (self.groups << 2).wrapping_add(if self.overlap == 0 { 0 } else { 4_usize.wrapping_sub(self.overlap) })
    }

    /// Σ of one row (at least [`Self::inputs`] bytes) against the input, as
    /// the instructions compute it.
    #[cfg(not(hugdrl_dsp))]
    fn dot(&self, row: &[u8]) -> i32 {
        let mac = |acc: i32, w: &[u8; 4], p: &[u32]| match p {
            [e, o] => mac_word(acc, u32::from_le_bytes(*w), *e, *o),
            _ => acc,
        };
        let (words, _) = row.as_chunks::<4>();
        let mut pairs = self.words.chunks_exact(2);
        let acc = words.iter().zip(pairs.by_ref()).take(self.groups).fold(0, |a, (w, p)| mac(a, w, p));
        let back = (self.groups << 2).wrapping_sub(self.overlap);
        match (self.overlap, row.get(back..back.wrapping_add(4)), pairs.next()) {
            (1..=3, Some(&[a, b, c, d]), Some(p)) => mac(acc, &[a, b, c, d], p),
            _ => acc,
        }
    }
}

/// One group of four inputs in `hugdrl_mac_4x1`: the input's pair (r4,
/// r5), then per row (at r0, r0 + r1, r0 + 2·r1, r0 + r12 = r0 + 3·r1) a
/// word of weights extended in lr and r6 into accumulators r8–r11.
#[cfg(hugdrl_dsp)]
macro_rules! dense_group {
    () => {
        "    ldrd r4, r5, [r2], #8
    ldr lr, [r0, r1]
    sxtb16 r6, lr, ror #8
    sxtb16 lr, lr
    smlad r9, lr, r4, r9
    smlad r9, r6, r5, r9
    ldr lr, [r0, r1, lsl #1]
    sxtb16 r6, lr, ror #8
    sxtb16 lr, lr
    smlad r10, lr, r4, r10
    smlad r10, r6, r5, r10
    ldr lr, [r0, r12]
    sxtb16 r6, lr, ror #8
    sxtb16 lr, lr
    smlad r11, lr, r4, r11
    smlad r11, r6, r5, r11
    ldr lr, [r0], #4
    sxtb16 r6, lr, ror #8
    sxtb16 lr, lr
    smlad r8, lr, r4, r8
    smlad r8, r6, r5, r8"
    };
}

// A whole function (AAPCS: r0–r3 and two stacked arguments, r4–r11 saved),
// so that it may use all fourteen general registers: inline assembly may
// not allocate r6, r7 or the stack pointer around Rust code.
#[cfg(hugdrl_dsp)]
core::arch::global_asm!(
    ".syntax unified",
    ".thumb",
    // void hugdrl_mac_4x1(const u8 *row0, usize stride, const u32 *x,
    //                     usize groups ≥ 1, u32 out[4], usize overlap ≤ 3)
    thumb_function!("hugdrl_mac_4x1"),
    "    push {{r4-r11, lr}}",
    "    add r12, r1, r1, lsl #1",
    "    movs r8, #0",
    "    movs r9, #0",
    "    movs r10, #0",
    "    movs r11, #0",
    "    lsrs r3, r3, #1",
    "    bcc 2f",
    dense_group!(),
    "2:",
    "    cmp r3, #0",
    "    beq 4f",
    "3:",
    dense_group!(),
    dense_group!(),
    "    subs r3, r3, #1",
    "    bne 3b",
    "4:",
    // The tail group: the rows' last words, `overlap` bytes back.
    "    ldr r3, [sp, #40]",
    "    cbz r3, 5f",
    "    subs r0, r0, r3",
    dense_group!(),
    "5:",
    "    ldr r0, [sp, #36]",
    "    stm r0, {{r8-r11}}",
    "    pop {{r4-r11, pc}}",
    ".size hugdrl_mac_4x1, . - hugdrl_mac_4x1",
    ".text",
);

#[cfg(hugdrl_dsp)]
unsafe extern "C" {
    fn hugdrl_mac_4x1(row0: *const u8, stride: usize, x: *const u32, groups: usize, out: *mut u32, overlap: usize);
}

/// Σ of four weight rows (int8, `stride` bytes apart from `w[0]`) against
/// the input, written to `out` as two's-complement words (the dense layer
/// keeps a run of sums in its work area); `false`, writing nothing, when a
/// row would be shorter than the input or run into the next.
#[inline]
pub fn mac_4x1(w: &[u8], stride: usize, x: &Extended<'_>, out: &mut [u32; 4]) -> bool {
    let n = x.inputs();
    let end = stride.checked_mul(3).and_then(|s| s.checked_add(n));
    if stride < n || end.is_none_or(|e| w.len() < e) {
        return false;
    }
    #[cfg(hugdrl_dsp)]
    {
        // SAFETY: each of the four rows holds n bytes (checked above), which
        // are all the kernel reads of it (LDR is unaligned-safe); 2·⌈n/4⌉
        // words of `x` (word-aligned for LDRD, [`Extended`]'s invariant);
        // writes the four words of `out` (word-aligned for STM).
        unsafe { hugdrl_mac_4x1(w.as_ptr(), stride, x.words.as_ptr(), x.groups, out.as_mut_ptr(), x.overlap) };
    }
    #[cfg(not(hugdrl_dsp))]
    for (r, o) in out.iter_mut().enumerate() {
        *o = x.dot(w.get(r.wrapping_mul(stride)..).unwrap_or(&[])).cast_unsigned();
    }
    true
}

/// One group of four inputs in [`dot_1x1`]: the input's word extended
/// with the offset, the weights' word extended, two `SMLAD`s.
#[cfg(hugdrl_dsp)]
macro_rules! direct_group {
    () => {
        "ldr {a}, [{px}], #4
        ldr {w}, [{p0}], #4
        sxtab16 {b}, {off}, {a}, ror #8
        sxtab16 {a}, {off}, {a}
        sxtb16 {t}, {w}, ror #8
        sxtb16 {w}, {w}
        smlad {a0}, {w}, {a}, {a0}
        smlad {a0}, {t}, {b}, {a0}"
    };
}

/// Σ of one weight row against the int8 input `x` (n ≥ 4 values, zero
/// point `zp`) without extending it first: 8 instructions per group of
/// four, where extending the input (4) and a row on it (6) would take 10,
/// and no work area. `None` when the row is shorter than the input or the
/// input shorter than 4.
#[must_use]
pub fn dot_1x1(w: &[u8], x: &[i8], zp: i8) -> Option<i32> {
    let n = x.len();
    let groups = n >> 2;
    if groups == 0 || w.len() < n {
        return None;
    }
    let off = offset2(zp);
    #[cfg(hugdrl_dsp)]
    let acc = {
        let mut a0 = 0_i32;
        // SAFETY: reads the first 4·groups ≤ n bytes of `w` and of `x`
        // (both checked above; LDR is unaligned-safe); writes only
        // registers.
        unsafe {
            core::arch::asm!(
                "lsrs {n}, {n}, #1",
                "bcc 2f",
                direct_group!(),
                "2:",
                "cmp {n}, #0",
                "beq 4f",
                "3:",
                direct_group!(),
                direct_group!(),
                "subs {n}, {n}, #1",
                "bne 3b",
                "4:",
                n = inout(reg) groups => _,
                off = in(reg) off,
                p0 = inout(reg) w.as_ptr() => _,
                px = inout(reg) x.as_ptr() => _,
                a0 = inout(reg) a0,
                w = out(reg) _,
                t = out(reg) _,
                a = out(reg) _,
                b = out(reg) _,
                options(pure, readonly, nostack),
            );
        }
        a0
    };
    #[cfg(not(hugdrl_dsp))]
    let acc = {
        let (ws, _) = w.as_chunks::<4>();
        let (xs, _) = x.as_chunks::<4>();
        ws.iter().zip(xs).fold(0_i32, |a, (wv, xv)| {
            let xv = u32::from_le_bytes(xv.map(i8::cast_unsigned));
            mac_word(a, u32::from_le_bytes(*wv), sxtab16(off, xv), sxtab16_ror8(off, xv))
        })
    };
    let overlap = overlap_of(n);
    if overlap == 0 {
        return Some(acc);
    }
    let v = tail_word(x, zp, overlap)?;
    let wv = u32::from_le_bytes(*w.get(..n)?.last_chunk::<4>()?);
    Some(mac_word(acc, wv, sxtab16(off, v), sxtab16_ror8(off, v)))
}

#[cfg(test)]
mod tests {
    use super::super::testing::{bytes, int8s, naive};
    use super::*;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn row_kernels_match_naive_dot_products_at_every_length() {
        let mut next = int8s(0x9e37_79b9);
        for n in (4_usize..=19).chain([27, 64, 215, 216]) {
            for zp in [-128_i8, -7, 0, 127] {
                let mut x: Vec<i8> = (0..n).map(|_| next()).collect();
                x[0] = -128;
                x[n - 1] = 127;
                let mut work = vec![0_u32; n.div_ceil(4) * 2];
                let ext = Extended::new(&x, zp, &mut work).unwrap();
                assert_eq!(ext.inputs(), n);
                // Four rows 2n + 3 bytes apart (an odd stride: unaligned
                // rows), the last one ending the slice: no byte past a row
                // is read.
                let stride = 2 * n + 3;
                let mut rows = vec![0_u8; 3 * stride + n];
                let rw: Vec<Vec<i8>> = (0..4).map(|_| (0..n).map(|_| next()).collect()).collect();
                for (r, row) in rw.iter().enumerate() {
                    rows[r * stride..r * stride + n].copy_from_slice(&bytes(row));
                }
                let want: Vec<i32> = rw.iter().map(|r| naive(r, &x, zp)).collect();
                let mut got = [0_u32; 4];
                assert!(mac_4x1(&rows, stride, &ext, &mut got));
                assert_eq!(got.map(u32::cast_signed).to_vec(), want, "4x1 n {n} zp {zp}");
                assert_eq!(dot_1x1(&rows[stride..], &x, zp), Some(want[1]), "direct n {n} zp {zp}");
            }
        }
    }

    #[test]
    fn short_inputs_and_rows_are_refused() {
        let mut work = [0_u32; 8];
        assert!(Extended::new(&[1, 2, 3], 0, &mut work).is_none());
        assert!(Extended::new(&[1; 9], 0, &mut work[..5]).is_none());
        let ext = Extended::new(&[1; 9], 0, &mut work).unwrap();
        assert_eq!(dot_1x1(&[1; 8], &[1; 9], 0), None);
        assert_eq!(dot_1x1(&[1; 3], &[1; 3], 0), None);
        assert_eq!(dot_1x1(&[1; 9], &[1; 9], 0), Some(9));
        let mut out = [7_u32; 4];
        assert!(!mac_4x1(&[1; 3 * 9 + 8], 9, &ext, &mut out));
        assert!(!mac_4x1(&[1; 3 * 8 + 9], 8, &ext, &mut out));
        assert_eq!(out, [7; 4]);
        assert!(mac_4x1(&[1; 3 * 9 + 9], 9, &ext, &mut out));
        assert_eq!(out, [9; 4]);
    }
}
