//! The detector and the switch wired together, as the trainer, the CAN
//! bridge's ECU process and the ECU firmware all use them.
//!
//! Per steering sample: [`ControlCore::on_steering`] (the detector decides I
//! at that sample, the switch takes the angle). Per agent action:
//! [`ControlCore::on_agent`]. Per control step: [`ControlCore::step`], which
//! applies Eq. 2a with the detector's current I. When the steering input
//! times out the detector is reset, so a driver whose signal was lost takes
//! back control by steering again, never by a stale history.

use crate::authority::{AuthoritySwitch, Faults, InputRejected, SwitchConfig, SwitchOutput};
use crate::detector::{
    Detection, DetectorConfig, DetectorEvent, HandwheelSample, InterventionDetector, DEFAULT_HISTORY,
};
use crate::units::angle_deg_from_alpha;
use crate::ConfigError;

/// Detector + switch.
///
/// ```
/// use firmware_core::{ControlCore, DetectorConfig, SwitchConfig, Authority};
/// use firmware_core::detector::HandwheelSample;
///
/// let mut core: ControlCore = ControlCore::new(DetectorConfig::PAPER, SwitchConfig::PAPER)?;
/// // 20 Hz: the wheel is still, then turns 10° in one step (200 °/s > 108 °/s).
/// for (k, angle_deg) in [0.0, 0.0, 10.0].into_iter().enumerate() {
///     let t_us = k as u64 * 50_000;
///     core.on_steering(HandwheelSample { timestamp_us: t_us, angle_deg });
///     core.on_agent(t_us, 0.5)?;
///     let out = core.step(t_us);
///     assert_eq!(out.intervention, k == 2);
/// }
/// assert_eq!(core.switch().authority(), Authority::Human);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
pub struct ControlCore<const N: usize = DEFAULT_HISTORY> {
    detector: InterventionDetector<N>,
    switch: AuthoritySwitch,
}

impl<const N: usize> ControlCore<N> {
    /// Builds both parts.
    ///
    /// # Errors
    /// [`ConfigError`] from either configuration.
    pub fn new(detector: DetectorConfig, switch: SwitchConfig) -> Result<Self, ConfigError> {
        Ok(Self { detector: InterventionDetector::new(detector)?, switch: AuthoritySwitch::new(switch)? })
    }

    /// The detector.
    #[must_use]
    pub const fn detector(&self) -> &InterventionDetector<N> {
        &self.detector
    }

    /// The switch.
    #[must_use]
    pub const fn switch(&self) -> &AuthoritySwitch {
        &self.switch
    }

    /// A valid handwheel sample (E2E already checked).
    pub fn on_steering(&mut self, sample: HandwheelSample) -> Detection {
        let commanded = self.switch.agent_alpha().map(angle_deg_from_alpha);
        let detection = self.detector.update(sample, commanded);
        if detection.rejected.is_some() {
            self.switch.human_input_fault();
        } else {
            // Finite and monotonic: the detector accepted it, so will the switch.
            let _ = self.switch.human_sample(sample.timestamp_us, sample.angle_deg);
        }
        detection
    }

    /// A steering frame failed E2E or decoding.
    pub fn on_steering_fault(&mut self) {
        self.switch.human_input_fault();
    }

    /// The agent's action α.
    ///
    /// # Errors
    /// [`InputRejected`] (reported as `AGENT_INVALID` at the next step).
    pub fn on_agent(&mut self, timestamp_us: u64, alpha: f32) -> Result<(), InputRejected> {
        self.switch.agent_command(timestamp_us, alpha)
    }

    /// Ends an intervention now (wheel button).
    pub fn manual_release(&mut self, timestamp_us: u64) -> Option<DetectorEvent> {
        self.detector.manual_release(timestamp_us)
    }

    /// One control step.
    pub fn step(&mut self, now_us: u64) -> SwitchOutput {
        let out = self.switch.step(now_us, self.detector.is_active());
        if out.faults.contains(Faults::STEERING_TIMEOUT) {
            self.detector.reset();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::authority::Authority;

    #[test]
    fn intervention_applies_at_the_step_of_the_sample() {
        let mut c: ControlCore = ControlCore::new(DetectorConfig::PAPER, SwitchConfig::PAPER).unwrap();
        // 20 Hz: wheel still, then a 10° jerk in one step (200 °/s).
        for (k, angle) in [0.0_f32, 0.0, 0.0, 10.0].into_iter().enumerate() {
            let t = k as u64 * 50_000;
            c.on_agent(t, 0.5).unwrap();
            c.on_steering(HandwheelSample { timestamp_us: t, angle_deg: angle });
            let out = c.step(t);
            assert_eq!(out.intervention, k == 3, "step {k}");
            assert_eq!(out.authority, if k == 3 { Authority::Human } else { Authority::Agent });
        }
    }

    #[test]
    fn steering_timeout_resets_the_detector() {
        let mut c: ControlCore = ControlCore::new(DetectorConfig::PAPER, SwitchConfig::PAPER).unwrap();
        c.on_steering(HandwheelSample { timestamp_us: 0, angle_deg: 0.0 });
        c.on_steering(HandwheelSample { timestamp_us: 50_000, angle_deg: 20.0 });
        assert!(c.detector().is_active());
        c.on_agent(200_000, 0.5).unwrap();
        let out = c.step(200_000);
        assert_eq!(out.authority, Authority::Agent);
        assert!(!c.detector().is_active());
    }
}
