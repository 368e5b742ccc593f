use super::*;

fn naive(a: View<'_>, b: View<'_>) -> Vec<f32> {
    let mut c = vec![0.0; a.rows * b.cols];
    for i in 0..a.rows {
        for j in 0..b.cols {
            for k in 0..a.cols {
                c[i * b.cols + j] +=
                    a.data[i * a.row_stride + k * a.col_stride] * b.data[k * b.row_stride + j * b.col_stride];
            }
        }
    }
    c
}

#[test]
fn matmul_matches_the_definition_for_transposed_views_and_accumulation() {
    let mut x = 1_u32;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        (x % 2001) as f32 / 1000.0 - 1.0
    };
    let a: Vec<f32> = (0..5 * 7).map(|_| next()).collect();
    let b: Vec<f32> = (0..7 * 3).map(|_| next()).collect();
    let bt: Vec<f32> = (0..3 * 7).map(|_| next()).collect();
    for (av, bv) in [
        (View::rm(&a, 5, 7), View::rm(&b, 7, 3)),
        (View::rm(&a, 5, 7), View::rm(&bt, 3, 7).t()),
        (View::rm(&a, 7, 5).t(), View::rm(&b, 7, 3)),
    ] {
        let want = naive(av, bv);
        let mut got = vec![f32::NAN; want.len()];
        matmul(&mut got, false, av, bv, 1);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{g} vs {w}");
        }
        let mut acc = vec![1.0; want.len()];
        matmul(&mut acc, true, av, bv, 2);
        for (g, w) in acc.iter().zip(&want) {
            assert!((g - (w + 1.0)).abs() < 1e-5, "accumulated {g} vs {}", w + 1.0);
        }
    }
}

/// A valid convolution's shape (offsets 0: the tests pass W and b alone).
fn conv_step(cin: usize, cout: usize, k: usize, h: usize, w: usize) -> Step {
    Step::Conv { cin, cout, k, h, w, oh: h - k + 1, ow: w - k + 1, wo: 0, bo: 0 }
}

fn values(n: usize, seed: u32) -> Vec<f32> {
    let mut x = seed | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (x % 2001) as f32 / 1000.0 - 1.0
        })
        .collect()
}

/// Every instruction set this CPU runs (AVX2 with FMA, AVX-512 where it has
/// them).
fn isas() -> Vec<Isa> {
    let v = Isa::available();
    if v.len() == 1 {
        eprintln!("this CPU has neither AVX2 with FMA nor AVX-512F: only the portable kernels ran");
    }
    v
}

fn close(got: &[f32], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!((f64::from(g) - w).abs() <= 1e-4 * (1.0 + w.abs()), "{what}[{i}]: {g} against {w}");
    }
}

/// The paper CNN's two layers and one whose channels and columns leave
/// remainders in every register block.
const SHAPES: [(usize, usize, usize, usize, usize); 3] = [(1, 6, 6, 45, 80), (6, 16, 6, 20, 37), (3, 7, 3, 9, 21)];

#[test]
fn convolution_kernels_agree_with_the_definition_on_every_instruction_set() {
    for (si, &(cin, cout, k, h, w)) in SHAPES.iter().enumerate() {
        let step = conv_step(cin, cout, k, h, w);
        let (oh, ow) = (h - k + 1, w - k + 1);
        let (wm, bias, x) = (values(cout * cin * k * k, 7 + si as u32), values(cout, 11), values(cin * h * w, 13));
        let mut want = vec![0.0_f64; cout * oh * ow];
        for c in 0..cout {
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut acc = f64::from(bias[c]);
                    for ci in 0..cin {
                        for ky in 0..k {
                            for kx in 0..k {
                                acc += f64::from(wm[((c * cin + ci) * k + ky) * k + kx])
                                    * f64::from(x[(ci * h + oy + ky) * w + ox + kx]);
                            }
                        }
                    }
                    want[(c * oh + oy) * ow + ox] = acc;
                }
            }
        }
        let relu: Vec<f64> = want.iter().map(|v| v.max(0.0)).collect();
        for isa in isas() {
            let mut out = vec![f32::NAN; cout * oh * ow];
            conv_direct_on(isa, &step, &wm, &bias, &x, &mut out, false);
            close(&out, &want, &format!("{isa:?} conv {si}"));
            conv_direct_on(isa, &step, &wm, &bias, &x, &mut out, true);
            close(&out, &relu, &format!("{isa:?} conv+relu {si}"));
        }
    }
}

#[test]
fn weight_gradient_kernels_agree_with_the_definition_on_every_instruction_set() {
    for (si, &(cin, cout, k, h, w)) in SHAPES.iter().enumerate() {
        let step = conv_step(cin, cout, k, h, w);
        let (oh, ow) = (h - k + 1, w - k + 1);
        let (x, g) = (values(cin * h * w, 17 + si as u32), values(cout * oh * ow, 19));
        let mut want = vec![0.0_f64; cout * cin * k * k];
        for c in 0..cout {
            for ci in 0..cin {
                for ky in 0..k {
                    for kx in 0..k {
                        let mut acc = 0.0;
                        for oy in 0..oh {
                            for ox in 0..ow {
                                acc += f64::from(g[(c * oh + oy) * ow + ox])
                                    * f64::from(x[(ci * h + oy + ky) * w + ox + kx]);
                            }
                        }
                        want[((c * cin + ci) * k + ky) * k + kx] = acc;
                    }
                }
            }
        }
        for isa in isas() {
            let mut pads = Pads { x: Vec::new(), g: Vec::new(), full: Vec::new() };
            let mut dw = vec![0.0_f32; cout * cin * k * k];
            conv_weight_grad_on(isa, &step, &x, &g, &mut pads, &mut dw);
            close(&dw, &want, &format!("{isa:?} dW {si}"));
        }
    }
}

#[test]
fn adam_steps_are_bit_identical_on_every_instruction_set() {
    let k = AdamStep { b1: 0.9, b2: 0.999, eps: 1e-8, step: 1e-3 / 0.1, inv_bc2: 1.0 / 0.001 };
    let g = values(1003, 23);
    let mut results = Vec::new();
    for isa in isas() {
        let (mut p, mut m, mut v) = (values(1003, 29), values(1003, 31), values(1003, 37));
        v.iter_mut().for_each(|x| *x = x.abs());
        k.apply_on(isa, &mut p, &mut m, &mut v, &g);
        results.push((p, m, v));
    }
    assert!(results.windows(2).all(|w| w[0] == w[1]), "the AVX-512 Adam step differs from the portable one");
}

/// Bitwise equality of two results (NaN-free here).
fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[test]
fn convolutions_and_their_weight_gradients_are_bit_identical_on_every_instruction_set() {
    for (si, &(cin, cout, k, h, w)) in SHAPES.iter().enumerate() {
        let step = conv_step(cin, cout, k, h, w);
        let (oh, ow) = (h - k + 1, w - k + 1);
        let (wm, bias, x) = (values(cout * cin * k * k, 41 + si as u32), values(cout, 43), values(cin * h * w, 47));
        let g = values(cout * oh * ow, 53);
        let mut outs = Vec::new();
        for isa in isas() {
            let mut out = vec![f32::NAN; cout * oh * ow];
            conv_direct_on(isa, &step, &wm, &bias, &x, &mut out, true);
            let mut pads = Pads { x: Vec::new(), g: Vec::new(), full: Vec::new() };
            let mut dw = vec![0.0_f32; cout * cin * k * k];
            conv_weight_grad_on(isa, &step, &x, &g, &mut pads, &mut dw);
            outs.push((isa, out, dw));
        }
        for (isa, out, dw) in &outs[1..] {
            assert!(same_bits(out, &outs[0].1), "{isa:?} conv {si} differs from the portable one");
            assert!(same_bits(dw, &outs[0].2), "{isa:?} dW {si} differs from the portable one");
        }
    }
}

/// The documented order: per output, fused multiply-adds in k order from
/// zero within blocks of `K_BLOCK`, each block added to `dst`.
fn fma_chains(a: View<'_>, b: View<'_>, dst: &mut [f32], acc: bool) {
    for i in 0..a.rows {
        for j in 0..b.cols {
            let d = &mut dst[i * b.cols + j];
            for k0 in (0..a.cols).step_by(matmul::K_BLOCK) {
                let mut s = 0.0_f32;
                for kk in k0..a.cols.min(k0 + matmul::K_BLOCK) {
                    s = a.data[i * a.row_stride + kk * a.col_stride]
                        .mul_add(b.data[kk * b.row_stride + j * b.col_stride], s);
                }
                *d = if acc || k0 > 0 { *d + s } else { s };
            }
        }
    }
}

#[test]
fn matrix_products_sum_in_the_documented_order_on_every_path() {
    // The networks' shapes (batch 128 and 1; 256-wide layers; one-output
    // heads; the image critic's 3601 inputs), each way round, with
    // accumulation: gemm's kernel and the fixed-order one alike.
    let shapes = [
        (128, 256, 256),
        (128, 256, 1),
        (1, 256, 256),
        (1, 256, 1),
        (128, 3601, 64),
        (5, 7, 3),
        (256, 128, 2),
        (256, 128, 1),
        (128, 1, 256),
        (37, 19, 1),
        (70, 3, 1),
    ];
    for (si, &(m, k, n)) in shapes.iter().enumerate() {
        let (a, b) = (values(m * k, 59 + si as u32), values(k * n, 61 + si as u32));
        let (at, bt) = (values(k * m, 67), values(n * k, 71));
        for (vi, (av, bv)) in
            [(View::rm(&a, m, k), View::rm(&b, k, n)), (View::rm(&at, k, m).t(), View::rm(&bt, n, k).t())]
                .into_iter()
                .enumerate()
        {
            for acc in [false, true] {
                let start = values(m * n, 73);
                let mut want = start.clone();
                fma_chains(av, bv, &mut want, acc);
                for threads in [1, 2] {
                    let mut got = start.clone();
                    matmul(&mut got, acc, av, bv, threads);
                    assert!(same_bits(&got, &want), "{m}×{k}×{n} view {vi} acc {acc} threads {threads}");
                }
                for isa in isas() {
                    let mut got = start.clone();
                    for k0 in (0..k).step_by(matmul::K_BLOCK) {
                        let kb = matmul::K_BLOCK.min(k - k0);
                        let (ab, bb) = (av.cols_from(k0, kb), bv.rows_from(k0, kb));
                        matmul::ordered(isa, &mut got, acc || k0 > 0, ab, bb);
                    }
                    assert!(same_bits(&got, &want), "{isa:?} fixed-order {m}×{k}×{n} view {vi} acc {acc}");
                }
            }
        }
    }
}
