//! The boot record read from arbitrary flash: two copies and two slots of
//! arbitrary bytes, then activations written over them. Checked: no panic;
//! a boot drives only a record one of the copies holds, and only a slot
//! whose image checks; after `record_activation` the record just written is
//! the newest, the record before it is still valid, and a boot that finds
//! the written record's slot good drives it.
#![no_main]
use firmware_core::boot::{self, BootRecord, RecordCopy, RecordStore, RECORD_LEN};
use firmware_core::crc::crc32;
use firmware_core::uds::{ImageVerifier, Slot, SlotStore, StoreError};
use libfuzzer_sys::fuzz_target;

struct Flash {
    slots: [Vec<u8>; 2],
    copies: [[u8; RECORD_LEN]; 2],
}

impl SlotStore for Flash {
    fn capacity(&self) -> usize {
        self.slots[0].len()
    }
    fn erase(&mut self, slot: Slot) -> Result<(), StoreError> {
        self.slots[slot as usize].fill(0xFF);
        Ok(())
    }
    fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), StoreError> {
        let s = &mut self.slots[slot as usize];
        s.get_mut(offset..offset + data.len()).ok_or(StoreError)?.copy_from_slice(data);
        Ok(())
    }
    fn read(&self, slot: Slot) -> &[u8] {
        &self.slots[slot as usize]
    }
}

impl RecordStore for Flash {
    fn read_copy(&self, copy: RecordCopy) -> &[u8] {
        &self.copies[copy as usize]
    }
    fn write_copy(&mut self, copy: RecordCopy, record: &[u8; RECORD_LEN]) -> Result<(), StoreError> {
        self.copies[copy as usize] = *record;
        Ok(())
    }
}

/// A stand-in signature the fuzzer can produce: the blob's CRC-32.
struct CrcCheck;

impl ImageVerifier for CrcCheck {
    fn verify(&self, blob: &[u8], sig: &[u8; 64]) -> bool {
        u32::from_le_bytes([sig[0], sig[1], sig[2], sig[3]]) == crc32(blob)
    }
}

fuzz_target!(|input: &[u8]| {
    let take = |at: &mut &[u8], n: usize| -> Vec<u8> {
        let (a, b) = at.split_at(n.min(at.len()));
        *at = b;
        let mut v = a.to_vec();
        v.resize(n, 0xFF);
        v
    };
    let mut at = input;
    let c0 = take(&mut at, RECORD_LEN);
    let c1 = take(&mut at, RECORD_LEN);
    let mut f = Flash {
        slots: [take(&mut at, 256), take(&mut at, 256)],
        copies: [c0.try_into().unwrap(), c1.try_into().unwrap()],
    };
    let check = |f: &Flash| {
        let choice = boot::choose::<_, _, _, 4096>(f, f, &CrcCheck);
        if let Some(r) = choice.drive {
            let held = [RecordCopy::First, RecordCopy::Second].map(|c| BootRecord::parse(f.read_copy(c)).ok());
            assert!(held.contains(&Some(r)), "drives a record no copy holds");
            assert!(boot::check::<_, _, 4096>(f, &CrcCheck, &r).is_ok());
            assert!(choice.blob(f).is_some());
        }
        choice
    };
    check(&f);
    for step in at.chunks(3) {
        let slot = if step[0] & 1 == 0 { Slot::A } else { Slot::B };
        let len = usize::from(*step.get(1).unwrap_or(&0));
        let before = boot::records(&f)[0];
        let written = boot::record_activation(&mut f, slot, len, u32::from(*step.get(2).unwrap_or(&0))).unwrap();
        let [newest, older] = boot::records(&f);
        assert_eq!(newest.map(|(_, r)| r), Some(written));
        assert_eq!(older.map(|(_, r)| r), before.map(|(_, r)| r), "the record before it stands");
        let choice = check(&f);
        if boot::check::<_, _, 4096>(&f, &CrcCheck, &written).is_ok() {
            assert_eq!(choice.drive, Some(written));
        }
    }
});
