use super::*;
use proptest::prelude::*;
use std::vec;
use std::vec::Vec;

fn msg(n: usize) -> Vec<u8> {
    (0..n).map(|i| (i as u8).wrapping_mul(7).wrapping_add(1)).collect()
}

fn send(s: &mut Sender<'_>, now_us: u64) -> Vec<u8> {
    match s.poll(now_us) {
        TxStep::Send(f) => f.data().to_vec(),
        other => panic!("expected a frame, got {other:?}"),
    }
}

#[test]
fn a_short_message_is_one_single_frame() {
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &[1, 2, 3]).unwrap();
    assert_eq!(send(&mut s, 0), [0x03, 1, 2, 3, 0xCC, 0xCC, 0xCC, 0xCC]);
    assert_eq!(s.poll(0), TxStep::Done);
    let unpadded = IsoTpConfig { padding: None, ..IsoTpConfig::CLASSIC };
    let mut s = Sender::new(unpadded, &[1, 2, 3]).unwrap();
    assert_eq!(send(&mut s, 0), [0x03, 1, 2, 3]);
    let mut r = Receiver::<8>::new(unpadded);
    assert_eq!(r.on_frame(0, &[0x03, 1, 2, 3]).event, RxEvent::Complete);
    assert_eq!(r.message(), [1, 2, 3]);
}

#[test]
fn can_fd_single_frames_escape_their_length_past_seven_bytes() {
    let m = msg(20);
    let mut s = Sender::new(IsoTpConfig::FD64, &m).unwrap();
    let f = send(&mut s, 0);
    assert_eq!(f.len(), 24, "22 bytes padded to the next CAN FD length");
    assert_eq!(&f[..2], [0x00, 20]);
    assert_eq!(&f[2..22], &m[..]);
    assert_eq!(&f[22..], [0xCC, 0xCC]);
    let mut r = Receiver::<64>::new(IsoTpConfig::FD64);
    assert_eq!(r.on_frame(0, &f).event, RxEvent::Complete);
    assert_eq!(r.message(), &m[..]);
    // Seven bytes still go in a classic-length frame.
    let mut s = Sender::new(IsoTpConfig::FD64, &m[..7]).unwrap();
    assert_eq!(send(&mut s, 0)[..2], [0x07, m[0]]);
}

#[test]
fn a_long_message_goes_as_first_consecutive_and_flow_control_frames() {
    let m = msg(20);
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &m).unwrap();
    let mut r = Receiver::<64>::new(IsoTpConfig::CLASSIC);
    let ff = send(&mut s, 0);
    assert_eq!(ff, [0x10, 0x14, m[0], m[1], m[2], m[3], m[4], m[5]]);
    assert_eq!(s.poll(10), TxStep::AwaitFlowControl { until_us: 1_000_000 });
    let step = r.on_frame(0, &ff);
    assert_eq!(step.event, RxEvent::InProgress);
    let fc = step.send.unwrap();
    assert_eq!(fc.data(), [0x30, 0x00, 0x00, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC]);
    s.on_flow_control(100, fc.data()).unwrap();
    let cf1 = send(&mut s, 100);
    assert_eq!(cf1, [0x21, m[6], m[7], m[8], m[9], m[10], m[11], m[12]]);
    let cf2 = send(&mut s, 100);
    assert_eq!(cf2, [0x22, m[13], m[14], m[15], m[16], m[17], m[18], m[19]]);
    assert_eq!(s.poll(100), TxStep::Done);
    assert_eq!(r.on_frame(200, &cf1), RxStep::of(RxEvent::InProgress, None));
    assert_eq!(r.on_frame(300, &cf2).event, RxEvent::Complete);
    assert_eq!(r.message(), &m[..]);
}

#[test]
fn block_size_and_separation_time_are_kept() {
    let rx_cfg = IsoTpConfig { block_size: 2, st_min: StMin::from_us(5000), ..IsoTpConfig::CLASSIC };
    let m = msg(40); // FF 6 + 5 CFs (7, 7, 7, 7, 6)
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &m).unwrap();
    let mut r = Receiver::<64>::new(rx_cfg);
    let fc = r.on_frame(0, &send(&mut s, 0)).send.unwrap();
    assert_eq!(fc.data()[..3], [0x30, 0x02, 0x05]);
    s.on_flow_control(0, fc.data()).unwrap();
    let mut t = 0;
    let mut flow_controls = 0;
    loop {
        match s.poll(t) {
            TxStep::Send(f) => {
                let step = r.on_frame(t, f.data());
                if let Some(fc) = step.send {
                    flow_controls += 1;
                    s.on_flow_control(t, fc.data()).unwrap();
                }
                if step.event == RxEvent::Complete {
                    break;
                }
            }
            TxStep::Sleep { until_us } => {
                assert_eq!(until_us % 5000, 0, "STmin 5 ms after the last frame");
                t = until_us;
            }
            other => panic!("{other:?} at {t}"),
        }
    }
    assert_eq!(r.message(), &m[..]);
    assert_eq!(flow_controls, 2, "after CF 2 and CF 4");
    // CF 1, 3 and 5 go at once after flow control, 2 and 4 5 ms after 1 and 3.
    assert_eq!(t, 10_000);
}

#[test]
fn separation_and_n_bs_run_from_the_confirmed_send() {
    // STmin 5 ms, blocks of 2: FF, FC, CF 1, CF 2, FC, ...
    let m = msg(40);
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &m).unwrap();
    send(&mut s, 0);
    s.confirm(700); // the FF left late: N_Bs runs from 700
    assert_eq!(s.poll(700), TxStep::AwaitFlowControl { until_us: 700 + IsoTpConfig::CLASSIC.n_bs_us as u64 });
    s.on_flow_control(1_000, &[0x30, 0x02, 0x05]).unwrap();
    send(&mut s, 1_000);
    // CF 1 polled at 1 ms but written at 4 ms: CF 2 waits for 9 ms, not 6.
    s.confirm(4_000);
    assert_eq!(s.poll(6_000), TxStep::Sleep { until_us: 9_000 });
    // A confirmation with no frame outstanding changes nothing.
    s.confirm(8_000);
    assert_eq!(s.poll(8_000), TxStep::Sleep { until_us: 9_000 });
    // Unconfirmed sends keep the poll's time.
    send(&mut s, 9_000);
    assert!(matches!(s.poll(9_000), TxStep::AwaitFlowControl { .. }));
    s.on_flow_control(9_500, &[0x30, 0x02, 0x05]).unwrap();
    send(&mut s, 9_500);
    assert_eq!(s.poll(9_500), TxStep::Sleep { until_us: 14_500 });
}

#[test]
fn a_wrong_sequence_number_ends_the_message() {
    let m = msg(30);
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &m).unwrap();
    let mut r = Receiver::<64>::new(IsoTpConfig::CLASSIC);
    r.on_frame(0, &send(&mut s, 0));
    s.on_flow_control(0, &[0x30, 0, 0]).unwrap();
    let _lost = send(&mut s, 0);
    let cf2 = send(&mut s, 0);
    assert_eq!(r.on_frame(0, &cf2).event, RxEvent::Failed(IsoTpError::WrongSequence { expected: 1, got: 2 }));
    assert!(!r.busy());
    assert_eq!(r.on_frame(0, &send(&mut s, 0)).event, RxEvent::Ignored, "the rest is ignored");
    assert_eq!(r.message(), &[] as &[u8]);
}

#[test]
fn a_message_too_long_for_the_buffer_is_refused_with_overflow() {
    let m = msg(20);
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &m).unwrap();
    let mut r = Receiver::<16>::new(IsoTpConfig::CLASSIC);
    let step = r.on_frame(0, &send(&mut s, 0));
    assert_eq!(step.event, RxEvent::Failed(IsoTpError::Overflow { len: 20, capacity: 16 }));
    let fc = step.send.unwrap();
    assert_eq!(fc.data()[..3], [0x32, 0x00, 0x00]);
    assert_eq!(s.on_flow_control(0, fc.data()), Err(IsoTpError::ReceiverOverflow));
    assert_eq!(s.poll(0), TxStep::Failed(IsoTpError::ReceiverOverflow));
}

#[test]
fn time_outs_end_a_message_on_both_sides() {
    let m = msg(20);
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &m).unwrap();
    let mut r = Receiver::<64>::new(IsoTpConfig::CLASSIC);
    r.on_frame(0, &send(&mut s, 0));
    assert_eq!(s.poll(1_000_000), TxStep::AwaitFlowControl { until_us: 1_000_000 });
    assert_eq!(s.poll(1_000_001), TxStep::Failed(IsoTpError::FlowControlTimeout));
    assert_eq!(r.poll(1_000_000), None);
    assert_eq!(r.poll(1_000_001), Some(IsoTpError::ConsecutiveTimeout));
    assert!(!r.busy());
}

#[test]
fn a_storm_of_wait_frames_is_given_up_after_the_limit() {
    let m = msg(20);
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &m).unwrap();
    send(&mut s, 0);
    for k in 1..=u64::from(DEFAULT_MAX_WAITS) {
        s.on_flow_control(k * 900_000, &[0x31, 0, 0]).unwrap();
        assert_eq!(s.poll(k * 900_000), TxStep::AwaitFlowControl { until_us: k * 900_000 + 1_000_000 });
    }
    assert_eq!(s.on_flow_control(10_000_000, &[0x31, 0, 0]), Err(IsoTpError::TooManyWaits(11)));
    assert_eq!(s.on_flow_control(10_000_000, &[0x30, 0, 0]), Ok(()), "ignored once failed");
    assert!(matches!(s.poll(10_000_000), TxStep::Failed(IsoTpError::TooManyWaits(11))));
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &m).unwrap();
    send(&mut s, 0);
    assert_eq!(s.on_flow_control(0, &[0x35, 0, 0]), Err(IsoTpError::InvalidFlowStatus(5)));
}

#[test]
fn a_message_past_4095_bytes_uses_the_32_bit_first_frame() {
    let m = msg(5000);
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &m).unwrap();
    let ff = send(&mut s, 0);
    assert_eq!(ff, [0x10, 0x00, 0x00, 0x00, 0x13, 0x88, m[0], m[1]]);
    let mut r = Receiver::<8192>::new(IsoTpConfig::CLASSIC);
    s.on_flow_control(0, r.on_frame(0, &ff).send.unwrap().data()).unwrap();
    let mut frames = 1;
    while let TxStep::Send(f) = s.poll(0) {
        frames += 1;
        r.on_frame(0, f.data());
    }
    assert_eq!(frames, 1 + (5000 - 2_usize).div_ceil(7));
    assert_eq!(r.message(), &m[..]);
    // The escape with a length the 12 bits carry is malformed.
    assert!(Pci::parse(&[0x10, 0x00, 0x00, 0x00, 0x0F, 0xFF, 1, 2]).is_err());
}

#[test]
fn a_new_message_interrupts_the_one_being_received() {
    let m = msg(20);
    let mut s = Sender::new(IsoTpConfig::CLASSIC, &m).unwrap();
    let mut r = Receiver::<64>::new(IsoTpConfig::CLASSIC);
    r.on_frame(0, &send(&mut s, 0));
    let step = r.on_frame(0, &[0x02, 0xAA, 0xBB]);
    assert!(step.interrupted);
    assert_eq!(step.event, RxEvent::Complete);
    assert_eq!(r.message(), [0xAA, 0xBB]);
}

#[test]
fn malformed_frames_are_errors_not_panics() {
    for f in [
        &[][..],
        &[0x00],                         // SF of length 0
        &[0x08, 1, 2, 3, 4, 5, 6, 7],    // SF of 8 in a classic frame
        &[0x05, 1, 2],                   // SF longer than its frame
        &[0x10, 0x14, 1, 2, 3, 4, 5],    // FF shorter than 8 bytes
        &[0x10, 0x07, 1, 2, 3, 4, 5, 6], // FF of a single frame's length
        &[0x30, 0x00],                   // FC without STmin
        &[0x40, 0, 0, 0, 0, 0, 0, 0],    // reserved type
    ] {
        assert!(Pci::parse(f).is_err(), "{f:02X?}");
        let mut r = Receiver::<64>::new(IsoTpConfig::CLASSIC);
        assert!(matches!(r.on_frame(0, f).event, RxEvent::Failed(IsoTpError::Malformed { .. })), "{f:02X?}");
    }
    // A CF shorter than its slot.
    let mut r = Receiver::<64>::new(IsoTpConfig::CLASSIC);
    r.on_frame(0, &[0x10, 20, 0, 1, 2, 3, 4, 5]);
    assert!(matches!(r.on_frame(0, &[0x21, 6, 7]).event, RxEvent::Failed(IsoTpError::Malformed { .. })));
    assert_eq!(Sender::new(IsoTpConfig::CLASSIC, &[]).err(), Some(IsoTpError::Length));
}

#[test]
fn separation_times_encode_as_flow_control_carries_them() {
    for (us, code, back) in [
        (0, 0x00, 0),
        (1, 0xF1, 100),
        (100, 0xF1, 100),
        (450, 0xF5, 500),
        (900, 0xF9, 900),
        (950, 0x01, 1000),
        (5000, 0x05, 5000),
        (127_000, 0x7F, 127_000),
        (500_000, 0x7F, 127_000),
    ] {
        assert_eq!(StMin::from_us(us), StMin(code), "{us} µs");
        assert_eq!(StMin(code).as_us(), back);
    }
    for reserved in [0x80, 0xF0, 0xFA, 0xFF] {
        assert_eq!(StMin(reserved).as_us(), 127_000);
    }
}

#[test]
fn frame_lengths_that_cannot_be_are_refused() {
    assert!(IsoTpConfig::CLASSIC.validate().is_ok());
    assert!(IsoTpConfig::FD64.validate().is_ok());
    assert_eq!(IsoTpConfig { tx_dl: 9, ..IsoTpConfig::CLASSIC }.validate().unwrap_err().field, "tx_dl");
    assert!(IsoTpConfig { n_cr_us: 0, ..IsoTpConfig::CLASSIC }.validate().is_err());
}

/// Runs a whole transfer; returns the message received and the frames sent.
fn transfer(tx: IsoTpConfig, rx: IsoTpConfig, m: &[u8]) -> (Vec<u8>, usize) {
    let mut s = Sender::new(tx, m).unwrap();
    let mut r = Receiver::<5000>::new(rx);
    let (mut t, mut frames) = (0_u64, 0);
    for _ in 0..100_000 {
        match s.poll(t) {
            TxStep::Send(f) => {
                frames += 1;
                assert!(f.data().len() == 8 || FD_LENGTHS.contains(&f.data().len()) || tx.padding.is_none());
                let step = r.on_frame(t, f.data());
                if let Some(fc) = step.send {
                    s.on_flow_control(t, fc.data()).unwrap();
                }
                if let RxEvent::Failed(e) = step.event {
                    panic!("{e}");
                }
            }
            TxStep::Sleep { until_us } => t = until_us,
            TxStep::Done => return (r.message().to_vec(), frames),
            other => panic!("{other:?}"),
        }
        t += 10;
    }
    panic!("no end");
}

proptest! {
    #[test]
    fn every_message_arrives_whole_at_every_frame_length(
        len in 1_usize..5000,
        dl in prop::sample::select(vec![8_u8, 12, 16, 20, 24, 32, 48, 64]),
        padded in any::<bool>(),
        bs in 0_u8..9,
        st in prop::sample::select(vec![0_u8, 1, 0xF3]),
    ) {
        let m = msg(len);
        let tx = IsoTpConfig { tx_dl: dl, padding: padded.then_some(0xAA), ..IsoTpConfig::CLASSIC };
        let rx = IsoTpConfig { block_size: bs, st_min: StMin(st), ..IsoTpConfig::CLASSIC };
        let (got, frames) = transfer(tx, rx, &m);
        prop_assert_eq!(&got, &m);
        let dl = usize::from(dl);
        let sf_max = if dl > 8 { dl - 2 } else { 7 };
        let ff = if len > 4095 { dl - 6 } else { dl - 2 };
        let want = if len <= sf_max { 1 } else { 1 + (len - ff).div_ceil(dl - 1) };
        prop_assert_eq!(frames, want);
    }

    #[test]
    fn arbitrary_frames_never_panic(frames in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..65), 0..40)) {
        let mut r = Receiver::<256>::new(IsoTpConfig::FD64);
        let m = msg(300);
        let mut s = Sender::new(IsoTpConfig::FD64, &m).unwrap();
        for (k, f) in frames.iter().enumerate() {
            let t = k as u64 * 1000;
            let _ = r.on_frame(t, f);
            let _ = r.poll(t);
            prop_assert!(r.message().len() <= 256);
            let _ = s.on_flow_control(t, f);
            let _ = s.poll(t);
            prop_assert!(s.sent() <= m.len());
        }
    }
}
