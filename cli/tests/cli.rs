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

/// `sim audit`: the paper preset's reward pays for failing along scenario
/// 0's drive, the project preset's does not; a config file in place of a
/// preset, and a bad one named with its line.
#[test]
fn sim_audit_tells_a_reward_that_pays_for_failing() {
    let dir = tmp("audit");
    let scenario = dir.join("s0.toml");
    std::fs::write(&scenario, hugdrl_sim::scenario::Scenario::built_in_text(0).unwrap()).unwrap();
    let audit = |args: &[&str]| {
        let out =
            hugdrl().args(["sim", "audit", "--spawns", "1", "--scenario-file"]).arg(&scenario).args(args).output();
        let out = out.unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (ok, paper, err) = audit(&["--preset", "paper"]);
    assert!(ok, "{err}");
    assert!(paper.starts_with("--preset paper: γ 0.95; τ side 2, front 1, smooth 3, fail 10"), "{paper}");
    assert!(paper.contains("| 1 of 1 |") && paper.contains("failing returns more than the oracle's drive"), "{paper}");
    let (ok, project, err) = audit(&["--preset", "project"]);
    assert!(ok && project.contains("failing returns less than the oracle's drive from every one"), "{project}{err}");
    let config = dir.join("config.toml");
    let mut c = hugdrl_rl::config::TrainConfig::default();
    c.td3.gamma = 0.95;
    std::fs::write(&config, toml::to_string(&c).unwrap()).unwrap();
    let (ok, file, err) = audit(&["--config", config.to_str().unwrap()]);
    assert!(
        ok && file.starts_with(&format!("{}: γ 0.95; τ side 2, front 1, smooth 1, fail 50", config.display())),
        "{file}{err}"
    );
    std::fs::write(&config, "seed = 1\nbogus = 2\n").unwrap();
    let (ok, _, err) = audit(&["--config", config.to_str().unwrap()]);
    assert!(!ok && err.contains("config.toml") && err.contains("line 2"), "{err}");
    let (ok, _, err) = audit(&["--config", config.to_str().unwrap(), "--preset", "paper"]);
    assert!(!ok && err.contains("cannot be used with"), "{err}");
}
