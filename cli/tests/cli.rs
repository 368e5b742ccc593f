//! The `hugdrl` binary end to end: scenario printing, rendering, blob info.

use hugdrl_policy::{calibration_set, quantize, FloatNet};
use hugdrl_sim::ObsKind;
use std::process::Command;

fn hugdrl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hugdrl"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    hugdrl_sim::io::scratch_dir(&format!("cli-{name}")).expect("scratch dir")
}

#[test]
fn policy_info_validates_like_the_ecu() {
    let calib = calibration_set(ObsKind::Compact, 300, 3, 1);
    let mut net = FloatNet::mlp(&[16], 2);
    net.fit_normalisation(&calib);
    let blob = quantize(&net, &calib).to_blob();
    let dir = tmp("info");
    let good = dir.join("p.hgdl");
    std::fs::write(&good, &blob).unwrap();
    let out = hugdrl().args(["policy", "info"]).arg(&good).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("valid hugdrl weight blob")
            && text.contains("Dense 27 → 16 + ReLU")
            && text.contains("Head 16 → 1, tanh in f32"),
        "{text}"
    );
    let mut bad = blob.clone();
    bad[20] ^= 1;
    let badf = dir.join("bad.hgdl");
    std::fs::write(&badf, &bad).unwrap();
    let out = hugdrl().args(["policy", "info"]).arg(&badf).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("bad.hgdl") && err.contains("CRC-32"), "{err}");
}

#[test]
fn sim_scenario_and_render() {
    let out = hugdrl().args(["sim", "scenario", "4"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("Scenario 4"));
    let out = hugdrl().args(["sim", "scenario", "9"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("no built-in scenario 9"));
    let dir = tmp("render");
    let out =
        hugdrl().args(["sim", "render", "--scenario", "1", "--png-every", "100", "--out"]).arg(&dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let svg = std::fs::read_to_string(dir.join("topview.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("Success"));
    let gif = std::fs::read(dir.join("view.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    let png = std::fs::read(dir.join("frame_0000.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // The views for a person: the top view and the 8× frames, decoded.
    let size = |f: &str| {
        let d = png::Decoder::new(std::io::Cursor::new(std::fs::read(dir.join(f)).unwrap()));
        let r = d.read_info().unwrap();
        (r.info().width, r.info().height)
    };
    let (w, h) = size("topview.png");
    assert!(svg.contains(&format!("width=\"{w}\"")) && svg.contains(&format!("height=\"{h}\"")), "{w}×{h}");
    assert_eq!(size("view_0000.png"), (640, 360));
    // A bad scenario file names its line.
    let f = dir.join("bad.toml");
    std::fs::write(&f, "name = \"x\"\ndescription = \"y\"\n[ego]\nspeed_mps = 5.0\nlane = \"middle\"\n").unwrap();
    let out = hugdrl().args(["sim", "guide", "--episodes", "1", "--scenario-file"]).arg(&f).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("bad.toml:5"), "{err}");
}
