//! # ECU image
//!
//! firmware-core's int8 policy on a Cortex-M4F: the weight blob is read in
//! place from the weight partition, test inputs come from the host over
//! semihosting (`inputs.bin`: n × input_len f32 LE), and every decision goes
//! back (`outputs.bin`: per input `output_q: i32 LE, alpha: f32 LE,
//! angle_deg: f32 LE, ticks: u32 LE, portable_ticks: u32 LE`). The first 100 inputs
//! also run the portable kernel, which must agree with the DSP kernel bit for
//! bit. Ticks are SysTick counts of the processor clock; under QEMU's
//! `-icount shift=0` they count instructions. The exit status is the
//! firmware's own (semihosting SYS_EXIT_EXTENDED): 0 on success, 2 for a
//! refused blob, 3 for an input error, 4 for an I/O error, 5 when the two
//! kernels disagree, 6 when CMSIS-NN (the `cmsis-nn` feature, src/cmsis.rs)
//! decides otherwise than firmware-core.
//!
//! Built for the host (`cargo run -p ecu-image -- DIR`), the same code reads
//! `DIR/weights.bin` and the files with std, so the host and the target run
//! one program.
//!
//! With a provisioning record (`uds.bin`, over semihosting or in `DIR`:
//! the 32-byte Ed25519 public key, then the u32 LE SecurityAccess secret)
//! the image first answers UDS (src/uds.rs) on its serial line, UART0 on
//! the target and stdin/stdout on the host, until the tester resets it;
//! then the test vectors run on the slot that drives, the downloaded one
//! where the tester activated it.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(all(feature = "cmsis-nn", target_os = "none"))]
mod cmsis;
mod run;
#[cfg(feature = "uds")]
mod uds;

#[cfg(target_os = "none")]
mod target;

#[cfg(not(target_os = "none"))]
mod host {
    use super::run::{self, Io};
    #[cfg(feature = "uds")]
    use super::uds;
    #[cfg(feature = "uds")]
    use firmware_core::boot::{RecordCopy, RecordStore, RECORD_LEN};
    #[cfg(feature = "uds")]
    use firmware_core::uds::{Slot, SlotStore, StoreError};
    use std::io::{Read, Write};

    #[cfg_attr(not(feature = "uds"), allow(dead_code))]
    enum Console {
        Stdout,
        Stderr,
    }

    struct Files {
        inputs: std::fs::File,
        outputs: std::io::BufWriter<std::fs::File>,
        console: Console,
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
            match self.console {
                Console::Stdout => print!("{s}"),
                Console::Stderr => eprint!("{s}"),
            }
        }
        fn ticks(&mut self) -> u32 {
            0
        }
        fn start_ticks(&mut self) {}
    }

    #[cfg(feature = "uds")]
    /// The diagnostic mode's line: slcan on stdin and stdout.
    struct Stdio {
        input: std::io::Bytes<std::io::StdinLock<'static>>,
        start: std::time::Instant,
    }

    #[cfg(feature = "uds")]
    impl uds::Serial for Stdio {
        fn read(&mut self) -> Option<u8> {
            self.input.next()?.ok()
        }
        fn write(&mut self, bytes: &[u8]) {
            let mut out = std::io::stdout().lock();
            let _ = out.write_all(bytes).and_then(|()| out.flush());
        }
        fn now_us(&mut self) -> u64 {
            u64::try_from(self.start.elapsed().as_micros()).unwrap_or(u64::MAX)
        }
    }

    #[cfg(feature = "uds")]
    /// The weight partition (layout: src/uds.rs) in memory, each write also
    /// made to `DIR/weights.bin`, as the target's flash keeps it.
    struct Partition {
        bytes: Vec<u8>,
        file: std::fs::File,
    }

    #[cfg(feature = "uds")]
    impl Partition {
        fn program(&mut self, offset: usize, data: &[u8]) -> Result<(), StoreError> {
            use std::os::unix::fs::FileExt as _;
            let end = offset.checked_add(data.len()).ok_or(StoreError)?;
            self.bytes.get_mut(offset..end).ok_or(StoreError)?.copy_from_slice(data);
            self.file.write_all_at(data, offset as u64).map_err(|_| StoreError)
        }
    }

    #[cfg(feature = "uds")]
    impl SlotStore for Partition {
        fn capacity(&self) -> usize {
            uds::SLOT_BYTES
        }
        fn erase(&mut self, slot: Slot) -> Result<(), StoreError> {
            self.program(uds::slot_offset(slot), &vec![0xFF; uds::SLOT_BYTES])
        }
        fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), StoreError> {
            if offset.checked_add(data.len()).is_none_or(|end| end > uds::SLOT_BYTES) {
                return Err(StoreError);
            }
            self.program(uds::slot_offset(slot) + offset, data)
        }
        fn read(&self, slot: Slot) -> &[u8] {
            &self.bytes[uds::slot_offset(slot)..uds::slot_offset(slot) + uds::SLOT_BYTES]
        }
    }

    #[cfg(feature = "uds")]
    impl RecordStore for Partition {
        fn read_copy(&self, copy: RecordCopy) -> &[u8] {
            &self.bytes[uds::record_offset(copy)..uds::record_offset(copy) + RECORD_LEN]
        }
        fn write_copy(&mut self, copy: RecordCopy, record: &[u8; RECORD_LEN]) -> Result<(), StoreError> {
            let mut unit = vec![0xFF; uds::RECORD_UNIT];
            unit[..RECORD_LEN].copy_from_slice(record);
            self.program(uds::record_offset(copy), &unit)
        }
    }

    #[cfg(feature = "uds")]
    /// `DIR/uds.bin` present: the diagnostic mode on stdin/stdout (the
    /// console on stderr), then the test vectors on the slot that drives.
    fn diagnostic(dir: &std::path::Path, provision: &[u8], part: &[u8]) -> Result<i32, String> {
        let p = uds::Provision::parse(provision).ok_or("uds.bin: not a provisioning record")?;
        let mut bytes = part.to_vec();
        if bytes.len() > uds::PARTITION_BYTES {
            return Err(format!("weights.bin: {} bytes, the partition has {}", bytes.len(), uds::PARTITION_BYTES));
        }
        // Past the file's end the partition is erased.
        bytes.resize(uds::PARTITION_BYTES, 0xFF);
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(dir.join("weights.bin"))
            .map_err(|e| format!("weights.bin: {e}"))?;
        let store = Partition { bytes, file };
        let choice = uds::boot(&store, &p, |args| eprintln!("{args}"));
        let active = choice.drive.map_or(Slot::A, |r| r.slot);
        let mut line = Stdio { input: std::io::stdin().lock().bytes(), start: std::time::Instant::now() };
        let (served, slots) = uds::serve(&mut line, store, p, active, || 0);
        eprintln!("ecu: uds: {served:?}");
        let blob = match (served.activated_len, choice.blob(&slots)) {
            (Some(n), _) => slots.read(served.active)[..n].to_vec(),
            (None, Some(b)) => b.to_vec(),
            (None, None) => {
                let len = part.get(..4).map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
                part.get(4..4 + len).ok_or("weights.bin: shorter than its header says")?.to_vec()
            }
        };
        let mut io = Files {
            inputs: std::fs::File::open(dir.join("inputs.bin")).map_err(|e| format!("inputs.bin: {e}"))?,
            outputs: std::io::BufWriter::new(
                std::fs::File::create(dir.join("outputs.bin")).map_err(|e| format!("outputs.bin: {e}"))?,
            ),
            console: Console::Stderr,
        };
        let mut scratch = Box::new(firmware_core::policy::Scratch::<{ run::SCRATCH }>::new());
        let mut input = vec![0.0_f32; run::MAX_INPUT];
        let code = run::run_blob(&mut io, &blob, &mut scratch, &mut input);
        io.outputs.flush().map_err(|e| format!("outputs.bin: {e}"))?;
        Ok(code)
    }

    pub fn main() {
        let dir = std::env::args().nth(1).unwrap_or_else(|| ".".into());
        let dir = std::path::Path::new(&dir);
        let code = (|| -> Result<i32, String> {
            let part = std::fs::read(dir.join("weights.bin")).map_err(|e| format!("weights.bin: {e}"))?;
            #[cfg(feature = "uds")]
            if let Ok(provision) = std::fs::read(dir.join("uds.bin")) {
                return diagnostic(dir, &provision, &part);
            }
            let mut io = Files {
                console: Console::Stdout,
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
