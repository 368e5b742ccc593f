//! `ecu`: firmware-core on Linux. Reads STEERING and OBSERVATION from a CAN
//! interface, runs the detector, the authority switch and the int8 policy,
//! and sends GUIDANCE at the control rate and POLICY_STATUS at 10 Hz.
//! See `can_bridge::ecu` for the two clocks.

use anyhow::Context as _;
use can_bridge::bridge::{install_stop_handler, STOP};
use can_bridge::diag::{self, EcuDiag, Ed25519Verifier, RamSlots};
use can_bridge::ecu::{Clock, Ecu, EcuConfig};
use can_bridge::port::{now_ns, payload, CanPort};
use can_bridge::shm::{raw_flags, RawFrame};
use can_bridge::slots::{self, FileSlots};
use clap::Parser;
use firmware_core::isotp::IsoTpConfig;
use firmware_core::uds::{Slot, SlotStore, StoreError, UdsConfig, UdsServer};
use firmware_core::wire::policy_status::UpdateStatus;
use std::collections::VecDeque;
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
#[command(name = "ecu", version, about = "hugdrl's ECU process (firmware-core on Linux)", after_help = EXAMPLES)]
struct Cli {
    /// SocketCAN interface.
    #[arg(long, default_value = "vcan0")]
    interface: String,
    /// int8 policy blob (`hugdrl export`); without one the ECU reports
    /// NO_POLICY and never commands.
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Time base: `wall` (periodic steps) or `sim` (one step per OBSERVATION).
    #[arg(long, value_enum, default_value_t = Clock::Wall)]
    clock: Clock,
    /// Control rate, Hz (20 training, 50 testing).
    #[arg(long, default_value_t = 20)]
    hz: u32,
    /// Sim clock: longest wait for the steering sample of a step, ms.
    #[arg(long, default_value_t = 300)]
    sample_wait_ms: u64,
    /// Write one CSV line per control step here.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Exit after this many terminal observations (sim clock).
    #[arg(long)]
    episodes: Option<u32>,
    /// Answer UDS on 0x7E0/0x7E8 (a weight download into the inactive slot,
    /// docs/ecu-update.md), accepting images signed for this public key
    /// (`hugdrl key new`'s FILE.pub). New weights take over at the next
    /// episode (sim clock: at its first observation, or at the terminal one
    /// of the episode before) or control step (wall clock).
    #[arg(long)]
    uds_key: Option<PathBuf>,
    /// The SecurityAccess secret (hex) of the UDS download.
    #[arg(long, default_value = "0", requires = "uds_key")]
    uds_secret: String,
    /// Keep the UDS slots in this directory (slot-a.bin, slot-b.bin and the
    /// boot record, boot.bin): a download and its activation survive a
    /// restart, and at start the last activated slot that checks again
    /// (signature, blob) drives instead of --policy. Without it the slots
    /// are in memory.
    #[arg(long, requires = "uds_key")]
    uds_slots: Option<PathBuf>,
}

/// The slots: in memory, or on disk (`--uds-slots`).
#[derive(Debug)]
enum Slots {
    Ram(RamSlots),
    Files(FileSlots),
}

impl SlotStore for Slots {
    fn capacity(&self) -> usize {
        match self {
            Self::Ram(s) => s.capacity(),
            Self::Files(s) => s.capacity(),
        }
    }
    fn erase(&mut self, slot: Slot) -> Result<(), StoreError> {
        match self {
            Self::Ram(s) => s.erase(slot),
            Self::Files(s) => s.erase(slot),
        }
    }
    fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), StoreError> {
        match self {
            Self::Ram(s) => s.write(slot, offset, data),
            Self::Files(s) => s.write(slot, offset, data),
        }
    }
    fn read(&self, slot: Slot) -> &[u8] {
        match self {
            Self::Ram(s) => s.read(slot),
            Self::Files(s) => s.read(slot),
        }
    }
}

/// The UDS end of the ECU: its endpoint, server and slots.
type Diag = EcuDiag<Slots, Ed25519Verifier, { can_bridge::ecu::SCRATCH }>;

/// The largest image a slot takes: the paper CNN's blob (about 508 kB) with
/// room to spare, and its signature.
const SLOT_BYTES: usize = 1 << 20;

/// The block size the ECU's flow controls announce. With 0 (no further flow
/// control) a 4095-byte TransferData arrives as one burst of 585 frames,
/// and a loaded HIL VM dropped some of them from the socket's receive queue
/// while the ecu was descheduled; blocks of 32 keep each burst far inside it.
const BLOCK_SIZE: u8 = 32;

/// The UDS end, and the blob of the slot a previous run activated (with
/// `--uds-slots`), which drives instead of `--policy`.
fn uds(cli: &Cli) -> anyhow::Result<Option<(Diag, Option<Vec<u8>>)>> {
    let Some(path) = &cli.uds_key else { return Ok(None) };
    let text = std::fs::read_to_string(path).with_context(|| format!("--uds-key {}", path.display()))?;
    let key = diag::parse_key(&text)
        .with_context(|| format!("--uds-key {}: not a public key (64 hex digits)", path.display()))?;
    let secret = diag::parse_secret(&cli.uds_secret)
        .with_context(|| format!("--uds-secret {:?}: expected up to 8 hex digits", cli.uds_secret))?;
    let cfg = UdsConfig { secret, ..UdsConfig::DEFAULT };
    let verifier = Ed25519Verifier::new(key);
    let (slots, active, blob) = match &cli.uds_slots {
        None => (Slots::Ram(RamSlots::new(SLOT_BYTES)), Slot::A, None),
        Some(dir) => {
            let files = FileSlots::open(dir, SLOT_BYTES).with_context(|| format!("--uds-slots {}", dir.display()))?;
            let boot = slots::boot::<{ can_bridge::ecu::SCRATCH }>(&files, &verifier);
            for (copy, e) in &boot.damaged {
                eprintln!("ecu: {}: {copy:?} copy: {e} (ignored)", files.record_path().display());
            }
            for e in &boot.refused {
                eprintln!("ecu: {e}");
            }
            match boot.drive {
                Some((slot, blob)) => {
                    eprintln!("ecu: slot {slot:?} of {} drives (activated before)", dir.display());
                    (Slots::Files(files), slot, Some(blob))
                }
                None => {
                    if !boot.refused.is_empty() {
                        eprintln!("ecu: no recorded slot checks: --policy drives instead");
                    }
                    (Slots::Files(files), Slot::A, None)
                }
            }
        }
    };
    let server = UdsServer::new(cfg, slots, verifier, active);
    Ok(Some((EcuDiag::new(IsoTpConfig { block_size: BLOCK_SIZE, ..IsoTpConfig::CLASSIC }, server), blob)))
}

/// Answers one UDS frame.
fn on_uds(diag: &mut Diag, port: &CanPort, raw: &RawFrame, start: Instant) {
    let now_us = u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX);
    // The seed's entropy: the receive time's low bits and the frame's.
    let entropy = (raw.time_ns as u32) ^ (raw.time_ns >> 32) as u32 ^ u32::from(raw.data[0]) << 24;
    for data in diag.on_frame(now_us, payload(raw), entropy) {
        let mut f = RawFrame { can_id: diag::RESPONSE_ID, len: data.len() as u8, ..RawFrame::default() };
        // The request's frame format (a CAN FD tester takes no classic frame).
        if raw.flags & raw_flags::FDF != 0 || data.len() > 8 {
            f.flags = raw_flags::FDF | raw_flags::BRS;
        }
        f.data.iter_mut().zip(&data).for_each(|(d, s)| *d = *s);
        if let Err(e) = port.send(&f) {
            eprintln!("ecu: send UDS response: {e}");
        }
    }
}

/// New weights activated by UDS, at a control-step boundary.
fn activate(diag: &mut Option<Diag>, ecu: &mut Ecu) {
    let Some(d) = diag else { return };
    let Some((slot, len)) = d.server.take_activation() else { return };
    let bytes = d.server.store().read(slot).get(..len).unwrap_or(&[]).to_vec();
    if let Slots::Files(f) = d.server.store_mut() {
        // The check passed, so the blob parses; its CRC trailer names it.
        let crc = firmware_core::policy::Policy::<'_, { can_bridge::ecu::SCRATCH }>::from_bytes(&bytes)
            .map_or(0, |p| p.blob_crc());
        if let Err(e) = f.record_activation(slot, len, crc) {
            eprintln!("ecu: slot {slot:?} active, but not recorded for the next start: {e}");
        }
    }
    // One copy per activation lives for the process, as the start-up blob.
    match ecu.set_policy(Vec::leak(bytes)) {
        Ok(id) => eprintln!("ecu: slot {slot:?} active: weights id {id:08x}"),
        Err(e) => eprintln!("ecu: slot {slot:?} active but its blob is invalid ({e}): POLICY_FAULT"),
    }
}

const EXAMPLES: &str = "Examples:
  ecu --interface can0 --policy policy.hgdl --hz 50
  ecu --interface vcan0 --policy policy.hgdl --clock sim --hz 20 --trace ecu.csv --episodes 1
  ecu --interface vcan0 --policy policy.hgdl --uds-key ecu.key.pub --uds-secret c0ffee00
  ecu --interface vcan0 --policy policy.hgdl --uds-key ecu.key.pub --uds-slots /var/lib/hugdrl/slots";

fn main() -> std::process::ExitCode {
    can_bridge::exit::run_main("ecu", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let blob: Option<&'static [u8]> = match &cli.policy {
        Some(p) => Some(Vec::leak(std::fs::read(p).with_context(|| format!("reading {}", p.display()))?)),
        None => None,
    };
    let cfg = EcuConfig::at_hz(cli.hz, cli.clock);
    let (mut diag, booted) = match uds(&cli)? {
        Some((d, b)) => (Some(d), b),
        None => (None, None),
    };
    // One copy lives for the process, as --policy's.
    let blob = booted.map(|b| &*Vec::leak(b)).or(blob);
    let mut ecu = Ecu::new(cfg, blob)?;
    if let Some(e) = ecu.policy_error() {
        eprintln!("ecu: no usable policy ({e}): POLICY_FAULT until restarted with a valid blob");
    }
    let port = CanPort::open(&cli.interface)?;
    let mut trace = match &cli.trace {
        Some(p) => {
            let mut f = std::io::BufWriter::new(std::fs::File::create(p).with_context(|| format!("{}", p.display()))?);
            writeln!(f, "step,time_us,intervention,authority,applied_raw,agent_raw,faults")?;
            Some(f)
        }
        None => None,
    };
    install_stop_handler();
    let start = Instant::now();
    ecu.set_epoch_ns(now_ns());
    let period = Duration::from_micros(cfg.control_period_us);
    let status_period = Duration::from_micros(cfg.status_period_us);
    let mut next_step = start + period;
    let mut next_status = start;
    let mut observations: VecDeque<RawFrame> = VecDeque::new();
    let mut terminals = 0_u32;
    // Sim clock: no step of the current episode run yet (new weights
    // downloaded after a terminal observation take over here).
    let mut episode_fresh = true;
    let send = |port: &CanPort, f: &RawFrame| {
        if let Err(e) = port.send(f) {
            eprintln!("ecu: send 0x{:X}: {e}", f.can_id);
        }
    };
    let receive =
        |ecu: &mut Ecu, diag: &mut Option<Diag>, port: &CanPort, wait: Duration, obs_q: &mut VecDeque<RawFrame>| {
            if port.wait_readable(wait).unwrap_or(false) {
                while let Ok(Some(raw)) = port.recv() {
                    if let Some(d) = diag.as_mut().filter(|_| raw.can_id == diag::REQUEST_ID) {
                        on_uds(d, port, &raw, start);
                    } else if raw.can_id == u32::from(cfg.messages.observation.id) && cfg.clock == Clock::Sim {
                        obs_q.push_back(raw);
                    } else {
                        let _ = ecu.on_frame(&raw);
                    }
                }
            }
        };
    while !STOP.load(Ordering::SeqCst) {
        let now = Instant::now();
        if let Some(d) = diag.as_mut() {
            // N_Cr and S3 while no frame comes.
            d.poll(u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX));
        }
        if now >= next_status {
            send(&port, &ecu.status_frame(diag.as_ref().map_or(UpdateStatus::NONE, |d| d.server.update_status())));
            next_status += status_period;
        }
        match cfg.clock {
            Clock::Wall => {
                if now >= next_step {
                    activate(&mut diag, &mut ecu);
                    let now_us = u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX);
                    let fresh = ecu
                        .latest_observation()
                        .filter(|(_, rx_ns)| now_ns().saturating_sub(*rx_ns) <= 5 * cfg.control_period_us * 1000);
                    let r = ecu.control_step(now_us, fresh.as_ref().map(|(o, _)| o));
                    send(&port, &r.frame);
                    if let Some(t) = &mut trace {
                        write_trace(t, u64::from(r.guidance.step), now_us, &r)?;
                    }
                    next_step += period;
                    if next_step < Instant::now() {
                        next_step = Instant::now() + period; // overrun: skip, do not burst
                    }
                }
                let wait = next_step.min(next_status).saturating_duration_since(Instant::now());
                receive(&mut ecu, &mut diag, &port, wait, &mut observations);
            }
            Clock::Sim => {
                if let Some(raw) = observations.pop_front() {
                    let Some(obs) = ecu.on_frame(&raw) else { continue };
                    if obs.terminal {
                        ecu.reset_episode()?;
                        activate(&mut diag, &mut ecu);
                        episode_fresh = true;
                        terminals += 1;
                        if cli.episodes.is_some_and(|n| terminals >= n) {
                            break;
                        }
                        continue;
                    }
                    if std::mem::take(&mut episode_fresh) {
                        activate(&mut diag, &mut ecu);
                    }
                    let t_us = ecu.step_time_us(obs.step);
                    let deadline = Instant::now() + Duration::from_millis(cli.sample_wait_ms);
                    while ecu.latest_sample_us().is_none_or(|t| t < t_us) && Instant::now() < deadline {
                        receive(&mut ecu, &mut diag, &port, Duration::from_millis(5), &mut observations);
                        if STOP.load(Ordering::SeqCst) {
                            break;
                        }
                    }
                    let r = ecu.control_step(t_us, Some(&obs));
                    send(&port, &r.frame);
                    if let Some(t) = trace.as_mut().filter(|_| !r.repeat) {
                        write_trace(t, u64::from(obs.step), t_us, &r)?;
                        t.flush()?;
                    }
                } else {
                    let wait = next_status.saturating_duration_since(Instant::now()).min(Duration::from_millis(50));
                    receive(&mut ecu, &mut diag, &port, wait, &mut observations);
                }
            }
        }
    }
    if let Some(t) = &mut trace {
        t.flush()?;
    }
    eprintln!("ecu: stopped: {:?}", ecu.stats());
    if let Some(d) = &diag {
        let u = d.server.update_status();
        eprintln!(
            "ecu: UDS: {:?}, {} ISO-TP errors, last update event {:?} ({} so far, mod 16)",
            d.server.stats, d.transport_errors, u.result, u.events
        );
    }
    Ok(())
}

fn write_trace(
    t: &mut impl std::io::Write,
    step: u64,
    time_us: u64,
    r: &can_bridge::ecu::StepResult,
) -> std::io::Result<()> {
    writeln!(
        t,
        "{step},{time_us},{},{},{},{},{}",
        u8::from(r.guidance.intervention),
        r.guidance.authority.code(),
        (r.guidance.applied_angle_deg * 10.0).round() as i32,
        (r.guidance.agent_angle_deg * 10.0).round() as i32,
        r.guidance.faults.bits()
    )
}
