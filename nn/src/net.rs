//! Networks on candle-core, their Adam optimiser, Polyak averaging, and the
//! conversion of an actor into the [`FloatNet`] the quantiser reads.
//!
//! Every parameter tensor has a host mirror (`Vec<f32>`): the optimiser and
//! the target-network averaging work on the mirrors in plain loops, then
//! write the tensor once. That keeps one update's work to a handful of
//! copies instead of dozens of small tensor ops per parameter, and makes a
//! checkpoint a list of vectors.

use crate::engine::{NetOp, Plan, RangeSlot, TapePool};
use crate::kernels::AdamStep;
use crate::spec::{Head, LayerSpec, NnError};
use candle_core::{DType, Device, Tensor, Var, D};
use firmware_core::policy::format::{ModelKind, QParams};
use hugdrl_policy::quantize::qparams;
use hugdrl_policy::{gptq, FloatLayer, FloatNet};
use hugdrl_sim::rng::Rng;
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::sync::Arc;

/// Half-width of the output layer's uniform initialisation (DDPG's 3e-3).
pub const OUT_INIT: f64 = 3e-3;

/// Decay of the moving averages of the activation ranges in
/// quantisation-aware training: TensorFlow's `MovingAvgQuantize` default
/// (`ema_decay = 0.999`, the scheme of Jacob et al. 2018).
pub const ACT_RANGE_DECAY: f32 = 0.999;

/// A feed-forward network.
///
/// The parameters are one flat candle [`Var`] (per parametrised layer W,
/// then b), mirrored on the host. On the CPU a pass is one
/// [`engine`](super::engine) node; on another device it is candle's own
/// ops on views of the flat parameters.
#[derive(Debug)]
pub struct Net {
    specs: Vec<LayerSpec>,
    head: Head,
    /// Input shape `[C, H, W]` (a vector: `[n, 1, 1]`).
    input_shape: [usize; 3],
    theta: Var,
    /// Host copy of `theta`.
    host: Vec<f32>,
    /// Each parameter tensor's range in `host` and its shape.
    ranges: Vec<(Range<usize>, Vec<usize>)>,
    plan: Arc<Plan>,
    tapes: Arc<TapePool>,
    /// Quantisation-aware training: [`Net::set_int8_weights`].
    int8_weights: bool,
    /// With it: `host`'s weights on the int8 export's grid (biases as they
    /// are), the values every pass uses.
    grid: Option<Tensor>,
    /// Quantisation-aware activations: [`Net::set_int8_activations`]. Per
    /// activation (0: the input, j + 1: spec j's output), its learned range.
    act_ranges: Option<Vec<Option<(f32, f32)>>>,
    /// The engine's grids from `act_ranges` (indexed as its tape).
    act_quant: Arc<[Option<QParams>]>,
    /// The ranges the last [`forward_observed`](Net::forward_observed) saw.
    observed: RangeSlot,
}

impl Net {
    /// Builds `specs` on `device`: hidden layers He-initialised (Supp.
    /// Table 1), weights N(0, 2/fan_in); the output layer uniform within
    /// ±[`OUT_INIT`]; biases 0.
    ///
    /// # Errors
    /// [`NnError::Spec`] when a layer does not fit its input; candle
    /// allocation failures.
    pub fn new(
        specs: &[LayerSpec],
        head: Head,
        input_shape: [usize; 3],
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Self, NnError> {
        let plan = Plan::new(specs, head, input_shape)?;
        let mut host = Vec::with_capacity(plan.n_params());
        let mut ranges = Vec::new();
        let last = specs.iter().rposition(|s| matches!(s, LayerSpec::Dense { .. }));
        for (k, s) in specs.iter().enumerate() {
            let (w_shape, fan_in, bias) = match *s {
                LayerSpec::Dense { inputs, outputs, .. } => (vec![inputs, outputs], inputs, outputs),
                LayerSpec::Conv { in_channels, out_channels, kernel } => {
                    (vec![out_channels, in_channels, kernel, kernel], in_channels * kernel * kernel, out_channels)
                }
                LayerSpec::MaxPool { .. } | LayerSpec::Flatten => continue,
            };
            let n: usize = w_shape.iter().product();
            let at = host.len();
            if Some(k) == last {
                // The output layer: U(−3e-3, 3e-3) (Lillicrap et al. 2016), so
                // the actor starts unsaturated near α = 0.5 and Q near 0.
                host.extend((0..n).map(|_| rng.range(-OUT_INIT, OUT_INIT) as f32));
            } else {
                let sd = (2.0 / fan_in as f64).sqrt();
                host.extend((0..n).map(|_| (rng.normal() * sd) as f32));
            }
            ranges.push((at..at + n, w_shape));
            host.extend(std::iter::repeat_n(0.0, bias));
            ranges.push((at + n..at + n + bias, vec![bias]));
        }
        let theta = Var::from_slice(&host, host.len(), device)?;
        Ok(Self {
            specs: specs.to_vec(),
            head,
            input_shape,
            theta,
            host,
            ranges,
            plan: Arc::new(plan),
            tapes: Arc::default(),
            int8_weights: false,
            grid: None,
            act_ranges: None,
            act_quant: Arc::from(Vec::new()),
            observed: RangeSlot::default(),
        })
    }

    /// A copy with its own tensors (a target network).
    ///
    /// # Errors
    /// candle allocation failures.
    pub fn duplicate(&self) -> Result<Self, NnError> {
        Ok(Self {
            specs: self.specs.clone(),
            head: self.head,
            input_shape: self.input_shape,
            theta: Var::from_slice(&self.host, self.host.len(), &self.device())?,
            host: self.host.clone(),
            ranges: self.ranges.clone(),
            plan: Arc::clone(&self.plan),
            tapes: Arc::default(),
            int8_weights: self.int8_weights,
            grid: self.grid.as_ref().map(Tensor::copy).transpose()?,
            act_ranges: self.act_ranges.clone(),
            act_quant: Arc::clone(&self.act_quant),
            observed: RangeSlot::default(),
        })
    }

    /// A copy that ends in `head` instead (with [`Head::Linear`], an
    /// actor's pre-tanh output z).
    ///
    /// # Errors
    /// candle allocation failures.
    pub fn with_head(&self, head: Head) -> Result<Self, NnError> {
        let mut n = self.duplicate()?;
        n.head = head;
        n.plan = Arc::new(Plan::new(&self.specs, head, self.input_shape)?);
        Ok(n)
    }

    /// Quantisation-aware training (Jacob et al., "Quantization and
    /// training of neural networks for efficient integer-arithmetic-only
    /// inference", CVPR 2018), weights only: with `on`, every pass computes
    /// with the weights rounded to the int8 export's grid (symmetric per
    /// output channel, scale max|w|/127, nearest level) and the gradient
    /// reaches the unrounded weights unchanged (the straight-through
    /// estimator). The network the passes compute is then the one
    /// [`to_float_net`](Self::to_float_net) exports; [`params`](Self::params)
    /// keeps the unrounded weights, which a resumed run goes on from.
    ///
    /// # Errors
    /// candle allocation failures.
    pub fn set_int8_weights(&mut self, on: bool) -> Result<(), NnError> {
        self.int8_weights = on;
        self.grid = None;
        self.sync()
    }

    /// Whether [`set_int8_weights`](Self::set_int8_weights) is on.
    #[must_use]
    pub fn int8_weights(&self) -> bool {
        self.int8_weights
    }

    /// Quantisation-aware training of the activations (Jacob et al. 2018):
    /// with `on`, every pass rounds the input and each hidden Dense or
    /// convolution output (after its ReLU) to the int8 grid the export
    /// gives it (TFLite's per-tensor asymmetric scheme,
    /// [`hugdrl_policy::quantize::qparams`]), and the gradient takes the
    /// rounding and clipping as the identity (the straight-through
    /// estimator, Bengio et al. 2013). The grids come from ranges learned by
    /// [`forward_observed`](Self::forward_observed) passes
    /// ([`fold_observed`](Self::fold_observed)); until the first
    /// observation the passes are float. The output layer's sum is not
    /// rounded: the export's action head dequantises it.
    pub fn set_int8_activations(&mut self, on: bool) {
        self.act_ranges = on.then(Vec::new);
        self.act_quant = Arc::from(Vec::new());
    }

    /// Whether [`set_int8_activations`](Self::set_int8_activations) is on.
    #[must_use]
    pub fn int8_activations(&self) -> bool {
        self.act_ranges.is_some()
    }

    /// The learned activation ranges (empty before the first observation
    /// or without [`set_int8_activations`](Self::set_int8_activations)),
    /// indexed as [`FloatNet::act_ranges`].
    #[must_use]
    pub fn act_ranges(&self) -> Vec<Option<(f32, f32)>> {
        self.act_ranges.clone().unwrap_or_default()
    }

    /// Sets the learned activation ranges (a checkpoint), turning
    /// [`set_int8_activations`](Self::set_int8_activations) on.
    ///
    /// # Errors
    /// [`NnError::Shape`] when `ranges` is neither empty nor one per
    /// activation.
    pub fn set_act_ranges(&mut self, ranges: Vec<Option<(f32, f32)>>) -> Result<(), NnError> {
        let n = self.specs.len() + 1;
        if !ranges.is_empty() && ranges.len() != n {
            return Err(NnError::Shape { index: 0, found: ranges.len(), expected: n });
        }
        self.act_ranges = Some(ranges);
        self.rebuild_act_quant();
        Ok(())
    }

    /// Which activations the export quantises per tensor (indexed as
    /// [`FloatNet::act_ranges`]): the input and every Dense or convolution
    /// output but the last layer's.
    fn quantised_activations(&self) -> Vec<bool> {
        let last = self.specs.iter().rposition(|s| matches!(s, LayerSpec::Dense { .. } | LayerSpec::Conv { .. }));
        std::iter::once(true)
            .chain(
                self.specs
                    .iter()
                    .enumerate()
                    .map(|(j, s)| matches!(s, LayerSpec::Dense { .. } | LayerSpec::Conv { .. }) && Some(j) != last),
            )
            .collect()
    }

    /// A forward pass (as [`forward`](Self::forward)) whose activation
    /// ranges [`fold_observed`](Self::fold_observed) then learns from: an
    /// actor's training batch. Without
    /// [`set_int8_activations`](Self::set_int8_activations), `forward`.
    ///
    /// # Errors
    /// Shape mismatches; [`NnError::Spec`] on a device other than the CPU,
    /// where no engine pass observes the ranges.
    pub fn forward_observed(&self, x: &Tensor) -> Result<Tensor, NnError> {
        if self.act_ranges.is_none() {
            return self.forward(x);
        }
        if !self.theta.device().is_cpu() {
            return Err(NnError::Spec("quantisation-aware activations learn their ranges on the CPU only".into()));
        }
        let wanted = self.quantised_activations();
        let per_tape: Arc<[bool]> = self.tape_activations().map(|k| wanted.get(k).copied().unwrap_or(false)).collect();
        let op = NetOp::quantised(Arc::clone(&self.plan), Arc::clone(&self.tapes), Arc::clone(&self.act_quant))
            .observed(per_tape, Arc::clone(&self.observed));
        let theta = match &self.grid {
            Some(q) => (q + (self.theta.as_tensor() - self.theta.as_detached_tensor())?)?,
            None => self.theta.as_tensor().clone(),
        };
        Ok(x.flatten_from(1)?.contiguous()?.apply_op2(&theta, op)?)
    }

    /// Moves the learned activation ranges towards those the last
    /// [`forward_observed`](Self::forward_observed) pass saw (before its
    /// rounding): r ← r + (1 − d)(r_batch − r), d = [`ACT_RANGE_DECAY`];
    /// the first batch sets them. Does nothing if no pass was observed
    /// since the last fold.
    pub fn fold_observed(&mut self) {
        let Some(learned) = &self.act_ranges else { return };
        let Some(seen) = self.observed.lock().ok().and_then(|mut s| s.take()) else { return };
        let mut next = vec![None; self.specs.len() + 1];
        for (t, k) in self.tape_activations().enumerate() {
            let Some((lo, hi)) = seen.get(t).copied().flatten() else { continue };
            next[k] = Some(match learned.get(k).copied().flatten() {
                Some((r_lo, r_hi)) => {
                    let d = 1.0 - ACT_RANGE_DECAY;
                    (r_lo + d * (lo - r_lo), r_hi + d * (hi - r_hi))
                }
                None => (lo, hi),
            });
        }
        self.act_ranges = Some(next);
        self.rebuild_act_quant();
    }

    /// For each engine tape entry, the activation it holds (indexed as
    /// [`FloatNet::act_ranges`]: 0 the input, j + 1 spec j's output).
    fn tape_activations(&self) -> impl Iterator<Item = usize> + '_ {
        std::iter::once(0).chain(self.plan.step_specs().iter().map(|j| j + 1))
    }

    /// The engine's grids (indexed as its tape) from the learned ranges.
    fn rebuild_act_quant(&mut self) {
        let ranges = self.act_ranges.as_deref().unwrap_or_default();
        let q: Vec<Option<QParams>> = if ranges.is_empty() {
            Vec::new()
        } else {
            self.tape_activations().map(|k| ranges.get(k).copied().flatten().map(|(lo, hi)| qparams(lo, hi))).collect()
        };
        self.act_quant = Arc::from(q);
    }

    /// The parameters the passes compute with: `host`, its weights on the
    /// int8 grid when [`int8_weights`](Self::int8_weights).
    fn effective(&self) -> Vec<f32> {
        let mut v = self.host.clone();
        if self.int8_weights {
            for (r, shape) in &self.ranges {
                // Dense W is [in, out] (channel: the column), Conv W
                // [out, in, k, k] (channel: the leading block); biases stay.
                let (channels, column) = match shape.as_slice() {
                    [_, out] => (*out, true),
                    [out, _, _, _] => (*out, false),
                    _ => continue,
                };
                let w = &mut v[r.clone()];
                let per = w.len() / channels.max(1);
                let channel = |k: usize| if column { k % channels } else { k / per.max(1) };
                let mut max = vec![0.0_f32; channels];
                for (k, x) in w.iter().enumerate() {
                    max[channel(k)] = max[channel(k)].max(x.abs());
                }
                // The export's grid (hugdrl_policy::gptq), so the export recovers each level.
                let scale: Vec<f32> = max.iter().map(|&m| gptq::channel_scale(m)).collect();
                for (k, x) in w.iter_mut().enumerate() {
                    let s = scale[channel(k)];
                    *x = gptq::weight_level(*x, s) * s;
                }
            }
        }
        v
    }

    /// The device the tensors live on.
    #[must_use]
    pub fn device(&self) -> Device {
        self.theta.device().clone()
    }

    /// Input shape `[C, H, W]`.
    #[must_use]
    pub fn input_shape(&self) -> [usize; 3] {
        self.input_shape
    }

    /// The flat parameter tensor (gradients are looked up with it).
    #[must_use]
    pub fn theta(&self) -> &Var {
        &self.theta
    }

    /// The parameters' host copies, one vector per tensor in layer order
    /// (W, b, W, b, …).
    #[must_use]
    pub fn params(&self) -> Vec<Vec<f32>> {
        self.ranges.iter().map(|(r, _)| self.host[r.clone()].to_vec()).collect()
    }

    /// Number of parameters.
    #[must_use]
    pub fn param_count(&self) -> usize {
        self.host.len()
    }

    /// Replaces every parameter (a checkpoint, a warm start), one vector
    /// per tensor as [`params`](Self::params) gives them.
    ///
    /// # Errors
    /// [`NnError::Shape`] if the list does not fit.
    pub fn set_params(&mut self, params: Vec<Vec<f32>>) -> Result<(), NnError> {
        if params.len() != self.ranges.len() {
            return Err(NnError::Shape { index: params.len(), found: params.len(), expected: self.ranges.len() });
        }
        for (i, (p, (r, _))) in params.iter().zip(&self.ranges).enumerate() {
            if p.len() != r.len() {
                return Err(NnError::Shape { index: i, found: p.len(), expected: r.len() });
            }
        }
        for (p, (r, _)) in params.iter().zip(&self.ranges) {
            self.host[r.clone()].copy_from_slice(p);
        }
        self.sync()
    }

    fn sync(&mut self) -> Result<(), NnError> {
        if self.int8_weights {
            let q = self.effective();
            self.grid = Some(Tensor::from_vec(q, self.host.len(), &self.device())?);
        }
        if self.theta.device().is_cpu() {
            // One copy into the tensor's own storage, no new allocation.
            self.theta.inplace_op1(&CopyIn(&self.host))?;
        } else {
            self.theta.set(&Tensor::from_slice(&self.host, self.host.len(), &self.device())?)?;
        }
        Ok(())
    }

    /// Polyak averaging θ′ ← τ θ + (1 − τ) θ′ (this is θ′).
    ///
    /// # Errors
    /// candle failures.
    pub fn soft_update_from(&mut self, online: &Net, tau: f32) -> Result<(), NnError> {
        for (t, o) in self.host.iter_mut().zip(&online.host) {
            *t += tau * (o - *t);
        }
        // A target computes on the online network's activation grids.
        if online.act_ranges.is_some() {
            self.act_ranges.clone_from(&online.act_ranges);
            self.act_quant = Arc::clone(&online.act_quant);
        }
        self.sync()
    }

    /// Forward pass of a batch: `x` is `[B, C, H, W]` for a convolutional
    /// net, `[B, n]` otherwise; returns `[B, out]` (after the head).
    ///
    /// # Errors
    /// Shape mismatches.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, NnError> {
        self.forward_with(&[x], false)
    }

    /// Forward pass with the parameters treated as constants: gradients
    /// still flow to `x` but none are computed for this network's weights
    /// (the critic in the actor step, target networks).
    ///
    /// # Errors
    /// Shape mismatches.
    pub fn forward_frozen(&self, x: &Tensor) -> Result<Tensor, NnError> {
        self.forward_with(&[x], true)
    }

    /// Forward pass of the input rows `[s | a]` (a critic's `Q(s, a)`):
    /// `s` is `[B, n]`, `a` `[B, m]`. With `frozen`, as
    /// [`forward_frozen`](Self::forward_frozen).
    ///
    /// # Errors
    /// Shape mismatches.
    pub fn forward_pair(&self, s: &Tensor, a: &Tensor, frozen: bool) -> Result<Tensor, NnError> {
        self.forward_with(&[s, a], frozen)
    }

    fn forward_with(&self, parts: &[&Tensor], frozen: bool) -> Result<Tensor, NnError> {
        let theta = match (&self.grid, frozen) {
            (None, true) => self.theta.as_detached_tensor(),
            (None, false) => self.theta.as_tensor().clone(),
            (Some(q), true) => q.clone(),
            // The value is q exactly (θ − θ is 0), the gradient θ's: the
            // straight-through estimator.
            (Some(q), false) => (q + (self.theta.as_tensor() - self.theta.as_detached_tensor())?)?,
        };
        if self.theta.device().is_cpu() {
            let op = NetOp::quantised(Arc::clone(&self.plan), Arc::clone(&self.tapes), Arc::clone(&self.act_quant));
            let rows = |t: &Tensor| -> Result<Tensor, NnError> { Ok(t.flatten_from(1)?.contiguous()?) };
            return Ok(match parts {
                [x] => rows(x)?.apply_op2(&theta, op)?,
                [s, a] => rows(s)?.apply_op3(&rows(a)?, &theta, op)?,
                _ => return Err(NnError::Spec(format!("{} input parts", parts.len()))),
            });
        }
        self.candle_forward(parts, &theta)
    }

    /// The same pass in candle's ops (devices other than the CPU; the
    /// engine's reference in tests).
    fn candle_forward(&self, parts: &[&Tensor], theta: &Tensor) -> Result<Tensor, NnError> {
        let mut a = match parts {
            [x] => (*x).clone(),
            _ => Tensor::cat(parts, D::Minus1)?,
        };
        let params = self
            .ranges
            .iter()
            .map(|(r, shape)| theta.narrow(0, r.start, r.len())?.reshape(shape.as_slice()))
            .collect::<Result<Vec<_>, _>>()?;
        let mut p = params.iter();
        // The engine's fake quantisation (Plan::forward), as candle ops.
        let quant = |a: Tensor, t: usize| -> Result<Tensor, NnError> {
            let Some(Some(q)) = self.act_quant.get(t) else { return Ok(a) };
            let zp = f64::from(q.zero_point);
            let s = f64::from(q.scale);
            let fq = ((a.affine(1.0 / s, zp)?.round()?.clamp(-128.0_f32, 127.0_f32)? - zp)? * s)?;
            // The value fq, the gradient a's (straight through).
            Ok((fq.detach() + (&a - a.detach())?)?)
        };
        a = quant(a, 0)?;
        let mut t = 0;
        for s in &self.specs {
            if !matches!(s, LayerSpec::Flatten) {
                t += 1;
            }
            a = match *s {
                LayerSpec::Dense { relu, .. } => {
                    let (Some(w), Some(b)) = (p.next(), p.next()) else { unreachable!("one W and b per dense layer") };
                    let y = a.matmul(w)?.broadcast_add(b)?;
                    quant(if relu { y.relu()? } else { y }, t)?
                }
                LayerSpec::Conv { out_channels, .. } => {
                    let (Some(w), Some(b)) = (p.next(), p.next()) else { unreachable!("one W and b per conv layer") };
                    let y = a.conv2d(w, 0, 1, 1, 1)?;
                    quant(y.broadcast_add(&b.reshape((1, out_channels, 1, 1))?)?.relu()?, t)?
                }
                LayerSpec::MaxPool { size } => {
                    // Not candle's max_pool2d: its gradient is the true one
                    // times 1/size² (it multiplies by the window's mean of the
                    // argmax mask instead of dividing by its count) and, where
                    // a side is not a multiple of the window (the paper CNN's
                    // 40×75 and 15×32), lands on the wrong pixels (it
                    // upsamples the output to the input's size). Measured
                    // against finite differences: conv1's kernel gradient
                    // through both pools 5–30× off. The floor pooling never
                    // reads the remainder, so cut it off, fold each window
                    // into two axes and take their max (whose gradient goes
                    // to the maximum).
                    let (b, c, h, w) = a.dims4()?;
                    let (oh, ow) = (h / size, w / size);
                    a.narrow(2, 0, oh * size)?
                        .narrow(3, 0, ow * size)?
                        .contiguous()?
                        .reshape((b, c, oh, size, ow, size))?
                        .max(5)?
                        .max(3)?
                }
                LayerSpec::Flatten => a.flatten_from(1)?,
            };
        }
        Ok(match self.head {
            Head::Linear => a,
            Head::Alpha => a.tanh()?.affine(0.5, 0.5)?,
        })
    }

    /// The actor as a [`FloatNet`] with normalisation `norm` (offset,
    /// scale per input element; empty for none). Converts NCHW/OIHW to the
    /// firmware's HWC/OHWI layouts, including the row order of the first
    /// dense layer after a flatten.
    #[must_use]
    pub fn to_float_net(&self, kind: ModelKind, norm: (&[f32], &[f32])) -> FloatNet {
        let mut layers = Vec::new();
        let effective = self.effective();
        let params: Vec<&[f32]> = self.ranges.iter().map(|(r, _)| &effective[r.clone()]).collect();
        let mut p = params.iter().copied();
        let [mut c, mut h, mut w] = self.input_shape;
        // Pending permutation of a flattened CHW vector into HWC order.
        let mut chw: Option<(usize, usize, usize)> = None;
        for s in &self.specs {
            match *s {
                LayerSpec::Dense { inputs, outputs, relu } => {
                    let (Some(wt), Some(b)) = (p.next(), p.next()) else { break };
                    // wt is [in, out]; FloatNet wants [out, in] with inputs in HWC order.
                    let mut rows = vec![0.0_f32; inputs * outputs];
                    for o in 0..outputs {
                        for i in 0..inputs {
                            let src = match chw {
                                Some((cc, hh, ww)) => {
                                    // HWC index i = (y·W + x)·C + ch ← CHW index ch·H·W + y·W + x.
                                    let ch = i % cc;
                                    let yx = i / cc;
                                    ch * hh * ww + yx
                                }
                                None => i,
                            };
                            rows[o * inputs + i] = wt[src * outputs + o];
                        }
                    }
                    chw = None;
                    layers.push(FloatLayer::Dense {
                        in_features: inputs,
                        out_features: outputs,
                        weights: rows,
                        bias: b.to_vec(),
                        relu,
                    });
                    (c, h, w) = (outputs, 1, 1);
                }
                LayerSpec::Conv { in_channels, out_channels, kernel } => {
                    let (Some(wt), Some(b)) = (p.next(), p.next()) else { break };
                    let k = kernel;
                    let mut ohwi = vec![0.0_f32; wt.len()];
                    for o in 0..out_channels {
                        for i in 0..in_channels {
                            for y in 0..k {
                                for x in 0..k {
                                    ohwi[((o * k + y) * k + x) * in_channels + i] =
                                        wt[((o * in_channels + i) * k + y) * k + x];
                                }
                            }
                        }
                    }
                    layers.push(FloatLayer::Conv2d {
                        out_channels,
                        kernel: k,
                        weights: ohwi,
                        bias: b.to_vec(),
                        relu: true,
                    });
                    (c, h, w) = (out_channels, h + 1 - k, w + 1 - k);
                }
                LayerSpec::MaxPool { size } => {
                    layers.push(FloatLayer::MaxPool2d { size });
                    (h, w) = (h / size, w / size);
                }
                LayerSpec::Flatten => {
                    layers.push(FloatLayer::Flatten);
                    if h * w > 1 && c > 1 {
                        chw = Some((c, h, w));
                    }
                    (c, h, w) = (c * h * w, 1, 1);
                }
            }
        }
        if self.head == Head::Alpha {
            layers.push(FloatLayer::Tanh);
        }
        FloatNet {
            kind,
            input_shape: self.input_shape,
            norm_offset: norm.0.to_vec(),
            norm_scale: norm.1.to_vec(),
            layers,
            act_ranges: self.act_ranges(),
        }
    }
}

/// Adam (Kingma & Ba), the optimiser of Supp. Table 1, on a [`Net`]'s host
/// mirrors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// β1.
    pub beta1: f32,
    /// β2.
    pub beta2: f32,
    /// ε.
    pub eps: f32,
    /// Steps taken.
    pub t: u64,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

impl Adam {
    /// PyTorch's defaults (β 0.9/0.999, ε 1e-8) with learning rate `lr`.
    #[must_use]
    pub fn new(net: &Net, lr: f32) -> Self {
        let zeros: Vec<Vec<f32>> = net.ranges.iter().map(|(r, _)| vec![0.0; r.len()]).collect();
        Self { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: zeros.clone(), v: zeros }
    }

    /// One step on `net` with its gradient in `grads` (a network without
    /// one is left alone, the step count included).
    ///
    /// # Errors
    /// candle failures.
    pub fn step(&mut self, net: &mut Net, grads: &candle_core::backprop::GradStore) -> Result<(), NnError> {
        let Some(g) = grads.get(net.theta.as_tensor()) else { return Ok(()) };
        self.t += 1;
        let t = self.t as i32;
        let k = AdamStep {
            b1: self.beta1,
            b2: self.beta2,
            eps: self.eps,
            step: self.lr / (1.0 - self.beta1.powi(t)),
            inv_bc2: 1.0 / (1.0 - self.beta2.powi(t)),
        };
        let n = net.host.len();
        let mut apply = |g: &[f32]| -> Result<(), NnError> {
            if g.len() != n {
                return Err(NnError::Shape { index: 0, found: g.len(), expected: n });
            }
            for (((r, _), m), v) in net.ranges.iter().zip(&mut self.m).zip(&mut self.v) {
                k.apply(&mut net.host[r.clone()], m, v, &g[r.clone()]);
            }
            Ok(())
        };
        // The gradient is read where it lies (on the CPU) instead of copied out.
        let (storage, layout) = g.storage_and_layout();
        match (&*storage, layout.contiguous_offsets()) {
            (candle_core::Storage::Cpu(c), Some((a, b))) if g.dtype() == DType::F32 => {
                apply(c.as_slice::<f32>()?.get(a..b).unwrap_or_default())?;
            }
            _ => {
                drop(storage);
                apply(&g.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()?)?;
            }
        }
        net.sync()
    }
}

/// Copies a host vector into a CPU tensor's storage in place.
struct CopyIn<'a>(&'a [f32]);

impl candle_core::InplaceOp1 for CopyIn<'_> {
    fn name(&self) -> &'static str {
        "copy-in"
    }

    fn cpu_fwd(&self, storage: &mut candle_core::CpuStorage, layout: &candle_core::Layout) -> candle_core::Result<()> {
        let candle_core::CpuStorage::F32(data) = storage else {
            return Err(candle_core::Error::Msg("copy-in: not an f32 tensor".into()));
        };
        match layout.contiguous_offsets() {
            Some((a, b)) if b - a == self.0.len() => {
                data[a..b].copy_from_slice(self.0);
                Ok(())
            }
            _ => Err(candle_core::Error::Msg(format!("copy-in: {} values into {:?}", self.0.len(), layout.dims()))),
        }
    }
}

#[cfg(test)]
mod tests;
