//! What the trainer steps: the driving chain (simulator + human + detector +
//! switch) and a port of gymnasium's `Pendulum-v1` for validating TD3
//! against a published result.

use crate::error::Result;
use firmware_core::{DetectorConfig, SwitchConfig};
use hugdrl_sim::guided::GuidedEnv;
use hugdrl_sim::human::Human;
use hugdrl_sim::math as M;
use hugdrl_sim::rng::Rng;
use hugdrl_sim::{observe_env, Env, Normaliser, ObsKind, Outcome, SpawnAugment, IMAGE_COLS, IMAGE_ROWS, OBS_DIM};
use serde::{Deserialize, Serialize};

/// One trainer-visible step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RlStep {
    /// The action applied (Eq. 2a): the human's α when `human`, α ∈ [0, 1].
    pub applied: f32,
    /// I(s_t).
    pub human: bool,
    /// The human's own α at this step, if one was read (DAgger's label).
    pub human_alpha: Option<f32>,
    /// r_t.
    pub reward: f32,
    /// Terminal (no bootstrap).
    pub terminated: bool,
    /// Cut by the time limit (bootstrap).
    pub truncated: bool,
}

/// What an episode measured (the paper's metrics).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Sum of rewards.
    pub reward: f64,
    /// Steps.
    pub length: u32,
    /// Success (driving) / never for the pendulum.
    pub success: bool,
    /// Mean |yaw rate|, rad/s.
    pub mean_abs_yaw_rate_rps: f64,
    /// Mean |lateral acceleration|, m/s².
    pub mean_abs_lat_acc_mps2: f64,
    /// Steps with I = 1.
    pub human_steps: u32,
    /// Separate takeovers.
    pub takeovers: u32,
    /// How the episode ended.
    pub outcome: Option<Outcome>,
}

/// How the agent's action and the human's steering combine while the human
/// intervenes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Control {
    /// The authority switch, Eq. 2a: a = I·a_human + (1 − I)·a_drl.
    Switch,
    /// DAgger's mixing, Eq. S2: a = β·a_drl + (1 − β)·a_human while I = 1.
    Mix {
        /// β, the agent's share.
        agent_share: f32,
    },
}

/// An environment the trainer can run.
pub trait RlEnv {
    /// Observation shape.
    fn obs_shape(&self) -> ObsShape;
    /// Starts episode `episode` from spawn seed `seed`.
    ///
    /// # Errors
    /// Environment failures.
    fn reset(&mut self, episode: u64, seed: u64) -> Result<()>;
    /// The current observation, normalised as the networks see it.
    fn observe(&mut self, out: &mut Vec<f32>);
    /// One control step with the agent's α, combined with the human's
    /// steering as `control` says.
    ///
    /// # Errors
    /// Environment failures.
    fn step(&mut self, agent_alpha: f32, control: Control) -> Result<RlStep>;
    /// The episode so far.
    fn metrics(&self) -> EpisodeMetrics;
}

/// The driving chain as an [`RlEnv`].
#[derive(Clone, Debug)]
pub struct DrivingEnv {
    guided: GuidedEnv<Human>,
    observation: ObsKind,
    norm: Normaliser,
    human_steps: u32,
    takeovers: u32,
    last_human: bool,
    augment: SpawnAugment,
}

impl DrivingEnv {
    /// Augments every spawn ([`SpawnAugment`]).
    #[must_use]
    pub fn with_augment(mut self, augment: SpawnAugment) -> Self {
        self.augment = augment;
        self
    }

    /// The chain with the paper's detector and switch.
    ///
    /// # Errors
    /// Invalid detector or switch settings.
    pub fn new(env: Env, human: Human, observation: ObsKind, norm: Normaliser) -> Result<Self> {
        Ok(Self {
            guided: GuidedEnv::new(env, human, DetectorConfig::PAPER, SwitchConfig::PAPER)?,
            observation,
            norm,
            human_steps: 0,
            takeovers: 0,
            last_human: false,
            augment: SpawnAugment::default(),
        })
    }

    /// The guided chain.
    #[must_use]
    pub fn guided(&self) -> &GuidedEnv<Human> {
        &self.guided
    }

    /// The raw observation of the current state, unnormalised.
    pub fn raw_observation(&mut self, out: &mut Vec<f32>) {
        observe_env(self.guided.env(), self.observation, &Normaliser::default(), out);
    }

    fn finish(&mut self, applied: f64, human: bool, human_alpha: Option<f32>, s: hugdrl_sim::Step) -> RlStep {
        if human {
            self.human_steps += 1;
            if !self.last_human {
                self.takeovers += 1;
            }
        }
        self.last_human = human;
        RlStep {
            applied: applied as f32,
            human,
            human_alpha,
            reward: s.reward as f32,
            terminated: s.terminated,
            truncated: s.truncated,
        }
    }
}

impl RlEnv for DrivingEnv {
    fn obs_shape(&self) -> ObsShape {
        match self.observation {
            ObsKind::Compact => ObsShape::Vector(OBS_DIM),
            ObsKind::Image => ObsShape::Image { rows: IMAGE_ROWS, cols: IMAGE_COLS },
        }
    }

    fn reset(&mut self, episode: u64, seed: u64) -> Result<()> {
        self.human_steps = 0;
        self.takeovers = 0;
        self.last_human = false;
        self.guided.reset(episode, seed)?;
        if self.augment.is_active() {
            let mut env = self.guided.env().clone();
            self.augment.apply_env(&mut env, seed)?;
            self.guided.set_world(env.world().clone());
        }
        Ok(())
    }

    fn observe(&mut self, out: &mut Vec<f32>) {
        observe_env(self.guided.env(), self.observation, &self.norm, out);
    }

    fn step(&mut self, agent_alpha: f32, control: Control) -> Result<RlStep> {
        let g = match control {
            Control::Switch => self.guided.step(f64::from(agent_alpha.clamp(0.0, 1.0)))?,
            Control::Mix { agent_share } => {
                let a = f64::from(agent_alpha.clamp(0.0, 1.0));
                let beta = f64::from(agent_share.clamp(0.0, 1.0));
                self.guided.step_with(a, |out| {
                    if out.intervention {
                        out.human_alpha.map_or(f64::from(out.alpha), |h| beta * a + (1.0 - beta) * f64::from(h))
                    } else {
                        a
                    }
                })?
            }
        };
        Ok(self.finish(g.applied_alpha, g.intervention, g.output.human_alpha, g.step))
    }

    fn metrics(&self) -> EpisodeMetrics {
        let e = self.guided.env().episode_stats();
        EpisodeMetrics {
            reward: e.reward,
            length: e.length,
            success: e.success,
            mean_abs_yaw_rate_rps: e.mean_abs_yaw_rate_rps,
            mean_abs_lat_acc_mps2: e.mean_abs_lat_acc_mps2,
            human_steps: self.human_steps,
            takeovers: self.takeovers,
            outcome: self.guided.env().world().done,
        }
    }
}

/// gymnasium `Pendulum-v1`: g = 10, m = l = 1, dt = 0.05 s, |u| ≤ 2,
/// |θ̇| ≤ 8, reward −(θ² + 0.1 θ̇² + 0.001 u²) with θ normalised to [−π, π),
/// spawn θ, θ̇ uniform in [−π, π] × [−1, 1], 200-step episodes (truncation
/// only). The action α ∈ [0, 1] maps to u = 4α − 2 N·m.
#[derive(Clone, Debug)]
pub struct Pendulum {
    theta: f64,
    theta_dot: f64,
    steps: u32,
    reward: f64,
}

/// Pendulum episode length (gymnasium's TimeLimit).
pub const PENDULUM_STEPS: u32 = 200;

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Pendulum {
    /// Upright at rest; call `reset`.
    #[must_use]
    pub fn new() -> Self {
        Self { theta: 0.0, theta_dot: 0.0, steps: 0, reward: 0.0 }
    }

    /// Torque of an action α, N·m.
    #[must_use]
    pub fn torque(alpha: f32) -> f64 {
        (4.0 * f64::from(alpha) - 2.0).clamp(-2.0, 2.0)
    }
}

fn angle_normalize(x: f64) -> f64 {
    (x + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

impl RlEnv for Pendulum {
    fn obs_shape(&self) -> ObsShape {
        ObsShape::Vector(3)
    }

    fn reset(&mut self, _episode: u64, seed: u64) -> Result<()> {
        let mut rng = Rng::seed_from_u64(seed);
        self.theta = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
        self.theta_dot = rng.range(-1.0, 1.0);
        self.steps = 0;
        self.reward = 0.0;
        Ok(())
    }

    fn observe(&mut self, out: &mut Vec<f32>) {
        out.clear();
        out.extend_from_slice(&[M::cos(self.theta) as f32, M::sin(self.theta) as f32, self.theta_dot as f32]);
    }

    /// No human: `control` has nothing to combine.
    fn step(&mut self, agent_alpha: f32, _control: Control) -> Result<RlStep> {
        let (g, m, l, dt) = (10.0, 1.0, 1.0, 0.05);
        let u = Self::torque(agent_alpha);
        let th = self.theta;
        let cost = angle_normalize(th).powi(2) + 0.1 * self.theta_dot.powi(2) + 0.001 * u * u;
        let new_dot =
            (self.theta_dot + (3.0 * g / (2.0 * l) * M::sin(th) + 3.0 / (m * l * l) * u) * dt).clamp(-8.0, 8.0);
        self.theta = th + new_dot * dt;
        self.theta_dot = new_dot;
        self.steps += 1;
        self.reward -= cost;
        Ok(RlStep {
            applied: agent_alpha,
            human: false,
            human_alpha: None,
            reward: -cost as f32,
            terminated: false,
            truncated: self.steps >= PENDULUM_STEPS,
        })
    }

    fn metrics(&self) -> EpisodeMetrics {
        EpisodeMetrics { reward: self.reward, length: self.steps, ..EpisodeMetrics::default() }
    }
}

/// Observation shapes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ObsShape {
    /// A feature vector of this length (compact MLP networks).
    Vector(usize),
    /// A 1×H×W image (the paper's CNN actor, FC critics on the flattened image).
    Image {
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
    },
}

impl ObsShape {
    /// Elements per observation.
    #[must_use]
    pub fn len(self) -> usize {
        match self {
            Self::Vector(n) => n,
            Self::Image { rows, cols } => rows * cols,
        }
    }

    /// Never empty.
    #[must_use]
    pub fn is_empty(self) -> bool {
        self.len() == 0
    }

    pub(crate) fn chw(self) -> [usize; 3] {
        match self {
            Self::Vector(n) => [n, 1, 1],
            Self::Image { rows, cols } => [1, rows, cols],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pendulum_matches_gymnasium_dynamics() {
        // One step from θ = π/2, θ̇ = 0 with u = 2 (α = 1), worked by hand:
        // θ̇′ = 0 + (15·1 + 3·2)·0.05 = 1.05; θ′ = π/2 + 0.0525;
        // cost = (π/2)² + 0 + 0.001·4.
        let mut p = Pendulum::new();
        p.theta = std::f64::consts::FRAC_PI_2;
        let s = p.step(1.0, Control::Switch).expect("step");
        assert!((p.theta_dot - 1.05).abs() < 1e-12);
        assert!((p.theta - (std::f64::consts::FRAC_PI_2 + 0.0525)).abs() < 1e-12);
        let cost = std::f64::consts::FRAC_PI_2.powi(2) + 0.004;
        assert!((f64::from(s.reward) + cost).abs() < 1e-5);
        // The speed limit holds and episodes are cut at 200 steps.
        let mut p = Pendulum::new();
        p.reset(0, 3).expect("reset");
        let mut last = None;
        for _ in 0..PENDULUM_STEPS {
            last = Some(p.step(1.0, Control::Switch).expect("step"));
            assert!(p.theta_dot.abs() <= 8.0);
        }
        assert!(last.is_some_and(|s| s.truncated && !s.terminated));
    }

    #[test]
    fn angle_normalisation_wraps_into_minus_pi_pi() {
        assert!((angle_normalize(3.0 * std::f64::consts::PI) + std::f64::consts::PI).abs() < 1e-12);
        assert!((angle_normalize(0.5) - 0.5).abs() < 1e-12);
    }
}
