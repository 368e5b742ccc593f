//! Quantisation-aware training (`quant_aware`): the policy a run exports
//! has every weight on the int8 grid and carries its learned activation
//! ranges, a resumed run goes on computing on them from the unrounded
//! weights it kept, and the flag changes what is learned.

use hugdrl_policy::{gptq::channel_scales, FloatLayer, FloatNet};
use hugdrl_rl::config::TrainConfig;
use hugdrl_rl::train::Trainer;

/// Every Dense and Conv2d weight of `f` is s·k, s its channel's
/// max|w|/127, k an integer in −127..=127; returns how many weights.
fn on_grid(f: &FloatNet) -> Result<usize, String> {
    let mut n = 0;
    for layer in &f.layers {
        let (weights, out) = match layer {
            FloatLayer::Dense { weights, out_features, .. } => (weights, *out_features),
            FloatLayer::Conv2d { weights, out_channels, .. } => (weights, *out_channels),
            _ => continue,
        };
        let scales = channel_scales(weights, out);
        let per = weights.len() / out;
        for (k, &w) in weights.iter().enumerate() {
            let q = w / scales[k / per];
            if (q - q.round()).abs() > 1e-3 || q.abs() > 127.001 {
                return Err(format!("weight {k} = {w} is {q} levels"));
            }
        }
        n += weights.len();
    }
    Ok(n)
}

#[test]
fn a_quant_aware_run_exports_its_grid_and_resumes_on_it() {
    let device = candle_core::Device::Cpu;
    let dir = hugdrl_sim::io::scratch_dir("quant-aware").expect("scratch");
    let mut cfg = TrainConfig { max_steps: 400, seed: 5, quant_aware: true, ..TrainConfig::default() };
    cfg.td3.learning_starts = 100;
    let mut t = Trainer::new(cfg.clone(), &device).expect("trainer");
    t.set_checkpoint(dir.join("checkpoint.bin"));
    t.run(&mut |_| {}).expect("run");
    let f = t.float_policy();
    assert_eq!(on_grid(&f), Ok(27 * 64 + 64 * 64 + 64));
    assert!(t.agent.actor.int8_weights());

    let float = {
        let mut t = Trainer::new(TrainConfig { quant_aware: false, ..cfg }, &device).expect("trainer");
        t.run(&mut |_| {}).expect("run");
        t.float_policy()
    };
    assert!(on_grid(&float).is_err(), "a float run's weights are not on the grid");
    let x = vec![0.2_f32; f.input_len()];
    assert_ne!(f.alpha(&x), float.alpha(&x), "the flag changes what is learned");

    let back = Trainer::resume(&dir.join("checkpoint.bin"), &device).expect("resume");
    assert!(back.state.config.quant_aware && back.agent.actor.int8_weights());
    assert_eq!(back.state.agent.nets, t.state.agent.nets, "the unrounded weights were kept");
    assert_eq!(back.float_policy().alpha(&x), f.alpha(&x));
    // The activations' learned ranges: the input's and both hidden layers', kept by the checkpoint.
    let ranges = &f.act_ranges;
    assert_eq!(ranges.iter().map(Option::is_some).collect::<Vec<_>>(), [true, true, true, false], "{ranges:?}");
    assert!(ranges[1..3].iter().flatten().all(|&(lo, hi)| lo == 0.0 && hi > 0.0), "ReLU outputs: {ranges:?}");
    assert_eq!(back.float_policy().act_ranges, f.act_ranges);
    assert!(float.act_ranges.is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}
