//! Cortex-M4F platform: semihosting for I/O and exit, SysTick for ticks.

use super::run::{self, Io};
use cortex_m_rt::entry;
use firmware_core::policy::Scratch;

const SYS_OPEN: u32 = 0x01;
const SYS_WRITE0: u32 = 0x04;
const SYS_WRITE: u32 = 0x05;
const SYS_READ: u32 = 0x06;
const SYS_EXIT_EXTENDED: u32 = 0x20;
const ADP_STOPPED_APPLICATION_EXIT: u32 = 0x2_0026;

/// One semihosting call (`bkpt 0xab`, operation in r0, argument in r1).
fn semihost(op: u32, arg: usize) -> u32 {
    let r: u32;
    // SAFETY: the semihosting trap reads `arg` as the operation's parameter
    // block (a pointer into our live memory, or a plain value) and returns
    // a value in r0; it has no other effect on the program's state.
    unsafe {
        core::arch::asm!("bkpt #0xab", inout("r0") op => r, in("r1") arg, options(nostack));
    }
    r
}

fn open(name: &[u8], mode: u32) -> Option<u32> {
    // `name` is NUL-terminated; the length excludes the NUL.
    let block = [name.as_ptr() as u32, mode, name.len().saturating_sub(1) as u32];
    let h = semihost(SYS_OPEN, block.as_ptr() as usize);
    (h != u32::MAX).then_some(h)
}

fn exit(code: i32) -> ! {
    let block = [ADP_STOPPED_APPLICATION_EXIT, code as u32];
    semihost(SYS_EXIT_EXTENDED, block.as_ptr() as usize);
    loop {
        core::hint::spin_loop();
    }
}

const SYST_CSR: *mut u32 = 0xE000_E010 as *mut u32;
const SYST_RVR: *mut u32 = 0xE000_E014 as *mut u32;
const SYST_CVR: *mut u32 = 0xE000_E018 as *mut u32;
const SYST_MAX: u32 = 0x00FF_FFFF;

struct Semihosting {
    inputs: u32,
    outputs: u32,
}

impl Io for Semihosting {
    fn read_exact(&mut self, buf: &mut [u8]) -> Result<bool, ()> {
        let block = [self.inputs, buf.as_mut_ptr() as u32, buf.len() as u32];
        // Returns the number of bytes *not* read.
        match semihost(SYS_READ, block.as_ptr() as usize) {
            0 => Ok(true),
            n if n as usize == buf.len() => Ok(false),
            _ => Err(()),
        }
    }
    fn write(&mut self, buf: &[u8]) -> Result<(), ()> {
        let block = [self.outputs, buf.as_ptr() as u32, buf.len() as u32];
        if semihost(SYS_WRITE, block.as_ptr() as usize) == 0 {
            Ok(())
        } else {
            Err(())
        }
    }
    fn print(&mut self, s: &str) {
        // SYS_WRITE0 needs a NUL-terminated string: copy in pieces.
        let mut buf = [0_u8; 65];
        for chunk in s.as_bytes().chunks(64) {
            buf[..chunk.len()].copy_from_slice(chunk);
            buf[chunk.len()] = 0;
            semihost(SYS_WRITE0, buf.as_ptr() as usize);
        }
    }
    fn start_ticks(&mut self) {
        // SAFETY: SysTick's architected registers; this program is their only user.
        unsafe {
            core::ptr::write_volatile(SYST_CSR, 0);
            core::ptr::write_volatile(SYST_RVR, SYST_MAX);
            core::ptr::write_volatile(SYST_CVR, 0);
            // Enable, processor clock, no interrupt.
            core::ptr::write_volatile(SYST_CSR, 0b101);
        }
    }
    fn ticks(&mut self) -> u32 {
        // SAFETY: as in `start_ticks`.
        let cvr = unsafe { core::ptr::read_volatile(SYST_CVR) };
        SYST_MAX.wrapping_sub(cvr)
    }
}

/// Device interrupts in the vector table: the S32K144's 123 (its header
/// `S32K144.h`: `NUMBER_OF_INT_VECTORS 139u`, 16 core exceptions + 123), the
/// smallest target part. cortex-m-rt's generic table has 240 (960 bytes of
/// flash; this one 492). None is enabled: every entry is cortex-m-rt's
/// `DefaultHandler`.
const DEVICE_INTERRUPTS: usize = 123;

/// The device part of the vector table (cortex-m-rt's `device` feature takes
/// it from the application, as it would from a PAC).
#[link_section = ".vector_table.interrupts"]
#[no_mangle]
#[used]
static __INTERRUPTS: [unsafe extern "C" fn(); DEVICE_INTERRUPTS] = [DefaultHandler; DEVICE_INTERRUPTS];

extern "C" {
    /// cortex-m-rt's handler for every exception nobody claims.
    fn DefaultHandler();
    static __weights_start: u8;
    static __weights_length: u8;
    /// End of .bss/.uninit: the lowest address the stack may grow to (cortex-m-rt).
    static __sheap: u32;
    /// Initial stack pointer, the top of RAM (cortex-m-rt).
    static _stack_start: u32;
}

const STACK_PAINT: u32 = 0x5A5A_A5A5;

/// Fills the unused stack (from the end of .bss to 256 bytes below the
/// current stack pointer) with a pattern.
fn paint_stack() {
    let sp: usize;
    // SAFETY: reads the stack pointer.
    unsafe { core::arch::asm!("mov {}, sp", out(reg) sp, options(nomem, nostack, preserves_flags)) };
    let mut p = core::ptr::addr_of!(__sheap) as usize;
    while p + 4 < sp.saturating_sub(256) {
        // SAFETY: [__sheap, sp − 256) is RAM that no object occupies: below
        // the live stack and above every static.
        unsafe { core::ptr::write_volatile(p as *mut u32, STACK_PAINT) };
        p += 4;
    }
}

/// Deepest stack use since `paint_stack`, bytes.
fn stack_high_water() -> usize {
    let top = core::ptr::addr_of!(_stack_start) as usize;
    let mut p = core::ptr::addr_of!(__sheap) as usize;
    // SAFETY: reads the painted region written by `paint_stack`.
    while p < top && unsafe { core::ptr::read_volatile(p as *const u32) } == STACK_PAINT {
        p += 4;
    }
    top - p
}

#[entry]
fn main() -> ! {
    static mut SCRATCH: Scratch<{ run::SCRATCH }> = Scratch::new();
    static mut INPUT: [f32; run::MAX_INPUT] = [0.0; run::MAX_INPUT];
    // SAFETY: the linker script places the weight partition at
    // `__weights_start` with `__weights_length` bytes; it is read-only memory
    // that nothing writes while the program runs.
    let partition = unsafe {
        let start = core::ptr::addr_of!(__weights_start);
        let len = core::ptr::addr_of!(__weights_length) as usize;
        core::slice::from_raw_parts(start, len)
    };
    let (Some(inputs), Some(outputs)) = (open(b"inputs.bin\0", 1), open(b"outputs.bin\0", 5)) else {
        let mut io = Semihosting { inputs: 0, outputs: 0 };
        io.print("ecu: cannot open inputs.bin / outputs.bin over semihosting\n");
        exit(4);
    };
    paint_stack();
    let mut io = Semihosting { inputs, outputs };
    // Calibration: a loop of exactly 2 × 100 000 instructions.
    io.start_ticks();
    // SAFETY: a register-only countdown loop.
    unsafe {
        core::arch::asm!("2:", "subs {n}, {n}, #1", "bne 2b", n = inout(reg) 100_000_u32 => _, options(nomem, nostack));
    }
    let t = io.ticks();
    let mut line = [0_u8; 64];
    if cfg!(not(feature = "deploy")) {
        io.print(run::calibration_line(t, &mut line));
    }
    let code = run::run(&mut io, partition, SCRATCH, INPUT);
    if cfg!(not(feature = "deploy")) {
        let free = core::ptr::addr_of!(_stack_start) as usize - core::ptr::addr_of!(__sheap) as usize;
        io.print(run::stack_line(stack_high_water(), free, &mut line));
    }
    exit(code);
}

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo<'_>) -> ! {
    exit(101);
}
