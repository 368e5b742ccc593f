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

/// CMSIS-NN's sources that the image calls, relative to its `Source/`.
#[cfg(feature = "cmsis-nn")]
const CMSIS_NN_SOURCES: [&str; 2] = [
    "FullyConnectedFunctions/arm_fully_connected_per_channel_s8.c",
    "NNSupportFunctions/arm_nn_vec_mat_mult_t_per_ch_s8.c",
];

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
    for s in CMSIS_NN_SOURCES {
        let f = dir.join("Source").join(s);
        println!("cargo:rerun-if-changed={}", f.display());
        b.file(f);
    }
    b.compile("cmsisnn");
}
