//! The experience replay buffer of Eq. 11: D = {s_t, a_t, r_t, done, s_t+1, I(s_t)}.
//!
//! `a_t` is the action that was *applied* (Eq. 2a): the human's α when
//! I = 1, the agent's α (with exploration noise) otherwise, both in the
//! actor's output units (α ∈ [0, 1]). `done` is set only for a terminal
//! state (success or failure), never for a time-limit truncation, so the
//! critic target does not bootstrap through crashes and does bootstrap past
//! the time limit. Both are bugs of the authors' published code that this
//! buffer's contract rules out.

use crate::rng::Rng;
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
        } else {
            self.obs[i * d..(i + 1) * d].copy_from_slice(t.obs);
            self.next_obs[i * d..(i + 1) * d].copy_from_slice(t.next_obs);
            self.action[i] = t.action;
            self.reward[i] = t.reward;
            self.done[i] = f32::from(u8::from(t.done));
            self.human[i] = f32::from(u8::from(t.human));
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
        for v in [&mut out.obs, &mut out.next_obs, &mut out.action, &mut out.reward, &mut out.done, &mut out.human] {
            v.clear();
        }
        for &i in idx {
            out.obs.extend_from_slice(&self.obs[i * d..(i + 1) * d]);
            out.next_obs.extend_from_slice(&self.next_obs[i * d..(i + 1) * d]);
            out.action.push(self.action[i]);
            out.reward.push(self.reward[i]);
            out.done.push(self.done[i]);
            out.human.push(self.human[i]);
        }
    }

    /// Indices of every stored human-labelled transition (for behaviour
    /// cloning on the human's labels).
    #[must_use]
    pub fn human_indices(&self) -> Vec<usize> {
        (0..self.len).filter(|&i| self.human[i] > 0.5).collect()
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
}
