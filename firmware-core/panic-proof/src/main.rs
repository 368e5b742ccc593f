//! # Panic-freedom proof for firmware-core
//!
//! Built for `thumbv7em-none-eabihf` with the `firmware` profile (fat LTO),
//! this binary calls every public entry point of firmware-core with inputs
//! the optimiser cannot see (`core::hint::black_box`). Its panic handler
//! calls `firmware_core_panic_is_reachable`, a symbol that exists nowhere: if
//! any panic path survives optimisation, the link fails with that name.
//!
//! `--features canary` adds one reachable panic; the test command builds it
//! too and requires that link to fail, so the proof is shown to be able to
//! fail.
//!
//! On the host the same calls run as an ordinary program (a smoke test of
//! the entry points under std).
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

mod exercise;

#[cfg(target_os = "none")]
mod target {
    use cortex_m_rt::entry;

    #[entry]
    fn main() -> ! {
        let sink = super::exercise::all();
        core::hint::black_box(sink);
        loop {
            core::hint::spin_loop();
        }
    }

    #[panic_handler]
    fn panic(_info: &core::panic::PanicInfo<'_>) -> ! {
        extern "C" {
            /// Defined nowhere: referencing it from a reachable panic fails the link.
            fn firmware_core_panic_is_reachable() -> !;
        }
        // SAFETY: never called in a binary that links; the link fails first.
        unsafe { firmware_core_panic_is_reachable() }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    let sink = exercise::all();
    println!("panic-proof: every firmware-core entry point ran on the host (checksum {sink:#010x})");
}
