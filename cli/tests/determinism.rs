//! A seed gives the same bytes on every x86-64 CPU with FMA, at any thread
//! count: a short run's checkpoint, episode log and int8 blob are pinned
//! here (FNV-1a 64). The kernels sum in one order on every instruction set
//! (`hugdrl_nn::kernels`), so a CPU with AVX-512 and one with AVX2 train
//! the same networks; a changed hash means every result changed, and is
//! updated only with a results entry that says why.

use std::path::Path;
use std::process::{Command, Stdio};

/// The pinned run: the defaults (compact observation, Hug-DRL, the
/// simulated participant) for 800 steps, learning from step 200.
const ARGS: &[&str] =
    &["train", "--max-steps", "800", "--learning-starts", "200", "--seed", "11", "--eval-episodes", "1"];

/// FNV-1a 64 of checkpoint.bin, episodes.csv and policy.hgdl.
const PINNED: [(&str, u64); 3] = [
    ("checkpoint.bin", 0x3c8a_3f6a_eec3_d25c),
    ("episodes.csv", 0x908d_25b8_9517_e5c4),
    ("policy.hgdl", 0x1315_c811_7185_dc87),
];

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}

fn fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

fn hashes(dir: &Path) -> Vec<(&'static str, u64)> {
    PINNED
        .iter()
        .map(|&(f, _)| (f, fnv1a(&std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}")))))
        .collect()
}

#[test]
fn a_short_run_gives_the_pinned_bytes_at_one_and_two_threads() {
    if !fma() {
        eprintln!("this CPU has no FMA: gemm sums without fused multiply-adds here, the pinned bytes do not apply");
        return;
    }
    for threads in ["1", "2"] {
        let dir = hugdrl_sim::io::scratch_dir(&format!("determinism-{threads}")).expect("scratch dir");
        let st = Command::new(env!("CARGO_BIN_EXE_hugdrl"))
            .args(ARGS)
            .args(["--threads", threads, "--out"])
            .arg(&dir)
            .env_remove("RAYON_NUM_THREADS")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .expect("hugdrl train");
        assert!(st.success(), "hugdrl train --threads {threads}");
        let got = hashes(&dir);
        let _ = std::fs::remove_dir_all(&dir);
        let show: Vec<String> = got.iter().map(|(f, h)| format!("(\"{f}\", 0x{h:016x})")).collect();
        assert_eq!(got, PINNED.to_vec(), "--threads {threads}: got [{}]", show.join(", "));
    }
}
