//! The end of a run counts the replay states on which the actor's α is
//! exactly 0 or 1 ([`Trainer::actor_saturation`]): there the tanh head
//! passes no gradient at all, so a fully saturated actor has stopped
//! learning.

use candle_core::Device;
use hugdrl_rl::config::TrainConfig;
use hugdrl_rl::td3::Method;
use hugdrl_rl::train::{Saturation, Trainer, SATURATION_STATES};

/// The actor's output bias set to `b` (its output weights stay small).
fn with_output_bias(t: &mut Trainer, b: f32) {
    let mut p = t.agent.actor.params();
    *p.last_mut().and_then(|v| v.first_mut()).expect("output bias") = b;
    t.agent.actor.set_params(p).expect("params");
}

#[test]
fn a_saturated_actor_is_counted_and_gets_no_gradient() {
    let device = Device::Cpu;
    let mut cfg = TrainConfig { max_steps: 300, seed: 3, ..TrainConfig::default() };
    cfg.td3.learning_starts = 100;
    let mut t = Trainer::new(cfg, &device).expect("trainer");
    t.run(&mut |_| {}).expect("run");
    let n = t.state.replay.len();
    assert!(n > 200, "replay {n}");

    with_output_bias(&mut t, 0.0);
    let sat = t.actor_saturation(SATURATION_STATES).unwrap().expect("a replay");
    assert_eq!((sat.states, sat.saturated), (n, 0));
    let z0 = sat.z_quartiles;
    assert!(z0.windows(2).all(|w| w[0] <= w[1]) && z0[0] < z0[4], "{z0:?}");
    assert_eq!(t.actor_saturation(50).unwrap().map(|s| s.states), Some(50), "evenly spaced, at most max_states");

    for b in [50.0_f32, -50.0] {
        with_output_bias(&mut t, b);
        let sat: Saturation = t.actor_saturation(SATURATION_STATES).unwrap().expect("a replay");
        assert_eq!((sat.states, sat.saturated), (n, n), "bias {b}");
        // z is the same pass before its head: every quartile moved by b.
        for (z, z0) in sat.z_quartiles.iter().zip(z0) {
            assert!((z - z0 - b).abs() < 1e-3, "bias {b}: z {z} against {z0}");
        }
        assert!(sat.to_string().ends_with("it no longer learns"), "{sat}");
        // What the count means: the head's slope, and so every parameter's
        // gradient, is exactly 0.
        assert_eq!(nonzero_gradients(&t), 0, "bias {b}");
    }
    with_output_bias(&mut t, 0.0);
    assert!(nonzero_gradients(&t) > 1000, "an unsaturated actor has gradients");
    let unsat = t.actor_saturation(SATURATION_STATES).unwrap().unwrap();
    assert!(!unsat.to_string().contains("no longer"), "{unsat}");
}

/// Nonzero entries of ∂(Σ α)/∂θ over three replay states.
fn nonzero_gradients(t: &Trainer) -> usize {
    let n = t.state.replay.len();
    let mut batch = hugdrl_rl::replay::Batch::default();
    t.state.replay.gather_into(&[0, n / 2, n - 1], &mut batch);
    let x = t.agent.obs_tensor(3, &batch.obs).unwrap();
    let grads = t.agent.actor.forward(&x).unwrap().sum_all().unwrap().backward().unwrap();
    let g: Vec<f32> = grads.get(t.agent.actor.theta()).expect("θ's gradient").to_vec1().unwrap();
    g.iter().filter(|v| **v != 0.0).count()
}

#[test]
fn vanilla_il_keeps_no_replay_to_count_on() {
    let cfg = TrainConfig { method: Method::VanillaIl, seed: 2, ..TrainConfig::default() };
    let mut t = Trainer::new(cfg, &Device::Cpu).expect("trainer");
    t.run(&mut |_| {}).expect("run");
    assert_eq!(t.actor_saturation(SATURATION_STATES).unwrap(), None);
}
