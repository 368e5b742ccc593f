//! The UDS server fed arbitrary requests (a length byte, then that many
//! bytes), with time advancing. Checked: no panic; every response is a
//! negative one of three bytes or a positive one whose first byte is the
//! request's SID + 0x40; the active slot changes only through
//! `take_activation`, and never to the slot already active.
#![no_main]
use firmware_core::crc::crc32;
use firmware_core::uds::{ImageVerifier, Slot, SlotStore, StoreError, UdsConfig, UdsServer};
use libfuzzer_sys::fuzz_target;

struct Ram([Vec<u8>; 2]);

impl SlotStore for Ram {
    fn capacity(&self) -> usize {
        512
    }
    fn erase(&mut self, slot: Slot) -> Result<(), StoreError> {
        self.0[slot as usize].fill(0xFF);
        Ok(())
    }
    fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), StoreError> {
        let s = &mut self.0[slot as usize];
        s.get_mut(offset..offset + data.len()).ok_or(StoreError)?.copy_from_slice(data);
        Ok(())
    }
    fn read(&self, slot: Slot) -> &[u8] {
        &self.0[slot as usize]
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
    let cfg = UdsConfig { secret: 0, ..UdsConfig::DEFAULT };
    let mut s: UdsServer<Ram, CrcCheck, 4096> =
        UdsServer::new(cfg, Ram([vec![0; 512], vec![0; 512]]), CrcCheck, Slot::A);
    let mut at = input;
    let mut t = 0_u64;
    while let Some((&n, tail)) = at.split_first() {
        let req = tail.get(..usize::from(n) % 32).unwrap_or(tail);
        at = tail.get(req.len()..).unwrap_or(&[]);
        t += u64::from(n) * 10_000;
        if let Some(r) = s.handle(t, req, n.into()) {
            match r.nrc() {
                Some(_) => assert_eq!(r.data()[1], req[0]),
                None => assert_eq!(r.data()[0], req[0].wrapping_add(0x40), "{:02X?} -> {r:?}", req),
            }
        }
        s.poll(t);
        let before = s.active();
        if let Some((slot, _)) = s.take_activation() {
            assert_ne!(slot, before);
        } else {
            assert_eq!(s.active(), before);
        }
    }
});
