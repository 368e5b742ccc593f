//! What each method family does at the three points of the paper's
//! Algorithm 1 where the methods differ: choosing the agent's action, learning
//! from the step just taken, and finishing an episode. The training loop
//! ([`crate::train::Trainer`]) is the same for all of them.
//!
//! * [`Td3Learner`]: TD3, Hug-DRL, IA-RL and HI-RL (and Vanilla-IL's agent
//!   when an episode is run after its offline training): exploration noise
//!   on μ(s), n-step transitions into the replay, an update per step once the
//!   replay holds `learning_starts` samples.
//! * [`DaggerLearner`]: the agent's own μ(s), executed mixed with the human's
//!   steering while the human intervenes (Eq. S2), the human's labels
//!   aggregated (Eq. S3), supervised steps after each episode.

use crate::checkpoint::TrainState;
use crate::config::{EnvKind, TrainConfig};
use crate::env::{Control, RlStep};
use crate::replay::mirror_rows;
use crate::replay::{Batch, NStepWindow, Transition};
use crate::td3::{Agent, Method, UpdateStats};
use hugdrl_nn::NnError;

/// What a learner may touch: the agent, the run's state and its settings.
#[derive(Debug)]
pub struct Ctx<'a> {
    /// The networks and optimisers.
    pub agent: &'a mut Agent,
    /// Counters, random streams, replay, normaliser.
    pub state: &'a mut TrainState,
    /// The run's settings.
    pub config: &'a TrainConfig,
    /// The episode index k (ω_I's decay λ^k reads it).
    pub episode: u64,
}

/// Loss sums over one episode, averaged into its log row.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Losses {
    /// Σ critic loss.
    pub critic: f32,
    /// Critic updates.
    pub critic_updates: u32,
    /// Σ actor loss (DRL) or supervised loss (DAgger).
    pub actor: f32,
    /// Actor updates (or supervised steps).
    pub actor_updates: u32,
    /// Σ ω_I over the actor updates.
    pub omega: f32,
    /// Largest ω_I.
    pub omega_max: f32,
}

impl Losses {
    /// Adds one TD3 update's figures.
    pub fn add_update(&mut self, u: UpdateStats) {
        self.critic += u.critic_loss;
        self.critic_updates += 1;
        if let (Some(a), Some(o)) = (u.actor_loss, u.omega) {
            self.actor += a;
            self.omega += o;
            self.omega_max = self.omega_max.max(o);
            self.actor_updates += 1;
        }
    }

    /// Mean critic loss.
    #[must_use]
    pub fn critic_mean(&self) -> f32 {
        mean(self.critic, self.critic_updates)
    }

    /// Mean actor (or supervised) loss.
    #[must_use]
    pub fn actor_mean(&self) -> f32 {
        mean(self.actor, self.actor_updates)
    }

    /// Mean ω_I.
    #[must_use]
    pub fn omega_mean(&self) -> f32 {
        mean(self.omega, self.actor_updates)
    }
}

fn mean(sum: f32, n: u32) -> f32 {
    if n > 0 {
        sum / n as f32
    } else {
        0.0
    }
}

/// One method family's part of Algorithm 1.
pub trait Learner {
    /// How the environment combines the agent's action with the human's.
    fn control(&self) -> Control;

    /// The agent's action a_drl for `obs`.
    ///
    /// # Errors
    /// Network failures.
    fn act(&mut self, ctx: &mut Ctx<'_>, obs: &[f32]) -> Result<f32, NnError>;

    /// Learns from the step s → s′ just taken; `over` ends the episode.
    ///
    /// # Errors
    /// Network failures.
    fn record(
        &mut self,
        ctx: &mut Ctx<'_>,
        obs: &[f32],
        next: &[f32],
        step: &RlStep,
        over: bool,
        losses: &mut Losses,
    ) -> Result<(), NnError>;

    /// After the episode's last step.
    ///
    /// # Errors
    /// Network failures.
    fn after_episode(&mut self, ctx: &mut Ctx<'_>, losses: &mut Losses) -> Result<(), NnError>;
}

/// The learner of a run's method, fresh for one episode.
#[must_use]
pub fn learner_for(c: &TrainConfig) -> Box<dyn Learner> {
    match c.method {
        Method::Dagger => Box::new(DaggerLearner::new(c)),
        _ => Box::new(Td3Learner::new(c)),
    }
}

/// TD3 and the human-guided DRL methods (Algorithm 1's DRL branch).
#[derive(Debug)]
pub struct Td3Learner {
    window: NStepWindow,
    batch: Batch,
}

impl Td3Learner {
    /// An episode's n-step window.
    #[must_use]
    pub fn new(c: &TrainConfig) -> Self {
        Self { window: NStepWindow::new(c.td3.n_step, c.td3.gamma), batch: Batch::default() }
    }
}

/// Uniform random actions before the first update (SB3's `learning_starts`
/// semantics; only the pendulum preset uses it).
fn random_steps(c: &TrainConfig) -> usize {
    match c.env {
        EnvKind::Pendulum => c.td3.learning_starts,
        EnvKind::Driving => 0,
    }
}

impl Learner for Td3Learner {
    fn control(&self) -> Control {
        Control::Switch
    }

    fn act(&mut self, ctx: &mut Ctx<'_>, obs: &[f32]) -> Result<f32, NnError> {
        let st = &mut *ctx.state;
        if (st.steps as usize) < random_steps(ctx.config) {
            return Ok(st.rng_explore.uniform() as f32);
        }
        // a_drl = μ(s) + N(0, σ²), clipped to the action range.
        let mu = ctx.agent.act(obs)?;
        Ok((mu + (st.rng_explore.normal() as f32) * st.explore_sd).clamp(0.0, 1.0))
    }

    fn record(
        &mut self,
        ctx: &mut Ctx<'_>,
        obs: &[f32],
        next: &[f32],
        step: &RlStep,
        over: bool,
        losses: &mut Losses,
    ) -> Result<(), NnError> {
        let c = ctx.config;
        let st = &mut *ctx.state;
        // {s, a, r, done, s′, I} with a the applied action (Eq. 2a).
        let t = Transition {
            obs,
            action: step.applied,
            reward: step.reward,
            done: step.terminated,
            next_obs: next,
            human: step.human,
            steps: 1,
        };
        self.window.push(&mut st.replay, t, over);
        if st.replay.len() >= c.td3.learning_starts.max(1) {
            for _ in 0..c.td3.updates_per_step {
                st.replay.sample_into(c.td3.batch, &mut st.rng_update, &mut self.batch);
                mirror_rows(&mut self.batch, c.observation, &st.norm, c.mirror, &mut st.rng_update);
                losses.add_update(ctx.agent.update(&self.batch, ctx.episode, &mut st.rng_update)?);
            }
        }
        Ok(())
    }

    fn after_episode(&mut self, _ctx: &mut Ctx<'_>, _losses: &mut Losses) -> Result<(), NnError> {
        Ok(())
    }
}

/// DAgger (Supp. Note 6): the data set aggregates the human's labels, the
/// policy is refit on it after every episode.
#[derive(Debug)]
pub struct DaggerLearner {
    agent_share: f32,
    batch: Batch,
}

impl DaggerLearner {
    /// β of Eq. S2 from the run's settings.
    #[must_use]
    pub fn new(c: &TrainConfig) -> Self {
        Self { agent_share: c.imitation.dagger_beta, batch: Batch::default() }
    }
}

impl Learner for DaggerLearner {
    fn control(&self) -> Control {
        Control::Mix { agent_share: self.agent_share }
    }

    fn act(&mut self, ctx: &mut Ctx<'_>, obs: &[f32]) -> Result<f32, NnError> {
        ctx.agent.act(obs)
    }

    fn record(
        &mut self,
        ctx: &mut Ctx<'_>,
        obs: &[f32],
        _next: &[f32],
        step: &RlStep,
        _over: bool,
        _losses: &mut Losses,
    ) -> Result<(), NnError> {
        // Eq. S3: only the human's labels are recorded.
        if let (true, Some(h)) = (step.human, step.human_alpha) {
            ctx.state.replay.push(Transition {
                obs,
                action: h,
                reward: 0.0,
                done: false,
                next_obs: obs,
                human: true,
                steps: 1,
            });
        }
        Ok(())
    }

    fn after_episode(&mut self, ctx: &mut Ctx<'_>, losses: &mut Losses) -> Result<(), NnError> {
        let st = &mut *ctx.state;
        if st.replay.is_empty() {
            return Ok(());
        }
        let labelled = st.replay.human_indices();
        for _ in 0..ctx.config.imitation.dagger_steps {
            let idx: Vec<usize> = (0..ctx.config.td3.batch)
                .map(|_| labelled[st.rng_update.below(labelled.len() as u64) as usize])
                .collect();
            st.replay.gather_into(&idx, &mut self.batch);
            losses.actor += ctx.agent.bc_step(&self.batch.obs, &self.batch.action)?;
            losses.actor_updates += 1;
        }
        Ok(())
    }
}
