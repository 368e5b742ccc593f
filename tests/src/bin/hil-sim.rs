//! `hil-sim`: the simulator side of the vcan HIL suite.
//!
//! * `prepare DIR`: the policy blob, the in-process reference episode
//!   (`expected.csv`) and the human's steering as a candump log
//!   (`steering.log`, replayed by canplayer in the VM); it also replays that
//!   log in-process and requires the same rows.
//! * `run DIR`: the closed loop over iceoryx2 (`closed_loop.csv`).
//! * `compare A B`: step-for-step equality of two row files.
//! * `isotp-send`, `isotp-recv`: one message through firmware-core's ISO-TP
//!   sender or receiver on a CAN interface, against can-utils' `isotprecv`
//!   and `isotpsend` (the kernel's), with the pacing each side saw.
//! * `uds-abort`: a signed download broken off mid-way (a stalled ISO-TP
//!   message and then S3, or an ECUReset), and what the ECU answers after.
//! * `uds-fault`: a signed download through a fault on the bus (a lost, a
//!   repeated or a bit-flipped consecutive frame, a storm of WAIT flow
//!   controls) or without SecurityAccess, and what the tester is told.

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use hugdrl_tests::hil::{self, read_rows, StepRow};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(name = "hil-sim", about = "simulator side of hugdrl's vcan HIL suite")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// The episode both sides drive (they must agree).
#[derive(clap::Args, Debug, Clone, Copy)]
struct Episode {
    /// Spawn and participant seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Built-in scenario.
    #[arg(long, default_value_t = 0)]
    scenario: usize,
    /// Steps at most.
    #[arg(long, default_value_t = 200)]
    max_steps: u32,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Write policy.hgdl, expected.csv, steering.log and manifest.toml into DIR.
    Prepare {
        dir: PathBuf,
        #[command(flatten)]
        episode: Episode,
        #[arg(long, default_value = "vcan0")]
        interface: String,
        /// The policy blob driving the episode [default: an untrained MLP
        /// drawn from the episode seed].
        #[arg(long)]
        policy: Option<PathBuf>,
    },
    /// Run the closed loop; writes DIR/closed_loop.csv.
    Run {
        dir: PathBuf,
        #[command(flatten)]
        episode: Episode,
        #[arg(long, default_value = "hugdrl")]
        prefix: String,
        /// Re-send an observation after this long without a usable GUIDANCE, ms.
        #[arg(long, default_value_t = 150)]
        retry_ms: u64,
        /// Give up on a step after this long, ms.
        #[arg(long, default_value_t = 10_000)]
        timeout_ms: u64,
    },
    /// Write the weights-over-CAN inputs into DIR: ecu.key.pub, good.img (a
    /// second policy signed with that key), forged.img (the same blob signed
    /// with another key), good.hgdl (its blob, unsigned), good.id (the new
    /// blob's weights id, hex), and third.img and third.id (a third policy,
    /// signed).
    FlashImages { dir: PathBuf },
    /// Write cnn.img into DIR: the paper CNN (1×45×80 → … → 1, int8,
    /// untrained), signed with flash-images' key, for the transfer bench.
    BenchImages { dir: PathBuf },
    /// Send one message (hex bytes) with firmware-core's ISO-TP sender;
    /// prints the frames, the flow controls received and the shortest gap
    /// between consecutive frames of one block.
    IsotpSend {
        #[arg(long, default_value = "vcan0")]
        interface: String,
        /// Id sent on.
        #[arg(long, default_value = "7E0", value_parser = hex_id)]
        tx: u32,
        /// Id of the flow controls.
        #[arg(long, default_value = "7E8", value_parser = hex_id)]
        rx: u32,
        /// 64-byte CAN FD frames.
        #[arg(long)]
        fd: bool,
        /// The message, hex bytes.
        #[arg(required = true)]
        bytes: Vec<String>,
    },
    /// Receive one message with firmware-core's ISO-TP receiver, answering
    /// with a block size and STmin; prints it as hex, then the flow
    /// controls sent and the shortest gap between consecutive frames.
    IsotpRecv {
        #[arg(long, default_value = "vcan0")]
        interface: String,
        /// Id of the message's frames.
        #[arg(long, default_value = "7E0", value_parser = hex_id)]
        rx: u32,
        /// Id the flow controls go on.
        #[arg(long, default_value = "7E8", value_parser = hex_id)]
        tx: u32,
        /// Block size announced (0: no further flow control).
        #[arg(long, default_value_t = 0)]
        bs: u8,
        /// STmin announced, µs.
        #[arg(long, default_value_t = 0)]
        st_min_us: u32,
        /// Give up after, ms.
        #[arg(long, default_value_t = 10_000)]
        timeout_ms: u64,
    },
    /// Start a download of IMAGE into SLOT and break it off after BLOCKS
    /// TransferData blocks; then print the ECU's answer to the next block.
    UdsAbort {
        #[command(flatten)]
        download: Download,
        /// Blocks sent whole before the fault.
        #[arg(long, default_value_t = 1)]
        blocks: usize,
        /// The fault.
        #[arg(long, value_enum)]
        then: Abort,
    },
    /// Download IMAGE into SLOT through FAULT; the download must fail, and
    /// the tester's error is printed.
    UdsFault {
        #[command(flatten)]
        download: Download,
        /// The fault.
        #[arg(long, value_enum)]
        fault: Fault,
    },
    /// Run a command and print its wall time, µs (busybox's `time` has 10 ms).
    Time {
        #[arg(required = true, trailing_var_arg = true, allow_hyphen_values = true)]
        command: Vec<String>,
    },
    /// Compare two row files (the second may be an ECU trace with --ecu-trace).
    Compare {
        expected: PathBuf,
        got: PathBuf,
        #[arg(long)]
        ecu_trace: bool,
    },
}

fn hex_id(s: &str) -> Result<u32, String> {
    u32::from_str_radix(s.trim_start_matches("0x"), 16).map_err(|e| format!("{s:?}: {e}"))
}

/// The shortest gap between consecutive frames of one block (gaps across a
/// flow control excluded), µs, by the sender's clock.
fn min_gap_us(times: &[(std::time::Instant, bool)]) -> u128 {
    times.windows(2).filter(|w| w[0].1 && w[1].1).map(|w| (w[1].0 - w[0].0).as_micros()).min().unwrap_or(0)
}

/// The HIL suite's signing key (fixed, so that a run reproduces byte for
/// byte).
const TEST_KEY: [u8; 32] = [0x5A; 32];

/// The download `uds-abort` and `uds-fault` start.
#[derive(clap::Args, Debug)]
struct Download {
    image: PathBuf,
    #[arg(long, default_value = "vcan0")]
    interface: String,
    /// Slot downloaded into (the inactive one).
    #[arg(long, default_value = "a")]
    slot: String,
    /// SecurityAccess secret, hex.
    #[arg(long, default_value = "0")]
    secret: String,
}

impl Download {
    fn image(&self) -> anyhow::Result<Vec<u8>> {
        std::fs::read(&self.image).with_context(|| format!("{}", self.image.display()))
    }
}

/// How `uds-abort` breaks a download off.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum Abort {
    /// The next TransferData's first frame and one consecutive frame, then
    /// silence past the ECU's N_Cr (1 s) and S3 (5 s).
    Stall,
    /// ECUReset (11 01).
    Reset,
}

fn uds_abort(
    interface: &str,
    image: &[u8],
    slot: &str,
    secret: &str,
    blocks: usize,
    then: Abort,
) -> anyhow::Result<()> {
    use can_bridge::diag::{parse_secret, parse_slot, transfer_request, CanLink, FrameLink, Tester};
    use can_bridge::diag::{REQUEST_ID, RESPONSE_ID};
    use firmware_core::isotp::{IsoTpConfig, Sender, TxStep};
    use firmware_core::uds::sid;
    let slot = parse_slot(slot).with_context(|| format!("--slot {slot:?}: expected a or b"))?;
    let secret = parse_secret(secret).with_context(|| format!("--secret {secret:?}: expected up to 8 hex digits"))?;
    let link = CanLink::open(interface, REQUEST_ID, RESPONSE_ID).with_context(|| format!("--interface {interface}"))?;
    let mut t = Tester::new(link, IsoTpConfig::CLASSIC);
    t.unlock(secret)?;
    let chunk = t.request_download(slot, image.len())?;
    let chunks: Vec<&[u8]> = image.chunks(chunk).collect();
    anyhow::ensure!(chunks.len() > blocks, "--blocks {blocks}: the image has only {} blocks", chunks.len());
    let counter = |k: usize| (k + 1) as u8;
    for (k, part) in chunks.iter().enumerate().take(blocks) {
        t.transfer(counter(k), part)?;
    }
    println!("uds-abort: {blocks} of {} blocks sent", chunks.len());
    let mut t = match then {
        Abort::Stall => {
            // The next block's first frame, its flow control, one
            // consecutive frame; then nothing.
            let mut link = t.into_link();
            let msg = transfer_request(counter(blocks), chunks[blocks]);
            let mut tx = Sender::new(IsoTpConfig::CLASSIC, &msg)?;
            let frame = |tx: &mut Sender<'_>| match tx.poll(0) {
                TxStep::Send(f) => Ok(f.data().to_vec()),
                other => Err(anyhow::anyhow!("block {}: {other:?} instead of a frame", blocks + 1)),
            };
            link.send(&frame(&mut tx)?)?;
            let fc = link.recv(Duration::from_secs(1))?.context("no flow control for the first frame")?;
            tx.on_flow_control(0, &fc)?;
            link.send(&frame(&mut tx)?)?;
            println!("uds-abort: stalled after one consecutive frame of block {}", blocks + 1);
            // Past N_Cr (1 s) and S3 (5 s from the last whole request).
            std::thread::sleep(Duration::from_millis(6_500));
            Tester::new(link, IsoTpConfig::CLASSIC)
        }
        Abort::Reset => {
            let r = t.request("ECUReset", &[sid::RESET, 0x01])?;
            println!("uds-abort: ECUReset answered {r:02X?}");
            t
        }
    };
    match t.transfer(counter(blocks), chunks[blocks]) {
        Ok(()) => anyhow::bail!("TransferData after the fault was accepted"),
        Err(e) => println!("uds-abort: after the fault: {e}"),
    }
    Ok(())
}

/// What `uds-fault` does to a download: the faults that
/// can-bridge/src/diag/tests.rs injects over channels, here on the bus
/// between the tester and the `ecu` process.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Fault {
    /// The first TransferData message's second consecutive frame is never
    /// sent.
    LoseCf,
    /// That frame is sent twice.
    RepeatCf,
    /// That frame is sent with one bit of an image byte flipped (ISO-TP has
    /// no checksum: the signature check must catch it).
    FlipBit,
    /// The ECU's flow control for that message is answered, on the bus and
    /// under the ECU's response id, by [`WAIT_STORM`] WAIT flow controls.
    WaitStorm,
    /// RequestDownload in the programming session without SecurityAccess.
    Locked,
}

/// WAIT flow controls in `--fault wait-storm`: past the tester's limit of
/// 10 in a row (ISO 15765-2 N_WFTmax, firmware-core's `DEFAULT_MAX_WAITS`).
const WAIT_STORM: usize = 16;

/// The tester's CAN link with one fault in the first TransferData message.
struct FaultyLink {
    inner: can_bridge::diag::CanLink,
    /// Puts the storm on the bus as if the ECU sent it.
    injector: can_bridge::diag::CanLink,
    fault: Fault,
    /// Frames of the first TransferData message sent so far.
    sent: usize,
    done: bool,
}

impl can_bridge::diag::FrameLink for FaultyLink {
    fn send(&mut self, data: &[u8]) -> std::io::Result<()> {
        let first_transfer = data.first().map(|b| b >> 4) == Some(1) && data.get(2) == Some(&0x36);
        if self.sent > 0 || first_transfer {
            self.sent += 1;
        }
        // The third frame: the first frame, a consecutive frame, this one.
        if self.done || self.sent != 3 {
            return self.inner.send(data);
        }
        self.done = true;
        match self.fault {
            Fault::LoseCf => Ok(()),
            Fault::RepeatCf => {
                self.inner.send(data)?;
                self.inner.send(data)
            }
            Fault::FlipBit => {
                let mut d = data.to_vec();
                if let Some(b) = d.get_mut(5) {
                    *b ^= 0x01;
                }
                self.inner.send(&d)
            }
            Fault::WaitStorm | Fault::Locked => self.inner.send(data),
        }
    }

    fn recv(&mut self, timeout: Duration) -> std::io::Result<Option<Vec<u8>>> {
        let got = self.inner.recv(timeout)?;
        if self.fault != Fault::WaitStorm || self.done || self.sent != 1 {
            return Ok(got);
        }
        match got {
            // The ECU's clear-to-send is not seen; the storm is, off the bus.
            Some(fc) if fc.first() == Some(&0x30) => {
                self.done = true;
                for _ in 0..WAIT_STORM {
                    self.injector.send(&[0x31, 0, 0, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC])?;
                }
                println!("uds-fault: the ECU's flow control {fc:02X?} answered by {WAIT_STORM} WAITs on the bus");
                self.inner.recv(timeout)
            }
            other => Ok(other),
        }
    }
}

fn uds_fault(interface: &str, image: &[u8], slot: &str, secret: &str, fault: Fault) -> anyhow::Result<()> {
    use can_bridge::diag::{parse_secret, parse_slot, CanLink, Tester};
    use can_bridge::diag::{REQUEST_ID, RESPONSE_ID};
    use firmware_core::isotp::IsoTpConfig;
    use firmware_core::uds::sid;
    let slot = parse_slot(slot).with_context(|| format!("--slot {slot:?}: expected a or b"))?;
    let secret = parse_secret(secret).with_context(|| format!("--secret {secret:?}: expected up to 8 hex digits"))?;
    let open = |tx, rx| CanLink::open(interface, tx, rx).with_context(|| format!("--interface {interface}"));
    let link = FaultyLink {
        inner: open(REQUEST_ID, RESPONSE_ID)?,
        injector: open(RESPONSE_ID, REQUEST_ID)?,
        fault,
        sent: 0,
        done: false,
    };
    // A lost or repeated frame leaves the ECU silent: 1 s is enough to know.
    let mut t = Tester::new(link, IsoTpConfig::CLASSIC).with_timeout(Duration::from_secs(1));
    let result = if fault == Fault::Locked {
        t.request("DiagnosticSessionControl (default)", &[sid::SESSION, 0x01])?;
        t.request("DiagnosticSessionControl (programming)", &[sid::SESSION, 0x02])?;
        t.request_download(slot, image.len()).map(|_| ())
    } else {
        t.flash(image, slot, secret, |_, _| {}).map(|_| ())
    };
    match result {
        Ok(()) => anyhow::bail!("{fault:?}: the download went through"),
        Err(e) => println!("uds-fault: {fault:?}: {e}"),
    }
    Ok(())
}

fn isotp_send(interface: &str, tx: u32, rx: u32, fd: bool, bytes: &[String]) -> anyhow::Result<()> {
    use can_bridge::diag::{CanLink, FrameLink};
    use firmware_core::isotp::{IsoTpConfig, Sender, TxStep};
    let msg: Vec<u8> = bytes
        .iter()
        .flat_map(|b| b.split_whitespace())
        .map(|h| u8::from_str_radix(h, 16).with_context(|| format!("{h:?} is not a hex byte")))
        .collect::<anyhow::Result<_>>()?;
    let cfg = if fd { IsoTpConfig::FD64 } else { IsoTpConfig::CLASSIC };
    let mut link = CanLink::open(interface, tx, rx).with_context(|| format!("--interface {interface}"))?.fd(fd);
    let start = std::time::Instant::now();
    let now = || u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX);
    let mut s = Sender::new(cfg, &msg)?;
    // Each frame's send time, and whether it followed a frame (not a flow control).
    let (mut times, mut fcs, mut after_frame) = (Vec::new(), 0, false);
    loop {
        match s.poll(now()) {
            TxStep::Send(f) => {
                link.send(f.data())?;
                s.confirm(now());
                times.push((std::time::Instant::now(), after_frame));
                after_frame = true;
            }
            TxStep::AwaitFlowControl { until_us } => {
                if let Some(fc) = link.recv(Duration::from_micros(until_us.saturating_sub(now())))? {
                    s.on_flow_control(now(), &fc)?;
                    fcs += 1;
                    after_frame = false;
                }
            }
            TxStep::Sleep { until_us } => std::thread::sleep(Duration::from_micros(until_us.saturating_sub(now()))),
            TxStep::Done => break,
            TxStep::Failed(e) => anyhow::bail!("ISO-TP send: {e}"),
        }
    }
    println!(
        "sent {} bytes in {} frames; {fcs} flow controls; min gap {} us",
        msg.len(),
        times.len(),
        min_gap_us(&times)
    );
    Ok(())
}

fn isotp_recv(interface: &str, rx: u32, tx: u32, bs: u8, st_min_us: u32, timeout_ms: u64) -> anyhow::Result<()> {
    use can_bridge::port::{payload, CanPort};
    use can_bridge::shm::{raw_flags, RawFrame};
    use firmware_core::isotp::{IsoTpConfig, Receiver, RxEvent, StMin};
    let cfg = IsoTpConfig { block_size: bs, st_min: StMin::from_us(st_min_us), ..IsoTpConfig::CLASSIC };
    let port = CanPort::open(interface).with_context(|| format!("--interface {interface}"))?;
    port.set_id_filter(&[rx])?;
    let mut r = Box::new(Receiver::<4095>::new(cfg));
    let start = std::time::Instant::now();
    // The kernel's receive time of each frame, and whether it followed a frame.
    let (mut times, mut fcs, mut after_frame) = (Vec::<(u64, bool)>::new(), 0, false);
    let deadline = start + Duration::from_millis(timeout_ms);
    loop {
        let Some(raw) = port.recv()? else {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            anyhow::ensure!(!left.is_zero() && port.wait_readable(left)?, "no message within {timeout_ms} ms");
            continue;
        };
        if raw.can_id != rx {
            continue;
        }
        times.push((raw.time_ns, after_frame));
        after_frame = true;
        let step = r.on_frame(u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX), payload(&raw));
        if let Some(fc) = step.send {
            // In the frame format the message comes in.
            let mut f = RawFrame {
                can_id: tx,
                len: fc.data().len() as u8,
                flags: raw.flags & raw_flags::FDF,
                ..RawFrame::default()
            };
            if f.flags != 0 {
                f.flags |= raw_flags::BRS;
            }
            f.data.iter_mut().zip(fc.data()).for_each(|(d, s)| *d = *s);
            port.send(&f)?;
            fcs += 1;
            after_frame = false;
        }
        match step.event {
            RxEvent::Complete => break,
            RxEvent::Failed(e) => anyhow::bail!("ISO-TP receive: {e}"),
            RxEvent::Ignored | RxEvent::InProgress => {}
        }
    }
    let gap_us = times.windows(2).filter(|w| w[0].1 && w[1].1).map(|w| (w[1].0 - w[0].0) / 1000).min().unwrap_or(0);
    let hex: Vec<String> = r.message().iter().map(|b| format!("{b:02X}")).collect();
    println!("{}", hex.join(" "));
    println!(
        "received {} bytes in {} frames; {fcs} flow controls; min gap {gap_us} us",
        r.message().len(),
        times.len()
    );
    Ok(())
}

fn write_rows(path: &std::path::Path, rows: &[StepRow]) -> anyhow::Result<()> {
    let mut s = String::from(StepRow::HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(&r.csv());
        s.push('\n');
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Prepare { dir, episode: Episode { seed, scenario, max_steps }, interface, policy } => {
            std::fs::create_dir_all(&dir)?;
            let blob = match &policy {
                Some(p) => std::fs::read(p).with_context(|| format!("--policy {}", p.display()))?,
                None => hil::make_policy(seed),
            };
            std::fs::write(dir.join("policy.hgdl"), &blob)?;
            let (rows, log, hashes) = hil::reference_episode(&blob, hil::participant(seed), scenario, seed, max_steps)?;
            let (again, _, _) = hil::reference_episode(
                &blob,
                hil::Replayed { log: log.clone(), present: true },
                scenario,
                seed,
                max_steps,
            )?;
            anyhow::ensure!(again == rows, "replaying the logged steering in-process changed the episode");
            write_rows(&dir.join("expected.csv"), &rows)?;
            let manifest = hil::manifest(&blob, scenario, seed, &rows, hashes);
            std::fs::write(dir.join("manifest.toml"), toml::to_string(&manifest)?)?;
            std::fs::write(dir.join("steering.log"), hil::steering_log(&log, &interface)?)?;
            let human = rows.iter().filter(|r| r.intervention).count();
            println!("hil-sim: {} steps, {human} with I = 1, {} steering samples", rows.len(), log.len());
            Ok(())
        }
        Cmd::Run { dir, episode: Episode { seed, scenario, max_steps }, prefix, retry_ms, timeout_ms } => {
            let (rows, resent) = hil::closed_loop_episode(
                &prefix,
                scenario,
                seed,
                max_steps,
                Duration::from_millis(retry_ms),
                Duration::from_millis(timeout_ms),
            )?;
            write_rows(&dir.join("closed_loop.csv"), &rows)?;
            println!("hil-sim: closed loop {} steps, {resent} observations re-sent", rows.len());
            Ok(())
        }
        Cmd::FlashImages { dir } => {
            use can_bridge::diag::{key_hex, public_key, sign_image};
            std::fs::create_dir_all(&dir)?;
            // Test keys, fixed so that a run reproduces byte for byte.
            let (key, other) = (TEST_KEY, [0xA5_u8; 32]);
            let blob = hil::make_policy(hil::SECOND_POLICY_SEED);
            let id = firmware_core::policy::Policy::<'_, { can_bridge::ecu::SCRATCH }>::from_bytes(&blob)
                .map_err(|e| anyhow::anyhow!("the second policy: {e}"))?
                .provenance()
                .weights_id;
            std::fs::write(dir.join("ecu.key.pub"), format!("{}\n", key_hex(&public_key(&key))))?;
            std::fs::write(dir.join("good.img"), sign_image(&blob, &key))?;
            std::fs::write(dir.join("good.hgdl"), &blob)?;
            std::fs::write(dir.join("forged.img"), sign_image(&blob, &other))?;
            std::fs::write(dir.join("good.id"), format!("{id:08x}\n"))?;
            // A third policy, for the download through the kernel's ISO-TP.
            let third = hil::make_policy(hil::SECOND_POLICY_SEED + 1);
            let third_id = firmware_core::policy::Policy::<'_, { can_bridge::ecu::SCRATCH }>::from_bytes(&third)
                .map_err(|e| anyhow::anyhow!("the third policy: {e}"))?
                .provenance()
                .weights_id;
            std::fs::write(dir.join("third.img"), sign_image(&third, &key))?;
            std::fs::write(dir.join("third.id"), format!("{third_id:08x}\n"))?;
            // The third blob with a weight byte flipped before signing: the
            // signature verifies, the blob's CRC does not.
            let mut broken = third.clone();
            let mid = broken.len() / 2;
            broken[mid] ^= 0x01;
            std::fs::write(dir.join("broken.img"), sign_image(&broken, &key))?;
            println!("hil-sim: flash images for weights id {id:08x}");
            Ok(())
        }
        Cmd::BenchImages { dir } => {
            use hugdrl_policy::{calibration_set, quantize, FloatNet};
            std::fs::create_dir_all(&dir)?;
            let calib = calibration_set(hugdrl_sim::ObsKind::Image, 60, 7, 2);
            let blob = quantize(&FloatNet::paper_cnn(12), &calib).to_blob();
            std::fs::write(dir.join("cnn.img"), can_bridge::diag::sign_image(&blob, &TEST_KEY))?;
            println!("hil-sim: the paper CNN's image, {} bytes", blob.len() + 64);
            Ok(())
        }
        Cmd::IsotpSend { interface, tx, rx, fd, bytes } => isotp_send(&interface, tx, rx, fd, &bytes),
        Cmd::IsotpRecv { interface, rx, tx, bs, st_min_us, timeout_ms } => {
            isotp_recv(&interface, rx, tx, bs, st_min_us, timeout_ms)
        }
        Cmd::UdsAbort { download: d, blocks, then } => {
            uds_abort(&d.interface, &d.image()?, &d.slot, &d.secret, blocks, then)
        }
        Cmd::UdsFault { download: d, fault } => uds_fault(&d.interface, &d.image()?, &d.slot, &d.secret, fault),
        Cmd::Time { command } => {
            let start = std::time::Instant::now();
            let status = std::process::Command::new(&command[0])
                .args(&command[1..])
                .status()
                .with_context(|| format!("running {}", command[0]))?;
            println!("elapsed_us {} exit {}", start.elapsed().as_micros(), status.code().unwrap_or(-1));
            Ok(())
        }
        Cmd::Compare { expected, got, ecu_trace } => {
            let a = read_rows(&expected, false)?;
            let b = read_rows(&got, ecu_trace)?;
            for (x, y) in a.iter().zip(&b) {
                anyhow::ensure!(x == y, "step {}: expected {:?}, got {:?}", x.step, x, y);
            }
            anyhow::ensure!(a.len() == b.len(), "{} steps expected, {} got", a.len(), b.len());
            println!("hil-sim: {} steps equal", a.len());
            Ok(())
        }
    }
}
