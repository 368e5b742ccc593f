use super::*;
use std::{vec, vec::Vec};

/// Deterministic xorshift noise in [-1, 1].
struct Noise(u64);
impl Noise {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// The test manoeuvre: wheel still at 0° until 1.0 s, then a 150 °/s ramp
/// (steer `sign`) until 1.5 s (75°), then held.
fn ramp(t_us: u64, sign: f32) -> f32 {
    let t = t_us as f32 * 1e-6;
    sign * 150.0 * (t - 1.0).clamp(0.0, 0.5)
}

/// Runs the detector over `samples` and returns (activation, release) times in µs.
fn run(samples: impl Iterator<Item = (u64, f32)>) -> (Vec<u64>, Vec<u64>) {
    let mut d: InterventionDetector = InterventionDetector::new(DetectorConfig::PAPER).unwrap();
    let (mut on, mut off) = (Vec::new(), Vec::new());
    for (t, a) in samples {
        let det = d.update(HandwheelSample { timestamp_us: t, angle_deg: a }, None);
        assert!(det.rejected.is_none());
        match det.event {
            Some(DetectorEvent::Activated(Trigger::Rate)) => {
                assert!(det.intervention, "decision applies to this sample");
                on.push(t);
            }
            Some(DetectorEvent::Released) => {
                assert!(!det.intervention);
                off.push(t);
            }
            None => {}
            other => panic!("unexpected {other:?}"),
        }
    }
    (on, off)
}

fn uniform(period_us: u64, until_us: u64, sign: f32) -> impl Iterator<Item = (u64, f32)> {
    (0..=until_us / period_us).map(move |k| (k * period_us, ramp(k * period_us, sign)))
}

#[test]
fn paper_thresholds_convert_to_physical_units() {
    let e1 = DetectorConfig::rate_dps_from_paper(PAPER_EPSILON_1, PAPER_STEP_S);
    let e2 = DetectorConfig::rate_dps_from_paper(PAPER_EPSILON_2, PAPER_STEP_S);
    assert!((e1 - ACTIVATE_RATE_DPS).abs() < 1e-3, "{e1}");
    assert!((e2 - RELEASE_RATE_DPS).abs() < 1e-3, "{e2}");
    assert_eq!(RATE_WINDOW_US, crate::units::us_from_s(PAPER_STEP_S));
}

/// 20 Hz: the reference is the previous sample (50 ms).
/// 1.05 s: 7.5° in 50 ms = 150 °/s > 108 → on.
/// 1.55 s: first sample after the ramp with rate 0 → quiet from 1.55;
/// 1.55 + 0.2 = 1.75 s → off.
#[test]
fn hand_computed_20_hz() {
    for sign in [1.0, -1.0] {
        assert_eq!(run(uniform(50_000, 3_000_000, sign)), (vec![1_050_000], vec![1_750_000]));
    }
}

/// 50 Hz: stored ages 40 ms and 60 ms tie for the 50 ms window; the older wins.
/// 1.02: 3°/60 ms = 50; 1.04: 6°/60 ms = 100; 1.06: 9°/60 ms = 150 > 108 → on.
/// 1.52: (75−69)/60 ms = 100 > 54; 1.54: (75−72)/60 ms = 50 < 54 → quiet from
/// 1.54; off at 1.74.
#[test]
fn hand_computed_50_hz() {
    for sign in [1.0, -1.0] {
        assert_eq!(run(uniform(20_000, 3_000_000, sign)), (vec![1_060_000], vec![1_740_000]));
    }
}

/// 100 Hz: the reference is exactly 50 ms old.
/// 1.03: 4.5°/50 ms = 90; 1.04: 6°/50 ms = 120 > 108 → on.
/// 1.53: (75−72)/50 ms = 60 > 54; 1.54: (75−73.5)/50 ms = 30 < 54 → quiet from
/// 1.54; off at 1.74.
#[test]
fn hand_computed_100_hz() {
    for sign in [1.0, -1.0] {
        assert_eq!(run(uniform(10_000, 3_000_000, sign)), (vec![1_040_000], vec![1_740_000]));
    }
}

#[test]
fn release_needs_the_full_hold_time() {
    // 100 Hz, ramp as before; a 0.3° twitch in 10 ms at 1.70 s (rate over the
    // window 0.3/0.05 = 6 °/s: still quiet) must not matter, but a 4° twitch at
    // 1.70 s (80 °/s > 54) restarts the quiet time.
    let small = uniform(10_000, 3_000_000, 1.0).map(|(t, a)| (t, if t == 1_700_000 { a + 0.3 } else { a }));
    assert_eq!(run(small).1, vec![1_740_000]);
    let big = uniform(10_000, 3_000_000, 1.0).map(|(t, a)| (t, if t == 1_700_000 { a + 4.0 } else { a }));
    // 1.70: (79−75)/50 ms = 80 → not quiet; 1.71‥1.74: references 1.66‥1.69
    // (75°) → 0 → quiet from 1.71; 1.75: reference 1.70 (79°) → 80 °/s → not
    // quiet; quiet again from 1.76 → off at 1.96.
    assert_eq!(run(big), (vec![1_040_000], vec![1_960_000]));
    // With a 20 Hz sensor the quiet run must cover samples 1.55..=1.75; at 1.70
    // it has only held 0.15 s.
    let (_, off) = run(uniform(50_000, 1_740_000, 1.0));
    assert!(off.is_empty(), "released early: {off:?}");
}

/// Jittered time stamps: the decisions stay within two sample periods (plus
/// the jitter) of the unjittered ones, and a release never comes before the
/// ramp's end + t_N.
#[test]
fn jittered_time_stamps_give_the_same_decisions() {
    for (period, jitter_us, seed) in [(10_000_u64, 3_000_u64, 7_u64), (20_000, 5_000, 11), (50_000, 5_000, 13)] {
        let (on0, off0) = run(uniform(period, 3_000_000, 1.0));
        let tolerance = 2 * period + 2 * jitter_us;
        for trial in 0..50 {
            let mut n = Noise(seed * 1000 + trial);
            let samples: Vec<(u64, f32)> = (0..=3_000_000 / period)
                .map(|k| {
                    let t = (k * period) as i64 + (n.next() * jitter_us as f32) as i64;
                    let t = t.max(0) as u64;
                    (t, ramp(t, 1.0))
                })
                .collect();
            let (on, off) = run(samples.into_iter());
            assert_eq!((on.len(), off.len()), (1, 1), "period {period} trial {trial}");
            assert!(on[0].abs_diff(on0[0]) <= tolerance, "period {period}: {on:?} vs {on0:?}");
            assert!(off[0].abs_diff(off0[0]) <= tolerance, "period {period}: {off:?} vs {off0:?}");
            assert!(off[0] >= 1_500_000 + RELEASE_HOLD_US, "{off:?}");
        }
    }
}

/// A real angle sensor: ±0.1° noise, 0.1°/bit quantisation, at 20/50/100 Hz,
/// holding the wheel still and while steering slowly (20 °/s): never triggers.
#[test]
fn sensor_noise_never_triggers() {
    for period in [10_000_u64, 20_000, 50_000] {
        let mut n = Noise(period);
        let mut d: InterventionDetector = InterventionDetector::new(DetectorConfig::PAPER).unwrap();
        let mut max_rate = 0.0_f32;
        for k in 0..(60_000_000 / period) {
            let t = k * period;
            // A 20 °/s triangle from 20 s to 40 s (up to 200° and back).
            let ts = t as f32 * 1e-6;
            let slow = if (20.0..40.0).contains(&ts) { 20.0 * (ts - 20.0).min(40.0 - ts) } else { 0.0 };
            let raw = 10.0 + slow + 0.1 * n.next();
            let quantised = (raw * 10.0).round() / 10.0;
            let det = d.update(HandwheelSample { timestamp_us: t, angle_deg: quantised }, None);
            assert!(!det.intervention, "triggered at {t} µs, period {period}");
            max_rate = max_rate.max(det.rate_dps.unwrap_or(0.0).abs());
        }
        assert!(max_rate < 30.0, "noise rate {max_rate}");
    }
}

#[test]
fn bad_samples_are_rejected_and_change_nothing() {
    let mut d: InterventionDetector = InterventionDetector::new(DetectorConfig::PAPER).unwrap();
    d.update(HandwheelSample { timestamp_us: 0, angle_deg: 0.0 }, None);
    let det = d.update(HandwheelSample { timestamp_us: 50_000, angle_deg: f32::NAN }, None);
    assert_eq!(det.rejected, Some(SampleRejected::NonFinite));
    let det = d.update(HandwheelSample { timestamp_us: 0, angle_deg: 50.0 }, None);
    assert_eq!(det.rejected, Some(SampleRejected::NonMonotonic));
    assert!(!det.intervention);
    assert_eq!(d.stats().rejected, 2);
    assert_eq!(d.last_sample(), Some(HandwheelSample { timestamp_us: 0, angle_deg: 0.0 }));
}

#[test]
fn gap_restarts_the_history() {
    let mut d: InterventionDetector = InterventionDetector::new(DetectorConfig::PAPER).unwrap();
    d.update(HandwheelSample { timestamp_us: 0, angle_deg: 0.0 }, None);
    // 90° after a 1 s gap: no rate across the gap, so no activation.
    let det = d.update(HandwheelSample { timestamp_us: 1_000_000, angle_deg: 90.0 }, None);
    assert!(det.gap_reset && det.rate_dps.is_none() && !det.intervention);
    // 300 ms later (a slow sensor): also a gap.
    let det = d.update(HandwheelSample { timestamp_us: 1_300_000, angle_deg: 0.0 }, None);
    assert!(det.gap_reset && !det.intervention);
    // Within 250 ms the rate counts again: 20° in 50 ms = 400 °/s.
    let det = d.update(HandwheelSample { timestamp_us: 1_350_000, angle_deg: 20.0 }, None);
    assert!(!det.gap_reset && det.intervention);
}

#[test]
fn manual_release_ends_an_intervention() {
    let mut d: InterventionDetector = InterventionDetector::new(DetectorConfig::PAPER).unwrap();
    for (t, a) in uniform(10_000, 1_100_000, 1.0) {
        d.update(HandwheelSample { timestamp_us: t, angle_deg: a }, None);
    }
    assert!(d.is_active());
    assert_eq!(d.manual_release(1_100_000), Some(DetectorEvent::ManualRelease));
    assert!(!d.is_active());
    assert_eq!(d.manual_release(1_100_000), None);
    // Still turning at 150 °/s: re-activates at the next sample.
    let det = d.update(HandwheelSample { timestamp_us: 1_110_000, angle_deg: ramp(1_110_000, 1.0) }, None);
    assert_eq!(det.event, Some(DetectorEvent::Activated(Trigger::Rate)));
}

#[test]
fn angle_rule_for_following_wheels() {
    let config = DetectorConfig { angle_rule: Some(AngleRule::default()), ..DetectorConfig::PAPER };
    let mut d: InterventionDetector = InterventionDetector::new(config).unwrap();
    // The wheel follows the agent's command (slow, 20 °/s) within 5°.
    let mut t = 0;
    while t < 1_000_000 {
        let cmd = 20.0 * t as f32 * 1e-6;
        let det = d.update(HandwheelSample { timestamp_us: t, angle_deg: cmd - 4.9 }, Some(cmd));
        assert!(!det.intervention);
        t += 10_000;
    }
    // The human holds the wheel against it slowly: 5.1° off → on, at this sample.
    let det = d.update(HandwheelSample { timestamp_us: t, angle_deg: 14.9 }, Some(20.0));
    assert_eq!(det.event, Some(DetectorEvent::Activated(Trigger::Angle)));
    // Wheel still (rate 0) for t_N → released by the rate rule despite the offset.
    let mut off_at = None;
    for k in 1..=30 {
        let tk = t + k * 10_000;
        let det = d.update(HandwheelSample { timestamp_us: tk, angle_deg: 14.9 }, Some(20.0));
        if det.event == Some(DetectorEvent::Released) {
            off_at = Some(tk);
            break;
        }
    }
    let off_at = off_at.expect("released");
    assert_eq!(off_at, t + 10_000 + RELEASE_HOLD_US);
    // In the hold-off the offset does not re-activate; after it, it does.
    let det = d.update(HandwheelSample { timestamp_us: off_at + 400_000, angle_deg: 14.9 }, Some(20.0));
    assert!(!det.intervention);
    let det = d.update(HandwheelSample { timestamp_us: off_at + 500_000, angle_deg: 14.9 }, Some(20.0));
    assert_eq!(det.event, Some(DetectorEvent::Activated(Trigger::Angle)));
}

#[test]
fn config_is_validated() {
    let e = InterventionDetector::<16>::new(DetectorConfig { release_rate_dps: 200.0, ..DetectorConfig::PAPER })
        .unwrap_err();
    assert_eq!(e.field, "release_rate_dps");
    let e = InterventionDetector::<16>::new(DetectorConfig { activate_rate_dps: f32::NAN, ..DetectorConfig::PAPER })
        .unwrap_err();
    assert_eq!(e.field, "activate_rate_dps");
    assert_eq!(InterventionDetector::<1>::new(DetectorConfig::PAPER).unwrap_err().field, "N");
    assert!(InterventionDetector::<16>::new(DetectorConfig { max_sample_gap_us: 10, ..DetectorConfig::PAPER }).is_err());
}
