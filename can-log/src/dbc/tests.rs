use super::*;

/// A VW-style steering-angle sensor (unsigned magnitude and a sign bit,
/// Intel), a Motorola signed signal, a multiplexed message and a float;
/// `tests/tests/dbc_car.rs` checks the same file against cantools.
const CAR: &str = include_str!("../../../tests/data/car.dbc");

fn car() -> DbcFile {
    DbcFile::parse(Path::new("car.dbc"), CAR).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn a_vw_steering_angle_and_its_sign_bit_from_literal_bytes() {
    let dbc = car();
    let angle = dbc.signal("LWI_01.LWI_Lenkradwinkel").unwrap();
    let sign = dbc.signal("LWI_01.LWI_VZ_Lenkradwinkel").unwrap();
    // 123.4 deg: raw 1234 = 0x4D2 in bits 16..29; the sign bit (29) set.
    let frame = [0x5A, 0x07, 0xD2, 0x24, 0x00, 0x00, 0x00, 0x00];
    assert_eq!(angle.raw(&frame), Some(0x4D2));
    assert!((angle.decode(&frame).unwrap() - 123.4).abs() < 1e-9);
    assert_eq!(sign.decode(&frame), Some(1.0));
    assert_eq!(angle.id, CanId::Standard(134));
    assert_eq!(dbc.signal("LWI_01.LWI_BZ").unwrap().raw(&frame), Some(7));
    assert_eq!(angle.decode(&frame[..3]), None, "a short frame holds no value");
}

#[test]
fn motorola_signed_and_extended_id() {
    let dbc = car();
    let yaw = dbc.signal("CHASSIS_X.Yaw_Rate").unwrap();
    assert_eq!(yaw.id, CanId::Extended(0x18FE_F1FE));
    // Bits 7..0 then 15..8: 0xFF38 = -200 → -2.0 - 1.5.
    let frame = [0xFF, 0x38, 0x80, 0x10, 0, 0, 0, 0];
    assert!((yaw.decode(&frame).unwrap() + 3.5).abs() < 1e-9);
    // 12 bits from bit 23: byte 2's 8 bits, then byte 3's top 4: 0x801 = -2047.
    let big = dbc.signal("CHASSIS_X.Big_Endian_Angle").unwrap();
    assert_eq!(big.raw(&frame), Some(0x801));
    assert!((big.decode(&frame).unwrap() + 2047.0 * 0.05).abs() < 1e-9);
}

#[test]
fn multiplexed_signals_only_under_their_page() {
    let dbc = car();
    let a = dbc.signal("MUXED.Angle_A").unwrap();
    let b = dbc.signal("MUXED.Angle_B").unwrap();
    let gain = dbc.signal("MUXED.Gain").unwrap();
    assert_eq!(a.multiplexed_by(), Some(("Page", &[(1, 1)][..])));
    let page1 = [1, 0x18, 0xFC, 0, 0, 0, 0, 0];
    let mut page2 = [2, 0x18, 0xFC, 0, 0, 0, 0, 0];
    page2[3..7].copy_from_slice(&1.5_f32.to_bits().to_le_bytes());
    assert!((a.decode(&page1).unwrap() + 10.0).abs() < 1e-9, "0xFC18 = -1000");
    assert_eq!(b.decode(&page1), None);
    assert_eq!(a.decode(&page2), None);
    assert!((b.decode(&page2).unwrap() - (64_536.0 * 0.1 - 100.0)).abs() < 1e-9);
    assert_eq!(gain.decode(&page2), Some(1.5));
}

#[test]
fn mistakes_name_the_file_and_what_is_there() {
    let dbc = car();
    let e = dbc.signal("LWI_02.LWI_Lenkradwinkel").unwrap_err().to_string();
    assert!(e.starts_with("car.dbc: no message LWI_02 (messages: LWI_01, CHASSIS_X, MUXED)"), "{e}");
    let e = dbc.signal("LWI_01.Angle").unwrap_err().to_string();
    assert!(e.contains("LWI_01 has no signal Angle (signals: LWI_CRC, LWI_BZ, LWI_Lenkradwinkel"), "{e}");
    let e = DbcFile::parse(Path::new("bad.dbc"), "BO_ x").unwrap_err().to_string();
    assert!(e.starts_with("bad.dbc: ") && e.contains("1:"), "{e}");
    assert_eq!(split_spec("cars/vw.dbc:LWI_01.LWI_Lenkradwinkel").unwrap().1, "LWI_01.LWI_Lenkradwinkel");
    assert_eq!(split_spec("C:\\dbc\\vw.dbc:LWI_01.X").unwrap().0, PathBuf::from("C:\\dbc\\vw.dbc"));
    assert!(split_spec("vw.dbc").is_err() && split_spec("vw.dbc:LWI_01").is_err());
}
