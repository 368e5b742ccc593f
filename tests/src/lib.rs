//! Cross-crate integration and hardware-in-the-loop tests of hugdrl.
//!
//! The tests live in `tests/tests/*.rs`; helper scripts they run are in
//! `tests/scripts/`.
