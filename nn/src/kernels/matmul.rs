//! Matrix products: `gemm`'s register-blocked kernel where its sums are the
//! same on every CPU, a fixed-order kernel of our own where they are not.
//!
//! `gemm` sums each output of its register-blocked kernel as one chain of
//! fused multiply-adds over k, whatever its vector width, but it takes
//! other paths for matrix-vector and tiny products (its horizontal and
//! `gemv` kernels keep several lane-wide partial sums and reduce them at the
//! end: 8 lanes with AVX2, 16 with AVX-512, so the sums differ in the last
//! bits), and splits k > 512 into blocks sized by the L1 cache. Those
//! shapes ([`ordered_only`]) run [`ordered`] here, and k is split into
//! [`K_BLOCK`]-sized blocks before `gemm` sees it.

use super::Isa;
#[cfg(target_arch = "x86_64")]
use super::{Avx2Fma, Avx512};
use gemm::Parallelism;

/// Smallest product m·n·k (multiply-accumulates) that `gemm` splits over
/// threads: below it the hand-off costs more than it saves (measured with
/// `hugdrl bench td3`: the compact networks' 128×256×256 products run
/// fastest on one thread, the image critic's 128×3601×256 on two).
const PAR_MACS: usize = 1 << 23;

/// The k of one `gemm` call: `gemm` never splits a depth of 512 or less
/// (`gemm-common`'s `kernel_params`: kc ≥ min(k, 512)), so deeper products
/// are summed block by block, in this fixed order, on every CPU.
pub(crate) const K_BLOCK: usize = 512;

/// Largest m·n that `gemm` hands to its horizontal kernel
/// (`gemm-common`'s `gemm_basic_generic`: 16 × 16).
const GEMM_HORIZONTAL_MN: usize = 16 * 16;

/// A strided matrix view over a slice.
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    pub(super) data: &'a [f32],
    pub(super) rows: usize,
    pub(super) cols: usize,
    pub(super) row_stride: usize,
    pub(super) col_stride: usize,
}

impl<'a> View<'a> {
    /// Row-major `rows × cols`: the only constructor, and it checks that
    /// every element the view names lies inside `data` ([`View::t`] keeps
    /// that), which is what [`matmul`]'s call into `gemm` relies on.
    ///
    /// # Panics
    /// If `data` is shorter than `rows × cols`.
    pub(crate) fn rm(data: &'a [f32], rows: usize, cols: usize) -> Self {
        let v = Self { data, rows, cols, row_stride: cols, col_stride: 1 };
        assert!(v.fits(), "engine: a {rows}×{cols} view over {} values", data.len());
        v
    }

    /// The transpose (no copy).
    pub(crate) fn t(self) -> Self {
        Self { rows: self.cols, cols: self.rows, row_stride: self.col_stride, col_stride: self.row_stride, ..self }
    }

    /// Every element the view names lies inside `data`.
    fn fits(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride < self.data.len()
    }

    /// Element (i, j); inside `data` for i < rows, j < cols (the constructor).
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f32 {
        self.data[i * self.row_stride + j * self.col_stride]
    }

    /// The columns `k0..k0 + kb` (no copy).
    pub(super) fn cols_from(self, k0: usize, kb: usize) -> Self {
        let data = &self.data[k0 * self.col_stride..];
        Self { data, cols: kb, ..self }
    }

    /// The rows `k0..k0 + kb` (no copy).
    pub(super) fn rows_from(self, k0: usize, kb: usize) -> Self {
        let data = &self.data[k0 * self.row_stride..];
        Self { data, rows: kb, ..self }
    }
}

/// Shapes whose `gemm` path sums in an order that depends on the CPU.
pub(crate) fn ordered_only(m: usize, n: usize, k: usize) -> bool {
    m <= 1 || n <= 1 || k <= 2 || m * n <= GEMM_HORIZONTAL_MN
}

/// `dst` (row-major `a.rows × b.cols`) = a·b, or `dst + a·b` if `acc`.
/// Each output is Σ_k a_ik·b_kj summed from zero by fused multiply-adds in
/// k order, within blocks of [`K_BLOCK`], the blocks added to `dst` in turn.
pub(crate) fn matmul(dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>, threads: usize) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    // The views lie inside their data (checked by `View::rm`); the shapes
    // must agree and `dst` hold the product.
    assert!(b.rows == k && dst.len() >= m * n, "engine: matmul extents");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !acc {
            dst[..m * n].fill(0.0);
        }
        return;
    }
    let mut k0 = 0;
    while k0 < k {
        let kb = K_BLOCK.min(k - k0);
        let (ab, bb) = (a.cols_from(k0, kb), b.rows_from(k0, kb));
        let acc_block = acc || k0 > 0;
        if ordered_only(m, n, kb) {
            ordered(Isa::detect(), dst, acc_block, ab, bb);
        } else {
            gemm_block(dst, acc_block, ab, bb, threads);
        }
        k0 += kb;
    }
}

/// One `gemm` call, k ≤ [`K_BLOCK`], a shape outside [`ordered_only`].
fn gemm_block(dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>, threads: usize) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let par = if threads > 1 && m * n * k >= PAR_MACS { Parallelism::Rayon(threads) } else { Parallelism::None };
    // SAFETY: every element gemm reads lies inside a and b (their
    // constructor, `View::rm`, and `cols_from` / `rows_from`, which keep
    // the block inside the view) and every one it writes inside dst (m·n
    // row-major elements, asserted by `matmul`); `dst` is a unique borrow,
    // so it aliases neither input.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            acc,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

/// [`ordered_kernel`] on `isa` (the same sums on each: the chains are
/// per output, only their interleaving differs).
pub(super) fn ordered(isa: Isa, dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512(cpu) => ordered_avx512(cpu, dst, acc, a, b),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma(cpu) => ordered_avx2(cpu, dst, acc, a, b),
        Isa::Portable => ordered_kernel(dst, acc, a, b),
    }
}

#[cfg(target_arch = "x86_64")]
fn ordered_avx2(_cpu: Avx2Fma, dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>) {
    #[target_feature(enable = "avx2,fma")]
    fn inner(dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>) {
        ordered_kernel(dst, acc, a, b);
    }
    // SAFETY: an `Avx2Fma` exists only where the CPU has AVX2 and FMA.
    unsafe { inner(dst, acc, a, b) };
}

#[cfg(target_arch = "x86_64")]
fn ordered_avx512(_cpu: Avx512, dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>) {
    #[target_feature(enable = "avx512f,fma")]
    fn inner(dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>) {
        ordered_kernel(dst, acc, a, b);
    }
    // SAFETY: an `Avx512` exists only where the CPU has AVX-512F (which
    // implies FMA).
    unsafe { inner(dst, acc, a, b) };
}

/// The fixed-order product: `s = fma(a_ik, b_kj, s)` for k = 0, 1, …, from
/// s = 0, then `dst = s` (or `dst + s`). Blocks of outputs keep enough
/// chains in flight to hide the FMA latency: 4 rows × 8 columns, a row ×
/// 32 columns for a single row (the policy acting on one observation), 8
/// rows at a time for a single column (the networks' output layers).
///
/// The networks' one-output layers have faster forms of the same chains:
/// a depth of one (the output layer's input gradient) is a row of
/// products per output row; a single column over a transposed `a` (the
/// output layer's weight gradient, `xᵀ·g`) keeps one chain per row in a
/// vector lane; a single column over a row-major `a` (the output layer's
/// forward pass, the critic's action-column gradient) runs 16 scalar
/// chains over rows read as slices.
#[inline(always)]
fn ordered_kernel(dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>) {
    let (m, n) = (a.rows, b.cols);
    if a.cols == 1 && b.col_stride == 1 {
        outer_products(dst, acc, a, b);
    } else if n == 1 && a.row_stride == 1 {
        column_lanes(dst, acc, a, b);
    } else if n == 1 && a.col_stride == 1 && b.row_stride == 1 {
        row_chains(dst, acc, a, b);
    } else if n < 8 {
        blocks::<8, 1>(dst, acc, a, b);
    } else if m < 4 {
        blocks::<1, 32>(dst, acc, a, b);
    } else {
        blocks::<4, 8>(dst, acc, a, b);
    }
}

/// [`ordered_kernel`] in blocks of up to `R` × `C` outputs.
#[inline(always)]
fn blocks<const R: usize, const C: usize>(dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    for i0 in (0..m).step_by(R) {
        let rb = R.min(m - i0);
        for j0 in (0..n).step_by(C) {
            let cb = C.min(n - j0);
            let mut s = [[0.0_f32; C]; R];
            for kk in 0..k {
                let mut bv = [0.0_f32; C];
                for (c, v) in bv.iter_mut().enumerate().take(cb) {
                    *v = b.at(kk, j0 + c);
                }
                for (r, s) in s.iter_mut().enumerate().take(rb) {
                    let av = a.at(i0 + r, kk);
                    for (s, &bv) in s.iter_mut().zip(&bv) {
                        *s = av.mul_add(bv, *s);
                    }
                }
            }
            for (r, s) in s.iter().enumerate().take(rb) {
                for (c, &s) in s.iter().enumerate().take(cb) {
                    let d = &mut dst[(i0 + r) * n + j0 + c];
                    *d = if acc { *d + s } else { s };
                }
            }
        }
    }
}

/// `a.cols == 1`, `b`'s row contiguous: each output is one product
/// (`fma(a, b, 0)`, the chain of one term).
#[inline(always)]
fn outer_products(dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>) {
    let (m, n) = (a.rows, b.cols);
    let brow = &b.data[..n];
    for (i, drow) in dst.chunks_exact_mut(n).take(m).enumerate() {
        let ai = a.at(i, 0);
        for (d, &bv) in drow.iter_mut().zip(brow) {
            let s = ai.mul_add(bv, 0.0);
            *d = if acc { *d + s } else { s };
        }
    }
}

/// `b.cols == 1`, `a` transposed (its column `kk` contiguous over rows):
/// [`LANES`] rows' chains side by side in vector lanes, each in k order.
#[inline(always)]
fn column_lanes(dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>) {
    const LANES: usize = 64;
    let (m, k) = (a.rows, a.cols);
    for i0 in (0..m).step_by(LANES) {
        let rb = LANES.min(m - i0);
        let mut s = [0.0_f32; LANES];
        for kk in 0..k {
            let bv = b.at(kk, 0);
            // Inside `data`: i0 + rb − 1 + kk·col_stride is an element of the view.
            let col = &a.data[i0 + kk * a.col_stride..][..rb];
            for (s, &x) in s.iter_mut().zip(col) {
                *s = x.mul_add(bv, *s);
            }
        }
        for (d, &s) in dst[i0..i0 + rb].iter_mut().zip(&s) {
            *d = if acc { *d + s } else { s };
        }
    }
}

/// `b.cols == 1` and contiguous, `a` row-major: 8 rows' chains at a time
/// (enough to cover the FMA latency, few enough to keep every row's
/// pointer in a register), each row and `b` read as slices.
#[inline(always)]
fn row_chains(dst: &mut [f32], acc: bool, a: View<'_>, b: View<'_>) {
    const R: usize = 8;
    let (m, k) = (a.rows, a.cols);
    let bcol = &b.data[..k];
    let row = |i: usize| &a.data[i * a.row_stride..][..k];
    let mut i0 = 0;
    while i0 + R <= m {
        let [r0, r1, r2, r3, r4, r5, r6, r7]: [&[f32]; R] = std::array::from_fn(|r| row(i0 + r));
        let mut s = [0.0_f32; R];
        for (kk, &bv) in bcol.iter().enumerate() {
            // Every row is k long: the indices need no check past the first.
            let x = [r0[kk], r1[kk], r2[kk], r3[kk], r4[kk], r5[kk], r6[kk], r7[kk]];
            for (s, x) in s.iter_mut().zip(x) {
                *s = x.mul_add(bv, *s);
            }
        }
        for (d, &s) in dst[i0..i0 + R].iter_mut().zip(&s) {
            *d = if acc { *d + s } else { s };
        }
        i0 += R;
    }
    for (i, d) in dst.iter_mut().enumerate().take(m).skip(i0) {
        let s = row(i).iter().zip(bcol).fold(0.0_f32, |s, (&x, &bv)| x.mul_add(bv, s));
        *d = if acc { *d + s } else { s };
    }
}
