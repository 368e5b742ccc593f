use super::*;
use std::vec::Vec;

const SCRATCH: usize = 64;
const CAP: usize = 4096;

/// Two RAM slots.
#[derive(Debug)]
struct Ram([Vec<u8>; 2]);

impl Ram {
    fn new() -> Self {
        Self([std::vec![0xFF; CAP], std::vec![0xFF; CAP]])
    }
    fn idx(slot: Slot) -> usize {
        match slot {
            Slot::A => 0,
            Slot::B => 1,
        }
    }
}

impl SlotStore for Ram {
    fn capacity(&self) -> usize {
        CAP
    }
    fn erase(&mut self, slot: Slot) -> Result<(), StoreError> {
        self.0[Self::idx(slot)].fill(0xFF);
        Ok(())
    }
    fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), StoreError> {
        let s = &mut self.0[Self::idx(slot)];
        s.get_mut(offset..offset + data.len()).ok_or(StoreError)?.copy_from_slice(data);
        Ok(())
    }
    fn read(&self, slot: Slot) -> &[u8] {
        &self.0[Self::idx(slot)]
    }
}

/// `ed25519-compact` as the verifier (the tests' reference).
pub(crate) struct Ed25519(pub(crate) ed25519_compact::PublicKey);

impl ImageVerifier for Ed25519 {
    fn verify(&self, blob: &[u8], signature: &[u8; SIGNATURE_LEN]) -> bool {
        self.0.verify(blob, &ed25519_compact::Signature::new(*signature)).is_ok()
    }
}

/// The tests' signing key.
pub(crate) fn keys() -> ed25519_compact::KeyPair {
    ed25519_compact::KeyPair::from_seed(ed25519_compact::Seed::new([7; 32]))
}

/// The valid blob `docs/weights.md` shows.
fn blob() -> Vec<u8> {
    crate::policy::tests::example_blob()
}

fn image(blob: &[u8]) -> Vec<u8> {
    let mut v = blob.to_vec();
    v.extend_from_slice(keys().sk.sign(blob, None).as_ref());
    v
}

const SECRET: u32 = 0x1234_5678;

fn server() -> UdsServer<Ram, Ed25519, SCRATCH> {
    let cfg = UdsConfig { secret: SECRET, ..UdsConfig::DEFAULT };
    UdsServer::new(cfg, Ram::new(), Ed25519(keys().pk), Slot::A)
}

fn key(seed: [u8; 4]) -> [u8; 4] {
    security_key(SECRET, u32::from_be_bytes(seed)).to_be_bytes()
}

fn ask(s: &mut UdsServer<Ram, Ed25519, SCRATCH>, t: u64, req: &[u8]) -> Vec<u8> {
    s.handle(t, req, 0xA5A5_0000).map(|r| r.data().to_vec()).unwrap_or_default()
}

/// Programming session, unlocked.
fn unlock(s: &mut UdsServer<Ram, Ed25519, SCRATCH>) {
    assert_eq!(ask(s, 0, &[0x10, 0x02]), [0x50, 0x02, 0x00, 0x32, 0x01, 0xF4]);
    let seed = ask(s, 0, &[0x27, 0x01]);
    assert_eq!(seed[..2], [0x67, 0x01]);
    let k = key([seed[2], seed[3], seed[4], seed[5]]);
    assert_eq!(ask(s, 0, &[0x27, 0x02, k[0], k[1], k[2], k[3]]), [0x67, 0x02]);
}

fn download(s: &mut UdsServer<Ram, Ed25519, SCRATCH>, slot: u8, img: &[u8]) {
    let n = (img.len() as u32).to_be_bytes();
    assert_eq!(ask(s, 0, &[0x34, 0x00, 0x44, 0, 0, 0, slot, n[0], n[1], n[2], n[3]]), [0x74, 0x20, 0x0F, 0xFF]);
    for (k, chunk) in img.chunks(50).enumerate() {
        let bsc = (k + 1) as u8;
        let mut req = std::vec![0x36, bsc];
        req.extend_from_slice(chunk);
        assert_eq!(ask(s, 0, &req), [0x76, bsc]);
    }
    assert_eq!(ask(s, 0, &[0x37]), [0x77]);
}

#[test]
fn a_signed_image_is_downloaded_checked_and_activated_at_the_boundary() {
    let mut s = server();
    unlock(&mut s);
    let img = image(&blob());
    download(&mut s, 1, &img);
    assert_eq!(&s.store().read(Slot::B)[..img.len()], &img[..]);
    assert_eq!(ask(&mut s, 0, &[0x31, 0x01, 0xFF, 0x01]), [0x71, 0x01, 0xFF, 0x01, 0x00]);
    assert_eq!(ask(&mut s, 0, &[0x31, 0x01, 0x02, 0x01]), [0x71, 0x01, 0x02, 0x01, 0x00]);
    assert_eq!(s.active(), Slot::A, "until the boundary");
    assert_eq!(s.take_activation(), Some((Slot::B, blob().len())));
    assert_eq!(s.active(), Slot::B);
    assert_eq!(s.take_activation(), None, "once");
    assert_eq!(s.stats.activations, 1);
}

#[test]
fn a_bad_signature_or_a_broken_blob_is_never_activated() {
    let blob = blob();
    // A bit flipped in transit: the signature no longer verifies.
    let mut flipped = image(&blob);
    flipped[3] ^= 0x10;
    // A broken blob signed anyway: it fails its own CRC.
    let mut broken = blob.clone();
    let last = broken.len() - 1;
    broken[last] ^= 1;
    for (img, status) in [(flipped, 1), (image(&broken), 2)] {
        let mut s = server();
        unlock(&mut s);
        download(&mut s, 1, &img);
        assert_eq!(ask(&mut s, 0, &[0x31, 0x01, 0xFF, 0x01]), [0x71, 0x01, 0xFF, 0x01, status]);
        assert_eq!(ask(&mut s, 0, &[0x31, 0x01, 0x02, 0x01]), [0x7F, 0x31, 0x22]);
        assert_eq!(s.take_activation(), None);
        assert_eq!((s.active(), s.stats.failed_checks), (Slot::A, 1));
    }
}

#[test]
fn downloads_need_the_programming_session_and_security_access() {
    let mut s = server();
    let req = [0x34, 0x00, 0x44, 0, 0, 0, 1, 0, 0, 1, 0];
    assert_eq!(ask(&mut s, 0, &req), [0x7F, 0x34, 0x7F], "default session");
    assert_eq!(ask(&mut s, 0, &[0x27, 0x01]), [0x7F, 0x27, 0x7F]);
    ask(&mut s, 0, &[0x10, 0x02]);
    assert_eq!(ask(&mut s, 0, &req), [0x7F, 0x34, 0x33], "locked");
    assert_eq!(ask(&mut s, 0, &[0x27, 0x02, 0, 0, 0, 0]), [0x7F, 0x27, 0x24], "a key before a seed");
    unlock(&mut s);
    assert_eq!(ask(&mut s, 0, &[0x27, 0x01]), [0x67, 0x01, 0, 0, 0, 0], "unlocked: seed zero");
    assert_eq!(ask(&mut s, 0, &[0x34, 0x00, 0x44, 0, 0, 0, 0, 0, 0, 1, 0]), [0x7F, 0x34, 0x70], "the active slot");
    assert_eq!(ask(&mut s, 0, &[0x34, 0x00, 0x44, 0, 0, 0, 1, 0, 1, 0, 0]), [0x7F, 0x34, 0x70], "too big");
    assert_eq!(ask(&mut s, 0, &[0x34, 0x00, 0x44, 0, 0, 0, 2, 0, 0, 1, 0]), [0x7F, 0x34, 0x31], "no slot 2");
    assert_eq!(ask(&mut s, 0, &[0x34, 0x11, 0x44, 0, 0, 0, 1, 0, 0, 1, 0]), [0x7F, 0x34, 0x31], "compressed");
    assert_eq!(ask(&mut s, 0, &[0x34, 0x00, 0x44, 0, 0, 0, 1]), [0x7F, 0x34, 0x13]);
}

#[test]
fn wrong_keys_lock_security_access_for_the_delay() {
    let mut s = server();
    ask(&mut s, 0, &[0x10, 0x02]);
    for nrc in [0x35, 0x35, 0x36] {
        ask(&mut s, 0, &[0x27, 0x01]);
        assert_eq!(ask(&mut s, 0, &[0x27, 0x02, 0xDE, 0xAD, 0xBE, 0xEF]), [0x7F, 0x27, nrc]);
    }
    assert_eq!(ask(&mut s, 9_999_999, &[0x27, 0x01]), [0x7F, 0x27, 0x37]);
    assert_eq!(ask(&mut s, 10_000_000, &[0x27, 0x01])[..2], [0x67, 0x01]);
    assert_eq!(s.stats.wrong_keys, 3);
}

#[test]
fn block_counters_are_checked_and_a_repeated_block_is_not_rewritten() {
    let mut s = server();
    unlock(&mut s);
    let img = image(&blob());
    let n = (img.len() as u32).to_be_bytes();
    ask(&mut s, 0, &[0x34, 0x00, 0x44, 0, 0, 0, 1, n[0], n[1], n[2], n[3]]);
    let mut first = std::vec![0x36, 1];
    first.extend_from_slice(&img[..40]);
    assert_eq!(ask(&mut s, 0, &first), [0x76, 1]);
    let mut again = std::vec![0x36, 1];
    again.extend_from_slice(&[0_u8; 40]);
    assert_eq!(ask(&mut s, 0, &again), [0x76, 1], "acknowledged");
    assert_eq!(&s.store().read(Slot::B)[..40], &img[..40], "not rewritten");
    assert_eq!(ask(&mut s, 0, &[0x36, 3, 0]), [0x7F, 0x36, 0x73]);
    assert_eq!(ask(&mut s, 0, &[0x37]), [0x7F, 0x37, 0x24], "exit before the last byte");
    let mut over = std::vec![0x36, 2];
    over.extend_from_slice(&std::vec![0_u8; img.len()]);
    assert_eq!(ask(&mut s, 0, &over), [0x7F, 0x36, 0x71], "past the announced size");
    assert_eq!(ask(&mut s, 0, &[0x31, 0x01, 0xFF, 0x01]), [0x7F, 0x31, 0x24], "check before the exit");
}

#[test]
fn a_reset_or_a_power_loss_mid_download_leaves_the_active_slot() {
    let mut s = server();
    unlock(&mut s);
    let img = image(&blob());
    let n = (img.len() as u32).to_be_bytes();
    ask(&mut s, 0, &[0x34, 0x00, 0x44, 0, 0, 0, 1, n[0], n[1], n[2], n[3]]);
    ask(&mut s, 0, &[0x36, 1, 1, 2, 3]);
    assert!(!s.take_reset());
    assert_eq!(ask(&mut s, 0, &[0x11, 0x01]), [0x51, 0x01]);
    assert!(s.take_reset(), "the runtime is told to reset, once");
    assert!(!s.take_reset());
    assert_eq!((s.session(), s.active(), s.stats.dropped), (Session::Default, Slot::A, 1));
    assert_eq!(ask(&mut s, 0, &[0x36, 2, 4]), [0x7F, 0x36, 0x7F]);
    // Power lost: a new server over the same store, the slot half written.
    let UdsServer { store, .. } = s;
    let cfg = UdsConfig { secret: SECRET, ..UdsConfig::DEFAULT };
    let mut s: UdsServer<Ram, Ed25519, SCRATCH> = UdsServer::new(cfg, store, Ed25519(keys().pk), Slot::A);
    unlock(&mut s);
    assert_eq!(ask(&mut s, 0, &[0x31, 0x01, 0x02, 0x01]), [0x7F, 0x31, 0x24], "nothing to activate");
    assert_eq!(s.active(), Slot::A);
}

#[test]
fn each_update_event_is_recorded_for_policy_status() {
    use crate::wire::policy_status::{UpdateResult as U, UpdateStatus};
    let mut s = server();
    assert_eq!(s.update_status(), UpdateStatus::NONE);
    let last = |s: &UdsServer<Ram, Ed25519, SCRATCH>| (s.update_status().result, s.update_status().events);
    ask(&mut s, 0, &[0x10, 0x02]);
    ask(&mut s, 0, &[0x27, 0x01]);
    ask(&mut s, 0, &[0x27, 0x02, 0xDE, 0xAD, 0xBE, 0xEF]);
    assert_eq!(last(&s), (U::AccessRefused, 1));
    // A download without SecurityAccess counts as one too.
    assert_eq!(ask(&mut s, 0, &[0x34, 0x00, 0x44, 0, 0, 0, 1, 0, 0, 1, 0]), [0x7F, 0x34, 0x33]);
    assert_eq!(last(&s), (U::AccessRefused, 2));
    let mut flipped = image(&blob());
    flipped[3] ^= 0x10;
    unlock(&mut s);
    download(&mut s, 1, &flipped);
    ask(&mut s, 0, &[0x31, 0x01, 0xFF, 0x01]);
    assert_eq!(last(&s), (U::SignatureRefused, 3));
    let mut broken = blob();
    let end = broken.len() - 1;
    broken[end] ^= 1;
    download(&mut s, 1, &image(&broken));
    ask(&mut s, 0, &[0x31, 0x01, 0xFF, 0x01]);
    assert_eq!(last(&s), (U::BlobRefused, 4));
    // Half a download, then a reset.
    let n = (image(&blob()).len() as u32).to_be_bytes();
    ask(&mut s, 0, &[0x34, 0x00, 0x44, 0, 0, 0, 1, n[0], n[1], n[2], n[3]]);
    ask(&mut s, 0, &[0x36, 1, 1, 2, 3]);
    ask(&mut s, 0, &[0x11, 0x01]);
    assert_eq!(last(&s), (U::Dropped, 5));
    // A reset with no download under way is no update event.
    ask(&mut s, 0, &[0x11, 0x01]);
    assert_eq!(last(&s), (U::Dropped, 5));
    unlock(&mut s);
    download(&mut s, 1, &image(&blob()));
    ask(&mut s, 0, &[0x31, 0x01, 0xFF, 0x01]);
    ask(&mut s, 0, &[0x31, 0x01, 0x02, 0x01]);
    assert_eq!(last(&s), (U::Dropped, 5), "activated only at the boundary");
    s.take_activation();
    assert_eq!(last(&s), (U::Activated, 6));
    assert_eq!(s.update_status().to_byte(), 0x61);
}

#[test]
fn a_silent_session_falls_back_to_default_after_s3() {
    let mut s = server();
    unlock(&mut s);
    assert_eq!(ask(&mut s, 4_000_000, &[0x3E, 0x80]), Vec::<u8>::new(), "suppressed");
    s.poll(9_000_000);
    assert_eq!(s.session(), Session::Programming, "TesterPresent kept it");
    s.poll(9_000_001);
    assert_eq!(s.session(), Session::Default);
    assert_eq!(ask(&mut s, 9_000_002, &[0x34, 0x00, 0x44, 0, 0, 0, 1, 0, 0, 1, 0]), [0x7F, 0x34, 0x7F]);
    assert_eq!(ask(&mut s, 0, &[0x22, 0xF1, 0x90]), [0x7F, 0x22, 0x11], "ReadDataByIdentifier: not here");
    assert_eq!(s.handle(0, &[], 0), None);
}

proptest::proptest! {
    #[test]
    fn arbitrary_requests_never_panic_or_switch_slots(
        reqs in proptest::collection::vec(proptest::collection::vec(proptest::prelude::any::<u8>(), 0..20), 0..60)
    ) {
        let mut s = server();
        for (k, r) in reqs.iter().enumerate() {
            let _ = s.handle(k as u64 * 1000, r, k as u32);
            s.poll(k as u64 * 1000);
            proptest::prop_assert_eq!(s.take_activation(), None);
        }
        proptest::prop_assert_eq!(s.active(), Slot::A);
    }
}
