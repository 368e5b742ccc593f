//! The dual-16-bit primitives and multiply-accumulate micro-kernels of the
//! blocked (`Kernel::Dsp`) plan.
//!
//! On ARMv7E-M (`cfg(hugdrl_dsp)`, set by the build script for
//! `thumbv7em-*`) every primitive is one DSP instruction and the
//! micro-kernels are hand-scheduled inline-assembly loops. Everywhere else
//! they are exact Rust emulations of the same instructions, so the host runs
//! (and its unit tests check) the very plan the ECU runs: the same fusion,
//! the same buffer layouts, the same integer sums.
//!
//! ## The extended-input layout
//!
//! Inputs are sign-extended once, with the zero point subtracted, into
//! 16-bit pairs in the order `SXTB16` produces from a word of four int8
//! weights: for the group of inputs `x[4g..4g+4]` the two words
//! `(x0 − zp, x2 − zp)` and `(x1 − zp, x3 − zp)` (low halfword first). A
//! weight word `w0..w3` then needs two `SXTB16` (bytes 0,2 and, rotated by
//! 8, bytes 1,3) and two `SMLAD`s to add `Σ wᵢ·(xᵢ − zp)`: 4 MACs.
//! x − zp lies in −255..=255, so it fits a halfword exactly.
//!
//! * [`max_mac_1x4`]: one filter against four pixels (one 2×2 pooling
//!   window), the pixels' groups interleaved (8 words per group) and the
//!   filter's weights extended once per layer ([`extend_weights`]): per
//!   group one `LDRD`, two `LDM`s and eight `SMLAD`s, 11 instructions for 16
//!   MACs, and the window's largest sum.
//! * [`mac_4x1`] ([`rows`]): four int8 weight rows, read in place, against
//!   one extended input ([`Extended`]): per group one `LDRD` and, per row,
//!   `LDR`, two `SXTB16`, two `SMLAD`s, 21 instructions for 16 MACs;
//!   [`dot_1x1`], one row against the int8 input itself.
//!
//! Weight rows may sit at any byte offset in the blob (`LDR` is unaligned-safe
//! on the M4); extended values are word-aligned (`LDRD` needs it).
#![cfg_attr(hugdrl_dsp, allow(unsafe_code))]

/// The directives that open the Thumb function `name` of a `global_asm!`
/// in its own section (so that the linker drops it when unused).
#[cfg(hugdrl_dsp)]
#[rustfmt::skip]
macro_rules! thumb_function {
    ($name:literal) => {
        concat!(
            ".section .text.", $name, ",\"ax\",%progbits\n",
            ".global ", $name, "\n",
            ".type ", $name, ",%function\n",
            ".thumb_func\n",
            ".p2align 2\n",
            $name, ":"
        )
    };
}

pub mod rows;
pub use rows::{dot_1x1, mac_4x1, Extended};

/// `SXTAB16 r, a, x`: `a`'s halfwords plus the sign-extended bytes 0 and 2
/// of `x` (each halfword wrapping).
#[inline(always)]
#[must_use]
pub fn sxtab16(a: u32, x: u32) -> u32 {
    #[cfg(hugdrl_dsp)]
    {
        let r: u32;
        // SAFETY: register-only DSP instruction.
        unsafe {
            core::arch::asm!("sxtab16 {r}, {a}, {x}", r = lateout(reg) r, a = in(reg) a, x = in(reg) x,
                options(pure, nomem, nostack, preserves_flags));
        }
        r
    }
    #[cfg(not(hugdrl_dsp))]
    {
        let [b0, _, b2, _] = x.to_le_bytes();
        let [a0, a1, a2, a3] = a.to_le_bytes();
        let lo = u16::from_le_bytes([a0, a1]).wrapping_add(i16::from(b0.cast_signed()).cast_unsigned());
        let hi = u16::from_le_bytes([a2, a3]).wrapping_add(i16::from(b2.cast_signed()).cast_unsigned());
        u32::from(lo) | (u32::from(hi) << 16)
    }
}

/// `SXTAB16 r, a, x, ROR #8`: as [`sxtab16`] on bytes 1 and 3 of `x`.
#[inline(always)]
#[must_use]
pub fn sxtab16_ror8(a: u32, x: u32) -> u32 {
    #[cfg(hugdrl_dsp)]
    {
        let r: u32;
        // SAFETY: register-only DSP instruction.
        unsafe {
            core::arch::asm!("sxtab16 {r}, {a}, {x}, ror #8", r = lateout(reg) r, a = in(reg) a, x = in(reg) x,
                options(pure, nomem, nostack, preserves_flags));
        }
        r
    }
    #[cfg(not(hugdrl_dsp))]
    {
        sxtab16(a, x.rotate_right(8))
    }
}

/// The two-halfword offset `(−zp, −zp)` that [`sxtab16`] adds.
#[inline]
#[must_use]
pub fn offset2(zp: i8) -> u32 {
    let off = u32::from(i16::from(zp).wrapping_neg().cast_unsigned());
    off | (off << 16)
}

/// Extends `src` (int8, length a multiple of 4) into `dst` in the
/// extended-input layout, writing the pair of words of group `g` at
/// `dst[stride·g ..][..2]`: `stride` 2 for one input, 8 for four
/// interleaved pixels (with `dst` starting at the pixel's slot).
#[inline]
pub fn extend(src: &[i8], off: u32, dst: &mut [u32], stride: usize) {
    let (words, _) = src.as_chunks::<4>();
    for (w, d) in words.iter().zip(dst.chunks_mut(stride.max(2))) {
        let v = u32::from_le_bytes(w.map(i8::cast_unsigned));
        if let [e, o, ..] = d {
            *e = sxtab16(off, v);
            *o = sxtab16_ror8(off, v);
        }
    }
}

/// One group of four int8 inputs extended into a pixel's slot: load, the
/// two `SXTAB16`s with the offset, one `STRD` that steps to the next group
/// of the interleaved layout (8 words on).
#[cfg(hugdrl_dsp)]
macro_rules! extend_group {
    () => {
        "ldr {v}, [{s}], #4
        sxtab16 {e}, {off}, {v}
        sxtab16 {v}, {off}, {v}, ror #8
        strd {e}, {v}, [{d}], #32"
    };
}

/// How the four pixels of a 2×2 pooling window have their convolution
/// patches extended into the interleaved layout ([`max_mac_1x4`]), checked
/// once per layer so that each window costs a few compares.
///
/// A pixel's patch is `rows` rows of `row_len` int8 values, the rows
/// `stride` bytes apart in the HWC input; the window's pixels start at
/// `base`, `base + c_in`, `base + stride`, `base + stride + c_in`.
///
/// * Rows whose length is a multiple of 4 are whole groups: `LDR`, two
///   `SXTAB16`, `STRD` per group, straight from the input.
/// * Rows 2 more than a multiple of 4 long (at least 6; an even number of
///   rows), such as the paper CNN's first filter (6 × 6 on one channel):
///   in each pair of rows the group that straddles them is the first row's
///   last two values and the second row's first two, packed with `PKHBT`.
///   The patch's values keep their order, so the weights need no
///   rearranging.
#[derive(Clone, Copy, Debug)]
pub struct WindowGather {
    stride: usize,
    rows: usize,
    row_len: usize,
    c_in: usize,
    // The emulation reads the patch's bytes in order, which both ARM paths
    // reproduce; only they need to know which one runs.
    #[cfg_attr(not(hugdrl_dsp), allow(dead_code))]
    straddle: bool,
    off: u32,
    max_base: usize,
    src_len: usize,
    dst_words: usize,
}

impl WindowGather {
    /// A gather for windows whose first pixel starts at most at `max_base`
    /// in an input of `src_len` bytes; `None` when the row shape does not
    /// qualify or the last window would read past the input.
    #[must_use]
    pub fn new(
        src_len: usize,
        stride: usize,
        c_in: usize,
        rows: usize,
        row_len: usize,
        max_base: usize,
        zp: i8,
    ) -> Option<Self> {
        let straddle = match row_len & 3 {
            0 => false,
            2 if row_len >= 6 && rows & 1 == 0 => true,
            _ => return None,
        };
        if rows == 0 || row_len == 0 || stride < row_len {
            return None;
        }
        // The last pixel's last row ends here.
        let end = max_base
            .checked_add(stride)?
            .checked_add(c_in)?
            .checked_add(rows.checked_sub(1)?.checked_mul(stride)?)?
            .checked_add(row_len)?;
        if end > src_len {
            return None;
        }
        // Four pixels' groups, 8 words each; the last pixel's last pair.
        let dst_words = rows.checked_mul(row_len)?.checked_shr(2)?.checked_mul(8)?;
        Some(Self { stride, rows, row_len, c_in, straddle, off: offset2(zp), max_base, src_len, dst_words })
    }

    /// Words of destination a window fills.
    #[must_use]
    pub const fn words(&self) -> usize {
        self.dst_words
    }

    /// Extends the window whose first pixel starts at `base` into `dst`;
    /// `false`, writing nothing, when `base`, `src` or `dst` does not match
    /// what [`WindowGather::new`] checked.
    #[inline]
    pub fn window(&self, src: &[i8], base: usize, dst: &mut [u32]) -> bool {
        if base > self.max_base || src.len() < self.src_len || dst.len() < self.dst_words {
            return false;
        }
        let starts = [0, self.c_in, self.stride, self.stride.wrapping_add(self.c_in)];
        #[cfg(hugdrl_dsp)]
        {
            let q = self.row_len >> 2;
            for (p, st) in starts.into_iter().enumerate() {
                // In bounds: base ≤ max_base and the checks in `new`.
                let s = src.as_ptr().wrapping_add(base.wrapping_add(st));
                let d = dst.as_mut_ptr().wrapping_add(p << 1);
                // SAFETY: `new` checked that the last pixel of the window at
                // `max_base` ends inside `src_len` ≤ src.len() bytes, and
                // every pixel of this window starts no later; each writes
                // its groups' pairs 8 words apart inside `dst_words` ≤
                // dst.len() words (word-aligned, as STRD needs). Loads are
                // LDR/LDRH, unaligned-safe on ARMv7-M.
                unsafe {
                    if self.straddle && q == 1 {
                        rows2_q1(s, d, self.rows >> 1, self.stride, self.off);
                    } else if self.straddle {
                        rows2(s, d, self.rows >> 1, q, self.stride, self.off);
                    } else {
                        rows1(s, d, self.rows, q, self.stride.wrapping_sub(self.row_len), self.off);
                    }
                }
            }
        }
        #[cfg(not(hugdrl_dsp))]
        {
            for (p, st) in starts.into_iter().enumerate() {
                let start = base.wrapping_add(st);
                // The patch's bytes in order, four at a time: for whole-group
                // rows exactly the LDR path, for straddling rows exactly the
                // PKHBT packing.
                let mut bytes = (0..self.rows).flat_map(|ky| {
                    let s = start.saturating_add(ky.saturating_mul(self.stride));
                    src.get(s..s.saturating_add(self.row_len)).unwrap_or(&[]).iter().copied()
                });
                let slot = dst.get_mut(p << 1..).unwrap_or(&mut []);
                for d in slot.chunks_mut(8).take(self.dst_words >> 3) {
                    let v = u32::from_le_bytes([(); 4].map(|()| bytes.next().unwrap_or(0).cast_unsigned()));
                    if let [e, o, ..] = d {
                        *e = sxtab16(self.off, v);
                        *o = sxtab16_ror8(self.off, v);
                    }
                }
            }
        }
        true
    }
}

/// Rows of whole groups: `rows` rows of `gpr` groups, `skip` bytes from
/// one row's end to the next row's start.
///
/// # Safety
/// `s` must be readable for `(rows − 1)·(4·gpr + skip) + 4·gpr` bytes and
/// `d` (word-aligned) writable for `8·rows·gpr − 6` words; `rows`, `gpr` ≥ 1.
#[cfg(hugdrl_dsp)]
#[inline(always)]
unsafe fn rows1(s: *const i8, d: *mut u32, rows: usize, gpr: usize, skip: usize, off: u32) {
    // SAFETY: the caller's contract.
    unsafe {
        core::arch::asm!(
            "1:",
            // An odd group first, then two per iteration.
            "lsrs {c}, {gpr}, #1",
            "bcc 2f",
            extend_group!(),
            "2:",
            "cmp {c}, #0",
            "beq 4f",
            "3:",
            extend_group!(),
            extend_group!(),
            "subs {c}, {c}, #1",
            "bne 3b",
            "4:",
            "add {s}, {s}, {skip}",
            "subs {rows}, {rows}, #1",
            "bne 1b",
            s = inout(reg) s => _,
            d = inout(reg) d => _,
            rows = inout(reg) rows => _,
            gpr = in(reg) gpr,
            skip = in(reg) skip,
            off = in(reg) off,
            c = out(reg) _,
            v = out(reg) _,
            e = out(reg) _,
            options(nostack),
        );
    }
}

/// [`rows2`] for rows of 6 values (q = 1: the paper CNN's first layer),
/// without inner loops: 18 instructions per pair of rows.
///
/// # Safety
/// As [`rows2`] with q = 1.
#[cfg(hugdrl_dsp)]
#[inline(always)]
unsafe fn rows2_q1(s: *const i8, d: *mut u32, pairs: usize, stride: usize, off: u32) {
    // SAFETY: the caller's contract.
    unsafe {
        core::arch::asm!(
            "1:",
            extend_group!(),
            "ldrh {v}, [{s}]",
            "add {s}, {s}, {skip1}",
            "ldrh {e}, [{s}], #2",
            "pkhbt {v}, {v}, {e}, lsl #16",
            "sxtab16 {e}, {off}, {v}",
            "sxtab16 {v}, {off}, {v}, ror #8",
            "strd {e}, {v}, [{d}], #32",
            extend_group!(),
            "add {s}, {s}, {skip2}",
            "subs {pairs}, {pairs}, #1",
            "bne 1b",
            s = inout(reg) s => _,
            d = inout(reg) d => _,
            pairs = inout(reg) pairs => _,
            skip1 = in(reg) stride.wrapping_sub(4),
            skip2 = in(reg) stride.wrapping_sub(6),
            off = in(reg) off,
            v = out(reg) _,
            e = out(reg) _,
            options(nostack),
        );
    }
}

/// Straddling rows: `pairs` pairs of rows of `4q + 2` values, `stride`
/// bytes apart.
///
/// # Safety
/// `s` must be readable for `(2·pairs − 1)·stride + 4q + 2` bytes and `d`
/// (word-aligned) writable for `8·pairs·(2q + 1) − 6` words; `pairs`,
/// `q` ≥ 1, `stride` ≥ 4q + 2.
#[cfg(hugdrl_dsp)]
#[inline(always)]
unsafe fn rows2(s: *const i8, d: *mut u32, pairs: usize, q: usize, stride: usize, off: u32) {
    // SAFETY: the caller's contract.
    unsafe {
        core::arch::asm!(
            "1:",
            "mov {c}, {q}",
            "2:",
            extend_group!(),
            "subs {c}, {c}, #1",
            "bne 2b",
            // The straddling group: row 0's last two, row 1's first two.
            "ldrh {v}, [{s}]",
            "add {s}, {s}, {skip1}",
            "ldrh {e}, [{s}], #2",
            "pkhbt {v}, {v}, {e}, lsl #16",
            "sxtab16 {e}, {off}, {v}",
            "sxtab16 {v}, {off}, {v}, ror #8",
            "strd {e}, {v}, [{d}], #32",
            "mov {c}, {q}",
            "3:",
            extend_group!(),
            "subs {c}, {c}, #1",
            "bne 3b",
            "add {s}, {s}, {skip2}",
            "subs {pairs}, {pairs}, #1",
            "bne 1b",
            s = inout(reg) s => _,
            d = inout(reg) d => _,
            pairs = inout(reg) pairs => _,
            q = in(reg) q,
            // row 0 + 4q → row 1; row 1 + 2 + 4q → the next pair's row 0.
            skip1 = in(reg) stride.wrapping_sub(q << 2),
            skip2 = in(reg) stride.wrapping_sub(q << 2).wrapping_sub(2),
            off = in(reg) off,
            c = out(reg) _,
            v = out(reg) _,
            e = out(reg) _,
            options(nostack),
        );
    }
}

/// `SMLAD acc, a, b`: `acc + lo(a)·lo(b) + hi(a)·hi(b)` on signed
/// halfwords, wrapping.
#[inline(always)]
#[must_use]
pub fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    #[cfg(hugdrl_dsp)]
    {
        let r: i32;
        // SAFETY: register-only DSP instruction.
        unsafe {
            core::arch::asm!("smlad {r}, {a}, {b}, {c}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b,
                c = in(reg) acc, options(pure, nomem, nostack, preserves_flags));
        }
        r
    }
    #[cfg(not(hugdrl_dsp))]
    {
        let [a0, a1, a2, a3] = a.to_le_bytes();
        let [b0, b1, b2, b3] = b.to_le_bytes();
        let lo = i32::from(i16::from_le_bytes([a0, a1])).wrapping_mul(i32::from(i16::from_le_bytes([b0, b1])));
        let hi = i32::from(i16::from_le_bytes([a2, a3])).wrapping_mul(i32::from(i16::from_le_bytes([b2, b3])));
        acc.wrapping_add(lo).wrapping_add(hi)
    }
}

/// `SXTB16` (bytes 0 and 2, sign-extended into halfwords).
#[inline(always)]
#[must_use]
pub fn sxtb16(x: u32) -> u32 {
    sxtab16(0, x)
}

/// Extends int8 weight rows into 16-bit pairs (`SXTB16` of each word and of
/// it rotated by 8: 2 words per group of four), for kernels that meet each
/// weight many times ([`max_mac_1x4`]).
#[inline]
pub fn extend_weights(w: &[u8], dst: &mut [u32]) {
    let (words, _) = w.as_chunks::<4>();
    for (w, d) in words.iter().zip(dst.chunks_exact_mut(2)) {
        let v = u32::from_le_bytes(*w);
        if let [e, o] = d {
            *e = sxtab16(0, v);
            *o = sxtab16_ror8(0, v);
        }
    }
}

/// One group of four inputs in `hugdrl_max_mac_1x4`: the filter's two
/// extended words (r8, r9), the four pixels' pairs in two `LDM`s (r10–lr),
/// four accumulators (r4–r7).
#[cfg(hugdrl_dsp)]
macro_rules! filter_group {
    () => {
        "    ldrd r8, r9, [r0], #8
    ldm r1!, {{r10, r11, r12, lr}}
    smlad r4, r8, r10, r4
    smlad r4, r9, r11, r4
    smlad r5, r8, r12, r5
    smlad r5, r9, lr, r5
    ldm r1!, {{r10, r11, r12, lr}}
    smlad r6, r8, r10, r6
    smlad r6, r9, r11, r6
    smlad r7, r8, r12, r7
    smlad r7, r9, lr, r7"
    };
}

// The loop that does most of the paper CNN's MACs is a whole function
// (AAPCS: r0–r3 arguments, r4–r11 saved), so that it may use all fourteen
// general registers: with four words loaded per `LDM` it needs 13, more than
// inline assembly may allocate around Rust code (r6, r7 and the stack
// pointer are not available to it).
#[cfg(hugdrl_dsp)]
core::arch::global_asm!(
    ".syntax unified",
    ".thumb",
    // i32 hugdrl_max_mac_1x4(const u32 *w, const u32 *x, usize groups ≥ 1)
    thumb_function!("hugdrl_max_mac_1x4"),
    "    push {{r4-r11, lr}}",
    "    movs r4, #0",
    "    movs r5, #0",
    "    movs r6, #0",
    "    movs r7, #0",
    "    lsrs r2, r2, #1",
    "    bcc 2f",
    filter_group!(),
    "2:",
    "    cmp r2, #0",
    "    beq 4f",
    "3:",
    filter_group!(),
    filter_group!(),
    "    subs r2, r2, #1",
    "    bne 3b",
    "4:",
    "    cmp r4, r5",
    "    it lt",
    "    movlt r4, r5",
    "    cmp r6, r7",
    "    it lt",
    "    movlt r6, r7",
    "    cmp r4, r6",
    "    it lt",
    "    movlt r4, r6",
    "    mov r0, r4",
    "    pop {{r4-r11, pc}}",
    ".size hugdrl_max_mac_1x4, . - hugdrl_max_mac_1x4",
    ".text",
);

#[cfg(hugdrl_dsp)]
unsafe extern "C" {
    fn hugdrl_max_mac_1x4(w: *const u32, x: *const u32, groups: usize) -> i32;
}

/// The largest of four pixels' sums Σ over `groups` groups of four inputs
/// of one filter, its weights extended ([`extend_weights`], 2 words per
/// group), against four interleaved pixels (8 words per group, [`extend`]
/// with stride 8): one 2×2 pooling window's largest accumulator. Per group
/// one `LDRD` of the weights, two `LDM`s of the pixels and eight `SMLAD`s:
/// 11 instructions for 16 MACs. `groups` is limited to what both slices
/// hold.
#[inline]
#[must_use]
pub fn max_mac_1x4(w: &[u32], x: &[u32], groups: usize) -> i32 {
    let groups = groups.min(w.len() >> 1).min(x.len() >> 3);
    if groups == 0 {
        return 0;
    }
    #[cfg(hugdrl_dsp)]
    {
        // SAFETY: reads 2·groups words from `w` and 8·groups from `x` (both
        // word-aligned, as LDRD and LDM need; both long enough, see above);
        // saves and restores every callee-saved register it uses.
        unsafe { hugdrl_max_mac_1x4(w.as_ptr(), x.as_ptr(), groups) }
    }
    #[cfg(not(hugdrl_dsp))]
    {
        let mut acc = [0_i32; 4];
        for (wg, xg) in w.chunks_exact(2).zip(x.chunks_exact(8)).take(groups) {
            if let [we, wo] = wg {
                for (a, p) in acc.iter_mut().zip(xg.chunks_exact(2)) {
                    if let [e, o] = p {
                        *a = smlad(*wo, *o, smlad(*we, *e, *a));
                    }
                }
            }
        }
        let [a0, a1, a2, a3] = acc;
        a0.max(a1).max(a2.max(a3))
    }
}

/// What the micro-kernels' tests share.
#[cfg(test)]
pub(crate) mod testing {
    use std::vec::Vec;

    /// Σ w·(x − zp) the long way.
    pub fn naive(w: &[i8], x: &[i8], zp: i8) -> i32 {
        w.iter().zip(x).map(|(&w, &x)| i32::from(w) * (i32::from(x) - i32::from(zp))).sum()
    }

    /// int8 values as the blob's bytes.
    pub fn bytes(v: &[i8]) -> Vec<u8> {
        v.iter().map(|b| b.cast_unsigned()).collect()
    }

    /// A reproducible stream of int8 values (xorshift32's top byte).
    pub fn int8s(mut seed: u32) -> impl FnMut() -> i8 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            (seed >> 24) as u8 as i8
        }
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{bytes, int8s, naive};
    use super::*;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn the_filter_kernel_matches_naive_dot_products() {
        let mut next = int8s(0x1234_5678);
        for groups in [1_usize, 2, 3, 9, 54] {
            let n = groups * 4;
            for zp in [-128_i8, -7, 0, 127] {
                let w0: Vec<i8> = (0..n).map(|_| next()).collect();
                let px: Vec<Vec<i8>> = (0..4).map(|_| (0..n).map(|_| next()).collect()).collect();
                // Extreme values too.
                let mut px = px;
                px[0][0] = -128;
                px[1][0] = 127;
                let mut inter = vec![0_u32; 8 * groups];
                for (p, xs) in px.iter().enumerate() {
                    extend(xs, offset2(zp), &mut inter[2 * p..], 8);
                }
                let mut wext = vec![0_u32; 2 * groups];
                extend_weights(&bytes(&w0), &mut wext);
                let got = max_mac_1x4(&wext, &inter, groups);
                let want = (0..4).map(|p| naive(&w0, &px[p], zp)).max().unwrap();
                assert_eq!(got, want, "1x4 groups {groups} zp {zp}");
            }
        }
    }

    #[test]
    fn short_slices_limit_the_group_count() {
        let x = [0x0001_0001_u32; 8];
        assert_eq!(max_mac_1x4(&[0x0001_0001; 2], &x, 5), 4);
    }
}
