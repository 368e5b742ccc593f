//! Enables the Cortex-M4/M7 DSP kernels (`cfg(hugdrl_dsp)`) on ARMv7E-M
//! targets (`thumbv7em-*`), which have SMLAD and SXTB16.
fn main() {
    println!("cargo:rustc-check-cfg=cfg(hugdrl_dsp)");
    println!("cargo:rerun-if-changed=build.rs");
    if std::env::var("TARGET").is_ok_and(|t| t.starts_with("thumbv7em")) {
        println!("cargo:rustc-cfg=hugdrl_dsp");
    }
}
