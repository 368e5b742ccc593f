//! Which weight slot drives after a reset: the boot record that an
//! activation writes, and the check a boot makes before it trusts it.
//!
//! An activation ([`crate::uds::UdsServer::take_activation`]) names a slot
//! and its blob's length; [`record_activation`] keeps that in nonvolatile
//! memory as a [`BootRecord`]. There are two copies, each in its own erase
//! unit: a new record always goes into the copy that does *not* hold the
//! newest valid one, with the next sequence number, so a power loss while it
//! is written leaves the record before it whole.
//!
//! At start, [`choose`] takes the newest valid record and checks its slot
//! again, as a secure boot would: the signature over the blob, the blob's
//! own CRC and layout, and that it is the blob the record activated (its CRC
//! equal to the record's). A record whose slot fails falls back to the
//! other copy's (the weights activated before, where a later download has not
//! erased them), and without either the start-up weights drive.
//!
//! Record layout (24 bytes, little-endian):
//!
//! | bytes | field |
//! |---|---|
//! | 0..4 | magic `HGBR` |
//! | 4..8 | sequence number (the newest is the larger, modulo 2³²) |
//! | 8 | slot: `0x0A` or `0x0B` |
//! | 9..12 | reserved, `FF FF FF` |
//! | 12..16 | blob length, bytes (the signature follows it in the slot) |
//! | 16..20 | the blob's CRC-32 (its trailer, [`crate::policy::Policy::blob_crc`]) |
//! | 20..24 | CRC-32 of bytes 0..20 |
//!
//! Erased flash (all `FF`) is "no record", not an error.

use crate::crc::crc32;
use crate::policy::{BlobError, Policy};
use crate::uds::{ImageVerifier, Slot, SlotStore, StoreError, SIGNATURE_LEN};

/// Bytes of one record.
pub const RECORD_LEN: usize = 24;

/// The record's first four bytes.
pub const MAGIC: [u8; 4] = *b"HGBR";

/// One of the two record copies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordCopy {
    /// The first erase unit.
    First,
    /// The second.
    Second,
}

impl RecordCopy {
    /// The other copy.
    #[must_use]
    pub const fn other(self) -> Self {
        match self {
            Self::First => Self::Second,
            Self::Second => Self::First,
        }
    }
}

/// Where the two copies live: a flash sector each on the ECU, a file on the
/// host.
pub trait RecordStore {
    /// The copy's bytes (at least [`RECORD_LEN`]; erased: `FF`).
    fn read_copy(&self, copy: RecordCopy) -> &[u8];
    /// Erases the copy's unit and programs `record` into it.
    ///
    /// # Errors
    /// [`StoreError`].
    fn write_copy(&mut self, copy: RecordCopy, record: &[u8; RECORD_LEN]) -> Result<(), StoreError>;
}

/// Why a copy holds no usable record.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RecordError {
    /// All `FF`: never written.
    #[error("boot record: erased")]
    Erased,
    /// Fewer than [`RECORD_LEN`] bytes.
    #[error("boot record: {0} bytes, {RECORD_LEN} expected")]
    Short(usize),
    /// Not `HGBR`.
    #[error("boot record: no magic")]
    Magic,
    /// The trailer does not match (a write cut short, or damage).
    #[error("boot record: CRC-32 0x{stored:08X} stored, 0x{computed:08X} computed")]
    Crc {
        /// Trailer value.
        stored: u32,
        /// Over bytes 0..20.
        computed: u32,
    },
    /// Neither `0x0A` nor `0x0B`.
    #[error("boot record: slot byte 0x{0:02X}")]
    Slot(u8),
}

/// What an activation chose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BootRecord {
    /// Larger is newer (modulo 2³²).
    pub sequence: u32,
    /// The slot that drives.
    pub slot: Slot,
    /// Its blob's length, bytes.
    pub blob_len: u32,
    /// Its blob's CRC-32 trailer.
    pub blob_crc: u32,
}

fn word(bytes: &[u8], at: usize) -> u32 {
    let mut w = [0_u8; 4];
    if let Some(s) = bytes.get(at..at.saturating_add(4)) {
        w.copy_from_slice(s);
    }
    u32::from_le_bytes(w)
}

impl BootRecord {
    /// Parses a copy's bytes.
    ///
    /// # Errors
    /// [`RecordError`].
    pub fn parse(bytes: &[u8]) -> Result<Self, RecordError> {
        let Some(r) = bytes.get(..RECORD_LEN) else { return Err(RecordError::Short(bytes.len())) };
        if r.iter().all(|&b| b == 0xFF) {
            return Err(RecordError::Erased);
        }
        if r.get(..4) != Some(&MAGIC[..]) {
            return Err(RecordError::Magic);
        }
        let (stored, computed) = (word(r, 20), crc32(r.get(..20).unwrap_or(&[])));
        if stored != computed {
            return Err(RecordError::Crc { stored, computed });
        }
        let slot = match r.get(8).copied().unwrap_or(0) {
            0x0A => Slot::A,
            0x0B => Slot::B,
            other => return Err(RecordError::Slot(other)),
        };
        Ok(Self { sequence: word(r, 4), slot, blob_len: word(r, 12), blob_crc: word(r, 16) })
    }

    /// The record's bytes.
    #[must_use]
    pub fn emit(&self) -> [u8; RECORD_LEN] {
        let mut r = [0xFF_u8; RECORD_LEN];
        let slot = match self.slot {
            Slot::A => 0x0A,
            Slot::B => 0x0B,
        };
        let mut put = |at: usize, bytes: &[u8]| {
            if let Some(d) = r.get_mut(at..at.saturating_add(bytes.len())) {
                d.copy_from_slice(bytes);
            }
        };
        put(0, &MAGIC);
        put(4, &self.sequence.to_le_bytes());
        put(8, &[slot]);
        put(12, &self.blob_len.to_le_bytes());
        put(16, &self.blob_crc.to_le_bytes());
        let crc = crc32(r.get(..20).unwrap_or(&[]));
        if let Some(d) = r.get_mut(20..24) {
            d.copy_from_slice(&crc.to_le_bytes());
        }
        r
    }

    /// Whether `self` is newer than `other` (serial-number arithmetic, so
    /// the count may wrap).
    #[must_use]
    pub const fn newer_than(&self, other: &Self) -> bool {
        let d = self.sequence.wrapping_sub(other.sequence);
        d != 0 && d < 0x8000_0000
    }
}

/// The valid records, newest first, with the copy each is in.
#[must_use]
pub fn records<R: RecordStore + ?Sized>(store: &R) -> [Option<(RecordCopy, BootRecord)>; 2] {
    let a = BootRecord::parse(store.read_copy(RecordCopy::First)).ok().map(|r| (RecordCopy::First, r));
    let b = BootRecord::parse(store.read_copy(RecordCopy::Second)).ok().map(|r| (RecordCopy::Second, r));
    match (a, b) {
        (Some(x), Some(y)) if y.1.newer_than(&x.1) => [Some(y), Some(x)],
        (Some(x), y) => [Some(x), y],
        (None, y) => [y, None],
    }
}

/// Records that `slot` drives with the blob `blob_len` bytes long whose
/// CRC-32 trailer is `blob_crc`: into the copy without the newest valid
/// record, numbered one past it. Returns what was written.
///
/// # Errors
/// [`StoreError`]: the newest record before it still stands.
pub fn record_activation<R: RecordStore + ?Sized>(
    store: &mut R,
    slot: Slot,
    blob_len: usize,
    blob_crc: u32,
) -> Result<BootRecord, StoreError> {
    let [newest, _] = records(store);
    let (copy, sequence) = match newest {
        Some((c, r)) => (c.other(), r.sequence.wrapping_add(1)),
        None => (RecordCopy::First, 1),
    };
    let record = BootRecord { sequence, slot, blob_len: u32::try_from(blob_len).map_err(|_| StoreError)?, blob_crc };
    store.write_copy(copy, &record.emit())?;
    Ok(record)
}

/// Why a record's slot may not drive.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// The blob and its signature would run past the slot.
    #[error("a blob of {blob_len} bytes and its signature do not fit a slot of {capacity}")]
    Length {
        /// The record's length.
        blob_len: u32,
        /// The slot's bytes.
        capacity: usize,
    },
    /// The signature does not verify under the ECU's key.
    #[error("the image's signature does not verify under the ECU's key")]
    Signature,
    /// The blob fails its checks.
    #[error("{0}")]
    Blob(BlobError),
    /// A valid blob, but not the one activated (a later download there).
    #[error("the slot holds blob CRC-32 0x{found:08X}, the record activated 0x{recorded:08X}")]
    Replaced {
        /// In the slot.
        found: u32,
        /// In the record.
        recorded: u32,
    },
}

/// What a boot found.
#[derive(Clone, Debug, PartialEq)]
pub struct BootChoice {
    /// The record that drives and its blob's length; `None`: the start-up
    /// weights (nothing recorded, or nothing recorded checks).
    pub drive: Option<BootRecord>,
    /// Each valid record that was refused, newest first, and why.
    pub refused: [Option<(BootRecord, Refusal)>; 2],
}

impl BootChoice {
    /// The blob of the slot that drives, from `slots` (`None`: start-up weights).
    #[must_use]
    pub fn blob<'a, S: SlotStore + ?Sized>(&self, slots: &'a S) -> Option<&'a [u8]> {
        let r = self.drive?;
        slots.read(r.slot).get(..usize::try_from(r.blob_len).ok()?)
    }
}

/// Checks `record`'s slot: the signature, the blob, and its CRC.
///
/// # Errors
/// [`Refusal`].
pub fn check<S: SlotStore + ?Sized, V: ImageVerifier + ?Sized, const N: usize>(
    slots: &S,
    verifier: &V,
    record: &BootRecord,
) -> Result<(), Refusal> {
    let bytes = slots.read(record.slot);
    let capacity = bytes.len();
    let len = usize::try_from(record.blob_len).unwrap_or(usize::MAX);
    let (Some(blob), Some(sig)) = (bytes.get(..len), bytes.get(len..len.saturating_add(SIGNATURE_LEN))) else {
        return Err(Refusal::Length { blob_len: record.blob_len, capacity });
    };
    let Ok(sig) = <&[u8; SIGNATURE_LEN]>::try_from(sig) else {
        return Err(Refusal::Length { blob_len: record.blob_len, capacity });
    };
    if !verifier.verify(blob, sig) {
        return Err(Refusal::Signature);
    }
    let found = Policy::<'_, N>::from_bytes(blob).map_err(Refusal::Blob)?.blob_crc();
    if found != record.blob_crc {
        return Err(Refusal::Replaced { found, recorded: record.blob_crc });
    }
    Ok(())
}

/// The slot that drives after a reset: the newest valid record whose slot
/// checks, else the one before it, else the start-up weights.
#[must_use]
pub fn choose<S, R, V, const N: usize>(slots: &S, records_in: &R, verifier: &V) -> BootChoice
where
    S: SlotStore + ?Sized,
    R: RecordStore + ?Sized,
    V: ImageVerifier + ?Sized,
{
    let mut choice = BootChoice { drive: None, refused: [None, None] };
    for (k, r) in records(records_in).into_iter().enumerate() {
        let Some((_, r)) = r else { continue };
        match check::<S, V, N>(slots, verifier, &r) {
            Ok(()) => {
                choice.drive = Some(r);
                break;
            }
            Err(e) => {
                if let Some(slot) = choice.refused.get_mut(k) {
                    *slot = Some((r, e));
                }
            }
        }
    }
    choice
}

#[cfg(test)]
mod tests;
