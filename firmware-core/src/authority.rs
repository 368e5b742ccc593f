//! Control-authority switch: the paper's Eq. 2a with watchdogs.
//!
//! a = I·a_human + (1 − I)·a_agent, clamped to [a_low, a_high] (Eq. 2a and
//! 2b), in the normalised action α (see [`crate::units`]). I is binary, so
//! the equation is a selection: the human's wheel when an intervention is
//! detected, the agent otherwise. The transfer is rigid by default, as in the
//! paper; [`SwitchConfig::transfer_rate_limit_dps`] makes it bumpless by
//! slewing the output from the previous source to the new one.
//!
//! Nothing non-finite or out of range passes: a NaN/∞ human angle or agent
//! action is rejected at the input (and reported), human angles beyond ±135°
//! saturate to the action range, agent actions outside [0, 1] are rejected,
//! and the output is always clamped to [`SwitchConfig::alpha_low`],
//! [`SwitchConfig::alpha_high`].
//!
//! ## Watchdogs and the states they lead to
//!
//! "Fresh" means the last *valid* input is at most its time-out old at the
//! step (steering: [`STEERING_TIMEOUT_US`]; agent: [`AGENT_TIMEOUT_US`]).
//!
//! | steering fresh | agent fresh | detector I | authority | output | faults |
//! |---|---|---|---|---|---|
//! | yes | yes | 0 | `Agent` | agent | — |
//! | yes | any | 1 | `Human` | human | `AGENT_STALE` if agent stale |
//! | yes | no | 0 | `Human` (fallback) | human | `AGENT_STALE` |
//! | no | yes | (forced 0) | `Agent` | agent | `STEERING_TIMEOUT` |
//! | no | no | (forced 0) | `Hold` | last output, held | `STEERING_TIMEOUT`, `AGENT_STALE` |
//!
//! * A steering input that stops or fails E2E (the caller reports failures
//!   with [`AuthoritySwitch::human_input_fault`]) for longer than its
//!   time-out can no longer express an intervention: I is forced to 0 and the
//!   agent drives. The driver takes back control by steering once valid
//!   frames return (the detector starts from a clean history).
//! * An agent command that goes stale hands the vehicle to the human, who is
//!   known to be at the wheel (fresh frames): a take-over request, reported by
//!   `AGENT_STALE`. The agent gets authority back with its first fresh
//!   command while the human is not intervening.
//! * With neither, the output holds its last value (`Hold`): the ECU cannot do
//!   better on its own, and a vehicle-level function must react to the two
//!   faults. Before any input the output is α = 0.5 (straight ahead), `Hold`.
//! * Every recovery is immediate on the first fresh input; with a rate limit
//!   the output slews to the new source.

use crate::units::{
    alpha_from_angle_deg_saturating, alpha_rate_from_dps, angle_deg_from_alpha, clamp_finite, ALPHA_CENTRE,
};
use crate::ConfigError;

/// Steering-input time-out, µs: 10 STEERING periods at 100 Hz, 2 control
/// periods at 20 Hz. A longer outage leaves the human unable to intervene.
pub const STEERING_TIMEOUT_US: u64 = 100_000;
/// Agent-command time-out, µs: 2 control periods at 20 Hz (5 at 50 Hz).
pub const AGENT_TIMEOUT_US: u64 = 100_000;

/// A slewing transfer ends when the output is this close to its target (α;
/// 1e-6 α = 0.00027° of handwheel), so float rounding cannot stretch it by a step.
pub const TRANSFER_DONE_TOLERANCE: f32 = 1e-6;

/// Who drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Authority {
    /// The DRL agent's command is applied.
    Agent = 0,
    /// The human's handwheel angle is applied.
    Human = 1,
    /// Neither input is fresh: the last output is held.
    Hold = 2,
}

impl Authority {
    /// From the 2-bit code used on the wire (3 is invalid).
    #[must_use]
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Agent),
            1 => Some(Self::Human),
            2 => Some(Self::Hold),
            _ => None,
        }
    }

    /// The 2-bit wire code.
    #[must_use]
    pub const fn code(self) -> u8 {
        self as u8
    }
}

crate::flags_u8! {
    /// Fault bits, as carried in GUIDANCE byte 6 (bits 6, 7 reserved).
    pub struct Faults {
        /// No valid steering sample within the steering time-out.
        STEERING_TIMEOUT = 1 << 0;
        /// The latest steering input was invalid (E2E failure, non-finite).
        STEERING_INVALID = 1 << 1;
        /// No valid agent command within the agent time-out.
        AGENT_STALE = 1 << 2;
        /// The latest agent command was rejected (non-finite or outside [0, 1]).
        AGENT_INVALID = 1 << 3;
        /// The observation input failed (E2E, range) — set by the ECU.
        OBSERVATION_FAULT = 1 << 4;
        /// The policy could not run (no valid weights) — set by the ECU.
        POLICY_FAULT = 1 << 5;
    }
}

/// Switch parameters; [`Default`] is the paper's rigid switch on [0, 1].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwitchConfig {
    /// a_low (Eq. 2b), α.
    pub alpha_low: f32,
    /// a_high (Eq. 2b), α.
    pub alpha_high: f32,
    /// Steering-input time-out, µs ([`STEERING_TIMEOUT_US`]).
    pub steering_timeout_us: u64,
    /// Agent-command time-out, µs ([`AGENT_TIMEOUT_US`]).
    pub agent_timeout_us: u64,
    /// `None`: rigid transfer (paper). `Some(r)`: after an authority change
    /// the output slews at most `r` degrees of handwheel per second until it
    /// meets the new source.
    pub transfer_rate_limit_dps: Option<f32>,
}

impl Default for SwitchConfig {
    fn default() -> Self {
        Self::PAPER
    }
}

impl SwitchConfig {
    /// Rigid transfer on the full action range.
    pub const PAPER: Self = Self {
        alpha_low: 0.0,
        alpha_high: 1.0,
        steering_timeout_us: STEERING_TIMEOUT_US,
        agent_timeout_us: AGENT_TIMEOUT_US,
        transfer_rate_limit_dps: None,
    };

    /// Checks the parameters.
    ///
    /// # Errors
    /// [`ConfigError`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, reason| Err(ConfigError { field, reason });
        if !(self.alpha_low.is_finite() && (0.0..=1.0).contains(&self.alpha_low)) {
            return bad("alpha_low", "must be within [0, 1]");
        }
        if !(self.alpha_high.is_finite() && (0.0..=1.0).contains(&self.alpha_high)) {
            return bad("alpha_high", "must be within [0, 1]");
        }
        if self.alpha_low >= self.alpha_high {
            return bad("alpha_low", "must be below alpha_high");
        }
        if self.steering_timeout_us == 0 {
            return bad("steering_timeout_us", "must be > 0");
        }
        if self.agent_timeout_us == 0 {
            return bad("agent_timeout_us", "must be > 0");
        }
        if let Some(r) = self.transfer_rate_limit_dps {
            if !(r.is_finite() && r > 0.0) {
                return bad("transfer_rate_limit_dps", "must be finite and > 0");
            }
        }
        Ok(())
    }
}

/// Why an input was not taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum InputRejected {
    /// NaN or infinite.
    #[error("input is not finite")]
    NonFinite,
    /// Agent action outside [0, 1].
    #[error("agent action outside [0, 1]")]
    OutOfRange,
    /// Older than the input already held.
    #[error("input time stamp is older than the one held")]
    Older,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Timed {
    timestamp_us: u64,
    alpha: f32,
}

/// The switch's output for one control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwitchOutput {
    /// Applied action α, within [a_low, a_high].
    pub alpha: f32,
    /// Applied handwheel angle, degrees (positive left).
    pub angle_deg: f32,
    /// Who drives.
    pub authority: Authority,
    /// The I of Eq. 2a used this step: a detected intervention with a fresh
    /// steering input (forced 0 without one).
    pub intervention: bool,
    /// A rate-limited transfer is in progress.
    pub transferring: bool,
    /// Faults this step.
    pub faults: Faults,
    /// The agent's last valid action α (the GUIDANCE `AgentAngle`), if any.
    pub agent_alpha: Option<f32>,
    /// The human's last valid action α, if any.
    pub human_alpha: Option<f32>,
}

/// The authority switch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AuthoritySwitch {
    config: SwitchConfig,
    human: Option<Timed>,
    agent: Option<Timed>,
    human_invalid: bool,
    agent_invalid: bool,
    output_alpha: f32,
    authority: Authority,
    transferring: bool,
    last_step_us: Option<u64>,
}

impl AuthoritySwitch {
    /// A switch with checked parameters, in `Hold` at α = 0.5.
    ///
    /// # Errors
    /// [`ConfigError`] from [`SwitchConfig::validate`].
    pub fn new(config: SwitchConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self {
            config,
            human: None,
            agent: None,
            human_invalid: false,
            agent_invalid: false,
            output_alpha: clamp_finite(ALPHA_CENTRE, config.alpha_low, config.alpha_high),
            authority: Authority::Hold,
            transferring: false,
            last_step_us: None,
        })
    }

    /// The parameters.
    #[must_use]
    pub const fn config(&self) -> &SwitchConfig {
        &self.config
    }

    /// The current authority.
    #[must_use]
    pub const fn authority(&self) -> Authority {
        self.authority
    }

    /// The agent's last valid command α.
    #[must_use]
    pub fn agent_alpha(&self) -> Option<f32> {
        self.agent.map(|a| a.alpha)
    }

    /// A valid (E2E-checked) handwheel sample. Angles beyond ±135° saturate.
    ///
    /// # Errors
    /// [`InputRejected`]; the sample is then reported as `STEERING_INVALID`
    /// and does not refresh the input.
    pub fn human_sample(&mut self, timestamp_us: u64, angle_deg: f32) -> Result<(), InputRejected> {
        let Some(alpha) = alpha_from_angle_deg_saturating(angle_deg) else {
            self.human_invalid = true;
            return Err(InputRejected::NonFinite);
        };
        if self.human.is_some_and(|h| timestamp_us < h.timestamp_us) {
            return Err(InputRejected::Older);
        }
        self.human = Some(Timed { timestamp_us, alpha });
        self.human_invalid = false;
        Ok(())
    }

    /// A steering frame failed its E2E check or could not be decoded.
    pub fn human_input_fault(&mut self) {
        self.human_invalid = true;
    }

    /// The agent's command α.
    ///
    /// # Errors
    /// [`InputRejected`]; the command is then reported as `AGENT_INVALID` and
    /// does not refresh the input.
    pub fn agent_command(&mut self, timestamp_us: u64, alpha: f32) -> Result<(), InputRejected> {
        if !alpha.is_finite() {
            self.agent_invalid = true;
            return Err(InputRejected::NonFinite);
        }
        if !(0.0..=1.0).contains(&alpha) {
            self.agent_invalid = true;
            return Err(InputRejected::OutOfRange);
        }
        if self.agent.is_some_and(|a| timestamp_us < a.timestamp_us) {
            return Err(InputRejected::Older);
        }
        self.agent = Some(Timed { timestamp_us, alpha });
        self.agent_invalid = false;
        Ok(())
    }

    /// One control step at `now_us` with the detector's I.
    pub fn step(&mut self, now_us: u64, intervention: bool) -> SwitchOutput {
        let fresh =
            |input: Option<Timed>, timeout: u64| input.filter(|x| now_us.saturating_sub(x.timestamp_us) <= timeout);
        let human = fresh(self.human, self.config.steering_timeout_us);
        let agent = fresh(self.agent, self.config.agent_timeout_us);

        let mut faults = Faults::NONE;
        if human.is_none() {
            faults.insert(Faults::STEERING_TIMEOUT);
        }
        if self.human_invalid {
            faults.insert(Faults::STEERING_INVALID);
        }
        if agent.is_none() {
            faults.insert(Faults::AGENT_STALE);
        }
        if self.agent_invalid {
            faults.insert(Faults::AGENT_INVALID);
        }

        let intervention = intervention && human.is_some();
        let (authority, target) = match (human, agent) {
            (Some(h), _) if intervention => (Authority::Human, h.alpha),
            (_, Some(a)) => (Authority::Agent, a.alpha),
            (Some(h), None) => (Authority::Human, h.alpha),
            (None, None) => (Authority::Hold, self.output_alpha),
        };

        let dt_us = self.last_step_us.map_or(0, |t| now_us.saturating_sub(t));
        self.last_step_us = Some(now_us);
        if authority != self.authority {
            self.transferring = self.config.transfer_rate_limit_dps.is_some() && authority != Authority::Hold;
            self.authority = authority;
        }
        let target = clamp_finite(target, self.config.alpha_low, self.config.alpha_high);
        let alpha = match (self.transferring, self.config.transfer_rate_limit_dps) {
            (true, Some(limit_dps)) => {
                #[allow(clippy::cast_precision_loss)] // dt ≪ 2^24 µs in practice
                let max_step = alpha_rate_from_dps(limit_dps) * (dt_us as f32 * 1e-6);
                let delta = target - self.output_alpha;
                if libm::fabsf(delta) <= max_step + TRANSFER_DONE_TOLERANCE {
                    self.transferring = false;
                    target
                } else {
                    self.output_alpha + max_step.copysign(delta)
                }
            }
            _ => {
                self.transferring = false;
                target
            }
        };
        self.output_alpha = clamp_finite(alpha, self.config.alpha_low, self.config.alpha_high);
        SwitchOutput {
            alpha: self.output_alpha,
            angle_deg: angle_deg_from_alpha(self.output_alpha),
            authority,
            intervention: authority == Authority::Human && intervention,
            transferring: self.transferring,
            faults,
            agent_alpha: self.agent.map(|a| a.alpha),
            human_alpha: self.human.map(|h| h.alpha),
        }
    }
}

#[cfg(test)]
mod tests;
