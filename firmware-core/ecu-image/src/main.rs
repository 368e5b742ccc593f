//! # ECU image
//!
//! firmware-core's int8 policy on a Cortex-M4F: the weight blob is read in
//! place from the weight partition, test inputs come from the host over
//! semihosting (`inputs.bin`: n × input_len f32 LE), and every decision goes
//! back (`outputs.bin`: per input `output_q: i8, alpha: f32 LE, angle_deg:
//! f32 LE, ticks: u32 LE, portable_ticks: u32 LE`). The first 100 inputs
//! also run the portable kernel, which must agree with the DSP kernel bit for
//! bit. Ticks are SysTick counts of the processor clock; under QEMU's
//! `-icount shift=0` they count instructions. The exit status is the
//! firmware's own (semihosting SYS_EXIT_EXTENDED): 0 on success, 2 for a
//! refused blob, 3 for an input error, 4 for an I/O error, 5 when the two
//! kernels disagree.
//!
//! Built for the host (`cargo run -p ecu-image -- DIR`), the same code reads
//! `DIR/weights.bin` and the files with std, so the host and the target run
//! one program.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

mod run;

#[cfg(target_os = "none")]
mod target;

#[cfg(not(target_os = "none"))]
mod host {
    use super::run::{self, Io};
    use std::io::{Read, Write};

    struct Files {
        inputs: std::fs::File,
        outputs: std::io::BufWriter<std::fs::File>,
    }

    impl Io for Files {
        fn read_exact(&mut self, buf: &mut [u8]) -> Result<bool, ()> {
            match self.inputs.read_exact(buf) {
                Ok(()) => Ok(true),
                Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => Ok(false),
                Err(_) => Err(()),
            }
        }
        fn write(&mut self, buf: &[u8]) -> Result<(), ()> {
            self.outputs.write_all(buf).map_err(|_| ())
        }
        fn print(&mut self, s: &str) {
            print!("{s}");
        }
        fn ticks(&mut self) -> u32 {
            0
        }
        fn start_ticks(&mut self) {}
    }

    pub fn main() {
        let dir = std::env::args().nth(1).unwrap_or_else(|| ".".into());
        let dir = std::path::Path::new(&dir);
        let code = (|| -> Result<i32, String> {
            let part = std::fs::read(dir.join("weights.bin")).map_err(|e| format!("weights.bin: {e}"))?;
            let mut io = Files {
                inputs: std::fs::File::open(dir.join("inputs.bin")).map_err(|e| format!("inputs.bin: {e}"))?,
                outputs: std::io::BufWriter::new(
                    std::fs::File::create(dir.join("outputs.bin")).map_err(|e| format!("outputs.bin: {e}"))?,
                ),
            };
            let mut scratch = Box::new(firmware_core::policy::Scratch::<{ run::SCRATCH }>::new());
            let mut input = vec![0.0_f32; run::MAX_INPUT];
            let code = run::run(&mut io, &part, &mut scratch, &mut input);
            io.outputs.flush().map_err(|e| format!("outputs.bin: {e}"))?;
            Ok(code)
        })();
        match code {
            Ok(c) => std::process::exit(c),
            Err(e) => {
                eprintln!("ecu-image: {e}");
                std::process::exit(4);
            }
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    host::main();
}
