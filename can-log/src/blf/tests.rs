use super::*;
use crate::candump::{format_record, CanId, XlFrame};
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use std::io::Cursor;

/// An object with a version-1 header, times in `flags`' unit, padded to
/// size mod 4 as Vector writes it.
fn obj(kind: u32, flags: u32, ticks: u64, payload: &[u8]) -> Vec<u8> {
    let size = 32 + payload.len();
    let mut o = b"LOBJ".to_vec();
    o.extend_from_slice(&32_u16.to_le_bytes());
    o.extend_from_slice(&1_u16.to_le_bytes());
    o.extend_from_slice(&(size as u32).to_le_bytes());
    o.extend_from_slice(&kind.to_le_bytes());
    o.extend_from_slice(&flags.to_le_bytes());
    o.extend_from_slice(&[0; 4]);
    o.extend_from_slice(&ticks.to_le_bytes());
    o.extend_from_slice(payload);
    o.extend(std::iter::repeat_n(0, size % 4));
    o
}

/// A container of `data`, stored (method 0) or deflated.
fn container(data: &[u8], deflate: bool) -> Vec<u8> {
    let body = if deflate {
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        std::io::Write::write_all(&mut z, data).unwrap();
        z.finish().unwrap()
    } else {
        data.to_vec()
    };
    let size = 32 + body.len();
    let mut o = b"LOBJ".to_vec();
    o.extend_from_slice(&16_u16.to_le_bytes());
    o.extend_from_slice(&1_u16.to_le_bytes());
    o.extend_from_slice(&(size as u32).to_le_bytes());
    o.extend_from_slice(&10_u32.to_le_bytes());
    o.extend_from_slice(&u16::from(deflate).wrapping_mul(2).to_le_bytes());
    o.extend_from_slice(&[0; 6]);
    o.extend_from_slice(&(data.len() as u32).to_le_bytes());
    o.extend_from_slice(&[0; 4]);
    o.extend_from_slice(&body);
    o.extend(std::iter::repeat_n(0, size % 4));
    o
}

/// A header whose start is 2026-12-23 03:40:01.250 UTC (1797997201.250).
fn header() -> Vec<u8> {
    let mut h = b"LOGG".to_vec();
    h.extend_from_slice(&144_u32.to_le_bytes());
    h.extend_from_slice(&[2, 17, 0, 3, 2, 6, 8, 1]);
    h.extend_from_slice(&[0; 24]);
    for v in [2026_u16, 12, 3, 23, 3, 40, 1, 250] {
        h.extend_from_slice(&v.to_le_bytes());
    }
    h.resize(144, 0);
    h
}

fn can_message(channel: u16, flags: u8, dlc: u8, id: u32, data: [u8; 8]) -> Vec<u8> {
    let mut p = channel.to_le_bytes().to_vec();
    p.extend_from_slice(&[flags, dlc]);
    p.extend_from_slice(&id.to_le_bytes());
    p.extend_from_slice(&data);
    p
}

fn lines(bytes: &[u8]) -> (Vec<String>, BlfReader<&[u8]>) {
    let mut r = BlfReader::new(bytes, OnError::Fail);
    let out = r.by_ref().map(|x| format_record(&x.unwrap_or_else(|e| panic!("{e}")).1)).collect();
    (out, r)
}

#[test]
fn every_frame_object_reads_from_literal_bytes() {
    let mut objects = obj(1, TIME_TEN_MICS, 100, &can_message(1, 0, 3, 0x123, [0xAA, 0xBB, 0xCC, 0, 0, 0, 0, 0]));
    objects.extend(obj(
        86,
        TIME_ONE_NANS,
        2_000_001,
        &[can_message(2, 0x81, 4, 0x8000_0ABC, [0; 8]), vec![0; 12]].concat(),
    ));
    // CAN_FD_MESSAGE: 12 valid bytes, BRS.
    let mut fd = can_message(1, 0x01, 9, 0x3A0, [0; 8])[..8].to_vec();
    fd.extend_from_slice(&[0; 4]);
    fd.extend_from_slice(&[0, FD_MSG_EDL | FD_MSG_BRS, 12, 0, 0, 0, 0, 0]);
    fd.extend((1..=64).map(|b: u8| b));
    objects.extend(obj(100, TIME_ONE_NANS, 3_000_000, &fd));
    // CAN_FD_MESSAGE_64 with 8 valid bytes of which the object holds 6
    // (zero-filled, as CANoe reads it), ESI, received.
    let mut fd64 = vec![1, 8, 8, 0];
    fd64.extend_from_slice(&0x1ABC_DEF0_u32.wrapping_add(BLF_EXT_ID).to_le_bytes());
    fd64.extend_from_slice(&0_u32.to_le_bytes());
    fd64.extend_from_slice(&(FD64_EDL | FD64_ESI).to_le_bytes());
    fd64.extend_from_slice(&[0; 24]);
    fd64.extend_from_slice(&[9, 8, 7, 6, 5, 4]);
    objects.extend(obj(101, TIME_ONE_NANS, 4_000_000, &fd64));
    objects.extend(obj(65, TIME_ONE_NANS, 4_500_000, b"\x00\x00\x00\x00\x05\x00\x00\x00\x00\x00\x00\x00hello"));
    objects.extend(obj(73, TIME_ONE_NANS, 5_000_000, &[&3_u16.to_le_bytes()[..], &[0; 30]].concat()));
    // The objects split across a stored and a deflated container.
    let cut = 70;
    let mut file = header();
    file.extend(container(&objects[..cut], false));
    file.extend(container(&objects[cut..], true));
    let (got, r) = lines(&file);
    assert_eq!(
        got,
        [
            "(1797997201.251000) can0 123#AABBCC R",
            "(1797997201.252000001) can1 00000ABC#R4 T",
            "(1797997201.253000000) can0 3A0##50102030405060708090A0B0C T",
            "(1797997201.254000000) can0 1ABCDEF0##60908070605040000 R",
            "(1797997201.255000000) can2 20000000# R",
        ]
    );
    assert_eq!(r.other_objects(), &BTreeMap::from([(65, 1)]));
    assert_eq!((r.objects_read(), r.containers(), r.skipped_count()), (6, 2, 0));
    let h = r.header().unwrap();
    assert_eq!((h.application, h.application_version, h.start_ns), (2, [17, 0, 3], 1_797_997_201_250_000_000));
}

#[test]
fn bad_objects_are_skipped_counted_and_named() {
    let good = obj(1, TIME_ONE_NANS, 5, &can_message(1, 0, 1, 0x10, [7, 0, 0, 0, 0, 0, 0, 0]));
    let mut stream = good.clone();
    // A standard id over 11 bits, channel 0, an FD length of 13.
    stream.extend(obj(1, TIME_ONE_NANS, 6, &can_message(1, 0, 1, 0x800, [0; 8])));
    stream.extend(obj(1, TIME_ONE_NANS, 7, &can_message(0, 0, 1, 0x10, [0; 8])));
    stream.extend_from_slice(b"garbage!!!!!!");
    stream.extend(good.clone());
    let mut file = header();
    file.extend(container(&stream, true));
    // A container that does not inflate, then a good one.
    let mut broken = container(&good, true);
    let n = broken.len();
    broken[n - 8] ^= 0xFF;
    file.extend(broken);
    file.extend(container(&good, true));
    let mut r = BlfReader::new(&file[..], OnError::Skip);
    let got: Vec<String> = r.by_ref().map(|x| format_record(&x.unwrap().1)).collect();
    assert_eq!(got.len(), 3, "{got:?}");
    let why: Vec<String> = r.skipped().iter().map(ToString::to_string).collect();
    assert_eq!(r.skipped_count(), 4, "{why:#?}");
    assert!(why[0].starts_with("object 2 (in the container at byte 144 of the file): standard id 0x800"), "{why:?}");
    assert!(why[1].contains("channel 0"), "{why:?}");
    assert!(why[2].contains("where an object ('LOBJ') should start"), "{why:?}");
    assert!(why[3].contains("does not inflate"), "{why:?}");
    // Fail mode stops at the first.
    let mut r = BlfReader::new(&file[..], OnError::Fail);
    assert!(r.next().unwrap().is_ok());
    let e = r.next().unwrap().unwrap_err().to_string();
    assert!(e.contains("standard id 0x800"), "{e}");
    assert!(r.next().is_none());
}

#[test]
fn a_file_that_is_not_blf_says_so() {
    let e = BlfReader::new(&b"(1.000000) can0 123#00\n"[..], OnError::Skip).next().unwrap().unwrap_err().to_string();
    assert!(e.contains("no BLF file header"), "{e}");
    let mut truncated = header();
    truncated.extend(container(&obj(1, 2, 0, &can_message(1, 0, 0, 1, [0; 8])), true));
    truncated.truncate(truncated.len() - 5);
    let mut r = BlfReader::new(&truncated[..], OnError::Fail);
    let e = r.next().unwrap().unwrap_err().to_string();
    assert!(e.contains("the file ends inside an object"), "{e}");
}

#[test]
fn sizes_past_the_limits_are_refused_without_allocating() {
    let mut file = header();
    let mut huge = b"LOBJ".to_vec();
    huge.extend_from_slice(&16_u16.to_le_bytes());
    huge.extend_from_slice(&1_u16.to_le_bytes());
    huge.extend_from_slice(&u32::MAX.to_le_bytes());
    huge.extend_from_slice(&10_u32.to_le_bytes());
    file.extend(huge);
    file.extend(container(&obj(1, 2, 0, &can_message(1, 0, 0, 1, [0; 8])), true));
    let mut r = BlfReader::new(&file[..], OnError::Skip);
    assert_eq!(r.by_ref().filter_map(Result::ok).count(), 1, "the container after the bad size still reads");
    assert!(r.skipped()[0].reason.contains("claims 4294967295 bytes"), "{:?}", r.skipped());
}

fn record() -> impl Strategy<Value = Record> {
    let id = prop_oneof![(0_u16..=0x7FF).prop_map(CanId::Standard), (0_u32..=0x1FFF_FFFF).prop_map(CanId::Extended)];
    let frame = prop_oneof![
        (id.clone(), proptest::collection::vec(any::<u8>(), 0..=8)).prop_map(|(id, data)| LogFrame::Data {
            id,
            data,
            len8_dlc: None
        }),
        (id.clone(), 9_u8..=15).prop_map(|(id, dlc)| LogFrame::Data { id, data: vec![0x5A; 8], len8_dlc: Some(dlc) }),
        (id.clone(), 0_u8..=8).prop_map(|(id, len)| LogFrame::Remote { id, len, len8_dlc: None }),
        (id, 0_usize..16, 0_u8..4, any::<u8>()).prop_map(|(id, k, f, b)| LogFrame::Fd {
            id,
            flags: FD_FLAG_FDF | f,
            data: vec![b; FD_LENGTHS[k]]
        }),
        Just(LogFrame::Error { class: 0, data: Vec::new() }),
    ];
    (0_u64..3_000_000_000, prop_oneof![3 => 0_u16..4, 1 => 254_u16..300], frame, any::<bool>()).prop_map(
        |(dt_us, ch, frame, tx)| Record {
            timestamp: Timestamp::from_nanos(1_797_997_201_250_000_000 + dt_us * 1000 + dt_us % 1000, 9),
            interface: format!("can{ch}"),
            direction: Some(if tx && !matches!(frame, LogFrame::Error { .. }) { Direction::Tx } else { Direction::Rx }),
            frame,
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn write_then_read_is_the_identity(mut records in proptest::collection::vec(record(), 1..300), level in 0_u32..=9) {
        records.sort_by_key(|r| r.timestamp);
        let mut w = BlfWriter::new(Cursor::new(Vec::new()), records[0].timestamp).unwrap().with_level(level);
        for r in &records {
            w.write(r).unwrap();
        }
        let bytes = w.finish().unwrap().into_inner();
        let mut r = BlfReader::new(&bytes[..], OnError::Fail);
        let back: Vec<Record> = r.by_ref().map(|x| x.unwrap().1).collect();
        prop_assert_eq!(&back, &records);
        let h = r.header().unwrap();
        prop_assert_eq!(h.objects as usize, records.len());
        prop_assert_eq!(h.file_bytes as usize, bytes.len());
        prop_assert_eq!(h.start_ns, records[0].timestamp.as_nanos() / 1_000_000 * 1_000_000);
    }
}

#[test]
fn objects_straddle_containers_and_read_back() {
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let mut records: Vec<Record> = (0..6000).map(|_| record().new_tree(&mut runner).unwrap().current()).collect();
    records.sort_by_key(|r| r.timestamp);
    let mut w = BlfWriter::new(Cursor::new(Vec::new()), records[0].timestamp).unwrap();
    for r in &records {
        w.write(r).unwrap();
    }
    let bytes = w.finish().unwrap().into_inner();
    let mut r = BlfReader::new(&bytes[..], OnError::Fail);
    let back: Vec<Record> = r.by_ref().map(|x| x.unwrap().1).collect();
    assert!(r.containers() >= 3, "{} containers", r.containers());
    assert_eq!(back, records);
}

#[test]
fn times_before_1990_count_from_the_epoch() {
    let rec = |us: u64| Record {
        timestamp: Timestamp::from_nanos(us * 1000, 9),
        interface: "vcan0".into(),
        frame: LogFrame::Data { id: CanId::Standard(0x101), data: vec![1], len8_dlc: None },
        direction: Some(Direction::Rx),
    };
    let mut w = BlfWriter::new(Cursor::new(Vec::new()), rec(5_300_000).timestamp).unwrap();
    w.write(&rec(5_300_000)).unwrap();
    w.write(&rec(5_310_000)).unwrap();
    let bytes = w.finish().unwrap().into_inner();
    assert_eq!(bytes[40..56], [0; 16], "no date in the header");
    let (got, _) = lines(&bytes);
    assert_eq!(got, ["(5.300000000) can0 101#01 R", "(5.310000000) can0 101#01 R"]);
}

#[test]
fn what_blf_cannot_hold_is_an_error() {
    let mut w = BlfWriter::new(Cursor::new(Vec::new()), Timestamp::from_micros(1)).unwrap();
    let mut r = Record {
        timestamp: Timestamp::from_micros(1),
        interface: "chassis".into(),
        frame: LogFrame::Data { id: CanId::Standard(1), data: vec![], len8_dlc: None },
        direction: None,
    };
    assert!(matches!(w.write(&r), Err(BlfWriteError::NoChannel(_))));
    r.interface = "can0".into();
    r.frame = LogFrame::Xl(XlFrame { prio: 1, vcid: 0, flags: 0x80, sdt: 0, af: 0, data: vec![1] });
    assert!(matches!(w.write(&r), Err(BlfWriteError::Xl(_))));
    r.frame = LogFrame::Data { id: CanId::Standard(1), data: vec![], len8_dlc: None };
    r.timestamp = Timestamp::from_micros(0);
    w.write(&r).unwrap();
}

/// A valid header, then 100 MB of garbage strewn with object headers of
/// every read type and of containers (random sizes, stored and "deflated"):
/// read within bounded memory, never panicking.
#[test]
fn a_hundred_megabytes_of_garbage_in_bounded_memory() {
    struct Garbage {
        left: usize,
        state: u64,
        head: Vec<u8>,
    }
    impl Garbage {
        fn next(&mut self) -> u64 {
            self.state ^= self.state << 13;
            self.state ^= self.state >> 7;
            self.state ^= self.state << 17;
            self.state
        }
    }
    impl std::io::Read for Garbage {
        fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
            if !self.head.is_empty() {
                let n = out.len().min(self.head.len());
                out[..n].copy_from_slice(&self.head[..n]);
                self.head.drain(..n);
                return Ok(n);
            }
            let n = out.len().min(self.left).min(1 << 16);
            let mut k = 0;
            while k < n {
                let r = self.next();
                if r.is_multiple_of(61) && n - k >= 24 {
                    let kinds = [10_u32, 1, 86, 100, 101, 73, 2, 65];
                    out[k..k + 4].copy_from_slice(b"LOBJ");
                    out[k + 4..k + 6].copy_from_slice(&[16_u16, 32, 40][(r >> 8) as usize % 3].to_le_bytes());
                    out[k + 6..k + 8].copy_from_slice(&((r >> 12) as u16 % 3).to_le_bytes());
                    out[k + 8..k + 12].copy_from_slice(&((r >> 16) as u32 % 300).to_le_bytes());
                    out[k + 12..k + 16].copy_from_slice(&kinds[(r >> 40) as usize % kinds.len()].to_le_bytes());
                    out[k + 16..k + 18].copy_from_slice(&((r >> 44) as u16 % 3).to_le_bytes());
                    k += 18;
                } else {
                    out[k] = r as u8;
                    k += 1;
                }
            }
            self.left -= n;
            Ok(n)
        }
    }
    let input = Garbage { left: 100 << 20, state: 0x9E37_79B9_7F4A_7C15, head: header() };
    let mut r = BlfReader::new(std::io::BufReader::with_capacity(1 << 16, input), OnError::Skip);
    let mut most = 0;
    while let Some(x) = r.next() {
        assert!(x.is_ok(), "{x:?}");
        most = most.max(r.stream.capacity());
    }
    assert!(r.skipped_count() > 1000, "{} skipped", r.skipped_count());
    assert_eq!(r.skipped().len(), MAX_KEPT, "the first {MAX_KEPT} kept, the rest counted");
    // A growing Vec at most doubles past what it holds.
    assert!(most <= 2 * (MAX_CONTAINER_BYTES + MAX_OBJECT_BYTES), "stream buffer {most} bytes");
    assert!(r.carry.capacity() <= 2 * RESYNC_BYTES, "carry {} bytes", r.carry.capacity());
}
