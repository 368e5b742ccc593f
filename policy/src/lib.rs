//! Float policies, post-training int8 quantisation, and export to the
//! firmware-core weight blob.
//!
//! [`FloatNet`] is the float reference forward (the trainer's actor is
//! converted into it); [`quantize()`] calibrates activation ranges on
//! observations from the simulator ([`calibration_set`]), quantises weights
//! symmetrically per output channel (an MLP's rounded by GPTQ with bias
//! correction, [`crate::gptq`]), biases to int32, and builds the output
//! table; [`QuantizedNet::to_blob`] writes the blob that
//! `firmware_core::policy::Policy::from_bytes` reads; [`QuantReport`] states
//! the float-vs-int8 error in degrees of handwheel angle.

#![deny(unsafe_code)]

use firmware_core::policy::format::ModelKind;
use firmware_core::{DetectorConfig, SwitchConfig};
use hugdrl_sim::agents::lane_keeper;
use hugdrl_sim::guided::GuidedEnv;
use hugdrl_sim::human::{GuidanceMode, ParticipantParams, Proficiency, Qualification, SimulatedParticipant};
use hugdrl_sim::math as M;
use hugdrl_sim::rng::Rng;
use hugdrl_sim::scenario::Scenario;
use hugdrl_sim::{Env, ObsKind, SimConfig, IMAGE_LEN, OBS_DIM};

pub mod gptq;
pub mod info;
pub mod quantize;

pub use quantize::{
    compare, quantize, quantize_with, with_rounding_noise, CompareError, OutputHead, QuantReport, QuantizedNet,
    WeightRounding, TANH_CLIP,
};

/// A float layer (weights OHWI / row-major, activations HWC).
#[derive(Clone, Debug, PartialEq)]
pub enum FloatLayer {
    /// y = W x + b (W: out × in), optional ReLU.
    Dense {
        /// Inputs.
        in_features: usize,
        /// Outputs.
        out_features: usize,
        /// Row-major weights.
        weights: Vec<f32>,
        /// Biases.
        bias: Vec<f32>,
        /// ReLU after.
        relu: bool,
    },
    /// Valid, stride-1 convolution, OHWI weights, optional ReLU.
    Conv2d {
        /// Output channels.
        out_channels: usize,
        /// Square kernel.
        kernel: usize,
        /// OHWI weights.
        weights: Vec<f32>,
        /// Biases.
        bias: Vec<f32>,
        /// ReLU after.
        relu: bool,
    },
    /// Max pooling, window = stride.
    MaxPool2d {
        /// Window.
        size: usize,
    },
    /// To a vector.
    Flatten,
    /// tanh.
    Tanh,
}

/// A float network on a (C, H, W) input with per-feature normalisation.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatNet {
    /// Which network.
    pub kind: ModelKind,
    /// Input shape (C, H, W).
    pub input_shape: [usize; 3],
    /// x' = (x − offset)·scale per input element (empty: none).
    pub norm_offset: Vec<f32>,
    /// See `norm_offset`.
    pub norm_scale: Vec<f32>,
    /// Layers.
    pub layers: Vec<FloatLayer>,
    /// Activation ranges (lo, hi) learned in quantisation-aware training,
    /// indexed as [`forward_hooked`](Self::forward_hooked)'s hook (0: the
    /// normalised input, i + 1: layer i's output); the export takes these
    /// instead of calibrating where one is given. Empty: calibrate all.
    pub act_ranges: Vec<Option<(f32, f32)>>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Shape3 {
    c: usize,
    h: usize,
    w: usize,
}

impl FloatNet {
    /// The compact MLP: 27 → hidden… → 1, ReLU, tanh output, He-initialised.
    #[must_use]
    pub fn mlp(hidden: &[usize], seed: u64) -> Self {
        let mut rng = Rng::seed_from_u64(seed);
        let mut layers = Vec::new();
        let mut prev = OBS_DIM;
        for &h in hidden {
            layers.push(dense(&mut rng, prev, h, true));
            prev = h;
        }
        layers.push(dense(&mut rng, prev, 1, false));
        layers.push(FloatLayer::Tanh);
        Self {
            kind: ModelKind::Mlp,
            input_shape: [OBS_DIM, 1, 1],
            norm_offset: Vec::new(),
            norm_scale: Vec::new(),
            act_ranges: Vec::new(),
            layers,
        }
    }

    /// The paper's CNN actor (Supplementary Table 8; the authors' code):
    /// 1×45×80 → conv 6@6×6 → max-pool 2 → conv 16@6×6 → max-pool 2 →
    /// flatten (1792) → 256 → 128 → 64 → 1, ReLU, tanh; He-initialised.
    #[must_use]
    pub fn paper_cnn(seed: u64) -> Self {
        let mut rng = Rng::seed_from_u64(seed);
        let layers = vec![
            conv(&mut rng, 1, 6, 6),
            FloatLayer::MaxPool2d { size: 2 },
            conv(&mut rng, 6, 16, 6),
            FloatLayer::MaxPool2d { size: 2 },
            FloatLayer::Flatten,
            dense(&mut rng, 1792, 256, true),
            dense(&mut rng, 256, 128, true),
            dense(&mut rng, 128, 64, true),
            dense(&mut rng, 64, 1, false),
            FloatLayer::Tanh,
        ];
        Self {
            kind: ModelKind::Cnn,
            input_shape: [1, 45, 80],
            norm_offset: Vec::new(),
            norm_scale: Vec::new(),
            layers,
            act_ranges: Vec::new(),
        }
    }

    /// Number of input elements.
    #[must_use]
    pub fn input_len(&self) -> usize {
        self.input_shape.iter().product()
    }

    /// Sets the normalisation so that every feature spans [−1, 1] over
    /// `data`: x′ = (x − mid)·2/(max − min). With one int8 scale for the
    /// whole input tensor (TFLite's per-tensor activations), equal ranges give
    /// every feature the full 8 bits; a z-score would let one heavy-tailed
    /// feature coarsen all the others.
    pub fn fit_normalisation(&mut self, data: &[Vec<f32>]) {
        let n = if self.kind == ModelKind::Mlp && self.input_len() == OBS_DIM {
            hugdrl_sim::Normaliser::fit_compact(data)
        } else {
            hugdrl_sim::Normaliser::fit(data, self.input_len())
        };
        self.norm_offset = n.offset;
        self.norm_scale = n.scale;
    }

    fn normalise(&self, x: &[f32]) -> Vec<f32> {
        if self.norm_scale.is_empty() {
            return x.to_vec();
        }
        x.iter().zip(&self.norm_offset).zip(&self.norm_scale).map(|((v, o), s)| (v - o) * s).collect()
    }

    /// Forward pass; returns the output and, if `trace`, every layer's output.
    #[must_use]
    pub fn forward_traced(&self, x: &[f32], trace: bool) -> (f32, Vec<Vec<f32>>) {
        let mut outs = Vec::new();
        let y = self.forward_hooked(x, &mut |_, a| {
            if trace {
                outs.push(a.clone());
            }
        });
        (y, outs)
    }

    /// Forward pass that hands `hook` the normalised input (index 0) and
    /// every layer's output (index i + 1 after layer i), which it may change
    /// in place (fake quantisation); returns the first output element. An
    /// activation with a trained range ([`act_ranges`](Self::act_ranges))
    /// is first rounded to its int8 grid, as the quantisation-aware
    /// training computed it: the float net is the network that was trained.
    pub fn forward_hooked(&self, x: &[f32], hook: &mut dyn FnMut(usize, &mut Vec<f32>)) -> f32 {
        let [c, h, w] = self.input_shape;
        let mut shape = Shape3 { c, h, w };
        let mut a = self.normalise(x);
        self.round_trained(0, &mut a);
        hook(0, &mut a);
        for (i, layer) in self.layers.iter().enumerate() {
            a = match layer {
                FloatLayer::Dense { in_features, out_features, weights, bias, relu } => {
                    let y: Vec<f32> = (0..*out_features)
                        .map(|o| {
                            let row = &weights[o * in_features..(o + 1) * in_features];
                            let v = bias[o] + row.iter().zip(&a).map(|(w, x)| w * x).sum::<f32>();
                            if *relu {
                                v.max(0.0)
                            } else {
                                v
                            }
                        })
                        .collect();
                    shape = Shape3 { c: *out_features, h: 1, w: 1 };
                    y
                }
                FloatLayer::Conv2d { out_channels, kernel, weights, bias, relu } => {
                    let (k, oc) = (*kernel, *out_channels);
                    let (oh, ow) = (shape.h - k + 1, shape.w - k + 1);
                    let mut y = vec![0.0_f32; oh * ow * oc];
                    let row = k * shape.c;
                    for oy in 0..oh {
                        for ox in 0..ow {
                            for o in 0..oc {
                                let mut v = bias[o];
                                for ky in 0..k {
                                    let xs = ((oy + ky) * shape.w + ox) * shape.c;
                                    let ws = (o * k + ky) * row;
                                    v += weights[ws..ws + row]
                                        .iter()
                                        .zip(&a[xs..xs + row])
                                        .map(|(w, x)| w * x)
                                        .sum::<f32>();
                                }
                                y[(oy * ow + ox) * oc + o] = if *relu { v.max(0.0) } else { v };
                            }
                        }
                    }
                    shape = Shape3 { c: oc, h: oh, w: ow };
                    y
                }
                FloatLayer::MaxPool2d { size } => {
                    let s = *size;
                    let (oh, ow) = (shape.h / s, shape.w / s);
                    let mut y = vec![f32::NEG_INFINITY; oh * ow * shape.c];
                    for oy in 0..oh {
                        for ox in 0..ow {
                            for ch in 0..shape.c {
                                for dy in 0..s {
                                    for dx in 0..s {
                                        let v = a[((oy * s + dy) * shape.w + ox * s + dx) * shape.c + ch];
                                        let d = &mut y[(oy * ow + ox) * shape.c + ch];
                                        *d = d.max(v);
                                    }
                                }
                            }
                        }
                    }
                    shape = Shape3 { c: shape.c, h: oh, w: ow };
                    y
                }
                FloatLayer::Flatten => {
                    shape = Shape3 { c: shape.c * shape.h * shape.w, h: 1, w: 1 };
                    a
                }
                FloatLayer::Tanh => a.iter().map(|&v| M::tanhf(v)).collect(),
            };
            self.round_trained(i + 1, &mut a);
            hook(i + 1, &mut a);
        }
        a.first().copied().unwrap_or(0.0)
    }

    /// Rounds activation `k` to the int8 grid of its trained range, if it
    /// has one.
    fn round_trained(&self, k: usize, a: &mut [f32]) {
        if let Some(Some((lo, hi))) = self.act_ranges.get(k) {
            let q = quantize::qparams(*lo, *hi);
            a.iter_mut().for_each(|v| *v = quantize::fake_quant(*v, q));
        }
    }

    /// The action α = 0.5 + 0.5·y of an observation.
    #[must_use]
    pub fn alpha(&self, x: &[f32]) -> f32 {
        (0.5 + 0.5 * self.forward_traced(x, false).0).clamp(0.0, 1.0)
    }
}

/// He-initialised weights (N(0, 2/fan_in)) and small biases (N(0, 0.05²)),
/// drawn in that order.
fn he_init(rng: &mut Rng, fan_in: usize, outputs: usize) -> (Vec<f32>, Vec<f32>) {
    let sd = (2.0 / fan_in as f64).sqrt();
    let weights = (0..outputs * fan_in).map(|_| (rng.normal() * sd) as f32).collect();
    let bias = (0..outputs).map(|_| (rng.normal() * 0.05) as f32).collect();
    (weights, bias)
}

fn dense(rng: &mut Rng, i: usize, o: usize, relu: bool) -> FloatLayer {
    let (weights, bias) = he_init(rng, i, o);
    FloatLayer::Dense { in_features: i, out_features: o, weights, bias, relu }
}

fn conv(rng: &mut Rng, cin: usize, cout: usize, k: usize) -> FloatLayer {
    let (weights, bias) = he_init(rng, cin * k * k, cout);
    FloatLayer::Conv2d { out_channels: cout, kernel: k, weights, bias, relu: true }
}

/// Observations from guided episodes in scenarios 0–5 (the lane keeper with
/// a proficient participant), every `stride`-th step, `n` in all.
///
/// # Panics
/// If a built-in scenario fails to load (a build error).
#[must_use]
pub fn calibration_set(kind: ObsKind, n: usize, stride: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut out = Vec::with_capacity(n);
    let mut episode = 0_u64;
    let mut img = Box::new([0.0_f32; IMAGE_LEN]);
    let mut v = [0.0_f32; OBS_DIM];
    while out.len() < n {
        let scenario = Scenario::built_in((episode % 6) as usize).expect("built-in scenario");
        let env = Env::new(scenario, SimConfig::default()).expect("valid config");
        let human = SimulatedParticipant::new(
            ParticipantParams::draw(Proficiency::Proficient, Qualification::Qualified, seed),
            GuidanceMode::Continuous,
            seed,
        );
        let mut g =
            GuidedEnv::new(env, human, DetectorConfig::PAPER, SwitchConfig::PAPER).expect("valid detector and switch");
        g.reset(episode, seed.wrapping_add(episode)).expect("reset");
        let mut k = 0;
        loop {
            if k % stride.max(1) == 0 && out.len() < n {
                match kind {
                    ObsKind::Compact => {
                        g.env().observe_vector(&mut v);
                        out.push(v.to_vec());
                    }
                    ObsKind::Image => {
                        g.env().render_image(&mut img);
                        out.push(img.to_vec());
                    }
                }
            }
            k += 1;
            let s = g.step(lane_keeper(g.env().world())).expect("agent action in range");
            if s.step.terminated || s.step.truncated {
                break;
            }
        }
        episode += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_core::policy::Policy;

    #[test]
    fn mlp_int8_tracks_float_on_simulator_observations() {
        let calib = calibration_set(ObsKind::Compact, 2000, 3, 1);
        let test = calibration_set(ObsKind::Compact, 1000, 5, 99);
        let mut net = FloatNet::mlp(&[64, 64], 5);
        net.fit_normalisation(&calib);
        let q = quantize(&net, &calib);
        let blob = q.to_blob();
        let p = Policy::<64>::from_bytes(&blob).unwrap();
        assert_eq!((p.input_len(), p.macs()), (27, 27 * 64 + 64 * 64 + 64));
        let r = compare::<64>(&net, &blob, &test).unwrap();
        println!("MLP: {r:?}");
        assert!(r.mean_abs_deg < 1.0 && r.max_abs_deg < 8.0, "{r:?}");
        // Calibration-aware rounding beats nearest rounding on held-out
        // observations (on this untrained net 0.161° against 0.198°; on
        // trained policies by 20–35 %, docs/weights.md).
        let nearest = compare::<64>(
            &net,
            &quantize_with(&net, &calib, WeightRounding::Nearest, OutputHead::Float).to_blob(),
            &test,
        )
        .unwrap();
        println!("MLP, nearest rounding: {nearest:?}");
        assert!(r.mean_abs_deg < nearest.mean_abs_deg, "GPTQ {r:?} vs nearest {nearest:?}");
    }

    /// The float head leaves the action unrounded: more distinct actions
    /// than the table's 256 levels, and less error than the table on the
    /// same weights; a table blob is format version 1's graph.
    #[test]
    fn the_float_head_is_finer_than_the_table() {
        let calib = calibration_set(ObsKind::Compact, 2000, 3, 1);
        let test = calibration_set(ObsKind::Compact, 1000, 5, 99);
        let mut net = FloatNet::mlp(&[64, 64], 5);
        net.fit_normalisation(&calib);
        let (mut errs, mut levels) = (Vec::new(), Vec::new());
        for head in [OutputHead::Float, OutputHead::Table] {
            let blob = quantize_with(&net, &calib, WeightRounding::Gptq, head).to_blob();
            let p = Policy::<64>::from_bytes(&blob).unwrap();
            let last = p.model().layers.iter().last().copied();
            assert_eq!(
                matches!(last, Some(firmware_core::policy::format::Layer::Head { .. })),
                head == OutputHead::Float
            );
            let mut s = Box::new(firmware_core::policy::Scratch::<64>::new());
            let alphas: std::collections::BTreeSet<u32> =
                test.iter().map(|x| p.infer(x, &mut s).unwrap().alpha.to_bits()).collect();
            levels.push(alphas.len());
            errs.push(compare::<64>(&net, &blob, &test).unwrap().mean_abs_deg);
        }
        println!("distinct actions {levels:?}, mean error {errs:?}");
        assert!(levels[0] > 256 && levels[1] <= 256, "{levels:?}");
        assert!(errs[0] < errs[1], "{errs:?}");
    }

    /// The noise is seeded, within half a step of each channel's int8
    /// scale, and moves the action by the order int8 rounding does (the
    /// weights' share only: about half of it on this net).
    #[test]
    fn rounding_noise_is_seeded_and_of_int8_size() {
        let calib = calibration_set(ObsKind::Compact, 2000, 3, 1);
        let mut net = FloatNet::mlp(&[64, 64], 5);
        net.fit_normalisation(&calib);
        let (a, b) = (with_rounding_noise(&net, 1), with_rounding_noise(&net, 2));
        assert_eq!(a, with_rounding_noise(&net, 1));
        assert_ne!(a, b);
        for (l0, l1) in net.layers.iter().zip(&a.layers) {
            if let (FloatLayer::Dense { weights: w0, out_features, .. }, FloatLayer::Dense { weights: w1, .. }) =
                (l0, l1)
            {
                let scales = gptq::channel_scales(w0, *out_features);
                let per = w0.len() / out_features;
                for (i, (x, y)) in w0.iter().zip(w1).enumerate() {
                    assert!((x - y).abs() <= 0.5 * scales[i / per] * 1.0001, "weight {i}: {x} → {y}");
                }
            }
        }
        let test = calibration_set(ObsKind::Compact, 1000, 5, 99);
        let deg = |n: &FloatNet| {
            test.iter().map(|x| f64::from((net.alpha(x) - n.alpha(x)).abs()) * 270.0).sum::<f64>() / test.len() as f64
        };
        let int8 = compare::<64>(
            &net,
            &quantize_with(&net, &calib, WeightRounding::Nearest, OutputHead::Float).to_blob(),
            &test,
        )
        .unwrap()
        .mean_abs_deg;
        let noise = deg(&a);
        println!("mean |Δ| noise {noise:.3}°, int8 nearest {int8:.3}°");
        assert!(noise > 0.3 * int8 && noise < 3.0 * int8, "noise {noise}, int8 {int8}");
    }

    #[test]
    fn paper_cnn_exports_and_tracks_float() {
        let calib = calibration_set(ObsKind::Image, 60, 7, 2);
        let test = calibration_set(ObsKind::Image, 30, 11, 98);
        let net = FloatNet::paper_cnn(3);
        let q = quantize(&net, &calib);
        let blob = q.to_blob();
        let p = Policy::<18_000>::from_bytes(&blob).unwrap();
        assert_eq!(p.input_len(), 3600);
        let macs = 40 * 75 * 6 * 36 + 15 * 32 * 16 * 216 + 1792 * 256 + 256 * 128 + 128 * 64 + 64;
        assert_eq!(p.macs(), macs as u64);
        assert!(blob.len() > 500_000 && blob.len() < 520_000, "{}", blob.len());
        let r = compare::<18_000>(&net, &blob, &test).unwrap();
        println!("CNN: {r:?}");
        assert!(r.mean_abs_deg < 2.0, "{r:?}");
    }

    #[test]
    fn float_cnn_shapes_match_the_paper() {
        let net = FloatNet::paper_cnn(1);
        let (_, outs) = net.forward_traced(&vec![0.2; 3600], true);
        let lens: Vec<usize> = outs.iter().map(Vec::len).collect();
        assert_eq!(lens, vec![3600, 18000, 4440, 7680, 1792, 1792, 256, 128, 64, 1, 1]);
    }
}
