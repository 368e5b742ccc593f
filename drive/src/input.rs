//! From what the page sends (a gamepad axis, the arrow keys) to handwheel
//! samples at 100 Hz that pass the STEERING codec and its E2E check, as a
//! wheel on CAN does.

use crate::shared::{InputKind, Shared};
use firmware_core::e2e::{Protector, Receiver};
use firmware_core::wire::steering::{Steering, SteeringRepr};
use firmware_core::wire::{ClassicFrame, STEERING};
use hugdrl_sim::human::{HandwheelReading, HumanInput, HumanView};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Duration;

/// Keyboard wheel speed while a key is held, °/s: 2.5 × the detector's
/// take-over rate ε1 (108 °/s, `firmware_core::detector::ACTIVATE_RATE_DPS`),
/// so that a held key is an unmistakable take-over, and the action's whole
/// ±135° in one second.
pub const KEY_RATE_DPS: f32 = 270.0;
/// Keyboard wheel speed back to centre with no key held, °/s (a
/// spring-centred wheel; the detector releases once it is still for t_N).
pub const CENTRE_RATE_DPS: f32 = 270.0;
const _: () = assert!(KEY_RATE_DPS > firmware_core::detector::ACTIVATE_RATE_DPS, "a held key must take over");

/// A G29-class wheel's travel either side of centre, ° (900° lock to lock).
/// The action spans ±135° of it (`firmware_core::units::HANDWHEEL_RANGE_DEG`):
/// beyond that the applied angle saturates, as the paper's wheel did.
pub const DEFAULT_WHEEL_RANGE_DEG: f32 = 450.0;
/// Axis values this close to centre read as centre (a worn stick's drift).
pub const DEFAULT_DEAD_ZONE: f32 = 0.02;
/// No message from the page for this long and the input is stale: no
/// sample is taken (a silent sensor), and after the switch's steering
/// time-out (100 ms, `firmware_core::authority::STEERING_TIMEOUT_US`) the
/// agent has the vehicle. The page sends its state every 10 ms.
pub const INPUT_STALE_US: u64 = 100_000;
/// STEERING sample period, µs (the frame's, 100 Hz).
pub const SAMPLE_PERIOD_US: u64 = STEERING.period_us as u64;

/// A gamepad axis to a handwheel angle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WheelMapping {
    /// Angle at full axis travel, ° (positive left).
    pub range_deg: f32,
    /// |axis| below this reads as 0; the rest is rescaled to keep full travel.
    pub dead_zone: f32,
    /// Flip the direction (an axis whose positive side is left).
    pub invert: bool,
}

impl Default for WheelMapping {
    fn default() -> Self {
        Self { range_deg: DEFAULT_WHEEL_RANGE_DEG, dead_zone: DEFAULT_DEAD_ZONE, invert: false }
    }
}

impl WheelMapping {
    /// The handwheel angle of axis value `axis` (the Gamepad API's −1 left
    /// to 1 right); `None` for a value that is not finite.
    #[must_use]
    pub fn angle_deg(&self, axis: f32) -> Option<f32> {
        if !axis.is_finite() {
            return None;
        }
        let a = axis.clamp(-1.0, 1.0);
        let dz = self.dead_zone.clamp(0.0, 0.99);
        let m = if a.abs() <= dz { 0.0 } else { a.signum() * (a.abs() - dz) / (1.0 - dz) };
        // Axis right is positive, the handwheel's left is.
        let sign = if self.invert { 1.0 } else { -1.0 };
        Some(sign * m * self.range_deg)
    }

    /// Checks the fields (a flag's value).
    ///
    /// # Errors
    /// A range that is not a positive finite angle, a dead zone outside [0, 1).
    pub fn validate(&self) -> Result<(), String> {
        if !(self.range_deg.is_finite() && self.range_deg > 0.0) {
            return Err(format!("--wheel-range-deg {}: must be a positive angle", self.range_deg));
        }
        if !(0.0..1.0).contains(&self.dead_zone) {
            return Err(format!("--dead-zone {}: must be in [0, 1)", self.dead_zone));
        }
        Ok(())
    }
}

/// The keyboard's wheel: turns at [`KEY_RATE_DPS`] while a key is held,
/// returns to centre at [`CENTRE_RATE_DPS`] when none is, within ±`limit_deg`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VirtualWheel {
    /// Angle, ° (positive left).
    pub angle_deg: f32,
    /// Travel either side, °.
    pub limit_deg: f32,
}

impl VirtualWheel {
    /// At centre, with the action's travel (±135°).
    #[must_use]
    pub fn new() -> Self {
        Self { angle_deg: 0.0, limit_deg: firmware_core::units::HANDWHEEL_RANGE_DEG }
    }

    /// Advances `dt_s` with the keys held; returns the new angle.
    pub fn advance(&mut self, dt_s: f32, left: bool, right: bool) -> f32 {
        let step = match (left, right) {
            (true, false) => KEY_RATE_DPS * dt_s,
            (false, true) => -KEY_RATE_DPS * dt_s,
            _ => {
                let c = CENTRE_RATE_DPS * dt_s;
                (-self.angle_deg).clamp(-c, c)
            }
        };
        self.angle_deg = (self.angle_deg + step).clamp(-self.limit_deg, self.limit_deg);
        self.angle_deg
    }
}

impl Default for VirtualWheel {
    fn default() -> Self {
        Self::new()
    }
}

/// The page's wheel as a [`HumanInput`]: each reading waits until the wall
/// clock reaches its simulated time (the session runs in real time, held
/// while paused), takes the page's newest input, turns it into an angle,
/// sends that through a STEERING frame and an E2E receiver, and gives the
/// decoded angle, or no reading while the page is silent.
#[derive(Debug)]
pub struct BrowserWheel {
    shared: Arc<Shared>,
    mapping: WheelMapping,
    keys: VirtualWheel,
    protector: Protector,
    receiver: Receiver,
    counter: u8,
    guided: bool,
    last_seq: u64,
    /// Samples taken, and refused (stale input, E2E, a value no frame carries).
    pub counts: (u64, u64),
}

impl BrowserWheel {
    /// Reads `shared`'s input with `mapping` for a gamepad.
    #[must_use]
    pub fn new(shared: Arc<Shared>, mapping: WheelMapping) -> Self {
        Self {
            shared,
            mapping,
            keys: VirtualWheel::new(),
            protector: Protector::new(STEERING.data_ids),
            receiver: Receiver::new(STEERING.receiver_config()),
            counter: 0,
            guided: true,
            last_seq: 0,
            counts: (0, 0),
        }
    }

    /// The page's angle now, before the codec; `None` while it is stale.
    fn raw_angle_deg(&mut self) -> Option<(f32, u64, f64)> {
        let input = self.shared.input();
        let fresh =
            input.connected && input.received.is_some_and(|r| r.elapsed() <= Duration::from_micros(INPUT_STALE_US));
        let dt_s = SAMPLE_PERIOD_US as f32 / 1e6;
        if !fresh {
            // The keys are not held any more: the wheel is back at centre
            // when the page returns.
            self.keys = VirtualWheel::new();
            return None;
        }
        let angle = match input.kind {
            InputKind::Keyboard => Some(self.keys.advance(dt_s, input.left, input.right)),
            InputKind::Gamepad => self.mapping.angle_deg(input.axis),
        }?;
        Some((angle, input.seq, input.sent_ms))
    }

    /// `angle_deg` through a STEERING frame and the E2E receiver.
    fn through_the_codec(&mut self, angle_deg: f32) -> Option<f32> {
        let repr = SteeringRepr {
            angle_deg: angle_deg.clamp(-780.0, 780.0),
            rate_dps: 0.0,
            angle_valid: true,
            rate_valid: false,
        };
        self.protector.set_next_counter(self.counter);
        self.counter = (self.counter + 1) % 16;
        let frame: ClassicFrame = repr.to_frame(&mut self.protector).ok()?;
        if !self.receiver.check(Some(frame.payload())).is_usable() {
            return None;
        }
        let parsed = SteeringRepr::parse(&Steering::new_checked(frame.payload()).ok()?).ok()?;
        parsed.angle_valid.then_some(parsed.angle_deg)
    }
}

impl HumanInput for BrowserWheel {
    fn begin_episode(&mut self, episode: u64, _seed: u64) {
        self.guided = self.shared.guided(episode);
        self.shared.restart_clock();
    }

    fn available(&self) -> bool {
        self.guided
    }

    fn handwheel(&mut self, _view: &HumanView<'_>, t_us: u64) -> Option<HandwheelReading> {
        self.shared.wait_until(t_us);
        let taken = self.raw_angle_deg().and_then(|(a, seq, sent_ms)| {
            let decoded = self.through_the_codec(a)?;
            if seq > self.last_seq {
                self.last_seq = seq;
                self.shared.latency_sampled(sent_ms);
            }
            Some(decoded)
        });
        match taken {
            Some(angle_deg) => {
                self.counts.0 += 1;
                self.shared.set_wheel(Some(angle_deg));
                Some(HandwheelReading { angle_deg })
            }
            None => {
                self.counts.1 += 1;
                self.shared.set_wheel(None);
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_axis_maps_to_the_handwheel_with_dead_zone_and_invert() {
        let m = WheelMapping::default();
        assert_eq!(m.angle_deg(0.0), Some(0.0));
        assert_eq!(m.angle_deg(0.01), Some(0.0));
        // Full right is −450° (right is negative), full left +450°.
        assert_eq!(m.angle_deg(1.0), Some(-450.0));
        assert_eq!(m.angle_deg(-1.0), Some(450.0));
        assert_eq!(m.angle_deg(7.0), Some(-450.0));
        // The dead zone's edge is 0 and travel is rescaled beyond it.
        let half = m.angle_deg(0.51).unwrap();
        assert!((half + 450.0 * 0.49 / 0.98).abs() < 1e-3, "{half}");
        let inv = WheelMapping { invert: true, ..m };
        assert_eq!(inv.angle_deg(1.0), Some(450.0));
        assert_eq!(m.angle_deg(f32::NAN), None);
        assert!(WheelMapping { range_deg: 0.0, ..m }.validate().is_err());
        assert!(WheelMapping { dead_zone: 1.0, ..m }.validate().unwrap_err().contains("--dead-zone"));
    }

    #[test]
    fn a_held_key_turns_the_wheel_faster_than_the_take_over_rate_and_it_recentres() {
        let mut w = VirtualWheel::new();
        let dt = 0.01;
        for _ in 0..10 {
            w.advance(dt, true, false);
        }
        // 0.1 s at 270 °/s: 27°, faster than ε1's 108 °/s.
        assert!((w.angle_deg - 27.0).abs() < 1e-3, "{}", w.angle_deg);
        for _ in 0..100 {
            w.advance(dt, true, false);
        }
        assert_eq!(w.angle_deg, 135.0);
        for _ in 0..49 {
            w.advance(dt, false, false);
        }
        assert!((w.angle_deg - 2.7).abs() < 1e-2, "{}", w.angle_deg);
        w.advance(dt, false, false);
        w.advance(dt, false, false);
        assert_eq!(w.angle_deg, 0.0);
        // Both keys: no turn, back to centre.
        w.advance(dt, false, true);
        assert!(w.angle_deg < 0.0);
        w.advance(dt, true, true);
        assert_eq!(w.angle_deg, 0.0);
    }
}
