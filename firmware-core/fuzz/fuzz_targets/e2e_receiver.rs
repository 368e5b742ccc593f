//! E2E Profile 2 receiver fed an arbitrary sequence of cycles. Each input
//! byte is an operation: a silent cycle, a valid frame (with a counter step
//! chosen by the byte), a corrupted frame, or a repeat. Checked: no panic; a
//! usable status only for frames that verify and advance the counter within
//! the allowed step; the OK count equals the usable statuses; after more
//! silent cycles than the time-out the status is Timeout.
#![no_main]
use firmware_core::e2e::{verify, E2eStatus, Protector, Receiver};
use firmware_core::wire::STEERING;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|ops: &[u8]| {
    let config = STEERING.receiver_config();
    let mut rx = Receiver::new(config);
    let mut tx = Protector::new(config.ids);
    let mut last = [0_u8; 8];
    let mut usable = 0_u32;
    let mut silent = 0_u32;
    for &op in ops {
        let frame: Option<[u8; 8]> = match op & 0x03 {
            0 => None,
            1 | 2 => {
                // Skip (op >> 2) & 7 counter values: lost frames.
                let skip = (op >> 2) & 0x07;
                tx.set_next_counter(tx.next_counter().wrapping_add(skip));
                let mut f = [0_u8; 8];
                f[2] = op;
                f[3] = op.rotate_left(3);
                tx.protect(&mut f).expect("8 bytes");
                if op & 0x03 == 2 {
                    let bit = usize::from(op >> 2) % 64;
                    f[bit / 8] ^= 1 << (bit % 8);
                }
                last = f;
                Some(f)
            }
            _ => Some(last),
        };
        let status = rx.check(frame.as_ref().map(|f| &f[..]));
        if status.is_usable() {
            usable += 1;
            let f = frame.expect("usable needs a frame");
            assert!(verify(&f, &config.ids, 8).is_ok());
        }
        if let E2eStatus::OkSomeLost { lost } = status {
            assert!(lost >= 1 && lost < config.max_delta_counter);
        }
        silent = if frame.is_none() { silent + 1 } else { 0 };
        if silent > u32::from(config.timeout_cycles) {
            assert_eq!(status, E2eStatus::Timeout);
        }
    }
    assert_eq!(rx.stats().ok, usable);
});
