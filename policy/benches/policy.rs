//! Host inference time per decision of the compact policy: the float
//! reference forward and the int8 blob (firmware-core's portable kernel),
//! on simulator observations.
//!
//! `cargo bench -p hugdrl-policy --bench policy`

use criterion::{criterion_group, criterion_main, Criterion};
use firmware_core::policy::{Policy, Scratch};
use hugdrl_policy::{calibration_set, quantize, FloatNet};
use hugdrl_sim::ObsKind;
use std::hint::black_box;

fn compact_policy(c: &mut Criterion) {
    let calib = calibration_set(ObsKind::Compact, 2000, 3, 1);
    let mut net = FloatNet::mlp(&[64, 64], 11);
    net.fit_normalisation(&calib);
    let blob = quantize(&net, &calib).to_blob();
    let policy = Policy::<64>::from_bytes(&blob).expect("valid blob");
    let mut scratch = Scratch::<64>::new();
    let mut k = 0;
    c.bench_function("compact policy, int8 blob (firmware-core)", |b| {
        b.iter(|| {
            k = (k + 1) % calib.len();
            black_box(policy.infer(black_box(&calib[k]), &mut scratch).expect("valid input"))
        });
    });
    c.bench_function("compact policy, float reference", |b| {
        b.iter(|| {
            k = (k + 1) % calib.len();
            black_box(net.alpha(black_box(&calib[k])))
        });
    });
}

criterion_group!(benches, compact_policy);
criterion_main!(benches);
