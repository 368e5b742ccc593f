//! The image's build script: `memory.x` for cortex-m-rt (shared with
//! `panic-proof`), and with the `cmsis-nn` feature ARM's CMSIS-NN kernels
//! compiled by arm-none-eabi-gcc for the Cortex-M4F.

#[path = "../memory-x-build.rs"]
mod memory_x;

fn main() {
    memory_x::main();
    #[cfg(feature = "cmsis-nn")]
    cmsis_nn();
}

/// CMSIS-NN's directories the image draws on, relative to its `Source/`:
/// their int8 sources are compiled, and the link keeps what is called.
#[cfg(feature = "cmsis-nn")]
const CMSIS_NN_DIRS: [&str; 4] =
    ["FullyConnectedFunctions", "ConvolutionFunctions", "PoolingFunctions", "NNSupportFunctions"];

#[cfg(feature = "cmsis-nn")]
fn cmsis_nn() {
    use std::path::PathBuf;
    println!("cargo:rerun-if-env-changed=CMSIS_NN_DIR");
    println!("cargo:rerun-if-env-changed=CMSIS_NN_OPT");
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() != Ok("none") {
        return; // the host build of the image has no CMSIS-NN
    }
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let dir = std::env::var_os("CMSIS_NN_DIR")
        .map_or_else(|| manifest.join("../../../shared/anchors/cmsis-nn"), PathBuf::from);
    assert!(
        dir.join("Include/arm_nnfunctions.h").exists(),
        "CMSIS_NN_DIR={}: no CMSIS-NN there (Include/arm_nnfunctions.h); pass its path in CMSIS_NN_DIR",
        dir.display()
    );
    // -O2 or -Ofast (the two builds; ecu-bench reports both).
    let opt = std::env::var("CMSIS_NN_OPT").unwrap_or_else(|_| "-O2".into());
    let mut b = cc::Build::new();
    b.compiler("arm-none-eabi-gcc")
        .archiver("arm-none-eabi-ar")
        .no_default_flags(true)
        .flag("-mcpu=cortex-m4")
        .flag("-mthumb")
        .flag("-mfloat-abi=hard")
        .flag("-mfpu=fpv4-sp-d16")
        .flag(&opt)
        .flag("-ffunction-sections")
        .flag("-fdata-sections")
        .include(dir.join("Include"));
    for d in CMSIS_NN_DIRS {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("Source").join(d))
            .unwrap_or_else(|e| panic!("{}/Source/{d}: {e}", dir.display()))
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                // int8 kernels and their helpers (no float, no 4- or 16-bit
                // kernel that takes no int8 either).
                let other = ["s4", "s16"].iter().any(|x| name.contains(x)) && !name.contains("s8");
                name.ends_with(".c") && !other && !["f16", "f32", "lstm", "svdf"].iter().any(|x| name.contains(x))
            })
            .collect();
        files.sort();
        for f in files {
            println!("cargo:rerun-if-changed={}", f.display());
            b.file(f);
        }
    }
    b.compile("cmsisnn");
    // Both libraries' tensors and parameters in one image: the bench image
    // has 256 KiB of RAM where the production image has 64 (QEMU's
    // mps2-an386 maps 4 MiB there).
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let memory = std::fs::read_to_string(manifest.join("memory.x")).expect("memory.x");
    let bigger =
        memory.replace("RAM     : ORIGIN = 0x20000000, LENGTH = 64K", "RAM     : ORIGIN = 0x20000000, LENGTH = 256K");
    assert_ne!(memory, bigger, "memory.x: the RAM line changed");
    std::fs::write(out.join("memory.x"), bigger).expect("writing memory.x");
}
