//! Cortex-M4 DSP kernels: dual 16-bit multiply-accumulate (SMLAD) on int8
//! pairs sign-extended with SXTB16/SXTAB16, four MACs per pair of SMLADs.
//! Bit-exact with the portable kernels: both compute the same exact integer
//! sums (the integer terms are summed in another order, which for int32
//! arithmetic without overflow changes nothing; a policy's dot products are
//! validated short enough not to overflow).
//!
//! Only built for ARMv7E-M (`cfg(hugdrl_dsp)`, set by the build script).
#![allow(unsafe_code)]

use core::arch::asm;

#[inline(always)]
fn sxtb16(x: u32) -> u32 {
    let r: u32;
    // SAFETY: a register-only DSP instruction (sign-extend bytes 0 and 2).
    unsafe {
        asm!("sxtb16 {r}, {x}", r = lateout(reg) r, x = in(reg) x, options(pure, nomem, nostack, preserves_flags))
    };
    r
}

#[inline(always)]
fn sxtb16_ror8(x: u32) -> u32 {
    let r: u32;
    // SAFETY: as `sxtb16`, on bytes 1 and 3.
    unsafe {
        asm!("sxtb16 {r}, {x}, ror #8", r = lateout(reg) r, x = in(reg) x, options(pure, nomem, nostack, preserves_flags))
    };
    r
}

#[inline(always)]
fn sxtab16(a: u32, x: u32) -> u32 {
    let r: u32;
    // SAFETY: register-only: a's halfwords + sign-extended bytes 0 and 2 of x.
    unsafe {
        asm!("sxtab16 {r}, {a}, {x}", r = lateout(reg) r, a = in(reg) a, x = in(reg) x, options(pure, nomem, nostack, preserves_flags))
    };
    r
}

#[inline(always)]
fn sxtab16_ror8(a: u32, x: u32) -> u32 {
    let r: u32;
    // SAFETY: as `sxtab16`, on bytes 1 and 3.
    unsafe {
        asm!("sxtab16 {r}, {a}, {x}, ror #8", r = lateout(reg) r, a = in(reg) a, x = in(reg) x, options(pure, nomem, nostack, preserves_flags))
    };
    r
}

#[inline(always)]
fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    let r: i32;
    // SAFETY: register-only dual multiply-accumulate; it may set the sticky
    // Q flag, which nothing here reads.
    unsafe {
        asm!("smlad {r}, {a}, {b}, {acc}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b, acc = in(reg) acc, options(pure, nomem, nostack))
    };
    r
}

#[inline(always)]
fn xword(c: &[i8; 4]) -> u32 {
    u32::from_le_bytes(c.map(i8::cast_unsigned))
}

/// The input offset −zp in both halfwords.
#[inline(always)]
fn offset2(in_zp: i8) -> u32 {
    let off = 0_i32.wrapping_sub(i32::from(in_zp)).cast_unsigned() & 0xFFFF;
    off | off.wrapping_shl(16)
}

#[inline(always)]
fn tail(w: &[u8], x: &[i8], in_zp: i8, mut acc: i32) -> i32 {
    for (&wb, &xv) in w.iter().zip(x) {
        acc = acc.wrapping_add(i32::from(wb.cast_signed()).wrapping_mul(i32::from(xv).wrapping_sub(i32::from(in_zp))));
    }
    acc
}

/// Σ w·(x − zp) for one row.
pub fn dot(w: &[u8], x: &[i8], in_zp: i8) -> i32 {
    let off = offset2(in_zp);
    let (w4, wt) = w.as_chunks::<4>();
    let (x4, xt) = x.as_chunks::<4>();
    let mut acc = 0_i32;
    for (w, x) in w4.iter().zip(x4) {
        let (wv, xv) = (u32::from_le_bytes(*w), xword(x));
        acc = smlad(sxtb16(wv), sxtab16(off, xv), acc);
        acc = smlad(sxtb16_ror8(wv), sxtab16_ror8(off, xv), acc);
    }
    tail(wt, xt, in_zp, acc)
}

/// Σ w_r·(x − zp) for two rows at once, sharing the input's extension
/// (two rows keep every value in a register on the M4).
pub fn dot2(w: [&[u8]; 2], x: &[i8], in_zp: i8) -> [i32; 2] {
    let off = offset2(in_zp);
    let (x4, xt) = x.as_chunks::<4>();
    let (a4, at) = w[0].as_chunks::<4>();
    let (b4, bt) = w[1].as_chunks::<4>();
    let (mut a, mut b) = (0_i32, 0_i32);
    for ((x, wa), wb) in x4.iter().zip(a4).zip(b4) {
        let xv = xword(x);
        let (xe, xo) = (sxtab16(off, xv), sxtab16_ror8(off, xv));
        let wa = u32::from_le_bytes(*wa);
        a = smlad(sxtb16_ror8(wa), xo, smlad(sxtb16(wa), xe, a));
        let wb = u32::from_le_bytes(*wb);
        b = smlad(sxtb16_ror8(wb), xo, smlad(sxtb16(wb), xe, b));
    }
    [tail(at, xt, in_zp, a), tail(bt, xt, in_zp, b)]
}
