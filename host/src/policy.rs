//! Float policies, post-training int8 quantisation, and export to the
//! firmware-core weight blob.
//!
//! [`FloatNet`] is the float reference forward (the trainer's actor is
//! converted into it); [`quantize`] calibrates activation ranges on
//! observations from the simulator ([`calibration_set`]), quantises weights
//! symmetrically per output channel (an MLP's rounded by GPTQ with bias
//! correction, [`crate::gptq`]), biases to int32, and builds the output
//! table; [`QuantizedNet::to_blob`] writes the blob that
//! `firmware_core::policy::Policy::from_bytes` reads; [`QuantReport`] states
//! the float-vs-int8 error in degrees of handwheel angle.

use crate::agents::lane_keeper;
use crate::guided::GuidedEnv;
use crate::human::{GuidanceMode, ParticipantParams, Proficiency, Qualification, SimulatedParticipant};
use crate::rng::Rng;
use crate::sim::scenario::Scenario;
use crate::sim::{Env, SimConfig, IMAGE_LEN, OBS_DIM, OBS_LAYOUT_ID};
use firmware_core::crc::crc32;
use firmware_core::policy::format::{
    ActionMap, InputSpec, Layer, LayerTable, LutFunction, Model, ModelKind, Provenance, QParams, FORMAT_VERSION, MAGIC,
};
use firmware_core::policy::quant::quantize_multiplier;
use firmware_core::{DetectorConfig, SwitchConfig};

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
        Self { kind: ModelKind::Cnn, input_shape: [1, 45, 80], norm_offset: Vec::new(), norm_scale: Vec::new(), layers }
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
            crate::rl::env::Normaliser::fit_compact(data)
        } else {
            crate::rl::env::Normaliser::fit(data, self.input_len())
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
    /// in place (fake quantisation); returns the first output element.
    pub fn forward_hooked(&self, x: &[f32], hook: &mut dyn FnMut(usize, &mut Vec<f32>)) -> f32 {
        let [c, h, w] = self.input_shape;
        let mut shape = Shape3 { c, h, w };
        let mut a = self.normalise(x);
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
                FloatLayer::Tanh => a.iter().map(|v| v.tanh()).collect(),
            };
            hook(i + 1, &mut a);
        }
        a.first().copied().unwrap_or(0.0)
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

/// Which observation a calibration set holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObsKind {
    /// The compact vector.
    Vector,
    /// The 45×80 semantic image.
    Image,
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
                    ObsKind::Vector => {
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

/// The pre-tanh range is clipped to ±this (tanh(4) = 0.9993): the 256
/// levels of the table's input are spent where tanh still changes.
pub const TANH_CLIP: f32 = 4.0;

/// Int8 quantisation of one tensor from its calibrated range.
fn qparams(lo: f32, hi: f32) -> QParams {
    let lo = lo.min(0.0);
    let hi = hi.max(0.0).max(lo + 1e-6);
    let scale = (hi - lo) / 255.0;
    let zp = (-128.0 - lo / scale).round().clamp(-128.0, 127.0) as i8;
    QParams { scale, zero_point: zp }
}

/// Per-output-channel int8 weights, int32 biases and requantisation of a
/// Dense or Conv2d layer (owned; the blob borrows from it).
#[derive(Clone, Debug, PartialEq)]
struct QChannels {
    weights: Vec<u8>,
    bias: Vec<u8>,
    multiplier: Vec<u8>,
    shift: Vec<u8>,
    output: QParams,
    relu: bool,
}

impl QChannels {
    /// Quantises `w`/`b` on the per-output-channel weight `scales`; the
    /// input has scale `s_in`, the output the quantisation `output`.
    fn new(w: &[f32], b: &[f32], scales: &[f32], s_in: f32, output: QParams, relu: bool) -> Self {
        let (weights, bias, multiplier, shift) = quantize_channels(w, b, scales, s_in, output.scale);
        Self { weights, bias, multiplier, shift, output, relu }
    }
}

/// An owned quantised layer (the blob borrows from it).
#[derive(Clone, Debug, PartialEq)]
enum QLayer {
    Dense { in_features: u16, out_features: u16, ch: QChannels },
    Conv2d { out_channels: u16, kernel: u8, ch: QChannels },
    MaxPool2d { size: u8 },
    Flatten,
    Lut { table: Vec<u8>, output: QParams },
}

/// A quantised network ready to export.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantizedNet {
    kind: ModelKind,
    input_shape: [u16; 3],
    layout_id: u8,
    norm_offset: Vec<u8>,
    norm_scale: Vec<u8>,
    input_q: QParams,
    layers: Vec<QLayer>,
    /// Provenance written into the blob.
    pub provenance: (String, u64, u64, u32),
}

fn le_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Symmetric per-output-channel int8 weights (scale `scales[o]`), int32
/// biases, multipliers.
fn quantize_channels(
    w: &[f32],
    b: &[f32],
    scales: &[f32],
    s_in: f32,
    s_out: f32,
) -> (Vec<u8>, Vec<u8>, Vec<u8>, Vec<u8>) {
    let per = w.len() / scales.len().max(1);
    let (mut qw, mut qb, mut qm, mut qs) = (Vec::with_capacity(w.len()), Vec::new(), Vec::new(), Vec::new());
    for (o, &s_w) in scales.iter().enumerate() {
        let row = &w[o * per..(o + 1) * per];
        qw.extend(row.iter().map(|v| ((v / s_w).round().clamp(-127.0, 127.0) as i8) as u8));
        let bias_scale = f64::from(s_in) * f64::from(s_w);
        let bq = (f64::from(b[o]) / bias_scale).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
        qb.extend(bq.to_le_bytes());
        let (m, s) = quantize_multiplier(bias_scale / f64::from(s_out));
        qm.extend(m.to_le_bytes());
        qs.push(s as u8);
    }
    (qw, qb, qm, qs)
}

/// Per-tensor fake quantisation: what the int8 kernels hold for `v`, in
/// float.
fn fake_quant(v: f32, q: QParams) -> f32 {
    let zp = f32::from(q.zero_point);
    q.scale * (((v / q.scale).round() + zp).clamp(-128.0, 127.0) - zp)
}

/// The quantisation of the input (index 0) and of every layer's output
/// (index i + 1), from the activation ranges over `calib`.
fn activation_quant(net: &FloatNet, calib: &[Vec<f32>]) -> Vec<QParams> {
    let mut ranges: Vec<(f32, f32)> = vec![(f32::INFINITY, f32::NEG_INFINITY); net.layers.len() + 1];
    for x in calib {
        net.forward_hooked(x, &mut |k, a| {
            let r = &mut ranges[k];
            for &v in a.iter() {
                r.0 = r.0.min(v);
                r.1 = r.1.max(v);
            }
        });
    }
    let mut acts = vec![qparams(ranges[0].0, ranges[0].1)];
    for (i, layer) in net.layers.iter().enumerate() {
        let prev = acts[i];
        let (mut lo, mut hi) = ranges[i + 1];
        if matches!(net.layers.get(i + 1), Some(FloatLayer::Tanh)) {
            // tanh saturates: resolution beyond ±TANH_CLIP would be wasted.
            lo = lo.max(-TANH_CLIP);
            hi = hi.min(TANH_CLIP);
        }
        acts.push(match layer {
            FloatLayer::Dense { .. } | FloatLayer::Conv2d { .. } => qparams(lo, hi),
            // TFLite's int8 tanh output: scale 1/128, zero point 0.
            FloatLayer::Tanh => QParams { scale: 1.0 / 128.0, zero_point: 0 },
            FloatLayer::MaxPool2d { .. } | FloatLayer::Flatten => prev,
        });
    }
    acts
}

/// GPTQ rounding and bias correction ([`crate::gptq`]) of every Dense
/// layer of `net`, first to last: each layer's calibration inputs are the
/// ones the int8 network computes (the layers before it already rounded,
/// every activation fake-quantised by `acts`). Returns `net` with its Dense
/// weights on the int8 grid of `scales` and its biases corrected.
fn calibrated_rounding(net: &FloatNet, calib: &[Vec<f32>], acts: &[QParams], scales: &[Vec<f32>]) -> FloatNet {
    let mut out = net.clone();
    for (li, layer) in net.layers.iter().enumerate() {
        let FloatLayer::Dense { in_features, out_features, weights, bias, .. } = layer else { continue };
        let (mut x_quant, mut x_float) = (Vec::with_capacity(calib.len()), Vec::with_capacity(calib.len()));
        let mut h = crate::gptq::Hessian::new(*in_features);
        for x in calib {
            out.forward_hooked(x, &mut |k, a| {
                for v in a.iter_mut() {
                    *v = fake_quant(*v, acts[k]);
                }
                if k == li {
                    h.add(a);
                    x_quant.push(a.clone());
                }
            });
            net.forward_hooked(x, &mut |k, a| {
                if k == li {
                    x_float.push(a.clone());
                }
            });
        }
        let wq = crate::gptq::gptq_round(weights, &scales[li], &h);
        let corr = crate::gptq::bias_correction(weights, &wq, *out_features, &x_float, &x_quant);
        if let Some(FloatLayer::Dense { weights, bias: b, .. }) = out.layers.get_mut(li) {
            *weights = wq;
            *b = bias.iter().zip(&corr).map(|(b, c)| b + c).collect();
        }
    }
    out
}

/// Post-training quantisation of `net` with activation ranges from `calib`:
/// per-tensor activations from their min–max ranges (TFLite's), symmetric
/// per-output-channel int8 weights. An MLP's Dense weights are rounded by
/// GPTQ with bias correction on `calib` ([`crate::gptq`]); on the main
/// job's policy this cut the mean float-vs-int8 handwheel error from 3.1°
/// to 2.3° (docs/weights.md has four policies). A CNN's weights are
/// rounded to nearest (its float forward over the calibration set, once per
/// layer, would cost minutes at export).
///
/// # Panics
/// If `net` is malformed (shapes that do not chain); `FloatNet`s built here
/// always chain.
#[must_use]
pub fn quantize(net: &FloatNet, calib: &[Vec<f32>]) -> QuantizedNet {
    let rounding = if net.kind == ModelKind::Mlp { WeightRounding::Gptq } else { WeightRounding::Nearest };
    quantize_with(net, calib, rounding)
}

/// How [`quantize_with`] rounds weights onto their int8 grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightRounding {
    /// Each weight to its nearest level.
    Nearest,
    /// Dense layers by GPTQ with bias correction ([`crate::gptq`]);
    /// convolutions to nearest.
    Gptq,
}

/// [`quantize`] with the weight rounding chosen.
///
/// # Panics
/// As [`quantize`].
#[must_use]
pub fn quantize_with(net: &FloatNet, calib: &[Vec<f32>], rounding: WeightRounding) -> QuantizedNet {
    let acts = activation_quant(net, calib);
    // Weight scales from the float weights, before any rounding moves them.
    let scales: Vec<Vec<f32>> = net
        .layers
        .iter()
        .map(|l| match l {
            FloatLayer::Dense { out_features: o, weights, .. }
            | FloatLayer::Conv2d { out_channels: o, weights, .. } => crate::gptq::channel_scales(weights, *o),
            _ => Vec::new(),
        })
        .collect();
    let rounded = match rounding {
        WeightRounding::Gptq => calibrated_rounding(net, calib, &acts, &scales),
        WeightRounding::Nearest => net.clone(),
    };
    let input_q = acts[0];
    let mut layers = Vec::new();
    for (i, layer) in rounded.layers.iter().enumerate() {
        let (prev, output) = (acts[i], acts[i + 1]);
        match layer {
            FloatLayer::Dense { in_features, out_features, weights, bias, relu } => {
                let ch = QChannels::new(weights, bias, &scales[i], prev.scale, output, *relu);
                layers.push(QLayer::Dense { in_features: *in_features as u16, out_features: *out_features as u16, ch });
            }
            FloatLayer::Conv2d { out_channels, kernel, weights, bias, relu } => {
                let ch = QChannels::new(weights, bias, &scales[i], prev.scale, output, *relu);
                layers.push(QLayer::Conv2d { out_channels: *out_channels as u16, kernel: *kernel as u8, ch });
            }
            FloatLayer::MaxPool2d { size } => layers.push(QLayer::MaxPool2d { size: *size as u8 }),
            FloatLayer::Flatten => layers.push(QLayer::Flatten),
            FloatLayer::Tanh => {
                let table = (-128_i32..=127)
                    .map(|q| {
                        let x = prev.scale * (q - i32::from(prev.zero_point)) as f32;
                        let y = (x.tanh() / output.scale).round() + f32::from(output.zero_point);
                        (y.clamp(-128.0, 127.0) as i8) as u8
                    })
                    .collect();
                layers.push(QLayer::Lut { table, output });
            }
        }
    }
    let [c, h, w] = net.input_shape;
    QuantizedNet {
        kind: net.kind,
        input_shape: [c as u16, h as u16, w as u16],
        layout_id: if net.kind == ModelKind::Mlp { OBS_LAYOUT_ID } else { 0 },
        norm_offset: le_f32(&net.norm_offset),
        norm_scale: le_f32(&net.norm_scale),
        input_q,
        layers,
        provenance: ("untrained".to_string(), 0, 0, 0),
    }
}

impl QuantizedNet {
    /// The weight blob: postcard(Model) ‖ CRC-32 LE.
    ///
    /// # Panics
    /// If the network has more than 12 layers (the format's limit).
    #[must_use]
    pub fn to_blob(&self) -> Vec<u8> {
        let mut table = LayerTable::new();
        for l in &self.layers {
            let layer = match l {
                QLayer::Dense { in_features, out_features, ch } => Layer::Dense {
                    in_features: *in_features,
                    out_features: *out_features,
                    weights: &ch.weights,
                    bias: &ch.bias,
                    multiplier: &ch.multiplier,
                    shift: &ch.shift,
                    output: ch.output,
                    relu: ch.relu,
                },
                QLayer::Conv2d { out_channels, kernel, ch } => Layer::Conv2d {
                    out_channels: *out_channels,
                    kernel: *kernel,
                    weights: &ch.weights,
                    bias: &ch.bias,
                    multiplier: &ch.multiplier,
                    shift: &ch.shift,
                    output: ch.output,
                    relu: ch.relu,
                },
                QLayer::MaxPool2d { size } => Layer::MaxPool2d { size: *size },
                QLayer::Flatten => Layer::Flatten,
                QLayer::Lut { table, output } => Layer::Lut { table, output: *output, function: LutFunction::Tanh },
            };
            assert!(table.push(layer).is_ok(), "at most 12 layers");
        }
        let model = Model {
            magic: MAGIC,
            format_version: FORMAT_VERSION,
            kind: self.kind,
            provenance: Provenance {
                algorithm: &self.provenance.0,
                seed: self.provenance.1,
                steps: self.provenance.2,
                weights_id: self.provenance.3,
            },
            input: InputSpec {
                shape: self.input_shape,
                layout_id: self.layout_id,
                norm_offset: &self.norm_offset,
                norm_scale: &self.norm_scale,
                quant: self.input_q,
            },
            layers: table,
            action: ActionMap {
                alpha_scale: 0.5,
                alpha_offset: 0.5,
                handwheel_range_deg: firmware_core::units::HANDWHEEL_RANGE_DEG,
            },
        };
        let mut blob = postcard::to_allocvec(&model).expect("postcard encodes into a Vec");
        let crc = crc32(&blob);
        blob.extend_from_slice(&crc.to_le_bytes());
        blob
    }
}

/// Float vs int8 agreement over a data set, in degrees of handwheel angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuantReport {
    /// Observations compared.
    pub samples: usize,
    /// Largest |Δα|·270°.
    pub max_abs_deg: f64,
    /// Mean |Δα|·270°.
    pub mean_abs_deg: f64,
}

/// Compares the float net with its int8 blob on `data`.
///
/// # Errors
/// The blob does not validate, or an observation is rejected.
pub fn compare<const N: usize>(net: &FloatNet, blob: &[u8], data: &[Vec<f32>]) -> anyhow::Result<QuantReport> {
    let p = firmware_core::policy::Policy::<N>::from_bytes(blob).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut s = Box::new(firmware_core::policy::Scratch::<N>::new());
    let (mut max, mut sum) = (0.0_f64, 0.0_f64);
    for x in data {
        let a = f64::from(net.alpha(x));
        let b = f64::from(p.infer(x, &mut s).map_err(|e| anyhow::anyhow!("{e}"))?.alpha);
        let d = (a - b).abs() * 2.0 * f64::from(firmware_core::units::HANDWHEEL_RANGE_DEG);
        max = max.max(d);
        sum += d;
    }
    Ok(QuantReport { samples: data.len(), max_abs_deg: max, mean_abs_deg: sum / data.len().max(1) as f64 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_core::policy::Policy;

    #[test]
    fn mlp_int8_tracks_float_on_simulator_observations() {
        let calib = calibration_set(ObsKind::Vector, 2000, 3, 1);
        let test = calibration_set(ObsKind::Vector, 1000, 5, 99);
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
        // observations (on this untrained net 0.343° against 0.357°; on
        // trained policies by 20–35 %, docs/weights.md).
        let nearest =
            compare::<64>(&net, &quantize_with(&net, &calib, WeightRounding::Nearest).to_blob(), &test).unwrap();
        println!("MLP, nearest rounding: {nearest:?}");
        assert!(r.mean_abs_deg < nearest.mean_abs_deg, "GPTQ {r:?} vs nearest {nearest:?}");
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
