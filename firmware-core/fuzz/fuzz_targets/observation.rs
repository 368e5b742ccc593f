//! OBSERVATION decoder: never panics; what parses re-emits byte for byte.
#![no_main]
use firmware_core::wire::{FdFrame, FdFrameBuf, Observation, ObservationRepr, OBSERVATION};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let view = ObservationRepr::parse(&Observation::new_unchecked(data));
    if let Ok(r) = view {
        let mut out = data.to_vec();
        r.emit(&mut Observation::new_unchecked(&mut out[..])).expect("parsed values re-encode");
        assert_eq!(out, data, "emit(parse(x)) == x");
        let again = ObservationRepr::new(r.layout, r.step, r.features()).expect("parsed features are in range");
        assert_eq!(again.features(), r.features());
    }
    if let Some(f) = <FdFrameBuf as FdFrame>::new(OBSERVATION.can_id(), data) {
        assert_eq!(ObservationRepr::from_frame(&f).ok(), view.ok());
    }
});
