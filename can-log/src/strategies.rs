//! Frames for the readers' and writers' property tests.

use crate::candump::{CanId, LogFrame, CAN_EFF_MASK, FD_LENGTHS};
use proptest::prelude::*;

/// Standard and extended identifiers.
pub fn id() -> impl Strategy<Value = CanId> + Clone {
    prop_oneof![(0_u16..=0x7FF).prop_map(CanId::Standard), (0_u32..=CAN_EFF_MASK).prop_map(CanId::Extended)]
}

/// Classic data frames of 0–8 bytes, an 8-byte one sometimes with a raw
/// DLC of 9–15.
pub fn data() -> impl Strategy<Value = LogFrame> {
    (id(), proptest::collection::vec(any::<u8>(), 0..=8), 9_u8..=15, any::<bool>()).prop_map(|(id, data, d, use_d)| {
        let len8_dlc = (use_d && data.len() == 8).then_some(d);
        LogFrame::Data { id, data, len8_dlc }
    })
}

/// Remote frames of 0–8 bytes, likewise.
pub fn remote() -> impl Strategy<Value = LogFrame> {
    (id(), 0_u8..=8, 9_u8..=15, any::<bool>()).prop_map(|(id, len, d, use_d)| LogFrame::Remote {
        id,
        len,
        len8_dlc: (use_d && len == 8).then_some(d),
    })
}

/// CAN FD frames of every length, their flags from `flags`.
pub fn fd(flags: impl Strategy<Value = u8>) -> impl Strategy<Value = LogFrame> {
    (id(), flags, 0_usize..16, any::<u8>()).prop_map(|(id, flags, k, fill)| LogFrame::Fd {
        id,
        flags,
        data: vec![fill; FD_LENGTHS[k]],
    })
}
