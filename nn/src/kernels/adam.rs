//! The Adam step, compiled for each instruction set the CPU has (the same
//! sums on each: the loop has no fused multiply-adds, only wider vectors).

use super::Isa;
#[cfg(target_arch = "x86_64")]
use super::{Avx2Fma, Avx512};

/// One Adam step's constants.
#[derive(Clone, Copy)]
pub(crate) struct AdamStep {
    /// β1.
    pub(crate) b1: f32,
    /// β2.
    pub(crate) b2: f32,
    /// ε.
    pub(crate) eps: f32,
    /// lr / (1 − β1ᵗ).
    pub(crate) step: f32,
    /// 1 / (1 − β2ᵗ).
    pub(crate) inv_bc2: f32,
}

impl AdamStep {
    /// m ← β1 m + (1 − β1) g; v ← β2 v + (1 − β2) g²;
    /// p ← p − step·m / (√(v / (1 − β2ᵗ)) + ε).
    #[inline(always)]
    fn kernel(self, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) {
        for (((p, m), v), g) in p.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(g) {
            *m = self.b1 * *m + (1.0 - self.b1) * g;
            *v = self.b2 * *v + (1.0 - self.b2) * g * g;
            *p -= self.step * *m / ((*v * self.inv_bc2).sqrt() + self.eps);
        }
    }

    /// The step on the best instruction set this CPU has.
    pub(crate) fn apply(self, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) {
        self.apply_on(Isa::detect(), p, m, v, g);
    }

    /// The step on `isa` (results are identical: the loop has no fused
    /// multiply-adds, only wider vectors).
    pub(crate) fn apply_on(self, isa: Isa, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) {
        match isa {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512(token) => self.apply_avx512(token, p, m, v, g),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma(token) => self.apply_avx2(token, p, m, v, g),
            Isa::Portable => self.kernel(p, m, v, g),
        }
    }

    /// The same loop compiled for AVX2 (8 lanes).
    #[cfg(target_arch = "x86_64")]
    fn apply_avx2(self, _cpu: Avx2Fma, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) {
        #[target_feature(enable = "avx2,fma")]
        fn inner(k: AdamStep, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) {
            k.kernel(p, m, v, g);
        }
        // SAFETY: an `Avx2Fma` exists only where the CPU has AVX2 and FMA.
        unsafe { inner(self, p, m, v, g) };
    }

    /// The same loop compiled for AVX-512 (16 lanes; the crate's baseline is
    /// SSE2).
    #[cfg(target_arch = "x86_64")]
    fn apply_avx512(self, _cpu: Avx512, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) {
        #[target_feature(enable = "avx512f")]
        fn inner(k: AdamStep, p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32]) {
            k.kernel(p, m, v, g);
        }
        // SAFETY: an `Avx512` exists only where the CPU has AVX-512F.
        unsafe { inner(self, p, m, v, g) };
    }
}
