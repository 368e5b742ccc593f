use super::*;
use crate::units::alpha_from_angle_deg;

fn switch() -> AuthoritySwitch {
    AuthoritySwitch::new(SwitchConfig::PAPER).unwrap()
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-6
}

#[test]
fn eq_2a_selects_the_source() {
    let mut s = switch();
    s.human_sample(0, 27.0).unwrap();
    s.agent_command(0, 0.8).unwrap();
    let out = s.step(0, false);
    assert_eq!((out.authority, out.intervention, out.faults), (Authority::Agent, false, Faults::NONE));
    assert!(close(out.alpha, 0.8));
    let out = s.step(10_000, true);
    assert_eq!((out.authority, out.intervention), (Authority::Human, true));
    assert!(close(out.alpha, alpha_from_angle_deg(27.0)), "α = I·a_human");
    assert!((out.angle_deg - 27.0).abs() < 1e-4);
    let out = s.step(20_000, false);
    assert!(close(out.alpha, 0.8), "rigid transfer back");
}

#[test]
fn output_is_clamped_and_bad_inputs_never_pass() {
    let mut s = AuthoritySwitch::new(SwitchConfig { alpha_low: 0.1, alpha_high: 0.9, ..SwitchConfig::PAPER }).unwrap();
    s.human_sample(0, 400.0).unwrap(); // beyond +135°: saturates to α = 0
    s.agent_command(0, 0.95).unwrap();
    assert!(close(s.step(0, false).alpha, 0.9), "clamped to a_high");
    assert!(close(s.step(1, true).alpha, 0.1), "clamped to a_low");
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        assert_eq!(s.human_sample(2, bad), Err(InputRejected::NonFinite));
        assert_eq!(s.agent_command(2, bad), Err(InputRejected::NonFinite));
        let out = s.step(2, true);
        assert!(out.alpha.is_finite());
        assert!(out.faults.contains(Faults::STEERING_INVALID | Faults::AGENT_INVALID));
    }
    assert_eq!(s.agent_command(3, 1.5), Err(InputRejected::OutOfRange));
    assert_eq!(s.agent_command(3, -0.1), Err(InputRejected::OutOfRange));
    let out = s.step(3, false);
    assert!(close(out.alpha, 0.9), "last valid agent command still applies");
    assert!(out.faults.contains(Faults::AGENT_INVALID));
    s.agent_command(4, 0.5).unwrap();
    assert!(!s.step(4, false).faults.contains(Faults::AGENT_INVALID), "recovers with a valid command");
    assert_eq!(s.agent_command(1, 0.5), Err(InputRejected::Older));
}

#[test]
fn before_any_input_the_output_holds_centre() {
    let mut s = switch();
    let out = s.step(0, true);
    assert_eq!(out.authority, Authority::Hold);
    assert!(close(out.alpha, 0.5));
    assert!(out.faults.contains(Faults::STEERING_TIMEOUT | Faults::AGENT_STALE));
    assert!(!out.intervention);
}

#[test]
fn steering_timeout_forces_agent_and_recovers() {
    let mut s = switch();
    s.human_sample(0, -30.0).unwrap();
    for k in 0..=10_u64 {
        let t = k * 20_000;
        s.agent_command(t, 0.3).unwrap();
        let out = s.step(t, true);
        if t <= STEERING_TIMEOUT_US {
            assert_eq!(out.authority, Authority::Human, "t = {t}");
        } else {
            // Steering silent for > 100 ms: I forced to 0, the agent drives.
            assert_eq!((out.authority, out.intervention), (Authority::Agent, false), "t = {t}");
            assert!(out.faults.contains(Faults::STEERING_TIMEOUT));
            assert!(close(out.alpha, 0.3));
        }
    }
    // E2E failures do not refresh the input and are reported.
    s.human_input_fault();
    let out = s.step(220_000, true);
    assert!(out.faults.contains(Faults::STEERING_INVALID | Faults::STEERING_TIMEOUT));
    // A valid frame returns: recovered at once.
    s.human_sample(230_000, -30.0).unwrap();
    s.agent_command(230_000, 0.3).unwrap();
    let out = s.step(230_000, true);
    assert_eq!((out.authority, out.faults), (Authority::Human, Faults::NONE));
}

#[test]
fn stale_agent_hands_over_to_the_human() {
    let mut s = switch();
    s.agent_command(0, 0.7).unwrap();
    let mut t = 0;
    while t <= 300_000 {
        s.human_sample(t, 10.0).unwrap();
        let out = s.step(t, false);
        if t <= AGENT_TIMEOUT_US {
            assert_eq!(out.authority, Authority::Agent);
        } else {
            assert_eq!((out.authority, out.intervention), (Authority::Human, false), "fallback, not an intervention");
            assert!(out.faults.contains(Faults::AGENT_STALE));
            assert!(close(out.alpha, alpha_from_angle_deg(10.0)));
        }
        t += 10_000;
    }
    s.agent_command(t, 0.7).unwrap();
    s.human_sample(t, 10.0).unwrap();
    let out = s.step(t, false);
    assert_eq!((out.authority, out.faults), (Authority::Agent, Faults::NONE));
}

#[test]
fn both_lost_holds_the_last_output() {
    let mut s = switch();
    s.agent_command(0, 0.62).unwrap();
    s.human_sample(0, 0.0).unwrap();
    assert!(close(s.step(0, false).alpha, 0.62));
    let out = s.step(500_000, false);
    assert_eq!(out.authority, Authority::Hold);
    assert!(close(out.alpha, 0.62));
    assert_eq!(out.faults, Faults::STEERING_TIMEOUT | Faults::AGENT_STALE);
    // The agent comes back first.
    s.agent_command(510_000, 0.4).unwrap();
    let out = s.step(510_000, false);
    assert_eq!(out.authority, Authority::Agent);
    assert!(close(out.alpha, 0.4));
}

#[test]
fn rate_limited_transfer_is_bumpless() {
    // 270 °/s is 1 α/s: 0.02 α per 20 ms step.
    let mut s =
        AuthoritySwitch::new(SwitchConfig { transfer_rate_limit_dps: Some(270.0), ..SwitchConfig::PAPER }).unwrap();
    s.agent_command(0, 0.5).unwrap();
    s.human_sample(0, -27.0).unwrap(); // α = 0.6
    assert!(close(s.step(0, false).alpha, 0.5));
    let mut t = 0;
    let mut seen = std::vec::Vec::new();
    for _ in 0..8 {
        t += 20_000;
        s.agent_command(t, 0.5).unwrap();
        s.human_sample(t, -27.0).unwrap();
        let out = s.step(t, true);
        seen.push((out.alpha, out.transferring));
    }
    let want = [0.52, 0.54, 0.56, 0.58, 0.6, 0.6, 0.6, 0.6];
    for (k, ((a, tr), w)) in seen.iter().zip(want).enumerate() {
        assert!((a - w).abs() < 1e-5, "step {k}: {a} vs {w}");
        assert_eq!(*tr, k < 4, "step {k}");
    }
}

#[test]
fn config_is_validated() {
    let bad = |c: SwitchConfig| AuthoritySwitch::new(c).unwrap_err().field;
    assert_eq!(bad(SwitchConfig { alpha_low: 0.6, alpha_high: 0.4, ..SwitchConfig::PAPER }), "alpha_low");
    assert_eq!(bad(SwitchConfig { alpha_high: f32::NAN, ..SwitchConfig::PAPER }), "alpha_high");
    assert_eq!(bad(SwitchConfig { steering_timeout_us: 0, ..SwitchConfig::PAPER }), "steering_timeout_us");
    assert_eq!(
        bad(SwitchConfig { transfer_rate_limit_dps: Some(-1.0), ..SwitchConfig::PAPER }),
        "transfer_rate_limit_dps"
    );
}

#[test]
fn fault_bits() {
    assert_eq!(Faults::from_bits(0x40), None);
    assert_eq!(Faults::from_bits(0x3F), Some(Faults::ALL));
    assert_eq!(Authority::from_code(3), None);
    for a in [Authority::Agent, Authority::Human, Authority::Hold] {
        assert_eq!(Authority::from_code(a.code()), Some(a));
    }
}
