//! ASC reader: never panics, accounts for every line, and what it reads
//! writes back as ASC that reads as the same records.
#![no_main]
use can_log::asc::{AscReader, AscWriter};
use can_log::candump::Record;
use can_log::{OnError, MAX_KEPT};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut r = AscReader::new(data, OnError::Skip);
    let records: Vec<Record> = r.by_ref().map(|x| x.expect("skip mode reports no syntax error").1).collect();
    assert_eq!(records.len() + r.other_lines() + r.skipped_count(), r.lines_read());
    assert!(r.skipped().len() <= MAX_KEPT);
    // Times the writer can hold (past u64 nanoseconds a read time saturates).
    let Some(start) = records.iter().map(|x| x.timestamp).min() else { return };
    if records.iter().any(|x| x.timestamp.as_nanos() >= u128::from(u64::MAX)) {
        return;
    }
    let mut w = AscWriter::new(Vec::new(), start).expect("header");
    for x in &records {
        w.write(x).expect("a record read from ASC writes back");
    }
    let text = w.finish().expect("end");
    let back: Vec<Record> = AscReader::new(&text[..], OnError::Fail).map(|x| x.expect("our own ASC").1).collect();
    assert_eq!(back, records);
});
