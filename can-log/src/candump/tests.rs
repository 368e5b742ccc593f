use super::*;
use proptest::prelude::*;

fn rec(line: &str) -> Record {
    parse_line(line).unwrap_or_else(|e| panic!("{line}: {e}"))
}

#[test]
fn every_can_utils_form() {
    let r = rec("(1436509052.249713) vcan0 123#DEADBEEF");
    assert_eq!(r.timestamp, Timestamp { secs: 1_436_509_052, nanos: 249_713_000, digits: 6, secs_width: 1 });
    assert_eq!(r.interface, "vcan0");
    assert_eq!(
        r.frame,
        LogFrame::Data { id: CanId::Standard(0x123), data: vec![0xDE, 0xAD, 0xBE, 0xEF], len8_dlc: None }
    );
    assert_eq!(
        rec("(1.000000) can0 12345678#").frame,
        LogFrame::Data { id: CanId::Extended(0x1234_5678), data: vec![], len8_dlc: None }
    );
    assert_eq!(
        rec("(1.000000) can0 123#R").frame,
        LogFrame::Remote { id: CanId::Standard(0x123), len: 0, len8_dlc: None }
    );
    assert_eq!(
        rec("(1.000000) can0 123#R5").frame,
        LogFrame::Remote { id: CanId::Standard(0x123), len: 5, len8_dlc: None }
    );
    assert_eq!(
        rec("(1.000000) can0 123#R8_C").frame,
        LogFrame::Remote { id: CanId::Standard(0x123), len: 8, len8_dlc: Some(12) }
    );
    assert_eq!(
        rec("(1.000000) can0 123#1122334455667788_9").frame,
        LogFrame::Data {
            id: CanId::Standard(0x123),
            data: vec![0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88],
            len8_dlc: Some(9)
        }
    );
    assert_eq!(
        rec("(1.000000) can0 123##1DEADBEEF").frame,
        LogFrame::Fd { id: CanId::Standard(0x123), flags: 1, data: vec![0xDE, 0xAD, 0xBE, 0xEF] }
    );
    let fd64 = format!("(1.000000) can0 3A0##3{}", "00".repeat(64));
    assert!(matches!(rec(&fd64).frame, LogFrame::Fd { flags: 3, ref data, .. } if data.len() == 64));
    assert_eq!(
        rec("(1.000000) can0 20000080#0000000000000000").frame,
        LogFrame::Error { class: 0x80, data: vec![0; 8] }
    );
    assert_eq!(rec("(1436509052.249713123) vcan0 123#00").timestamp.nanos, 249_713_123);
    let padded = rec("(1436509052.249713)  vcan0   123#00 R");
    assert_eq!((padded.interface.as_str(), padded.direction), ("vcan0", Some(Direction::Rx)));
    assert_eq!(rec("(1.000000) can0 123#00 T").direction, Some(Direction::Tx));
    assert_eq!(
        rec("(1.000000) can0 123#11.22.33").frame,
        LogFrame::Data { id: CanId::Standard(0x123), data: vec![0x11, 0x22, 0x33], len8_dlc: None }
    );
}

#[test]
fn canonical_lines_round_trip() {
    for line in [
        "(1436509052.249713) vcan0 123#DEADBEEF",
        "(1436509052.249713) vcan0 12345678#",
        "(1436509052.249713) vcan0 123#R",
        "(1436509052.249713) vcan0 123#R5",
        "(1436509052.249713) vcan0 123#R8_C",
        "(1436509052.249713) vcan0 123#1122334455667788_F",
        "(1436509052.249713) vcan0 123##5DEADBEEF",
        "(1436509052.249713) vcan0 20000080#0000000000000000",
        "(1436509052.249713123) vcan0 123#00",
        "(0.000001) can1 7FF#00 T",
    ] {
        assert_eq!(format_record(&rec(line)), line);
    }
}

#[test]
fn errors_name_the_column_and_reason() {
    let cases = [
        ("(1.000000) can0 1234#00", 17, "identifier has 4 hex digits"),
        ("(1.000000) can0 123#DEADBEEG", 28, "'G' is not a hex digit"),
        ("(1.000000) can0 12G#00", 19, "'G' in the identifier"),
        ("(1.000000) vcan\u{e4}0 123#DEADBEEG", 30, "'G' is not a hex digit"),
        ("(1.000000) can0 123#00\u{0}1", 23, "'\\u{0}' is not a hex digit"),
        ("(1.00000x) can0 123#00", 9, "'x' in the fraction"),
        ("(1a.000000) can0 123#00", 3, "'a' in the seconds"),
        ("(1.000000) xl0 45823#81:00:12345678#11", 18, "priority 0x823 exceeds 0x7FF"),
        ("(1.000000) xl0 45123#81:00:12345678#", 37, "1 to 2048 data bytes"),
        ("(1.000000) xl0 45123#8:00:12345678#11", 22, "CAN XL flags has 1 hex digits"),
        ("(1.000000) xl0 45123#81:0X:12345678#11", 26, "'X' is not a hex digit (CAN XL SDT)"),
        ("(1.000000) xl0 45123#81:00:1234567#11", 28, "CAN XL AF has 7 hex digits"),
        ("(1.000000) xl0 45123#81:00:12345678", 28, "'#' between the AF and the data"),
        ("(1.000000) xl0 45123#81", 22, "FLAGS:SDT:AF#data"),
        ("DROPCOUNT: dropped x CAN frames on 'can0' socket (total drops 2)", 20, "not a count"),
        ("DROPCOUNT: dropped 2 CAN frame on 'can0' socket (total drops 2)", 21, "CAN frames on"),
        ("DROPCOUNT: dropped 2 CAN frames on 'can0' socket (total drops 2) x", 65, "' x' after the notice"),
        ("DROPCOUNT: dropped 2 CAN frames on 'can0' socket (total drops 2", 64, "')' after the total"),
        ("(1.000000) can0 800#00", 17, "exceeds 0x7FF"),
        ("(1.000000) can0 123#0", 21, "odd number"),
        ("(1.000000) can0 123#112233445566778899", 37, "more than 8"),
        ("(1.000000) can0 123##1AABBCCDDEEFF00112233", 23, "not a CAN FD length"),
        ("(1.0000) can0 123#00", 4, "6 or 9 digits"),
        ("1.000000 can0 123#00", 1, "timestamp"),
        ("(1.000000) can0 123#00 X", 24, "not R or T"),
        ("(1.000000) can0 123#R9", 22, "remote length"),
        ("(1.000000) can0 123#1122_9", 21, "needs 8 data bytes"),
        ("(1.000000) can0 123#00 R extra", 1, "found 5 fields in '(1.000000) can0 123#00 R extra'"),
        ("(1.000000) can0 123", 17, "no '#'"),
    ];
    for (line, column, reason) in cases {
        let e = parse_line(line).unwrap_err();
        assert!(e.reason.contains(reason), "{line}: {e}");
        assert_eq!(e.column, column, "{line}: {e}");
    }
}

#[test]
fn reader_reports_or_skips_with_line_numbers() {
    let log = "(1.000000) can0 123#00\n\n(1.000001) can0 12#00\n(1.000002) can0 123#01\n(1.000003) can0 123#0";
    let all: Vec<_> = Reader::new(log.as_bytes(), OnError::Fail).collect();
    assert!(matches!(&all[1], Err(LogError::Parse { line: 3, .. })));
    assert_eq!(
        all[1].as_ref().unwrap_err().to_string(),
        "line 3: column 17: identifier has 2 hex digits: 3 (standard), 8 (extended) or 5 (CAN XL VCID and priority)"
    );
    let mut r = Reader::new(log.as_bytes(), OnError::Skip);
    let ok: Vec<usize> = r.by_ref().map(|x| x.unwrap().0).collect();
    assert_eq!(ok, vec![1, 4]);
    assert_eq!(r.skipped().iter().map(|(l, _)| *l).collect::<Vec<_>>(), vec![3, 5], "truncated last line counted");
}

#[test]
fn writer_flushes_each_line() {
    let mut w = Writer::new(Vec::new(), true);
    w.write(&rec("(1.000000) can0 123#00")).unwrap();
    w.write(&rec("(1.000001) can0 123##1AABB")).unwrap();
    assert_eq!(String::from_utf8(w.into_inner()).unwrap(), "(1.000000) can0 123#00\n(1.000001) can0 123##1AABB\n");
}

fn frame_strategy() -> impl Strategy<Value = LogFrame> {
    use crate::strategies as st;
    prop_oneof![
        st::data(),
        st::remote(),
        st::fd(0_u8..16),
        (0_u32..0x2000_0000, proptest::collection::vec(any::<u8>(), 0..=8))
            .prop_map(|(class, data)| LogFrame::Error { class, data }),
        (
            0_u16..=0x7FF,
            any::<u8>(),
            any::<u8>(),
            any::<u8>(),
            any::<u32>(),
            proptest::collection::vec(any::<u8>(), 1..=CANXL_MAX_DLEN)
        )
            .prop_map(|(prio, vcid, flags, sdt, af, data)| LogFrame::Xl(XlFrame {
                prio,
                vcid,
                flags,
                sdt,
                af,
                data
            })),
    ]
}

proptest! {
    /// format → parse is the identity on every record.
    #[test]
    fn round_trip(frame in frame_strategy(), secs in 0_u64..4_000_000_000, nanos in 0_u32..1_000_000_000, nine: bool, width in 1_u8..=12, dir in 0_u8..3) {
        let (nanos, digits) = if nine { (nanos, 9) } else { (nanos / 1000 * 1000, 6) };
        let natural = u8::try_from(secs.to_string().len()).unwrap();
        let timestamp = Timestamp { secs, nanos, digits, secs_width: if width > natural { width } else { 1 } };
        let direction = [None, Some(Direction::Rx), Some(Direction::Tx)][dir as usize];
        let r = Record { timestamp, interface: "vcan0".into(), frame, direction };
        prop_assert_eq!(parse_line(&format_record(&r)).unwrap(), r);
    }

    /// Arbitrary text never panics the parser.
    #[test]
    fn arbitrary_lines(s in "\\PC{0,60}") {
        let _ = parse_line(&s);
    }

    /// A drop notice reads back as written.
    #[test]
    fn drops_round_trip(dropped: u64, total: u64, interface in "[a-z0-9_.-]{1,15}") {
        let e = Entry::Drops(DropCount { dropped, interface, total });
        prop_assert_eq!(parse_entry(&format_entry(&e)).unwrap(), e);
    }

    /// Any bytes: every line is a frame, a notice, blank or skipped, and the
    /// reader never panics.
    #[test]
    fn arbitrary_bytes_are_accounted_for(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let mut r = Reader::new(&bytes[..], OnError::Skip);
        let frames = r.by_ref().inspect(|x| assert!(x.is_ok(), "{x:?}")).count();
        prop_assert_eq!(frames + r.drop_notices() + r.blank_lines() + r.skipped_count(), r.lines_read());
    }
}

#[test]
fn can_xl_lines_read_and_write_back() {
    // can-utils lib.h's example: VCID 0x45, priority 0x123, flags 0x81 (XLF | SEC).
    let line = "(1436509052.249713) xl0 45123#81:00:12345678#11223344556677";
    let r = rec(line);
    let LogFrame::Xl(x) = &r.frame else { panic!("{:?}", r.frame) };
    assert_eq!((x.vcid, x.prio, x.flags, x.sdt, x.af), (0x45, 0x123, 0x81, 0x00, 0x1234_5678));
    assert_eq!(x.data, [0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77]);
    assert!(x.sec() && !x.rrs());
    assert_eq!(format_record(&r), line);
    assert_eq!(
        rec("(1.000000) xl0 45123#81:00:12345678#11223344.556677").frame,
        r.frame,
        "'.' separators as can-utils writes them with -s"
    );
    let full = format!("(1.000000) xl0 007FF#82:03:00000000#{}", "AB".repeat(CANXL_MAX_DLEN));
    assert_eq!(format_record(&rec(&full)), full);
    let over = format!("(1.000000) xl0 007FF#82:03:00000000#{}", "AB".repeat(CANXL_MAX_DLEN + 1));
    assert!(parse_line(&over).unwrap_err().reason.contains("more than 2048"));
}

#[test]
fn drop_notices_are_entries() {
    let one = "DROPCOUNT: dropped 1 CAN frame on 'can0' socket (total drops 1)";
    let many = "DROPCOUNT: dropped 12 CAN frames on 'vcan0' socket (total drops 4294967296)";
    assert_eq!(
        parse_entry(many).unwrap(),
        Entry::Drops(DropCount { dropped: 12, interface: "vcan0".into(), total: 4_294_967_296 })
    );
    for line in [one, many] {
        assert_eq!(format_entry(&parse_entry(line).unwrap()), line);
    }
    assert!(parse_line(one).is_err(), "a notice is not a frame");
    let log = format!("(1.000000) can0 123#00\n{many}\n\n(1.000001) can0 123#01\n{one}\n");
    let mut r = Reader::new(log.as_bytes(), OnError::Fail);
    let frames: Vec<usize> = r.by_ref().map(|x| x.unwrap().0).collect();
    assert_eq!(frames, [1, 4]);
    assert_eq!(r.drops().iter().map(|(l, d)| (*l, d.dropped)).collect::<Vec<_>>(), [(2, 12), (5, 1)]);
    assert_eq!((r.dropped_frames(), r.blank_lines(), r.lines_read()), (13, 1, 5));
}

#[test]
fn seconds_keep_their_width() {
    for line in ["(000.176276) vcan0 123#00", "(0000000000.000000) can0 123#", "(0001436509052.249713123) can0 123#00"]
    {
        assert_eq!(format_record(&rec(line)), line);
    }
    assert_eq!(rec("(000.176276) vcan0 123#00").timestamp.as_micros(), 176_276);
    assert_eq!(
        format_record(&Record {
            timestamp: Timestamp::from_micros(5_000_001),
            interface: "can0".into(),
            frame: LogFrame::Data { id: CanId::Standard(1), data: vec![], len8_dlc: None },
            direction: None,
        }),
        "(5.000001) can0 001#"
    );
}

#[test]
fn lower_case_remote_as_can_utils_takes_it() {
    assert_eq!(
        rec("(1.000000) can0 7A1#r").frame,
        LogFrame::Remote { id: CanId::Standard(0x7A1), len: 0, len8_dlc: None }
    );
}

#[test]
fn bad_bytes_are_skipped_and_counted() {
    let mut log = b"(1.000000) can0 123#00\n(1.000001) can\xFF0 123#00\n".to_vec();
    log.extend_from_slice(b"x".repeat(3 * MAX_LINE_BYTES).as_slice());
    log.extend_from_slice(b"\n(1.000002) can0 123#02\n\0\0\n");
    let all: Vec<_> = Reader::new(&log[..], OnError::Fail).collect();
    assert_eq!(
        all[1].as_ref().unwrap_err().to_string(),
        "line 2: column 15: byte 0xFF after '(1.000001) can' is not UTF-8"
    );
    let mut r = Reader::new(&log[..], OnError::Skip);
    let ok: Vec<usize> = r.by_ref().map(|x| x.unwrap().0).collect();
    assert_eq!(ok, [1, 4]);
    let skipped: Vec<(usize, String)> = r.skipped().iter().map(|(l, e)| (*l, e.to_string())).collect();
    assert_eq!(
        skipped[1],
        (3, format!("column 1: line of {} bytes is longer than {MAX_LINE_BYTES}", 3 * MAX_LINE_BYTES))
    );
    assert_eq!(skipped[2].0, 5);
    assert!(skipped[2].1.contains("\\u{0}\\u{0}"), "NUL shown escaped: {}", skipped[2].1);
}

/// 100 MB of garbage: short lines, long lines and no newline at the end,
/// read within bounded memory, every line accounted for.
#[test]
fn a_hundred_megabytes_of_garbage_in_bounded_memory() {
    struct Garbage {
        left: usize,
        state: u64,
        chunk: Vec<u8>,
    }
    impl std::io::Read for Garbage {
        fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
            let n = out.len().min(self.left).min(self.chunk.len());
            for b in &mut self.chunk[..n] {
                self.state ^= self.state << 13;
                self.state ^= self.state >> 7;
                self.state ^= self.state << 17;
                // Mostly printable, a newline now and then, long runs without one.
                *b = match self.state % 97 {
                    0 if self.state.is_multiple_of(3) => b'\n',
                    1 => 0,
                    2 => 0xFF,
                    v => b' ' + (v % 90) as u8,
                };
            }
            out[..n].copy_from_slice(&self.chunk[..n]);
            self.left -= n;
            Ok(n)
        }
    }
    let input = Garbage { left: 100 << 20, state: 0x9E37_79B9_7F4A_7C15, chunk: vec![0; 1 << 16] };
    let mut r = Reader::new(std::io::BufReader::with_capacity(1 << 16, input), OnError::Skip);
    let frames = r.by_ref().inspect(|x| assert!(x.is_ok(), "{x:?}")).count();
    assert!(r.lines_read() > 100_000, "{} lines", r.lines_read());
    assert_eq!(frames + r.drop_notices() + r.blank_lines() + r.skipped_count(), r.lines_read());
    assert_eq!(r.skipped().len(), MAX_KEPT, "the first {MAX_KEPT} kept, the rest counted");
    assert!(r.lines.buf.capacity() <= 2 * MAX_LINE_BYTES, "line buffer {} bytes", r.lines.buf.capacity());
}
