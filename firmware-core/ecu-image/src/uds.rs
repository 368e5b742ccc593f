//! The image's diagnostic mode: firmware-core's endpoint (ISO-TP, the UDS
//! server, the Ed25519 check) answering a tester over a serial line that
//! carries the CAN bus as slcan text, until the tester resets the ECU.
//!
//! QEMU's mps2-an386 has no CAN controller, so its UART stands in for one:
//! the tester's side is an slcan link (`hugdrl flash --interface
//! slcan:unix:PATH`), as it would be through a USB–CAN adapter. Requests
//! arrive on 0x7E0 and responses leave on 0x7E8 (ISO 15765-4, ECU #1);
//! other frames are ignored. Adapter commands (`O`, `C`, `Sn`, …) are
//! acknowledged with CR, a malformed line with BEL.
//!
//! The weight partition (1 MiB) holds both slots and the boot record
//! ([`firmware_core::boot`]), which keeps the activated slot across a reset
//! or a power cycle:
//!
//! | offset | bytes | what |
//! |---|---|---|
//! | 0 | 4 | slot A's length word (the loader's blob) |
//! | 4 | [`SLOT_BYTES`] | slot A |
//! | 512 Ki | 4 | unused (slot B's place for a length word) |
//! | 512 Ki + 4 | [`SLOT_BYTES`] | slot B |
//! | 1 Mi − 8 Ki | 4 Ki | boot record, first copy (its own erase unit) |
//! | 1 Mi − 4 Ki | 4 Ki | boot record, second copy |

use firmware_core::boot::{self, BootChoice, RecordCopy, RecordStore};
use firmware_core::diag::Endpoint;
use firmware_core::ed25519::Ed25519Verifier;
use firmware_core::isotp::IsoTpConfig;
use firmware_core::slcan::{self, CanFrame, LineReader, Pushed};
use firmware_core::uds::{ImageVerifier, Slot, SlotStore, UdsConfig, UdsServer, SIGNATURE_LEN};

use crate::run::SCRATCH;

/// The tester's requests (ISO 15765-4: physical request to ECU #1).
pub const REQUEST_ID: u32 = 0x7E0;
/// The ECU's responses.
pub const RESPONSE_ID: u32 = 0x7E8;
/// The longest TransferData request the image takes (SID, counter, data):
/// its reassembly buffer lives in the part's 64 KiB of RAM beside the
/// policy scratch.
pub const MAX_BLOCK: usize = 1024;
/// Bytes of the provisioning record: the Ed25519 public key images are
/// signed for, then the seed/key secret (u32 LE).
pub const PROVISION_LEN: usize = 36;

/// Bytes of the weight partition.
pub const PARTITION_BYTES: usize = 1 << 20;
/// Half the partition: slot B's offset (less its length word).
const HALF: usize = PARTITION_BYTES / 2;
/// One boot-record copy's erase unit (a 4 KiB flash sector).
pub const RECORD_UNIT: usize = 4096;
/// Bytes of one slot: half the partition less the length word, and slot B's
/// half less the boot record's two units. The paper CNN's image (508 230
/// bytes with its signature) fits.
pub const SLOT_BYTES: usize = HALF - 4 - 2 * RECORD_UNIT;

/// Where a slot's bytes start in the partition.
#[must_use]
pub const fn slot_offset(slot: Slot) -> usize {
    match slot {
        Slot::A => 4,
        Slot::B => HALF + 4,
    }
}

/// Where a boot-record copy's unit starts in the partition.
#[must_use]
pub const fn record_offset(copy: RecordCopy) -> usize {
    match copy {
        RecordCopy::First => PARTITION_BYTES - 2 * RECORD_UNIT,
        RecordCopy::Second => PARTITION_BYTES - RECORD_UNIT,
    }
}

/// The slot the boot record chose, checked again (signature, blob, CRC)
/// with the provisioned key; each refusal printed with `print`.
pub fn boot<T: SlotStore + RecordStore>(
    store: &T,
    provision: &Provision,
    mut print: impl FnMut(core::fmt::Arguments<'_>),
) -> BootChoice {
    let verifier = Ed25519Verifier::new(provision.public_key);
    let choice = boot::choose::<_, _, _, SCRATCH>(store, store, &verifier);
    for (r, why) in choice.refused.iter().flatten() {
        print(format_args!("ecu: boot: record {} (slot {:?}) refused: {why}", r.sequence, r.slot));
    }
    if let Some(r) = &choice.drive {
        print(format_args!("ecu: boot: record {} chose slot {:?}", r.sequence, r.slot));
    }
    choice
}

/// What a tester is checked against: the ECU's key and secret, from its
/// provisioning record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Provision {
    /// The Ed25519 public key.
    pub public_key: [u8; 32],
    /// The SecurityAccess secret.
    pub secret: u32,
}

impl Provision {
    /// Parses a [`PROVISION_LEN`]-byte record.
    pub fn parse(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != PROVISION_LEN {
            return None;
        }
        let (public_key, rest) = bytes.split_first_chunk::<32>()?;
        let secret = rest.first_chunk::<4>()?;
        Some(Self { public_key: *public_key, secret: u32::from_le_bytes(*secret) })
    }
}

/// The serial line and the clock the mode runs on.
pub trait Serial {
    /// The next received byte, waiting for it; `None`: the line closed.
    fn read(&mut self) -> Option<u8>;
    /// Sends bytes.
    fn write(&mut self, bytes: &[u8]);
    /// Microseconds on a monotonic clock.
    fn now_us(&mut self) -> u64;
}

/// How the mode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Served {
    /// The slot that drives now, and its blob's length where UDS activated it.
    pub active: Slot,
    /// The activated blob's length (`None`: the start-up slot still drives).
    pub activated_len: Option<usize>,
    /// Whether the tester reset the ECU (else the line closed).
    pub reset: bool,
    /// Frames for the ECU received.
    pub frames: u32,
    /// Lines that were not slcan.
    pub bad_lines: u32,
    /// ISO-TP errors.
    pub transport_errors: u32,
    /// Negative responses sent.
    pub negative: u32,
    /// Ticks the last signature check took.
    pub check_ticks: u32,
    /// Whether the last activation's boot record could not be written (the
    /// record before it stands).
    pub record_failed: bool,
}

/// The tick counter's width: SysTick's 24 bits.
const TICK_MASK: u32 = 0x00FF_FFFF;

/// The Ed25519 check, timed by `ticks`.
struct Timed {
    inner: Ed25519Verifier,
    ticks: fn() -> u32,
    spent: core::cell::Cell<u32>,
}

impl ImageVerifier for Timed {
    fn verify(&self, blob: &[u8], signature: &[u8; SIGNATURE_LEN]) -> bool {
        let t0 = (self.ticks)();
        let ok = self.inner.verify(blob, signature);
        self.spent.set((self.ticks)().wrapping_sub(t0) & TICK_MASK);
        ok
    }
}

/// Answers the tester on `serial` with the slots of `store` (`active`
/// drives at start) until an ECUReset or the line's end; `ticks`, a 24-bit
/// up-counter (SysTick on the target), times the signature check. Returns
/// what happened and the store. Never inlined: its frame (some 9 KB with the
/// signature check) must be gone before the inference's stack grows.
#[inline(never)]
pub fn serve<S: Serial, T: SlotStore + RecordStore>(
    serial: &mut S,
    store: T,
    provision: Provision,
    active: Slot,
    ticks: fn() -> u32,
) -> (Served, T) {
    let cfg = UdsConfig {
        secret: provision.secret,
        max_block: u16::try_from(MAX_BLOCK).unwrap_or(u16::MAX),
        ..UdsConfig::DEFAULT
    };
    let verifier = Timed { inner: Ed25519Verifier::new(provision.public_key), ticks, spent: core::cell::Cell::new(0) };
    let mut served = Served {
        active,
        activated_len: None,
        reset: false,
        frames: 0,
        bad_lines: 0,
        transport_errors: 0,
        negative: 0,
        check_ticks: 0,
        record_failed: false,
    };
    let mut endpoint: Endpoint<T, &Timed, SCRATCH, MAX_BLOCK> =
        Endpoint::new(IsoTpConfig::CLASSIC, UdsServer::new(cfg, store, &verifier, active));
    let mut lines = LineReader::new();
    let mut out = [0_u8; slcan::MAX_LINE + 1];
    while let Some(byte) = serial.read() {
        let now_us = serial.now_us();
        match lines.push(byte) {
            Pushed::Pending => {
                endpoint.poll(now_us);
                continue;
            }
            Pushed::TooLong => {
                served.bad_lines = served.bad_lines.saturating_add(1);
                serial.write(&[slcan::NACK]);
                continue;
            }
            Pushed::Line => {}
        }
        let frame = match slcan::parse(lines.line()) {
            Ok(slcan::Line::Frame(f, _)) => f,
            Ok(slcan::Line::Query(q)) => {
                // Version, serial number and status flags of an adapter.
                let reply: &[u8] = match q {
                    b'V' => b"V1013\r",
                    b'N' => b"NHUG1\r",
                    _ => b"F00\r",
                };
                serial.write(reply);
                continue;
            }
            Ok(_) => {
                serial.write(&[slcan::ACK]);
                continue;
            }
            // An empty line is an adapter's keep-alive: nothing to answer.
            Err(slcan::SlcanError::Empty) => continue,
            Err(_) => {
                served.bad_lines = served.bad_lines.saturating_add(1);
                serial.write(&[slcan::NACK]);
                continue;
            }
        };
        if frame.id != REQUEST_ID || frame.extended || frame.remote {
            continue;
        }
        served.frames = served.frames.saturating_add(1);
        // The seed's entropy: the clock's low bits at the frame's arrival.
        let entropy = ticks() ^ (now_us as u32).rotate_left(16);
        for r in endpoint.on_frame(now_us, frame.data(), entropy) {
            if let Some(f) = CanFrame::new(RESPONSE_ID, false, r.data()) {
                if let Ok(n) = slcan::emit(&f, &mut out) {
                    serial.write(out.get(..n).unwrap_or(&[]));
                }
            }
        }
        if let Some((slot, len)) = endpoint.server.take_activation() {
            served.active = slot;
            served.activated_len = Some(len);
            // The check passed, so the blob parses; its CRC trailer names it.
            let store = endpoint.server.store_mut();
            let crc = store
                .read(slot)
                .get(..len)
                .and_then(|b| firmware_core::policy::Policy::<'_, SCRATCH>::from_bytes(b).ok())
                .map_or(0, |p| p.blob_crc());
            served.record_failed = boot::record_activation(store, slot, len, crc).is_err();
        }
        if endpoint.server.take_reset() {
            served.reset = true;
            break;
        }
    }
    served.transport_errors = endpoint.transport_errors;
    served.negative = endpoint.server.stats.negative;
    served.check_ticks = verifier.spent.get();
    let Endpoint { server, .. } = endpoint;
    (served, server.into_store())
}
