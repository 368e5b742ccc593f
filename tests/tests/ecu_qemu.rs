//! The int8 policy on the emulated Cortex-M4 gives bit for bit the numbers
//! the host computes.
//!
//! For the compact MLP and for the paper's CNN: export a blob (calibrated on
//! simulator observations), build the ECU image for `thumbv7em-none-eabihf`,
//! boot it in `qemu-system-arm -M mps2-an386 -cpu cortex-m4` with the blob in
//! its weight partition, feed it ≥ 1000 simulator observations over
//! semihosting, and require every output (int8 value, α and angle as f32
//! bits) to equal the host's. The image itself also runs the portable kernel
//! on the first 100 inputs and fails (exit 5) unless it agrees with the DSP
//! kernel. `scripts/setup.sh` installs qemu-system-arm.

use firmware_core::policy::{Policy, Scratch};
use host::policy::{calibration_set, quantize, FloatNet, ObsKind};
use hugdrl_tests::ecu;

const SCRATCH: usize = 18_000;

fn run_case(name: &str, blob: &[u8], inputs: &[Vec<f32>]) {
    let p = Policy::<SCRATCH>::from_bytes(blob).unwrap();
    let mut s = Box::new(Scratch::<SCRATCH>::new());
    let want: Vec<(i8, u32, u32)> = inputs
        .iter()
        .map(|x| {
            let r = p.infer(x, &mut s).unwrap();
            (r.output_q, r.alpha.to_bits(), r.angle_deg.to_bits())
        })
        .collect();
    let image = ecu::build_image().unwrap();
    let dir = ecu::repo().join("target/ecu-qemu").join(name);
    let run = ecu::run(&image, &dir, blob, inputs, false).unwrap();
    println!("{name}: QEMU ran {:.1} s\n{}", run.wall_s, run.console);
    assert_eq!(run.status, Some(0), "{name}: ECU image failed\n{}", run.console);
    assert_eq!(run.records.len(), inputs.len(), "{name}: one record per input");
    let got: Vec<(i8, u32, u32)> = run.records.iter().map(|r| (r.output_q, r.alpha_bits, r.angle_bits)).collect();
    let mismatches = got.iter().zip(&want).filter(|(g, w)| g != w).count();
    for (k, (g, w)) in got.iter().zip(&want).enumerate().filter(|(_, (g, w))| g != w).take(5) {
        eprintln!("{name}: input {k}: ECU {g:?} host {w:?}");
    }
    assert_eq!(mismatches, 0, "{name}: {mismatches} of {} decisions differ", inputs.len());
    println!("{name}: {} decisions bit-exact between host and emulated Cortex-M4", inputs.len());
}

#[test]
fn mlp_is_bit_exact_on_the_emulated_cortex_m4() {
    let calib = calibration_set(ObsKind::Vector, 2000, 3, 1);
    let inputs = calibration_set(ObsKind::Vector, 1200, 2, 77);
    let mut net = FloatNet::mlp(&[64, 64], 11);
    net.fit_normalisation(&calib);
    let blob = quantize(&net, &calib).to_blob();
    run_case("mlp", &blob, &inputs);
}

#[test]
fn paper_cnn_is_bit_exact_on_the_emulated_cortex_m4() {
    let calib = calibration_set(ObsKind::Image, 60, 7, 2);
    let inputs = calibration_set(ObsKind::Image, 1000, 3, 78);
    let net = FloatNet::paper_cnn(12);
    let blob = quantize(&net, &calib).to_blob();
    run_case("cnn", &blob, &inputs);
}
