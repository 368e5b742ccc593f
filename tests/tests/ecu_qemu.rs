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
use hugdrl_policy::{calibration_set, quantize, quantize_with, FloatLayer, FloatNet, OutputHead, WeightRounding};
use hugdrl_sim::ObsKind;
use hugdrl_tests::ecu;

const SCRATCH: usize = 18_000;

/// The tester of a diagnostic-mode run.
type PowerTester = can_bridge::diag::Tester<can_bridge::diag::Frames<ecu::Recorded>>;

fn run_case(name: &str, blob: &[u8], inputs: &[Vec<f32>]) {
    let p = Policy::<SCRATCH>::from_bytes(blob).unwrap();
    let mut s = Box::new(Scratch::<SCRATCH>::new());
    let want: Vec<(i32, u32, u32)> = inputs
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
    let dense_only = p.model().layers.iter().all(|l| !matches!(l, firmware_core::policy::format::Layer::Conv2d { .. }));
    let line = if dense_only { "ecu: prepared plan yes" } else { "ecu: prepared plan no" };
    assert!(run.console.contains(line), "{name}: expected \"{line}\"\n{}", run.console);
    assert_eq!(run.records.len(), inputs.len(), "{name}: one record per input");
    let got: Vec<(i32, u32, u32)> = run.records.iter().map(|r| (r.output_q, r.alpha_bits, r.angle_bits)).collect();
    let mismatches = got.iter().zip(&want).filter(|(g, w)| g != w).count();
    for (k, (g, w)) in got.iter().zip(&want).enumerate().filter(|(_, (g, w))| g != w).take(5) {
        eprintln!("{name}: input {k}: ECU {g:?} host {w:?}");
    }
    assert_eq!(mismatches, 0, "{name}: {mismatches} of {} decisions differ", inputs.len());
    println!("{name}: {} decisions bit-exact between host and emulated Cortex-M4", inputs.len());
}

#[test]
fn mlp_is_bit_exact_on_the_emulated_cortex_m4() {
    let calib = calibration_set(ObsKind::Compact, 2000, 3, 1);
    let inputs = calibration_set(ObsKind::Compact, 1200, 2, 77);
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

/// Small xorshift for the shape nets' weights and inputs.
struct XorShift(u64);

impl XorShift {
    /// Uniform in [0, 1).
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    /// He-style: uniform with variance 2 / fan-in, and a small bias.
    fn layer(&mut self, fan_in: usize, n_weights: usize, n_bias: usize) -> (Vec<f32>, Vec<f32>) {
        let a = (6.0 / fan_in as f32).sqrt();
        let w = (0..n_weights).map(|_| (self.next() * 2.0 - 1.0) * a).collect();
        let b = (0..n_bias).map(|_| (self.next() - 0.5) * 0.2).collect();
        (w, b)
    }
}

fn conv(r: &mut XorShift, c_in: usize, c_out: usize, k: usize, relu: bool) -> FloatLayer {
    let (weights, bias) = r.layer(c_in * k * k, c_out * c_in * k * k, c_out);
    FloatLayer::Conv2d { out_channels: c_out, kernel: k, weights, bias, relu }
}

fn dense(r: &mut XorShift, i: usize, o: usize, relu: bool) -> FloatLayer {
    let (weights, bias) = r.layer(i, i * o, o);
    FloatLayer::Dense { in_features: i, out_features: o, weights, bias, relu }
}

/// Every path of the ECU's blocked plan (each assembly loop and gather
/// variant, each fallback) against the host's reference kernels, on two
/// small CNNs whose shapes were chosen for it:
///
/// * 1×40×44 → conv 6@6×6 (rows of 6 values: the PKHBT straddle with one
///   group per row) → pool → conv 5@2×2 on 6 channels (rows of 12: an odd
///   number of whole groups) → pool → conv 4@2×2 on 5 channels (rows of 10:
///   the straddle with two groups) → pool → conv 3@1×1 (no pooling after it:
///   unfused) → flatten 36 → dense 7 (one block of four rows, a pair, a
///   single row) → dense 1 on 7 inputs (the lone row's direct kernel, a
///   partial last group) → tanh;
/// * 1×12×13 → conv 2@3×3 (a filter of 9: not fusable, reference
///   convolution and pooling) → pool → flatten 50 → dense 7 → dense 9 →
///   dense 6 → dense 3 → dense 1 → tanh: the row kernels with a partial
///   last group of every length (50, 6: two values past the last whole
///   group; 7: three; 9: one) after four rows, a pair and a single row,
///   and a layer of 3 inputs (the reference kernel).
#[test]
fn every_blocked_plan_path_is_bit_exact_on_the_emulated_cortex_m4() {
    let mut r = XorShift(0x1234_5678_9abc_def1);
    let nets = [
        (
            "shapes-a",
            [1, 40, 44],
            vec![
                conv(&mut r, 1, 6, 6, true),
                FloatLayer::MaxPool2d { size: 2 },
                conv(&mut r, 6, 5, 2, true),
                FloatLayer::MaxPool2d { size: 2 },
                conv(&mut r, 5, 4, 2, true),
                FloatLayer::MaxPool2d { size: 2 },
                conv(&mut r, 4, 3, 1, true),
                FloatLayer::Flatten,
                dense(&mut r, 36, 7, true),
                dense(&mut r, 7, 1, false),
                FloatLayer::Tanh,
            ],
        ),
        (
            "shapes-b",
            [1, 12, 13],
            vec![
                conv(&mut r, 1, 2, 3, true),
                FloatLayer::MaxPool2d { size: 2 },
                FloatLayer::Flatten,
                dense(&mut r, 50, 7, true),
                dense(&mut r, 7, 9, true),
                dense(&mut r, 9, 6, true),
                dense(&mut r, 6, 3, true),
                dense(&mut r, 3, 1, false),
                FloatLayer::Tanh,
            ],
        ),
    ];
    for (name, shape, layers) in nets {
        let net = FloatNet {
            kind: firmware_core::policy::format::ModelKind::Cnn,
            input_shape: shape,
            norm_offset: Vec::new(),
            norm_scale: Vec::new(),
            layers,
            act_ranges: Vec::new(),
        };
        let (h, w) = (shape[1], shape[2]);
        // Images like the semantic one: a few filled rectangles of random
        // place, size and class value on an empty background.
        let mut sample = |k: usize| -> Vec<Vec<f32>> {
            (0..k)
                .map(|_| {
                    let mut img = vec![0.0_f32; h * w];
                    for _ in 0..4 {
                        let (y0, x0) = ((r.next() * h as f32) as usize, (r.next() * w as f32) as usize);
                        let (dy, dx) =
                            (1 + (r.next() * h as f32 / 2.0) as usize, 1 + (r.next() * w as f32 / 2.0) as usize);
                        let v = [0.25, 0.5, 1.0][(r.next() * 3.0) as usize % 3];
                        for y in y0..(y0 + dy).min(h) {
                            for x in x0..(x0 + dx).min(w) {
                                img[y * w + x] = v;
                            }
                        }
                    }
                    img
                })
                .collect()
        };
        let calib = sample(64);
        let inputs = sample(400);
        let blob = quantize(&net, &calib).to_blob();
        // The outputs must vary, or equality would prove little.
        let p = Policy::<SCRATCH>::from_bytes(&blob).unwrap();
        let mut s = Box::new(Scratch::<SCRATCH>::new());
        let distinct: std::collections::BTreeSet<i32> =
            inputs.iter().map(|x| p.infer(x, &mut s).unwrap().output_q).collect();
        assert!(distinct.len() > 10, "{name}: outputs barely vary ({distinct:?})");
        run_case(name, &blob, &inputs);
    }
}

/// Every kernel of the ECU's prepared plan (a dense network's weights
/// extended into RAM at start-up) against the host's reference kernels, on
/// dense networks whose widths give each layer's input count every residue
/// of ⌈in/4⌉ mod 4 (a leading group of four or not, an odd group of eight
/// or not), for the layers that write the next layer's input and for the
/// last layer (exported with the int8 table after it, `-table`; with the
/// action head its sum is taken outside the kernels), with odd output
/// counts (a phantom row):
///
/// * 27 → 13 → 8 → 20 → 6 → 1 (⌈in/4⌉ = 7, 4, 2, 5, then 2 for the last);
/// * 3 → 17 → 1 (1, then 5); 16 → 12 → 1 (4, then 3); 32 → 1 (8).
#[test]
fn every_prepared_kernel_is_bit_exact_on_the_emulated_cortex_m4() {
    let mut r = XorShift(0x0bad_5eed_1234_5678);
    let nets: [(&str, &[usize]); 4] = [
        ("dense-a", &[27, 13, 8, 20, 6, 1]),
        ("dense-b", &[3, 17, 1]),
        ("dense-c", &[16, 12, 1]),
        ("dense-d", &[32, 1]),
    ];
    for (name, widths) in nets {
        let n = widths[0];
        let mut layers: Vec<FloatLayer> =
            widths.windows(2).enumerate().map(|(k, w)| dense(&mut r, w[0], w[1], k + 2 < widths.len())).collect();
        layers.push(FloatLayer::Tanh);
        let mut net = FloatNet {
            kind: firmware_core::policy::format::ModelKind::Mlp,
            input_shape: [n, 1, 1],
            norm_offset: Vec::new(),
            norm_scale: Vec::new(),
            layers,
            act_ranges: Vec::new(),
        };
        // Inputs of different ranges per element, as observations have.
        let mut sample = |k: usize| -> Vec<Vec<f32>> {
            (0..k)
                .map(|_| (0..n).map(|i| (r.next() * 2.0 - 1.0) * (1.0 + i as f32 * 0.7) + 0.3 * i as f32).collect())
                .collect()
        };
        let calib = sample(500);
        let inputs = sample(400);
        net.fit_normalisation(&calib);
        // The action head (the last layer's sum, summed outside the
        // kernels) and the int8 table (the last layer's own kernel).
        for (head, suffix) in [(OutputHead::Float, ""), (OutputHead::Table, "-table")] {
            // A lone head has no dense layer to prepare.
            if head == OutputHead::Float && widths.len() == 2 {
                continue;
            }
            let name = format!("{name}{suffix}");
            let blob = quantize_with(&net, &calib, WeightRounding::Gptq, head).to_blob();
            let p = Policy::<SCRATCH>::from_bytes(&blob).unwrap();
            let mut s = Box::new(Scratch::<SCRATCH>::new());
            assert!(p.prepare(&mut s).is_prepared(), "{name}: the prepared plan declined the network");
            let distinct: std::collections::BTreeSet<i32> =
                inputs.iter().map(|x| p.infer(x, &mut s).unwrap().output_q).collect();
            assert!(distinct.len() > 10, "{name}: outputs barely vary ({distinct:?})");
            run_case(&name, &blob, &inputs);
        }
    }
}

/// New weights over UDS into the ECU image on the emulated Cortex-M4: its
/// UART carries the bus as slcan, `hugdrl flash`'s tester talks to it, the
/// image's own (panic-free) Ed25519 check refuses an image signed with
/// another key and accepts the right one, and after the tester's ECUReset
/// the image runs its inputs on the downloaded slot, bit for bit as the
/// host computes them with the new blob.
#[test]
fn new_weights_reach_the_ecu_image_over_uds() {
    use can_bridge::diag::{public_key, sign_image};
    use firmware_core::uds::Slot;
    let calib = calibration_set(ObsKind::Compact, 2000, 3, 1);
    let inputs = calibration_set(ObsKind::Compact, 200, 2, 79);
    let blob_of = |seed| {
        let mut net = FloatNet::mlp(&[64, 64], seed);
        net.fit_normalisation(&calib);
        quantize(&net, &calib).to_blob()
    };
    let (old, new) = (blob_of(11), blob_of(12));
    let (key, other_key, secret) = ([0x42_u8; 32], [0x24_u8; 32], 0xC0FF_EE00_u32);
    let image = ecu::build_image().unwrap();
    let dir = ecu::repo().join("target/ecu-qemu/uds");
    let r = ecu::run_diagnostic(&image, &dir, Some(&old), &public_key(&key), secret, &inputs, true, false, |tester| {
        let forged = tester.flash(&sign_image(&new, &other_key), Slot::B, secret, |_, _| {}).map_err(|e| e.to_string());
        tester.request("DiagnosticSessionControl (default)", &[0x10, 0x01]).unwrap();
        let good = tester.flash(&sign_image(&new, &key), Slot::B, secret, |_, _| {});
        let reset = tester.request("ECUReset", &[0x11, 0x01]);
        (forged, good, reset)
    })
    .unwrap();
    let (forged, good, reset) = r.session;
    let console = &r.run.console;
    assert_eq!(
        forged.unwrap_err(),
        "the ECU's check refused the image: its signature does not verify under the ECU's key (the active weights keep driving)"
    );
    let report = good.unwrap_or_else(|e| panic!("{e}\n{console}"));
    assert_eq!(reset.unwrap(), [0x51, 0x01]);
    println!(
        "uds: {} bytes in {} blocks, {} frames, {:.2} s\n{console}",
        report.bytes,
        report.blocks,
        report.frames,
        report.elapsed.as_secs_f64()
    );
    assert_eq!(r.run.status, Some(0), "{console}");
    assert!(console.contains("reset; slot B drives"), "{console}");
    // Neither the diagnostic mode's stack nor the inference's after it
    // reaches the end of RAM's free part.
    let marks: Vec<(usize, usize)> = console
        .lines()
        .filter_map(|l| l.strip_prefix("ecu: stack high-water mark "))
        .filter_map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            Some((w.first()?.parse().ok()?, w.get(3)?.parse().ok()?))
        })
        .collect();
    assert_eq!(marks.len(), 2, "{console}");
    assert!(marks.iter().all(|(used, free)| used < free), "{marks:?}");
    let crc = Policy::<SCRATCH>::from_bytes(&new).unwrap().blob_crc();
    assert!(console.contains(&format!("crc {crc:08x}")), "the downloaded blob drives\n{console}");
    same_bytes_as_the_host_endpoint(&r.frames, &key, secret);
    assert_decided_as_the_host(&new, &inputs, &r.run.records);
}

/// The boot record on the emulated part: a slot activated over UDS drives
/// again after a power cycle (checked anew); a power loss in the middle of
/// a download into the other slot leaves it driving; a later activation
/// drives after the next cycle, and with that slot damaged in flash the
/// one activated before it drives.
#[test]
fn the_activated_slot_survives_power_cycles_and_a_power_loss_mid_download() {
    use can_bridge::diag::{public_key, sign_image};
    use firmware_core::uds::Slot;
    let calib = calibration_set(ObsKind::Compact, 2000, 3, 1);
    let inputs = calibration_set(ObsKind::Compact, 20, 2, 79);
    let blob_of = |seed| {
        let mut net = FloatNet::mlp(&[64, 64], seed);
        net.fit_normalisation(&calib);
        quantize(&net, &calib).to_blob()
    };
    let (start_up, second, third) = (blob_of(21), blob_of(22), blob_of(23));
    let (key, secret) = ([0x42_u8; 32], 0xC0FF_EE00_u32);
    let image = ecu::build_image().unwrap();
    let dir = ecu::repo().join("target/ecu-qemu/uds-power");
    let pk = public_key(&key);
    let drives = |run: &ecu::Run, blob: &[u8], what: &str| {
        let p = Policy::<SCRATCH>::from_bytes(blob).unwrap();
        let mut s = Box::new(Scratch::<SCRATCH>::new());
        assert_eq!(run.status, Some(0), "{what}\n{}", run.console);
        assert_eq!(run.records.len(), inputs.len(), "{what}\n{}", run.console);
        for (x, got) in inputs.iter().zip(&run.records) {
            let want = p.infer(x, &mut s).unwrap();
            assert_eq!((got.output_q, got.alpha_bits), (want.output_q, want.alpha.to_bits()), "{what}");
        }
    };
    let boot = |blob: Option<&[u8]>, power_off: bool, session: &dyn Fn(&mut PowerTester) -> usize| {
        let r = ecu::run_diagnostic(&image, &dir, blob, &pk, secret, &inputs, true, power_off, session).unwrap();
        (r.run, r.session)
    };
    // The image leaves its diagnostic mode when the tester resets it (its
    // UART has no end of line to see).
    let reset = |t: &mut PowerTester| {
        assert_eq!(t.request("ECUReset", &[0x11, 0x01]).unwrap(), [0x51, 0x01]);
        0
    };
    // 1. The second image into slot B, activated; reset.
    let signed = sign_image(&second, &key);
    let (run, _) = boot(Some(&start_up), false, &|t| {
        t.flash(&signed, Slot::B, secret, |_, _| {}).unwrap();
        t.request("ECUReset", &[0x11, 0x01]).unwrap();
        0
    });
    assert!(run.console.contains("reset; slot B drives"), "{}", run.console);
    drives(&run, &second, "after the download");
    // 2. Power cycled: the record chose slot B, checked again.
    let (run, _) = boot(None, false, &reset);
    assert!(run.console.contains("ecu: boot: record 1 chose slot B"), "{}", run.console);
    drives(&run, &second, "after a power cycle");
    // 3. The power lost two blocks into a download into slot A.
    let third_image = sign_image(&third, &key);
    let (run, chunk) = boot(None, true, &|t| {
        t.unlock(secret).unwrap();
        let chunk = t.request_download(Slot::A, third_image.len()).unwrap();
        for (k, part) in third_image.chunks(chunk).take(2).enumerate() {
            t.transfer(k as u8 + 1, part).unwrap();
        }
        chunk
    });
    assert!(run.records.is_empty(), "killed before its inputs\n{}", run.console);
    // Slot A in flash holds the two blocks, erased after them.
    let part = std::fs::read(dir.join("weights.bin")).unwrap();
    let a = &part[4..4 + third_image.len()];
    assert_eq!(&a[..2 * chunk], &third_image[..2 * chunk], "the two blocks reached flash");
    assert!(a[2 * chunk..].iter().all(|&b| b == 0xFF), "nothing after them");
    let (run, _) = boot(None, false, &reset);
    assert!(run.console.contains("ecu: boot: record 1 chose slot B"), "{}", run.console);
    drives(&run, &second, "after the power loss");
    // 4. The third image into slot A, activated; power cycled: record 2.
    let (run, _) = boot(None, false, &|t| {
        t.flash(&third_image, Slot::A, secret, |_, _| {}).unwrap();
        reset(t)
    });
    drives(&run, &third, "after the second download");
    let (run, _) = boot(None, false, &reset);
    assert!(run.console.contains("ecu: boot: record 2 chose slot A"), "{}", run.console);
    drives(&run, &third, "after the second power cycle");
    // 5. One byte of slot A damaged in flash: refused, slot B drives.
    let mut part = std::fs::read(dir.join("weights.bin")).unwrap();
    part[4 + 100] ^= 0x01;
    std::fs::write(dir.join("weights.bin"), &part).unwrap();
    let (run, _) = boot(None, false, &reset);
    assert!(
        run.console.contains("ecu: boot: record 2 (slot A) refused: the image's signature does not verify")
            && run.console.contains("ecu: boot: record 1 chose slot B"),
        "{}",
        run.console
    );
    drives(&run, &second, "with slot A damaged");
}

/// The tester's frames of the QEMU run fed to firmware-core's endpoint on
/// the host: every frame the host answers equals the image's, in order.
/// The seeds are the image's own (its entropy is its clock's), read from
/// its SecurityAccess responses; nothing else in the exchange depends on
/// time or chance.
/// Online fine-tuning with the ECU image on the emulated Cortex-M4 as its
/// ECU: after each episode the new weights go over the image's UART (an
/// slcan line) into its inactive slot, B and then A, where the image's own
/// check and activation take them and its boot record keeps them; after
/// the tester's reset the image drives with the last weights learned, bit
/// for bit as the host computes them.
#[test]
fn an_online_fine_tune_flashes_the_ecu_image_between_episodes() {
    use can_bridge::diag::public_key;
    use hugdrl_rl::config::{training_reward, TrainConfig};
    use hugdrl_rl::train::Trainer;
    use hugdrl_session::online::{finetune_online, EcuTarget, OnlineConfig};
    use hugdrl_sim::human::{GuidanceMode, ParticipantParams, Proficiency, Qualification, SimulatedParticipant};
    let dir = ecu::repo().join("target/ecu-qemu/online");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("ecu")).unwrap();
    let cpu = candle_core::Device::Cpu;
    let mut t = Trainer::new(TrainConfig { max_steps: 300, episodes: 50, seed: 5, ..TrainConfig::default() }, &cpu)
        .expect("trainer");
    t.set_checkpoint(dir.join("base/checkpoint.bin"));
    t.run(&mut |_| {}).expect("base run");
    // The image starts with the base's weights in slot A.
    t.state.agent = t.agent.state();
    let (start_up, _) = hugdrl_rl::job::export(&t.float_policy(), &t.state, &dir.join("base/policy.hgdl")).unwrap();
    let (key, secret) = ([0x42_u8; 32], 0xC0FF_EE00_u32);
    let online = OnlineConfig {
        base: dir.join("base/checkpoint.bin"),
        out: dir.join("online"),
        plan: hugdrl_session::SessionPlan {
            scenario: 0,
            seed: 9,
            episodes: 3,
            sim: hugdrl_sim::SimConfig { reward: training_reward(), ..hugdrl_sim::SimConfig::default() },
            max_steps: 120,
        },
        method: hugdrl_rl::td3::Method::HugDrl,
        updates_per_transition: 1,
        key,
        secret,
    };
    let person = SimulatedParticipant::new(
        ParticipantParams::draw(Proficiency::Proficient, Qualification::Qualified, 3),
        GuidanceMode::Continuous,
        3,
    );
    let inputs = calibration_set(ObsKind::Compact, 20, 2, 79);
    let image = ecu::build_image().unwrap();
    let r = ecu::run_diagnostic(
        &image,
        &dir.join("ecu"),
        Some(&start_up),
        &public_key(&key),
        secret,
        &inputs,
        true,
        false,
        |tester: &mut PowerTester| {
            let report = finetune_online(&online, person, &cpu, EcuTarget::Remote(&mut *tester));
            (report, tester.request("ECUReset", &[0x11, 0x01]))
        },
    )
    .unwrap();
    let console = &r.run.console;
    let (report, reset) = r.session;
    let report = report.unwrap_or_else(|e| panic!("{e}\n{console}"));
    assert_eq!(reset.unwrap(), [0x51, 0x01]);
    let e = &report.episodes;
    assert_eq!(e.len(), 3);
    assert_eq!((e[0].weights_id, e[1].weights_id, e[2].weights_id), (report.base_id, e[0].next_id, e[1].next_id));
    assert!(e[0].flash.is_some() && e[1].flash.is_some() && e[2].flash.is_none(), "{e:?}");
    println!("online: downloads {:?}\n{console}", e.iter().filter_map(|x| x.flash).collect::<Vec<_>>());
    // Downloads into B, then A, which drives after the reset; nothing refused.
    assert!(console.contains("0 negative, 0 transport errors, 0 bad lines, reset; slot A drives"), "{console}");
    let last = std::fs::read(dir.join(format!("online/weights/{:08x}.hgdl", e[1].next_id))).unwrap();
    let p = Policy::<SCRATCH>::from_bytes(&last).unwrap();
    assert!(console.contains(&format!("crc {:08x}", p.blob_crc())), "the last weights drive\n{console}");
    assert_decided_as_the_host(&last, &inputs, &r.run.records);
}

/// Each record the image wrote equals the host's inference with `blob`.
fn assert_decided_as_the_host(blob: &[u8], inputs: &[Vec<f32>], records: &[ecu::Record]) {
    let p = Policy::<SCRATCH>::from_bytes(blob).unwrap();
    let mut s = Box::new(Scratch::<SCRATCH>::new());
    assert_eq!(records.len(), inputs.len());
    for (x, got) in inputs.iter().zip(records) {
        let want = p.infer(x, &mut s).unwrap();
        assert_eq!(
            (got.output_q, got.alpha_bits, got.angle_bits),
            (want.output_q, want.alpha.to_bits(), want.angle_deg.to_bits())
        );
    }
}

fn same_bytes_as_the_host_endpoint(frames: &[(bool, Vec<u8>)], key: &[u8; 32], secret: u32) {
    use can_bridge::diag::{public_key, Ed25519Verifier, RamSlots};
    use firmware_core::diag::Endpoint;
    use firmware_core::isotp::IsoTpConfig;
    use firmware_core::uds::{Slot, UdsConfig, UdsServer};
    let cfg = UdsConfig { secret, max_block: 1024, ..UdsConfig::DEFAULT };
    let server = UdsServer::new(cfg, RamSlots::new((1 << 19) - 4), Ed25519Verifier::new(public_key(key)), Slot::A);
    let mut host: Box<Endpoint<RamSlots, Ed25519Verifier, SCRATCH, 1024>> =
        Box::new(Endpoint::new(IsoTpConfig::CLASSIC, server));
    // The image's seeds, in order: single frames 06 67 01 s s s s.
    let mut seeds = frames
        .iter()
        .filter(|(t, f)| !t && f.len() >= 7 && f[..3] == [0x06, 0x67, 0x01])
        .map(|(_, f)| u32::from_be_bytes([f[3], f[4], f[5], f[6]]));
    let (mut sent, mut compared) = (0, 0);
    let mut k = 0;
    while k < frames.len() {
        let (to_ecu, frame) = &frames[k];
        assert!(to_ecu, "frame {k}: the image answered before the tester asked");
        let seed_request = frame.len() >= 3 && frame[..3] == [0x02, 0x27, 0x01];
        let entropy = if seed_request { seeds.next().unwrap_or(0) } else { 0 };
        let want: Vec<Vec<u8>> = host.on_frame(0, frame, entropy).iter().map(|f| f.data().to_vec()).collect();
        let got: Vec<Vec<u8>> = frames[k + 1..].iter().take_while(|(t, _)| !t).map(|(_, f)| f.clone()).collect();
        assert_eq!(got, want, "frame {k} {frame:02X?}: the image's answer differs from the host endpoint's");
        sent += 1;
        compared += got.len();
        k += 1 + got.len();
    }
    println!("uds: {sent} tester frames; the image's {compared} answers bit for bit the host endpoint's, silence where it is silent");
    // Two downloads' flow controls and responses.
    assert!(sent > 2000 && compared > 40, "{sent} frames, {compared} answers");
}
