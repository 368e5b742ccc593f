//! `Trainer::from_base`: a fine-tuning run starts from its base run's
//! networks, replay, normalisation and exploration, counts from zero, and
//! refuses settings the base's networks cannot take.

use hugdrl_rl::config::TrainConfig;
use hugdrl_rl::error::RlError;
use hugdrl_rl::td3::Method;
use hugdrl_rl::train::Trainer;
use hugdrl_sim::human::GuidanceMode;
use hugdrl_sim::ObsKind;

#[test]
fn a_fine_tuning_run_continues_its_base_and_counts_from_zero() {
    let device = candle_core::Device::Cpu;
    let base_cfg = TrainConfig { method: Method::Td3, max_steps: 400, seed: 3, ..TrainConfig::default() };
    let mut base = Trainer::new(base_cfg.clone(), &device).unwrap();
    base.run(&mut |_| {}).unwrap();
    base.save().unwrap();
    let tune = TrainConfig {
        method: Method::HugDrl,
        guidance_mode: GuidanceMode::FineTuning,
        seed: 11,
        episodes: 2,
        max_steps: 1_000_000,
        ..base_cfg.clone()
    };
    let t = Trainer::from_base(&base.state, tune.clone(), true, &device).unwrap();
    assert_eq!(t.state.agent.nets, base.state.agent.nets, "the base's networks");
    assert_eq!(t.state.replay.len(), base.state.replay.len(), "the base's replay");
    let fresh = Trainer::from_base(&base.state, tune.clone(), false, &device).unwrap();
    assert_eq!((fresh.state.replay.len(), &fresh.state.agent.nets), (0, &base.state.agent.nets));
    assert_eq!(t.state.norm, base.state.norm, "the base's normalisation, not one drawn from the new seed");
    assert_eq!((t.state.episode, t.state.steps, t.state.log.len()), (0, 0, 0));
    assert_eq!(t.float_policy().alpha(&vec![0.3; t.float_policy().input_len()]), {
        let n = base.float_policy();
        n.alpha(&vec![0.3; n.input_len()])
    });
    let mut t = t;
    t.run(&mut |_| {}).unwrap();
    assert_eq!(t.state.episode, 2);
    assert!(t.state.log.iter().all(|l| l.human_available), "the first ten episodes are guided");
    assert_ne!(t.state.agent.nets, base.state.agent.nets, "it learned online");

    let image = TrainConfig { observation: ObsKind::Image, ..tune.clone() };
    assert!(matches!(
        Trainer::from_base(&base.state, image, true, &device),
        Err(RlError::BaseMismatch { field: "observation", .. })
    ));
    let pre = TrainConfig { pretrain: true, ..tune };
    assert!(matches!(Trainer::from_base(&base.state, pre, true, &device), Err(RlError::Setting { .. })));
}
