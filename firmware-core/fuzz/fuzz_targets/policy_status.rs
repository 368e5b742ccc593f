//! POLICY_STATUS decoder: never panics; what parses re-emits byte for byte.
#![no_main]
use firmware_core::wire::{FdFrame, FdFrameBuf, PolicyStatus, PolicyStatusRepr, POLICY_STATUS};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let view = PolicyStatusRepr::parse(&PolicyStatus::new_unchecked(data));
    if let Ok(r) = view {
        let mut out = data.to_vec();
        r.emit(&mut PolicyStatus::new_unchecked(&mut out[..])).expect("parsed values re-encode");
        assert_eq!(out, data, "emit(parse(x)) == x");
    }
    if let Some(f) = <FdFrameBuf as FdFrame>::new(POLICY_STATUS.can_id(), data) {
        assert_eq!(PolicyStatusRepr::from_frame(&f).ok(), view.ok());
    }
});
