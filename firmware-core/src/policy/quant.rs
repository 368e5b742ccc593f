//! Fixed-point requantisation with TFLite / gemmlowp rounding.
//!
//! The integer pipeline is TFLite's int8 scheme (the one CMSIS-NN and TFLite
//! Micro implement): real = scale·(q − zero_point); an int32 accumulator is
//! rescaled by a real multiplier M = s_in·s_w / s_out given as a Q31
//! multiplier `m` ∈ [2³⁰, 2³¹) and a power-of-two `shift`:
//!
//! `out = RoundingDivideByPOT(SaturatingRoundingDoublingHighMul(acc · 2^max(shift,0), m), max(−shift,0))`
//!
//! * `SaturatingRoundingDoublingHighMul(a, b)` = the high 32 bits of 2·a·b,
//!   rounded by gemmlowp's nudge (2³⁰ for a non-negative product, 1 − 2³⁰
//!   for a negative one, then division truncating toward zero): halves round
//!   toward +∞; saturates only for a = b = i32::MIN.
//! * `RoundingDivideByPOT(x, e)` = x / 2^e rounded half away from zero.
//!
//! The two roundings in a row can be off the correctly rounded product by up
//! to one step (e.g. −777 × 0.2 = −155.4 gives −156); that is TFLite's
//! behaviour, reproduced bit for bit, not an error to fix.
//!
//! These are gemmlowp's `SaturatingRoundingDoublingHighMul` and
//! `RoundingDivideByPOT`, used by TFLite's `MultiplyByQuantizedMultiplier`
//! in its reference kernels (`reference_integer_ops::FullyConnected`,
//! `ConvPerChannel`). The one place the C++ is undefined — `acc · 2^shift`
//! overflowing for shift > 0 — saturates here.

/// gemmlowp `SaturatingRoundingDoublingHighMul`.
///
/// gemmlowp adds a nudge of 2³⁰ (product ≥ 0) or 1 − 2³⁰ (product < 0) and
/// divides by 2³¹ truncating toward zero. For a negative product that is
/// ⌈(ab + 1 − 2³⁰)/2³¹⌉ = ⌊(ab + 2³⁰)/2³¹⌋, the same expression as for a
/// non-negative one, so one multiply, one add and one arithmetic shift give
/// it exactly (the property test checks it against the division).
#[must_use]
#[inline]
pub fn saturating_rounding_doubling_high_mul(a: i32, b: i32) -> i32 {
    if a == i32::MIN && b == i32::MIN {
        return i32::MAX;
    }
    let q = i64::from(a).wrapping_mul(i64::from(b)).wrapping_add(1 << 30) >> 31;
    // |q| ≤ 2^31 − 1 except for MIN·MIN, handled above.
    i32::try_from(q).unwrap_or(i32::MAX)
}

/// gemmlowp `RoundingDivideByPOT`: x / 2^exponent, rounded half away from
/// zero; `exponent` in 0..=31.
#[must_use]
#[inline]
pub fn rounding_divide_by_pot(x: i32, exponent: u32) -> i32 {
    let exponent = exponent.min(31);
    #[allow(clippy::cast_possible_truncation)] // exponent ≤ 31: the mask fits i32
    let mask: i32 = 1_i64.checked_shl(exponent).unwrap_or(0).wrapping_sub(1) as i32;
    let remainder = x & mask;
    let threshold = (mask >> 1).wrapping_add(i32::from(x < 0));
    (x >> exponent).wrapping_add(i32::from(remainder > threshold))
}

/// TFLite `MultiplyByQuantizedMultiplier(acc, multiplier, shift)`.
#[must_use]
#[inline]
pub fn multiply_by_quantized_multiplier(acc: i32, multiplier: i32, shift: i8) -> i32 {
    let left = u32::try_from(shift.max(0)).unwrap_or(0);
    let right = u32::from(shift.min(0).unsigned_abs());
    let shifted = acc.saturating_mul(1_i32.checked_shl(left).unwrap_or(i32::MAX));
    rounding_divide_by_pot(saturating_rounding_doubling_high_mul(shifted, multiplier), right)
}

/// [`multiply_by_quantized_multiplier`] for a validated multiplier (0 or
/// in [2³⁰, 2³¹)), written for the M4: no MIN·MIN case (the multiplier
/// cannot be i32::MIN), the high product as one 64-bit multiply-add and
/// shift (its result always fits i32: |x·m + 2³⁰| < 2⁶²), the left shift
/// only for shift > 0. The same value as the reference for every input (the
/// property test compares them).
#[must_use]
#[inline(always)]
pub fn requantize(acc: i32, multiplier: i32, shift: i8) -> i32 {
    let x = if shift > 0 {
        acc.saturating_mul(1_i32.checked_shl(u32::from(shift.unsigned_abs())).unwrap_or(i32::MAX))
    } else {
        acc
    };
    #[allow(clippy::cast_possible_truncation)] // fits, see above
    let high = (i64::from(x).wrapping_mul(i64::from(multiplier)).wrapping_add(1 << 30) >> 31) as i32;
    if shift < 0 {
        rounding_divide_by_pot(high, u32::from(shift.unsigned_abs()))
    } else {
        high
    }
}

/// Smallest valid non-zero Q31 multiplier (TFLite requires m ∈ [2³⁰, 2³¹)).
pub const MIN_MULTIPLIER: i32 = 1 << 30;
/// Shift range accepted (TFLite: −31 ≤ shift ≤ 30).
pub const SHIFT_RANGE: core::ops::RangeInclusive<i8> = -31..=30;

/// Whether (multiplier, shift) is a valid TFLite quantised multiplier.
#[must_use]
pub fn valid_multiplier(multiplier: i32, shift: i8) -> bool {
    (multiplier == 0 || multiplier >= MIN_MULTIPLIER) && SHIFT_RANGE.contains(&shift)
}

/// TFLite `QuantizeMultiplier`: a real multiplier as (Q31 m, shift) with
/// real ≈ m · 2^(shift − 31). Zero or negative or non-finite → (0, 0).
#[must_use]
pub fn quantize_multiplier(real: f64) -> (i32, i8) {
    if !(real.is_finite() && real > 0.0) {
        return (0, 0);
    }
    // frexp: real = frac · 2^exp with frac ∈ [0.5, 1).
    let mut exp = 0_i32;
    let mut frac = real;
    while frac >= 1.0 {
        frac *= 0.5;
        exp = exp.saturating_add(1);
    }
    while frac < 0.5 {
        frac *= 2.0;
        exp = exp.saturating_sub(1);
    }
    let mut q = libm::round(frac * (1_u64 << 31) as f64) as i64;
    if q == 1_i64 << 31 {
        q >>= 1;
        exp = exp.saturating_add(1);
    }
    if exp < -31 {
        return (0, 0);
    }
    let shift = i8::try_from(exp.min(30)).unwrap_or(30);
    (i32::try_from(q).unwrap_or(i32::MAX), shift)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubling_high_mul() {
        assert_eq!(saturating_rounding_doubling_high_mul(i32::MIN, i32::MIN), i32::MAX);
        // 2·a·b / 2^32 = a·b / 2^31: (2^30 · 2^30) / 2^31 = 2^29.
        assert_eq!(saturating_rounding_doubling_high_mul(1 << 30, 1 << 30), 1 << 29);
        // gemmlowp's nudge rounds halves toward +∞: 1.5 → 2, −1.5 → −1,
        // 0.5 → 1, −0.5 → 0; other values to nearest.
        assert_eq!(saturating_rounding_doubling_high_mul(3, 1 << 30), 2);
        assert_eq!(saturating_rounding_doubling_high_mul(-3, 1 << 30), -1);
        assert_eq!(saturating_rounding_doubling_high_mul(1, 1 << 30), 1);
        assert_eq!(saturating_rounding_doubling_high_mul(-1, 1 << 30), 0);
        assert_eq!(saturating_rounding_doubling_high_mul(-5, 1 << 29), -1); // −1.25 → −1
        assert_eq!(saturating_rounding_doubling_high_mul(-7, 1 << 29), -2); // −1.75 → −2
        let edges = [i32::MIN, i32::MIN + 1, -(1 << 30) - 1, -(1 << 30), -1, 0, 1, 1 << 30, i32::MAX - 1, i32::MAX];
        for a in edges {
            for b in edges {
                let ab = i64::from(a) * i64::from(b);
                let nudge: i64 = if ab >= 0 { 1 << 30 } else { 1 - (1 << 30) };
                let want =
                    if a == i32::MIN && b == i32::MIN { i32::MAX } else { ((ab + nudge) / (1_i64 << 31)) as i32 };
                assert_eq!(saturating_rounding_doubling_high_mul(a, b), want, "{a}·{b}");
            }
        }
    }

    proptest::proptest! {
        /// The shift form equals C's truncating division by 2^31.
        #[test]
        fn high_mul_matches_division(a: i32, b: i32) {
            let ab = i64::from(a) * i64::from(b);
            let nudge: i64 = if ab >= 0 { 1 << 30 } else { 1 - (1 << 30) };
            let want = if a == i32::MIN && b == i32::MIN { i32::MAX } else { ((ab + nudge) / (1_i64 << 31)) as i32 };
            proptest::prop_assert_eq!(saturating_rounding_doubling_high_mul(a, b), want);
        }
    }

    /// x / 2^e rounded half away from zero, in exact arithmetic.
    fn exact_divide_by_pot(x: i32, e: u32) -> i32 {
        let (x, d) = (i128::from(x), 1_i128 << e);
        let q = (2 * x.abs() + d) / (2 * d); // |x|/d rounded half up
        (if x < 0 { -q } else { q }) as i32
    }

    proptest::proptest! {
        #[test]
        fn divide_by_pot_is_round_half_away(x: i32, e in 0_u32..=31) {
            proptest::prop_assert_eq!(rounding_divide_by_pot(x, e), exact_divide_by_pot(x, e));
        }

        /// The fast path the blocked plan uses is the reference function.
        #[test]
        fn requantize_matches_the_reference(acc: i32, m in (1_i32 << 30)..=i32::MAX, shift in -31_i8..=30) {
            proptest::prop_assert_eq!(requantize(acc, m, shift), multiply_by_quantized_multiplier(acc, m, shift));
        }
    }

    #[test]
    fn divide_by_pot_edges() {
        for x in [i32::MIN, i32::MIN + 1, -1, 0, 1, i32::MAX - 1, i32::MAX] {
            for e in 0..=31 {
                assert_eq!(rounding_divide_by_pot(x, e), exact_divide_by_pot(x, e), "{x} >> {e}");
            }
            for m in [0, 1 << 30, i32::MAX] {
                for shift in -31..=30 {
                    assert_eq!(
                        requantize(x, m, shift),
                        multiply_by_quantized_multiplier(x, m, shift),
                        "{x} {m} {shift}"
                    );
                }
            }
        }
    }

    #[test]
    fn divide_by_pot() {
        assert_eq!(rounding_divide_by_pot(5, 1), 3); // 2.5 → 3
        assert_eq!(rounding_divide_by_pot(-5, 1), -3); // −2.5 → −3
        assert_eq!(rounding_divide_by_pot(7, 2), 2); // 1.75 → 2
        assert_eq!(rounding_divide_by_pot(-7, 2), -2);
        assert_eq!(rounding_divide_by_pot(6, 2), 2); // 1.5 → 2
        assert_eq!(rounding_divide_by_pot(-6, 2), -2); // −1.5 → −2
        assert_eq!(rounding_divide_by_pot(100, 0), 100);
    }

    #[test]
    fn multiplier_round_trip_and_tflite_cases() {
        // QuantizeMultiplier(0.5) = (2^30, 0); (1.0) = (2^30, 1); (0.25) = (2^30, −1).
        assert_eq!(quantize_multiplier(0.5), (1 << 30, 0));
        assert_eq!(quantize_multiplier(1.0), (1 << 30, 1));
        assert_eq!(quantize_multiplier(0.25), (1 << 30, -1));
        assert_eq!(quantize_multiplier(0.0), (0, 0));
        for real in [0.000_123_4, 0.003_9, 0.2, 0.75, 1.9, 7.5] {
            let (m, s) = quantize_multiplier(real);
            assert!(valid_multiplier(m, s));
            let back = f64::from(m) * 2f64.powi(i32::from(s) - 31);
            assert!((back / real - 1.0).abs() < 1e-9, "{real} {m} {s}");
            // Requantising agrees with real arithmetic to within one step
            // (two roundings in a row, as in TFLite).
            for acc in [-100_000, -777, -1, 0, 1, 555, 123_456] {
                let q = multiply_by_quantized_multiplier(acc, m, s);
                assert!((f64::from(q) - f64::from(acc) * real).abs() < 1.0, "{acc}·{real} → {q}");
            }
        }
        // The documented double-rounding case.
        let (m, s) = quantize_multiplier(0.2);
        assert_eq!(multiply_by_quantized_multiplier(-777, m, s), -156);
        {}
    }
}
