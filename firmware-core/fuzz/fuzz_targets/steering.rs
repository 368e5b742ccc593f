//! STEERING decoder: never panics; what parses re-emits byte for byte; the
//! frame path agrees with the view path.
#![no_main]
use firmware_core::wire::{ClassicFrame, Frame, Steering, SteeringRepr, STEERING};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let view = SteeringRepr::parse(&Steering::new_unchecked(data));
    if let Ok(r) = view {
        let mut out = data.to_vec();
        r.emit(&mut Steering::new_unchecked(&mut out[..])).expect("parsed values re-encode");
        assert_eq!(out, data, "emit(parse(x)) == x");
    }
    if let Some(f) = <ClassicFrame as Frame>::new(STEERING.can_id(), data) {
        assert_eq!(SteeringRepr::from_frame(&f).ok(), view.ok());
    }
});
