//! `ecu-bench --against cmsis-nn`: firmware-core's int8 kernels beside
//! ARM's CMSIS-NN in one ECU image on the emulated Cortex-M4, on the same
//! blob and inputs. CMSIS-NN is a peer, read from `../shared/anchors/cmsis-nn` or `--cmsis-nn DIR`, never
//! part of the project; without it the benchmark says so and is skipped.
//!
//! The image (`ecu-image --features cmsis-nn`) runs every input through
//! firmware-core's plan and through CMSIS-NN's kernels, requires the same
//! int8 output, and reports both instruction counts (QEMU `-icount`,
//! SysTick calibrated). CMSIS-NN is compiled by arm-none-eabi-gcc at `-O2`
//! and at `-Ofast` (`scripts/setup.sh --cmsis-nn` installs it).

use crate::ecu;
use anyhow::{ensure, Context, Result};
use std::path::{Path, PathBuf};

/// One build's figures: instructions per decision of firmware-core's plan
/// and of CMSIS-NN's, and CMSIS-NN's per layer.
#[derive(Clone, Debug)]
pub struct Measured {
    /// `-O2` or `-Ofast`.
    pub opt: &'static str,
    /// Decisions, each output equal.
    pub decisions: usize,
    /// firmware-core's blocked plan, mean instructions.
    pub ours: f64,
    /// CMSIS-NN, mean instructions (the same quantisation and action
    /// mapping around its kernels).
    pub theirs: f64,
    /// firmware-core's blocked-plan kernels, mean instructions per layer.
    pub ours_layers: Vec<f64>,
    /// CMSIS-NN's mean instructions per layer.
    pub theirs_layers: Vec<f64>,
    /// Each decision's int8 output (both sides').
    pub outputs: Vec<i32>,
    /// Bytes of CMSIS-NN's code in the image (its `arm_*` functions).
    pub code_bytes: u64,
    /// The largest buffer CMSIS-NN's convolutions asked for, bytes.
    pub buffer_bytes: usize,
}

/// Bytes of the functions whose names start with `arm_` in `image`
/// (arm-none-eabi-nm's sizes).
fn cmsis_code_bytes(image: &Path) -> Result<u64> {
    let out = std::process::Command::new("arm-none-eabi-nm").arg("-S").arg(image).output()?;
    ensure!(out.status.success(), "arm-none-eabi-nm {}", image.display());
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            match w.as_slice() {
                [_, size, "T" | "t", name] if name.starts_with("arm_") => u64::from_str_radix(size, 16).ok(),
                _ => None,
            }
        })
        .sum())
}

/// The default place of the CMSIS-NN sources.
#[must_use]
pub fn default_dir() -> PathBuf {
    ecu::repo().join("../shared/anchors/cmsis-nn")
}

/// Runs `blob` on `inputs` in the image built against the CMSIS-NN at
/// `dir`, at both optimisation levels; `Ok(None)` when `dir` holds no
/// CMSIS-NN.
///
/// # Errors
/// The build, QEMU, an output that differs, or a console line missing.
pub fn measure(dir: &Path, blob: &[u8], inputs: &[Vec<f32>]) -> Result<Option<Vec<Measured>>> {
    if !dir.join("Include/arm_nnfunctions.h").exists() {
        return Ok(None);
    }
    if std::process::Command::new("arm-none-eabi-gcc").arg("--version").output().is_err() {
        let status =
            std::process::Command::new("bash").arg(ecu::repo().join("scripts/setup.sh")).arg("--cmsis-nn").status()?;
        ensure!(status.success(), "scripts/setup.sh --cmsis-nn failed (arm-none-eabi-gcc is needed)");
    }
    let mut out = Vec::new();
    for opt in ["-O2", "-Ofast"] {
        let image = ecu::build_cmsis_image(dir, opt)?;
        let run = ecu::run(&image, &ecu::repo().join(format!("target/ecu-qemu/cmsis{opt}")), blob, inputs, true)?;
        ensure!(run.status == Some(0), "the CMSIS-NN image ({opt}) failed:\n{}", run.console);
        let per_tick = run.instructions_per_tick().context("no calibration line")?;
        let ours = run.records.iter().map(|r| f64::from(r.ticks)).sum::<f64>() / run.records.len().max(1) as f64;
        // The number after `prefix` on the first console line that has it.
        let number_after = |prefix: &str| -> Option<f64> {
            run.console.lines().find_map(|l| l.strip_prefix(prefix)?.split_whitespace().next()?.parse().ok())
        };
        let summary = run
            .console
            .lines()
            .find(|l| l.starts_with("ecu: cmsis-nn: ") && l.contains(" decisions equal"))
            .with_context(|| format!("no CMSIS-NN summary:\n{}", run.console))?;
        let decisions: usize = summary["ecu: cmsis-nn: ".len()..]
            .split_whitespace()
            .next()
            .and_then(|n| n.parse().ok())
            .context("the summary's count")?;
        ensure!(decisions == inputs.len(), "{decisions} of {} decisions:\n{}", inputs.len(), run.console);
        let theirs = summary
            .split(" mean ")
            .nth(1)
            .and_then(|t| t.split_whitespace().next()?.parse::<f64>().ok())
            .context("the summary's mean")?;
        // "ecu: cmsis-nn: layer K mean T ticks, firmware-core's U"
        let (theirs_layers, ours_layers): (Vec<f64>, Vec<f64>) = (0..)
            .map_while(|k| {
                let prefix = format!("ecu: cmsis-nn: layer {k} mean ");
                let l = run.console.lines().find_map(|l| l.strip_prefix(&prefix))?;
                let theirs = l.split_whitespace().next()?.parse::<f64>().ok()?;
                let ours = l.split("firmware-core's ").nth(1)?.trim().parse::<f64>().ok()?;
                Some((theirs * per_tick, ours * per_tick))
            })
            .unzip();
        let outputs = run.records.iter().map(|r| r.output_q).collect();
        out.push(Measured {
            opt,
            decisions,
            ours: ours * per_tick,
            theirs: theirs * per_tick,
            ours_layers,
            theirs_layers,
            outputs,
            code_bytes: cmsis_code_bytes(&image)?,
            buffer_bytes: number_after("ecu: cmsis-nn: convolution buffer ").context("no convolution buffer line")?
                as usize,
        });
    }
    Ok(Some(out))
}
