//! candump reader: never panics, accounts for every line, and what it reads
//! writes back to text that reads as the same entry.
#![no_main]
use can_log::candump::{format_entry, parse_entry, OnError, Reader, MAX_KEPT};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut r = Reader::new(data, OnError::Skip);
    let mut entries = 0;
    while let Some(item) = r.next_entry() {
        let (_, e) = item.expect("skip mode reports no syntax error");
        let text = format_entry(&e);
        assert_eq!(parse_entry(&text).as_ref(), Ok(&e), "parse(format(e)) == e for {text:?}");
        entries += 1;
    }
    assert_eq!(entries + r.blank_lines() + r.skipped_count(), r.lines_read());
    assert!(r.skipped().len() <= MAX_KEPT);
});
