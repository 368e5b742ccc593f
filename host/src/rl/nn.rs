//! Networks on candle-core, their Adam optimiser, Polyak averaging, and the
//! conversion of an actor into the [`FloatNet`] the quantiser reads.
//!
//! Every parameter tensor has a host mirror (`Vec<f32>`): the optimiser and
//! the target-network averaging work on the mirrors in plain loops, then
//! write the tensor once. That keeps one update's work to a handful of
//! copies instead of dozens of small tensor ops per parameter, and makes a
//! checkpoint a list of vectors.

use crate::policy::{FloatLayer, FloatNet};
use crate::rng::Rng;
use candle_core::{DType, Device, Tensor, Var};
use firmware_core::policy::format::ModelKind;
use serde::{Deserialize, Serialize};

/// Errors of the network code.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// candle failed.
    #[error("tensor operation: {0}")]
    Candle(#[from] candle_core::Error),
    /// A checkpointed parameter list does not fit the network.
    #[error("parameter {index}: {found} values, the network needs {expected}")]
    Shape {
        /// Parameter index.
        index: usize,
        /// Values in the checkpoint.
        found: usize,
        /// Values the network has.
        expected: usize,
    },
}

/// Half-width of the output layer's uniform initialisation (DDPG's 3e-3).
pub const OUT_INIT: f64 = 3e-3;

/// One layer of a [`Net`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LayerSpec {
    /// y = x W + b, W stored `[in, out]`; ReLU after if `relu`.
    Dense {
        /// Inputs.
        inputs: usize,
        /// Outputs.
        outputs: usize,
        /// ReLU after.
        relu: bool,
    },
    /// Valid stride-1 convolution (NCHW), kernel `[out, in, k, k]`, ReLU after.
    Conv {
        /// Input channels.
        in_channels: usize,
        /// Output channels.
        out_channels: usize,
        /// Square kernel size.
        kernel: usize,
    },
    /// Max pooling, window = stride.
    MaxPool {
        /// Window.
        size: usize,
    },
    /// `[B, C, H, W]` → `[B, C·H·W]`.
    Flatten,
}

/// What the last layer's output becomes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Head {
    /// Unbounded (a critic's Q).
    Linear,
    /// α = 0.5 + 0.5·tanh(z) ∈ [0, 1] (an actor's steering action).
    Alpha,
}

/// A feed-forward network.
#[derive(Debug)]
pub struct Net {
    specs: Vec<LayerSpec>,
    head: Head,
    /// Input shape `[C, H, W]` (a vector: `[n, 1, 1]`).
    input_shape: [usize; 3],
    vars: Vec<Var>,
    host: Vec<Vec<f32>>,
    shapes: Vec<Vec<usize>>,
}

impl Net {
    /// Builds `specs` on `device`: hidden layers He-initialised (Supp.
    /// Table 1), weights N(0, 2/fan_in); the output layer uniform within
    /// ±[`OUT_INIT`]; biases 0.
    ///
    /// # Errors
    /// candle allocation failures.
    pub fn new(
        specs: &[LayerSpec],
        head: Head,
        input_shape: [usize; 3],
        rng: &mut Rng,
        device: &Device,
    ) -> Result<Self, NnError> {
        let mut host = Vec::new();
        let mut shapes = Vec::new();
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
            if Some(k) == last {
                // The output layer: U(−3e-3, 3e-3) (Lillicrap et al. 2016), so
                // the actor starts unsaturated near α = 0.5 and Q near 0.
                host.push((0..n).map(|_| rng.range(-OUT_INIT, OUT_INIT) as f32).collect());
            } else {
                let sd = (2.0 / fan_in as f64).sqrt();
                host.push((0..n).map(|_| (rng.normal() * sd) as f32).collect());
            }
            shapes.push(w_shape);
            host.push(vec![0.0; bias]);
            shapes.push(vec![bias]);
        }
        let vars = host
            .iter()
            .zip(&shapes)
            .map(|(h, s)| Var::from_slice(h, s.as_slice(), device))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { specs: specs.to_vec(), head, input_shape, vars, host, shapes })
    }

    /// A copy with its own tensors (a target network).
    ///
    /// # Errors
    /// candle allocation failures.
    pub fn duplicate(&self) -> Result<Self, NnError> {
        let device = self.device();
        let vars = self
            .host
            .iter()
            .zip(&self.shapes)
            .map(|(h, s)| Var::from_slice(h, s.as_slice(), &device))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            specs: self.specs.clone(),
            head: self.head,
            input_shape: self.input_shape,
            vars,
            host: self.host.clone(),
            shapes: self.shapes.clone(),
        })
    }

    /// The device the tensors live on.
    #[must_use]
    pub fn device(&self) -> Device {
        self.vars.first().map_or(Device::Cpu, |v| v.device().clone())
    }

    /// Input shape `[C, H, W]`.
    #[must_use]
    pub fn input_shape(&self) -> [usize; 3] {
        self.input_shape
    }

    /// The parameter tensors (gradients are looked up with these).
    #[must_use]
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    /// The parameters' host copies, in layer order (W, b, W, b, …).
    #[must_use]
    pub fn params(&self) -> &[Vec<f32>] {
        &self.host
    }

    /// Number of parameters.
    #[must_use]
    pub fn param_count(&self) -> usize {
        self.host.iter().map(Vec::len).sum()
    }

    /// Replaces every parameter (a checkpoint, a Polyak step, an Adam step).
    ///
    /// # Errors
    /// [`NnError::Shape`] if the list does not fit.
    pub fn set_params(&mut self, params: Vec<Vec<f32>>) -> Result<(), NnError> {
        if params.len() != self.host.len() {
            return Err(NnError::Shape { index: params.len(), found: params.len(), expected: self.host.len() });
        }
        for (i, (p, h)) in params.iter().zip(&self.host).enumerate() {
            if p.len() != h.len() {
                return Err(NnError::Shape { index: i, found: p.len(), expected: h.len() });
            }
        }
        self.host = params;
        self.sync()
    }

    fn sync(&self) -> Result<(), NnError> {
        let device = self.device();
        for ((v, h), s) in self.vars.iter().zip(&self.host).zip(&self.shapes) {
            v.set(&Tensor::from_slice(h, s.as_slice(), &device)?)?;
        }
        Ok(())
    }

    /// Polyak averaging θ′ ← τ θ + (1 − τ) θ′ (this is θ′).
    ///
    /// # Errors
    /// candle failures.
    pub fn soft_update_from(&mut self, online: &Net, tau: f32) -> Result<(), NnError> {
        for (t, o) in self.host.iter_mut().zip(&online.host) {
            for (t, o) in t.iter_mut().zip(o) {
                *t += tau * (o - *t);
            }
        }
        self.sync()
    }

    /// Forward pass of a batch: `x` is `[B, C, H, W]` for a convolutional
    /// net, `[B, n]` otherwise; returns `[B, out]` (after the head).
    ///
    /// # Errors
    /// Shape mismatches.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, NnError> {
        self.forward_with(x, false)
    }

    /// Forward pass with the parameters treated as constants: gradients
    /// still flow to `x` but none are computed for this network's weights
    /// (the critic in the actor step, target networks).
    ///
    /// # Errors
    /// Shape mismatches.
    pub fn forward_frozen(&self, x: &Tensor) -> Result<Tensor, NnError> {
        self.forward_with(x, true)
    }

    fn forward_with(&self, x: &Tensor, frozen: bool) -> Result<Tensor, NnError> {
        let mut a = x.clone();
        let params: Vec<Tensor> =
            self.vars.iter().map(|v| if frozen { v.as_detached_tensor() } else { v.as_tensor().clone() }).collect();
        let mut p = params.iter();
        for s in &self.specs {
            a = match *s {
                LayerSpec::Dense { relu, .. } => {
                    let (Some(w), Some(b)) = (p.next(), p.next()) else { unreachable!("one W and b per dense layer") };
                    let y = a.matmul(w)?.broadcast_add(b)?;
                    if relu {
                        y.relu()?
                    } else {
                        y
                    }
                }
                LayerSpec::Conv { out_channels, .. } => {
                    let (Some(w), Some(b)) = (p.next(), p.next()) else { unreachable!("one W and b per conv layer") };
                    let y = a.conv2d(w, 0, 1, 1, 1)?;
                    y.broadcast_add(&b.reshape((1, out_channels, 1, 1))?)?.relu()?
                }
                LayerSpec::MaxPool { size } => a.max_pool2d(size)?,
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
        let mut p = self.host.iter();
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
                        bias: b.clone(),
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
                        bias: b.clone(),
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
        }
    }
}

/// Dense layers `inputs → hidden… → outputs`, ReLU between.
#[must_use]
pub fn mlp_specs(inputs: usize, hidden: &[usize], outputs: usize) -> Vec<LayerSpec> {
    let mut v = Vec::new();
    let mut prev = inputs;
    for &h in hidden {
        v.push(LayerSpec::Dense { inputs: prev, outputs: h, relu: true });
        prev = h;
    }
    v.push(LayerSpec::Dense { inputs: prev, outputs, relu: false });
    v
}

/// The paper's CNN actor body (Supp. Table 8; the authors' code):
/// 1×45×80 → conv 6@6×6 → pool 2 → conv 16@6×6 → pool 2 → 1792 → 256 →
/// 128 → 64 → 1.
#[must_use]
pub fn paper_cnn_specs() -> Vec<LayerSpec> {
    vec![
        LayerSpec::Conv { in_channels: 1, out_channels: 6, kernel: 6 },
        LayerSpec::MaxPool { size: 2 },
        LayerSpec::Conv { in_channels: 6, out_channels: 16, kernel: 6 },
        LayerSpec::MaxPool { size: 2 },
        LayerSpec::Flatten,
        LayerSpec::Dense { inputs: 1792, outputs: 256, relu: true },
        LayerSpec::Dense { inputs: 256, outputs: 128, relu: true },
        LayerSpec::Dense { inputs: 128, outputs: 64, relu: true },
        LayerSpec::Dense { inputs: 64, outputs: 1, relu: false },
    ]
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
        let zeros: Vec<Vec<f32>> = net.params().iter().map(|p| vec![0.0; p.len()]).collect();
        Self { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: zeros.clone(), v: zeros }
    }

    /// One step on `net` with the gradients in `grads` (parameters without
    /// a gradient are left alone).
    ///
    /// # Errors
    /// candle failures.
    pub fn step(&mut self, net: &mut Net, grads: &candle_core::backprop::GradStore) -> Result<(), NnError> {
        self.t += 1;
        let t = self.t as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2 = 1.0 - self.beta2.powi(t);
        let step = self.lr / bc1;
        for (i, var) in net.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else { continue };
            let g = g.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()?;
            let (Some(p), Some(m), Some(v)) = (net.host.get_mut(i), self.m.get_mut(i), self.v.get_mut(i)) else {
                continue;
            };
            for (((p, m), v), g) in p.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(&g) {
                *m = self.beta1 * *m + (1.0 - self.beta1) * g;
                *v = self.beta2 * *v + (1.0 - self.beta2) * g * g;
                *p -= step * *m / ((*v / bc2).sqrt() + self.eps);
            }
        }
        net.sync()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_forward_matches_hand_computation() {
        let mut rng = Rng::seed_from_u64(1);
        let mut net = Net::new(&mlp_specs(2, &[2], 1), Head::Linear, [2, 1, 1], &mut rng, &Device::Cpu).expect("net");
        // W1 = [[1, -1], [2, 0.5]] ([in, out]), b1 = [0, 1]; W2 = [[1], [2]], b2 = [0.5].
        net.set_params(vec![vec![1.0, -1.0, 2.0, 0.5], vec![0.0, 1.0], vec![1.0, 2.0], vec![0.5]]).expect("set");
        let x = Tensor::from_slice(&[1.0_f32, 1.0], (1, 2), &Device::Cpu).expect("x");
        // h = relu([1+2, -1+0.5+1]) = [3, 0.5]; y = 3 + 1 + 0.5 = 4.5.
        let y = net.forward(&x).expect("fwd").flatten_all().expect("f").to_vec1::<f32>().expect("v");
        assert_eq!(y, vec![4.5]);
    }

    #[test]
    fn actor_export_matches_candle_forward() {
        let mut rng = Rng::seed_from_u64(7);
        for (specs, shape, kind) in [
            (mlp_specs(27, &[64, 64], 1), [27, 1, 1], ModelKind::Mlp),
            (paper_cnn_specs(), [1, 45, 80], ModelKind::Cnn),
        ] {
            let net = Net::new(&specs, Head::Alpha, shape, &mut rng, &Device::Cpu).expect("net");
            let n: usize = shape.iter().product();
            let x: Vec<f32> = (0..n).map(|_| rng.uniform() as f32).collect();
            let dims: Vec<usize> = if kind == ModelKind::Cnn { vec![1, 1, 45, 80] } else { vec![1, n] };
            let t = Tensor::from_slice(&x, dims.as_slice(), &Device::Cpu).expect("t");
            let y = net.forward(&t).expect("fwd").flatten_all().expect("f").to_vec1::<f32>().expect("v");
            let f = net.to_float_net(kind, (&[], &[]));
            let a = f.alpha(&x);
            assert!((a - y[0]).abs() < 1e-5, "{kind:?}: float net {a} vs candle {}", y[0]);
        }
    }

    #[test]
    fn adam_first_step_moves_each_weight_by_lr() {
        // With bias correction, Adam's first step is lr·sign(g) (|g| ≫ ε).
        let mut rng = Rng::seed_from_u64(3);
        let mut net = Net::new(&mlp_specs(1, &[], 1), Head::Linear, [1, 1, 1], &mut rng, &Device::Cpu).expect("net");
        net.set_params(vec![vec![2.0], vec![0.0]]).expect("set");
        let x = Tensor::from_slice(&[1.0_f32], (1, 1), &Device::Cpu).expect("x");
        let loss = net.forward(&x).expect("fwd").sqr().expect("sq").sum_all().expect("sum");
        let grads = loss.backward().expect("bwd");
        let mut adam = Adam::new(&net, 0.1);
        adam.step(&mut net, &grads).expect("step");
        let p = net.params();
        assert!((p[0][0] - 1.9).abs() < 1e-6 && (p[1][0] + 0.1).abs() < 1e-6, "{p:?}");
    }

    #[test]
    fn soft_update_is_polyak() {
        let mut rng = Rng::seed_from_u64(3);
        let mut a = Net::new(&mlp_specs(1, &[], 1), Head::Linear, [1, 1, 1], &mut rng, &Device::Cpu).expect("net");
        let mut b = a.duplicate().expect("dup");
        a.set_params(vec![vec![1.0], vec![1.0]]).expect("set");
        b.set_params(vec![vec![0.0], vec![0.0]]).expect("set");
        b.soft_update_from(&a, 0.25).expect("polyak");
        assert_eq!(b.params(), &[vec![0.25], vec![0.25]]);
    }
}
