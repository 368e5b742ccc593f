use super::*;
use crate::uds::tests::{keys, Ed25519};
use crate::uds::{SlotStore, StoreError};
use std::string::ToString;
use std::vec::Vec;

const SCRATCH: usize = 64;

/// Two slots in RAM.
struct Ram([Vec<u8>; 2]);

impl SlotStore for Ram {
    fn capacity(&self) -> usize {
        self.0[0].len()
    }
    fn erase(&mut self, slot: Slot) -> Result<(), StoreError> {
        self.0[slot as usize].fill(0xFF);
        Ok(())
    }
    fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), StoreError> {
        self.0[slot as usize].get_mut(offset..offset + data.len()).ok_or(StoreError)?.copy_from_slice(data);
        Ok(())
    }
    fn read(&self, slot: Slot) -> &[u8] {
        &self.0[slot as usize]
    }
}

/// Two record units; `cut` programs only that many bytes of the next write
/// (a power loss mid-write), `fail` refuses it.
struct Units {
    copies: [[u8; 64]; 2],
    cut: Option<usize>,
    fail: bool,
}

impl Units {
    fn erased() -> Self {
        Self { copies: [[0xFF; 64]; 2], cut: None, fail: false }
    }
}

impl RecordStore for Units {
    fn read_copy(&self, copy: RecordCopy) -> &[u8] {
        &self.copies[copy as usize]
    }
    fn write_copy(&mut self, copy: RecordCopy, record: &[u8; RECORD_LEN]) -> Result<(), StoreError> {
        if self.fail {
            return Err(StoreError);
        }
        let unit = &mut self.copies[copy as usize];
        unit.fill(0xFF);
        let n = self.cut.take().unwrap_or(RECORD_LEN);
        unit[..n].copy_from_slice(&record[..n]);
        Ok(())
    }
}

/// Both slots hold the signed example blob.
fn slots() -> (Ram, u32, usize) {
    let blob = crate::policy::tests::example_blob();
    let mut image = blob.clone();
    image.extend_from_slice(keys().sk.sign(&blob, None).as_ref());
    let mut s = std::vec![0xFF; 4096];
    s[..image.len()].copy_from_slice(&image);
    let crc = Policy::<'_, SCRATCH>::from_bytes(&blob).unwrap().blob_crc();
    (Ram([s.clone(), s]), crc, blob.len())
}

#[test]
fn a_record_is_these_bytes() {
    let r = BootRecord { sequence: 0x0102_0304, slot: Slot::B, blob_len: 0x0007_A0C6, blob_crc: 0xDEAD_BEEF };
    let bytes = r.emit();
    let head = [
        0x48, 0x47, 0x42, 0x52, // HGBR
        0x04, 0x03, 0x02, 0x01, // sequence
        0x0B, 0xFF, 0xFF, 0xFF, // slot B, reserved
        0xC6, 0xA0, 0x07, 0x00, // blob length 500 934
        0xEF, 0xBE, 0xAD, 0xDE, // blob CRC
    ];
    assert_eq!(bytes[..20], head);
    assert_eq!(bytes[20..], crate::crc::crc32(&head).to_le_bytes());
    assert_eq!(BootRecord::parse(&bytes), Ok(r));
}

#[test]
fn erased_short_and_damaged_records_are_named() {
    let good = BootRecord { sequence: 9, slot: Slot::A, blob_len: 100, blob_crc: 1 }.emit();
    assert_eq!(BootRecord::parse(&[0xFF; 24]), Err(RecordError::Erased));
    assert_eq!(BootRecord::parse(&good[..23]), Err(RecordError::Short(23)));
    let mut bad = good;
    bad[0] = b'X';
    assert_eq!(BootRecord::parse(&bad), Err(RecordError::Magic));
    let mut bad = good;
    bad[12] ^= 0x01;
    assert!(matches!(BootRecord::parse(&bad), Err(RecordError::Crc { .. })));
    // A slot byte that is neither, with a CRC that matches it.
    let mut bad = good;
    bad[8] = 0x0C;
    let crc = crate::crc::crc32(&bad[..20]);
    bad[20..].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(BootRecord::parse(&bad), Err(RecordError::Slot(0x0C)));
}

#[test]
fn activations_alternate_copies_and_the_newest_counts_across_the_wrap() {
    let mut u = Units::erased();
    assert_eq!(records(&u), [None, None]);
    let r1 = record_activation(&mut u, Slot::B, 10, 0xB).unwrap();
    assert_eq!((r1.sequence, records(&u)[0]), (1, Some((RecordCopy::First, r1))));
    let r2 = record_activation(&mut u, Slot::A, 20, 0xA).unwrap();
    assert_eq!(records(&u), [Some((RecordCopy::Second, r2)), Some((RecordCopy::First, r1))]);
    let r3 = record_activation(&mut u, Slot::B, 30, 0xB).unwrap();
    assert_eq!(records(&u), [Some((RecordCopy::First, r3)), Some((RecordCopy::Second, r2))]);
    // Sequence numbers wrap: 0 is newer than 0xFFFF_FFFF.
    let old = BootRecord { sequence: u32::MAX, slot: Slot::A, blob_len: 1, blob_crc: 0 };
    u.copies[0][..24].copy_from_slice(&old.emit());
    u.copies[1][..24].copy_from_slice(&BootRecord { sequence: 0, ..old }.emit());
    assert_eq!(records(&u)[0].map(|(c, r)| (c, r.sequence)), Some((RecordCopy::Second, 0)));
    let next = record_activation(&mut u, Slot::B, 5, 0).unwrap();
    assert_eq!((next.sequence, records(&u)[0].map(|(c, _)| c)), (1, Some(RecordCopy::First)));
}

#[test]
fn a_power_loss_while_a_record_is_written_leaves_the_one_before() {
    let (s, crc, len) = slots();
    let v = Ed25519(keys().pk);
    let mut u = Units::erased();
    let first = record_activation(&mut u, Slot::B, len, crc).unwrap();
    // Every cut short of the whole record (0: erased and nothing programmed).
    for n in 0..RECORD_LEN {
        let mut cut = Units { copies: u.copies, cut: Some(n), fail: false };
        record_activation(&mut cut, Slot::A, len, crc).unwrap();
        assert_eq!(records(&cut), [Some((RecordCopy::First, first)), None], "cut after {n} bytes");
        assert_eq!(choose::<_, _, _, SCRATCH>(&s, &cut, &v).drive, Some(first));
    }
    // A write the store refuses changes nothing.
    let mut refused = Units { copies: u.copies, cut: None, fail: true };
    assert_eq!(record_activation(&mut refused, Slot::A, len, crc), Err(StoreError));
    assert_eq!(records(&refused)[0], Some((RecordCopy::First, first)));
}

#[test]
fn a_boot_drives_the_newest_record_that_checks_and_says_why_not_the_others() {
    let (mut s, crc, len) = slots();
    let v = Ed25519(keys().pk);
    let mut u = Units::erased();
    let none = choose::<_, _, _, SCRATCH>(&s, &u, &v);
    assert_eq!((none.drive, none.blob(&s)), (None, None));
    let b = record_activation(&mut u, Slot::B, len, crc).unwrap();
    let a = record_activation(&mut u, Slot::A, len, crc).unwrap();
    let c = choose::<_, _, _, SCRATCH>(&s, &u, &v);
    assert_eq!((c.drive, c.refused.clone()), (Some(a), [None, None]));
    assert_eq!(c.blob(&s), Some(&s.0[0][..len]));
    // Slot A damaged: slot B, activated before, drives.
    s.0[0][len / 2] ^= 0x10;
    let c = choose::<_, _, _, SCRATCH>(&s, &u, &v);
    assert_eq!((c.drive, c.refused), (Some(b), [Some((a, Refusal::Signature)), None]));
    // Another key's ECU takes neither.
    let other = Ed25519(ed25519_compact::KeyPair::from_seed(ed25519_compact::Seed::new([8; 32])).pk);
    let c = choose::<_, _, _, SCRATCH>(&s, &u, &other);
    assert_eq!(c.drive, None);
    assert_eq!(c.refused, [Some((a, Refusal::Signature)), Some((b, Refusal::Signature))]);
    // A record naming another blob than its slot holds, and one past the slot.
    let mut u = Units::erased();
    let wrong = record_activation(&mut u, Slot::B, len, crc ^ 1).unwrap();
    let c = choose::<_, _, _, SCRATCH>(&s, &u, &v);
    assert_eq!(c.refused[0], Some((wrong, Refusal::Replaced { found: crc, recorded: crc ^ 1 })));
    assert_eq!(
        c.refused[0].as_ref().unwrap().1.to_string(),
        std::format!("the slot holds blob CRC-32 0x{crc:08X}, the record activated 0x{:08X}", crc ^ 1)
    );
    let long = record_activation(&mut u, Slot::B, 4050, crc).unwrap();
    let c = choose::<_, _, _, SCRATCH>(&s, &u, &v);
    assert_eq!(c.refused[0], Some((long, Refusal::Length { blob_len: 4050, capacity: 4096 })));
}
