//! Weight slots on disk for the `ecu` process (`--uds-slots DIR`), so that a
//! download and its activation survive a restart, as an ECU's flash
//! partitions do.
//!
//! `DIR/slot-a.bin` and `DIR/slot-b.bin` hold each slot's bytes (an image:
//! the blob, then its signature), written through on every TransferData;
//! `DIR/active` names the slot the last activation chose and its blob's
//! length (`b 7633`), replaced atomically. At start [`boot`] checks that
//! slot's image again, signature and blob, as a secure boot would; if
//! anything fails the `ecu` runs its `--policy` instead and says why.

use firmware_core::policy::{BlobError, Policy};
use firmware_core::uds::{ImageVerifier, Slot, SlotStore, StoreError, SIGNATURE_LEN};
use std::fs::File;
use std::io::{self, Write as _};
use std::os::unix::fs::FileExt as _;
use std::path::{Path, PathBuf};

/// Two slots in files, mirrored in memory.
#[derive(Debug)]
pub struct FileSlots {
    dir: PathBuf,
    slots: [Vec<u8>; 2],
    files: [File; 2],
}

const fn index(slot: Slot) -> usize {
    match slot {
        Slot::A => 0,
        Slot::B => 1,
    }
}

fn name(slot: Slot) -> &'static str {
    match slot {
        Slot::A => "slot-a.bin",
        Slot::B => "slot-b.bin",
    }
}

impl FileSlots {
    /// Opens (or creates, erased) the two slot files of `capacity` bytes in
    /// `dir`.
    ///
    /// # Errors
    /// The directory or a file cannot be made, read or sized.
    pub fn open(dir: &Path, capacity: usize) -> io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let mut slots = [vec![0xFF; capacity], vec![0xFF; capacity]];
        let open = |slot: Slot, mirror: &mut Vec<u8>| -> io::Result<File> {
            let path = dir.join(name(slot));
            let f = File::options().read(true).write(true).create(true).truncate(false).open(&path)?;
            let len = usize::try_from(f.metadata()?.len()).unwrap_or(usize::MAX);
            if len == capacity {
                f.read_exact_at(mirror, 0)?;
            } else {
                // New, or of another capacity: erased.
                f.set_len(0)?;
                f.write_all_at(mirror, 0)?;
            }
            Ok(f)
        };
        let a = open(Slot::A, &mut slots[0]).map_err(|e| with_path(e, &dir.join(name(Slot::A))))?;
        let b = open(Slot::B, &mut slots[1]).map_err(|e| with_path(e, &dir.join(name(Slot::B))))?;
        Ok(Self { dir: dir.to_path_buf(), slots, files: [a, b] })
    }

    /// Records that `slot` drives with a blob of `blob_len` bytes (after
    /// `UdsServer::take_activation`).
    ///
    /// # Errors
    /// The record cannot be written.
    pub fn record_activation(&self, slot: Slot, blob_len: usize) -> io::Result<()> {
        let path = self.dir.join("active");
        let tmp = self.dir.join("active.tmp");
        let letter = match slot {
            Slot::A => 'a',
            Slot::B => 'b',
        };
        let mut f = File::create(&tmp)?;
        writeln!(f, "{letter} {blob_len}")?;
        f.sync_all()?;
        std::fs::rename(&tmp, &path)?;
        self.files[index(slot)].sync_all()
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

/// Why the recorded slot cannot drive.
#[derive(Debug, thiserror::Error)]
pub enum BootError {
    /// The record is not `a LEN` or `b LEN`.
    #[error("{path}: expected \"a LEN\" or \"b LEN\", found {found:?}")]
    Record {
        /// The record file.
        path: PathBuf,
        /// What it holds.
        found: String,
    },
    /// The record's length does not fit the slot.
    #[error("{path}: a blob of {len} bytes and its signature do not fit a slot of {capacity}")]
    Length {
        /// The record file.
        path: PathBuf,
        /// The recorded blob length.
        len: usize,
        /// The slot's bytes.
        capacity: usize,
    },
    /// The slot's signature does not verify under the ECU's key.
    #[error("{0}: the image's signature does not verify under the ECU's key")]
    Signature(PathBuf),
    /// The slot's blob fails its checks.
    #[error("{path}: {source}")]
    Blob {
        /// The slot file.
        path: PathBuf,
        /// The blob's error.
        source: BlobError,
    },
}

/// The slot the last activation chose and its blob, checked again: `None`
/// where nothing was ever activated.
///
/// # Errors
/// [`BootError`]: the record, the signature or the blob.
pub fn boot<const N: usize>(
    slots: &FileSlots,
    verifier: &impl ImageVerifier,
) -> Result<Option<(Slot, Vec<u8>)>, BootError> {
    let path = slots.dir.join("active");
    let Ok(text) = std::fs::read_to_string(&path) else { return Ok(None) };
    let bad = || BootError::Record { path: path.clone(), found: text.trim().to_owned() };
    let (slot, len) = match text.split_whitespace().collect::<Vec<_>>()[..] {
        ["a", n] => (Slot::A, n.parse::<usize>().map_err(|_| bad())?),
        ["b", n] => (Slot::B, n.parse::<usize>().map_err(|_| bad())?),
        _ => return Err(bad()),
    };
    let bytes = slots.read(slot);
    let file = slots.dir.join(name(slot));
    let (Some(blob), Some(sig)) = (bytes.get(..len), bytes.get(len..len.saturating_add(SIGNATURE_LEN))) else {
        return Err(BootError::Length { path, len, capacity: bytes.len() });
    };
    let sig: &[u8; SIGNATURE_LEN] = sig.try_into().map_err(|_| bad())?;
    if !verifier.verify(blob, sig) {
        return Err(BootError::Signature(file));
    }
    Policy::<N>::from_bytes(blob).map_err(|source| BootError::Blob { path: file, source })?;
    Ok(Some((slot, blob.to_vec())))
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

    #[test]
    fn an_activated_slot_drives_again_after_a_restart_and_a_damaged_one_does_not() {
        let dir = temp_dir("boot");
        let key = [9_u8; 32];
        let verifier = Ed25519Verifier::new(public_key(&key));
        let (blob, image) = (blob(), sign_image(&blob(), &key));
        {
            let mut slots = FileSlots::open(&dir, 4096).unwrap();
            assert!(boot::<64>(&slots, &verifier).unwrap().is_none(), "nothing activated yet");
            slots.erase(Slot::B).unwrap();
            for (k, chunk) in image.chunks(100).enumerate() {
                slots.write(Slot::B, k * 100, chunk).unwrap();
            }
            slots.record_activation(Slot::B, blob.len()).unwrap();
        }
        // The restart.
        let slots = FileSlots::open(&dir, 4096).unwrap();
        assert_eq!(boot::<64>(&slots, &verifier).unwrap(), Some((Slot::B, blob.clone())));
        // Another key's ECU refuses it.
        let other = Ed25519Verifier::new(public_key(&[8; 32]));
        assert!(matches!(boot::<64>(&slots, &other), Err(BootError::Signature(_))));
        drop(slots);
        // One flipped bit in the slot's file.
        let file = dir.join("slot-b.bin");
        let mut bytes = std::fs::read(&file).unwrap();
        bytes[10] ^= 0x04;
        std::fs::write(&file, &bytes).unwrap();
        let slots = FileSlots::open(&dir, 4096).unwrap();
        let e = boot::<64>(&slots, &verifier).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("{}: the image's signature does not verify under the ECU's key", file.display())
        );
        // A record that names no slot, or a length past the slot.
        std::fs::write(dir.join("active"), "c 12\n").unwrap();
        let e = boot::<64>(&slots, &verifier).unwrap_err();
        assert!(e.to_string().ends_with("expected \"a LEN\" or \"b LEN\", found \"c 12\""), "{e}");
        std::fs::write(dir.join("active"), "a 5000\n").unwrap();
        assert!(matches!(boot::<64>(&slots, &verifier), Err(BootError::Length { len: 5000, capacity: 4096, .. })));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
