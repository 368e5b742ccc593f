//! Keys, signed images and `hugdrl flash`'s refusals: a key is written
//! private and never overwritten, `hugdrl export --sign` and `hugdrl policy
//! sign` write the blob followed by a signature that verifies under the
//! key's public half, and flashing names the flag that cannot work.

use firmware_core::uds::ImageVerifier;

#[allow(dead_code)] // each test binary uses some of the helpers
mod common;
use common::{hugdrl, quick_policy};

fn run(args: &[&std::ffi::OsStr]) -> std::process::Output {
    hugdrl().args(args).output().expect("hugdrl")
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
}

#[test]
fn a_signed_image_verifies_under_the_new_key() {
    use std::os::unix::fs::PermissionsExt as _;
    let dir = hugdrl_sim::io::scratch_dir("ecu-update").expect("scratch");
    let key = dir.join("ecu.key");
    let out = run(&["key".as_ref(), "new".as_ref(), "--out".as_ref(), key.as_os_str()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::metadata(&key).unwrap().permissions().mode() & 0o777, 0o600);
    let again = run(&["key".as_ref(), "new".as_ref(), "--out".as_ref(), key.as_os_str()]);
    assert!(!again.status.success() && String::from_utf8_lossy(&again.stderr).contains("exists"));
    let pk: [u8; 32] = unhex(std::fs::read_to_string(dir.join("ecu.key.pub")).unwrap().trim()).try_into().unwrap();

    let (checkpoint, blob) = quick_policy(&dir.join("train"));
    let exported = dir.join("policy.hgdl");
    let out = run(&[
        "export".as_ref(),
        checkpoint.as_os_str(),
        "--out".as_ref(),
        exported.as_os_str(),
        "--sign".as_ref(),
        key.as_os_str(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = run(&["policy".as_ref(), "sign".as_ref(), blob.as_os_str(), "--key".as_ref(), key.as_os_str()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for b in [&exported, &blob] {
        let blob = std::fs::read(b).unwrap();
        let image = std::fs::read(format!("{}.signed", b.display())).unwrap();
        assert_eq!(image.len(), blob.len() + 64);
        assert_eq!(&image[..blob.len()], &blob[..]);
        let sig: [u8; 64] = image[blob.len()..].try_into().unwrap();
        let verifier = can_bridge::diag::Ed25519Verifier::new(pk);
        assert!(verifier.verify(&blob, &sig), "{}: the signature verifies", b.display());
        let mut flipped = blob.clone();
        flipped[10] ^= 1;
        assert!(!verifier.verify(&flipped, &sig));
    }
    // Not a blob: nothing signed.
    let junk = dir.join("junk.hgdl");
    std::fs::write(&junk, b"not a blob").unwrap();
    let out = run(&["policy".as_ref(), "sign".as_ref(), junk.as_os_str(), "--key".as_ref(), key.as_os_str()]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("not a valid blob"));
    assert!(!dir.join("junk.hgdl.signed").exists());
}

#[test]
fn flash_names_the_flag_that_cannot_work() {
    let dir = hugdrl_sim::io::scratch_dir("flash-bad").expect("scratch");
    let image = dir.join("image");
    std::fs::write(&image, [0_u8; 200]).unwrap();
    for (args, names) in [
        (&["--slot", "c"][..], "--slot \"c\": expected a or b"),
        (&["--secret", "xyz"][..], "--secret \"xyz\""),
        (&["--interface", "lo"][..], "--interface lo"),
    ] {
        let out = hugdrl().arg("flash").arg(&image).args(args).output().expect("hugdrl");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(names), "{args:?}: {err}");
    }
    std::fs::write(&image, [0_u8; 10]).unwrap();
    let out = hugdrl().arg("flash").arg(&image).output().expect("hugdrl");
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be a blob and its signature"));
}

#[test]
fn an_online_fine_tune_names_an_interface_that_cannot_work() {
    let dir = hugdrl_sim::io::scratch_dir("online-bad").expect("scratch");
    let key = dir.join("ecu.key");
    assert!(run(&["key".as_ref(), "new".as_ref(), "--out".as_ref(), key.as_os_str()]).status.success());
    let out = hugdrl()
        .args(["finetune", "--checkpoint", "none.bin", "--online", "--interface", "lo", "--sign"])
        .arg(&key)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .expect("hugdrl");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--interface lo"), "{err}");
    assert!(!dir.join("out").exists(), "nothing written");
}
