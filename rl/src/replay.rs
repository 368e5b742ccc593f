//! The experience replay buffer of Eq. 11: D = {s_t, a_t, r_t, done, s_t+1, I(s_t)}.
//!
//! `a_t` is the action that was *applied* (Eq. 2a): the human's α when
//! I = 1, the agent's α (with exploration noise) otherwise, both in the
//! actor's output units (α ∈ [0, 1]). `done` is set only for a terminal
//! state (success or failure), never for a time-limit truncation, so the
//! critic target does not bootstrap through crashes and does bootstrap past
//! the time limit. Both are bugs of the authors' published code that this
//! buffer's contract rules out.
//!
//! A stored transition may span k ≥ 1 steps ([`NStepWindow`]): r is then the
//! discounted sum r_t + γ r_t+1 + … + γ^(k−1) r_t+k−1, s′ is s_t+k, and the
//! critic target discounts the bootstrap by γ^k instead of γ.

use hugdrl_sim::rng::Rng;
use hugdrl_sim::{Normaliser, ObsKind};
use serde::{Deserialize, Serialize};

/// A ring buffer of transitions with a fixed capacity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Replay {
    capacity: usize,
    obs_dim: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    done: Vec<f32>,
    human: Vec<f32>,
    steps: Vec<f32>,
}

/// One transition to store.
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    /// s_t (normalised as the networks see it).
    pub obs: &'a [f32],
    /// a_t applied, α ∈ [0, 1].
    pub action: f32,
    /// r_t.
    pub reward: f32,
    /// s_t+1 is terminal.
    pub done: bool,
    /// s_t+1.
    pub next_obs: &'a [f32],
    /// I(s_t).
    pub human: bool,
    /// Steps k the transition spans (1: the paper's one-step transition).
    pub steps: u32,
}

/// A sampled minibatch, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// Rows.
    pub len: usize,
    /// `[len, obs_dim]`.
    pub obs: Vec<f32>,
    /// `[len]`.
    pub action: Vec<f32>,
    /// `[len]`.
    pub reward: Vec<f32>,
    /// `[len]`, 1 for terminal.
    pub done: Vec<f32>,
    /// `[len, obs_dim]`.
    pub next_obs: Vec<f32>,
    /// `[len]`, I(s_t) as 0/1.
    pub human: Vec<f32>,
    /// `[len]`, steps k each row spans (the bootstrap is discounted by γ^k).
    pub steps: Vec<f32>,
}

impl Replay {
    /// An empty buffer for `capacity` transitions of `obs_dim` features.
    /// Memory grows with use up to the capacity.
    #[must_use]
    pub fn new(capacity: usize, obs_dim: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            obs_dim,
            len: 0,
            next: 0,
            obs: Vec::new(),
            next_obs: Vec::new(),
            action: Vec::new(),
            reward: Vec::new(),
            done: Vec::new(),
            human: Vec::new(),
            steps: Vec::new(),
        }
    }

    /// Stored transitions.
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Nothing stored.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Features per observation.
    #[must_use]
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Transitions stored with I = 1.
    #[must_use]
    pub fn human_count(&self) -> usize {
        self.human.iter().filter(|&&h| h > 0.5).count()
    }

    /// Adds a transition, overwriting the oldest when full.
    ///
    /// # Panics
    /// If an observation does not have `obs_dim` features (a caller bug).
    pub fn push(&mut self, t: Transition<'_>) {
        assert_eq!(t.obs.len(), self.obs_dim, "observation length");
        assert_eq!(t.next_obs.len(), self.obs_dim, "next observation length");
        let (d, i) = (self.obs_dim, self.next);
        if self.len < self.capacity && i == self.action.len() {
            self.obs.extend_from_slice(t.obs);
            self.next_obs.extend_from_slice(t.next_obs);
            self.action.push(t.action);
            self.reward.push(t.reward);
            self.done.push(f32::from(u8::from(t.done)));
            self.human.push(f32::from(u8::from(t.human)));
            self.steps.push(t.steps.max(1) as f32);
        } else {
            self.obs[i * d..(i + 1) * d].copy_from_slice(t.obs);
            self.next_obs[i * d..(i + 1) * d].copy_from_slice(t.next_obs);
            self.action[i] = t.action;
            self.reward[i] = t.reward;
            self.done[i] = f32::from(u8::from(t.done));
            self.human[i] = f32::from(u8::from(t.human));
            self.steps[i] = t.steps.max(1) as f32;
        }
        self.next = (i + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Samples `n` transitions uniformly with replacement into `out`.
    pub fn sample_into(&self, n: usize, rng: &mut Rng, out: &mut Batch) {
        let idx: Vec<usize> = (0..n).map(|_| rng.below(self.len.max(1) as u64) as usize).collect();
        self.gather_into(&idx, out);
    }

    /// The transitions at `idx` into `out`.
    pub fn gather_into(&self, idx: &[usize], out: &mut Batch) {
        let d = self.obs_dim;
        out.len = idx.len();
        for v in [
            &mut out.obs,
            &mut out.next_obs,
            &mut out.action,
            &mut out.reward,
            &mut out.done,
            &mut out.human,
            &mut out.steps,
        ] {
            v.clear();
        }
        for &i in idx {
            out.obs.extend_from_slice(&self.obs[i * d..(i + 1) * d]);
            out.next_obs.extend_from_slice(&self.next_obs[i * d..(i + 1) * d]);
            out.action.push(self.action[i]);
            out.reward.push(self.reward[i]);
            out.done.push(self.done[i]);
            out.human.push(self.human[i]);
            out.steps.push(self.steps[i]);
        }
    }

    /// Indices of every stored human-labelled transition (for behaviour
    /// cloning on the human's labels).
    #[must_use]
    pub fn human_indices(&self) -> Vec<usize> {
        (0..self.len).filter(|&i| self.human[i] > 0.5).collect()
    }
}

/// Turns the consecutive steps of one episode into k-step transitions
/// (k = n, or fewer at the episode's end): with human guidance the next
/// n − 1 actions of a human sample are the human's too, so its return shows
/// the value of the whole manoeuvre, which a one-step target bootstrapped
/// with the agent's own μ′ cannot (Hester et al. 2018, DQfD, use n-step
/// returns for this reason). n = 1 stores every step as it comes.
#[derive(Clone, Debug)]
pub struct NStepWindow {
    n: usize,
    gamma: f32,
    pending: std::collections::VecDeque<Pending>,
}

#[derive(Clone, Debug)]
struct Pending {
    obs: Vec<f32>,
    action: f32,
    reward: f32,
    human: bool,
}

impl NStepWindow {
    /// A window of `n` steps (at least 1) discounted by `gamma`.
    #[must_use]
    pub fn new(n: usize, gamma: f32) -> Self {
        Self { n: n.max(1), gamma, pending: std::collections::VecDeque::new() }
    }

    /// Steps held back (not yet stored).
    #[must_use]
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Adds one step (a one-step transition) and stores every transition it
    /// completes in `replay`. `episode_over` (termination, truncation or the
    /// step budget) flushes the window: each held step is stored with the
    /// steps that remain, `done` as this step's.
    pub fn push(&mut self, replay: &mut Replay, t: Transition<'_>, episode_over: bool) {
        self.pending.push_back(Pending { obs: t.obs.to_vec(), action: t.action, reward: t.reward, human: t.human });
        if t.done || episode_over {
            while !self.pending.is_empty() {
                self.emit(replay, t.next_obs, t.done);
            }
        } else if self.pending.len() >= self.n {
            self.emit(replay, t.next_obs, false);
        }
    }

    /// Stores the oldest held step with the return of all held steps.
    fn emit(&mut self, replay: &mut Replay, next_obs: &[f32], done: bool) {
        let ret = self.pending.iter().rev().fold(0.0_f32, |acc, p| p.reward + self.gamma * acc);
        let steps = self.pending.len() as u32;
        if let Some(first) = self.pending.pop_front() {
            replay.push(Transition {
                obs: &first.obs,
                action: first.action,
                reward: ret,
                done,
                next_obs,
                human: first.human,
                steps,
            });
        }
    }
}

/// Mirrors each row of `batch` left to right with probability `p`
/// ([`crate::config::TrainConfig::mirror`]): s and s′ through
/// [`hugdrl_sim::observe::mirror_vector`] (undoing and redoing the
/// normalisation, whose ranges need not be symmetric) or
/// [`hugdrl_sim::observe::mirror_image`], and a ↦ 1 − a. Reward, done, I and
/// the step count stay: the reward is symmetric, and a human's steering
/// mirrored is still the human's. One draw from `rng` per row when p > 0,
/// none when p = 0 (so runs without the mirror keep their random streams).
pub fn mirror_rows(batch: &mut Batch, observation: ObsKind, norm: &Normaliser, p: f64, rng: &mut Rng) {
    if p <= 0.0 {
        return;
    }
    use hugdrl_sim::observe::{mirror_image, mirror_vector};
    let d = batch.obs.len().checked_div(batch.len).unwrap_or(0);
    let flip = |x: &mut [f32]| match observation {
        ObsKind::Compact => {
            norm.unapply(x);
            mirror_vector(x);
            norm.apply(x);
        }
        ObsKind::Image => mirror_image(x),
    };
    for i in 0..batch.len {
        if rng.uniform() < p {
            flip(&mut batch.obs[i * d..(i + 1) * d]);
            flip(&mut batch.next_obs[i * d..(i + 1) * d]);
            batch.action[i] = 1.0 - batch.action[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_overwrites_the_oldest() {
        let mut r = Replay::new(3, 1);
        for k in 0..5 {
            let o = [k as f32];
            r.push(Transition {
                obs: &o,
                action: k as f32,
                reward: 0.0,
                done: k == 4,
                next_obs: &o,
                human: k % 2 == 0,
                steps: 1,
            });
        }
        assert_eq!(r.len(), 3);
        let mut b = Batch::default();
        r.gather_into(&[0, 1, 2], &mut b);
        // Slots 0 and 1 hold transitions 3 and 4, slot 2 holds 2.
        assert_eq!(b.action, vec![3.0, 4.0, 2.0]);
        assert_eq!(b.done, vec![0.0, 1.0, 0.0]);
        assert_eq!(b.human, vec![0.0, 1.0, 1.0]);
        assert_eq!(r.human_count(), 2);
    }

    /// Three-step returns by hand: rewards 1, 2, 4, 8 with γ = 0.5 and a
    /// crash at the fourth step.
    #[test]
    fn n_step_window_sums_discounted_rewards_and_flushes_at_the_end() {
        let mut r = Replay::new(10, 1);
        let mut w = NStepWindow::new(3, 0.5);
        let rewards = [1.0, 2.0, 4.0, 8.0];
        for (k, &rew) in rewards.iter().enumerate() {
            let (o, o2) = ([k as f32], [k as f32 + 1.0]);
            let done = k == 3;
            w.push(
                &mut r,
                Transition {
                    obs: &o,
                    action: 0.1 * k as f32,
                    reward: rew,
                    done,
                    next_obs: &o2,
                    human: k == 0,
                    steps: 1,
                },
                done,
            );
        }
        assert_eq!(w.pending(), 0);
        let mut b = Batch::default();
        r.gather_into(&[0, 1, 2, 3], &mut b);
        // s0: 1 + 0.5·2 + 0.25·4 = 3, three steps to s3, not terminal.
        // s1: 2 + 0.5·4 + 0.25·8 = 6 to the terminal s4; s2: 4 + 4 = 8; s3: 8.
        assert_eq!(b.reward, vec![3.0, 6.0, 8.0, 8.0]);
        assert_eq!(b.steps, vec![3.0, 3.0, 2.0, 1.0]);
        assert_eq!(b.done, vec![0.0, 1.0, 1.0, 1.0]);
        assert_eq!(b.obs, vec![0.0, 1.0, 2.0, 3.0]);
        assert_eq!(b.next_obs, vec![3.0, 4.0, 4.0, 4.0]);
        assert_eq!(b.human, vec![1.0, 0.0, 0.0, 0.0]);
        // n = 1 stores each step unchanged.
        let mut r1 = Replay::new(4, 1);
        let mut w1 = NStepWindow::new(1, 0.5);
        w1.push(
            &mut r1,
            Transition { obs: &[0.0], action: 0.3, reward: 0.7, done: false, next_obs: &[1.0], human: true, steps: 1 },
            false,
        );
        r1.gather_into(&[0], &mut b);
        assert_eq!((b.reward[0], b.steps[0], b.done[0], b.next_obs[0]), (0.7, 1.0, 0.0, 1.0));
    }
}
