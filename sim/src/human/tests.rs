use super::*;
use crate::guided::GuidedEnv;
use crate::scenario::Scenario;
use crate::{Outcome, SimConfig};
use firmware_core::{DetectorConfig, SwitchConfig};

use crate::agents::lane_keeper;

fn guided(k: usize, human: SimulatedParticipant) -> GuidedEnv<SimulatedParticipant> {
    let env = Env::new(Scenario::built_in(k).unwrap(), SimConfig::default()).unwrap();
    GuidedEnv::new(env, human, DetectorConfig::PAPER, SwitchConfig::PAPER).unwrap()
}

fn episode(
    g: &mut GuidedEnv<SimulatedParticipant>,
    episode: u64,
    seed: u64,
) -> (Option<Outcome>, crate::guided::InterventionStats) {
    g.reset(episode, seed).unwrap();
    loop {
        let a = lane_keeper(g.env().world());
        let s = g.step(a).unwrap();
        if s.step.terminated || s.step.truncated {
            return (s.step.info.outcome, g.stats());
        }
    }
}

fn proficient(seed: u64) -> SimulatedParticipant {
    SimulatedParticipant::new(
        ParticipantParams::draw(Proficiency::Proficient, Qualification::Qualified, seed),
        GuidanceMode::Continuous,
        seed,
    )
}

#[test]
fn participant_takes_over_in_risky_situations() {
    let mut successes = 0;
    let mut total = crate::guided::InterventionStats::default();
    for seed in 0..10 {
        let mut g = guided(0, proficient(seed));
        let (outcome, st) = episode(&mut g, 0, seed);
        assert!(st.takeovers >= 1 && st.human_steps > 0, "seed {seed}: {st:?}");
        total.steps += st.steps;
        total.human_steps += st.human_steps;
        successes += u32::from(outcome == Some(Outcome::Success));
        assert!(g.human().stats().grabs >= 1);
    }
    // Without the human the lane keeper hits car 0 every time; with a
    // proficient participant most episodes succeed.
    assert!(successes >= 7, "{successes}/10 succeeded");
    let rate = total.rate_by_step();
    assert!(rate > 0.05 && rate < 0.9, "intervention rate by step {rate}");
}

#[test]
fn participant_never_intervenes_while_idle() {
    // A safe agent on the empty freeway: nothing to correct.
    for seed in 0..10 {
        let mut g = guided(1, proficient(seed));
        let (outcome, st) = episode(&mut g, 0, seed);
        assert_eq!(outcome, Some(Outcome::Success));
        assert_eq!((st.takeovers, st.human_steps), (0, 0), "seed {seed}");
        assert_eq!(g.human().stats().grabs, 0);
    }
}

#[test]
fn fine_tuning_mode_guides_the_first_ten_episodes_only() {
    for seed in [1, 2] {
        let on: Vec<u64> =
            (0..40).filter(|&e| SimulatedParticipant::active_in(GuidanceMode::FineTuning, seed, e)).collect();
        assert_eq!(on, (0..FINETUNE_GUIDED_EPISODES).collect::<Vec<_>>());
    }
}

#[test]
fn intermittent_mode_is_30_of_every_100() {
    for seed in [1, 2, 3] {
        for block in 0..3 {
            let n = (block * 100..(block + 1) * 100)
                .filter(|&e| SimulatedParticipant::active_in(GuidanceMode::Intermittent, seed, e))
                .count();
            assert_eq!(n, 30);
        }
    }
    assert!((0..100).all(|e| SimulatedParticipant::active_in(GuidanceMode::Continuous, 1, e)));
    // An unavailable participant does not touch the wheel.
    let seed = 5;
    let idle_episode =
        (0..100).find(|&e| !SimulatedParticipant::active_in(GuidanceMode::Intermittent, seed, e)).unwrap();
    let p = SimulatedParticipant::new(
        ParticipantParams::profile(Proficiency::Proficient, Qualification::Qualified),
        GuidanceMode::Intermittent,
        seed,
    );
    let mut g = guided(0, p);
    let (outcome, st) = episode(&mut g, idle_episode, 9);
    assert_eq!(outcome, Some(Outcome::CollisionVehicle));
    assert_eq!(st.human_steps, 0);
}

#[test]
fn profiles_differ_as_documented() {
    let p = ParticipantParams::profile(Proficiency::Proficient, Qualification::Qualified);
    let n = ParticipantParams::profile(Proficiency::NonProficient, Qualification::Qualified);
    let u = ParticipantParams::profile(Proficiency::Proficient, Qualification::Unqualified);
    assert!(n.reaction_delay_s > p.reaction_delay_s && n.noise_deg > p.noise_deg && n.horizon_s < p.horizon_s);
    assert!(u.clearance_m < p.clearance_m && u.horizon_s < p.horizon_s);
    let a = ParticipantParams::draw(Proficiency::NonProficient, Qualification::Unqualified, 1);
    let b = ParticipantParams::draw(Proficiency::NonProficient, Qualification::Unqualified, 2);
    assert_ne!(a, b, "participants differ");
    assert_eq!(a, ParticipantParams::draw(Proficiency::NonProficient, Qualification::Unqualified, 1));
}

#[test]
fn guided_episodes_are_deterministic() {
    let run = || {
        let mut g = guided(0, proficient(3));
        g.reset(0, 11).unwrap();
        let mut trace = Vec::new();
        loop {
            let s = g.step(lane_keeper(g.env().world())).unwrap();
            trace.push((s.applied_alpha.to_bits(), s.intervention));
            if s.step.terminated || s.step.truncated {
                return trace;
            }
        }
    };
    assert_eq!(run(), run());
}
