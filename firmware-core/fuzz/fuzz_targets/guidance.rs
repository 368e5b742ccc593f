//! GUIDANCE decoder: never panics; what parses re-emits byte for byte.
#![no_main]
use firmware_core::wire::{ClassicFrame, Frame, Guidance, GuidanceRepr, GUIDANCE};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let view = GuidanceRepr::parse(&Guidance::new_unchecked(data));
    if let Ok(r) = view {
        let mut out = data.to_vec();
        r.emit(&mut Guidance::new_unchecked(&mut out[..])).expect("parsed values re-encode");
        assert_eq!(out, data, "emit(parse(x)) == x");
    }
    if let Some(f) = <ClassicFrame as Frame>::new(GUIDANCE.can_id(), data) {
        assert_eq!(GuidanceRepr::from_frame(&f).ok(), view.ok());
    }
});
