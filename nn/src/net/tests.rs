//! The networks' passes against hand computation, candle's autograd and
//! the export; Adam and Polyak averaging.

use super::*;
use crate::spec::{mlp_specs, paper_cnn_specs};
use hugdrl_policy::quantize::qparams;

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
    for (specs, shape, kind) in
        [(mlp_specs(27, &[64, 64], 1), [27, 1, 1], ModelKind::Mlp), (paper_cnn_specs(), [1, 45, 80], ModelKind::Cnn)]
    {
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

/// With int8 weights on, a pass computes what the same net with its
/// weights replaced by their grid values computes, bit for bit, and the
/// gradient reaching θ is that net's (straight through); the grid is
/// the export's (every exported weight s·k, k ∈ −127..=127, s the
/// channel's max|w|/127); `params` keeps the unrounded weights.
#[test]
fn int8_weights_compute_on_the_export_grid_with_straight_through_gradients() {
    let dev = Device::Cpu;
    let mut rng = Rng::seed_from_u64(5);
    for (specs, shape, kind) in
        [(mlp_specs(27, &[64, 64], 1), [27, 1, 1], ModelKind::Mlp), (paper_cnn_specs(), [1, 45, 80], ModelKind::Cnn)]
    {
        let mut qat = Net::new(&specs, Head::Alpha, shape, &mut rng, &dev).expect("net");
        let raw = qat.params();
        qat.set_int8_weights(true).expect("int8");
        assert!(qat.int8_weights());
        assert_eq!(qat.params(), raw, "the unrounded weights stay");
        let f = qat.to_float_net(kind, (&[], &[]));
        for layer in &f.layers {
            let (hugdrl_policy::FloatLayer::Dense { weights, .. } | hugdrl_policy::FloatLayer::Conv2d { weights, .. }) =
                layer
            else {
                continue;
            };
            let out = match layer {
                hugdrl_policy::FloatLayer::Dense { out_features, .. } => *out_features,
                hugdrl_policy::FloatLayer::Conv2d { out_channels, .. } => *out_channels,
                _ => unreachable!(),
            };
            let scales = hugdrl_policy::gptq::channel_scales(weights, out);
            let per = weights.len() / out;
            for (k, &w) in weights.iter().enumerate() {
                let q = w / scales[k / per];
                assert!((q - q.round()).abs() < 1e-3 && q.abs() <= 127.001, "{kind:?}: {w} is not on the grid");
            }
        }
        // The same net with the grid values as its weights, in float.
        let mut plain = qat.duplicate().expect("dup");
        plain.set_int8_weights(false).expect("float");
        let grid: Vec<Vec<f32>> = {
            let e = qat.effective();
            qat.ranges.iter().map(|(r, _)| e[r.clone()].to_vec()).collect()
        };
        assert_ne!(grid, raw);
        plain.set_params(grid).expect("set");
        let n: usize = shape.iter().product();
        let dims: Vec<usize> = if kind == ModelKind::Cnn { vec![4, 1, 45, 80] } else { vec![4, n] };
        let x: Vec<f32> = (0..4 * n).map(|_| rng.uniform() as f32).collect();
        let x = Tensor::from_slice(&x, dims.as_slice(), &dev).expect("x");
        let (yq, yp) = (qat.forward(&x).expect("q"), plain.forward(&x).expect("p"));
        assert_eq!(vec_of(&yq), vec_of(&yp), "{kind:?}: the pass");
        assert_eq!(vec_of(&qat.forward_frozen(&x).expect("q")), vec_of(&yp), "{kind:?}: the frozen pass");
        let (gq, gp) =
            (yq.sum_all().expect("s").backward().expect("b"), yp.sum_all().expect("s").backward().expect("b"));
        let (gq, gp) = (gq.get(qat.theta.as_tensor()).expect("gq"), gp.get(plain.theta.as_tensor()).expect("gp"));
        assert_eq!(vec_of(gq), vec_of(gp), "{kind:?}: the gradient");
    }
}

/// Relative closeness of two vectors (max |a − b| over max |b|).
fn close(what: &str, a: &[f32], b: &[f32], tol: f32) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let scale = b.iter().fold(1e-6_f32, |m, v| m.max(v.abs()));
    let err = a.iter().zip(b).fold(0.0_f32, |m, (x, y)| m.max((x - y).abs()));
    assert!(err <= tol * scale, "{what}: max error {err} at scale {scale}");
}

fn vec_of(t: &Tensor) -> Vec<f32> {
    t.flatten_all().expect("flat").to_vec1::<f32>().expect("vec")
}

/// The engine's pass and candle's own ops give the same outputs and the
/// same gradients (parameters and tracked inputs), and the engine
/// computes no parameter gradient for a frozen network.
#[test]
fn the_engine_matches_candles_autograd() {
    let dev = Device::Cpu;
    let mut rng = Rng::seed_from_u64(11);
    let cases: [(Vec<LayerSpec>, Head, [usize; 3], usize); 3] = [
        (mlp_specs(27, &[64, 64], 1), Head::Alpha, [27, 1, 1], 0),
        (mlp_specs(28, &[256, 256], 1), Head::Linear, [28, 1, 1], 1),
        (paper_cnn_specs(), Head::Alpha, [1, 45, 80], 0),
    ];
    for (specs, head, shape, pair) in cases {
        let net = Net::new(&specs, head, shape, &mut rng, &dev).expect("net");
        let batch = 5;
        let n: usize = shape.iter().product::<usize>() - pair;
        let xs: Vec<f32> = (0..batch * n).map(|_| rng.uniform() as f32).collect();
        let dims: Vec<usize> = if shape[1] > 1 { vec![batch, 1, shape[1], shape[2]] } else { vec![batch, n] };
        // The input as a tracked variable, so that its gradient is compared too.
        let x = Var::from_slice(&xs, dims.as_slice(), &dev).expect("x");
        let a = Var::from_slice(&(0..batch).map(|_| rng.uniform() as f32).collect::<Vec<_>>(), (batch, 1), &dev)
            .expect("a");
        let r = Tensor::from_slice(&(0..batch).map(|_| rng.normal() as f32).collect::<Vec<_>>(), (batch, 1), &dev)
            .expect("r");
        let parts: Vec<&Tensor> = if pair == 1 { vec![x.as_tensor(), a.as_tensor()] } else { vec![x.as_tensor()] };
        let theta = net.theta.as_tensor().clone();
        let y_ref = net.candle_forward(&parts, &theta).expect("candle");
        let y = net.forward_with(&parts, false).expect("engine");
        close("output", &vec_of(&y), &vec_of(&y_ref), 1e-5);
        // L = Σ r·y: dL/dy = r, every gradient of the pass is exercised.
        let g_ref = (y_ref * &r).expect("mul").sum_all().expect("sum").backward().expect("bwd");
        let g = (y * &r).expect("mul").sum_all().expect("sum").backward().expect("bwd");
        let get = |g: &candle_core::backprop::GradStore, t: &Tensor| vec_of(g.get(t).expect("a gradient"));
        let (dt, dt_ref) = (get(&g, &theta), get(&g_ref, &theta));
        for (i, (r, _)) in net.ranges.iter().enumerate() {
            close(&format!("dθ {head:?} {shape:?} tensor {i}"), &dt[r.clone()], &dt_ref[r.clone()], 1e-4);
        }
        close("dx", &get(&g, x.as_tensor()), &get(&g_ref, x.as_tensor()), 1e-4);
        if pair == 1 {
            close("da", &get(&g, a.as_tensor()), &get(&g_ref, a.as_tensor()), 1e-4);
            // Frozen, with only the action tracked: the action's gradient alone.
            let s = Tensor::from_slice(&xs, (batch, n), &dev).expect("s");
            let y = net.forward_pair(&s, a.as_tensor(), true).expect("frozen");
            let g = (y * &r).expect("mul").sum_all().expect("sum").backward().expect("bwd");
            assert!(g.get(&theta).is_none(), "a frozen pass has no parameter gradient");
            close("da (frozen)", &get(&g, a.as_tensor()), &get(&g_ref, a.as_tensor()), 1e-4);
        }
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

/// With int8 activations on, the first observed batch sets the ranges of
/// the input and every hidden layer's output (not the output layer's),
/// the next one moves them by 1 − ACT_RANGE_DECAY; the engine's pass then
/// equals the export's float net with those activations fake-quantised,
/// and candle's ops give the same outputs and gradients (straight through
/// the rounding and the clipping of a batch three times wider than the
/// ranges; a ReLU's where its output was positive before rounding).
#[test]
fn int8_activations_round_on_learned_ranges_with_straight_through_gradients() {
    let dev = Device::Cpu;
    let mut rng = Rng::seed_from_u64(17);
    for (specs, shape, kind) in
        [(mlp_specs(27, &[64, 64], 1), [27, 1, 1], ModelKind::Mlp), (paper_cnn_specs(), [1, 45, 80], ModelKind::Cnn)]
    {
        let mut net = Net::new(&specs, Head::Alpha, shape, &mut rng, &dev).expect("net");
        net.set_int8_weights(true).expect("int8");
        net.set_int8_activations(true);
        assert!(net.act_ranges().is_empty(), "nothing learned before a batch");
        let batch = 6;
        let n: usize = shape.iter().product();
        let dims: Vec<usize> = if kind == ModelKind::Cnn { vec![batch, 1, 45, 80] } else { vec![batch, n] };
        let sample = |rng: &mut Rng, k: f32| -> Tensor {
            let xs: Vec<f32> = (0..batch * n).map(|_| k * (rng.uniform() as f32 - 0.3)).collect();
            Tensor::from_slice(&xs, dims.as_slice(), &dev).expect("x")
        };
        let x0 = sample(&mut rng, 1.0);
        net.forward_observed(&x0).expect("observed pass");
        net.fold_observed();
        let first = net.act_ranges();
        let want: Vec<bool> = net.quantised_activations();
        assert_eq!(first.len(), specs.len() + 1);
        for (k, (r, w)) in first.iter().zip(&want).enumerate() {
            assert_eq!(r.is_some(), *w, "{kind:?}: activation {k}");
        }
        assert!(first.last().expect("last").is_none() && first[0].is_some());
        let x1 = sample(&mut rng, 3.0);
        let mut plain = net.duplicate().expect("dup");
        plain.set_int8_activations(false);
        net.forward_observed(&x1).expect("observed pass");
        net.fold_observed();
        // x1's pass on the first grids, before rounding: the input's range is x1's own.
        let (lo, hi) = vec_of(&x1).iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let (r0, r1) = (first[0].expect("input"), net.act_ranges()[0].expect("input"));
        let d = 1.0 - ACT_RANGE_DECAY;
        assert!((r1.0 - (r0.0 + d * (lo - r0.0))).abs() < 1e-6 && (r1.1 - (r0.1 + d * (hi - r0.1))).abs() < 1e-6);

        // The export's float net (which rounds on its trained ranges), and
        // the same net without them with the grids applied by hand: the
        // engine's values.
        let f = net.to_float_net(kind, (&[], &[]));
        assert_eq!(f.act_ranges, net.act_ranges());
        let bare = FloatNet { act_ranges: Vec::new(), ..f.clone() };
        let grids: Vec<Option<firmware_core::policy::format::QParams>> =
            f.act_ranges.iter().map(|r| r.map(|(lo, hi)| qparams(lo, hi))).collect();
        let x = sample(&mut rng, 3.0);
        let rows = vec_of(&x);
        let y = vec_of(&net.forward(&x).expect("fwd"));
        let mut clipped = 0;
        for (r, row) in rows.chunks_exact(n).enumerate() {
            // (One channel: the CNN's CHW and HWC inputs agree.)
            let a = bare.forward_hooked(row, &mut |k, a| {
                if let Some(Some(q)) = grids.get(k) {
                    let zp = f32::from(q.zero_point);
                    clipped +=
                        a.iter().filter(|v| **v < q.scale * (-128.0 - zp) || **v > q.scale * (127.0 - zp)).count();
                    a.iter_mut().for_each(|v| *v = hugdrl_policy::quantize::fake_quant(*v, *q));
                }
            });
            // (The float net ends in its tanh.)
            let alpha = 0.5 + 0.5 * a;
            assert!((alpha - y[r]).abs() < 1e-5, "{kind:?} row {r}: by hand {alpha} vs engine {}", y[r]);
            assert_eq!(f.alpha(row), alpha.clamp(0.0, 1.0), "{kind:?} row {r}: the float net rounds as trained");
        }
        assert!(clipped > 0, "{kind:?}: the wide batch leaves some grid");
        assert_ne!(y, vec_of(&plain.forward(&x).expect("float")), "{kind:?}: the rounding shows");

        // candle's ops: the same outputs and gradients.
        // (The weights on their grid, the gradient θ's: as forward_with.)
        let theta = net.theta.as_tensor().clone();
        let on_grid = net.grid.as_ref().expect("grid") + (&theta - theta.detach()).expect("sub");
        let y_ref = net.candle_forward(&[&x], &on_grid.expect("add")).expect("candle");
        let y = net.forward_with(&[&x], false).expect("engine");
        close("output", &vec_of(&y), &vec_of(&y_ref), 1e-5);
        let (g, g_ref) =
            (y.sum_all().expect("s").backward().expect("b"), y_ref.sum_all().expect("s").backward().expect("b"));
        let (dt, dt_ref) = (vec_of(g.get(&theta).expect("g")), vec_of(g_ref.get(&theta).expect("g")));
        // Rounded convolution outputs tie within a pooling window, where
        // candle's max sends the gradient to every tied maximum and the
        // engine to the first: the CNN's convolutions are left out.
        let first = if kind == ModelKind::Cnn { 4 } else { 0 };
        for (i, (r, _)) in net.ranges.iter().enumerate().skip(first) {
            close(&format!("{kind:?}: dθ tensor {i}"), &dt[r.clone()], &dt_ref[r.clone()], 1e-4);
        }
    }
}
