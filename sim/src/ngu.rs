//! Shaping scheme 2: NGU-style novelty (paper Eq. 21, after Badia et al.,
//! "Never Give Up", ICLR 2020).
//!
//! F² = r_episode · min(max(α_t, 1), L), with the life-long novelty
//! α_t = 1 + (err_t − μ_err)/σ_err from a random network distillation pair
//! (a fixed random embedding f(·|ψ) and a predictor f(·) trained online to
//! match it; err is their distance), and the episodic novelty
//! r_episode = 1/(√(Σ_k K(e, e_k)) + c) over the k nearest embeddings seen in
//! this episode, K(x, y) = ε/(d²(x, y)/d̄² + ε).
//!
//! Here both networks act on the compact vector observation (27 → 32 → 16,
//! tanh; the paper used a CNN on the image, Supplementary Table 8), written
//! out in plain Rust because they are tiny and must step inside the
//! simulator at a million steps per second. The predictor learns with SGD at
//! the paper's NGU learning rate 1e-4.

use crate::math as M;
use crate::rng::Rng;
use crate::OBS_DIM;

const HIDDEN: usize = 32;
const EMBED: usize = 16;
/// L, the cap of α_t (NGU: 5).
pub const L_MAX: f64 = 5.0;
/// Neighbours in the episodic memory (NGU: 10).
pub const K_NEIGHBOURS: usize = 10;
/// Kernel ε (NGU: 1e-3).
pub const KERNEL_EPS: f64 = 1e-3;
/// Pseudo-count constant c (NGU: 1e-3).
pub const PSEUDO_C: f64 = 1e-3;
/// Predictor learning rate (Supplementary Table 8: 0.0001).
pub const LEARNING_RATE: f64 = 1e-4;

#[derive(Clone, Debug)]
struct Mlp {
    w1: Vec<f64>,
    b1: Vec<f64>,
    w2: Vec<f64>,
    b2: Vec<f64>,
}

impl Mlp {
    fn random(rng: &mut Rng) -> Self {
        let he = |fan_in: usize| (2.0 / fan_in as f64).sqrt();
        Self {
            w1: (0..HIDDEN * OBS_DIM).map(|_| rng.normal() * he(OBS_DIM)).collect(),
            b1: vec![0.0; HIDDEN],
            w2: (0..EMBED * HIDDEN).map(|_| rng.normal() * he(HIDDEN)).collect(),
            b2: vec![0.0; EMBED],
        }
    }

    fn forward(&self, x: &[f64; OBS_DIM], h: &mut [f64; HIDDEN], y: &mut [f64; EMBED]) {
        for (j, hj) in h.iter_mut().enumerate() {
            let row = &self.w1[j * OBS_DIM..(j + 1) * OBS_DIM];
            *hj = M::tanh(self.b1[j] + row.iter().zip(x).map(|(w, v)| w * v).sum::<f64>());
        }
        for (k, yk) in y.iter_mut().enumerate() {
            let row = &self.w2[k * HIDDEN..(k + 1) * HIDDEN];
            *yk = self.b2[k] + row.iter().zip(h.iter()).map(|(w, v)| w * v).sum::<f64>();
        }
    }
}

/// Running mean and variance (Welford).
#[derive(Clone, Copy, Debug, Default)]
struct Running {
    n: f64,
    mean: f64,
    m2: f64,
}

impl Running {
    fn push(&mut self, x: f64) {
        self.n += 1.0;
        let d = x - self.mean;
        self.mean += d / self.n;
        self.m2 += d * (x - self.mean);
    }
    fn sd(&self) -> f64 {
        if self.n > 1.0 {
            (self.m2 / (self.n - 1.0)).sqrt()
        } else {
            0.0
        }
    }
}

/// The novelty model: fixed target, trained predictor, episodic memory.
#[derive(Clone, Debug)]
pub struct Ngu {
    target: Mlp,
    predictor: Mlp,
    err: Running,
    dist: Running,
    memory: Vec<[f64; EMBED]>,
}

impl Ngu {
    /// A model with its random networks drawn from `seed`.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        let mut rng = Rng::seed_from_u64(seed);
        Self {
            target: Mlp::random(&mut rng),
            predictor: Mlp::random(&mut rng),
            err: Running::default(),
            dist: Running::default(),
            memory: Vec::new(),
        }
    }

    /// Clears the episodic memory.
    pub fn start_episode(&mut self) {
        self.memory.clear();
    }

    /// F² for the observation of s′ (unscaled), and one predictor update.
    pub fn bonus(&mut self, obs: &[f32; OBS_DIM]) -> f64 {
        let x: [f64; OBS_DIM] = std::array::from_fn(|i| f64::from(obs[i]) / 10.0);
        let (mut ht, mut yt) = ([0.0; HIDDEN], [0.0; EMBED]);
        self.target.forward(&x, &mut ht, &mut yt);
        let (mut hp, mut yp) = ([0.0; HIDDEN], [0.0; EMBED]);
        self.predictor.forward(&x, &mut hp, &mut yp);
        let err = yt.iter().zip(&yp).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
        // Life-long novelty α_t.
        self.err.push(err);
        let sd = self.err.sd();
        let alpha = if sd > 0.0 { 1.0 + (err - self.err.mean) / sd } else { 1.0 };
        let modulator = alpha.clamp(1.0, L_MAX);
        // Episodic novelty over the k nearest embeddings of this episode.
        let mut d2: Vec<f64> =
            self.memory.iter().map(|m| m.iter().zip(&yt).map(|(a, b)| (a - b) * (a - b)).sum()).collect();
        d2.sort_by(f64::total_cmp);
        d2.truncate(K_NEIGHBOURS);
        for &d in &d2 {
            self.dist.push(d);
        }
        let mean_d2 = self.dist.mean.max(1e-12);
        let sum_k: f64 = d2.iter().map(|d| KERNEL_EPS / (d / mean_d2 + KERNEL_EPS)).sum();
        let r_episode = 1.0 / (sum_k.sqrt() + PSEUDO_C);
        self.memory.push(yt);
        // SGD on ½‖f(x) − f(x|ψ)‖² for the predictor.
        let mut gh = [0.0; HIDDEN];
        for k in 0..EMBED {
            let g = yp[k] - yt[k];
            self.predictor.b2[k] -= LEARNING_RATE * g;
            for j in 0..HIDDEN {
                gh[j] += g * self.predictor.w2[k * HIDDEN + j];
                self.predictor.w2[k * HIDDEN + j] -= LEARNING_RATE * g * hp[j];
            }
        }
        for j in 0..HIDDEN {
            let g = gh[j] * (1.0 - hp[j] * hp[j]);
            self.predictor.b1[j] -= LEARNING_RATE * g;
            for (w, xi) in self.predictor.w1[j * OBS_DIM..(j + 1) * OBS_DIM].iter_mut().zip(&x) {
                *w -= LEARNING_RATE * g * xi;
            }
        }
        // The first visit of a state has no neighbours: bounded by 1/c, so cap it.
        (r_episode * modulator).min(L_MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_states_lose_their_novelty() {
        let mut n = Ngu::new(1);
        let a = [0.5_f32; OBS_DIM];
        let mut b = [0.0_f32; OBS_DIM];
        b[0] = -3.0;
        let first = n.bonus(&a);
        let mut last = first;
        for _ in 0..50 {
            last = n.bonus(&a);
        }
        assert!(last < first, "{last} < {first}");
        let fresh = n.bonus(&b);
        assert!(fresh > last, "a new state is novel again: {fresh} > {last}");
        n.start_episode();
        assert!(n.bonus(&a) > last, "episodic memory cleared");
    }
}
