//! The action head (format version 2): the last layer's int32 sum
//! dequantised, its tanh in f32.

use super::*;

/// `layers` without its last `drop` layers, then a head on `last`'s first
/// row and bias at `scale`.
fn with_head<'a>(layers: &LayerTable<'a>, drop: usize, last: &'a RandLayer, scale: f32) -> LayerTable<'a> {
    let mut t = LayerTable::new();
    for l in layers.iter().take(layers.len() - drop) {
        t.push(*l).unwrap();
    }
    t.push(Layer::Head { weights: &last.w, bias: i32::from_le_bytes(last.bias[..4].try_into().unwrap()), scale })
        .unwrap();
    t
}

#[test]
fn hand_computed_head() {
    let o = owned();
    let blob = seal(&head_model(&o));
    let p = Policy::<16>::from_bytes(&blob).unwrap();
    assert_eq!((p.input_len(), p.macs()), (2, 2));
    let mut s = Scratch::<16>::new();
    // x = [2.0, 1.0] → q = [3, 1]; x − zp = [4, 2]; acc = 10 + 12 − 4 = 18;
    // z = 18/8 = 2.25; y = tanh(2.25): no rounding to int8 on the way.
    let r = p.infer(&[2.0, 1.0], &mut s).unwrap();
    assert_eq!(r.output_q, 18);
    assert_eq!(r.y.to_bits(), kernels::tanh(2.25).to_bits());
    assert!((r.y - libm::tanhf(2.25)).abs() < 1.5e-7);
    assert_eq!(r.alpha.to_bits(), (0.5 * kernels::tanh(2.25) + 0.5).to_bits());
    assert_eq!(r.angle_deg.to_bits(), ((0.5 - r.alpha) * 270.0).to_bits());
    // x = [−3, 2] → acc = −16, y = tanh(−2).
    let r = p.infer(&[-3.0, 2.0], &mut s).unwrap();
    assert_eq!((r.output_q, r.y.to_bits()), (-16, kernels::tanh(-2.0).to_bits()));
    assert_eq!(p.decide(-16), r);
}

/// Version 1 blobs (a table for the output) still load, and compute what
/// they did; a head in a blob that says version 1 is refused.
#[test]
fn version_1_blobs_load_and_a_head_needs_version_2() {
    let o = owned();
    let mut m = model(&o);
    let v2 = Policy::<16>::from_bytes(&seal(&m)).unwrap().infer(&[2.0, 1.0], &mut Scratch::<16>::new()).unwrap();
    m.format_version = 1;
    let blob = seal(&m);
    let p = Policy::<16>::from_bytes(&blob).unwrap();
    assert_eq!(p.infer(&[2.0, 1.0], &mut Scratch::<16>::new()).unwrap(), v2);
    assert_eq!(v2.output_q, 5);
    let mut m = head_model(&o);
    m.format_version = 1;
    let e = Policy::<16>::from_bytes(&seal(&m)).unwrap_err();
    assert_eq!(std::format!("{e}"), "weight blob: layer 0: Head must be the last layer of a version 2 blob");
    m.format_version = 0;
    let e = Policy::<16>::from_bytes(&seal(&m)).unwrap_err();
    assert_eq!(std::format!("{e}"), "weight blob: format version 0, this reader supports 1 to 2");
}

#[test]
fn head_checks_name_the_problem() {
    let o = owned();
    let check = |layers: LayerTable<'_>, want: &str| {
        let mut m = head_model(&o);
        m.layers = layers;
        let e = Policy::<16>::from_bytes(&seal(&m)).unwrap_err();
        assert_eq!(std::format!("{e}"), want);
    };
    let head = |weights, scale| Layer::Head { weights, bias: 10, scale };
    let one = |l| {
        let mut t = LayerTable::new();
        t.push(l).unwrap();
        t
    };
    // One weight for two inputs: the input does not match.
    check(
        one(head(&o.w[..1], 0.125)),
        "weight blob: layer 0: Head input does not match the previous output (flatten first)",
    );
    check(one(head(&o.w, 0.0)), "weight blob: layer 0: scale must be finite and > 0");
    check(one(head(&o.w, f32::NAN)), "weight blob: layer 0: scale must be finite and > 0");
    let mut t = one(head(&o.w, 0.125));
    t.push(Layer::Flatten).unwrap();
    check(t, "weight blob: layer 0: Head must be the last layer of a version 2 blob");
    let mut t = one(Layer::Flatten);
    t.push(Layer::Head { weights: &[1, 2, 3], bias: 0, scale: 1.0 }).unwrap();
    check(t, "weight blob: layer 1: Head input does not match the previous output (flatten first)");
}

/// Prepared, blocked and reference plans give the same head sum and the
/// same f32 action bit for bit, on MLPs (prepared) and a CNN (blocked).
#[test]
fn every_plan_computes_the_same_head() {
    let mut next = xorshift32(0x1b87_3593_u32);
    let shapes: [&[usize]; 5] = [&[27, 64, 64, 1], &[2, 3, 1], &[5, 7, 1], &[33, 17, 1], &[12, 9, 4, 1]];
    for widths in shapes {
        let (layers, off, sc, table) = dense_net(&mut next, widths, true);
        let m = dense_model(widths, &layers, &off, &sc, &table, -128);
        let fan_in = widths[widths.len() - 2] as f32;
        let mut m2 = m;
        m2.layers = with_head(&m.layers, 2, layers.last().unwrap(), 3.0 / (fan_in.sqrt() * 80.0 * 74.0));
        let blob = seal(&m2);
        let p = Policy::<16_384>::from_bytes(&blob).unwrap();
        let (mut s1, mut s2) = (Scratch::<16_384>::new(), Scratch::<16_384>::new());
        let mut prep = p.prepare(&mut s2);
        assert!(prep.is_prepared(), "{widths:?}");
        let mut distinct = std::collections::BTreeSet::new();
        let mut saturated = 0;
        for _ in 0..400 {
            let x: Vec<f32> =
                (0..widths[0]).map(|i| ((next() % 4001) as f32 / 1000.0 - 2.0) * 3.0 + i as f32 * 0.1).collect();
            let want = p.infer_with(&x, &mut s1, Kernel::Portable).unwrap();
            assert_eq!(p.infer_with(&x, &mut s1, Kernel::Dsp).unwrap(), want, "{widths:?}");
            assert_eq!(prep.infer_with(&x, Kernel::Dsp).unwrap(), want, "{widths:?}");
            distinct.insert(want.alpha.to_bits());
            saturated += usize::from(want.y.abs() > 0.999);
        }
        // Finer than 256 levels, and not stuck at the ends.
        assert!(distinct.len() > 256 || widths[0] <= 5, "{widths:?}: {} distinct actions", distinct.len());
        assert!(saturated < 200, "{widths:?}: {saturated} of 400 saturated");
    }
    // A convolution, then dense, then the head: the blocked plan.
    let c = rand_layer(&mut next, 4 * 9, 4, 3000, 60.0);
    let d = rand_layer(&mut next, 144 * 5, 5, 3000, 150.0);
    let h = rand_layer(&mut next, 5, 1, 3000, 150.0);
    let mut layers = LayerTable::new();
    layers.push(conv_of(&c, 4, 3, -128)).unwrap();
    layers.push(Layer::MaxPool2d { size: 2 }).unwrap();
    layers.push(Layer::Flatten).unwrap();
    layers.push(dense_of(&d, 144, 5, -128, true)).unwrap();
    let layers = with_head(&layers, 0, &h, 0.002);
    let blob = seal(&image_model([1, 14, 14], layers, 4));
    let p = Policy::<1024>::from_bytes(&blob).unwrap();
    let mut s = Scratch::<1024>::new();
    assert!(!p.prepare(&mut Scratch::<1024>::new()).is_prepared());
    let mut distinct = std::collections::BTreeSet::new();
    for _ in 0..300 {
        let x: Vec<f32> = (0..196).map(|_| (next() % 1000) as f32 / 1000.0).collect();
        let a = p.infer_with(&x, &mut s, Kernel::Portable).unwrap();
        assert_eq!(p.infer_with(&x, &mut s, Kernel::Dsp).unwrap(), a);
        distinct.insert(a.output_q);
    }
    assert!(distinct.len() > 50, "head sums barely vary: {}", distinct.len());
}

/// The head's tanh against libm's on every f32 in ±10 spaced 2^-13 apart
/// and on the small values near 0: within 1.5e-7, odd, monotonic, within
/// 6e-8 of ±1 at the ends.
#[test]
fn the_head_s_tanh_is_within_1_5e_7_of_libm_s() {
    let mut worst = (0.0_f32, 0.0_f32);
    let mut prev = -1.0_f32;
    let mut z = -10.0_f32;
    while z <= 10.0 {
        let t = kernels::tanh(z);
        let err = (t - libm::tanhf(z)).abs();
        if err > worst.1 {
            worst = (z, err);
        }
        assert!(t >= prev, "not monotonic at {z}: {t} < {prev}");
        assert_eq!(kernels::tanh(-z).to_bits(), (-t).to_bits(), "not odd at {z}");
        prev = t;
        z += 1.0 / 8192.0;
    }
    for k in 0..200 {
        let z = 1e-9_f32 * 1.1_f32.powi(k);
        assert!((kernels::tanh(z) - libm::tanhf(z)).abs() < 1.5e-7, "{z}");
    }
    std::println!("largest error {:.3e} at {}", worst.1, worst.0);
    assert!(worst.1 < 1.5e-7, "{worst:?}");
    assert_eq!(kernels::tanh(0.0), 0.0);
    assert!((kernels::tanh(50.0) - 1.0).abs() < 6e-8 && (kernels::tanh(-50.0) + 1.0).abs() < 6e-8);
}
