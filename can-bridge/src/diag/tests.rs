//! A tester and an ECU over channels: the whole flash sequence, and what a
//! tester hears when the ECU refuses.

use super::*;
use firmware_core::uds::UdsConfig;
use firmware_core::wire::policy_status::UpdateResult;
use std::sync::mpsc::{channel, Receiver as Rx, Sender as Tx};

/// One end of a pair of channels.
struct Chan {
    tx: Tx<Vec<u8>>,
    rx: Rx<Vec<u8>>,
}

impl FrameLink for Chan {
    fn send(&mut self, data: &[u8]) -> io::Result<()> {
        self.tx.send(data.to_vec()).map_err(|_| io::Error::other("peer gone"))
    }
    fn recv(&mut self, timeout: Duration) -> io::Result<Option<Vec<u8>>> {
        Ok(self.rx.recv_timeout(timeout).ok())
    }
}

const SECRET: u32 = 0xC0FF_EE00;
const KEY_SEED: [u8; 32] = [9; 32];

type Diag = EcuDiag<RamSlots, Ed25519Verifier, 512>;

/// Runs an ECU on its end until the tester's end closes; returns it.
fn ecu(cfg: IsoTpConfig) -> (Chan, std::thread::JoinHandle<Diag>) {
    let (to_ecu, ecu_rx) = channel::<Vec<u8>>();
    let (ecu_tx, to_tester) = channel::<Vec<u8>>();
    let server = UdsServer::new(
        // Small blocks: many TransferData requests, each in several frames.
        UdsConfig { secret: SECRET, max_block: 40, ..UdsConfig::DEFAULT },
        RamSlots::new(8192),
        Ed25519Verifier::new(public_key(&KEY_SEED)),
        Slot::A,
    );
    let handle = std::thread::spawn(move || {
        let mut diag: Diag = EcuDiag::new(cfg, server);
        let start = Instant::now();
        let mut entropy = 0x1234_u32;
        while let Ok(frame) = ecu_rx.recv() {
            entropy = entropy.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let now = u64::try_from(start.elapsed().as_micros()).unwrap();
            for out in diag.on_frame(now, &frame, entropy) {
                let _ = ecu_tx.send(out);
            }
        }
        diag
    });
    (Chan { tx: to_ecu, rx: to_tester }, handle)
}

/// A valid blob: `docs/weights.md`'s example.
pub(crate) fn blob() -> Vec<u8> {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/weights.md")).unwrap();
    let start = doc.find("<!-- example-blob:start -->").unwrap();
    let end = doc.find("<!-- example-blob:end -->").unwrap();
    doc[start..end]
        .lines()
        .filter(|l| l.starts_with("    "))
        .flat_map(|l| l.split_whitespace().map(|h| u8::from_str_radix(h, 16).unwrap()).collect::<Vec<_>>())
        .collect()
}

#[test]
fn a_signed_blob_is_flashed_into_the_inactive_slot_and_activated() {
    for cfg in [IsoTpConfig::CLASSIC, IsoTpConfig::FD64, IsoTpConfig { block_size: 4, ..IsoTpConfig::CLASSIC }] {
        let (link, ecu) = ecu(cfg);
        let mut tester = Tester::new(link, cfg);
        let image = sign_image(&blob(), &KEY_SEED);
        let mut seen = Vec::new();
        let report = tester.flash(&image, Slot::B, SECRET, |done, total| seen.push((done, total))).unwrap();
        assert_eq!((report.bytes, report.blocks), (image.len(), image.len().div_ceil(38)));
        // A 40-byte request: a first and five consecutive frames on classic
        // CAN, one single frame on CAN FD.
        let per_block = if cfg.tx_dl == 8 { 6 } else { 1 };
        assert!(report.frames >= per_block * report.blocks, "{report:?}");
        assert_eq!(seen.last(), Some(&(image.len(), image.len())));
        drop(tester);
        let mut diag = ecu.join().unwrap();
        assert_eq!(&diag.server.store().read(Slot::B)[..image.len()], &image[..]);
        assert_eq!(diag.server.take_activation(), Some((Slot::B, blob().len())), "{cfg:?}");
        assert_eq!(diag.transport_errors, 0);
    }
}

#[test]
fn each_refusal_reaches_the_tester_with_its_meaning() {
    let cfg = IsoTpConfig::CLASSIC;
    // A wrong secret.
    let (link, _ecu) = ecu(cfg);
    let e = Tester::new(link, cfg).flash(&sign_image(&blob(), &KEY_SEED), Slot::B, 1, |_, _| {}).unwrap_err();
    assert_eq!(e.to_string(), "SecurityAccess (key): the ECU refused with 0x35 invalidKey (is --secret the ECU's?)");
    // The active slot.
    let (link, _ecu) = ecu(cfg);
    let e = Tester::new(link, cfg).flash(&sign_image(&blob(), &KEY_SEED), Slot::A, SECRET, |_, _| {}).unwrap_err();
    assert!(e.to_string().starts_with("RequestDownload: the ECU refused with 0x70"), "{e}");
    // Another key's signature.
    let (link, ecu) = ecu(cfg);
    let e = Tester::new(link, cfg).flash(&sign_image(&blob(), &[1; 32]), Slot::B, SECRET, |_, _| {}).unwrap_err();
    assert_eq!(
        e.to_string(),
        "the ECU's check refused the image: its signature does not verify under the ECU's key (the active weights keep driving)"
    );
    let mut diag = ecu.join().unwrap();
    assert_eq!((diag.server.take_activation(), diag.server.active()), (None, Slot::A));
}

/// A link that does something to one frame the tester sends: loses it,
/// sends it twice, or flips a bit in it; and can turn the ECU's flow
/// controls into WAITs.
struct Faulty {
    inner: Chan,
    sent: usize,
    at: usize,
    fault: Fault,
    waits: usize,
}

#[derive(Clone, Copy, PartialEq)]
enum Fault {
    Lose,
    Twice,
    Flip,
    Wait,
}

impl FrameLink for Faulty {
    fn send(&mut self, data: &[u8]) -> io::Result<()> {
        self.sent += 1;
        match self.fault {
            Fault::Lose if self.sent == self.at => Ok(()),
            Fault::Twice if self.sent == self.at => {
                self.inner.send(data)?;
                self.inner.send(data)
            }
            Fault::Flip if self.sent == self.at => {
                let mut d = data.to_vec();
                d[5] ^= 0x01;
                self.inner.send(&d)
            }
            _ => self.inner.send(data),
        }
    }
    fn recv(&mut self, timeout: Duration) -> io::Result<Option<Vec<u8>>> {
        // After the first flow control, a storm of WAITs.
        if self.waits > 0 {
            self.waits -= 1;
            return Ok(Some(vec![0x31, 0, 0, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC]));
        }
        let got = self.inner.recv(timeout)?;
        Ok(match got {
            Some(mut f) if self.fault == Fault::Wait && f.first() == Some(&0x30) => {
                f[0] = 0x31;
                self.waits = 20;
                Some(f)
            }
            other => other,
        })
    }
}

/// The third frame of the first TransferData request: after the session,
/// seed and key requests (a single frame each) and RequestDownload (a first
/// and a consecutive frame), a consecutive frame.
const IN_TRANSFER: usize = 8;

#[test]
fn faults_in_transit_end_the_download_and_the_active_slot_keeps_driving() {
    let cfg = IsoTpConfig::CLASSIC;
    let image = sign_image(&blob(), &KEY_SEED);
    for (fault, want) in [
        (Fault::Lose, "TransferData: no response within 0.5 s"),
        (Fault::Twice, "TransferData: no response within 0.5 s"),
        (Fault::Flip, "its signature does not verify"),
        (Fault::Wait, "RequestDownload: ISO-TP: 11 WAIT flow controls in a row"),
    ] {
        let (link, ecu) = ecu(cfg);
        let faulty = Faulty { inner: link, sent: 0, at: IN_TRANSFER, fault, waits: 0 };
        let mut tester = Tester::new(faulty, cfg).with_timeout(Duration::from_millis(500));
        let e = tester.flash(&image, Slot::B, SECRET, |_, _| {}).unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
        drop(tester);
        let mut diag = ecu.join().unwrap();
        assert_eq!((diag.server.take_activation(), diag.server.active()), (None, Slot::A));
        // What POLICY_STATUS byte 15 reports.
        let update = diag.server.update_status().result;
        match fault {
            Fault::Lose | Fault::Twice => {
                assert!(diag.transport_errors > 0, "the ECU counted the broken sequence");
                assert_eq!(update, UpdateResult::TransportFailed);
            }
            Fault::Flip => assert_eq!(update, UpdateResult::SignatureRefused),
            // The ECU sent the WAITs (a tester-side failure), nothing to report.
            Fault::Wait => assert_eq!(update, UpdateResult::None),
        }
    }
}
