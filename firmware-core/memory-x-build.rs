//! Build script of the Cortex-M images (`panic-proof`, `ecu-image`): puts
//! the crate's own `memory.x` on the linker search path for cortex-m-rt's
//! `link.x`.
use std::{env, fs, path::PathBuf};

pub fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    fs::copy("memory.x", out.join("memory.x")).expect("memory.x is next to Cargo.toml");
    // cortex-m-rt's `device` feature includes a `device.x` (a PAC's weak
    // interrupt-handler aliases); an image that brings its own vector table
    // ships an empty one.
    if std::path::Path::new("device.x").exists() {
        fs::copy("device.x", out.join("device.x")).expect("device.x is readable");
        println!("cargo:rerun-if-changed=device.x");
    }
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=build.rs");
}
