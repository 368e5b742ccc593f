//! The int8 policy on the emulated Cortex-M4 gives bit for bit the numbers
//! the host computes.
//!
//! For the compact MLP and for the paper's CNN: export a blob (calibrated on
//! simulator observations), build the ECU image for `thumbv7em-none-eabihf`,
//! boot it in `qemu-system-arm -M mps2-an386 -cpu cortex-m4` with the blob in
//! its weight partition, feed it ≥ 1000 simulator observations over
//! semihosting, and require every output (int8 value, α and angle as f32
//! bits) to equal the host's. `scripts/setup.sh` installs qemu-system-arm.

use firmware_core::policy::{Policy, Scratch};
use host::policy::{calibration_set, quantize, FloatNet, ObsKind};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const SCRATCH: usize = 18_000;
const RECORD: usize = 17;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// Builds the ECU image in its own target directory (no lock shared with the
/// cargo that runs this test) and returns its path.
fn ecu_image() -> PathBuf {
    let target_dir = repo().join("target").join("ecu-qemu");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .current_dir(repo())
        .args([
            "build",
            "--quiet",
            "--locked",
            "-p",
            "ecu-image",
            "--profile",
            "firmware",
            "--target",
            "thumbv7em-none-eabihf",
            "--target-dir",
        ])
        .arg(&target_dir)
        .status()
        .expect("run cargo");
    assert!(status.success(), "building the ECU image failed");
    target_dir.join("thumbv7em-none-eabihf/firmware/ecu-image")
}

fn run_case(name: &str, blob: &[u8], inputs: &[Vec<f32>]) {
    let dir = repo().join("target").join("ecu-qemu").join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let mut part = (blob.len() as u32).to_le_bytes().to_vec();
    part.extend_from_slice(blob);
    assert!(part.len() <= 1 << 20, "{name}: {} bytes exceed the 1 MiB weight partition", part.len());
    std::fs::write(dir.join("weights.bin"), &part).unwrap();
    let raw: Vec<u8> = inputs.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(dir.join("inputs.bin"), raw).unwrap();
    let _ = std::fs::remove_file(dir.join("outputs.bin"));

    // Host reference.
    let p = Policy::<SCRATCH>::from_bytes(blob).unwrap();
    let mut s = Box::new(Scratch::<SCRATCH>::new());
    let want: Vec<(i8, u32, u32)> = inputs
        .iter()
        .map(|x| {
            let r = p.infer(x, &mut s).unwrap();
            (r.output_q, r.alpha.to_bits(), r.angle_deg.to_bits())
        })
        .collect();

    let image = ecu_image();
    let start = Instant::now();
    let out = Command::new("qemu-system-arm")
        .current_dir(&dir)
        .args([
            "-M",
            "mps2-an386",
            "-cpu",
            "cortex-m4",
            "-nographic",
            "-monitor",
            "none",
            "-serial",
            "none",
            "-icount",
            "shift=0",
        ])
        .args(["-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(&image)
        .args(["-device", "loader,file=weights.bin,addr=0x00100000"])
        .output()
        .expect("qemu-system-arm (scripts/setup.sh installs it)");
    let console = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    println!("{name}: QEMU ran {:.1} s\n{console}", start.elapsed().as_secs_f64());
    assert!(out.status.success(), "{name}: ECU image exited with {:?}\n{console}", out.status.code());
    assert!(start.elapsed() < Duration::from_secs(600));

    let got = std::fs::read(dir.join("outputs.bin")).unwrap();
    assert_eq!(got.len(), RECORD * inputs.len(), "{name}: one record per input");
    let mut mismatches = 0;
    for (k, (rec, w)) in got.chunks_exact(RECORD).zip(&want).enumerate() {
        let g = (
            rec[0] as i8,
            u32::from_le_bytes(rec[1..5].try_into().unwrap()),
            u32::from_le_bytes(rec[5..9].try_into().unwrap()),
        );
        if g != *w {
            mismatches += 1;
            if mismatches < 5 {
                eprintln!("{name}: input {k}: ECU {g:?} host {w:?}");
            }
        }
    }
    assert_eq!(mismatches, 0, "{name}: {mismatches} of {} decisions differ", inputs.len());
    let ticks: Vec<u32> = got.chunks_exact(RECORD).map(|r| u32::from_le_bytes(r[9..13].try_into().unwrap())).collect();
    let portable: Vec<u32> = got
        .chunks_exact(RECORD)
        .map(|r| u32::from_le_bytes(r[13..17].try_into().unwrap()))
        .filter(|&t| t > 0)
        .collect();
    let mean = |v: &[u32]| v.iter().map(|&t| f64::from(t)).sum::<f64>() / v.len().max(1) as f64;
    println!(
        "{name}: {} decisions bit-exact between host and emulated Cortex-M4; {} MACs; SysTick ticks (icount: instructions) per decision: DSP {:.0}, portable {:.0}",
        inputs.len(),
        p.macs(),
        mean(&ticks),
        mean(&portable)
    );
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
