//! The transcendental functions of every host crate, from the `libm` crate
//! (Rust's port of musl's): the same bits on every machine and platform.
//! `f64::sin` and its kin call the C library, whose results differ in the
//! last bits between its versions and between its FMA and plain variants
//! (glibc picks one per CPU), and a training run amplifies a last-bit
//! difference into another policy. `sqrt` stays the instruction (IEEE 754
//! rounds it exactly everywhere).

/// sin x.
#[inline]
#[must_use]
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}

/// cos x.
#[inline]
#[must_use]
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}

/// (sin x, cos x).
#[inline]
#[must_use]
pub fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}

/// tan x.
#[inline]
#[must_use]
pub fn tan(x: f64) -> f64 {
    libm::tan(x)
}

/// atan x.
#[inline]
#[must_use]
pub fn atan(x: f64) -> f64 {
    libm::atan(x)
}

/// atan2(y, x).
#[inline]
#[must_use]
pub fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}

/// eˣ.
#[inline]
#[must_use]
pub fn exp(x: f64) -> f64 {
    libm::exp(x)
}

/// ln x.
#[inline]
#[must_use]
pub fn ln(x: f64) -> f64 {
    libm::log(x)
}

/// tanh x.
#[inline]
#[must_use]
pub fn tanh(x: f64) -> f64 {
    libm::tanh(x)
}

/// sin x in f32.
#[inline]
#[must_use]
pub fn sinf(x: f32) -> f32 {
    libm::sinf(x)
}

/// cos x in f32.
#[inline]
#[must_use]
pub fn cosf(x: f32) -> f32 {
    libm::cosf(x)
}

/// eˣ in f32.
#[inline]
#[must_use]
pub fn expf(x: f32) -> f32 {
    libm::expf(x)
}

/// tanh x in f32.
#[inline]
#[must_use]
pub fn tanhf(x: f32) -> f32 {
    libm::tanhf(x)
}

/// xʸ in f32.
#[inline]
#[must_use]
pub fn powf(x: f32, y: f32) -> f32 {
    libm::powf(x, y)
}

#[cfg(test)]
mod tests {
    #[test]
    fn values_are_libm_s() {
        // A few values any correct implementation gives to the last bit.
        assert_eq!(super::sin(0.0), 0.0);
        assert_eq!(super::cos(0.0), 1.0);
        assert_eq!(super::exp(0.0), 1.0);
        assert_eq!(super::tanhf(0.0), 0.0);
        assert_eq!(super::sin_cos(0.5), (libm::sin(0.5), libm::cos(0.5)));
        assert!((super::atan2(1.0, 1.0) - std::f64::consts::FRAC_PI_4).abs() < 1e-15);
        assert!((super::powf(2.0, 10.0) - 1024.0).abs() < 1e-3);
    }
}
