//! Human-intervention detector: the paper's Eq. 22–23 in physical units.
//!
//! The paper marks a human intervention I(s_t) = 1 when the handwheel rate
//! dα/dt exceeds ε1 = 0.02, and ends it once dα/dt < ε2 = 0.01 has held for
//! t_N = 0.2 s (Methods, "Human intervention activation and termination").
//! α is the normalised wheel angle (±135° → [0, 1]) and the authors' code
//! takes dα/dt as the change between consecutive 20 Hz samples, so the
//! thresholds are per 0.05 s step. In physical units:
//!
//! | paper | here | derivation |
//! |---|---|---|
//! | ε1 = 0.02 / step | [`ACTIVATE_RATE_DPS`] = 108 °/s | 0.02 × 270° / 0.05 s |
//! | ε2 = 0.01 / step | [`RELEASE_RATE_DPS`] = 54 °/s | 0.01 × 270° / 0.05 s |
//! | t_N = 0.2 s | [`RELEASE_HOLD_US`] = 200 000 µs | |
//! | one 20 Hz step | [`RATE_WINDOW_US`] = 50 000 µs | derivative window |
//!
//! **Rate estimate, independent of the sample rate.** The rate of each sample
//! is the mean rate since the stored sample whose age is closest to the
//! 50 ms window (ties go to the older one): at 20 Hz that is the previous
//! sample, exactly the paper's quantity; at 50/100 Hz (and with jittered
//! time stamps) it spans the same 50 ms, so the thresholds mean the same
//! thing at any rate and sensor noise is not amplified by short sample
//! intervals. A ±0.1° sensor with 0.1°/bit quantisation moves at most 0.3°
//! in 50 ms, i.e. 6 °/s, an order of magnitude below ε2.
//!
//! **Decisions.** Activation when |rate| > ε1 (either steering direction);
//! release on the first sample at which |rate| < ε2 has held at every sample
//! since a first quiet sample at least t_N earlier. A decision applies to the
//! sample that caused it: no one-step lag (the authors' code had one).
//!
//! **Angle rule (optional).** For a force-feedback wheel that follows the
//! agent, the paper notes a human can also be detected by the wheel being
//! more than 5° away from the commanded angle; [`AngleRule`] activates on
//! that, evaluated only while not intervening and not within a hold-off after
//! a release (so the wheel's actuator can bring it back to the command).
//!
//! **Gaps.** A sample more than [`MAX_SAMPLE_GAP_US`] after the previous one
//! restarts the rate history (no derivative across a gap); the intervention
//! state is kept, and a release needs a fresh t_N of quiet samples. Samples
//! that are not finite or not later than the previous one are rejected and
//! change nothing. Whether the steering *input* is alive at all is the
//! authority switch's watchdog ([`crate::authority`]).

use crate::units::HANDWHEEL_SPAN_DEG;
use crate::ConfigError;

/// Paper ε1 (normalised α per 20 Hz step), Eq. 22.
pub const PAPER_EPSILON_1: f32 = 0.02;
/// Paper ε2 (normalised α per 20 Hz step), Eq. 23.
pub const PAPER_EPSILON_2: f32 = 0.01;
/// The paper's training step, in microseconds (20 Hz, Methods).
pub const PAPER_STEP_US: u64 = 50_000;
/// The same step in seconds (the division rounds to the nearest `f32`, as
/// the literal 0.05 does).
pub const PAPER_STEP_S: f32 = PAPER_STEP_US as f32 / 1e6;

/// Activation threshold on |dα/dt|: ε1 · 270° / 0.05 s = 108 °/s.
pub const ACTIVATE_RATE_DPS: f32 = 108.0;
/// Release threshold on |dα/dt|: ε2 · 270° / 0.05 s = 54 °/s.
pub const RELEASE_RATE_DPS: f32 = 54.0;
/// t_N: how long the wheel must stay quiet before release (Eq. 23), µs.
pub const RELEASE_HOLD_US: u64 = 200_000;
/// Window of the rate estimate: one paper step (20 Hz), µs.
pub const RATE_WINDOW_US: u64 = 50_000;
/// Largest interval between samples across which a rate is computed, µs.
/// Five 20 Hz periods.
pub const MAX_SAMPLE_GAP_US: u64 = 250_000;
/// Angle rule threshold: handwheel vs commanded angle, degrees (paper, Methods).
pub const ANGLE_RULE_THRESHOLD_DEG: f32 = 5.0;
/// Angle rule hold-off after a release, µs: time for a following wheel's
/// actuator to return the wheel to the agent's command.
pub const ANGLE_RULE_HOLDOFF_US: u64 = 500_000;
/// Default history capacity: enough for a 50 ms window up to 300 Hz.
pub const DEFAULT_HISTORY: usize = 16;

/// One handwheel-angle sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandwheelSample {
    /// Sample time, µs on a monotonic clock (sensor or receive time stamp).
    pub timestamp_us: u64,
    /// Handwheel angle, degrees, positive left.
    pub angle_deg: f32,
}

/// The optional angle rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleRule {
    /// Activate when |handwheel − commanded| exceeds this, degrees.
    pub threshold_deg: f32,
    /// Not evaluated for this long after a release, µs.
    pub holdoff_us: u64,
}

impl Default for AngleRule {
    fn default() -> Self {
        Self { threshold_deg: ANGLE_RULE_THRESHOLD_DEG, holdoff_us: ANGLE_RULE_HOLDOFF_US }
    }
}

/// Detector parameters; [`Default`] gives the paper's values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectorConfig {
    /// ε1 in °/s ([`ACTIVATE_RATE_DPS`]).
    pub activate_rate_dps: f32,
    /// ε2 in °/s ([`RELEASE_RATE_DPS`]).
    pub release_rate_dps: f32,
    /// t_N in µs ([`RELEASE_HOLD_US`]).
    pub release_hold_us: u64,
    /// Rate-estimate window in µs ([`RATE_WINDOW_US`]).
    pub rate_window_us: u64,
    /// Largest sample interval without a history restart, µs
    /// ([`MAX_SAMPLE_GAP_US`]).
    pub max_sample_gap_us: u64,
    /// The angle rule, off by default (the paper's wheel does not follow).
    pub angle_rule: Option<AngleRule>,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self::PAPER
    }
}

impl DetectorConfig {
    /// The paper's values (Eq. 22–23 converted as in the module docs).
    pub const PAPER: Self = Self {
        activate_rate_dps: ACTIVATE_RATE_DPS,
        release_rate_dps: RELEASE_RATE_DPS,
        release_hold_us: RELEASE_HOLD_US,
        rate_window_us: RATE_WINDOW_US,
        max_sample_gap_us: MAX_SAMPLE_GAP_US,
        angle_rule: None,
    };

    /// Converts the paper's normalised thresholds (α per step of `step_s`
    /// seconds) into °/s.
    #[must_use]
    pub fn rate_dps_from_paper(epsilon: f32, step_s: f32) -> f32 {
        epsilon * HANDWHEEL_SPAN_DEG / step_s
    }

    /// Checks the parameters.
    ///
    /// # Errors
    /// [`ConfigError`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, reason| Err(ConfigError { field, reason });
        if !(self.activate_rate_dps.is_finite() && self.activate_rate_dps > 0.0) {
            return bad("activate_rate_dps", "must be finite and > 0");
        }
        if !(self.release_rate_dps.is_finite() && self.release_rate_dps > 0.0) {
            return bad("release_rate_dps", "must be finite and > 0");
        }
        if self.release_rate_dps > self.activate_rate_dps {
            return bad("release_rate_dps", "must not exceed activate_rate_dps (hysteresis)");
        }
        if self.rate_window_us == 0 {
            return bad("rate_window_us", "must be > 0");
        }
        if self.max_sample_gap_us < self.rate_window_us {
            return bad("max_sample_gap_us", "must be at least rate_window_us");
        }
        if let Some(rule) = self.angle_rule {
            if !(rule.threshold_deg.is_finite() && rule.threshold_deg > 0.0) {
                return bad("angle_rule.threshold_deg", "must be finite and > 0");
            }
        }
        Ok(())
    }
}

/// What triggered an activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trigger {
    /// |rate| > ε1.
    Rate,
    /// |handwheel − commanded| > angle-rule threshold.
    Angle,
}

/// A change of the intervention state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DetectorEvent {
    /// I went 0 → 1 at this sample.
    Activated(Trigger),
    /// I went 1 → 0 at this sample (t_N of quiet completed).
    Released,
    /// I went 1 → 0 by [`InterventionDetector::manual_release`].
    ManualRelease,
}

/// Why a sample was rejected (the state is unchanged).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleRejected {
    /// The angle is NaN or infinite.
    NonFinite,
    /// The time stamp is not later than the previous sample's.
    NonMonotonic,
}

/// The detector's output for one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// I(s_t) after this sample.
    pub intervention: bool,
    /// The rate estimate of this sample, °/s (`None` without a reference).
    pub rate_dps: Option<f32>,
    /// A state change caused by this sample.
    pub event: Option<DetectorEvent>,
    /// Set if the sample was rejected.
    pub rejected: Option<SampleRejected>,
    /// The rate history was restarted by a gap before this sample.
    pub gap_reset: bool,
}

/// Counters since construction (wrapping).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DetectorStats {
    /// Samples accepted.
    pub samples: u32,
    /// Samples rejected.
    pub rejected: u32,
    /// Activations.
    pub activations: u32,
    /// Releases (automatic and manual).
    pub releases: u32,
    /// History restarts after gaps.
    pub gap_resets: u32,
}

/// The detector, with a history of `N` samples (capacity in the type).
#[derive(Clone, Debug)]
pub struct InterventionDetector<const N: usize = DEFAULT_HISTORY> {
    config: DetectorConfig,
    history: [HandwheelSample; N],
    len: usize,
    active: bool,
    quiet_since_us: Option<u64>,
    released_at_us: Option<u64>,
    stats: DetectorStats,
}

const EMPTY: HandwheelSample = HandwheelSample { timestamp_us: 0, angle_deg: 0.0 };

impl<const N: usize> InterventionDetector<N> {
    /// A detector with checked parameters, not intervening.
    ///
    /// # Errors
    /// [`ConfigError`] from [`DetectorConfig::validate`], or a zero capacity.
    pub fn new(config: DetectorConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        if N < 2 {
            return Err(ConfigError { field: "N", reason: "history capacity must be at least 2" });
        }
        Ok(Self {
            config,
            history: [EMPTY; N],
            len: 0,
            active: false,
            quiet_since_us: None,
            released_at_us: None,
            stats: DetectorStats::default(),
        })
    }

    /// The parameters.
    #[must_use]
    pub const fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// I(s_t) now.
    #[must_use]
    pub const fn is_active(&self) -> bool {
        self.active
    }

    /// Counters.
    #[must_use]
    pub const fn stats(&self) -> &DetectorStats {
        &self.stats
    }

    /// The newest accepted sample.
    #[must_use]
    pub fn last_sample(&self) -> Option<HandwheelSample> {
        self.history.get(self.len.checked_sub(1)?).copied()
    }

    /// Forgets everything: not intervening, empty history.
    pub fn reset(&mut self) {
        self.len = 0;
        self.active = false;
        self.quiet_since_us = None;
        self.released_at_us = None;
    }

    /// Ends an intervention now (a wheel button, an operator). Returns whether
    /// one was active. A wheel still moving faster than ε1 re-activates at
    /// its next sample.
    pub fn manual_release(&mut self, timestamp_us: u64) -> Option<DetectorEvent> {
        if !self.active {
            return None;
        }
        self.active = false;
        self.quiet_since_us = None;
        self.released_at_us = Some(timestamp_us);
        self.stats.releases = self.stats.releases.wrapping_add(1);
        Some(DetectorEvent::ManualRelease)
    }

    /// Feeds one sample; `commanded_angle_deg` is the agent's current command
    /// (used only by the angle rule; `None` when unknown).
    pub fn update(&mut self, sample: HandwheelSample, commanded_angle_deg: Option<f32>) -> Detection {
        let mut out =
            Detection { intervention: self.active, rate_dps: None, event: None, rejected: None, gap_reset: false };
        if !sample.angle_deg.is_finite() {
            return self.reject(out, SampleRejected::NonFinite);
        }
        if let Some(last) = self.last_sample() {
            if sample.timestamp_us <= last.timestamp_us {
                return self.reject(out, SampleRejected::NonMonotonic);
            }
            if sample.timestamp_us.saturating_sub(last.timestamp_us) > self.config.max_sample_gap_us {
                self.len = 0;
                self.quiet_since_us = None;
                out.gap_reset = true;
                self.stats.gap_resets = self.stats.gap_resets.wrapping_add(1);
            }
        }
        self.push(sample);
        self.stats.samples = self.stats.samples.wrapping_add(1);
        let rate = self.rate_dps();
        out.rate_dps = rate;
        let t = sample.timestamp_us;
        if self.active {
            match rate {
                Some(r) if libm::fabsf(r) < self.config.release_rate_dps => {
                    let since = *self.quiet_since_us.get_or_insert(t);
                    if t.saturating_sub(since) >= self.config.release_hold_us {
                        self.active = false;
                        self.quiet_since_us = None;
                        self.released_at_us = Some(t);
                        self.stats.releases = self.stats.releases.wrapping_add(1);
                        out.event = Some(DetectorEvent::Released);
                    }
                }
                _ => self.quiet_since_us = None,
            }
        } else {
            let by_rate = rate.is_some_and(|r| libm::fabsf(r) > self.config.activate_rate_dps);
            let trigger = if by_rate {
                Some(Trigger::Rate)
            } else if self.angle_rule_fires(sample, commanded_angle_deg) {
                Some(Trigger::Angle)
            } else {
                None
            };
            if let Some(trigger) = trigger {
                self.active = true;
                self.quiet_since_us = None;
                self.stats.activations = self.stats.activations.wrapping_add(1);
                out.event = Some(DetectorEvent::Activated(trigger));
            }
        }
        out.intervention = self.active;
        out
    }

    fn reject(&mut self, mut out: Detection, why: SampleRejected) -> Detection {
        self.stats.rejected = self.stats.rejected.wrapping_add(1);
        out.rejected = Some(why);
        out
    }

    fn angle_rule_fires(&self, sample: HandwheelSample, commanded_angle_deg: Option<f32>) -> bool {
        let (Some(rule), Some(cmd)) = (self.config.angle_rule, commanded_angle_deg) else {
            return false;
        };
        if !cmd.is_finite() {
            return false;
        }
        let in_holdoff = self.released_at_us.is_some_and(|r| sample.timestamp_us.saturating_sub(r) < rule.holdoff_us);
        !in_holdoff && libm::fabsf(sample.angle_deg - cmd) > rule.threshold_deg
    }

    fn push(&mut self, sample: HandwheelSample) {
        if self.len >= N {
            self.history.copy_within(1.., 0);
            self.len = N.saturating_sub(1);
        }
        if let Some(slot) = self.history.get_mut(self.len) {
            *slot = sample;
            self.len = self.len.saturating_add(1);
        }
    }

    /// Mean rate since the stored sample whose age is closest to the window.
    #[allow(clippy::cast_precision_loss)] // ages ≤ N × max gap, far below 2^24 µs × 2^?
    fn rate_dps(&self) -> Option<f32> {
        let stored = self.history.get(..self.len)?;
        let (newest, older) = stored.split_last()?;
        let window = self.config.rate_window_us;
        let mut best: Option<(u64, HandwheelSample)> = None;
        for s in older.iter().rev() {
            let age = newest.timestamp_us.saturating_sub(s.timestamp_us);
            let miss = age.abs_diff(window);
            match best {
                // `<=`: iterating newest → oldest, so ties go to the older.
                Some((m, _)) if miss > m => {}
                _ => best = Some((miss, *s)),
            }
        }
        let (_, r) = best?;
        let age_s = newest.timestamp_us.saturating_sub(r.timestamp_us) as f32 * 1e-6;
        if age_s > 0.0 {
            Some((newest.angle_deg - r.angle_deg) / age_s)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests;
