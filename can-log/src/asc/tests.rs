use super::*;
use crate::candump::{format_record, parse_line, FD_FLAG_FDF};
use proptest::prelude::*;

/// A CANoe-style log: attributes after the data, statistics, chip states, a
/// symbolic name on a CANFD line, comments.
const CANOE: &str = "date Wed Dec 23 03:40:01.123 2026
base hex  timestamps absolute
internal events logged
// version 13.0.0
Begin Triggerblock Wed Dec 23 03:40:01.250 2026
   0.000000 Start of measurement
   0.001000 1  123             Rx   d 8 11 22 33 44 55 66 77 88  Length = 230000 BitCount = 118 ID = 291
   0.002000 2  1ABCDEFx        Tx   r 4
   0.002500 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%
   0.003000 1  ErrorFrame
   0.003500 CAN 1 Status:chip status error active
   0.004000 CANFD   1 Rx      3A0  OBSERVATION                     1 0 d 32 00 01 02 03 04 05 06 07 08 09 0A 0B 0C 0D 0E 0F 10 11 12 13 14 15 16 17 18 19 1A 1B 1C 1D 1E 1F   130000  563     3000 deadbeef 0 0 0 0
   0.005000 CANFD   2 Tx      0C1                                  0 0 8  8 01 02 03 04 05 06 07 08        0    0        0        0 0 0 0 0
   0.006000 1  7FF             Rx   d 0
   0.007000123 1  001             Rx   d 1 AA
End TriggerBlock
";

fn read(text: &str) -> (Vec<(usize, Record)>, AscReader<&[u8]>) {
    let mut r = AscReader::new(text.as_bytes(), OnError::Fail);
    let recs = r.by_ref().map(|x| x.unwrap_or_else(|e| panic!("{e}"))).collect();
    (recs, r)
}

#[test]
fn a_canoe_log_reads_frame_for_frame() {
    let (recs, r) = read(CANOE);
    let lines: Vec<String> = recs.iter().map(|(_, x)| format_record(x)).collect();
    // Begin Triggerblock's 03:40:01.250 UTC on 2026-12-23 is 1797997201.250.
    assert_eq!(
        lines,
        [
            "(1797997201.251000) can0 123#1122334455667788 R",
            "(1797997201.252000) can1 01ABCDEF#R4 T",
            "(1797997201.253000) can0 20000000# R",
            "(1797997201.254000) can0 3A0##5000102030405060708090A0B0C0D0E0F101112131415161718191A1B1C1D1E1F R",
            "(1797997201.255000) can1 0C1#0102030405060708 T",
            "(1797997201.256000) can0 7FF# R",
            "(1797997201.257000123) can0 001#AA R",
        ]
    );
    assert_eq!(recs.iter().map(|(l, _)| *l).collect::<Vec<_>>(), [7, 8, 10, 12, 13, 14, 15]);
    assert_eq!(r.other_lines(), 9, "header, comment, trigger block, start, statistic, chip state, end");
    assert_eq!(r.start().map(|t| t.as_micros()), Some(1_797_997_201_250_000));
}

#[test]
fn relative_times_decimal_base_and_named_channels() {
    let log = "date Wed Dec 23 03:40:01 pm 2026\nbase dec  timestamps relative\n   0.5 1  291 Rx d 2 17 255\n   0.25 3  10x Tx d 1 0\n";
    let names = HashMap::from([(3, "chassis".to_string())]);
    let mut r = AscReader::new(log.as_bytes(), OnError::Fail).with_interfaces(names);
    let lines: Vec<String> = r.by_ref().map(|x| format_record(&x.unwrap().1)).collect();
    assert_eq!(lines, ["(1798040401.500000) can0 123#11FF R", "(1798040401.750000) chassis 0000000A#00 T"]);
}

#[test]
fn german_month_names_and_am_pm() {
    assert_eq!(parse_date("Mi Dez 23 03:40:01.5 2026"), parse_date("Wed Dec 23 03:40:01.500 2026"));
    assert_eq!(parse_date("Mär 1 12:00:00 am 2026").unwrap(), 1_772_323_200_000_000_000);
    assert_eq!(format_date(1_797_997_201_250_999_999), "Wed Dec 23 03:40:01.250 2026");
    assert!(parse_date("Wed Foo 23 03:40:01 2026").unwrap_err().contains("is not 'Wed Dec 23"));
}

#[test]
fn errors_name_the_line_and_column() {
    let cases = [
        ("   0.001000 1  800             Rx   d 1 00", 16, "exceeds 0x7FF"),
        ("   0.001000 1  123             Rx   d 8 11 22", 46, "8 data bytes expected, 2 found"),
        ("   0.001000 1  123             Rx   d 2 11 2G", 44, "data byte '2G' is not a number"),
        ("   0.001000 1  123             Rx   q 2 11 22", 37, "neither d (data) nor r (remote)"),
        ("   0.001000 1  12Z             Rx   d 0", 16, "identifier '12Z'"),
        ("   0.004000 CANFD   1 Rx      3A0    1 0 d 31 00", 44, "not a CAN FD length"),
        ("   0.004000 CANFD   1 Rx      3A0    1 0 c 2 00 11", 44, "does not match DLC C"),
        ("   0.004000 CANFD   1 Up      3A0    1 0 8 8", 23, "neither Rx nor Tx"),
        ("   0.004000 CANFD   0 Rx      3A0    1 0 8 8", 21, "channel '0'"),
        ("base oct", 6, "neither hex nor dec"),
        ("base", 5, "base '' is neither"),
    ];
    for (line, column, reason) in cases {
        let log = format!("{line}\n");
        let e = AscReader::new(log.as_bytes(), OnError::Fail).next().expect("an item").unwrap_err();
        let LogError::Parse { line: 1, source } = &e else { panic!("{line}: {e}") };
        assert!(source.reason.contains(reason), "{line}: {e}");
        assert_eq!(source.column, column, "{line}: {e}");
    }
}

#[test]
fn a_bad_frame_line_is_skipped_and_counted() {
    let log = "   0.1 1  123 Rx d 1 00\n   0.2 1  123 Rx d 2 00\n   0.3 1  123 Rx d 1 01\n";
    let mut r = AscReader::new(log.as_bytes(), OnError::Skip);
    assert_eq!(r.by_ref().map(|x| x.unwrap().0).collect::<Vec<_>>(), [1, 3]);
    assert_eq!((r.skipped_count(), r.skipped()[0].0), (1, 2));
}

#[test]
fn writes_python_can_s_format() {
    let start = parse_line("(1797997201.250400) can0 123#").unwrap().timestamp;
    let mut w = AscWriter::new(Vec::new(), start).unwrap();
    for line in [
        "(1797997201.251000) can0 123#1122334455667788 R",
        "(1797997201.252000) can1 01ABCDEF#R4 T",
        "(1797997201.253000) can0 20000080#0000000000000000",
        "(1797997201.254000) vcan0 3A0##50011",
        "(1797997201.255000) can0 7FF#",
    ] {
        w.write(&parse_line(line).unwrap()).unwrap();
    }
    let text = String::from_utf8(w.finish().unwrap()).unwrap();
    assert_eq!(
        text,
        "date Wed Dec 23 03:40:01.250 2026
base hex  timestamps absolute
internal events logged
Begin Triggerblock Wed Dec 23 03:40:01.250 2026
 0.000000 Start of measurement
 0.001000 1  123             Rx   d 8 11 22 33 44 55 66 77 88
 0.002000 2  1ABCDEFx        Tx   r 4
 0.003000 1  ErrorFrame
 0.004000 CANFD   1 Rx        3A0                                   1 0 2  2 00 11        0    0     3000        0        0        0        0        0
 0.005000 1  7FF             Rx   d 0
End TriggerBlock
"
    );
    let mut w = AscWriter::new(Vec::new(), start).unwrap();
    let early = parse_line("(1797997201.249000) can0 123#").unwrap();
    assert!(matches!(w.write(&early), Err(AscWriteError::Earlier { .. })));
    let other = parse_line("(1797997201.260000) eth0 123#").unwrap();
    assert_eq!(
        w.write(&other).unwrap_err().to_string(),
        "interface \"eth0\" has no ASC channel: name it canN or vcanN (channel N+1), or map it"
    );
}

fn frame_strategy() -> impl Strategy<Value = LogFrame> {
    use crate::strategies as st;
    prop_oneof![
        st::data(),
        st::remote(),
        st::fd((0_u8..4).prop_map(|f| FD_FLAG_FDF | f)),
        Just(LogFrame::Error { class: 0, data: vec![] }),
    ]
}

proptest! {
    /// write → read is the identity on every record ASC holds (an error
    /// frame's class and data are not among them: ASC keeps neither).
    #[test]
    fn round_trip(frames in proptest::collection::vec((frame_strategy(), 0_u64..10_000_000_000, any::<bool>(), 0_u8..4, any::<bool>()), 1..20)) {
        let start_ns = 1_797_997_201_250_000_000_u64;
        let records: Vec<Record> = frames.into_iter().map(|(frame, dt, nine, ch, tx)| {
            let ns = start_ns + if nine { dt } else { dt / 1000 * 1000 };
            Record {
                timestamp: Timestamp::from_nanos(ns, if nine { 9 } else { 6 }),
                interface: format!("can{ch}"),
                frame,
                direction: Some(if tx { Direction::Tx } else { Direction::Rx }),
            }
        }).collect();
        let mut w = AscWriter::new(Vec::new(), Timestamp::from_nanos(start_ns, 6)).unwrap();
        for r in &records {
            w.write(r).unwrap();
        }
        let text = w.finish().unwrap();
        let back: Vec<Record> = AscReader::new(&text[..], OnError::Fail).map(|x| x.unwrap().1).collect();
        prop_assert_eq!(back, records);
    }

    /// Any bytes: no panic, every line a frame, another line or skipped.
    #[test]
    fn arbitrary_bytes_are_accounted_for(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let mut r = AscReader::new(&bytes[..], OnError::Skip);
        let frames = r.by_ref().inspect(|x| assert!(x.is_ok(), "{x:?}")).count();
        prop_assert_eq!(frames + r.other_lines() + r.skipped_count(), r.lines_read());
    }
}

#[test]
fn relative_times_keep_nanoseconds_an_earlier_line_had() {
    let log = "base hex  timestamps relative\n   0.000000123 1  1 Rx d 0\n   0.5 1  2 Rx d 0\n";
    let lines: Vec<String> =
        AscReader::new(log.as_bytes(), OnError::Fail).map(|x| format_record(&x.unwrap().1)).collect();
    assert_eq!(lines, ["(0.000000123) can0 001# R", "(0.500000123) can0 002# R"]);
}
