use super::*;
use proptest::prelude::*;
use std::vec::Vec;

fn frame(line: &str) -> (CanFrame, Option<u16>) {
    match parse(line.as_bytes()) {
        Ok(Line::Frame(f, t)) => (f, t),
        other => panic!("{line}: {other:?}"),
    }
}

fn emitted(f: &CanFrame) -> Vec<u8> {
    let mut out = [0_u8; MAX_LINE + 1];
    let n = emit(f, &mut out).unwrap();
    out[..n].to_vec()
}

#[test]
fn classic_frames_parse_from_literal_lines() {
    let (f, t) = frame("t4563112233");
    assert_eq!(
        (f.id, f.extended, f.remote, f.fd, f.data(), t),
        (0x456, false, false, false, &[0x11, 0x22, 0x33][..], None)
    );
    let (f, _) = frame("T12ABCDEF2AA55");
    assert_eq!((f.id, f.extended, f.data()), (0x12AB_CDEF, true, &[0xAA, 0x55][..]));
    let (f, _) = frame("t1230");
    assert!(f.data().is_empty());
    let (f, _) = frame("r1238");
    assert_eq!((f.remote, f.data().len()), (true, 8));
    // Lower-case hex and a time stamp (Z1) of 0x1A2B ms.
    let (f, t) = frame("t7e02abcd1A2B");
    assert_eq!((f.id, f.data(), t), (0x7E0, &[0xAB, 0xCD][..], Some(0x1A2B)));
}

#[test]
fn can_fd_frames_take_the_fd_dlcs() {
    let data: Vec<u8> = (0..64).collect();
    let hex: std::string::String = data.iter().map(|b| std::format!("{b:02X}")).collect();
    let (f, _) = frame(&std::format!("b7E0F{hex}"));
    assert_eq!((f.fd, f.brs, f.data()), (true, true, &data[..]));
    let (f, _) = frame(&std::format!("d7E09{}", &hex[..24]));
    assert_eq!((f.fd, f.brs, f.data()), (true, false, &data[..12]));
    assert_eq!(parse(b"t7E09001122334455667788990011"), Err(SlcanError::Dlc(9)), "classic has no DLC 9");
}

#[test]
fn frames_emit_as_literal_lines() {
    let f = CanFrame::new(0x7E0, false, &[0x02, 0x10, 0x02, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC]).unwrap();
    assert_eq!(emitted(&f), b"t7E08021002CCCCCCCCCC\r");
    let f = CanFrame::new(0x1234_5678, true, &[]).unwrap();
    assert_eq!(emitted(&f), b"T123456780\r");
    let f = CanFrame::new(0x7E8, false, &[0x55; 12]).unwrap();
    assert_eq!(emitted(&f), b"b7E89555555555555555555555555\r");
    assert_eq!(CanFrame::new(0x800, false, &[]), None, "over 11 bits");
    assert_eq!(CanFrame::new(0x7E0, false, &[0; 13]), None, "no CAN FD length");
    let mut short = [0_u8; 4];
    assert_eq!(emit(&f, &mut short), Err(SlcanError::TooLong));
}

#[test]
fn commands_parse_and_bad_lines_name_their_place() {
    assert_eq!(parse(b"O"), Ok(Line::Open));
    assert_eq!(parse(b"C"), Ok(Line::Close));
    assert_eq!(parse(b"S6"), Ok(Line::Bitrate(6)));
    assert_eq!(parse(b"Y5"), Ok(Line::DataBitrate(5)));
    assert_eq!(parse(b"Z1"), Ok(Line::Timestamps(true)));
    assert_eq!(parse(b"V"), Ok(Line::Query(b'V')));
    assert_eq!(parse(b"S9"), Err(SlcanError::Argument { command: 'S', value: 9 }));
    assert_eq!(parse(b""), Err(SlcanError::Empty));
    assert_eq!(parse(b"x123"), Err(SlcanError::UnknownCommand('x')));
    assert_eq!(parse(b"t7G00"), Err(SlcanError::NotHex { column: 2, found: 'G' }));
    assert_eq!(parse(b"t8000"), Err(SlcanError::IdRange(0x800)));
    assert_eq!(parse(b"t7E0211"), Err(SlcanError::Length { expected: 9, found: 7 }));
    assert_eq!(parse(b"t7E02112233"), Err(SlcanError::Length { expected: 9, found: 11 }));
    assert_eq!(parse(b"O1"), Err(SlcanError::Length { expected: 1, found: 2 }));
    assert_eq!(
        parse(b"t7E0").map_err(|e| std::format!("{e}")),
        Err("slcan: 4 characters where the command needs 5".into())
    );
}

#[test]
fn the_line_reader_splits_at_cr_and_drops_overlong_lines() {
    let mut r = LineReader::new();
    let mut lines = Vec::new();
    for &b in b"S6\rO\r\nt1230\r" {
        if r.push(b) == Pushed::Line {
            lines.push(r.line().to_vec());
        }
    }
    assert_eq!(lines, [b"S6".to_vec(), b"O".to_vec(), b"t1230".to_vec()]);
    let mut long = [b'0'; MAX_LINE + 10].to_vec();
    long.push(b'\r');
    let results: Vec<Pushed> = long.iter().map(|&b| r.push(b)).collect();
    assert_eq!(results.last(), Some(&Pushed::TooLong));
    assert!(!results.contains(&Pushed::Line));
    for &b in b"C" {
        r.push(b);
    }
    assert_eq!(r.push(b'\r'), Pushed::Line);
    assert_eq!(r.line(), b"C", "the dropped line left nothing behind");
}

proptest! {
    #[test]
    fn emit_then_parse_is_the_identity(id: u32, extended: bool, len_i in 0_usize..16, data in proptest::array::uniform32(any::<[u8; 2]>()), remote: bool) {
        let lens = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
        let len = lens[len_i];
        let bytes: Vec<u8> = data.iter().flatten().copied().take(len).collect();
        let id = id & max_id(extended);
        let mut f = CanFrame::new(id, extended, &bytes).unwrap();
        if remote && !f.fd {
            f.remote = true;
        }
        let line = emitted(&f);
        prop_assert_eq!(line.last(), Some(&b'\r'));
        let (back, stamp) = frame(core::str::from_utf8(&line[..line.len() - 1]).unwrap());
        prop_assert_eq!(stamp, None);
        prop_assert_eq!((back.id, back.extended, back.fd, back.brs, back.remote), (f.id, f.extended, f.fd, f.brs, f.remote));
        if !f.remote {
            prop_assert_eq!(back.data(), f.data());
        }
    }

    #[test]
    fn arbitrary_lines_never_panic(line in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = parse(&line);
        let mut r = LineReader::new();
        for b in line {
            if r.push(b) == Pushed::Line {
                let _ = parse(r.line());
            }
        }
    }
}
