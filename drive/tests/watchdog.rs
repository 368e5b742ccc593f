//! The page's wheel in the ECU's chain, in real time: held keys take over,
//! and a page that goes silent mid-episode is a stale steering input, so
//! the switch's watchdog hands the vehicle to the agent.

use firmware_core::authority::{Authority, Faults};
use firmware_core::{DetectorConfig, SwitchConfig};
use hugdrl_drive::input::{BrowserWheel, WheelMapping};
use hugdrl_drive::shared::{InputKind, Shared};
use hugdrl_sim::guided::GuidedEnv;
use hugdrl_sim::human::GuidanceMode;
use hugdrl_sim::scenario::Scenario;
use hugdrl_sim::{Env, SimConfig};
use std::sync::Arc;
use std::time::Instant;

#[test]
fn a_silent_page_is_a_steering_time_out_and_the_agent_drives() {
    let shared = Arc::new(Shared::new(GuidanceMode::Continuous, 1));
    let press = |left: bool, seq: u64| {
        shared.with_input(|i| {
            i.connected = true;
            i.received = Some(Instant::now());
            i.kind = InputKind::Keyboard;
            i.left = left;
            i.seq = seq;
        });
    };
    press(false, 1);
    let env = Env::new(Scenario::built_in(0).unwrap(), SimConfig::default()).unwrap();
    let wheel = BrowserWheel::new(Arc::clone(&shared), WheelMapping::default());
    let mut g = GuidedEnv::new(env, wheel, DetectorConfig::PAPER, SwitchConfig::PAPER).unwrap();
    g.reset(0, 7).unwrap();
    // Two steps with the wheel still, then the left key held.
    for _ in 0..2 {
        press(false, 1);
        assert!(!g.step(0.5).unwrap().intervention);
    }
    let mut took_over = None;
    for k in 0..6 {
        press(true, 2);
        let s = g.step(0.5).unwrap();
        if s.intervention && took_over.is_none() {
            took_over = Some(k);
        }
    }
    // 270 °/s is past ε1's 108 °/s within the first 50 ms window.
    assert_eq!(took_over, Some(0), "the held key takes over at once");
    assert_eq!(g.core().switch().authority(), Authority::Human);
    // The page goes silent: no samples from now on.
    shared.with_input(|i| i.connected = false);
    let mut out = None;
    for _ in 0..4 {
        out = Some(g.step(0.5).unwrap().output);
    }
    let out = out.unwrap();
    assert!(out.faults.contains(Faults::STEERING_TIMEOUT), "{:?}", out.faults);
    assert_eq!(out.authority, Authority::Agent);
    assert!(!out.intervention);
    assert!(g.human().counts.1 >= 20, "samples refused while silent: {:?}", g.human().counts);
}
