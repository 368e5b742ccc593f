//! A car's own DBC decoded by `can_log::dbc` and by cantools on the same
//! frames: a VW-style steering angle with its sign bit, Motorola signed
//! signals on an extended id, a multiplexed message with a float signal
//! (`tests/data/car.dbc`). Every signal cantools decodes must come out the
//! same, and no other (`PYTHON` names a Python with cantools).

use can_log::dbc::DbcFile;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("repo").to_path_buf()
}

#[test]
fn cantools_decodes_the_car_dbc_as_we_do() {
    let path = repo().join("tests/data/car.dbc");
    let dbc = DbcFile::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    let mut lines = String::new();
    let mut values = 0;
    for k in 0..3000 {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let m = &dbc.dbc.messages[k % dbc.dbc.messages.len()];
        let mut data = state.to_le_bytes();
        if m.name == "MUXED" {
            data[0] = [1, 2][k / 3 % 2]; // cantools refuses a page without signals
            if data[0] == 2 {
                // A finite float for Gain.
                data[3..7].copy_from_slice(&((state >> 20) as f32 / 7.0).to_bits().to_le_bytes());
            }
        }
        let mut expect = Vec::new();
        for s in &m.signals {
            let d = dbc.signal(&format!("{}.{}", m.name, s.name)).unwrap_or_else(|e| panic!("{e}"));
            if let Some(v) = d.decode(&data) {
                expect.push(format!("\"{}\": {v:?}", s.name));
                values += 1;
            }
        }
        let hex: String = data.iter().map(|b| format!("{b:02x}")).collect();
        let id = m.id.raw() & 0x1FFF_FFFF;
        let _ = writeln!(lines, "{{\"id\": {id}, \"data\": \"{hex}\", \"expect\": {{{}}}}}", expect.join(", "));
    }
    let dir = hugdrl_sim::io::scratch_dir("dbc-car").expect("scratch");
    let frames = dir.join("frames.jsonl");
    std::fs::write(&frames, lines).expect("write");
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(&python)
        .arg(repo().join("tests/scripts/check_dbc.py"))
        .arg(&path)
        .arg(&frames)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e} (the README test command installs cantools)"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "cantools disagrees\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains(&format!("{values} signal values checked, 0 mismatches")), "{stdout}");
    println!("{stdout}");
}
