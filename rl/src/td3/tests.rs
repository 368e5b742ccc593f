//! Hand-computed checks of the TD3 target, the actor losses and ω_I.
//!
//! The networks are linear: the actor μ(s) = 0.5 + 0.5·tanh(w s + b) and
//! critics Q(s, a) = w_s s + w_a a + b, so every number below is worked out
//! on paper in the comments.

use super::*;
use crate::replay::Batch;

fn tiny(method: Method) -> Agent {
    let config = Td3Config { actor_hidden: vec![], critic_hidden: vec![], ..Td3Config::default() };
    let mut rng = Rng::seed_from_u64(1);
    let mut a = Agent::new(method, config, GuidanceConfig::default(), ObsShape::Vector(1), &mut rng, &Device::Cpu)
        .expect("agent");
    // μ = μ′ = 0.5 (w = b = 0); Q1 = s + 2a; Q2 = s + a + 0.5; Q1′ = s + 4a; Q2′ = s + a + 0.5.
    let actor = vec![vec![0.0], vec![0.0]];
    a.set_all([
        actor.clone(),
        actor,
        vec![vec![1.0, 2.0], vec![0.0]],
        vec![vec![1.0, 1.0], vec![0.5]],
        vec![vec![1.0, 4.0], vec![0.0]],
        vec![vec![1.0, 1.0], vec![0.5]],
    ])
    .expect("set");
    a
}

fn batch() -> Batch {
    Batch {
        len: 3,
        obs: vec![1.0, 0.0, 2.0],
        action: vec![0.9, 0.2, 0.4],
        reward: vec![1.0, 0.5, -1.0],
        done: vec![0.0, 1.0, 0.0],
        next_obs: vec![1.0, 0.0, 2.0],
        human: vec![1.0, 0.0, 1.0],
        steps: vec![1.0; 3],
    }
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-5
}

#[test]
fn critic_target_uses_clipped_noise_min_q_and_done_mask() {
    let agent = tiny(Method::Td3);
    // μ′(s′) = 0.5; a′ = clip(0.5 + ε, 0, 1) = [0.6, 0.3, 1.0] (1.2 clipped).
    // Row 0: Q1′ = 1 + 4·0.6 = 3.4, Q2′ = 1 + 0.6 + 0.5 = 2.1 → y = 1 + 0.95·2.1 = 2.995.
    // Row 1: done → y = r = 0.5 (no bootstrap through the crash).
    // Row 2: Q1′ = 2 + 4 = 6, Q2′ = 2 + 1 + 0.5 = 3.5 → y = −1 + 0.95·3.5 = 2.325.
    let y = agent.critic_target(&batch(), &[0.1, -0.2, 0.7]).expect("target");
    assert!(close(y[0], 2.995) && close(y[1], 0.5) && close(y[2], 2.325), "{y:?}");
    // Negative noise lowers the target action: the authors' code clamped
    // the noise to [0, 1] and could not.
    let y_neg = agent.critic_target(&batch(), &[-0.4, 0.0, 0.0]).expect("target");
    // Row 0: a′ = 0.1: Q1′ = 1.4, Q2′ = 1.6 → y = 1 + 0.95·1.4 = 2.33.
    assert!(close(y_neg[0], 2.33), "{y_neg:?}");
}

#[test]
fn a_k_step_row_bootstraps_with_gamma_to_the_k() {
    let agent = tiny(Method::Td3);
    let mut b = batch();
    // Row 0 spans 3 steps: y = 1 + 0.95³·2.1 = 2.8004975; row 1 is still
    // terminal (no bootstrap whatever k); row 2 spans 2: y = −1 + 0.95²·3.5.
    b.steps = vec![3.0, 4.0, 2.0];
    let y = agent.critic_target(&b, &[0.1, -0.2, 0.7]).expect("target");
    assert!(close(y[0], 1.0 + 0.857_375 * 2.1) && close(y[1], 0.5) && close(y[2], -1.0 + 0.9025 * 3.5), "{y:?}");
}

#[test]
fn td3_actor_loss_is_minus_mean_q1() {
    // Q1(s, μ) = s + 2·0.5 = [2, 1, 3] → L = −2.
    let (l, w) = tiny(Method::Td3).actor_loss_of(&batch(), 0).expect("loss");
    assert!(close(l, -2.0), "{l}");
    assert_eq!(w.pg, vec![1.0; 3]);
    // HI-RL has the same actor update.
    let (l, _) = tiny(Method::HiRl).actor_loss_of(&batch(), 0).expect("loss");
    assert!(close(l, -2.0), "{l}");
}

#[test]
fn q_normalisation_scales_the_policy_gradient_by_kappa_over_mean_abs_q() {
    // Q1(s, μ) = [2, 1, 3], mean|Q| = 2; κ = 2.5 → the −Q term × 1.25:
    // TD3: L = −1.25·2 = −2.5; IA-RL: (3·0.17 − 1.25·1)/3.
    let mut agent = tiny(Method::Td3);
    agent.guidance.q_norm = 2.5;
    let (l, _) = agent.actor_loss_of(&batch(), 0).expect("loss");
    assert!(close(l, -2.5), "{l}");
    let mut agent = tiny(Method::IaRl);
    agent.guidance.q_norm = 2.5;
    let (l, _) = agent.actor_loss_of(&batch(), 0).expect("loss");
    assert!(close(l, (3.0 * 0.17 - 1.25) / 3.0), "{l}");
}

#[test]
fn ia_rl_masks_the_policy_gradient_on_human_samples() {
    // pg = [0, 1, 0], imitation 3·I: L = (3·0.4² − 1 + 3·0.1²)/3 = −0.49/3.
    let (l, w) = tiny(Method::IaRl).actor_loss_of(&batch(), 0).expect("loss");
    assert_eq!(w.pg, vec![0.0, 1.0, 0.0]);
    assert_eq!(w.imitation, vec![3.0, 0.0, 3.0]);
    assert!(close(l, -0.49 / 3.0), "{l}");
}

#[test]
fn hug_drl_paper_omega_is_the_batch_supremum() {
    // Q1(s, a) = [2.8, 0.4, 2.8], Q1(s, μ) = [2, 1, 3]; human rows 0 and 2:
    // sup exp = max(e^0.8, e^−0.2) = e^0.8; ω = λ^0·(e^0.8 − 1).
    let omega = 0.8_f32.exp() - 1.0;
    let (l, w) = tiny(Method::HugDrl).actor_loss_of(&batch(), 0).expect("loss");
    assert!(close(w.omega, omega), "{}", w.omega);
    assert_eq!(w.pg, vec![1.0; 3]);
    assert!(close(w.imitation[0], omega) && w.imitation[1] == 0.0 && close(w.imitation[2], omega));
    let expect = (-6.0 + omega * (0.16 + 0.01)) / 3.0;
    assert!(close(l, expect), "{l} vs {expect}");
    // At episode k the weight decays by λ^k.
    let (_, w10) = tiny(Method::HugDrl).actor_loss_of(&batch(), 10).expect("loss");
    assert!(close(w10.omega, 0.997_f32.powi(10) * omega), "{}", w10.omega);
}

#[test]
fn hug_drl_authors_code_weights_per_sample_from_the_target_critic() {
    let mut agent = tiny(Method::HugDrl);
    agent.guidance.omega = OmegaVariant::AuthorsCode;
    // Q1′(s, a) = s + 4a = [4.6, 0.8, 3.6]; Q1′(s, μ) = [3, 2, 4].
    // Row 0: w = e^1.6 − 1; row 2: e^−0.4 < 1 → w = 0.
    let k = 100;
    let d = 0.997_f32.powi(k);
    let w0 = 1.6_f32.exp() - 1.0;
    let im0 = d * (3.0 * d + 3.0 * (1.0 - d) * w0);
    let im2 = d * (3.0 * d);
    let (l, w) = agent.actor_loss_of(&batch(), k as u64).expect("loss");
    assert_eq!(w.pg, vec![0.0, 1.0, 0.0]);
    assert!(close(w.imitation[0], im0) && w.imitation[1] == 0.0 && close(w.imitation[2], im2), "{w:?}");
    let expect = (im0 * 0.16 - 1.0 + im2 * 0.01) / 3.0;
    assert!(close(l, expect), "{l} vs {expect}");
}

#[test]
fn omega_weights_on_a_three_sample_batch_by_hand() {
    let g = GuidanceConfig::default();
    let human = [1.0, 1.0, 0.0];
    let q = QValues { human: &human, q_a: &[1.0, 3.0, 9.0], q_mu: &[2.0, 1.0, 0.0], qt_a: &[0.0; 3], qt_mu: &[0.0; 3] };
    // Paper: sup over human rows of exp(q_a − q_mu) = max(e^−1, e^2) = e^2 (the
    // non-human row's e^9 does not count).
    let w = actor_weights(Method::HugDrl, &g, 0, q);
    assert!(close(w.omega, (2.0_f32.exp() - 1.0).min(g.omega_max)), "{}", w.omega);
    // No human sample: ω = 0.
    let w = actor_weights(Method::HugDrl, &g, 0, QValues { human: &[0.0; 3], ..q });
    assert_eq!(w.omega, 0.0);
    // Every Q gap negative: max(·, 1) − 1 = 0.
    let w = actor_weights(Method::HugDrl, &g, 0, QValues { q_a: &[0.0, 0.0, 0.0], q_mu: &[1.0, 1.0, 1.0], ..q });
    assert_eq!(w.omega, 0.0);
    // The bound stops exp() overflowing.
    let w = actor_weights(Method::HugDrl, &g, 0, QValues { q_a: &[200.0, 0.0, 0.0], ..q });
    assert_eq!(w.omega, g.omega_max);
}

#[test]
fn td3_learns_a_one_step_bandit() {
    // r = −(a − 0.8)², every step terminal: μ(s) must move to 0.8.
    let config = Td3Config {
        actor_hidden: vec![16],
        critic_hidden: vec![32, 32],
        lr_actor: 3e-3,
        lr_critic: 3e-3,
        tau: 0.05,
        batch: 64,
        ..Td3Config::default()
    };
    let mut rng = Rng::seed_from_u64(5);
    let mut agent =
        Agent::new(Method::Td3, config, GuidanceConfig::default(), ObsShape::Vector(1), &mut rng, &Device::Cpu)
            .expect("agent");
    let mut replay = crate::replay::Replay::new(10_000, 1);
    let mut b = Batch::default();
    for _ in 0..1500 {
        let a = rng.uniform() as f32;
        let r = -(a - 0.8) * (a - 0.8);
        replay.push(crate::replay::Transition {
            obs: &[1.0],
            action: a,
            reward: r,
            done: true,
            next_obs: &[1.0],
            human: false,
            steps: 1,
        });
    }
    for _ in 0..4000 {
        replay.sample_into(64, &mut rng, &mut b);
        agent.update(&b, 0, &mut rng).expect("update");
    }
    let a = agent.act(&[1.0]).expect("act");
    assert!((a - 0.8).abs() < 0.05, "μ(s) = {a}");
}

#[test]
fn caps_spatial_term_adds_lambda_times_the_mean_action_gap() {
    // μ(s) = 0.5 + 0.5·tanh(s) (w = 1, b = 0); s = [1, 0, 2], s̃ = [1.1, 0, 1.5]:
    // the term is λ_S·mean_i |μ(s_i) − μ(s̃_i)|, on top of the TD3 loss
    // −mean Q1(s, μ(s)) = −mean(s + 2μ(s)).
    let mut agent = tiny(Method::Td3);
    agent.actor.set_params(vec![vec![1.0], vec![0.0]]).expect("actor");
    agent.config.smooth_weight = 2.0;
    let b = batch();
    let s = agent.obs_tensor(3, &b.obs).expect("s");
    let s_flat = Tensor::from_slice(&b.obs, (3, 1), &Device::Cpu).expect("s");
    let a = Tensor::from_slice(&b.action, (3, 1), &Device::Cpu).expect("a");
    let mu = |x: f32| 0.5 + 0.5 * x.tanh();
    let base = -(b.obs.iter().map(|&x| x + 2.0 * mu(x)).sum::<f32>()) / 3.0;
    let gap = ((mu(1.0) - mu(1.1)).abs() + (mu(2.0) - mu(1.5)).abs()) / 3.0;
    let (l, _) = agent.actor_loss(&b, &s, &s_flat, &a, 0, Some(&[1.1, 0.0, 1.5])).expect("loss");
    assert!(close(l.to_scalar::<f32>().expect("scalar"), base + 2.0 * gap), "{l} vs {}", base + 2.0 * gap);
    let (l0, _) = agent.actor_loss(&b, &s, &s_flat, &a, 0, None).expect("loss");
    assert!(close(l0.to_scalar::<f32>().expect("scalar"), base));
}
