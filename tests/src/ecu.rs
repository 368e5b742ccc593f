//! Build the ECU image and run it in `qemu-system-arm -M mps2-an386`.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Bytes per output record of the ECU image.
pub const RECORD: usize = 20;

/// The repository root.
#[must_use]
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// Builds the ECU image (firmware profile) in its own target directory, so
/// that it shares no build lock with a cargo that runs the caller.
///
/// # Errors
/// When cargo cannot be run or the build fails.
pub fn build_image() -> anyhow::Result<PathBuf> {
    build("ecu-qemu", &[])
}

/// The `deploy` build of the ECU image without its diagnostic mode: the DSP
/// plan only, no formatted console (what a production image's inference
/// costs in flash).
///
/// # Errors
/// When cargo cannot be run or the build fails.
pub fn build_deploy_image() -> anyhow::Result<PathBuf> {
    build("ecu-deploy", &["--no-default-features", "--features", "deploy"])
}

/// The `deploy` build with the diagnostic mode: the inference and what takes
/// new weights over the bus (ISO-TP, UDS, the Ed25519 check, slcan).
///
/// # Errors
/// When cargo cannot be run or the build fails.
pub fn build_deploy_uds_image() -> anyhow::Result<PathBuf> {
    build("ecu-deploy-uds", &["--features", "deploy"])
}

/// The ECU image with ARM's CMSIS-NN beside firmware-core (the `cmsis-nn`
/// feature, no diagnostic mode), CMSIS-NN from `cmsis_nn` compiled with
/// arm-none-eabi-gcc at `opt` (`-O2`, `-Ofast`).
///
/// # Errors
/// When cargo cannot be run or the build fails.
pub fn build_cmsis_image(cmsis_nn: &Path, opt: &str) -> anyhow::Result<PathBuf> {
    let dir = format!("ecu-cmsis{opt}");
    let env = [("CMSIS_NN_DIR", cmsis_nn.as_os_str()), ("CMSIS_NN_OPT", opt.as_ref())];
    build_with(&dir, &["--no-default-features", "--features", "cmsis-nn"], &env)
}

fn build(dir: &str, extra: &[&str]) -> anyhow::Result<PathBuf> {
    build_with(dir, extra, &[])
}

fn build_with(dir: &str, extra: &[&str], env: &[(&str, &std::ffi::OsStr)]) -> anyhow::Result<PathBuf> {
    let target_dir = repo().join("target").join(dir);
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .envs(env.iter().copied())
        .current_dir(repo())
        .args(["build", "--quiet", "--locked", "-p", "ecu-image", "--profile", "firmware"])
        .args(["--target", "thumbv7em-none-eabihf"])
        .args(extra)
        .arg("--target-dir")
        .arg(&target_dir)
        .status()?;
    anyhow::ensure!(status.success(), "building the ECU image failed");
    Ok(target_dir.join("thumbv7em-none-eabihf/firmware/ecu-image"))
}

/// One decision as the ECU reported it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Record {
    /// The network's integer output (`Inference::output_q`).
    pub output_q: i32,
    /// α, f32 bits.
    pub alpha_bits: u32,
    /// Angle, f32 bits.
    pub angle_bits: u32,
    /// SysTick ticks of the default (DSP) kernel.
    pub ticks: u32,
    /// SysTick ticks of the portable kernel (0 where not run).
    pub portable_ticks: u32,
}

/// The result of one QEMU run.
#[derive(Clone, Debug)]
pub struct Run {
    /// Exit status of QEMU (the firmware's).
    pub status: Option<i32>,
    /// Console (semihosting) output.
    pub console: String,
    /// One record per input.
    pub records: Vec<Record>,
    /// Wall time, s.
    pub wall_s: f64,
}

impl Run {
    /// Instructions per SysTick tick from the image's calibration loop.
    #[must_use]
    pub fn instructions_per_tick(&self) -> Option<f64> {
        let line = self.console.lines().find(|l| l.starts_with("ecu: calibration:"))?;
        let ticks: f64 = line.split_whitespace().nth(2)?.parse().ok()?;
        Some(200_000.0 / ticks)
    }

    /// The stack high-water mark the image reported, bytes.
    #[must_use]
    pub fn stack_bytes(&self) -> Option<usize> {
        let line = self.console.lines().find(|l| l.starts_with("ecu: stack high-water mark"))?;
        line.split_whitespace().nth(4)?.parse().ok()
    }
}

/// Bytes of the image's weight partition.
pub const PARTITION_BYTES: usize = 1 << 20;

/// `dir/weights.bin`: the weight partition's image (u32 LE length, then the
/// blob, the rest erased flash, `FF`), which QEMU's loader places at the
/// WEIGHTS region and the image's diagnostic mode writes back to.
fn write_partition(dir: &Path, blob: &[u8]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut part = u32::try_from(blob.len())?.to_le_bytes().to_vec();
    part.extend_from_slice(blob);
    anyhow::ensure!(part.len() <= PARTITION_BYTES, "{} bytes exceed the 1 MiB weight partition", part.len());
    part.resize(PARTITION_BYTES, 0xFF);
    std::fs::write(dir.join("weights.bin"), &part)?;
    Ok(())
}

/// The records the image wrote to `dir/outputs.bin` (none if it wrote none).
fn read_records(dir: &Path) -> Vec<Record> {
    let bytes = std::fs::read(dir.join("outputs.bin")).unwrap_or_default();
    let word = |r: &[u8], i: usize| u32::from_le_bytes([r[i], r[i + 1], r[i + 2], r[i + 3]]);
    bytes
        .chunks_exact(RECORD)
        .map(|r| Record {
            output_q: word(r, 0) as i32,
            alpha_bits: word(r, 4),
            angle_bits: word(r, 8),
            ticks: word(r, 12),
            portable_ticks: word(r, 16),
        })
        .collect()
}

/// Writes `blob` into the weight partition and `inputs` over semihosting,
/// boots `image` in QEMU (with `-icount shift=0` when `icount`), and reads
/// the records back.
///
/// # Errors
/// I/O errors, or QEMU missing (`scripts/setup.sh` installs it).
pub fn run(image: &Path, dir: &Path, blob: &[u8], inputs: &[Vec<f32>], icount: bool) -> anyhow::Result<Run> {
    write_partition(dir, blob)?;
    let raw: Vec<u8> = inputs.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(dir.join("inputs.bin"), raw)?;
    let _ = std::fs::remove_file(dir.join("outputs.bin"));
    let start = std::time::Instant::now();
    let mut cmd = Command::new("qemu-system-arm");
    cmd.current_dir(dir)
        .args(["-M", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none", "-serial", "none"])
        .args(["-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(image)
        .args(["-device", "loader,file=weights.bin,addr=0x00100000"]);
    if icount {
        cmd.args(["-icount", "shift=0"]);
    }
    let out = cmd.output().map_err(|e| anyhow::anyhow!("qemu-system-arm: {e} (scripts/setup.sh installs it)"))?;
    let console = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let records = read_records(dir);
    Ok(Run { status: out.status.code(), console, records, wall_s: start.elapsed().as_secs_f64() })
}

/// Sizes of the image's sections, bytes: (.vector_table + .text, .rodata,
/// .data + .bss).
///
/// # Errors
/// The file is not a 32-bit little-endian ELF.
pub fn section_sizes(image: &Path) -> anyhow::Result<(u64, u64, u64)> {
    let b = std::fs::read(image)?;
    anyhow::ensure!(b.len() > 52 && &b[..4] == b"\x7fELF" && b[4] == 1 && b[5] == 1, "not an ELF32 LE file");
    let u16_at = |o: usize| u64::from(u16::from_le_bytes([b[o], b[o + 1]]));
    let u32_at = |o: usize| u64::from(u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]));
    let (shoff, shentsize, shnum, shstrndx) =
        (u32_at(32) as usize, u16_at(46) as usize, u16_at(48) as usize, u16_at(50) as usize);
    let sh = |i: usize| shoff + i * shentsize;
    let strtab = u32_at(sh(shstrndx) + 16) as usize;
    let (mut text, mut rodata, mut ram) = (0, 0, 0);
    for i in 0..shnum {
        let name_off = strtab + u32_at(sh(i)) as usize;
        let name: String = b[name_off..].iter().take_while(|&&c| c != 0).map(|&c| c as char).collect();
        let size = u32_at(sh(i) + 20);
        match name.as_str() {
            ".vector_table" | ".text" => text += size,
            ".rodata" => rodata += size,
            ".data" | ".bss" | ".uninit" => ram += size,
            _ => {}
        }
    }
    Ok((text, rodata, ram))
}

/// Instructions executed per function, from one run of `image` on one
/// input under QEMU's translation-block trace (`-d in_asm,exec,nochain`:
/// every block's instructions, and every block executed, with the symbol it
/// starts in). Exact counts, not samples; includes the image's start-up and,
/// for the first inputs, the portable plan's run as well.
///
/// # Errors
/// I/O errors, or QEMU missing.
pub fn profile(image: &Path, dir: &Path, blob: &[u8], input: &[f32]) -> anyhow::Result<Vec<(String, u64)>> {
    use std::collections::HashMap;
    use std::io::BufRead;
    write_partition(dir, blob)?;
    std::fs::write(dir.join("inputs.bin"), input.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>())?;
    let trace = dir.join("trace.log");
    let status = Command::new("qemu-system-arm")
        .current_dir(dir)
        .args(["-M", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none", "-serial", "none"])
        .args(["-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(image)
        .args(["-device", "loader,file=weights.bin,addr=0x00100000", "-d", "in_asm,exec,nochain", "-D"])
        .arg(&trace)
        .stdout(std::process::Stdio::null())
        .status()
        .map_err(|e| anyhow::anyhow!("qemu-system-arm: {e} (scripts/setup.sh installs it)"))?;
    anyhow::ensure!(status.success(), "the traced ECU run failed: {status}");
    // Block start → (symbol, instructions); then executions per block.
    let mut blocks: HashMap<u64, (String, u64)> = HashMap::new();
    let mut execs: HashMap<u64, u64> = HashMap::new();
    let (mut symbol, mut current) = (String::new(), None::<u64>);
    for line in std::io::BufReader::new(std::fs::File::open(&trace)?).lines() {
        let line = line?;
        if let Some(s) = line.strip_prefix("IN: ") {
            symbol = s.trim().to_string();
            current = None;
        } else if let Some(pc) =
            line.strip_prefix("0x").and_then(|l| l.get(..8)).and_then(|h| u64::from_str_radix(h, 16).ok())
        {
            // A block translated again (same start) is counted afresh.
            let start = match current {
                Some(s) => s,
                None => {
                    blocks.insert(pc, (symbol.clone(), 0));
                    current = Some(pc);
                    pc
                }
            };
            if let Some(b) = blocks.get_mut(&start) {
                b.1 += 1;
            }
        } else if line.starts_with("Trace ") {
            current = None;
            // "Trace 0: 0xHOST [flags/PC/...] sym"
            if let Some(pc) =
                line.split('[').nth(1).and_then(|r| r.split('/').nth(1)).and_then(|h| u64::from_str_radix(h, 16).ok())
            {
                *execs.entry(pc).or_default() += 1;
            }
        } else if line.trim().is_empty() {
            current = None;
        }
    }
    let _ = std::fs::remove_file(&trace);
    let mut per: HashMap<String, u64> = HashMap::new();
    for (pc, n) in execs {
        if let Some((sym, len)) = blocks.get(&pc) {
            *per.entry(sym.clone()).or_default() += n * len;
        }
    }
    let mut v: Vec<_> = per.into_iter().map(|(s, n)| (demangle(&s), n)).collect();
    v.sort_by_key(|e| std::cmp::Reverse(e.1));
    Ok(v)
}

/// A Rust legacy-mangled symbol (`_ZN…E`) as a path without its hash;
/// anything else unchanged.
#[must_use]
pub fn demangle(sym: &str) -> String {
    let Some(mut rest) = sym.strip_prefix("_ZN") else { return sym.to_string() };
    let mut parts = Vec::new();
    while let Some(len_end) = rest.find(|c: char| !c.is_ascii_digit()) {
        let Ok(len) = rest[..len_end].parse::<usize>() else { break };
        let Some(part) = rest.get(len_end..len_end + len) else { break };
        parts.push(part);
        rest = &rest[len_end + len..];
    }
    if parts.last().is_some_and(|p| p.len() == 17 && p.starts_with('h')) {
        parts.pop();
    }
    let path = parts.join("::");
    [("$LT$", "<"), ("$GT$", ">"), ("$u20$", " "), ("$RF$", "&"), ("$C$", ","), ("..", "::")]
        .iter()
        .fold(path, |p, (from, to)| p.replace(from, to))
}

#[cfg(test)]
mod tests {
    #[test]
    fn demangles_legacy_symbols() {
        assert_eq!(
            super::demangle("_ZN13firmware_core6policy4fast5dense17hfe0a1610899090cfE"),
            "firmware_core::policy::fast::dense"
        );
        assert_eq!(
            super::demangle("_ZN13firmware_core6policy15Policy$LT$_$GT$10infer_with17h4bdeede599182047E"),
            "firmware_core::policy::Policy<_>::infer_with"
        );
        assert_eq!(super::demangle("hugdrl_mac_4x1"), "hugdrl_mac_4x1");
    }
}

/// The diagnostic mode's run: the image answered a tester on its UART.
#[derive(Debug)]
pub struct DiagnosticRun<T> {
    /// What the tester's session returned.
    pub session: T,
    /// QEMU's exit status, console and records, as [`run`]'s.
    pub run: Run,
    /// Every frame's data on the line in order, `true` for the tester's.
    pub frames: Vec<(bool, Vec<u8>)>,
}

/// A tester's link that keeps every frame it sends and receives.
#[derive(Debug)]
pub struct Recorded {
    link: can_bridge::slcan_link::SlcanLink,
    /// The frames, `true` for those sent.
    pub frames: Vec<(bool, Vec<u8>)>,
}

impl can_bridge::diag::FrameLink for Recorded {
    fn send(&mut self, data: &[u8]) -> std::io::Result<()> {
        self.frames.push((true, data.to_vec()));
        self.link.send(data)
    }
    fn recv(&mut self, timeout: std::time::Duration) -> std::io::Result<Option<Vec<u8>>> {
        let r = self.link.recv(timeout)?;
        if let Some(f) = &r {
            self.frames.push((false, f.clone()));
        }
        Ok(r)
    }
}

/// Boots `image` with `blob` in slot A (`None`: the partition as the last
/// run left it, a power cycle), the provisioning record (`public_key`,
/// `secret`) and `inputs`, its UART0 on a Unix socket; runs `session` with a
/// tester on that socket (an slcan line); then waits for the image, which
/// runs the inputs on the slot that drives once the tester resets it (the
/// UART has no end of line to see); with `power_off`, QEMU is killed when
/// the session returns instead (the power lost). With `icount`, SysTick counts
/// instructions (one tick per 40) and the image's clock runs at the
/// emulation's speed.
///
/// # Errors
/// I/O errors, QEMU missing, or no socket within 20 s.
#[allow(clippy::too_many_arguments)]
pub fn run_diagnostic<T>(
    image: &Path,
    dir: &Path,
    blob: Option<&[u8]>,
    public_key: &[u8; 32],
    secret: u32,
    inputs: &[Vec<f32>],
    icount: bool,
    power_off: bool,
    session: impl FnOnce(&mut can_bridge::diag::Tester<can_bridge::diag::Frames<Recorded>>) -> T,
) -> anyhow::Result<DiagnosticRun<T>> {
    match blob {
        Some(b) => write_partition(dir, b)?,
        None => anyhow::ensure!(dir.join("weights.bin").exists(), "{}: no partition from a run before", dir.display()),
    }
    let mut provision = public_key.to_vec();
    provision.extend_from_slice(&secret.to_le_bytes());
    std::fs::write(dir.join("uds.bin"), provision)?;
    let raw: Vec<u8> = inputs.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(dir.join("inputs.bin"), raw)?;
    let _ = std::fs::remove_file(dir.join("outputs.bin"));
    let sock = dir.join("uart0.sock");
    let _ = std::fs::remove_file(&sock);
    let start = std::time::Instant::now();
    let mut cmd = Command::new("qemu-system-arm");
    cmd.current_dir(dir)
        .args(["-M", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none", "-serial"])
        .arg(format!("unix:{},server=on,wait=on", sock.display()))
        .args(["-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(image)
        .args(["-device", "loader,file=weights.bin,addr=0x00100000"]);
    if icount {
        cmd.args(["-icount", "shift=0"]);
    }
    let mut child = cmd
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| anyhow::anyhow!("qemu-system-arm: {e} (scripts/setup.sh installs it)"))?;
    // QEMU waits for the line's client before it starts the image.
    let spec = format!("unix:{}", sock.display());
    let mut tester = loop {
        match can_bridge::slcan_link::SlcanLink::open(&spec, 0x7E0, 0x7E8, false) {
            Ok(link) => {
                let link = Recorded { link, frames: Vec::new() };
                break can_bridge::diag::Tester::new(link, firmware_core::isotp::IsoTpConfig::CLASSIC);
            }
            Err(_) if start.elapsed() < std::time::Duration::from_secs(20) => {
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            Err(e) => anyhow::bail!("{}: no UART socket from QEMU: {e}", sock.display()),
        }
    };
    let session = session(&mut tester);
    if power_off {
        child.kill()?;
    }
    let frames = tester.into_link().frames;
    let out = child.wait_with_output()?;
    let console = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let records = read_records(dir);
    let run = Run { status: out.status.code(), console, records, wall_s: start.elapsed().as_secs_f64() };
    Ok(DiagnosticRun { session, run, frames })
}
