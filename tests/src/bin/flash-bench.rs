//! `cargo run --release -p hugdrl-tests --bin flash-bench [-- --write docs/benchmarks.md]`
//!
//! New weights over CAN in the HIL VM: `can-bridge flash`'s whole UDS
//! download of the paper CNN's image over CAN FD and of the compact MLP's
//! over classic CAN, through firmware-core's ISO-TP against the kernel's
//! (the same tester over `isotp:` sockets), and can-utils' `isotpsend`
//! moving as many TransferData-sized messages, in interleaved rounds
//! (`tests/hil/suite.sh`, `bench flash`).

use anyhow::{ensure, Context, Result};
use hugdrl_sim::io::replace_section;
use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

/// The target: firmware-core's download within 1.2× of the kernel's ISO-TP
/// doing the same.
const RATIO_TARGET: f64 = 1.2;

/// `elapsed_us N exit C` of `hil-sim time`.
fn elapsed_s(text: &str) -> Option<f64> {
    let l = text.lines().find(|l| l.starts_with("elapsed_us "))?;
    let mut w = l.split_whitespace().skip(1);
    let us: f64 = w.next()?.parse().ok()?;
    (w.nth(1) == Some("0")).then_some(us / 1e6)
}

/// `flashed N bytes into slot S in B blocks, F frames, T s: …`.
fn flash_report(text: &str) -> Option<(u64, u64, u64, f64)> {
    let l = text.lines().find(|l| l.starts_with("flashed "))?;
    let w: Vec<&str> = l.split_whitespace().collect();
    let num = |i: usize| w.get(i).map(|v| v.trim_end_matches(',').trim_end_matches(':'));
    Some((num(1)?.parse().ok()?, num(7)?.parse().ok()?, num(9)?.parse().ok()?, num(11)?.parse().ok()?))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

struct Case {
    name: &'static str,
    link: &'static str,
    file: &'static str,
}

fn main() -> Result<()> {
    let write = std::env::args().skip_while(|a| a != "--write").nth(1);
    let repo = hugdrl_tests::ecu::repo();
    let dir = repo.join("target/hil/flash-bench");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let status =
        Command::new("bash").arg(repo.join("tests/hil/run-vm.sh")).arg(&dir).args(["bench", "flash"]).status()?;
    ensure!(status.success(), "the HIL VM bench failed (see {})", dir.display());
    let b = dir.join("bench");
    let read = |p: &str| std::fs::read_to_string(b.join(p)).with_context(|| format!("{}/{p}", b.display()));
    let cases = [
        Case { name: "paper CNN (1×45×80 → … → 1)", link: "CAN FD, 64-byte frames, BRS", file: "cnn.fd" },
        Case { name: "compact MLP (27→64→64→1)", link: "classic CAN, 8-byte frames", file: "mlp.classic" },
    ];
    let rounds = (1..).take_while(|i| b.join(format!("flash.cnn.fd.{i}.txt")).exists()).count();
    let mut body = String::new();
    let _ = writeln!(
        body,
        "Measured by `cargo run --release -p hugdrl-tests --bin flash-bench -- --write docs/benchmarks.md`, in the HIL VM (QEMU TCG, 2 vCPUs, vcan), on this project's 2-vCPU AMD EPYC machine.\n\n\
         **New weights over CAN.** `can-bridge flash` runs the whole UDS download against the `ecu` process (default and programming \
         sessions, seed and key, RequestDownload, TransferData in 4095-byte messages each answered by the ECU, RequestTransferExit, \
         the check routine — Ed25519 over the blob, then its CRC and layout — and the activation), once through firmware-core's ISO-TP \
         on a raw CAN socket and once through the kernel's ISO-TP sockets (`--interface isotp:vcan0`: the kernel segments, paces \
         and reassembles, as for `isotpsend`), alternately, {rounds} rounds; the ECU's flow controls ask for blocks of 32, STmin 0. \
         Target: firmware-core's within {RATIO_TARGET}× of the kernel's. Beside them, can-utils' `isotpsend` moving as many 4095-byte \
         messages to `isotprecv` (block size 32) on ids the ECU ignores: this can-utils (Debian 12's) has no `-l`, so it is one \
         process per message, and the same number of processes each sending one single frame gives their start-up cost. Every \
         figure is from process start to exit (`hil-sim time`).\n"
    );
    let _ = writeln!(
        body,
        "| image | link | bytes | TransferData messages | frames | firmware-core ISO-TP, median (range) | kernel ISO-TP, median (range) | ratio, median | ratio, worst round | target ≤ {RATIO_TARGET}× | `isotpsend` × messages, median | of which process start-up (single frames), median | firmware-core ÷ (`isotpsend` − start-up) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    let mut verdicts = Vec::new();
    for c in &cases {
        let (mut ours, mut kernel, mut ratios, mut send, mut sf) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut report = None;
        for i in 1..=rounds {
            let timed = |kind: &str| -> Result<(String, f64)> {
                let f = format!("{kind}.{}.{i}.txt", c.file);
                let t = read(&f)?;
                let s = elapsed_s(&t).with_context(|| format!("{f}: no time or a failed run:\n{t}"))?;
                Ok((t, s))
            };
            let (ft, fs) = timed("flash")?;
            report =
                Some(flash_report(&ft).with_context(|| format!("flash.{}.{i}.txt: no flash report:\n{ft}", c.file))?);
            let (kt, ks) = timed("kernel")?;
            ensure!(flash_report(&kt).is_some(), "kernel.{}.{i}.txt: no flash report:\n{kt}", c.file);
            ours.push(fs);
            kernel.push(ks);
            ratios.push(fs / ks);
            send.push(timed("isotpsend")?.1);
            sf.push(timed("isotpsend-sf")?.1);
        }
        let (bytes, blocks, frames, _) = report.with_context(|| format!("no rounds of {}", c.file))?;
        let range = |v: &[f64]| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(0.0, f64::max);
            format!("{lo:.3}–{hi:.3} s")
        };
        let worst = ratios.iter().copied().fold(0.0, f64::max);
        let (or, kr) = (range(&ours), range(&kernel));
        let (om, km, rm) = (median(&mut ours), median(&mut kernel), median(&mut ratios));
        let (sm, sfm) = (median(&mut send), median(&mut sf));
        let met = rm <= RATIO_TARGET;
        verdicts.push(format!("{}: {rm:.2}× ({})", c.file, if met { "met" } else { "not met" }));
        let _ = writeln!(
            body,
            "| {} | {} | {bytes} | {blocks} | {frames} | {om:.3} s ({or}) | {km:.3} s ({kr}) | {rm:.2}× | {worst:.2}× | {} | {sm:.3} s | {sfm:.3} s | {:.2}× |",
            c.name,
            c.link,
            if met { "met" } else { "**not met**" },
            om / (sm - sfm)
        );
    }
    print!("{body}");
    eprintln!("{}", verdicts.join("; "));
    if let Some(path) = write {
        let path = Path::new(&path);
        let doc = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
        std::fs::write(path, replace_section(&doc, "flash-bench", &body))?;
    }
    Ok(())
}
