//! The human-in-the-loop chain every hugdrl session runs: the simulator,
//! a [`HumanInput`], firmware-core's intervention detector and authority
//! switch ([`firmware_core::ControlCore`]), in that order, once per control
//! step:
//!
//! 1. the handwheel is sampled at the physics rate (100 Hz) for the interval
//!    that ends at this step, and each sample goes to the detector;
//! 2. the agent's action goes to the switch;
//! 3. the switch applies Eq. 2a with the detector's I *at this step* (no
//!    one-step lag) and the simulator advances with the applied action.
//!
//! The step result carries what replay stores: the applied action (the
//! human's label when I = 1, in the same α units as the actor's output),
//! the agent's action and I.

use crate::human::{HumanInput, HumanView};
use crate::{Env, SimError, Step};
use firmware_core::authority::{Authority, SwitchOutput};
use firmware_core::detector::HandwheelSample;
use firmware_core::{ConfigError, ControlCore, DetectorConfig, SwitchConfig};

/// One guided step.
#[derive(Clone, Copy, Debug)]
pub struct GuidedStep {
    /// The simulator's result for the applied action.
    pub step: Step,
    /// α sent by the agent.
    pub agent_alpha: f64,
    /// α applied (Eq. 2a).
    pub applied_alpha: f64,
    /// I(s_t): the human's action was applied at this step.
    pub intervention: bool,
    /// The switch's full output.
    pub output: SwitchOutput,
}

/// Intervention counts of one episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InterventionStats {
    /// Control steps.
    pub steps: u32,
    /// Control steps with I = 1.
    pub human_steps: u32,
    /// Separate interventions (I going 0 → 1).
    pub takeovers: u32,
}

impl InterventionStats {
    /// Intervention rate by step.
    #[must_use]
    pub fn rate_by_step(&self) -> f64 {
        f64::from(self.human_steps) / f64::from(self.steps.max(1))
    }
}

/// Simulator + human + detector + switch.
#[derive(Clone, Debug)]
pub struct GuidedEnv<H: HumanInput> {
    env: Env,
    human: H,
    core: ControlCore,
    detector: DetectorConfig,
    switch: SwitchConfig,
    t_us: u64,
    stats: InterventionStats,
    last_intervention: bool,
}

impl<H: HumanInput> GuidedEnv<H> {
    /// Builds the chain.
    ///
    /// # Errors
    /// Invalid detector or switch configuration.
    pub fn new(env: Env, human: H, detector: DetectorConfig, switch: SwitchConfig) -> Result<Self, ConfigError> {
        let core = ControlCore::new(detector, switch)?;
        Ok(Self {
            env,
            human,
            core,
            detector,
            switch,
            t_us: 0,
            stats: InterventionStats::default(),
            last_intervention: false,
        })
    }

    /// The simulator.
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// Replaces the simulator state (between reset and the first step).
    pub fn set_world(&mut self, world: crate::World) {
        self.env.set_world(world);
    }

    /// The human input.
    pub fn human(&self) -> &H {
        &self.human
    }

    /// The control core (detector and switch state).
    pub fn core(&self) -> &ControlCore {
        &self.core
    }

    /// This episode's intervention counts.
    pub fn stats(&self) -> InterventionStats {
        self.stats
    }

    /// Simulated time of the next control step, µs.
    pub fn time_us(&self) -> u64 {
        self.t_us
    }

    /// Starts episode `episode` with spawn seed `seed`.
    ///
    /// # Errors
    /// Never in practice (the configurations were validated in `new`).
    pub fn reset(&mut self, episode: u64, seed: u64) -> Result<(), ConfigError> {
        self.env.reset(seed);
        self.human.begin_episode(episode, seed);
        self.core = ControlCore::new(self.detector, self.switch)?;
        self.t_us = 0;
        self.stats = InterventionStats::default();
        self.last_intervention = false;
        // The wheel's first reading, so the detector has a reference.
        let view = HumanView { env: &self.env, applied_alpha: 0.5, intervening: false };
        if let Some(r) = self.human.handwheel(&view, 0) {
            self.core.on_steering(HandwheelSample { timestamp_us: 0, angle_deg: r.angle_deg });
        }
        Ok(())
    }

    /// One control step with the agent's action α.
    ///
    /// # Errors
    /// [`SimError::Action`] for an action outside [0, 1].
    pub fn step(&mut self, agent_alpha: f64) -> Result<GuidedStep, SimError> {
        self.step_with(agent_alpha, |out| f64::from(out.alpha))
    }

    /// One control step where `mix` chooses the applied α from the switch's
    /// output (DAgger's shared control, Eq. S2, mixes the agent's and the
    /// human's actions instead of Eq. 2a's rigid transfer). The result is
    /// clamped to [0, 1].
    ///
    /// # Errors
    /// [`SimError::Action`] for an action outside [0, 1].
    pub fn step_with(
        &mut self,
        agent_alpha: f64,
        mix: impl FnOnce(&SwitchOutput) -> f64,
    ) -> Result<GuidedStep, SimError> {
        self.step_mapped(agent_alpha, |out| Ok::<_, SimError>((mix(out), ()))).map(|(step, ())| step)
    }

    /// [`Self::step_with`] with a mix that may fail and gives back a value
    /// of its own beside the applied α (a session's GUIDANCE frame). When
    /// `mix` fails the simulator has not stepped.
    ///
    /// # Errors
    /// `mix`'s error, or [`SimError::Action`] for an action outside [0, 1].
    pub fn step_mapped<T, E: From<SimError>>(
        &mut self,
        agent_alpha: f64,
        mix: impl FnOnce(&SwitchOutput) -> Result<(f64, T), E>,
    ) -> Result<(GuidedStep, T), E> {
        if !(agent_alpha.is_finite() && (0.0..=1.0).contains(&agent_alpha)) {
            return Err(SimError::Action(agent_alpha).into());
        }
        let physics_us = (self.env.config().physics_dt_s * 1e6).round() as u64;
        let substeps = u64::from(self.env.substeps());
        let t_step = self.t_us + substeps * physics_us;
        let applied_before = self.env.world().alpha;
        let intervening = self.core.switch().authority() == Authority::Human;
        // 1. Handwheel samples for (t, t_step], the last one at this step.
        for k in 1..=substeps {
            let t = self.t_us + k * physics_us;
            let view = HumanView { env: &self.env, applied_alpha: applied_before, intervening };
            if let Some(r) = self.human.handwheel(&view, t) {
                self.core.on_steering(HandwheelSample { timestamp_us: t, angle_deg: r.angle_deg });
            }
        }
        // 2–3. Agent action, Eq. 2a at this step.
        // The agent's α is in [0, 1] (checked above): always accepted.
        let _ = self.core.on_agent(t_step, agent_alpha as f32);
        let output = self.core.step(t_step);
        let (applied, value) = mix(&output)?;
        let applied = if applied.is_finite() { applied.clamp(0.0, 1.0) } else { f64::from(output.alpha) };
        let step = self.env.step(applied)?;
        self.t_us = t_step;
        self.stats.steps += 1;
        if output.intervention {
            self.stats.human_steps += 1;
            if !self.last_intervention {
                self.stats.takeovers += 1;
            }
        }
        self.last_intervention = output.intervention;
        Ok((GuidedStep { step, agent_alpha, applied_alpha: applied, intervention: output.intervention, output }, value))
    }
}

/// Why a guided drive stopped.
#[derive(Debug, thiserror::Error)]
pub enum GuidedError {
    /// The detector or switch configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The simulator refused a step.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// No episode to drive.
    #[error("--episodes must be at least 1")]
    NoEpisodes,
}

/// What `hugdrl sim guide` reports: the paper's intervention rates and the
/// smoothness metrics over a batch of guided episodes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GuideReport {
    /// Scenario name.
    pub scenario: String,
    /// Episodes driven.
    pub episodes: u64,
    /// Episodes in which the participant was available.
    pub available: u64,
    /// Successful episodes.
    pub successes: u64,
    /// Control steps.
    pub steps: u64,
    /// Control steps with I = 1.
    pub human_steps: u64,
    /// Episodes with at least one human step.
    pub intervened: u64,
    /// Σ mean |yaw rate| over episodes, rad/s.
    pub sum_abs_yaw_rate_rps: f64,
    /// Σ mean |lateral acceleration| over episodes, m/s².
    pub sum_abs_lat_acc_mps2: f64,
}

impl std::fmt::Display for GuideReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self.episodes.max(1) as f64;
        writeln!(f, "{}", self.scenario)?;
        writeln!(
            f,
            "episodes                          {} (participant available in {})",
            self.episodes, self.available
        )?;
        writeln!(f, "success rate                      {:.1} %", 100.0 * self.successes as f64 / n)?;
        writeln!(
            f,
            "intervention rate by step         {:.1} % ({} of {} steps)",
            100.0 * self.human_steps as f64 / self.steps.max(1) as f64,
            self.human_steps,
            self.steps
        )?;
        writeln!(
            f,
            "intervention rate by episode      {:.1} % ({} of {})",
            100.0 * self.intervened as f64 / n,
            self.intervened,
            self.episodes
        )?;
        writeln!(f, "mean |yaw rate|                   {:.4} rad/s", self.sum_abs_yaw_rate_rps / n)?;
        write!(f, "mean |lateral acceleration|       {:.4} m/s²", self.sum_abs_lat_acc_mps2 / n)
    }
}

/// Drives `episodes` guided episodes (spawn seeds `seed + k`) with `agent`
/// steering, calling `after` with the report so far after each.
///
/// # Errors
/// No episodes, or a simulator or configuration error.
pub fn guide<H: HumanInput>(
    g: &mut GuidedEnv<H>,
    agent: impl Fn(&crate::World) -> f64,
    episodes: u64,
    seed: u64,
    mut after: impl FnMut(&GuideReport),
) -> Result<GuideReport, GuidedError> {
    if episodes == 0 {
        return Err(GuidedError::NoEpisodes);
    }
    let mut r = GuideReport { scenario: g.env().scenario().name.clone(), ..GuideReport::default() };
    for k in 0..episodes {
        g.reset(k, seed + k)?;
        loop {
            let s = g.step(agent(g.env().world()))?;
            if s.step.terminated || s.step.truncated {
                break;
            }
        }
        let st = g.stats();
        let ep = g.env().episode_stats();
        r.episodes += 1;
        r.steps += u64::from(st.steps);
        r.human_steps += u64::from(st.human_steps);
        r.intervened += u64::from(st.human_steps > 0);
        r.available += u64::from(g.human().available());
        r.successes += u64::from(ep.success);
        r.sum_abs_yaw_rate_rps += ep.mean_abs_yaw_rate_rps;
        r.sum_abs_lat_acc_mps2 += ep.mean_abs_lat_acc_mps2;
        after(&r);
    }
    Ok(r)
}
