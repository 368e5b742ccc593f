//! A network's forward and backward pass as one candle custom op (CPU).
//!
//! candle's autograd makes a graph node of every matmul, bias add, ReLU,
//! reshape and concatenation, allocates every intermediate, and computes
//! every gradient it can reach, wanted or not: conv1's input gradient (the
//! input is data) and the critic's whole input gradient in the actor step
//! (only the action column is needed). A TD3 update makes seven network
//! passes, so on the compact networks that bookkeeping is most of the time.
//!
//! Here one network is one node. The forward pass keeps its activations on
//! a [`Tape`] drawn from a per-network pool (the buffers are reused, not
//! page-faulted in again every update); the backward pass computes what the
//! graph asks for and nothing else — weight gradients only when the
//! parameters are tracked (not for a frozen critic or a target network),
//! input gradients only for the input columns that are tracked. Matrix
//! products go to `gemm`, the kernel candle's own CPU matmul calls;
//! convolutions are direct register-blocked loops (one batch slice per
//! thread, built for AVX-512 where the CPU has it).
//! The loss around the node stays candle's autograd.
//!
//! Layouts are [`Net`](crate::Net)'s: one flat parameter vector, per
//! parametrised layer W then b; dense W `[in, out]` row-major, conv W
//! `[out, in, k, k]`; activations per sample contiguous (NCHW).

use crate::kernels::{conv_backward, conv_forward, matmul, pool_forward, resize, Step, View};
use crate::spec::{Head, LayerSpec, NnError};
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Storage, Tensor};
use firmware_core::policy::format::QParams;
use hugdrl_policy::quantize::fake_quant;
use hugdrl_sim::math as M;
use std::ops::Range;
use std::sync::{Arc, Mutex};

/// A network's layers resolved to shapes and parameter offsets.
#[derive(Debug)]
pub struct Plan {
    steps: Vec<Step>,
    /// Each step's index in the specs (a flatten is a spec, not a step).
    step_spec: Vec<usize>,
    head: Head,
    in_len: usize,
    n_params: usize,
}

impl Plan {
    /// Resolves `specs` for an input of shape `[C, H, W]`.
    ///
    /// # Errors
    /// [`NnError::Spec`] when a layer does not fit its input.
    pub fn new(specs: &[LayerSpec], head: Head, input_shape: [usize; 3]) -> Result<Self, NnError> {
        let [mut c, mut h, mut w] = input_shape;
        let mut off = 0;
        let mut steps = Vec::new();
        let mut step_spec = Vec::new();
        for (i, s) in specs.iter().enumerate() {
            if !matches!(s, LayerSpec::Flatten) {
                step_spec.push(i);
            }
            match *s {
                LayerSpec::Dense { inputs, outputs, relu } => {
                    if inputs != c * h * w {
                        return Err(NnError::Spec(format!("layer {i}: dense of {inputs} inputs after {c}×{h}×{w}")));
                    }
                    steps.push(Step::Dense { inputs, outputs, relu, wo: off, bo: off + inputs * outputs });
                    off += inputs * outputs + outputs;
                    (c, h, w) = (outputs, 1, 1);
                }
                LayerSpec::Conv { in_channels, out_channels, kernel } => {
                    if in_channels != c || kernel == 0 || kernel > h || kernel > w {
                        return Err(NnError::Spec(format!(
                            "layer {i}: conv {in_channels}→{out_channels} k{kernel} after {c}×{h}×{w}"
                        )));
                    }
                    let (oh, ow) = (h + 1 - kernel, w + 1 - kernel);
                    let wn = out_channels * in_channels * kernel * kernel;
                    steps.push(Step::Conv {
                        cin: c,
                        cout: out_channels,
                        k: kernel,
                        h,
                        w,
                        oh,
                        ow,
                        wo: off,
                        bo: off + wn,
                    });
                    off += wn + out_channels;
                    (c, h, w) = (out_channels, oh, ow);
                }
                LayerSpec::MaxPool { size } => {
                    if size == 0 || size > h || size > w {
                        return Err(NnError::Spec(format!("layer {i}: pool {size} after {c}×{h}×{w}")));
                    }
                    steps.push(Step::Pool { c, h, w, size, oh: h / size, ow: w / size });
                    (h, w) = (h / size, w / size);
                }
                // Activations are contiguous per sample: flattening moves nothing.
                LayerSpec::Flatten => (c, h, w) = (c * h * w, 1, 1),
            }
        }
        let [c0, h0, w0] = input_shape;
        Ok(Self { steps, step_spec, head, in_len: c0 * h0 * w0, n_params: off })
    }

    /// The spec index of every step (a flatten has no step).
    #[must_use]
    pub fn step_specs(&self) -> &[usize] {
        &self.step_spec
    }

    /// Parameters the flat vector holds.
    #[must_use]
    pub fn n_params(&self) -> usize {
        self.n_params
    }

    /// Outputs per sample.
    #[must_use]
    pub fn out_len(&self) -> usize {
        self.steps.last().map_or(self.in_len, Step::out_len)
    }

    /// Forward pass of `batch` samples whose input rows are the row-wise
    /// concatenation of `parts` (each `batch × width`, row-major); the
    /// activations stay on `tape`, the head's output is returned.
    ///
    /// `quant` (empty: none) fake-quantises activations, indexed as the
    /// tape (0: the input, i + 1: step i's output): each one with an entry
    /// is rounded to its int8 grid after the step's ReLU, its range before
    /// rounding is kept ([`Tape::ranges`]), and the backward pass takes the
    /// rounding and the clipping as the identity (the straight-through
    /// estimator; a ReLU's gradient still stops where its output was 0
    /// before rounding).
    ///
    /// # Panics
    /// When the parts' widths do not add up to the input length or `theta`
    /// is not [`n_params`](Self::n_params) long (the ops check both first).
    pub fn forward<'t>(
        &self,
        theta: &[f32],
        parts: &[&[f32]],
        batch: usize,
        tape: &'t mut Tape,
        quant: &[Option<QParams>],
        threads: usize,
    ) -> &'t [f32] {
        assert_eq!(theta.len(), self.n_params, "engine: parameter count");
        tape.batch = batch;
        tape.acts.resize_with(self.steps.len() + 1, Vec::new);
        tape.argmax.resize_with(self.steps.len(), Vec::new);
        tape.pass.resize_with(self.steps.len() + 1, Vec::new);
        tape.ranges.clear();
        tape.ranges.resize(self.steps.len() + 1, None);
        tape.pass.iter_mut().for_each(Vec::clear);
        let Some(input) = tape.acts.first_mut() else { unreachable!("acts has steps + 1 entries") };
        resize(input, batch * self.in_len);
        let widths: Vec<usize> = parts.iter().map(|p| p.len() / batch.max(1)).collect();
        assert_eq!(widths.iter().sum::<usize>(), self.in_len, "engine: input width");
        for (r, row) in input.chunks_exact_mut(self.in_len).enumerate() {
            let mut at = 0;
            for (p, &wd) in parts.iter().zip(&widths) {
                row[at..at + wd].copy_from_slice(&p[r * wd..(r + 1) * wd]);
                at += wd;
            }
        }
        if let Some(Some(q)) = quant.first() {
            tape.quantise(0, *q, false);
        }
        for (i, step) in self.steps.iter().enumerate() {
            let (done, todo) = tape.acts.split_at_mut(i + 1);
            let (x, out) = (&done[i], &mut todo[0]);
            resize(out, batch * step.out_len());
            match *step {
                Step::Dense { inputs, outputs, wo, bo, .. } => {
                    let bias = &theta[bo..bo + outputs];
                    for row in out.chunks_exact_mut(outputs) {
                        row.copy_from_slice(bias);
                    }
                    let wt = View::rm(&theta[wo..wo + inputs * outputs], inputs, outputs);
                    matmul(out, true, View::rm(x, batch, inputs), wt, threads);
                }
                Step::Conv { .. } => conv_forward(step, theta, x, out, threads),
                Step::Pool { .. } => pool_forward(step, x, out, &mut tape.argmax[i], threads),
            }
            // (A convolution applies its ReLU itself.)
            if step.relu() && !matches!(step, Step::Conv { .. }) {
                out.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            if let Some(Some(q)) = quant.get(i + 1) {
                tape.quantise(i + 1, *q, step.relu());
            }
        }
        let z = tape.acts.last().map_or(&[][..], Vec::as_slice);
        tape.y.clear();
        match self.head {
            Head::Linear => tape.y.extend_from_slice(z),
            Head::Alpha => tape.y.extend(z.iter().map(|v| 0.5 + 0.5 * M::tanhf(*v))),
        }
        &tape.y
    }

    /// Backward pass of the forward on `tape` for output gradient `dy`
    /// (`batch × out_len`): the gradient of the input columns `dx_cols`
    /// (`batch × dx_cols.len()`, empty range for none) and, if
    /// `want_theta`, of the parameters.
    ///
    /// # Panics
    /// When `dy` or `theta` do not fit the tape (the ops check first).
    pub fn backward(
        &self,
        theta: &[f32],
        tape: &mut Tape,
        dy: &[f32],
        dx_cols: Range<usize>,
        want_theta: bool,
        threads: usize,
    ) -> (Vec<f32>, Option<Vec<f32>>) {
        let batch = tape.batch;
        assert!(dy.len() == tape.y.len() && theta.len() == self.n_params, "engine: backward extents");
        assert!(dx_cols.end <= self.in_len, "engine: input columns");
        let mut dtheta = if want_theta { vec![0.0_f32; self.n_params] } else { Vec::new() };
        let want_dx = !dx_cols.is_empty();
        // The lowest step whose input gradient anyone needs, +1.
        let first_param = self.steps.iter().position(Step::has_params).unwrap_or(self.steps.len());
        let stop = if want_dx {
            0
        } else if want_theta {
            first_param
        } else {
            return (Vec::new(), None);
        };
        let [mut g, mut gin] = std::mem::take(&mut tape.grads);
        // Through the head: α = ½ + ½·tanh z ⇒ dα/dz = ½·(1 − tanh² z).
        g.clear();
        match self.head {
            Head::Linear => g.extend_from_slice(dy),
            Head::Alpha => g.extend(dy.iter().zip(&tape.y).map(|(d, y)| {
                let t = 2.0 * y - 1.0;
                d * 0.5 * (1.0 - t * t)
            })),
        }
        for (i, step) in self.steps.iter().enumerate().rev() {
            if i < stop {
                break;
            }
            let (x, out) = (&tape.acts[i], &tape.acts[i + 1]);
            let pass = &tape.pass[i + 1];
            if !pass.is_empty() {
                // A rounded ReLU output: its sign before rounding.
                g.iter_mut().zip(pass).for_each(|(g, p)| *g = if *p { *g } else { 0.0 });
            } else if step.relu() {
                // A select, not a branch: the loop vectorises.
                g.iter_mut().zip(out).for_each(|(g, o)| *g = if *o > 0.0 { *g } else { 0.0 });
            }
            let need_in = i > stop || (i == 0 && want_dx);
            match *step {
                Step::Dense { inputs, outputs, wo, bo, .. } => {
                    if want_theta {
                        let (dw, db) = dtheta[wo..bo + outputs].split_at_mut(inputs * outputs);
                        matmul(dw, false, View::rm(x, batch, inputs).t(), View::rm(&g, batch, outputs), threads);
                        for row in g.chunks_exact(outputs) {
                            db.iter_mut().zip(row).for_each(|(d, v)| *d += v);
                        }
                    }
                    if need_in {
                        // Only the wanted columns of the first layer's input.
                        let cols = if i == 0 { dx_cols.clone() } else { 0..inputs };
                        let wsub =
                            View::rm(&theta[wo + cols.start * outputs..wo + cols.end * outputs], cols.len(), outputs);
                        resize(&mut gin, batch * cols.len());
                        matmul(&mut gin, false, View::rm(&g, batch, outputs), wsub.t(), threads);
                        if i == 0 {
                            tape.grads = [g, Vec::new()];
                            return (gin, want_theta.then_some(dtheta));
                        }
                    }
                }
                Step::Conv { .. } => {
                    resize(&mut gin, batch * step.in_len());
                    conv_backward(
                        step,
                        theta,
                        x,
                        &g,
                        need_in,
                        want_theta.then_some(&mut dtheta[..]),
                        &mut gin,
                        threads,
                    );
                }
                Step::Pool { .. } => {
                    resize(&mut gin, batch * step.in_len());
                    gin.fill(0.0);
                    let (il, ol) = (step.in_len(), step.out_len());
                    for ((gi, go), idx) in
                        gin.chunks_exact_mut(il).zip(g.chunks_exact(ol)).zip(tape.argmax[i].chunks_exact(ol))
                    {
                        for (v, &j) in go.iter().zip(idx) {
                            gi[j as usize] += v;
                        }
                    }
                }
            }
            if need_in {
                std::mem::swap(&mut g, &mut gin);
            }
        }
        // Reached only when the input gradient went through a conv or pool
        // first layer (g now holds the whole input gradient) or was not wanted.
        let dx = if want_dx {
            let w = self.in_len;
            g.chunks_exact(w).flat_map(|row| row[dx_cols.clone()].iter().copied()).collect()
        } else {
            Vec::new()
        };
        tape.grads = [g, gin];
        (dx, want_theta.then_some(dtheta))
    }
}

/// The activations and gradient buffers of one forward/backward pair.
#[derive(Debug, Default)]
pub struct Tape {
    batch: usize,
    /// The input, then every step's output.
    acts: Vec<Vec<f32>>,
    /// Per pooling step, the argmax of every output.
    argmax: Vec<Vec<u32>>,
    /// The head's output.
    y: Vec<f32>,
    grads: [Vec<f32>; 2],
    /// Per fake-quantised ReLU output, where it was positive before
    /// rounding (else empty).
    pass: Vec<Vec<bool>>,
    /// Per fake-quantised activation, its (min, max) before rounding.
    ranges: Vec<Option<(f32, f32)>>,
}

impl Tape {
    /// Each activation's (min, max) over the batch before rounding, where
    /// the pass fake-quantised it (indexed as [`Plan::forward`]'s `quant`).
    #[must_use]
    pub fn ranges(&self) -> &[Option<(f32, f32)>] {
        &self.ranges
    }

    /// Activation `k`'s (min, max) as the tape holds it (after any
    /// rounding); `None` if the pass had no such activation or it is empty.
    #[must_use]
    pub fn act_range(&self, k: usize) -> Option<(f32, f32)> {
        let a = self.acts.get(k).filter(|a| !a.is_empty())?;
        Some(a.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v))))
    }

    /// Fake-quantises activation `k` on `q`'s grid, keeping its range and,
    /// after a ReLU, where it was positive.
    fn quantise(&mut self, k: usize, q: QParams, relu: bool) {
        let (Some(a), Some(pass), Some(range)) = (self.acts.get_mut(k), self.pass.get_mut(k), self.ranges.get_mut(k))
        else {
            return;
        };
        let (mut min, mut max) = (f32::INFINITY, f32::NEG_INFINITY);
        for v in a.iter() {
            min = min.min(*v);
            max = max.max(*v);
        }
        pass.clear();
        if relu {
            pass.extend(a.iter().map(|v| *v > 0.0));
        }
        a.iter_mut().for_each(|v| *v = fake_quant(*v, q));
        *range = Some((min, max));
    }
}

/// The activation ranges an observed pass leaves (indexed as its tape).
pub type RangeSlot = Arc<Mutex<Option<Vec<Option<(f32, f32)>>>>>;

/// Tapes of finished passes, handed to the next ones.
#[derive(Debug, Default)]
pub struct TapePool(Mutex<Vec<Tape>>);

/// Tapes a pool keeps (a TD3 update has at most six passes of one network alive).
const POOL_TAPES: usize = 8;

impl TapePool {
    fn take(&self) -> Tape {
        self.0.lock().ok().and_then(|mut v| v.pop()).unwrap_or_default()
    }

    fn give(&self, t: Tape) {
        if let Ok(mut v) = self.0.lock() {
            if v.len() < POOL_TAPES {
                v.push(t);
            }
        }
    }
}

/// One network pass as a candle node: `(x, θ) → y` ([`CustomOp2`]) or
/// `(s, a, θ) → y` with input rows `[s | a]` ([`CustomOp3`], the critics).
#[derive(Debug)]
pub struct NetOp {
    plan: Arc<Plan>,
    pool: Arc<TapePool>,
    /// Fake quantisation of the activations ([`Plan::forward`]).
    quant: Arc<[Option<QParams>]>,
    /// Where to leave the pass's activation ranges: per tape entry wanted,
    /// its (min, max) before rounding ([`NetOp::observed`]).
    observe: Option<(Arc<[bool]>, RangeSlot)>,
    tape: Mutex<Option<Tape>>,
    /// Width of the first input part (the rest is the second's).
    split: Mutex<usize>,
}

impl NetOp {
    /// A pass of `plan` with tapes from `pool`.
    #[must_use]
    pub fn new(plan: Arc<Plan>, pool: Arc<TapePool>) -> Self {
        Self::quantised(plan, pool, Arc::from(Vec::new()))
    }

    /// A pass that fake-quantises its activations on `quant`'s grids.
    #[must_use]
    pub fn quantised(plan: Arc<Plan>, pool: Arc<TapePool>, quant: Arc<[Option<QParams>]>) -> Self {
        Self { plan, pool, quant, observe: None, tape: Mutex::new(None), split: Mutex::new(0) }
    }

    /// This pass also leaves in `slot` the range of every tape entry
    /// `wanted` marks (before rounding where it rounds it).
    #[must_use]
    pub fn observed(mut self, wanted: Arc<[bool]>, slot: RangeSlot) -> Self {
        self.observe = Some((wanted, slot));
        self
    }

    fn fwd(
        &self,
        parts: &[(&CpuStorage, &Layout)],
        theta: (&CpuStorage, &Layout),
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let theta = contiguous(theta.0, theta.1)?;
        if theta.len() != self.plan.n_params {
            return Err(msg(format!("{} parameters for a network of {}", theta.len(), self.plan.n_params)));
        }
        let batch = parts.first().map_or(0, |(_, l)| l.dims().first().copied().unwrap_or(0));
        let mut slices = Vec::with_capacity(parts.len());
        let mut width = 0;
        for (s, l) in parts {
            if l.dims().first().copied() != Some(batch) {
                return Err(msg(format!("input parts of {:?} and {batch} rows", l.dims())));
            }
            let d = contiguous(s, l)?;
            width += d.len() / batch.max(1);
            slices.push(d);
        }
        if width != self.plan.in_len {
            return Err(msg(format!("input of {width} columns for a network of {}", self.plan.in_len)));
        }
        if let Ok(mut s) = self.split.lock() {
            *s = slices.first().map_or(0, |d| d.len() / batch.max(1));
        }
        let mut tape = self.pool.take();
        let y = self.plan.forward(theta, &slices, batch, &mut tape, &self.quant, threads()).to_vec();
        if let Some((wanted, slot)) = &self.observe {
            let ranges = wanted
                .iter()
                .enumerate()
                .map(|(t, &w)| {
                    w.then(|| tape.ranges().get(t).copied().flatten().or_else(|| tape.act_range(t))).flatten()
                })
                .collect();
            if let Ok(mut s) = slot.lock() {
                *s = Some(ranges);
            }
        }
        if let Ok(mut t) = self.tape.lock() {
            *t = Some(tape);
        }
        Ok((CpuStorage::F32(y), Shape::from((batch, self.plan.out_len()))))
    }

    /// Input-column gradients for the tracked parts and the parameter
    /// gradient if θ is tracked.
    fn bwd_parts(
        &self,
        tracked: &[bool],
        theta: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Vec<Option<Tensor>>, Option<Tensor>)> {
        let split = self.split.lock().map(|s| *s).unwrap_or(0);
        let widths = [split, self.plan.in_len - split];
        let want_theta = theta.track_op();
        // The column range spanning every tracked part.
        let mut cols: Option<Range<usize>> = None;
        let mut at = 0;
        for (&t, &w) in tracked.iter().zip(&widths) {
            if t {
                cols = Some(cols.map_or(at..at + w, |c| c.start..at + w));
            }
            at += w;
        }
        let cols = cols.unwrap_or(0..0);
        let dy = grad.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let (theta_guard, theta_layout) = theta.storage_and_layout();
        let Storage::Cpu(theta_storage) = &*theta_guard else { return Err(msg("parameters not on the CPU".into())) };
        let theta_data = contiguous(theta_storage, theta_layout)?;
        let mut guard = self.tape.lock().map_err(|_| msg("tape lock poisoned".into()))?;
        let tape = guard.as_mut().ok_or_else(|| msg("backward before forward".into()))?;
        if dy.len() != tape.y.len() {
            return Err(msg(format!("output gradient of {} values for {}", dy.len(), tape.y.len())));
        }
        let batch = tape.batch;
        let (dx, dtheta) = self.plan.backward(theta_data, tape, &dy, cols.clone(), want_theta, threads());
        drop(guard);
        let dev = theta.device();
        let mut out = Vec::new();
        let mut at = 0;
        for (&t, &w) in tracked.iter().zip(&widths) {
            if t {
                let lo = at - cols.start;
                let part: Vec<f32> =
                    dx.chunks_exact(cols.len().max(1)).flat_map(|row| row[lo..lo + w].iter().copied()).collect();
                out.push(Some(Tensor::from_vec(part, (batch, w), dev)?));
            } else {
                out.push(None);
            }
            at += w;
        }
        let dtheta = dtheta.map(|d| Tensor::from_vec(d, theta.shape(), dev)).transpose()?;
        Ok((out, dtheta))
    }
}

impl Drop for NetOp {
    fn drop(&mut self) {
        if let Some(t) = self.tape.get_mut().ok().and_then(Option::take) {
            self.pool.give(t);
        }
    }
}

fn msg(s: String) -> candle_core::Error {
    candle_core::Error::Msg(format!("network engine: {s}"))
}

fn contiguous<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => data.get(a..b).ok_or_else(|| msg("layout outside its storage".into())),
        None => Err(msg(format!("non-contiguous input {:?}", l.dims()))),
    }
}

std::thread_local! {
    /// Set while this thread runs one of several passes side by side.
    static SIDE_BY_SIDE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` as one of several passes side by side (the twin critics of
/// `Agent::update`, one thread each): the passes it makes on this thread
/// do not split their work over threads.
pub fn side_by_side<R>(f: impl FnOnce() -> R) -> R {
    let outer = SIDE_BY_SIDE.with(|c| c.replace(true));
    let r = f();
    SIDE_BY_SIDE.with(|c| c.set(outer));
    r
}

/// Whether this thread runs a pass inside [`side_by_side`].
pub(crate) fn in_side_by_side() -> bool {
    SIDE_BY_SIDE.with(std::cell::Cell::get)
}

/// Threads for one pass: candle's setting (RAYON_NUM_THREADS, else the
/// cores), or one inside [`side_by_side`].
pub(crate) fn threads() -> usize {
    if in_side_by_side() {
        1
    } else {
        candle_core::utils::get_num_threads()
    }
}

impl CustomOp2 for NetOp {
    fn name(&self) -> &'static str {
        "hugdrl-net"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.fwd(&[(s1, l1)], (s2, l2))
    }

    fn bwd(
        &self,
        x: &Tensor,
        theta: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (mut dx, dtheta) = self.bwd_parts(&[x.track_op()], theta, grad)?;
        Ok((dx.pop().flatten(), dtheta))
    }
}

impl CustomOp3 for NetOp {
    fn name(&self) -> &'static str {
        "hugdrl-net-pair"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.fwd(&[(s1, l1), (s2, l2)], (s3, l3))
    }

    fn bwd(
        &self,
        s: &Tensor,
        a: &Tensor,
        theta: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (mut d, dtheta) = self.bwd_parts(&[s.track_op(), a.track_op()], theta, grad)?;
        let da = d.pop().flatten();
        let ds = d.pop().flatten();
        Ok((ds, da, dtheta))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_layer_that_does_not_fit_its_input_is_refused() {
        let specs = [LayerSpec::Dense { inputs: 3, outputs: 2, relu: true }];
        let e = Plan::new(&specs, Head::Linear, [4, 1, 1]).expect_err("3 inputs after 4");
        assert!(e.to_string().contains("layer 0"), "{e}");
        let specs = [LayerSpec::Conv { in_channels: 1, out_channels: 2, kernel: 7 }];
        assert!(Plan::new(&specs, Head::Linear, [1, 6, 6]).is_err(), "a 7×7 kernel on 6×6");
    }
}
