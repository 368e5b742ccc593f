//! Weight slots on disk for the `ecu` process (`--uds-slots DIR`), so that a
//! download and its activation survive a restart, as an ECU's flash
//! partitions do.
//!
//! `DIR/slot-a.bin` and `DIR/slot-b.bin` hold each slot's bytes (an image:
//! the blob, then its signature), written through on every TransferData;
//! `DIR/boot.bin` holds the two copies of firmware-core's boot record
//! ([`firmware_core::boot`], the ECU image's format), 24 bytes each, the
//! second at offset 24. At start [`boot`] checks the newest record's slot
//! again, signature and blob, as a secure boot would, falling back to the
//! record before it; where neither checks the `ecu` runs its `--policy` and
//! says why.

use firmware_core::boot::{BootRecord, RecordCopy, RecordError, RecordStore, Refusal, RECORD_LEN};
use firmware_core::uds::{ImageVerifier, Slot, SlotStore, StoreError};
use std::fs::File;
use std::io;
use std::os::unix::fs::FileExt as _;
use std::path::{Path, PathBuf};

/// Two slots and the boot record in files, mirrored in memory.
#[derive(Debug)]
pub struct FileSlots {
    dir: PathBuf,
    slots: [Vec<u8>; 2],
    files: [File; 2],
    records: [[u8; RECORD_LEN]; 2],
    record_file: File,
}

const fn index(slot: Slot) -> usize {
    match slot {
        Slot::A => 0,
        Slot::B => 1,
    }
}

const fn copy_index(copy: RecordCopy) -> usize {
    match copy {
        RecordCopy::First => 0,
        RecordCopy::Second => 1,
    }
}

fn name(slot: Slot) -> &'static str {
    match slot {
        Slot::A => "slot-a.bin",
        Slot::B => "slot-b.bin",
    }
}

/// The boot record's file in a slot directory.
pub const RECORD_FILE: &str = "boot.bin";

impl FileSlots {
    /// Opens (or creates, erased) the two slot files of `capacity` bytes and
    /// the boot record in `dir`.
    ///
    /// # Errors
    /// The directory or a file cannot be made, read or sized.
    pub fn open(dir: &Path, capacity: usize) -> io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let mut slots = [vec![0xFF; capacity], vec![0xFF; capacity]];
        let open = |path: &Path, mirror: &mut [u8]| -> io::Result<File> {
            let f = File::options().read(true).write(true).create(true).truncate(false).open(path)?;
            let len = usize::try_from(f.metadata()?.len()).unwrap_or(usize::MAX);
            if len == mirror.len() {
                f.read_exact_at(mirror, 0)?;
            } else {
                // New, or of another size: erased.
                f.set_len(0)?;
                f.write_all_at(mirror, 0)?;
            }
            Ok(f)
        };
        let at = |n: &str| dir.join(n);
        let a = open(&at(name(Slot::A)), &mut slots[0]).map_err(|e| with_path(e, &at(name(Slot::A))))?;
        let b = open(&at(name(Slot::B)), &mut slots[1]).map_err(|e| with_path(e, &at(name(Slot::B))))?;
        let mut both = [0xFF_u8; 2 * RECORD_LEN];
        let record_file = open(&at(RECORD_FILE), &mut both).map_err(|e| with_path(e, &at(RECORD_FILE)))?;
        let mut records = [[0xFF; RECORD_LEN]; 2];
        for (r, c) in records.iter_mut().zip(both.chunks_exact(RECORD_LEN)) {
            r.copy_from_slice(c);
        }
        Ok(Self { dir: dir.to_path_buf(), slots, files: [a, b], records, record_file })
    }

    /// Records that `slot` drives with the blob of `blob_len` bytes whose
    /// CRC-32 trailer is `blob_crc` (after `UdsServer::take_activation`):
    /// the slot's file synced first, then the record's copy.
    ///
    /// # Errors
    /// A file cannot be written or synced.
    pub fn record_activation(&mut self, slot: Slot, blob_len: usize, blob_crc: u32) -> io::Result<BootRecord> {
        self.files[index(slot)].sync_all()?;
        firmware_core::boot::record_activation(self, slot, blob_len, blob_crc).map_err(|_| {
            io::Error::other(format!("{}: the boot record could not be written", self.record_path().display()))
        })
    }

    /// `DIR/boot.bin`.
    #[must_use]
    pub fn record_path(&self) -> PathBuf {
        self.dir.join(RECORD_FILE)
    }

    /// `DIR/slot-a.bin` or `DIR/slot-b.bin`.
    #[must_use]
    pub fn slot_path(&self, slot: Slot) -> PathBuf {
        self.dir.join(name(slot))
    }
}

fn with_path(e: io::Error, path: &Path) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

impl SlotStore for FileSlots {
    fn capacity(&self) -> usize {
        self.slots[0].len()
    }
    fn erase(&mut self, slot: Slot) -> Result<(), StoreError> {
        let i = index(slot);
        self.slots[i].fill(0xFF);
        self.files[i].write_all_at(&self.slots[i], 0).map_err(|_| StoreError)
    }
    fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), StoreError> {
        let i = index(slot);
        let end = offset.checked_add(data.len()).ok_or(StoreError)?;
        self.slots[i].get_mut(offset..end).ok_or(StoreError)?.copy_from_slice(data);
        self.files[i].write_all_at(data, offset as u64).map_err(|_| StoreError)
    }
    fn read(&self, slot: Slot) -> &[u8] {
        &self.slots[index(slot)]
    }
}

impl RecordStore for FileSlots {
    fn read_copy(&self, copy: RecordCopy) -> &[u8] {
        &self.records[copy_index(copy)]
    }
    fn write_copy(&mut self, copy: RecordCopy, record: &[u8; RECORD_LEN]) -> Result<(), StoreError> {
        let i = copy_index(copy);
        let at = (i * RECORD_LEN) as u64;
        self.record_file.write_all_at(record, at).and_then(|()| self.record_file.sync_all()).map_err(|_| StoreError)?;
        self.records[i] = *record;
        Ok(())
    }
}

/// A newer record whose slot did not check at start.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {source} (boot record {sequence})")]
pub struct BootError {
    /// The slot's file.
    pub path: PathBuf,
    /// The record's sequence number.
    pub sequence: u32,
    /// Why.
    pub source: Refusal,
}

/// What a start found in the slot directory.
#[derive(Debug)]
pub struct Boot {
    /// The slot that drives and its blob; `None`: `--policy` drives.
    pub drive: Option<(Slot, Vec<u8>)>,
    /// Each record refused, newest first.
    pub refused: Vec<BootError>,
    /// Record copies that are written but not valid (a write cut short, or
    /// damage), ignored.
    pub damaged: Vec<(RecordCopy, RecordError)>,
}

/// The slot the newest record that checks chose, and its blob.
pub fn boot<const N: usize>(slots: &FileSlots, verifier: &impl ImageVerifier) -> Boot {
    let choice = firmware_core::boot::choose::<_, _, _, N>(slots, slots, verifier);
    let refused = choice
        .refused
        .iter()
        .flatten()
        .map(|(r, why)| BootError { path: slots.slot_path(r.slot), sequence: r.sequence, source: why.clone() })
        .collect();
    let damaged = [RecordCopy::First, RecordCopy::Second]
        .into_iter()
        .filter_map(|c| match BootRecord::parse(slots.read_copy(c)) {
            Err(RecordError::Erased) | Ok(_) => None,
            Err(e) => Some((c, e)),
        })
        .collect();
    let drive = choice.drive.and_then(|r| Some((r.slot, choice.blob(slots)?.to_vec())));
    Boot { drive, refused, damaged }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diag::tests::blob;
    use crate::diag::{public_key, sign_image, Ed25519Verifier};

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hugdrl-slots-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn crc(blob: &[u8]) -> u32 {
        firmware_core::policy::Policy::<64>::from_bytes(blob).unwrap().blob_crc()
    }

    fn download(slots: &mut FileSlots, slot: Slot, image: &[u8]) {
        slots.erase(slot).unwrap();
        for (k, chunk) in image.chunks(100).enumerate() {
            slots.write(slot, k * 100, chunk).unwrap();
        }
    }

    #[test]
    fn an_activated_slot_drives_again_after_a_restart_and_a_damaged_one_falls_back() {
        let dir = temp_dir("boot");
        let key = [9_u8; 32];
        let verifier = Ed25519Verifier::new(public_key(&key));
        let (blob, image) = (blob(), sign_image(&blob(), &key));
        {
            let mut slots = FileSlots::open(&dir, 4096).unwrap();
            assert!(boot::<64>(&slots, &verifier).drive.is_none(), "nothing activated yet");
            download(&mut slots, Slot::B, &image);
            let r = slots.record_activation(Slot::B, blob.len(), crc(&blob)).unwrap();
            assert_eq!(r.sequence, 1);
            download(&mut slots, Slot::A, &image);
            slots.record_activation(Slot::A, blob.len(), crc(&blob)).unwrap();
        }
        // The restart: the newest record, slot A.
        let slots = FileSlots::open(&dir, 4096).unwrap();
        let b = boot::<64>(&slots, &verifier);
        assert_eq!((b.drive, b.refused.len()), (Some((Slot::A, blob.clone())), 0));
        // Another key's ECU takes neither.
        let other = Ed25519Verifier::new(public_key(&[8; 32]));
        let b = boot::<64>(&slots, &other);
        assert!(b.drive.is_none() && b.refused.len() == 2, "{b:?}");
        drop(slots);
        // One flipped bit in slot A's file: slot B, activated before, drives.
        let file = dir.join("slot-a.bin");
        let mut bytes = std::fs::read(&file).unwrap();
        bytes[10] ^= 0x04;
        std::fs::write(&file, &bytes).unwrap();
        let slots = FileSlots::open(&dir, 4096).unwrap();
        let b = boot::<64>(&slots, &verifier);
        assert_eq!(b.drive, Some((Slot::B, blob.clone())));
        assert_eq!(
            b.refused.iter().map(ToString::to_string).collect::<Vec<_>>(),
            [format!("{}: the image's signature does not verify under the ECU's key (boot record 2)", file.display())]
        );
        drop(slots);
        // The newest record's copy damaged: ignored and named; the one
        // before it (slot B) drives.
        let rec = dir.join(RECORD_FILE);
        let mut bytes = std::fs::read(&rec).unwrap();
        assert_eq!(bytes.len(), 48);
        bytes[24 + 13] ^= 0x01;
        std::fs::write(&rec, &bytes).unwrap();
        let slots = FileSlots::open(&dir, 4096).unwrap();
        let b = boot::<64>(&slots, &verifier);
        assert_eq!(b.drive, Some((Slot::B, blob.clone())));
        assert!(matches!(b.damaged[..], [(RecordCopy::Second, RecordError::Crc { .. })]), "{:?}", b.damaged);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
