//! Post-training int8 quantisation of a [`FloatNet`] and its export to
//! the firmware-core weight blob: activation ranges calibrated on
//! observations, weights symmetric per output channel (an MLP's rounded by
//! GPTQ with bias correction, [`crate::gptq`]), biases int32, and the
//! action head (the last Dense layer's int32 sum dequantised, its tanh in
//! f32); [`compare`] states the float-vs-int8 error in degrees of
//! handwheel angle.

use crate::{FloatLayer, FloatNet};
use firmware_core::crc::crc32;
use firmware_core::policy::format::{
    ActionMap, InputSpec, Layer, LayerTable, LutFunction, Model, ModelKind, Provenance, QParams, FORMAT_VERSION, MAGIC,
};
use firmware_core::policy::quant::quantize_multiplier;
use hugdrl_sim::math as M;
use hugdrl_sim::OBS_LAYOUT_ID;

/// A tanh that is not the action head's (a table) has its input's range
/// clipped to ±this (tanh(4) = 0.9993): the 256 levels of the table's
/// input are spent where tanh still changes.
pub const TANH_CLIP: f32 = 4.0;

/// Int8 quantisation of one activation tensor from its range (TFLite's
/// asymmetric per-tensor scheme, 0 exactly representable).
#[must_use]
pub fn qparams(lo: f32, hi: f32) -> QParams {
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
    Dense {
        in_features: u16,
        out_features: u16,
        ch: QChannels,
    },
    Conv2d {
        out_channels: u16,
        kernel: u8,
        ch: QChannels,
    },
    MaxPool2d {
        size: u8,
    },
    Flatten,
    Lut {
        table: Vec<u8>,
        output: QParams,
    },
    /// The last Dense (one output) and the Tanh after it.
    Head {
        weights: Vec<u8>,
        bias: i32,
        scale: f32,
    },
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

/// A weight on the symmetric int8 grid of scale `s_w`, as its byte.
fn int8_weight(v: f32, s_w: f32) -> u8 {
    (crate::gptq::weight_level(v, s_w) as i8) as u8
}

/// A bias as the int32 sum it is added to, of scale `scale`.
fn int32_bias(b: f32, scale: f64) -> i32 {
    (f64::from(b) / scale).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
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
        qw.extend(row.iter().map(|&v| int8_weight(v, s_w)));
        let bias_scale = f64::from(s_in) * f64::from(s_w);
        qb.extend(int32_bias(b[o], bias_scale).to_le_bytes());
        let (m, s) = quantize_multiplier(bias_scale / f64::from(s_out));
        qm.extend(m.to_le_bytes());
        qs.push(s as u8);
    }
    (qw, qb, qm, qs)
}

/// Per-tensor fake quantisation: what the int8 kernels hold for `v`, in
/// float.
#[must_use]
#[inline]
pub fn fake_quant(v: f32, q: QParams) -> f32 {
    let zp = f32::from(q.zero_point);
    q.scale * ((round_half_away(v / q.scale) + zp).clamp(-128.0, 127.0) - zp)
}

/// `f32::round` (half away from zero) of a finite `y`, bit for bit, in
/// operations that vectorise (`round` is a libm call on baseline x86-64,
/// a third of a quantisation-aware imitation run). Beyond ±2²⁴ every f32
/// is an integer and the caller clamps to ±128 anyway, so `y` is clamped
/// first to where the cast truncates exactly.
#[inline]
fn round_half_away(y: f32) -> f32 {
    let y = y.clamp(-16_777_216.0, 16_777_216.0);
    // (The sign again: a negative y above −1 truncates to −0, as round gives it.)
    let t = ((y as i32) as f32).copysign(y);
    // y − t is exact (both share y's exponent or t is 0).
    if (y - t).abs() >= 0.5 {
        t + 1.0_f32.copysign(y)
    } else {
        t
    }
}

/// The quantisation of the input (index 0) and of every layer's output
/// (index i + 1), from the activation ranges over `calib`, or from the
/// trained ones where `net` has them ([`FloatNet::act_ranges`]).
fn activation_quant(net: &FloatNet, calib: &[Vec<f32>]) -> Vec<QParams> {
    let mut ranges: Vec<(f32, f32)> = vec![(f32::INFINITY, f32::NEG_INFINITY); net.layers.len() + 1];
    let calibrated = (0..ranges.len()).any(|k| net.act_ranges.get(k).copied().flatten().is_none());
    for x in calib.iter().filter(|_| calibrated) {
        net.forward_hooked(x, &mut |k, a| {
            let r = &mut ranges[k];
            for &v in a.iter() {
                r.0 = r.0.min(v);
                r.1 = r.1.max(v);
            }
        });
    }
    for (r, trained) in ranges.iter_mut().zip(&net.act_ranges) {
        if let Some(t) = trained {
            *r = *t;
        }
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
/// layer, would cost minutes at export). Where `net` carries trained
/// activation ranges ([`FloatNet::act_ranges`]) those are used and every
/// weight goes to its nearest level.
///
/// # Panics
/// If `net` is malformed (shapes that do not chain); `FloatNet`s built here
/// always chain.
#[must_use]
pub fn quantize(net: &FloatNet, calib: &[Vec<f32>]) -> QuantizedNet {
    // A net trained on the int8 grid with its activations fake-quantised is
    // already the network to export: GPTQ's error feedback and bias
    // correction would move it towards the float one it never was.
    let rounding = if net.kind == ModelKind::Mlp && net.act_ranges.is_empty() {
        WeightRounding::Gptq
    } else {
        WeightRounding::Nearest
    };
    quantize_with(net, calib, rounding, OutputHead::Float)
}

/// How [`quantize_with`] computes the network's last Dense layer and tanh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OutputHead {
    /// The action head (format version 2): the int32 sum dequantised and
    /// its tanh in f32, so the action is not rounded to 256 levels.
    #[default]
    Float,
    /// TFLite's all-int8 graph: the sum requantised to int8 (its range
    /// clipped to ±[`TANH_CLIP`]) and a 256-entry tanh table; near
    /// straight ahead α moves in steps of 0.0157 (4.2° of handwheel).
    Table,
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

/// [`quantize`] with the weight rounding and the output head chosen.
///
/// # Panics
/// As [`quantize`].
#[must_use]
pub fn quantize_with(net: &FloatNet, calib: &[Vec<f32>], rounding: WeightRounding, head: OutputHead) -> QuantizedNet {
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
    let n = rounded.layers.len();
    for (i, layer) in rounded.layers.iter().enumerate() {
        let (prev, output) = (acts[i], acts[i + 1]);
        match layer {
            // The action head: one output and the tanh after it, ending the net.
            FloatLayer::Dense { out_features: 1, weights, bias, relu: false, .. }
                if head == OutputHead::Float && i + 2 == n && matches!(rounded.layers[i + 1], FloatLayer::Tanh) =>
            {
                let s_w = scales[i][0];
                let scale = (f64::from(prev.scale) * f64::from(s_w)) as f32;
                let weights = weights.iter().map(|&v| int8_weight(v, s_w)).collect();
                layers.push(QLayer::Head { weights, bias: int32_bias(bias[0], f64::from(scale)), scale });
            }
            FloatLayer::Tanh if matches!(layers.last(), Some(QLayer::Head { .. })) => {}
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
                        let y = (M::tanhf(x) / output.scale).round() + f32::from(output.zero_point);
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
                QLayer::Head { weights, bias, scale } => Layer::Head { weights, bias: *bias, scale: *scale },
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

/// `net` with every Dense and Conv2d weight moved by uniform noise of one
/// int8 step of its output channel (± half the per-channel scale: the
/// error nearest rounding makes, in no calibrated direction), seeded. How
/// far such copies move a policy's success says how much of a float-vs-int8
/// difference is the policy's own margin (`hugdrl eval --weight-noise`).
#[must_use]
pub fn with_rounding_noise(net: &FloatNet, seed: u64) -> FloatNet {
    let mut out = net.clone();
    for (k, layer) in out.layers.iter_mut().enumerate() {
        let (FloatLayer::Dense { out_features: o, weights, .. } | FloatLayer::Conv2d { out_channels: o, weights, .. }) =
            layer
        else {
            continue;
        };
        let scales = crate::gptq::channel_scales(weights, *o);
        let per = weights.len() / scales.len().max(1);
        let mut rng = hugdrl_sim::rng::Rng::substream(seed, k as u64);
        for (w, s) in weights.iter_mut().zip(scales.iter().flat_map(|&s| std::iter::repeat_n(s, per))) {
            *w += s * (rng.uniform() as f32 - 0.5);
        }
    }
    out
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

impl std::fmt::Display for QuantReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "float vs int8 on {} observations: mean |Δ| {:.3}°, max {:.3}° of handwheel angle",
            self.samples, self.mean_abs_deg, self.max_abs_deg
        )
    }
}

/// Why [`compare`] could not run.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// The blob does not validate.
    #[error(transparent)]
    Blob(#[from] firmware_core::policy::BlobError),
    /// An observation does not fit the blob's input.
    #[error(transparent)]
    Input(#[from] firmware_core::policy::InputError),
}

/// Compares the float net with its int8 blob on `data`.
///
/// # Errors
/// The blob does not validate, or an observation is rejected.
pub fn compare<const N: usize>(net: &FloatNet, blob: &[u8], data: &[Vec<f32>]) -> Result<QuantReport, CompareError> {
    let p = firmware_core::policy::Policy::<N>::from_bytes(blob)?;
    let mut s = Box::new(firmware_core::policy::Scratch::<N>::new());
    let (mut max, mut sum) = (0.0_f64, 0.0_f64);
    for x in data {
        let a = f64::from(net.alpha(x));
        let b = f64::from(p.infer(x, &mut s)?.alpha);
        let d = (a - b).abs() * 2.0 * f64::from(firmware_core::units::HANDWHEEL_RANGE_DEG);
        max = max.max(d);
        sum += d;
    }
    Ok(QuantReport { samples: data.len(), max_abs_deg: max, mean_abs_deg: sum / data.len().max(1) as f64 })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vectorising rounding is `f32::round` on halves, their
    /// neighbours, large values and a sweep of ordinary ones.
    #[test]
    fn round_half_away_is_f32_round() {
        let mut ys: Vec<f32> = vec![0.0, -0.0, 0.5, -0.5, 1.5, -1.5, 2.5, -2.5, 8_388_607.5, 16_777_216.0, -3.0e7];
        for k in -300..300 {
            let h = k as f32 + 0.5;
            ys.extend([h, f32::from_bits(h.to_bits() + 1), f32::from_bits(h.to_bits() - 1)]);
        }
        let mut x = 0x1234_5678_u32;
        for _ in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            ys.push((x as f32 / u32::MAX as f32 - 0.5) * 600.0);
        }
        for y in ys {
            assert_eq!(round_half_away(y).to_bits(), y.round().clamp(-16_777_216.0, 16_777_216.0).to_bits(), "{y}");
        }
    }

    /// A net with trained activation ranges exports the same blob whatever
    /// the calibration set (the ranges, not the set, fix every grid, and
    /// its weights go to nearest), and another blob without them.
    #[test]
    fn trained_activation_ranges_replace_calibration() {
        let mut net = FloatNet::mlp(&[16, 16], 3);
        let n = net.input_len();
        let set = |k: f32| -> Vec<Vec<f32>> {
            (0..50).map(|i| (0..n).map(|j| k * ((i * 7 + j * 3) % 11) as f32 / 11.0 - 0.4).collect()).collect()
        };
        let calibrated = quantize(&net, &set(1.0)).to_blob();
        net.act_ranges = vec![Some((-1.0, 1.0)), Some((0.0, 2.0)), Some((0.0, 3.0)), None, None];
        let (a, b) = (quantize(&net, &set(1.0)).to_blob(), quantize(&net, &set(4.0)).to_blob());
        assert_eq!(a, b);
        assert_ne!(a, calibrated);
    }
}
