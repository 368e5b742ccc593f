use super::*;
use proptest::prelude::*;

fn rec(line: &str) -> Record {
    parse_line(line).unwrap_or_else(|e| panic!("{line}: {e}"))
}

#[test]
fn every_can_utils_form() {
    let r = rec("(1436509052.249713) vcan0 123#DEADBEEF");
    assert_eq!(r.timestamp, Timestamp { secs: 1_436_509_052, nanos: 249_713_000, digits: 6 });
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
        ("(1.000000) can0 800#00", 17, "exceeds 0x7FF"),
        ("(1.000000) can0 123#0", 21, "odd number"),
        ("(1.000000) can0 123#112233445566778899", 37, "more than 8"),
        ("(1.000000) can0 123##1AABBCCDDEEFF00112233", 23, "not a CAN FD length"),
        ("(1.0000) can0 123#00", 4, "6 or 9 digits"),
        ("1.000000 can0 123#00", 1, "timestamp"),
        ("(1.000000) can0 123#00 X", 24, "not R or T"),
        ("(1.000000) can0 123#R9", 22, "remote length"),
        ("(1.000000) can0 123#1122_9", 21, "needs 8 data bytes"),
        ("(1.000000) can0 123#00 R extra", 1, "found 5 fields"),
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
        "line 3: column 17: identifier has 2 hex digits: 3 (standard) or 8 (extended)"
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
    let id = prop_oneof![(0_u16..=0x7FF).prop_map(CanId::Standard), (0_u32..=CAN_EFF_MASK).prop_map(CanId::Extended)];
    prop_oneof![
        (id.clone(), proptest::collection::vec(any::<u8>(), 0..=8), 9_u8..=15, any::<bool>()).prop_map(
            |(id, data, d, use_d)| {
                let len8_dlc = (use_d && data.len() == 8).then_some(d);
                LogFrame::Data { id, data, len8_dlc }
            }
        ),
        (id.clone(), 0_u8..=8, 9_u8..=15, any::<bool>()).prop_map(|(id, len, d, use_d)| LogFrame::Remote {
            id,
            len,
            len8_dlc: (use_d && len == 8).then_some(d)
        }),
        (id, 0_u8..16, 0_usize..16, any::<u8>()).prop_map(|(id, flags, k, fill)| LogFrame::Fd {
            id,
            flags,
            data: vec![fill; FD_LENGTHS[k]]
        }),
        (0_u32..0x2000_0000, proptest::collection::vec(any::<u8>(), 0..=8))
            .prop_map(|(class, data)| LogFrame::Error { class, data }),
    ]
}

proptest! {
    /// format → parse is the identity on every record.
    #[test]
    fn round_trip(frame in frame_strategy(), secs in 0_u64..4_000_000_000, nanos in 0_u32..1_000_000_000, nine: bool, dir in 0_u8..3) {
        let timestamp = if nine { Timestamp { secs, nanos, digits: 9 } } else { Timestamp { secs, nanos: nanos / 1000 * 1000, digits: 6 } };
        let direction = [None, Some(Direction::Rx), Some(Direction::Tx)][dir as usize];
        let r = Record { timestamp, interface: "vcan0".into(), frame, direction };
        prop_assert_eq!(parse_line(&format_record(&r)).unwrap(), r);
    }

    /// Arbitrary text never panics the parser.
    #[test]
    fn arbitrary_lines(s in "\\PC{0,60}") {
        let _ = parse_line(&s);
    }
}
