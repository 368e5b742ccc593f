use super::format::*;
use super::*;
use std::{vec, vec::Vec};

mod head;

/// Marsaglia's 32-bit xorshift from `seed` (not 0): the tests' inputs.
fn xorshift32(mut rng: u32) -> impl FnMut() -> u32 {
    move || {
        rng ^= rng << 13;
        rng ^= rng >> 17;
        rng ^= rng << 5;
        rng
    }
}

fn le32(v: &[i32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn seal(model: &Model<'_>) -> Vec<u8> {
    let mut b = postcard::to_allocvec(model).unwrap();
    let crc = crate::crc::crc32(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    b
}

struct Owned {
    w: Vec<u8>,
    bias: Vec<u8>,
    mult: Vec<u8>,
    shift: Vec<u8>,
    table: Vec<u8>,
}

/// A 2 → 1 dense layer then a tanh-like table, with hand-computable numbers:
/// input scale 0.5, zp −1; weights [3, −2]; bias 10; M = 0.25 → (2^30, −1);
/// output zp 5.
fn owned() -> Owned {
    let (m, s) = quant::quantize_multiplier(0.25);
    Owned {
        w: vec![3_i8 as u8, (-2_i8) as u8],
        bias: le32(&[10]),
        mult: le32(&[m]),
        shift: vec![s as u8],
        table: (0..256).map(|i| ((i - 128) / 2) as i8 as u8).collect(),
    }
}

fn model(o: &Owned) -> Model<'_> {
    let mut layers = LayerTable::new();
    layers
        .push(Layer::Dense {
            in_features: 2,
            out_features: 1,
            weights: &o.w,
            bias: &o.bias,
            multiplier: &o.mult,
            shift: &o.shift,
            output: QParams { scale: 0.1, zero_point: 5 },
            relu: false,
        })
        .unwrap();
    layers
        .push(Layer::Lut {
            table: &o.table,
            output: QParams { scale: 1.0 / 64.0, zero_point: 0 },
            function: LutFunction::Tanh,
        })
        .unwrap();
    Model {
        magic: MAGIC,
        format_version: FORMAT_VERSION,
        kind: ModelKind::Mlp,
        provenance: Provenance { algorithm: "test", seed: 7, steps: 100, weights_id: 42 },
        input: InputSpec {
            shape: [2, 1, 1],
            layout_id: 1,
            norm_offset: &[],
            norm_scale: &[],
            quant: QParams { scale: 0.5, zero_point: -1 },
        },
        layers,
        action: ActionMap { alpha_scale: 0.5, alpha_offset: 0.5, handwheel_range_deg: 135.0 },
    }
}

/// [`model`]'s 2 → 1 network with its Dense + Lut replaced by a head on
/// the same weights and bias, scale 1/8.
fn head_model(o: &Owned) -> Model<'_> {
    let mut m = model(o);
    let mut layers = LayerTable::new();
    layers.push(Layer::Head { weights: &o.w, bias: 10, scale: 0.125 }).unwrap();
    m.layers = layers;
    m
}

#[test]
fn the_output_is_dequantised_with_the_last_requantising_layer_s_params() {
    // Dense then Flatten: Flatten keeps the Dense output's QParams (0.1,
    // 5), which the output uses, not the input's (0.5, −1).
    let o = owned();
    let mut m = model(&o);
    let mut layers = LayerTable::new();
    layers.push(m.layers.iter().next().copied().unwrap()).unwrap();
    layers.push(Layer::Flatten).unwrap();
    m.layers = layers;
    let blob = seal(&m);
    let p = Policy::<16>::from_bytes(&blob).unwrap();
    let r = p.infer(&[2.0, 1.0], &mut Scratch::<16>::new()).unwrap();
    // q = 10 as in `hand_computed_dense_and_lut`; y = 0.1·(10 − 5).
    assert_eq!(r.output_q, 10);
    assert!((r.y - 0.5).abs() < 1e-7, "{}", r.y);
}

#[test]
fn hand_computed_dense_and_lut() {
    let o = owned();
    let blob = seal(&model(&o));
    let p = Policy::<16>::from_bytes(&blob).unwrap();
    assert_eq!((p.input_len(), p.macs(), p.provenance().weights_id), (2, 2, 42));
    let mut s = Scratch::<16>::new();
    // x = [2.0, 1.0] → q = round(x/0.5) − 1 = [3, 1]; x − zp = [4, 2];
    // acc = 10 + 3·4 − 2·2 = 18; 18·0.25 = 4.5 → 5 (half away from zero);
    // + zp 5 = 10; table[10 + 128] = (10)/2 = 5; y = 5/64.
    let r = p.infer(&[2.0, 1.0], &mut s).unwrap();
    assert_eq!(r.output_q, 5);
    assert!((r.y - 5.0 / 64.0).abs() < 1e-7);
    assert!((r.alpha - (0.5 + 0.5 * 5.0 / 64.0)).abs() < 1e-7);
    assert!((r.angle_deg - (0.5 - r.alpha) * 270.0).abs() < 1e-4);
    // Negative accumulator: x = [−3, 2] → q = [−7, 3]; x − zp = [−6, 4];
    // acc = 10 − 18 − 8 = −16; ·0.25 = −4; + 5 = 1; table[129] = 0.
    assert_eq!(p.infer(&[-3.0, 2.0], &mut s).unwrap().output_q, 0);
    // Saturation: huge inputs clamp to ±128/127 before the layer.
    assert!(p.infer(&[1e30, -1e30], &mut s).is_ok());
    assert_eq!(p.infer(&[f32::NAN, 0.0], &mut s), Err(InputError::NonFinite { index: 0 }));
    assert_eq!(p.infer(&[0.0], &mut s), Err(InputError::Length { expected: 2, found: 1 }));
}

/// `layer` and `decide` give another library what it needs: the layers,
/// each input's shape and zero point, and the action mapping; run with the
/// reference kernels they make the same decision as `infer`.
#[test]
fn layer_by_layer_through_the_accessors_equals_infer() {
    let o = owned();
    let blob = seal(&model(&o));
    let p = Policy::<16>::from_bytes(&blob).unwrap();
    let mut s = Scratch::<16>::new();
    for x in [[2.0, 1.0], [-3.0, 2.0], [0.25, -0.75]] {
        let mut t = [0_i8; 2];
        p.quantize_input(&x, &mut t).unwrap();
        let mut v = t.to_vec();
        let mut k = 0;
        while let Some((layer, shape, zp)) = p.layer(k) {
            assert_eq!(shape.len(), v.len());
            v = match layer {
                Layer::Dense { in_features, out_features, weights, bias, multiplier, shift, output, relu } => {
                    let mut y = vec![0; usize::from(out_features)];
                    let rq = Requant { bias, multiplier, shift, out_zp: output.zero_point, relu };
                    kernels::dense(&v, zp, usize::from(in_features), weights, &rq, &mut y);
                    y
                }
                Layer::Lut { table, .. } => {
                    let mut y = vec![0; v.len()];
                    kernels::lut(&v, table, &mut y);
                    y
                }
                other => panic!("not in this model: {other:?}"),
            };
            k += 1;
        }
        assert_eq!((k, p.layer(k)), (2, None));
        assert_eq!(p.decide(i32::from(v[0])), p.infer(&x, &mut s).unwrap(), "{x:?}");
    }
}

#[test]
fn every_corruption_is_refused_with_a_typed_error() {
    let o = owned();
    let blob = seal(&model(&o));
    assert!(matches!(Policy::<16>::from_bytes(&blob[..5]), Err(BlobError::TooShort(5))));
    for i in 0..blob.len() {
        for bit in 0..8 {
            let mut b = blob.clone();
            b[i] ^= 1 << bit;
            assert!(Policy::<16>::from_bytes(&b).is_err(), "flip of byte {i} bit {bit} accepted");
        }
        assert!(Policy::<16>::from_bytes(&blob[..i]).is_err(), "truncation to {i} accepted");
    }
    assert!(matches!(Policy::<1>::from_bytes(&blob), Err(BlobError::Scratch { needed: 2, capacity: 1 })));
}

#[test]
fn semantic_checks_name_the_problem() {
    let o = owned();
    let mut m = model(&o);
    m.magic = *b"XXXX";
    assert!(matches!(Policy::<16>::from_bytes(&seal(&m)), Err(BlobError::Magic(_))));
    let mut m = model(&o);
    m.format_version = 9;
    assert!(matches!(Policy::<16>::from_bytes(&seal(&m)), Err(BlobError::Version { found: 9 })));
    let mut m = model(&o);
    m.input.shape = [3, 1, 1];
    assert!(matches!(Policy::<16>::from_bytes(&seal(&m)), Err(BlobError::Layer { index: 0, .. })));
    let bad_mult = le32(&[12345]);
    let mut m = model(&o);
    let mut layers = LayerTable::new();
    if let Some(Layer::Dense { in_features, out_features, weights, bias, shift, output, relu, .. }) =
        m.layers.iter().next().copied()
    {
        layers
            .push(Layer::Dense { in_features, out_features, weights, bias, multiplier: &bad_mult, shift, output, relu })
            .unwrap();
    }
    m.layers = layers;
    let e = Policy::<16>::from_bytes(&seal(&m)).unwrap_err();
    assert_eq!(std::format!("{e}"), "weight blob: layer 0: multiplier outside [2^30, 2^31) or shift outside -31..=30");
}

/// A CNN on a one-channel image of `shape` in [0, 1] (scale 1/255, zp −128).
fn image_model(shape: [u16; 3], layers: LayerTable<'_>, weights_id: u32) -> Model<'_> {
    Model {
        magic: MAGIC,
        format_version: FORMAT_VERSION,
        kind: ModelKind::Cnn,
        provenance: Provenance { algorithm: "test", seed: 0, steps: 0, weights_id },
        input: InputSpec {
            shape,
            layout_id: 0,
            norm_offset: &[],
            norm_scale: &[],
            quant: QParams { scale: 1.0 / 255.0, zero_point: -128 },
        },
        layers,
        action: ActionMap { alpha_scale: 0.5, alpha_offset: 0.5, handwheel_range_deg: 135.0 },
    }
}

#[test]
#[allow(clippy::needless_range_loop)] // the reference spells its indices out
fn conv_and_pool_match_a_naive_reference() {
    // 1×6×6 input → conv 2@3×3 → 4×4×2 → pool 2 → 2×2×2 → flatten → dense 8→1.
    let mut next = xorshift32(0x1234_5678_u32);
    let cw: Vec<u8> = (0..2 * 9).map(|_| (next() % 255) as u8).collect();
    let (m1, s1) = quant::quantize_multiplier(0.003);
    let (m2, s2) = quant::quantize_multiplier(0.01);
    let cb = le32(&[100, -50]);
    let cm = le32(&[m1, m1]);
    let cs = vec![s1 as u8; 2];
    let dw: Vec<u8> = (0..8).map(|_| (next() % 255) as u8).collect();
    let db = le32(&[7]);
    let dm = le32(&[m2]);
    let ds = vec![s2 as u8];
    let mut layers = LayerTable::new();
    layers
        .push(Layer::Conv2d {
            out_channels: 2,
            kernel: 3,
            weights: &cw,
            bias: &cb,
            multiplier: &cm,
            shift: &cs,
            output: QParams { scale: 0.05, zero_point: -128 },
            relu: true,
        })
        .unwrap();
    layers.push(Layer::MaxPool2d { size: 2 }).unwrap();
    layers.push(Layer::Flatten).unwrap();
    layers
        .push(Layer::Dense {
            in_features: 8,
            out_features: 1,
            weights: &dw,
            bias: &db,
            multiplier: &dm,
            shift: &ds,
            output: QParams { scale: 0.02, zero_point: 3 },
            relu: false,
        })
        .unwrap();
    let m = image_model([1, 6, 6], layers, 1);
    let blob = seal(&m);
    let p = Policy::<72>::from_bytes(&blob).unwrap();
    assert_eq!(p.macs(), 4 * 4 * 2 * 9 + 8);
    let mut s = Scratch::<72>::new();
    for _ in 0..200 {
        let x: Vec<i8> = (0..36).map(|_| (next() % 256) as u8 as i8).collect();
        let got = p.infer_quantized(&x, &mut s).output_q;
        // Naive reference with explicit indices and i64 arithmetic.
        let mbqm = |acc: i64, m: i32, sh: i8| quant::multiply_by_quantized_multiplier(acc as i32, m, sh) as i64;
        let mut conv = [[[0_i64; 2]; 4]; 4];
        for oy in 0..4 {
            for ox in 0..4 {
                for oc in 0..2 {
                    let mut acc = [100_i64, -50][oc];
                    for ky in 0..3 {
                        for kx in 0..3 {
                            let w = cw[oc * 9 + ky * 3 + kx] as i8 as i64;
                            acc += w * (x[(oy + ky) * 6 + ox + kx] as i64 + 128);
                        }
                    }
                    conv[oy][ox][oc] = (mbqm(acc, m1, s1) - 128).clamp(-128, 127);
                }
            }
        }
        let mut flat = Vec::new();
        for py in 0..2 {
            for px in 0..2 {
                for c in 0..2 {
                    let v = (0..2)
                        .flat_map(|dy| (0..2).map(move |dx| (dy, dx)))
                        .map(|(dy, dx)| conv[py * 2 + dy][px * 2 + dx][c])
                        .max()
                        .unwrap();
                    flat.push(v);
                }
            }
        }
        let acc: i64 = 7 + flat.iter().zip(&dw).map(|(v, w)| (*w as i8 as i64) * (v + 128)).sum::<i64>();
        let want = (mbqm(acc, m2, s2) + 3).clamp(-128, 127);
        assert_eq!(i64::from(got), want);
    }
}

/// The blob `docs/weights.md` shows (a valid one for other modules' tests).
pub(crate) fn example_blob() -> Vec<u8> {
    seal(&head_model(&owned()))
}

/// `docs/weights.md` shows this blob byte for byte; keep them equal.
#[test]
fn documented_example_blob() {
    let blob = example_blob();
    let hex: std::string::String = blob.iter().map(|b| std::format!("{b:02x}")).collect::<Vec<_>>().join(" ");
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/weights.md")).unwrap();
    let start = doc.find("<!-- example-blob:start -->").unwrap();
    let end = doc.find("<!-- example-blob:end -->").unwrap();
    let shown: std::string::String =
        doc[start..end].lines().filter(|l| l.starts_with("    ")).map(|l| l.trim()).collect::<Vec<_>>().join(" ");
    assert_eq!(shown, hex, "docs/weights.md example differs from the encoder");
}

/// The blocked dense layer against the reference kernel at every input
/// length around the group size (a partial last group of 1–3 values, the
/// lone output's direct kernel), output counts that leave 0–3 rows past the
/// blocks of four, real multipliers above 1 (shift > 0) and below, and work
/// areas from the reference fallback through runs of four sums to one run.
#[test]
fn blocked_dense_matches_the_reference_at_every_shape() {
    let mut next = xorshift32(0x2545_f491_u32);
    let mut positive_shifts = 0;
    for n in (1_usize..=21).chain([27, 64, 129]) {
        for out in [1_usize, 2, 3, 4, 5, 7, 9, 64] {
            for (gain, zp, relu) in [(60.0, -128_i8, true), (200.0, 5, false), (3.0e5, 127, true)] {
                let l = rand_layer(&mut next, n * out, out, 3000, gain);
                positive_shifts += l.shift.iter().filter(|&&s| (s as i8) > 0).count();
                let rq = kernels::Requant { bias: &l.bias, multiplier: &l.mult, shift: &l.shift, out_zp: -7, relu };
                let x: Vec<i8> = (0..n).map(|_| next() as u8 as i8).collect();
                let mut want = vec![0_i8; out];
                kernels::dense(&x, zp, n, &l.w, &rq, &mut want);
                let ext = simd::Extended::words_for(n);
                for work_words in [ext + 3, ext + 4, ext + 5, ext + 8, fast::WORK_WORDS] {
                    let mut work = vec![0_u32; work_words];
                    let mut got = vec![0_i8; out];
                    fast::dense(&x, zp, n, &l.w, &rq, &mut work, &mut got);
                    assert_eq!(got, want, "n {n} out {out} gain {gain} zp {zp} work {work_words}");
                }
            }
        }
    }
    assert!(positive_shifts > 100, "{positive_shifts} channels with shift > 0");
}

/// Owned arrays of one random layer.
struct RandLayer {
    w: Vec<u8>,
    bias: Vec<u8>,
    mult: Vec<u8>,
    shift: Vec<u8>,
}

fn rand_layer(next: &mut impl FnMut() -> u32, weights: usize, out: usize, bias_range: i32, gain: f64) -> RandLayer {
    let mut bias = Vec::new();
    let mut mult = Vec::new();
    let mut shift = Vec::new();
    for _ in 0..out {
        let b = (i64::from(next()) % (2 * i64::from(bias_range) + 1) - i64::from(bias_range)) as i32;
        bias.push(b);
        // Outputs of about ±gain for accumulators of about ±80·√fan-in·74.
        let fan_in = (weights / out) as f64;
        let real = (0.5 + f64::from(next() % 1000) / 1000.0) * gain / (fan_in.sqrt() * 80.0 * 74.0);
        let (m, s) = quant::quantize_multiplier(real);
        mult.push(m);
        shift.push(s as u8);
    }
    // Zero-mean rows: a row's Σw times the inputs' mean would otherwise
    // push every output to one end of the int8 range.
    let n = weights / out;
    let mut w = Vec::new();
    for _ in 0..out {
        let row: Vec<i32> = (0..n).map(|_| (next() % 201) as i32 - 100).collect();
        let mean = row.iter().sum::<i32>() / n as i32;
        w.extend(row.iter().map(|v| (v - mean).clamp(-127, 127) as i8 as u8));
    }
    RandLayer { w, bias: le32(&bias), mult: le32(&mult), shift }
}

/// A ReLU convolution over `l`'s arrays, output scale 0.05.
fn conv_of(l: &RandLayer, o: u16, k: u8, zp: i8) -> Layer<'_> {
    Layer::Conv2d {
        out_channels: o,
        kernel: k,
        weights: &l.w[..],
        bias: &l.bias[..],
        multiplier: &l.mult[..],
        shift: &l.shift[..],
        output: QParams { scale: 0.05, zero_point: zp },
        relu: true,
    }
}

/// A dense layer over `l`'s arrays, output scale 0.05.
fn dense_of(l: &RandLayer, i: u16, o: u16, zp: i8, relu: bool) -> Layer<'_> {
    Layer::Dense {
        in_features: i,
        out_features: o,
        weights: &l.w[..],
        bias: &l.bias[..],
        multiplier: &l.mult[..],
        shift: &l.shift[..],
        output: QParams { scale: 0.05, zero_point: zp },
        relu,
    }
}

/// The blocked plan (fused convolution + pooling, SMLAD micro-kernels,
/// emulated off ARM) gives the reference kernels' outputs bit for bit, on
/// shapes that exercise every path: a C_in = 1 filter whose rows are not
/// whole groups (the gather path), one whose rows are (the direct path),
/// odd spatial sizes the pooling floors, an unfused convolution, dense
/// layers with a tail of 1–3 inputs and an odd number of rows, and a bias
/// too large to fuse.
#[test]
fn blocked_plan_matches_the_reference_bit_for_bit() {
    let mut next = xorshift32(0x9e37_79b9_u32);
    // (pool after the second conv, one bias of conv 1 too large to fuse)
    for (pool2, huge) in [(true, false), (false, false), (true, true)] {
        // 1×15×17 → conv 4@6×6 → 10×12×4 → pool → 5×6×4 → conv 3@2×2 (filter 16)
        // → 4×5×3 [→ pool → 2×2×3] → flatten → dense 7 → dense 1.
        let mut c1 = rand_layer(&mut next, 4 * 36, 4, 3000, 60.0);
        if huge {
            c1.bias[..4].copy_from_slice(&(i32::MAX - 1000).to_le_bytes());
            assert!(!fast::fusable(36, 4, &c1.bias, 1000));
            assert!(fast::fusable(36, 4, &c1.bias[4..], 1000));
        }
        let c2 = rand_layer(&mut next, 3 * 16, 3, 3000, 60.0);
        let flat = if pool2 { 12 } else { 60 };
        let d1 = rand_layer(&mut next, flat * 7, 7, 3000, 200.0);
        let d2 = rand_layer(&mut next, 7, 1, 3000, 200.0);
        let mut layers = LayerTable::new();
        layers.push(conv_of(&c1, 4, 6, -100)).unwrap();
        layers.push(Layer::MaxPool2d { size: 2 }).unwrap();
        layers.push(conv_of(&c2, 3, 2, -20)).unwrap();
        if pool2 {
            layers.push(Layer::MaxPool2d { size: 2 }).unwrap();
        }
        layers.push(Layer::Flatten).unwrap();
        layers.push(dense_of(&d1, flat as u16, 7, 11, true)).unwrap();
        layers.push(dense_of(&d2, 7, 1, -3, false)).unwrap();
        let m = image_model([1, 15, 17], layers, 2);
        let blob = seal(&m);
        let p = Policy::<480>::from_bytes(&blob).unwrap();
        let mut s = Scratch::<480>::new();
        let mut distinct = std::collections::BTreeSet::new();
        for _ in 0..300 {
            let x: Vec<f32> = (0..255).map(|_| (next() % 1000) as f32 / 1000.0).collect();
            let a = p.infer_with(&x, &mut s, Kernel::Portable).unwrap();
            let b = p.infer_with(&x, &mut s, Kernel::Dsp).unwrap();
            assert_eq!(a, b, "pool2 {pool2} huge bias {huge}");
            distinct.insert(a.output_q);
        }
        // The comparison is only worth something if the outputs vary.
        assert!(distinct.len() > 20, "outputs barely vary: {distinct:?}");
    }
}

#[test]
fn input_rounding_is_roundf() {
    let reference = |x: f32, zp: i32| ((libm::roundf(x) as i32).saturating_add(zp)).clamp(-128, 127) as i8;
    let mut v = -600.0_f32;
    while v < 600.0 {
        for x in [v, v + 0.5, v - 0.5, f32::from_bits((v + 0.5).to_bits() + 1), f32::from_bits((v + 0.5).to_bits() - 1)]
        {
            for zp in [-128, -7, 0, 3, 127] {
                assert_eq!(quantize_value(x, zp), reference(x, zp), "{x} {zp}");
            }
        }
        v += 0.173;
    }
    for x in [1e9_f32, -1e9, 3e9, -3e9, f32::MAX, f32::MIN, 16_777_217.0, -16_777_217.0, 32_767.5, -32_768.5, 65_536.5]
        .into_iter()
        .chain([
            f32::INFINITY,
            f32::NEG_INFINITY,
            0.0,
            -0.0,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            0.499_999_97,
            -0.499_999_97,
        ])
    {
        for zp in [-128, -1, 0, 127] {
            assert_eq!(quantize_value(x, zp), reference(x, zp), "{x} {zp}");
        }
    }
    // NaN: roundf(NaN) cast with saturation is 0.
    assert_eq!(quantize_value(f32::NAN, 9), 9);
    // Random bit patterns over the whole f32 range.
    let mut r = 0x1234_5678_u32;
    for _ in 0..200_000 {
        r ^= r << 13;
        r ^= r >> 17;
        r ^= r << 5;
        let x = f32::from_bits(r);
        if x.is_finite() {
            let zp = (r >> 24) as i8;
            assert_eq!(quantize_value(x, i32::from(zp)), reference(x, i32::from(zp)), "{x} {zp}");
        }
    }
}

/// The arrays of an MLP of random layers (`widths[0]` inputs) and a
/// tanh-like table, with or without normalisation ([`dense_model`] builds it).
fn dense_net(
    next: &mut impl FnMut() -> u32,
    widths: &[usize],
    norm: bool,
) -> (Vec<RandLayer>, Vec<u8>, Vec<u8>, Vec<u8>) {
    let layers: Vec<RandLayer> = widths.windows(2).map(|w| rand_layer(next, w[0] * w[1], w[1], 3000, 150.0)).collect();
    let n = widths[0];
    let (off, sc) = if norm {
        (
            (0..n).flat_map(|i| (i as f32 * 0.37 - 3.0).to_le_bytes()).collect(),
            (0..n).flat_map(|i| (0.2 + i as f32 * 0.013).to_le_bytes()).collect(),
        )
    } else {
        (Vec::new(), Vec::new())
    };
    let table: Vec<u8> = (0..256).map(|i| ((i - 128) / 2) as i8 as u8).collect();
    (layers, off, sc, table)
}

/// The model over [`dense_net`]'s arrays: ReLU hidden layers at zero point
/// `hidden_zp`, the last dense layer at 3, then the table.
fn dense_model<'a>(
    widths: &[usize],
    layers: &'a [RandLayer],
    off: &'a [u8],
    sc: &'a [u8],
    table: &'a [u8],
    hidden_zp: i8,
) -> Model<'a> {
    let mut t = LayerTable::new();
    let last = layers.len() - 1;
    for (k, (l, w)) in layers.iter().zip(widths.windows(2)).enumerate() {
        t.push(Layer::Dense {
            in_features: w[0] as u16,
            out_features: w[1] as u16,
            weights: &l.w,
            bias: &l.bias,
            multiplier: &l.mult,
            shift: &l.shift,
            output: QParams { scale: 0.05, zero_point: if k == last { 3 } else { hidden_zp } },
            relu: k != last,
        })
        .unwrap();
        if k == 0 {
            t.push(Layer::Flatten).unwrap();
        }
    }
    t.push(Layer::Lut { table, output: QParams { scale: 1.0 / 64.0, zero_point: 0 }, function: LutFunction::Tanh })
        .unwrap();
    Model {
        magic: MAGIC,
        format_version: FORMAT_VERSION,
        kind: ModelKind::Mlp,
        provenance: Provenance { algorithm: "test", seed: 1, steps: 1, weights_id: 3 },
        input: InputSpec {
            shape: [widths[0] as u16, 1, 1],
            layout_id: 2,
            norm_offset: off,
            norm_scale: sc,
            quant: QParams { scale: 0.03, zero_point: -9 },
        },
        layers: t,
        action: ActionMap { alpha_scale: 0.5, alpha_offset: 0.5, handwheel_range_deg: 135.0 },
    }
}

/// The prepared plan gives the reference kernels' outputs bit for bit, for
/// input counts with and without a leading group of four and with odd
/// counts, odd and even layer widths, with and without normalisation; and
/// declines the networks it cannot take, which then run the blocked plan.
#[test]
fn prepared_plan_matches_the_reference_bit_for_bit() {
    let mut next = xorshift32(0x2545_f491_u32);
    let shapes: [&[usize]; 8] =
        [&[27, 64, 64, 1], &[1, 1], &[2, 3, 1], &[5, 7, 1], &[8, 16, 1], &[12, 9, 4, 1], &[33, 17, 1], &[64, 1]];
    for (si, widths) in shapes.iter().enumerate() {
        for norm in [false, true] {
            let (layers, off, sc, table) = dense_net(&mut next, widths, norm);
            let m = dense_model(widths, &layers, &off, &sc, &table, -128);
            let blob = seal(&m);
            let p = Policy::<16_384>::from_bytes(&blob).unwrap();
            let mut s1 = Scratch::<16_384>::new();
            let mut s2 = Scratch::<16_384>::new();
            let mut prep = p.prepare(&mut s2);
            assert!(prep.is_prepared(), "shape {widths:?}");
            let mut distinct = std::collections::BTreeSet::new();
            let n = widths[0];
            for _ in 0..400 {
                let x: Vec<f32> =
                    (0..n).map(|i| ((next() % 4001) as f32 / 1000.0 - 2.0) * 3.0 + i as f32 * 0.1).collect();
                let want = p.infer_with(&x, &mut s1, Kernel::Portable).unwrap();
                assert_eq!(prep.infer_with(&x, Kernel::Dsp).unwrap(), want, "shape {si} {widths:?} norm {norm}");
                assert_eq!(prep.infer_with(&x, Kernel::Portable).unwrap(), want);
                distinct.insert(want.output_q);
            }
            if n > 2 {
                assert!(distinct.len() > 10, "outputs barely vary for {widths:?}: {distinct:?}");
            }
            // Errors as the policy reports them.
            let mut bad = vec![0.5_f32; n];
            bad[n - 1] = f32::NAN;
            assert_eq!(prep.infer(&bad), Err(InputError::NonFinite { index: n - 1 }));
            assert_eq!(prep.infer(&bad[..n - 1]), Err(InputError::Length { expected: n, found: n - 1 }));
        }
    }
    // A ReLU whose zero point is not −128: declined, the blocked plan runs.
    let widths = [6_usize, 5, 1];
    let (layers, off, sc, table) = dense_net(&mut next, &widths, false);
    let m = dense_model(&widths, &layers, &off, &sc, &table, -100);
    let blob = seal(&m);
    let p = Policy::<4096>::from_bytes(&blob).unwrap();
    let mut s = Scratch::<4096>::new();
    let mut s1 = Scratch::<4096>::new();
    let mut prep = p.prepare(&mut s);
    assert!(!prep.is_prepared());
    let x = [0.3_f32, -1.0, 2.0, 0.0, 4.0, -0.7];
    assert_eq!(prep.infer_with(&x, Kernel::Dsp), p.infer_with(&x, &mut s1, Kernel::Portable));
    // Too little scratch for the weights: declined.
    let widths = [27_usize, 64, 64, 1];
    let (layers, off, sc, table) = dense_net(&mut next, &widths, true);
    let m = dense_model(&widths, &layers, &off, &sc, &table, -128);
    let blob = seal(&m);
    let p = Policy::<2048>::from_bytes(&blob).unwrap();
    let mut s = Scratch::<2048>::new();
    assert!(!p.prepare(&mut s).is_prepared());
    // The hand-computed 2 → 1 net is dense and runs prepared.
    let o = owned();
    let blob = seal(&model(&o));
    let p = Policy::<128>::from_bytes(&blob).unwrap();
    let mut s = Scratch::<128>::new();
    let mut s1 = Scratch::<128>::new();
    let mut prep = p.prepare(&mut s);
    assert!(prep.is_prepared());
    for x in [[0.0_f32, 0.0], [3.0, -2.0], [-7.5, 1.25]] {
        assert_eq!(prep.infer(&x), p.infer_with(&x, &mut s1, Kernel::Portable));
    }
    // A convolution: declined.
    let c = rand_layer(&mut next, 4, 1, 100, 10.0);
    let d = rand_layer(&mut next, 9, 1, 100, 10.0);
    let mut layers = LayerTable::new();
    layers.push(conv_of(&c, 1, 2, -128)).unwrap();
    layers.push(Layer::Flatten).unwrap();
    layers.push(dense_of(&d, 9, 1, 0, false)).unwrap();
    let blob = seal(&image_model([1, 4, 4], layers, 5));
    let p = Policy::<4096>::from_bytes(&blob).unwrap();
    let mut s = Scratch::<4096>::new();
    assert!(!p.prepare(&mut s).is_prepared());
}
