//! BLF reader: never panics and holds bounded memory on any bytes, read as a
//! whole file and as the objects of a valid header's file (stored and
//! deflated containers); what it reads writes back as BLF that reads as the
//! same records.
#![no_main]
use can_log::blf::{BlfReader, BlfWriter};
use can_log::candump::Record;
use can_log::{OnError, MAX_KEPT};
use libfuzzer_sys::fuzz_target;
use std::io::{Cursor, Write};

/// A header (start 2026-12-23 03:40:01.250 UTC) and one container of `data`.
fn wrapped(data: &[u8], deflate: bool) -> Vec<u8> {
    let mut h = b"LOGG".to_vec();
    h.extend_from_slice(&144_u32.to_le_bytes());
    h.resize(40, 0);
    for v in [2026_u16, 12, 3, 23, 3, 40, 1, 250] {
        h.extend_from_slice(&v.to_le_bytes());
    }
    h.resize(144, 0);
    let body = if deflate {
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
        z.write_all(data).expect("in memory");
        z.finish().expect("in memory")
    } else {
        data.to_vec()
    };
    h.extend_from_slice(b"LOBJ");
    h.extend_from_slice(&16_u16.to_le_bytes());
    h.extend_from_slice(&1_u16.to_le_bytes());
    h.extend_from_slice(&(32 + body.len() as u32).to_le_bytes());
    h.extend_from_slice(&10_u32.to_le_bytes());
    h.extend_from_slice(&u16::from(deflate).wrapping_mul(2).to_le_bytes());
    h.extend_from_slice(&[0; 6]);
    h.extend_from_slice(&(data.len() as u32).to_le_bytes());
    h.extend_from_slice(&[0; 4]);
    h.extend_from_slice(&body);
    h
}

fn check(bytes: &[u8]) {
    let mut r = BlfReader::new(bytes, OnError::Skip);
    let mut records: Vec<Record> = Vec::new();
    while let Some(x) = r.next() {
        match x {
            Ok((_, rec)) => records.push(rec),
            // Only a missing header ends a skipping reader with an error.
            Err(e) => assert!(r.header().is_none() || matches!(e, can_log::LogError::Io { .. }), "{e}"),
        }
    }
    assert!(r.skipped().len() <= MAX_KEPT);
    let Some(start) = records.iter().map(|x| x.timestamp).min() else { return };
    if records.iter().any(|x| x.timestamp.as_nanos() >= u128::from(u64::MAX)) {
        return;
    }
    let mut w = BlfWriter::new(Cursor::new(Vec::new()), start).expect("header");
    for x in &records {
        w.write(x).expect("a record read from BLF writes back");
    }
    let out = w.finish().expect("end").into_inner();
    let back: Vec<Record> = BlfReader::new(&out[..], OnError::Fail).map(|x| x.expect("our own BLF").1).collect();
    // BLF keeps the time from the millisecond of the first frame in ns.
    let norm = |v: &[Record]| v.iter().map(|r| (r.timestamp.as_nanos(), r.interface.clone(), r.frame.clone(), r.direction)).collect::<Vec<_>>();
    assert_eq!(norm(&back), norm(&records));
}

fuzz_target!(|data: &[u8]| {
    match data.first() {
        Some(b'L') => check(data),
        Some(&b) => check(&wrapped(&data[1..], b & 1 == 1)),
        None => check(data),
    }
});
