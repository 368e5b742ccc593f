//! Calibration-aware rounding of int8 weights: GPTQ (Frantar, Ashkboos,
//! Hoefler, Alistarh, "GPTQ: Accurate post-training quantization for
//! generative pre-trained transformers", ICLR 2023; the optimal-brain-
//! quantiser update of Frantar & Alistarh 2022) and bias correction (Nagel,
//! van Baalen, Blankevoort, Welling, "Data-free quantization through weight
//! equalization and bias correction", ICCV 2019).
//!
//! Rounding each weight to its nearest int8 level minimises the error of
//! the weights; what the policy needs small is the error of each layer's
//! *output* on the inputs it really sees. With H = Σ x xᵀ over calibration
//! inputs x of a layer, the output error of one row is Δwᵀ H Δw. GPTQ rounds
//! the inputs' columns one at a time and spreads each rounding error over
//! the columns not yet rounded, weighted by the inverse Hessian, so that
//! later columns compensate for earlier ones. Bias correction then removes
//! the mean output shift that is left.
//!
//! The grid is the export's: symmetric per output channel, scale s_o =
//! max|w_o| / 127, levels q ∈ [−127, 127]; the rounded weights are s_o·q
//! exactly, so [`crate::quantize()`] recovers q.

/// GPTQ's damping: this share of the Hessian's mean diagonal is added to
/// the diagonal (the reference implementation's `percdamp` default, 0.01),
/// which keeps the inverse finite for correlated or rare inputs.
pub const DAMPING: f64 = 0.01;

/// Largest int8 weight level (symmetric: −127..=127, as TFLite).
pub const INT8_WEIGHT_MAX: f32 = 127.0;
const Q_MAX: f64 = INT8_WEIGHT_MAX as f64;

/// The scale of a channel whose largest |w| is `max_abs`: max|w| / 127
/// (1 for an all-zero channel).
#[must_use]
pub fn channel_scale(max_abs: f32) -> f32 {
    if max_abs > 0.0 {
        max_abs / INT8_WEIGHT_MAX
    } else {
        1.0
    }
}

/// The nearest level of `v` on the grid of scale `s_w`, clamped to
/// ±[`INT8_WEIGHT_MAX`] (an integer, as f32).
#[must_use]
pub fn weight_level(v: f32, s_w: f32) -> f32 {
    (v / s_w).round().clamp(-INT8_WEIGHT_MAX, INT8_WEIGHT_MAX)
}

/// The second moment H = Σ x xᵀ of a layer's inputs (n × n, row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct Hessian {
    n: usize,
    h: Vec<f64>,
    count: u64,
}

impl Hessian {
    /// An empty sum for inputs of length `n`.
    #[must_use]
    pub fn new(n: usize) -> Self {
        Self { n, h: vec![0.0; n * n], count: 0 }
    }

    /// Adds one input (its first `n` elements).
    pub fn add(&mut self, x: &[f32]) {
        let n = self.n;
        for (i, &xi) in x.iter().take(n).enumerate() {
            if xi == 0.0 {
                continue; // ReLU outputs are mostly zero: skip their rows.
            }
            let row = &mut self.h[i * n..(i + 1) * n];
            for (hij, &xj) in row.iter_mut().zip(x) {
                *hij += f64::from(xi) * f64::from(xj);
            }
        }
        self.count += 1;
    }

    /// Inputs added.
    #[must_use]
    pub fn count(&self) -> u64 {
        self.count
    }
}

/// Per-output-channel scales of `w` (out × n): max|w_o| / 127 (1 for a
/// zero row).
#[must_use]
pub fn channel_scales(w: &[f32], out: usize) -> Vec<f32> {
    let per = w.len() / out.max(1);
    (0..out).map(|o| channel_scale(w[o * per..(o + 1) * per].iter().fold(0.0_f32, |m, v| m.max(v.abs())))).collect()
}

fn nearest(v: f64, s: f64) -> f64 {
    (v / s).round().clamp(-Q_MAX, Q_MAX) * s
}

/// Round to nearest on the grid of `scales`.
#[must_use]
pub fn round_nearest(w: &[f32], scales: &[f32]) -> Vec<f32> {
    let per = w.len() / scales.len().max(1);
    w.iter().enumerate().map(|(k, &v)| nearest(f64::from(v), f64::from(scales[k / per.max(1)])) as f32).collect()
}

/// Cholesky factor L (lower, row-major) of the symmetric positive definite
/// `a` (n × n); `None` if it is not positive definite.
fn cholesky(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s = a[i * n + j] - (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    Some(l)
}

/// The inverse of the SPD `a` from its Cholesky factor: A⁻¹ = L⁻ᵀ L⁻¹.
fn spd_inverse(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let l = cholesky(a, n)?;
    // M = L⁻¹ by forward substitution, column by column of the identity.
    let mut m = vec![0.0; n * n];
    for c in 0..n {
        for i in c..n {
            let rhs = if i == c { 1.0 } else { 0.0 };
            let s = rhs - (c..i).map(|k| l[i * n + k] * m[k * n + c]).sum::<f64>();
            m[i * n + c] = s / l[i * n + i];
        }
    }
    let mut inv = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let v = (i..n).map(|k| m[k * n + i] * m[k * n + j]).sum::<f64>();
            inv[i * n + j] = v;
            inv[j * n + i] = v;
        }
    }
    Some(inv)
}

/// GPTQ rounding of `w` (out × n, row-major) onto the grid of `scales`
/// with the input moment `h`. Falls back to [`round_nearest`] when the
/// damped Hessian cannot be factored (no calibration input, say).
#[must_use]
pub fn gptq_round(w: &[f32], scales: &[f32], h: &Hessian) -> Vec<f32> {
    let n = h.n;
    let out = scales.len();
    if n == 0 || h.count == 0 || w.len() != n * out {
        return round_nearest(w, scales);
    }
    let mut hd = h.h.clone();
    let mean_diag = (0..n).map(|i| hd[i * n + i]).sum::<f64>() / n as f64;
    for i in 0..n {
        // An input that never fired: its weights cannot matter; a unit
        // diagonal keeps the factorisation defined.
        if hd[i * n + i] == 0.0 {
            hd[i * n + i] = 1.0;
        }
        hd[i * n + i] += DAMPING * mean_diag.max(f64::MIN_POSITIVE);
    }
    // U upper with H⁻¹ = Uᵀ U (GPTQ's `cholesky(H⁻¹, upper=True)`): U = Lᵀ
    // for the lower factor L of H⁻¹.
    let Some(u_t) = spd_inverse(&hd, n).and_then(|inv| cholesky(&inv, n)) else {
        return round_nearest(w, scales);
    };
    let u = |i: usize, j: usize| u_t[j * n + i];
    let mut rounded = Vec::with_capacity(w.len());
    for (o, &s) in scales.iter().enumerate() {
        let s = f64::from(s);
        let mut row: Vec<f64> = w[o * n..(o + 1) * n].iter().map(|&v| f64::from(v)).collect();
        for i in 0..n {
            let q = nearest(row[i], s);
            let err = (row[i] - q) / u(i, i);
            row[i] = q;
            for (j, rj) in row.iter_mut().enumerate().skip(i + 1) {
                *rj -= err * u(i, j);
            }
        }
        rounded.extend(row.iter().map(|&v| v as f32));
    }
    rounded
}

/// Bias correction: the mean, over paired inputs, of the float layer's
/// pre-activation `w·x_float` minus the quantised one's `w_q·x_quant`, per
/// output (add it to the bias).
#[must_use]
pub fn bias_correction(w: &[f32], wq: &[f32], out: usize, x_float: &[Vec<f32>], x_quant: &[Vec<f32>]) -> Vec<f32> {
    let n = w.len() / out.max(1);
    let mut d = vec![0.0_f64; out];
    for (xf, xq) in x_float.iter().zip(x_quant) {
        for (o, dv) in d.iter_mut().enumerate() {
            let f: f64 = w[o * n..(o + 1) * n].iter().zip(xf).map(|(&a, &b)| f64::from(a) * f64::from(b)).sum();
            let g: f64 = wq[o * n..(o + 1) * n].iter().zip(xq).map(|(&a, &b)| f64::from(a) * f64::from(b)).sum();
            *dv += f - g;
        }
    }
    let m = x_float.len().min(x_quant.len()).max(1) as f64;
    d.iter().map(|v| (v / m) as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use hugdrl_sim::rng::Rng;

    #[test]
    fn inverse_of_a_hand_worked_matrix() {
        // A = [[4, 2], [2, 3]]: det 8, A⁻¹ = [[3, −2], [−2, 4]] / 8.
        let inv = spd_inverse(&[4.0, 2.0, 2.0, 3.0], 2).unwrap();
        let want = [0.375, -0.25, -0.25, 0.5];
        for (a, b) in inv.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{inv:?}");
        }
        assert!(cholesky(&[1.0, 2.0, 2.0, 1.0], 2).is_none(), "indefinite");
    }

    /// Output error Σ_x (w·x − w_q·x)² over the inputs.
    fn output_sse(w: &[f32], wq: &[f32], n: usize, xs: &[Vec<f32>]) -> f64 {
        xs.iter()
            .map(|x| {
                (0..w.len() / n)
                    .map(|o| {
                        let d: f64 = (0..n).map(|i| f64::from(w[o * n + i] - wq[o * n + i]) * f64::from(x[i])).sum();
                        d * d
                    })
                    .sum::<f64>()
            })
            .sum()
    }

    #[test]
    fn gptq_lowers_the_output_error_of_correlated_inputs() {
        // Correlated inputs (a shared factor plus noise), as the features
        // of a driving observation are; 8 outputs × 16 inputs.
        let (n, out) = (16, 8);
        let mut rng = Rng::seed_from_u64(3);
        let xs: Vec<Vec<f32>> = (0..400)
            .map(|_| {
                let f = rng.range(-1.0, 1.0);
                (0..n).map(|i| (f * (1.0 + 0.1 * i as f64) + 0.2 * rng.range(-1.0, 1.0)) as f32).collect()
            })
            .collect();
        let w: Vec<f32> = (0..n * out).map(|_| rng.range(-0.5, 0.5) as f32).collect();
        let scales = channel_scales(&w, out);
        let mut h = Hessian::new(n);
        xs.iter().for_each(|x| h.add(x));
        assert_eq!(h.count(), 400);
        let rtn = round_nearest(&w, &scales);
        let g = gptq_round(&w, &scales, &h);
        // On the grid, within the int8 range.
        for (k, v) in g.iter().enumerate() {
            let q = f64::from(*v) / f64::from(scales[k / n]);
            assert!((q - q.round()).abs() < 1e-3 && q.abs() <= 127.0 + 1e-3, "{q}");
        }
        let (e_rtn, e_gptq) = (output_sse(&w, &rtn, n, &xs), output_sse(&w, &g, n, &xs));
        assert!(e_gptq < 0.7 * e_rtn, "GPTQ {e_gptq} vs nearest {e_rtn}");
        // No calibration: nearest rounding.
        assert_eq!(gptq_round(&w, &scales, &Hessian::new(n)), rtn);
    }

    #[test]
    fn bias_correction_removes_the_mean_shift() {
        // w = [1, 1], w_q = [1, 0.5]; inputs x = (1, 2) and (3, 2): the
        // float outputs 3 and 5, the quantised 2 and 4: correction +1.
        let xs = vec![vec![1.0, 2.0], vec![3.0, 2.0]];
        let c = bias_correction(&[1.0, 1.0], &[1.0, 0.5], 1, &xs, &xs);
        assert_eq!(c, vec![1.0]);
    }
}
