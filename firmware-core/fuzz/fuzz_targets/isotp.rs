//! ISO-TP: a receiver fed arbitrary frames, and a sender fed arbitrary flow
//! controls, then a whole transfer of a message taken from the input.
//! Checked: no panic; a completed message is never longer than the buffer
//! and, from a single frame, equals that frame's bytes; a sender never
//! reports more bytes sent than its message has; the transfer delivers the
//! message whole whatever frame length, block size and STmin the input picks.
#![no_main]
use firmware_core::isotp::{IsoTpConfig, Pci, Receiver, RxEvent, Sender, StMin, TxStep, FD_LENGTHS};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    let Some((&sel, rest)) = input.split_first() else { return };
    let tx_dl = if sel & 1 == 0 { 8 } else { FD_LENGTHS[usize::from(sel >> 1) % FD_LENGTHS.len()] as u8 };
    let cfg = IsoTpConfig {
        tx_dl,
        padding: (sel & 0x10 != 0).then_some(0x55),
        block_size: sel >> 5,
        st_min: StMin(sel.rotate_left(3) & 0x03),
        ..IsoTpConfig::CLASSIC
    };
    // Frames: a length byte, then that many bytes.
    let mut rx = Receiver::<300>::new(cfg);
    let mut tx = Sender::new(cfg, b"the message of the sender under fuzzed flow control").expect("a message");
    let mut at = rest;
    let mut t = 0_u64;
    while let Some((&n, tail)) = at.split_first() {
        let n = usize::from(n) % 65;
        let frame = tail.get(..n).unwrap_or(tail);
        at = tail.get(n..).unwrap_or(&[]);
        t += 700;
        let step = rx.on_frame(t, frame);
        if step.event == RxEvent::Complete {
            assert!(rx.message().len() <= 300);
            if let Ok(Pci::Single(data)) = Pci::parse(frame) {
                assert_eq!(rx.message(), data);
            }
        }
        let _ = rx.poll(t);
        let _ = tx.on_flow_control(t, frame);
        let _ = tx.poll(t);
        assert!(tx.sent() <= 52);
    }
    // A clean transfer of the input itself.
    let msg = &rest[..rest.len().min(4096)];
    let Ok(mut s) = Sender::new(cfg, msg) else { return };
    let mut r = Receiver::<4096>::new(cfg);
    for _ in 0..10_000 {
        match s.poll(t) {
            TxStep::Send(f) => {
                let step = r.on_frame(t, f.data());
                assert!(!matches!(step.event, RxEvent::Failed(_)), "{:?}", step.event);
                if let Some(fc) = step.send {
                    s.on_flow_control(t, fc.data()).expect("our own flow control");
                }
            }
            TxStep::Sleep { until_us } => t = until_us,
            TxStep::Done => {
                assert_eq!(r.message(), msg);
                return;
            }
            other => panic!("{other:?}"),
        }
    }
    panic!("the transfer did not end");
});
