//! Units and conventions shared by every part of hugdrl.
//!
//! * **Handwheel angle** `angle_deg`: degrees, ISO 8855 sign convention
//!   (positive = counter-clockwise = steering to the **left**).
//! * **Action** `alpha`: the paper's normalised steering command
//!   α ∈ [0, 1] (Methods, "action space"): α = 0 is the extreme left wheel
//!   position (+135°), α = 0.5 straight ahead, α = 1 the extreme right
//!   (−135°). "[0, 0.5) denotes the left-turn command and (0.5, 1] the right".
//! * **Time**: `timestamp_us`, microseconds on a monotonic clock (`u64`,
//!   wraps after 584 000 years). Integer time keeps the detector's decisions
//!   exact and identical on the host and the ECU.
//!
//! The trainer stores human labels with [`alpha_from_angle_deg`] and the
//! agent's actions are α, so a human sample and an agent sample in replay are
//! always in the same units (the authors' code stored the human label in
//! CARLA's [−2, 2] steer units, see `shared/paper/authors-code-notes.md`).

/// Handwheel travel either side of centre that spans the action range, in
/// degrees. Paper, Methods: "The extreme rotation angle of the steering wheel
/// is set to ±135 degrees".
pub const HANDWHEEL_RANGE_DEG: f32 = 135.0;

/// Full handwheel travel covered by α ∈ [0, 1], in degrees (2 × 135°).
pub const HANDWHEEL_SPAN_DEG: f32 = 2.0 * HANDWHEEL_RANGE_DEG;

/// Action α for straight ahead (handwheel at 0°).
pub const ALPHA_CENTRE: f32 = 0.5;

/// Microseconds per second.
pub const US_PER_S: u64 = 1_000_000;

/// Converts a handwheel angle (degrees, positive left) to the action α,
/// **without** clamping: ±135° map to 0 and 1, angles beyond map outside.
///
/// A non-finite angle gives a non-finite α; callers that need a valid action
/// use [`alpha_from_angle_deg_saturating`].
#[must_use]
pub fn alpha_from_angle_deg(angle_deg: f32) -> f32 {
    ALPHA_CENTRE - angle_deg / HANDWHEEL_SPAN_DEG
}

/// Converts a handwheel angle (degrees) to α and saturates it to [0, 1].
/// Returns `None` for a non-finite angle.
#[must_use]
pub fn alpha_from_angle_deg_saturating(angle_deg: f32) -> Option<f32> {
    if angle_deg.is_finite() {
        Some(clamp_finite(alpha_from_angle_deg(angle_deg), 0.0, 1.0))
    } else {
        None
    }
}

/// Converts an action α to the handwheel angle in degrees (positive left).
#[must_use]
pub fn angle_deg_from_alpha(alpha: f32) -> f32 {
    (ALPHA_CENTRE - alpha) * HANDWHEEL_SPAN_DEG
}

/// [`alpha_from_angle_deg`] in `f64`, the simulator's precision (every
/// constant is exact in both, so the two agree wherever `f32` can).
#[must_use]
pub fn alpha_from_angle_deg_f64(angle_deg: f64) -> f64 {
    f64::from(ALPHA_CENTRE) - angle_deg / f64::from(HANDWHEEL_SPAN_DEG)
}

/// [`angle_deg_from_alpha`] in `f64`.
#[must_use]
pub fn angle_deg_from_alpha_f64(alpha: f64) -> f64 {
    (f64::from(ALPHA_CENTRE) - alpha) * f64::from(HANDWHEEL_SPAN_DEG)
}

/// Converts a rate of handwheel angle (degrees per second) to a rate of α
/// (per second), as a magnitude: α/s = (deg/s) / 270°.
#[must_use]
pub fn alpha_rate_from_dps(rate_dps: f32) -> f32 {
    rate_dps / HANDWHEEL_SPAN_DEG
}

/// Clamps `x` into `[lo, hi]` without the panic of `f32::clamp` (which
/// asserts `lo <= hi`). A NaN `x` gives `lo`, so NaN never passes through.
/// If `lo > hi` the result is `lo`.
#[must_use]
pub fn clamp_finite(x: f32, lo: f32, hi: f32) -> f32 {
    if x.is_nan() {
        return lo;
    }
    // `f32::max`/`min` return the non-NaN operand: a NaN bound is ignored.
    let y = x.min(hi).max(lo);
    if y.is_nan() {
        lo
    } else {
        y
    }
}

/// Converts seconds to whole microseconds, rounding to nearest and
/// saturating: negative or NaN gives 0.
#[must_use]
pub fn us_from_s(seconds: f32) -> u64 {
    let us = libm::round(f64::from(seconds) * 1e6);
    if us.is_nan() || us <= 0.0 {
        0
    } else {
        // `as` saturates at u64::MAX.
        us as u64
    }
}

/// Converts a duration in microseconds to seconds.
#[must_use]
#[allow(clippy::cast_precision_loss)] // durations here are < 2^53 µs.
pub fn s_from_us(us: u64) -> f64 {
    us as f64 * 1e-6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alpha_convention_matches_paper() {
        assert!((alpha_from_angle_deg(135.0) - 0.0).abs() < 1e-6, "full left is α=0");
        assert!((alpha_from_angle_deg(-135.0) - 1.0).abs() < 1e-6, "full right is α=1");
        assert!((alpha_from_angle_deg(0.0) - 0.5).abs() < 1e-6);
        assert!(alpha_from_angle_deg(10.0) < 0.5, "left turn is α < 0.5");
        for a in [-135.0_f32, -40.0, 0.0, 12.5, 135.0] {
            assert!((angle_deg_from_alpha(alpha_from_angle_deg(a)) - a).abs() < 1e-4);
        }
    }

    #[test]
    fn clamp_never_passes_nan() {
        assert_eq!(clamp_finite(f32::NAN, 0.0, 1.0).to_bits(), 0.0_f32.to_bits());
        assert_eq!(clamp_finite(f32::INFINITY, 0.0, 1.0).to_bits(), 1.0_f32.to_bits());
        assert_eq!(clamp_finite(f32::NEG_INFINITY, 0.0, 1.0).to_bits(), 0.0_f32.to_bits());
        assert_eq!(clamp_finite(0.25, 0.0, 1.0).to_bits(), 0.25_f32.to_bits());
        assert_eq!(alpha_from_angle_deg_saturating(f32::NAN), None);
        assert_eq!(alpha_from_angle_deg_saturating(500.0), Some(0.0));
    }

    #[test]
    fn time_conversions() {
        assert_eq!(us_from_s(0.2), 200_000);
        assert_eq!(us_from_s(-1.0), 0);
        assert_eq!(us_from_s(f32::NAN), 0);
        assert!((s_from_us(50_000) - 0.05).abs() < 1e-12);
    }
}
