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
//!
//! Observations whose values come from a small set (the semantic image's six
//! category values) are stored as one byte each, an index into a table of
//! those values' exact bit patterns ([`MAX_CODES`] at most), and decoded
//! bit for bit when sampled: the paper CNN's replay holds 7.2 kB a
//! transition instead of 28.8 kB, and training is unchanged. The first
//! observation that would need one value more turns the store into plain
//! f32 (the compact vector after a handful of steps).

use hugdrl_sim::rng::Rng;
use hugdrl_sim::{Normaliser, ObsKind};
use serde::{Deserialize, Serialize};

/// Distinct values a coded observation store holds (one byte's indices).
pub const MAX_CODES: usize = 256;

/// A ring buffer of transitions with a fixed capacity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Replay {
    capacity: usize,
    obs_dim: usize,
    len: usize,
    next: usize,
    store: ObsStore,
    action: Vec<f32>,
    reward: Vec<f32>,
    done: Vec<f32>,
    human: Vec<f32>,
    steps: Vec<f32>,
}

/// s_t and s_t+k of every slot, `obs_dim` values each, slot-major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
enum ObsStore {
    /// One byte per value: an index into `table`, the distinct values seen
    /// (compared by their bits, so −0.0 and 0.0 stay apart).
    Coded { table: Vec<f32>, obs: Vec<u8>, next_obs: Vec<u8> },
    /// The values as they came.
    Plain { obs: Vec<f32>, next_obs: Vec<f32> },
}

impl ObsStore {
    /// Codes `values` against `table` into `out`, adding values it lacks;
    /// false (with `out` partly written) once the table would outgrow
    /// [`MAX_CODES`].
    fn encode(table: &mut Vec<f32>, values: &[f32], out: &mut [u8]) -> bool {
        let mut last = (f32::NAN.to_bits(), 0_u8);
        for (v, o) in values.iter().zip(out) {
            let bits = v.to_bits();
            if bits != last.0 {
                let at = match table.iter().position(|t| t.to_bits() == bits) {
                    Some(at) => at,
                    None if table.len() < MAX_CODES => {
                        table.push(*v);
                        table.len() - 1
                    }
                    None => return false,
                };
                // `at` < MAX_CODES = 256.
                last = (bits, at as u8);
            }
            *o = last.1;
        }
        true
    }

    /// A store of plain rows, coded where the values allow it.
    fn from_plain(obs: Vec<f32>, next_obs: Vec<f32>) -> Self {
        let mut table = Vec::new();
        let (mut o, mut n) = (vec![0; obs.len()], vec![0; next_obs.len()]);
        if Self::encode(&mut table, &obs, &mut o) && Self::encode(&mut table, &next_obs, &mut n) {
            Self::Coded { table, obs: o, next_obs: n }
        } else {
            Self::Plain { obs, next_obs }
        }
    }

    /// Makes room for one more slot of `d` values at the end.
    fn grow(&mut self, d: usize) {
        match self {
            Self::Coded { obs, next_obs, .. } => {
                obs.resize(obs.len() + d, 0);
                next_obs.resize(next_obs.len() + d, 0);
            }
            Self::Plain { obs, next_obs } => {
                obs.resize(obs.len() + d, 0.0);
                next_obs.resize(next_obs.len() + d, 0.0);
            }
        }
    }

    /// Writes slot `i` (which exists) of width `d`.
    fn write(&mut self, i: usize, d: usize, obs: &[f32], next_obs: &[f32]) {
        let at = i * d..(i + 1) * d;
        if let Self::Coded { table, obs: o, next_obs: n } = self {
            if Self::encode(table, obs, &mut o[at.clone()]) && Self::encode(table, next_obs, &mut n[at.clone()]) {
                return;
            }
            let decode = |c: &[u8]| c.iter().map(|&c| table[usize::from(c)]).collect::<Vec<f32>>();
            *self = Self::Plain { obs: decode(o), next_obs: decode(n) };
        }
        if let Self::Plain { obs: o, next_obs: n } = self {
            o[at.clone()].copy_from_slice(obs);
            n[at].copy_from_slice(next_obs);
        }
    }

    /// Appends slot `i`'s s_t and s_t+k (width `d`) to `obs` and `next_obs`.
    fn read(&self, i: usize, d: usize, obs: &mut Vec<f32>, next_obs: &mut Vec<f32>) {
        let at = i * d..(i + 1) * d;
        match self {
            Self::Coded { table, obs: o, next_obs: n } => {
                obs.extend(o[at.clone()].iter().map(|&c| table[usize::from(c)]));
                next_obs.extend(n[at].iter().map(|&c| table[usize::from(c)]));
            }
            Self::Plain { obs: o, next_obs: n } => {
                obs.extend_from_slice(&o[at.clone()]);
                next_obs.extend_from_slice(&n[at]);
            }
        }
    }

    /// Bytes the stored values take.
    fn bytes(&self) -> usize {
        match self {
            Self::Coded { table, obs, next_obs } => 4 * table.len() + obs.len() + next_obs.len(),
            Self::Plain { obs, next_obs } => 4 * (obs.len() + next_obs.len()),
        }
    }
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
            store: ObsStore::Coded { table: Vec::new(), obs: Vec::new(), next_obs: Vec::new() },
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

    /// Whether observations are stored as one byte each (at most
    /// [`MAX_CODES`] distinct values so far).
    #[must_use]
    pub fn is_coded(&self) -> bool {
        matches!(self.store, ObsStore::Coded { .. })
    }

    /// Bytes the stored transitions take in memory: both observations, the
    /// code table and the five per-transition scalars.
    #[must_use]
    pub fn bytes(&self) -> usize {
        self.store.bytes() + 4 * 5 * self.action.len()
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
            self.store.grow(d);
            self.store.write(i, d, t.obs, t.next_obs);
            self.action.push(t.action);
            self.reward.push(t.reward);
            self.done.push(f32::from(u8::from(t.done)));
            self.human.push(f32::from(u8::from(t.human)));
            self.steps.push(t.steps.max(1) as f32);
        } else {
            self.store.write(i, d, t.obs, t.next_obs);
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
            self.store.read(i, d, &mut out.obs, &mut out.next_obs);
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

/// [`Replay`] as checkpoint format A stored it (observations as f32 rows),
/// read to resume or evaluate an older run.
#[derive(Deserialize)]
#[cfg_attr(test, derive(Serialize))]
pub(crate) struct ReplayFormatA {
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

impl From<ReplayFormatA> for Replay {
    fn from(r: ReplayFormatA) -> Self {
        Self {
            capacity: r.capacity,
            obs_dim: r.obs_dim,
            len: r.len,
            next: r.next,
            store: ObsStore::from_plain(r.obs, r.next_obs),
            action: r.action,
            reward: r.reward,
            done: r.done,
            human: r.human,
            steps: r.steps,
        }
    }
}

#[cfg(test)]
impl Replay {
    /// This buffer as format A stored it.
    pub(crate) fn to_format_a(&self) -> ReplayFormatA {
        let (mut obs, mut next_obs) = (Vec::new(), Vec::new());
        for i in 0..self.action.len() {
            self.store.read(i, self.obs_dim, &mut obs, &mut next_obs);
        }
        ReplayFormatA {
            capacity: self.capacity,
            obs_dim: self.obs_dim,
            len: self.len,
            next: self.next,
            obs,
            next_obs,
            action: self.action.clone(),
            reward: self.reward.clone(),
            done: self.done.clone(),
            human: self.human.clone(),
            steps: self.steps.clone(),
        }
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

    /// Pushes `rows` (s_t, s_t+1) into `r` and returns every slot gathered.
    fn fill(r: &mut Replay, rows: &[(Vec<f32>, Vec<f32>)]) -> Batch {
        for (k, (o, n)) in rows.iter().enumerate() {
            r.push(Transition {
                obs: o,
                action: k as f32,
                reward: 0.0,
                done: false,
                next_obs: n,
                human: false,
                steps: 1,
            });
        }
        let mut b = Batch::default();
        r.gather_into(&(0..r.len()).collect::<Vec<_>>(), &mut b);
        b
    }

    fn bits(x: &[f32]) -> Vec<u32> {
        x.iter().map(|v| v.to_bits()).collect()
    }

    /// Category values (and −0.0, a value of its own) in a ring of three
    /// slots: one byte a value, read back bit for bit after the overwrite.
    #[test]
    fn few_distinct_values_are_stored_as_bytes_and_read_back_bit_for_bit() {
        use hugdrl_sim::observe::category as c;
        let values = [c::OFF_ROAD, c::ROAD, c::MARKING, c::EGO, c::VEHICLE, c::PEDESTRIAN, -0.0];
        let row = |k: usize| (0..40).map(|j| values[(j + k) % values.len()]).collect::<Vec<f32>>();
        let rows: Vec<_> = (0..5).map(|k| (row(k), row(k + 1))).collect();
        let mut r = Replay::new(3, 40);
        let b = fill(&mut r, &rows);
        assert!(r.is_coded());
        assert_eq!(r.bytes(), 4 * values.len() + 2 * 3 * 40 + 4 * 5 * 3);
        // Slots 0 and 1 hold rows 3 and 4, slot 2 holds row 2.
        let want: Vec<f32> = [3, 4, 2].iter().flat_map(|&k| rows[k].0.clone()).collect();
        let want_next: Vec<f32> = [3, 4, 2].iter().flat_map(|&k| rows[k].1.clone()).collect();
        assert_eq!((bits(&b.obs), bits(&b.next_obs)), (bits(&want), bits(&want_next)));
        assert_eq!(b.action, vec![3.0, 4.0, 2.0]);
    }

    /// The first push that needs a 257th value turns the store plain and
    /// loses no row, the one being pushed included.
    #[test]
    fn a_value_beyond_the_table_turns_the_store_plain_and_keeps_every_row() {
        let row = |from: usize| (from..from + 100).map(|v| v as f32 * 0.5).collect::<Vec<f32>>();
        let rows = vec![(row(0), row(100)), (row(0), row(50)), (row(200), row(300)), (row(0), row(7))];
        let mut r = Replay::new(8, 100);
        let b2 = fill(&mut r, &rows[..2]);
        assert!(r.is_coded(), "200 distinct values");
        assert_eq!(b2.next_obs[100..], row(50)[..]);
        let mut r4 = Replay::new(8, 100);
        let b = fill(&mut r4, &rows);
        assert!(!r4.is_coded());
        assert_eq!(r4.bytes(), 4 * 2 * 4 * 100 + 4 * 5 * 4);
        assert_eq!(b.obs, rows.iter().flat_map(|x| x.0.clone()).collect::<Vec<_>>());
        assert_eq!(b.next_obs, rows.iter().flat_map(|x| x.1.clone()).collect::<Vec<_>>());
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
