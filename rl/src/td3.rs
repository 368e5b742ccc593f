//! TD3 (Fujimoto et al. 2018) with the Hug-DRL actor loss (Eq. 8–10) and
//! the paper's baselines' actor losses, readable top to bottom in
//! [`Agent::update`].
//!
//! Notation follows the paper: μ the actor, Q1/Q2 the twin critics, primes
//! the target networks, I(s) the intervention flag stored in replay (Eq. 11).
//! Actions are α ∈ [0, 1] everywhere: the actor's output, the stored human
//! label, the critic's input and the target action.

use super::replay::Batch;
use candle_core::{Device, Tensor};
use hugdrl_nn::engine::side_by_side;
use hugdrl_nn::{mlp_specs, paper_cnn_specs, Adam, Head, LayerSpec, Net, NnError};
use hugdrl_sim::math as M;
use hugdrl_sim::rng::Rng;
use serde::{Deserialize, Serialize};

/// Which learning method (paper, Methods: Hug-DRL and baselines A–E).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The proposed method: TD3 + adaptive human-guidance actor loss (Eq. 8–10).
    HugDrl,
    /// Baseline A: fixed ω, policy gradient masked on human samples.
    IaRl,
    /// Baseline B: human actions replace the agent's; plain TD3 update.
    HiRl,
    /// Baseline C: TD3 without a human.
    Td3,
    /// Baseline D: behaviour cloning on noise-augmented human demonstrations.
    VanillaIl,
    /// Baseline E: DAgger with β-mixed control, learning only human labels.
    Dagger,
}

impl Method {
    /// The name as the paper writes it (plots, tables).
    #[must_use]
    pub fn display_name(self) -> &'static str {
        match self {
            Self::HugDrl => "Hug-DRL",
            Self::IaRl => "IA-RL",
            Self::HiRl => "HI-RL",
            Self::Td3 => "TD3",
            Self::VanillaIl => "Vanilla-IL",
            Self::Dagger => "DAgger",
        }
    }

    /// Whether a human guides the training episodes.
    #[must_use]
    pub fn uses_human(self) -> bool {
        !matches!(self, Self::Td3)
    }

    /// Whether the method is a TD3 learner (the others imitate).
    #[must_use]
    pub fn is_drl(self) -> bool {
        matches!(self, Self::HugDrl | Self::IaRl | Self::HiRl | Self::Td3)
    }
}

/// How Hug-DRL's ω_I is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum OmegaVariant {
    /// Eq. 9: one ω for the minibatch, ω = λ^k·(max[sup_I exp(Q1(s,a) − Q1(s,μ(s))), 1] − 1),
    /// the supremum over the minibatch's human samples; the policy gradient
    /// stays on every sample (Eq. 10).
    Paper,
    /// The authors' published code: per-sample w = max[exp(Q1′(s,a) − Q1′(s,μ(s))), 1] − 1
    /// from the *target* critic, blended as w_eff = 3δ + 3(1 − δ)w with
    /// δ = λ^k, times λ^k again; human samples get only this imitation term
    /// (no −Q).
    AuthorsCode,
}

/// TD3 hyperparameters (Supplementary Table 1 unless noted).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Td3Config {
    /// Replay capacity (Table 1: 384 000).
    pub buffer: usize,
    /// Minibatch N (Table 1: 128).
    pub batch: usize,
    /// Actor Adam learning rate (Table 1: 5e-4).
    pub lr_actor: f32,
    /// Critic Adam learning rate (Table 1: 2e-4).
    pub lr_critic: f32,
    /// Discount γ (Table 1: 0.95).
    pub gamma: f32,
    /// Polyak factor τ (Table 1: 0.001).
    pub tau: f32,
    /// Target-policy smoothing noise σ, α units (Table 1 "noise scale": 0.2).
    pub policy_noise: f32,
    /// Clip c of that noise, α units (Fujimoto et al.: 0.5).
    pub noise_clip: f32,
    /// Actor and target updates every d critic updates (Table 1: 2).
    pub policy_delay: u32,
    /// Steps n of the stored returns (the paper: 1; see
    /// [`crate::replay::NStepWindow`]).
    pub n_step: usize,
    /// Exploration noise σ at the start, α units (the authors' code: 0.5 in
    /// [−1, 1] units = 0.25 in α; hugdrl: 0.1, 27° of handwheel, since 0.25
    /// made every early step cost more in smoothness than it taught).
    pub explore_sd_start: f32,
    /// Exploration noise floor, α units (the authors' code: 0.05 → 0.025;
    /// hugdrl: 0.02).
    pub explore_sd_end: f32,
    /// Exploration decay per environment step (the authors' code: 0.99988;
    /// hugdrl: 0.99992, reaching the floor after about 20 000 steps).
    pub explore_decay: f32,
    /// Environment steps before the first update (the authors' code: 256).
    pub learning_starts: usize,
    /// Gradient updates per environment step.
    pub updates_per_step: u32,
    /// Actor hidden widths for the vector observation (the ECU's MLP).
    pub actor_hidden: Vec<usize>,
    /// Critic hidden widths for the vector observation (Fujimoto's 256, 256;
    /// the image critic uses the paper's 256, 256, 256).
    pub critic_hidden: Vec<usize>,
    /// Weight λ_S of CAPS' spatial smoothness term in the actor loss,
    /// λ_S·mean |μ(s) − μ(s̃)| with s̃ ~ N(s, σ_S) (Mysore et al. 2021,
    /// "Regularizing action policies for smooth control with reinforcement
    /// learning"; the paper: none). 0 turns it off.
    pub smooth_weight: f32,
    /// σ_S of that term, in normalised observation units (each feature
    /// spans [−1, 1]).
    pub smooth_sd: f32,
}

impl Default for Td3Config {
    fn default() -> Self {
        Self {
            buffer: 384_000,
            batch: 128,
            lr_actor: 5e-4,
            lr_critic: 2e-4,
            gamma: 0.95,
            tau: 0.001,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            n_step: 1,
            explore_sd_start: 0.1,
            explore_sd_end: 0.02,
            explore_decay: 0.99992,
            learning_starts: 256,
            updates_per_step: 1,
            actor_hidden: vec![64, 64],
            critic_hidden: vec![256, 256],
            smooth_weight: 0.0,
            smooth_sd: 0.05,
        }
    }
}

/// Human-guidance hyperparameters of Hug-DRL and IA-RL.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuidanceConfig {
    /// ω_I variant of Hug-DRL.
    pub omega: OmegaVariant,
    /// λ of Eq. 9, "slightly smaller than 1" (the authors' code: 0.997).
    pub lambda: f32,
    /// IA-RL's fixed ω and the authors' code's blend weight (the code: 3).
    pub fixed_weight: f32,
    /// Upper bound on ω_I (not in the paper: exp() of a large Q gap would
    /// overflow; 0 disables the bound).
    pub omega_max: f32,
    /// Scale of the policy-gradient term against the imitation term, as in
    /// TD3+BC (Fujimoto & Gu 2021): with κ > 0 the −Q1 term is multiplied by
    /// κ / mean|Q1(s, μ(s))| over the minibatch (a constant, no gradient),
    /// so that the imitation term's weight does not depend on the size of
    /// the returns (Eq. 10 leaves them unscaled: with Q values of tens, the
    /// human's (a − μ)² barely moves the actor). 0 (the default): Eq. 10 as
    /// printed. TD3+BC uses 2.5.
    pub q_norm: f32,
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self { omega: OmegaVariant::Paper, lambda: 0.997, fixed_weight: 3.0, omega_max: 20.0, q_norm: 0.0 }
    }
}

/// Per-sample coefficients of the actor loss
/// L = mean_i [ −pg_i·Q1(s_i, μ(s_i)) + imitation_i·(a_i − μ(s_i))² ].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ActorWeights {
    /// Policy-gradient coefficient per sample.
    pub pg: Vec<f32>,
    /// Imitation weight per sample (ω_I·I for Hug-DRL).
    pub imitation: Vec<f32>,
    /// The batch's ω_I (mean of the human samples' weights for the
    /// per-sample variant; 0 without human samples).
    pub omega: f32,
}

/// Q-values the actor weights need, one per sample.
#[derive(Clone, Copy, Debug)]
pub struct QValues<'a> {
    /// I(s_i) as 0/1.
    pub human: &'a [f32],
    /// Q1(s, a) with the stored action.
    pub q_a: &'a [f32],
    /// Q1(s, μ(s)).
    pub q_mu: &'a [f32],
    /// Q1′(s, a) (target critic; the authors-code variant).
    pub qt_a: &'a [f32],
    /// Q1′(s, μ(s)).
    pub qt_mu: &'a [f32],
}

/// The actor-loss coefficients of `method` at episode `episode` (k).
#[must_use]
pub fn actor_weights(method: Method, g: &GuidanceConfig, episode: u64, q: QValues<'_>) -> ActorWeights {
    let n = q.human.len();
    let decay = M::powf(g.lambda, episode as f32);
    let cap = |w: f32| if g.omega_max > 0.0 { w.min(g.omega_max) } else { w };
    let is_h = |i: usize| q.human[i] > 0.5;
    match method {
        Method::Td3 | Method::HiRl | Method::VanillaIl | Method::Dagger => {
            ActorWeights { pg: vec![1.0; n], imitation: vec![0.0; n], omega: 0.0 }
        }
        Method::IaRl => ActorWeights {
            pg: q.human.iter().map(|h| 1.0 - h).collect(),
            imitation: q.human.iter().map(|h| h * g.fixed_weight).collect(),
            omega: if q.human.iter().any(|&h| h > 0.5) { g.fixed_weight } else { 0.0 },
        },
        Method::HugDrl => match g.omega {
            OmegaVariant::Paper => {
                // Eq. 9: sup over the minibatch's human samples.
                let sup = (0..n).filter(|&i| is_h(i)).map(|i| M::expf(q.q_a[i] - q.q_mu[i])).fold(None, |m, v| {
                    Some(match m {
                        None => v,
                        Some(m) if v > m => v,
                        Some(m) => m,
                    })
                });
                let omega = sup.map_or(0.0, |s| cap(decay * (s.max(1.0) - 1.0)));
                ActorWeights { pg: vec![1.0; n], imitation: q.human.iter().map(|h| h * omega).collect(), omega }
            }
            OmegaVariant::AuthorsCode => {
                let mut sum = 0.0;
                let mut count = 0;
                let imitation: Vec<f32> = (0..n)
                    .map(|i| {
                        if !is_h(i) {
                            return 0.0;
                        }
                        let w = M::expf(q.qt_a[i] - q.qt_mu[i]).max(1.0) - 1.0;
                        let eff = cap(decay * (g.fixed_weight * decay + g.fixed_weight * (1.0 - decay) * w));
                        sum += eff;
                        count += 1;
                        eff
                    })
                    .collect();
                ActorWeights {
                    pg: q.human.iter().map(|h| 1.0 - h).collect(),
                    imitation,
                    omega: if count > 0 { sum / count as f32 } else { 0.0 },
                }
            }
        },
    }
}

/// What one update measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Critic loss (Q1 + Q2 mean squared TD errors).
    pub critic_loss: f32,
    /// Actor loss, when the actor was updated.
    pub actor_loss: Option<f32>,
    /// ω_I of the batch, when the actor was updated.
    pub omega: Option<f32>,
    /// Mean Q1(s, a) of the batch.
    pub mean_q: f32,
}

pub use super::env::ObsShape;

/// `a` and `b` side by side on the rayon pool, each pass on one thread, if
/// the pool has more than one thread; else one after the other (no hand-off
/// to a pool thread).
fn both<RA: Send, RB: Send>(a: impl FnOnce() -> RA + Send, b: impl FnOnce() -> RB + Send) -> (RA, RB) {
    if rayon::current_num_threads() > 1 {
        rayon::join(|| side_by_side(a), || side_by_side(b))
    } else {
        (a(), b())
    }
}

/// The actor, twin critics, their targets and optimisers.
#[derive(Debug)]
pub struct Agent {
    /// Hyperparameters.
    pub config: Td3Config,
    /// Guidance hyperparameters.
    pub guidance: GuidanceConfig,
    /// Method.
    pub method: Method,
    obs: ObsShape,
    device: Device,
    /// μ.
    pub actor: Net,
    actor_t: Net,
    /// Q1.
    pub q1: Net,
    /// Q2.
    pub q2: Net,
    q1_t: Net,
    q2_t: Net,
    opt_actor: Adam,
    opt_q1: Adam,
    opt_q2: Adam,
    /// Critic updates taken.
    pub updates: u64,
}

/// Everything of an [`Agent`] that a checkpoint needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    /// μ, μ′, Q1, Q2, Q1′, Q2′ parameters.
    pub nets: Vec<Vec<Vec<f32>>>,
    /// Actor, Q1, Q2 optimisers.
    pub opts: Vec<Adam>,
    /// Critic updates taken.
    pub updates: u64,
    /// μ's and μ′'s learned activation ranges (quantisation-aware runs;
    /// [`Net::act_ranges`]), empty for a float run.
    pub act_ranges: Vec<Vec<Option<(f32, f32)>>>,
}

impl Agent {
    /// A freshly initialised agent.
    ///
    /// # Errors
    /// candle failures.
    pub fn new(
        method: Method,
        config: Td3Config,
        guidance: GuidanceConfig,
        obs: ObsShape,
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Self, NnError> {
        let (actor_specs, critic_specs): (Vec<LayerSpec>, Vec<LayerSpec>) = match obs {
            ObsShape::Vector(n) => (mlp_specs(n, &config.actor_hidden, 1), mlp_specs(n + 1, &config.critic_hidden, 1)),
            ObsShape::Image { .. } => (paper_cnn_specs(), mlp_specs(obs.len() + 1, &[256, 256, 256], 1)),
        };
        let actor = Net::new(&actor_specs, Head::Alpha, obs.chw(), rng, device)?;
        let q1 = Net::new(&critic_specs, Head::Linear, [obs.len() + 1, 1, 1], rng, device)?;
        let q2 = Net::new(&critic_specs, Head::Linear, [obs.len() + 1, 1, 1], rng, device)?;
        let opt_actor = Adam::new(&actor, config.lr_actor);
        let opt_q1 = Adam::new(&q1, config.lr_critic);
        let opt_q2 = Adam::new(&q2, config.lr_critic);
        Ok(Self {
            actor_t: actor.duplicate()?,
            q1_t: q1.duplicate()?,
            q2_t: q2.duplicate()?,
            actor,
            q1,
            q2,
            opt_actor,
            opt_q1,
            opt_q2,
            config,
            guidance,
            method,
            obs,
            device: device.clone(),
            updates: 0,
        })
    }

    /// Observation shape.
    #[must_use]
    pub fn obs_shape(&self) -> ObsShape {
        self.obs
    }

    /// The device.
    #[must_use]
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Quantisation-aware training of the actor and its target: weights
    /// on the int8 grid ([`Net::set_int8_weights`]) and activations
    /// fake-quantised on ranges learned from the actor's training batches
    /// ([`Net::set_int8_activations`]).
    ///
    /// # Errors
    /// candle allocation failures.
    pub fn set_int8_actor(&mut self) -> Result<(), NnError> {
        self.actor.set_int8_weights(true)?;
        self.actor_t.set_int8_weights(true)?;
        self.actor.set_int8_activations(true);
        self.actor_t.set_int8_activations(true);
        Ok(())
    }

    /// A batch of observations as the actor's input tensor.
    ///
    /// # Errors
    /// Length mismatch.
    pub fn obs_tensor(&self, rows: usize, data: &[f32]) -> Result<Tensor, NnError> {
        Ok(match self.obs {
            ObsShape::Vector(n) => Tensor::from_slice(data, (rows, n), &self.device)?,
            ObsShape::Image { rows: h, cols: w } => Tensor::from_slice(data, (rows, 1, h, w), &self.device)?,
        })
    }

    /// μ(s) of one observation, α ∈ [0, 1].
    ///
    /// # Errors
    /// candle failures.
    pub fn act(&self, obs: &[f32]) -> Result<f32, NnError> {
        let x = self.obs_tensor(1, obs)?;
        let y = self.actor.forward(&x)?.flatten_all()?.to_vec1::<f32>()?;
        Ok(y.first().copied().unwrap_or(0.5).clamp(0.0, 1.0))
    }

    fn q(net: &Net, s_flat: &Tensor, a: &Tensor) -> Result<Tensor, NnError> {
        net.forward_pair(s_flat, a, false)
    }

    /// Q with the critic's weights as constants (no weight gradients).
    fn q_frozen(net: &Net, s_flat: &Tensor, a: &Tensor) -> Result<Tensor, NnError> {
        net.forward_pair(s_flat, a, true)
    }

    /// The critic target of Eq. 3–4, detached:
    /// a′ = clip(μ′(s′) + ε, 0, 1), y = r + γ (1 − done) min(Q1′, Q2′)(s′, a′).
    fn target(
        &self,
        s2: &Tensor,
        s2_flat: &Tensor,
        r: &Tensor,
        not_done: &Tensor,
        eps: &[f32],
    ) -> Result<Tensor, NnError> {
        let eps = Tensor::from_slice(eps, (eps.len(), 1), &self.device)?;
        let a2 = (self.actor_t.forward_frozen(s2)? + eps)?.clamp(0.0_f32, 1.0_f32)?;
        // The twin critics are independent: side by side, one thread each.
        let (q1, q2) = both(|| Self::q_frozen(&self.q1_t, s2_flat, &a2), || Self::q_frozen(&self.q2_t, s2_flat, &a2));
        let q_next = q1?.minimum(&q2?)?;
        Ok((r + (not_done * q_next)?.affine(f64::from(self.config.gamma), 0.0)?)?.detach())
    }

    /// (1 − done)·γ^(k−1) per row, k the steps the row spans: the target's
    /// γ·min Q′ term is scaled by it, so a k-step row bootstraps with γ^k
    /// (and a one-step row exactly as Eq. 4).
    fn bootstrap_weights(&self, b: &Batch) -> Vec<f32> {
        let g = self.config.gamma;
        b.done
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let k = b.steps.get(i).copied().unwrap_or(1.0);
                let extra = if k > 1.0 { g.powi(k as i32 - 1) } else { 1.0 };
                (1.0 - d) * extra
            })
            .collect()
    }

    /// The critic target of Eq. 3–4 for a batch and given (already clipped) smoothing
    /// noise: the y of every row.
    ///
    /// # Errors
    /// candle failures.
    pub fn critic_target(&self, b: &Batch, eps: &[f32]) -> Result<Vec<f32>, NnError> {
        let n = b.len;
        let dev = &self.device;
        let s2 = self.obs_tensor(n, &b.next_obs)?;
        let s2_flat = Tensor::from_slice(&b.next_obs, (n, self.obs.len()), dev)?;
        let r = Tensor::from_slice(&b.reward, (n, 1), dev)?;
        let not_done = Tensor::from_slice(&self.bootstrap_weights(b), (n, 1), dev)?;
        Ok(self.target(&s2, &s2_flat, &r, &not_done, eps)?.flatten_all()?.to_vec1::<f32>()?)
    }

    /// Sets every network's parameters (tests; a warm start). Order: μ, μ′,
    /// Q1, Q2, Q1′, Q2′.
    ///
    /// # Errors
    /// [`NnError::Shape`].
    pub fn set_all(&mut self, nets: [Vec<Vec<f32>>; 6]) -> Result<(), NnError> {
        let [a, at, q1, q2, q1t, q2t] = nets;
        self.actor.set_params(a)?;
        self.actor_t.set_params(at)?;
        self.q1.set_params(q1)?;
        self.q2.set_params(q2)?;
        self.q1_t.set_params(q1t)?;
        self.q2_t.set_params(q2t)?;
        Ok(())
    }

    /// One TD3 update on `b` at training episode `episode`; the target
    /// smoothing noise comes from `rng`.
    ///
    /// # Errors
    /// candle failures.
    pub fn update(&mut self, b: &Batch, episode: u64, rng: &mut Rng) -> Result<UpdateStats, NnError> {
        // The pool's other threads poll for the passes below that run side
        // by side instead of sleeping between them.
        hugdrl_nn::pool::keep_hot();
        let n = b.len;
        let dev = &self.device;
        let s = self.obs_tensor(n, &b.obs)?;
        let s2 = self.obs_tensor(n, &b.next_obs)?;
        let s_flat = Tensor::from_slice(&b.obs, (n, self.obs.len()), dev)?;
        let s2_flat = Tensor::from_slice(&b.next_obs, (n, self.obs.len()), dev)?;
        let a = Tensor::from_slice(&b.action, (n, 1), dev)?;
        let r = Tensor::from_slice(&b.reward, (n, 1), dev)?;
        let not_done = Tensor::from_slice(&self.bootstrap_weights(b), (n, 1), dev)?;
        let c = &self.config;

        // Target policy smoothing (Eq. 2b, 3): ε ~ N(0, σ) clipped to ±c,
        // zero-mean and in the actor's own units.
        let eps: Vec<f32> =
            (0..n).map(|_| ((rng.normal() as f32) * c.policy_noise).clamp(-c.noise_clip, c.noise_clip)).collect();
        let y = self.target(&s2, &s2_flat, &r, &not_done, &eps)?;

        // Critic loss (Eq. 5/7): the stored a is the human's α when I = 1.
        // L = mean (Q1 − y)² + mean (Q2 − y)²: the two terms share no
        // parameter, so each critic's forward, backward and Adam step run
        // side by side, one thread each.
        let step = |net: &mut Net, opt: &mut Adam| -> Result<(f32, f32), NnError> {
            let q = Self::q(net, &s_flat, &a)?;
            let loss = (&q - &y)?.sqr()?.mean_all()?;
            opt.step(net, &loss.backward()?)?;
            Ok((loss.to_scalar::<f32>()?, q.mean_all()?.to_scalar::<f32>()?))
        };
        let (r1, r2) = both(|| step(&mut self.q1, &mut self.opt_q1), || step(&mut self.q2, &mut self.opt_q2));
        let ((l1, mean_q1), (l2, _)) = (r1?, r2?);
        self.updates += 1;
        let mut stats = UpdateStats { critic_loss: l1 + l2, mean_q: mean_q1, ..UpdateStats::default() };

        // Delayed actor and target updates.
        if self.updates.is_multiple_of(u64::from(c.policy_delay.max(1))) {
            // CAPS' perturbed states s̃ = s + N(0, σ_S) (drawn only when the
            // term is on, so that runs without it keep their random stream).
            let perturbed = if c.smooth_weight > 0.0 {
                let sd = c.smooth_sd;
                Some(b.obs.iter().map(|v| v + sd * rng.normal() as f32).collect::<Vec<f32>>())
            } else {
                None
            };
            let (actor_loss, w) = self.actor_loss(b, &s, &s_flat, &a, episode, perturbed.as_deref())?;
            let grads = actor_loss.backward()?;
            self.opt_actor.step(&mut self.actor, &grads)?;
            self.actor.fold_observed();
            stats.actor_loss = Some(actor_loss.to_scalar::<f32>()?);
            stats.omega = Some(w.omega);
            let tau = c.tau;
            self.actor_t.soft_update_from(&self.actor, tau)?;
            self.q1_t.soft_update_from(&self.q1, tau)?;
            self.q2_t.soft_update_from(&self.q2, tau)?;
        }
        Ok(stats)
    }

    /// The actor loss (Eq. 8/10 and the baselines' forms):
    /// L = mean_i [−pg_i·Q1(s_i, μ(s_i)) + imitation_i·(a_i − μ(s_i))²],
    /// with the coefficients of [`actor_weights`]; with `perturbed` states
    /// s̃ (CAPS, [`Td3Config::smooth_weight`]) also + λ_S·mean_i |μ(s_i) − μ(s̃_i)|.
    fn actor_loss(
        &self,
        b: &Batch,
        s: &Tensor,
        s_flat: &Tensor,
        a: &Tensor,
        episode: u64,
        perturbed: Option<&[f32]>,
    ) -> Result<(Tensor, ActorWeights), NnError> {
        let n = b.len;
        // One pass over [s; s̃] when the smoothness term is on: the network
        // keeps one tape, so μ(s) and μ(s̃) come from the same forward.
        let (mu, smooth) = match perturbed {
            Some(p) => {
                let mut both_obs = b.obs.clone();
                both_obs.extend_from_slice(p);
                let out = self.actor.forward_observed(&self.obs_tensor(2 * n, &both_obs)?)?;
                let mu = out.narrow(0, 0, n)?;
                let mu_tilde = out.narrow(0, n, n)?;
                let term = (&mu - &mu_tilde)?.abs()?.mean_all()?.affine(f64::from(self.config.smooth_weight), 0.0)?;
                (mu, Some(term))
            }
            None => (self.actor.forward_observed(s)?, None),
        };
        let vals = |t: Tensor| -> Result<Vec<f32>, NnError> { Ok(t.flatten_all()?.to_vec1::<f32>()?) };
        // The critic is a constant here: only the actor's weights get
        // gradients. ω_I reads Q(s, a) too (Eq. 9: the online critic; the
        // authors' code: the target critic), a pass of the same size that
        // needs nothing of μ: the two run side by side, one thread each.
        let q_mu_pass = || Self::q_frozen(&self.q1, s_flat, &mu);
        let beside_q_a = |net: &Net| -> Result<(Tensor, Vec<f32>), NnError> {
            let (q_mu, q_a) = both(q_mu_pass, || vals(Self::q_frozen(net, s_flat, a)?));
            Ok((q_mu?, q_a?))
        };
        let (q_mu, q_a, q_mu_v, qt_a, qt_mu) = match (self.method, self.guidance.omega) {
            (Method::HugDrl, OmegaVariant::Paper) => {
                let (q_mu, q_a) = beside_q_a(&self.q1)?;
                let q_mu_v = vals(q_mu.detach())?;
                (q_mu, q_a, q_mu_v, Vec::new(), Vec::new())
            }
            (Method::HugDrl, OmegaVariant::AuthorsCode) => {
                let (q_mu, qt_a) = beside_q_a(&self.q1_t)?;
                let qt_mu = vals(Self::q_frozen(&self.q1_t, s_flat, &mu.detach())?)?;
                (q_mu, Vec::new(), Vec::new(), qt_a, qt_mu)
            }
            _ => (q_mu_pass()?, Vec::new(), Vec::new(), Vec::new(), Vec::new()),
        };
        let w = actor_weights(
            self.method,
            &self.guidance,
            episode,
            QValues { human: &b.human, q_a: &q_a, q_mu: &q_mu_v, qt_a: &qt_a, qt_mu: &qt_mu },
        );
        let mut pg_w = w.pg.clone();
        if self.guidance.q_norm > 0.0 {
            // TD3+BC's λ = κ / mean|Q|, a constant of the batch.
            let q = vals(q_mu.detach())?;
            let mean_abs = q.iter().map(|v| v.abs()).sum::<f32>() / q.len().max(1) as f32;
            let scale = self.guidance.q_norm / mean_abs.max(1e-6);
            pg_w.iter_mut().for_each(|p| *p *= scale);
        }
        let pg = Tensor::from_slice(&pg_w, (n, 1), &self.device)?;
        let im = Tensor::from_slice(&w.imitation, (n, 1), &self.device)?;
        let mut loss = ((im * (a - &mu)?.sqr()?)? - (pg * q_mu)?)?.mean_all()?;
        if let Some(term) = smooth {
            loss = (loss + term)?;
        }
        Ok((loss, w))
    }

    /// The actor loss of a batch at episode `episode` and its coefficients,
    /// without updating anything.
    ///
    /// # Errors
    /// candle failures.
    pub fn actor_loss_of(&self, b: &Batch, episode: u64) -> Result<(f32, ActorWeights), NnError> {
        let n = b.len;
        let s = self.obs_tensor(n, &b.obs)?;
        let s_flat = Tensor::from_slice(&b.obs, (n, self.obs.len()), &self.device)?;
        let a = Tensor::from_slice(&b.action, (n, 1), &self.device)?;
        let (l, w) = self.actor_loss(b, &s, &s_flat, &a, episode, None)?;
        Ok((l.to_scalar::<f32>()?, w))
    }

    /// One supervised step of the actor towards labels `y` (behaviour
    /// cloning, Eq. S1/S3; also the supervised pre-initialisation).
    ///
    /// # Errors
    /// candle failures.
    pub fn bc_step(&mut self, obs: &[f32], labels: &[f32]) -> Result<f32, NnError> {
        let n = labels.len();
        let s = self.obs_tensor(n, obs)?;
        let y = Tensor::from_slice(labels, (n, 1), &self.device)?;
        let loss = (self.actor.forward_observed(&s)? - y)?.sqr()?.mean_all()?;
        let grads = loss.backward()?;
        self.opt_actor.step(&mut self.actor, &grads)?;
        self.actor.fold_observed();
        Ok(loss.to_scalar::<f32>()?)
    }

    /// Copies the actor into its target (after a supervised pre-training).
    ///
    /// # Errors
    /// candle failures.
    pub fn sync_actor_target(&mut self) -> Result<(), NnError> {
        self.actor_t.set_params(self.actor.params())
    }

    /// The agent's learnable state.
    #[must_use]
    pub fn state(&self) -> AgentState {
        AgentState {
            nets: [&self.actor, &self.actor_t, &self.q1, &self.q2, &self.q1_t, &self.q2_t]
                .iter()
                .map(|n| n.params())
                .collect(),
            opts: vec![self.opt_actor.clone(), self.opt_q1.clone(), self.opt_q2.clone()],
            updates: self.updates,
            act_ranges: if self.actor.int8_activations() {
                vec![self.actor.act_ranges(), self.actor_t.act_ranges()]
            } else {
                Vec::new()
            },
        }
    }

    /// Restores a [`AgentState`].
    ///
    /// # Errors
    /// [`NnError::Shape`] when it does not fit these networks.
    pub fn restore(&mut self, st: AgentState) -> Result<(), NnError> {
        let mut nets = st.nets.into_iter();
        for net in [&mut self.actor, &mut self.actor_t, &mut self.q1, &mut self.q2, &mut self.q1_t, &mut self.q2_t] {
            let p = nets.next().ok_or(NnError::Shape { index: 0, found: 0, expected: 6 })?;
            net.set_params(p)?;
        }
        let mut o = st.opts.into_iter();
        match (o.next(), o.next(), o.next()) {
            (Some(a), Some(b), Some(c)) => {
                self.opt_actor = a;
                self.opt_q1 = b;
                self.opt_q2 = c;
            }
            _ => return Err(NnError::Shape { index: 0, found: 0, expected: 3 }),
        }
        self.updates = st.updates;
        if self.actor.int8_activations() {
            let mut r = st.act_ranges.into_iter();
            self.actor.set_act_ranges(r.next().unwrap_or_default())?;
            self.actor_t.set_act_ranges(r.next().unwrap_or_default())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
