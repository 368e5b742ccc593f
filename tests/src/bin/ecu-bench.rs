//! `cargo run --release -p hugdrl-tests --bin ecu-bench [-- --write docs/benchmarks.md] [--profile]`
//!
//! `--profile` also prints the instructions per function of one traced
//! decision (a QEMU translation-block trace: exact counts).
//!
//! `--against cmsis-nn [--cmsis-nn DIR]` measures the compact MLP against
//! ARM's CMSIS-NN in the same image instead (`hugdrl_tests::peer`; its own
//! section of docs/benchmarks.md with `--write`; `--profile` prints both
//! sides' instructions per function).
//!
//! Instructions per decision on the emulated Cortex-M4 (QEMU `-icount
//! shift=0`, SysTick calibrated against a loop of known length), for both
//! policies and both kernels, with code size, RAM and the stack high-water
//! mark. Instruction counts, not cycles: QEMU does not model the M4's
//! pipeline, so a real part runs somewhat more cycles than instructions.

use anyhow::{ensure, Context, Result};
use hugdrl_policy::{calibration_set, quantize, FloatNet};
use hugdrl_sim::io::replace_section;
use hugdrl_sim::ObsKind;
use hugdrl_tests::ecu;

/// MACs the two assembly loops do in the blocked plan: fused convolutions
/// (each 2×2 window's four pixels, filters a multiple of 4) and dense layers'
/// rows in blocks of four (the inputs in groups of four, a partial last
/// group counted whole).
fn kernel_macs(blob: &[u8]) -> Result<(u64, u64)> {
    use firmware_core::policy::format::Layer;
    let p = firmware_core::policy::Policy::<18_000>::from_bytes(blob).map_err(|e| anyhow::anyhow!("{e}"))?;
    let [c, h, w] = p.model().input.shape;
    let (mut c, mut h, mut w) = (u64::from(c), u64::from(h), u64::from(w));
    let (mut conv, mut dense) = (0, 0);
    let layers: Vec<_> = p.model().layers.iter().copied().collect();
    let mut i = 0;
    while i < layers.len() {
        match layers[i] {
            Layer::Conv2d { out_channels, kernel, .. } => {
                let (o, k) = (u64::from(out_channels), u64::from(kernel));
                let (oh, ow) = (h - k + 1, w - k + 1);
                let filter = k * k * c;
                if matches!(layers.get(i + 1), Some(Layer::MaxPool2d { size: 2 })) && filter % 4 == 0 {
                    conv += (oh / 2) * (ow / 2) * 4 * filter * o;
                    (h, w) = (oh / 2, ow / 2);
                    i += 1;
                } else {
                    (h, w) = (oh, ow);
                }
                c = o;
            }
            Layer::MaxPool2d { size } => (h, w) = (h / u64::from(size), w / u64::from(size)),
            Layer::Flatten => (c, h, w) = (c * h * w, 1, 1),
            Layer::Dense { in_features, out_features, .. } => {
                dense += u64::from(out_features) / 4 * 4 * (u64::from(in_features).div_ceil(4) * 4);
                c = u64::from(out_features);
            }
            // One row: the portable dot product, not the assembly loops.
            Layer::Lut { .. } | Layer::Head { .. } => {}
        }
        i += 1;
    }
    Ok((conv, dense))
}

/// MAC slots the prepared plan's kernels compute for a dense network (each
/// layer's pairs of rows, a phantom row for an odd count, against its input
/// rounded up to whole groups of four) and the bytes of RAM its weight
/// streams take; `None` for a network with a convolution.
fn prepared_macs(blob: &[u8]) -> Result<Option<(u64, u64)>> {
    use firmware_core::policy::format::Layer;
    let p = firmware_core::policy::Policy::<18_000>::from_bytes(blob).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (mut macs, mut words) = (0, 2 * p.input_len() as u64);
    for l in p.model().layers.iter() {
        match *l {
            Layer::Dense { in_features, out_features, .. } => {
                let in4 = u64::from(in_features).div_ceil(4);
                let pairs = u64::from(out_features).div_ceil(2);
                macs += pairs * 2 * in4 * 4;
                words += pairs * (2 + 4 * (in4 & 1) + 8 * (in4 / 2) + 8);
            }
            Layer::Conv2d { .. } | Layer::MaxPool2d { .. } => return Ok(None),
            // The head's one row is summed outside the kernels.
            Layer::Flatten | Layer::Lut { .. } | Layer::Head { .. } => {}
        }
    }
    Ok(Some((macs, 4 * words)))
}

/// Bytes of int8 weights in a blob.
fn weight_bytes(blob: &[u8]) -> Result<usize> {
    use firmware_core::policy::format::Layer;
    let p = firmware_core::policy::Policy::<18_000>::from_bytes(blob).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(p.model()
        .layers
        .iter()
        .map(|l| match l {
            Layer::Dense { weights, .. } | Layer::Conv2d { weights, .. } | Layer::Head { weights, .. } => weights.len(),
            _ => 0,
        })
        .sum())
}

/// Prints `body` and, with `--write PATH`, puts it into PATH's `section`.
fn publish(body: &str, write: Option<&str>, section: &str) -> Result<()> {
    print!("{body}");
    if let Some(path) = write {
        let doc = std::fs::read_to_string(path).unwrap_or_else(|_| "# Benchmarks\n".into());
        hugdrl_sim::io::write_atomic(std::path::Path::new(path), replace_section(&doc, section, body).as_bytes())?;
        println!("updated {path}");
    }
    Ok(())
}

/// The benchmark's policy of `kind` (the compact MLP or the paper CNN,
/// calibrated on simulator observations) and its inputs: 100 observations,
/// or `images` images.
fn bench_policy(kind: ObsKind, images: usize) -> (Vec<u8>, Vec<Vec<f32>>) {
    match kind {
        ObsKind::Compact => {
            let calib = calibration_set(ObsKind::Compact, 2000, 3, 1);
            let mut net = FloatNet::mlp(&[64, 64], 11);
            net.fit_normalisation(&calib);
            (quantize(&net, &calib).to_blob(), calibration_set(ObsKind::Compact, 100, 2, 77))
        }
        ObsKind::Image => {
            let calib = calibration_set(ObsKind::Image, 60, 7, 2);
            (quantize(&FloatNet::paper_cnn(12), &calib).to_blob(), calibration_set(ObsKind::Image, images, 3, 78))
        }
    }
}

/// A layer's name in the per-layer table.
/// The MACs of layer `k` (a convolution's over every output pixel, as
/// CMSIS-NN computes them; 0 for a layer without weights).
fn layer_macs(blob: &[u8], k: usize) -> u64 {
    use firmware_core::policy::format::Layer;
    let Ok(p) = firmware_core::policy::Policy::<18_000>::from_bytes(blob) else { return 0 };
    let Some((layer, input, _)) = p.layer(k) else { return 0 };
    match layer {
        Layer::Dense { in_features, out_features, .. } => u64::from(in_features) * u64::from(out_features),
        Layer::Head { weights, .. } => weights.len() as u64,
        Layer::Conv2d { out_channels, kernel, .. } => {
            let k = kernel as usize;
            let (oh, ow) = ((input.h + 1).saturating_sub(k), (input.w + 1).saturating_sub(k));
            (oh * ow * k * k * input.c) as u64 * u64::from(out_channels)
        }
        _ => 0,
    }
}

fn layer_name(blob: &[u8], k: usize) -> String {
    use firmware_core::policy::format::Layer;
    let Ok(p) = firmware_core::policy::Policy::<18_000>::from_bytes(blob) else { return "?".into() };
    let Some((layer, input, _)) = p.layer(k) else { return "?".into() };
    let relu = |r: bool| if r { ", ReLU" } else { "" };
    match layer {
        Layer::Dense { in_features, out_features, relu: r, .. } => {
            format!("dense {in_features}→{out_features}{}", relu(r))
        }
        Layer::Conv2d { out_channels, kernel, relu: r, .. } => {
            format!("conv {kernel}×{kernel}, {}→{out_channels} on {}×{}{}", input.c, input.h, input.w, relu(r))
        }
        Layer::MaxPool2d { size } => format!("max pool {size}×{size}"),
        Layer::Flatten => "flatten".into(),
        Layer::Lut { .. } => "LUT (tanh)".into(),
        Layer::Head { weights, .. } => format!("head {}→1 (its sum; the tanh after it in f32)", weights.len()),
    }
}

/// Peak activation bytes of one decision, the input and output tensors of
/// the layer with the largest pair: firmware-core's blocked plan (a
/// convolution fused with the 2×2 pooling after it writes the pooled
/// tensor) and CMSIS-NN's kernels (each layer on its own).
fn peak_tensors(blob: &[u8]) -> Result<(usize, usize)> {
    use firmware_core::policy::format::Layer;
    let p = firmware_core::policy::Policy::<18_000>::from_bytes(blob).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (mut ours, mut theirs) = (0, 0);
    let mut k = 0;
    while let Some((layer, input, _)) = p.layer(k) {
        let out = |j: usize| p.layer(j + 1).map_or(1, |(_, s, _)| s.len());
        theirs = theirs.max(input.len() + out(k));
        let fused =
            matches!(layer, Layer::Conv2d { .. }) && matches!(p.layer(k + 1), Some((Layer::MaxPool2d { size: 2 }, ..)));
        ours = ours.max(input.len() + if fused { out(k + 1) } else { out(k) });
        k += if fused { 2 } else { 1 };
    }
    Ok((ours, theirs))
}

/// Bytes of firmware-core's inference kernels in `image` (the plan's
/// `Checked::run`, the blocked, prepared, SIMD and reference kernels, the
/// `hugdrl_*` assembly loops), from arm-none-eabi-nm's demangled sizes.
fn kernel_code_bytes(image: &std::path::Path) -> Result<u64> {
    let out = std::process::Command::new("arm-none-eabi-nm").args(["-S", "-C"]).arg(image).output()?;
    ensure!(out.status.success(), "arm-none-eabi-nm {}", image.display());
    let kernel = |name: &str| {
        name.starts_with("hugdrl_")
            || name.starts_with("firmware_core::policy::Checked::run")
            || ["fast::", "simd::", "kernels::", "prepared::"]
                .iter()
                .any(|m| name.starts_with(&format!("firmware_core::policy::{m}")))
    };
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| {
            let mut w = l.splitn(4, ' ');
            let (_, size, kind, name) = (w.next()?, w.next()?, w.next()?, w.next()?);
            (matches!(kind, "T" | "t") && kernel(name)).then(|| u64::from_str_radix(size, 16).ok()).flatten()
        })
        .sum())
}

/// `--against cmsis-nn`: both policies in the image with CMSIS-NN beside
/// firmware-core's blocked plan (hugdrl_tests::peer), and in the plain
/// image (the compact MLP's prepared plan).
fn against_cmsis_nn(dir: &std::path::Path, write: Option<String>) -> Result<()> {
    let mut body = String::new();
    let mut verdicts = Vec::new();
    let mut code = Vec::new();
    let plain_image = ecu::build_image()?;
    for (name, kind) in
        [("compact MLP (27→64→64→1)", ObsKind::Compact), ("paper CNN (1×45×80 → … → 1)", ObsKind::Image)]
    {
        let (blob, inputs) = bench_policy(kind, 20);
        let Some(runs) = hugdrl_tests::peer::measure(dir, &blob, &inputs)? else {
            println!("ecu-bench --against cmsis-nn: skipped: no CMSIS-NN at {} (--cmsis-nn DIR)", dir.display());
            return Ok(());
        };
        let plain = ecu::run(&plain_image, &ecu::repo().join("target/ecu-qemu/cmsis-plain"), &blob, &inputs, true)?;
        ensure!(plain.status == Some(0), "ECU image failed:\n{}", plain.console);
        ensure!(
            plain.records.iter().zip(&runs[0].outputs).all(|(r, q)| r.output_q == *q),
            "{name}: the plain image decides differently"
        );
        let per_tick = plain.instructions_per_tick().context("no calibration line")?;
        let default =
            plain.records.iter().map(|r| f64::from(r.ticks)).sum::<f64>() / plain.records.len() as f64 * per_tick;
        let prepared = plain.console.contains("ecu: prepared plan yes");
        body += &format!(
            "**{name}**, {} decisions, every int8 output equal; instructions per decision, each side with the same \
             input quantisation and action mapping:\n\n\
             | CMSIS-NN build | firmware-core, blocked plan | CMSIS-NN | blocked ÷ CMSIS-NN | firmware-core, {} | ÷ CMSIS-NN |\n\
             |---|---|---|---|---|---|\n",
            inputs.len(),
            if prepared { "prepared plan (its default)" } else { "its default (the blocked plan)" }
        );
        for m in &runs {
            body += &format!(
                "| {} | {:.0} | {:.0} | {:.2} | {default:.0} | {:.2} |\n",
                m.opt,
                m.ours,
                m.theirs,
                m.ours / m.theirs,
                default / m.theirs
            );
        }
        let best = runs.iter().min_by(|a, b| a.theirs.total_cmp(&b.theirs)).context("a build")?;
        if std::env::args().any(|a| a == "--profile") {
            let image = ecu::build_cmsis_image(dir, best.opt)?;
            let prof = ecu::profile(&image, &ecu::repo().join("target/ecu-qemu/cmsis-trace"), &blob, &inputs[0])?;
            println!("{name}: instructions per function, one decision through both (CMSIS-NN {}):", best.opt);
            for (sym, n) in prof.iter().take(20) {
                println!("  {n:>10}  {sym}");
            }
        }
        code = runs.iter().map(|m| (m.opt, m.code_bytes)).collect();
        body += &format!(
            "\nPer layer (CMSIS-NN {}; a convolution fused with its pooling counts both in firmware-core's \
             convolution row; per MAC: the layer's MACs over every output pixel):\n\n\
             | layer | MACs | firmware-core, blocked kernels | per MAC | CMSIS-NN | per MAC | ratio |\n\
             |---|---|---|---|---|---|---|\n",
            best.opt
        );
        let row = |name: &str, macs: u64, o: f64, t: f64| {
            let ratio = if t > 0.0 && o > 0.0 { format!("{:.2}", o / t) } else { "–".into() };
            let per = |n: f64| if macs > 0 && n > 0.0 { format!("{:.2}", n / macs as f64) } else { "–".into() };
            let shown = if macs > 0 { macs.to_string() } else { "–".into() };
            format!("| {name} | {shown} | {o:.0} | {} | {t:.0} | {} | {ratio} |\n", per(o), per(t))
        };
        let mut all_macs = 0;
        for (k, (o, t)) in best.ours_layers.iter().zip(&best.theirs_layers).enumerate() {
            all_macs += layer_macs(&blob, k);
            body += &row(&layer_name(&blob, k), layer_macs(&blob, k), *o, *t);
        }
        body += &row("**the whole decision** (with the input's quantisation)", all_macs, best.ours, best.theirs);
        let (ours_peak, theirs_peak) = peak_tensors(&blob)?;
        let work = 4 * firmware_core::policy::fast::WORK_WORDS;
        body += &format!(
            "\nScratch RAM of one decision: firmware-core's blocked plan {ours_peak} bytes of tensors (a convolution \
             fused with its pooling) + its {work}-byte work area = {}; CMSIS-NN {theirs_peak} bytes of tensors + \
             {} bytes of convolution buffer = {}.\n",
            ours_peak + work,
            best.buffer_bytes,
            theirs_peak + best.buffer_bytes
        );
        if let (true, Some((_, ram))) = (prepared, prepared_macs(&blob)?) {
            body += &format!("The prepared plan, its default here, keeps {ram} bytes of extended weights besides.\n");
        }
        let verdict = |r: f64| if r <= 0.9 { "met" } else { "**not met**" };
        verdicts.push(format!(
            "{name}: firmware-core's default plan {:.2}× the better CMSIS-NN build's instructions per decision \
             ({}), against the target ≤ 0.9: {}",
            default / best.theirs,
            best.opt,
            verdict(default / best.theirs)
        ));
        body += "\n";
    }
    let ours_code = kernel_code_bytes(&ecu::build_deploy_image()?)?;
    let sizes: Vec<String> = code.iter().map(|(opt, b)| format!("{b} bytes at {opt}")).collect();
    verdicts.push(format!(
        "code: firmware-core's inference kernels in the `deploy` build {ours_code} bytes; CMSIS-NN's functions the \
         image links (`arm_*`) {}: {}",
        sizes.join(", "),
        if code.iter().all(|(_, b)| ours_code <= *b) {
            "no more flash than CMSIS-NN's, met"
        } else {
            "**more than CMSIS-NN's**"
        }
    ));
    body += &verdicts.iter().map(|v| format!("- {v}\n")).collect::<String>();
    body += "\n";
    body += "Measured with `cargo run --release -p hugdrl-tests --bin ecu-bench -- --against cmsis-nn --write \
             docs/benchmarks.md` (CMSIS-NN from `../shared/anchors/cmsis-nn`, arm-none-eabi-gcc 12.2 \
             `-mcpu=cortex-m4 -mfloat-abi=hard -mfpu=fpv4-sp-d16`).\n";
    publish(&body, write.as_deref(), "ecu-bench-cmsis-nn")
}

fn main() -> Result<()> {
    let write = std::env::args().skip_while(|a| a != "--write").nth(1);
    if std::env::args().skip_while(|a| a != "--against").nth(1).as_deref() == Some("cmsis-nn") {
        let dir = std::env::args().skip_while(|a| a != "--cmsis-nn").nth(1);
        return against_cmsis_nn(&dir.map_or_else(hugdrl_tests::peer::default_dir, std::path::PathBuf::from), write);
    }
    let image = ecu::build_image()?;
    let (text, rodata, ram) = ecu::section_sizes(&image)?;
    let deploy = ecu::build_deploy_image()?;
    let (d_text, d_rodata, _) = ecu::section_sizes(&deploy)?;
    let deploy_code = d_text + d_rodata;
    let (u_text, u_rodata, _) = ecu::section_sizes(&ecu::build_deploy_uds_image()?)?;
    let uds_code = u_text + u_rodata;
    let mut rows = Vec::new();
    let mut instructions_per_tick = 0.0;
    let mut verdicts = Vec::new();
    for (name, kind) in
        [("compact MLP (27→64→64→1)", ObsKind::Compact), ("paper CNN (1×45×80 → … → 1)", ObsKind::Image)]
    {
        let (blob, inputs) = bench_policy(kind, 100);
        let macs =
            firmware_core::policy::Policy::<18_000>::from_bytes(&blob).map_err(|e| anyhow::anyhow!("{e}"))?.macs();
        let dir = ecu::repo().join("target/ecu-qemu/bench");
        let run = ecu::run(&image, &dir, &blob, &inputs, true)?;
        ensure!(run.status == Some(0), "ECU image failed:\n{}", run.console);
        let per_tick = run.instructions_per_tick().context("no calibration line")?;
        instructions_per_tick = per_tick;
        let mean = |f: &dyn Fn(&ecu::Record) -> u32| {
            let v: Vec<f64> = run.records.iter().map(f).filter(|&t| t > 0).map(f64::from).collect();
            v.iter().sum::<f64>() / v.len().max(1) as f64 * per_tick
        };
        let dsp = mean(&|r| r.ticks);
        let portable = mean(&|r| r.portable_ticks);
        println!("{name}: {macs} MACs; DSP {dsp:.0} instructions ({:.2}/MAC); portable {portable:.0} ({:.2}/MAC); blob {} bytes", dsp / macs as f64, portable / macs as f64, blob.len());
        let target_per_mac = 1.2;
        verdicts.push(format!(
            "{name}: {:.2} instructions per MAC with the DSP kernel against the target {target_per_mac}: {}",
            dsp / macs as f64,
            if dsp / macs as f64 <= target_per_mac { "met" } else { "**not met**" }
        ));
        if kind == ObsKind::Image {
            verdicts.push(format!(
                "{name}: {:.2} M instructions per decision against the target 3.36 M (one 20 ms period at 168 MHz): {}",
                dsp / 1e6,
                if dsp <= 3.36e6 { "met" } else { "**not met**" }
            ));
            let total = blob.len() as u64 + deploy_code;
            let flash = 512 * 1024;
            verdicts.push(format!(
                "{name}: blob {} bytes + inference-only code {deploy_code} bytes (the `deploy` build) = {total} bytes against 512 KiB of flash: {}",
                blob.len(),
                if total <= flash {
                    format!("fits, {} bytes left for the rest of the firmware", flash - total)
                } else {
                    format!("**does not fit** ({} bytes over; its int8 weights alone are {} bytes, so the paper CNN needs a 1 MiB part such as the STM32F407 or S32K146)", total - flash, weight_bytes(&blob)?)
                }
            ));
            let total = blob.len() as u64 + uds_code;
            let fits = |flash: u64| {
                if total <= flash {
                    format!("fits, {} bytes left", flash - total)
                } else {
                    format!("**does not fit** ({} bytes over)", total - flash)
                }
            };
            verdicts.push(format!(
                "{name}: blob {} bytes + code with the weight updates (ISO-TP, UDS, the Ed25519 check, slcan: the `deploy` build with `uds`) {uds_code} bytes ({} for the updates) = {total} bytes: against 512 KiB of flash {}; against 1 MiB (STM32F407, S32K146) {}",
                blob.len(),
                uds_code.saturating_sub(deploy_code),
                fits(512 * 1024),
                fits(1024 * 1024)
            ));
        }
        // The MAC loops alone, from an exact instruction trace of one
        // decision: what CMSIS-NN's per-MAC figures describe.
        // The deploy build decides the same (it is the same plan), once.
        let d = ecu::run(&deploy, &dir.join("deploy"), &blob, &inputs[..10], false)?;
        ensure!(d.status == Some(0), "deploy image failed:\n{}", d.console);
        ensure!(
            d.records.iter().zip(&run.records).all(|(a, b)| (a.output_q, a.alpha_bits) == (b.output_q, b.alpha_bits))
                && d.records.len() == 10,
            "the deploy build decides differently"
        );
        let prof = ecu::profile(&image, &dir.join("trace"), &blob, &inputs[0])?;
        if std::env::args().any(|a| a == "--profile") {
            println!(
                "{name}: instructions per function, one decision (and the start-up, and the portable plan's run):"
            );
            for (sym, n) in prof.iter().take(15) {
                println!("  {n:>10}  {sym}");
            }
        }
        let spent = |sym: &str| prof.iter().find(|(s, _)| s == sym).map_or(0, |(_, n)| *n);
        if let Some((m, ram)) = prepared_macs(&blob)? {
            let n: u64 = prof.iter().filter(|(s, _)| s.starts_with("hugdrl_dense_")).map(|(_, n)| *n).sum();
            let prep_ticks: f64 = run
                .console
                .lines()
                .find_map(|l| {
                    l.strip_prefix("ecu: prepared plan yes, ")?.strip_suffix(" ticks to prepare")?.parse().ok()
                })
                .context("the ECU image did not prepare the dense network")?;
            verdicts.push(format!(
                "{name}: prepared plan, kernels `hugdrl_dense_*`: {n} instructions for the {m} MAC slots they compute \
                 (inputs rounded up to groups of four, a phantom row for an odd count), {:.2} per slot; the weight \
                 streams take {ram} bytes of the scratch's unused part; preparing them at start-up took {:.0} \
                 instructions, once",
                n as f64 / m as f64,
                prep_ticks * per_tick
            ));
        }
        let (conv_macs, dense_macs) = kernel_macs(&blob)?;
        for (sym, kind, m) in [
            ("hugdrl_max_mac_1x4", "filter loop (fused convolution)", conv_macs),
            ("hugdrl_mac_4x1", "dense loop (4 rows)", dense_macs),
        ] {
            let n = spent(sym);
            if m > 0 && n > 0 {
                verdicts.push(format!(
                    "{name}: {kind} `{sym}`: {n} instructions for the {m} MACs it does, {:.2} per MAC",
                    n as f64 / m as f64
                ));
            }
        }
        rows.push(format!(
            "| {name} | {macs} | {} | {dsp:.0} | {:.2} | {portable:.0} | {:.2} | {} |",
            blob.len(),
            dsp / macs as f64,
            portable / macs as f64,
            run.stack_bytes().map_or("?".into(), |s| s.to_string())
        ));
    }
    let body = format!(
        "| policy | MACs | blob (bytes) | instructions, DSP kernel | per MAC | instructions, portable kernel | per MAC | stack high-water (bytes) |\n\
         |---|---|---|---|---|---|---|---|\n{}\n\n{}\n\n\
         Two plans: a dense network whose weights fit the scratch's unused part runs the **prepared plan** \
         (`Policy::prepare` at start-up extends every int8 weight once into 16-bit pairs in RAM and folds the zero \
         points into the biases; per pair of rows and group of eight inputs one `LDM` of the input, two of the \
         weights and eight `SMLAD`s, 11 instructions for 16 MACs, and TFLite's two roundings merged into one \
         64-bit multiply-add, 5 instructions per output). The paper CNN's weights do not fit the RAM, so it runs \
         the **blocked plan** (weights extended on the fly with `SXTB16`, convolution fused with pooling: the \
         filter loop meets each extended filter word in four pixels). Both are bit-exact with the TFLite \
         reference kernels.\n\n\
         ECU image (test build, with the portable plan and a formatted console): .vector_table + .text {text} \
         bytes, .rodata {rodata} bytes (code partition limit 512 KiB), \
         .data + .bss {ram} bytes (scratch 2 × 18 000 + 4 096 of work space, input 14 400; RAM limit 64 KiB).\n\n\
         **Instruction counts, not cycles**: QEMU `-icount shift=0` (one instruction per virtual ns), SysTick at the \
         processor clock calibrated against a loop of 200 000 instructions ({:.0} instructions per tick, so each figure \
         is ± one tick). Targets: ≤ 1.2 instructions per MAC with the DSP kernel, the paper CNN in ≤ 3.36 M \
         instructions. Measured with `cargo run --release -p hugdrl-tests --bin ecu-bench -- --write docs/benchmarks.md`.\n",
        rows.join("\n"),
        verdicts.iter().map(|v| format!("- {v}")).collect::<Vec<_>>().join("\n"),
        instructions_per_tick
    );
    publish(&body, write.as_deref(), "ecu-bench")
}
