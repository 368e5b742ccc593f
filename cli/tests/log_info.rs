//! `hugdrl log info` on candump, Vector ASC and BLF logs of the same frames.

use std::process::Command;

fn hugdrl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hugdrl"))
}

const CANDUMP: &str = "(1700000000.000000) can0 0C1#0011223344556677
(1700000000.010000) can0 0C1#0011223344556677
(1700000000.020000) can0 0C1#0011223344556677
(1700000000.500000) can0 0C1#0011223344556677
(1700000000.505000) can0 3A0##5000102030405060708090A0B0C0D0E0F101112131415161718191A1B1C1D1E1F
DROPCOUNT: dropped 3 CAN frames on 'can0' socket (total drops 3)
(1700000000.506000) can0 20000000#
(1700000000.508000) can1 12345678#R
not a frame
";

fn info(name: &str, text: impl AsRef<[u8]>, extra: &[&str]) -> String {
    let dir = hugdrl_sim::io::scratch_dir(name).expect("scratch");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write");
    let out = hugdrl().args(["log", "info"]).arg(&path).args(extra).output().expect("hugdrl");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    stdout
}

#[test]
fn candump_and_asc_logs_summarised_alike() {
    let dump = info("frames.log", CANDUMP, &[]);
    for want in [
        "candump, 9 lines",
        "lines skipped 1, other lines 1, frames lost by the logger 3 (in 1 notice)",
        "skipped: line 9: column 1: timestamp must be (seconds.fraction)",
        "7 frames on 2 interfaces from 1700000000.000000 to 1700000000.508000 (0.508 s)",
        "error frames 1, remote frames 1, out of time order 0",
        "can0         CAN          0C1          4       6.00      166.667      480.000         8",
        "can0         FD           3A0          1",
        "can1         CAN     12345678          1",
        "1 silences over 100.0 ms on an interface (the longest):",
        "  can0: 480.000 ms from 1700000000.020000 to 1700000000.500000",
    ] {
        assert!(dump.contains(want), "missing {want:?} in\n{dump}");
    }
    // The same frames as ASC (without the notice and the bad line).
    let mut w =
        can_log::asc::AscWriter::new(Vec::new(), can_log::candump::Timestamp::from_micros(1_700_000_000_000_000))
            .expect("header");
    for line in CANDUMP.lines().filter(|l| l.starts_with('(')) {
        let mut r = can_log::candump::parse_line(line).expect("a frame");
        r.direction = Some(can_log::candump::Direction::Rx);
        w.write(&r).expect("an ASC line");
    }
    let asc = String::from_utf8(w.finish().expect("end")).expect("text");
    let asc_info = info("frames.asc", &asc, &["--gap-ms", "400"]);
    assert!(asc_info.contains("Vector ASC, 13 lines"), "{asc_info}");
    let table = |s: &str| s[s.find("\ninterface").expect("table")..s.find("silences").expect("gaps")].to_string();
    assert_eq!(table(&asc_info), table(&dump), "the same frames, the same table");
    assert!(asc_info.contains("1 silences over 400.0 ms"), "{asc_info}");
    // And as BLF, under a name that does not say so (found by its signature).
    let start = can_log::candump::Timestamp::from_micros(1_700_000_000_000_000);
    let mut w = can_log::blf::BlfWriter::new(std::io::Cursor::new(Vec::new()), start).expect("header");
    for line in CANDUMP.lines().filter(|l| l.starts_with('(')) {
        let mut r = can_log::candump::parse_line(line).expect("a frame");
        r.direction = Some(can_log::candump::Direction::Rx);
        w.write(&r).expect("a BLF object");
    }
    let blf_info = info("frames.bin", w.finish().expect("end").into_inner(), &[]);
    assert!(blf_info.contains("Vector BLF, 7 objects"), "{blf_info}");
    assert!(blf_info.contains("objects skipped 0, other objects 0"), "{blf_info}");
    assert_eq!(table(&blf_info), table(&dump), "the same frames, the same table");
}

#[test]
fn a_gap_threshold_that_cannot_work_is_refused() {
    let out = hugdrl().args(["log", "info", "missing.log", "--gap-ms", "0"]).output().expect("hugdrl");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--gap-ms 0: must be a positive number of ms"));
    let out = hugdrl().args(["log", "info", "surely-missing.log"]).output().expect("hugdrl");
    assert!(String::from_utf8_lossy(&out.stderr).contains("opening surely-missing.log"), "{out:?}");
}

#[test]
fn signals_of_a_dbc_decoded_with_their_ranges() {
    let dbc = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/car.dbc");
    // LWI_01 (0x86): angle 12.3 deg left (sign bit 1), then 45.6 deg right;
    // MUXED (0x200) page 1: Angle_A -1.00 deg.
    let log = "(1.000000) can0 086#00007B2000000000
(1.010000) can0 086#0000C80100000000
(1.020000) can0 200#019CFF0000000000
";
    let out = info("car.log", log, &["--dbc", dbc]);
    let rows: Vec<String> = out.lines().map(|l| l.split_whitespace().collect::<Vec<_>>().join(" ")).collect();
    for want in [
        "LWI_01 LWI_Lenkradwinkel 2 12.3 45.6 deg",
        "LWI_01 LWI_VZ_Lenkradwinkel 2 0 1",
        "MUXED Angle_A 1 -1 -1 deg",
        "MUXED Page 1 1 1",
    ] {
        assert!(rows.iter().any(|r| r == want), "missing {want:?} in\n{out}");
    }
    assert!(out.contains("in the log: 7"), "{out}");
    assert!(!out.contains("Angle_B"), "page 2 never seen: {out}");
    let out = hugdrl().args(["log", "info", "x.log", "--dbc", "surely-missing.dbc"]).output().expect("hugdrl");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("surely-missing.dbc"), "{out:?}");
}
