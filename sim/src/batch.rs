//! Many environments stepped together (one per scenario seed), with
//! automatic reset: a vectorised environment in the gymnasium sense.

use super::{Env, SimError, Step, OBS_DIM};

/// `n` copies of one environment.
#[derive(Clone, Debug)]
pub struct BatchEnv {
    envs: Vec<Env>,
    seeds: Vec<u64>,
    next_seed: u64,
}

impl BatchEnv {
    /// `n` environments reset with seeds `seed, seed+1, …`.
    #[must_use]
    pub fn new(template: &Env, n: usize, seed: u64) -> Self {
        let mut envs = vec![template.clone(); n];
        let mut seeds = Vec::with_capacity(n);
        for (k, e) in envs.iter_mut().enumerate() {
            let s = seed.wrapping_add(k as u64);
            e.reset(s);
            seeds.push(s);
        }
        Self { envs, seeds, next_seed: seed.wrapping_add(n as u64) }
    }

    /// Number of environments.
    #[must_use]
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are none.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The environments.
    #[must_use]
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// The seed each environment's current episode started from.
    #[must_use]
    pub fn seeds(&self) -> &[u64] {
        &self.seeds
    }

    /// Steps every environment with its action; an environment whose episode
    /// ended is reset with the next seed after its step is recorded.
    /// `obs` receives the compact vectors of the states after the steps (after
    /// the reset for ended episodes), `steps` the results.
    ///
    /// # Errors
    /// [`SimError::Action`] for a bad action (no environment is stepped).
    pub fn step(&mut self, actions: &[f64], obs: &mut [[f32; OBS_DIM]], steps: &mut Vec<Step>) -> Result<(), SimError> {
        if let Some(&bad) = actions.iter().find(|a| !(a.is_finite() && (0.0..=1.0).contains(*a))) {
            return Err(SimError::Action(bad));
        }
        steps.clear();
        for ((env, &a), (o, seed)) in self.envs.iter_mut().zip(actions).zip(obs.iter_mut().zip(&mut self.seeds)) {
            let s = env.step(a)?;
            if s.terminated || s.truncated {
                *seed = self.next_seed;
                env.reset(*seed);
                self.next_seed = self.next_seed.wrapping_add(1);
            }
            env.observe_vector(o);
            steps.push(s);
        }
        Ok(())
    }
}
