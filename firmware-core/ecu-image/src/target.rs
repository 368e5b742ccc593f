//! Cortex-M4F platform: semihosting for I/O and exit, SysTick for ticks,
//! the CMSDK UART for the diagnostic mode's serial line, the weight
//! partition's two halves as its slots.

use super::run::{self, Io};
use cortex_m_rt::entry;
#[cfg(feature = "uds")]
use firmware_core::boot::{RecordCopy, RecordStore, RECORD_LEN};
use firmware_core::policy::Scratch;
#[cfg(feature = "uds")]
use firmware_core::uds::{Slot, SlotStore, StoreError};

const SYS_OPEN: u32 = 0x01;
const SYS_WRITE0: u32 = 0x04;
const SYS_WRITE: u32 = 0x05;
const SYS_READ: u32 = 0x06;
#[cfg(feature = "uds")]
const SYS_SEEK: u32 = 0x0A;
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
        // CVR stays at the 0 `start_ticks` wrote until the first tick
        // reloads it: an interval shorter than a tick is 0 ticks.
        if cvr == 0 {
            0
        } else {
            SYST_MAX.wrapping_sub(cvr)
        }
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
    #[cfg(feature = "uds")]
    let code = match provision() {
        Some(p) => diagnostic(&mut io, p, SCRATCH, INPUT),
        None => run::run(&mut io, partition, SCRATCH, INPUT),
    };
    #[cfg(not(feature = "uds"))]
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

/// The provisioning record over semihosting (`uds.bin`: [`crate::uds::PROVISION_LEN`]
/// bytes, QEMU's stand-in for the ECU's provisioning sector); without one
/// the image runs its test vectors only.
#[cfg(feature = "uds")]
fn provision() -> Option<crate::uds::Provision> {
    let h = open(b"uds.bin\0", 1)?;
    let mut buf = [0_u8; crate::uds::PROVISION_LEN];
    let block = [h, buf.as_mut_ptr() as u32, buf.len() as u32];
    if semihost(SYS_READ, block.as_ptr() as usize) != 0 {
        return None;
    }
    crate::uds::Provision::parse(&buf)
}

/// SysTick's clock under QEMU's mps2 boards (SYSCLK, 25 MHz: QEMU's
/// `hw/arm/mps2.c`).
#[cfg(feature = "uds")]
const SYSTICK_HZ: u64 = 25_000_000;

/// The CMSDK APB UART0 of mps2-an386 (QEMU's first `-serial`).
#[cfg(feature = "uds")]
const UART0: usize = 0x4000_4000;

/// The diagnostic mode's serial line and clock.
#[cfg(feature = "uds")]
struct Uart {
    last_cvr: u32,
    ticks: u64,
}

#[cfg(feature = "uds")]
impl Uart {
    const DATA: *mut u32 = UART0 as *mut u32;
    const STATE: *mut u32 = (UART0 + 0x4) as *mut u32;
    const CTRL: *mut u32 = (UART0 + 0x8) as *mut u32;
    const BAUDDIV: *mut u32 = (UART0 + 0x10) as *mut u32;

    /// Enables the UART (transmit and receive) and a free-running SysTick.
    fn new() -> Self {
        // SAFETY: the UART's and SysTick's architected registers; this
        // program is their only user.
        unsafe {
            // The CMSDK UART needs a divider of at least 16.
            core::ptr::write_volatile(Self::BAUDDIV, 16);
            core::ptr::write_volatile(Self::CTRL, 0b11);
            core::ptr::write_volatile(SYST_CSR, 0);
            core::ptr::write_volatile(SYST_RVR, SYST_MAX);
            core::ptr::write_volatile(SYST_CVR, 0);
            core::ptr::write_volatile(SYST_CSR, 0b101);
        }
        Self { last_cvr: SYST_MAX, ticks: 0 }
    }

    /// Adds the SysTick ticks since the last call (called far more often
    /// than the 24-bit counter wraps, 0.67 s).
    fn tick(&mut self) {
        // SAFETY: as in `new`.
        let cvr = unsafe { core::ptr::read_volatile(SYST_CVR) };
        self.ticks += u64::from(self.last_cvr.wrapping_sub(cvr) & SYST_MAX);
        self.last_cvr = cvr;
    }
}

#[cfg(feature = "uds")]
impl crate::uds::Serial for Uart {
    fn read(&mut self) -> Option<u8> {
        loop {
            self.tick();
            // SAFETY: as in `new`; bit 1 of STATE: a received byte waits.
            unsafe {
                if core::ptr::read_volatile(Self::STATE) & 0b10 != 0 {
                    return Some(core::ptr::read_volatile(Self::DATA) as u8);
                }
            }
        }
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            // SAFETY: as in `new`; bit 0 of STATE: the transmit buffer is full.
            unsafe {
                while core::ptr::read_volatile(Self::STATE) & 0b01 != 0 {}
                core::ptr::write_volatile(Self::DATA, u32::from(b));
            }
        }
    }
    fn now_us(&mut self) -> u64 {
        self.tick();
        self.ticks * 1_000_000 / SYSTICK_HZ
    }
}

/// SysTick as a 24-bit up-counter.
#[cfg(feature = "uds")]
fn systick() -> u32 {
    // SAFETY: reads SysTick's current value.
    SYST_MAX.wrapping_sub(unsafe { core::ptr::read_volatile(SYST_CVR) })
}

/// The weight partition as the two slots and the boot record's two units
/// (layout: src/uds.rs). QEMU's board maps the region as RAM, so writes go
/// straight to it where a real part would drive its flash controller; each
/// write is also made to the partition's file over semihosting
/// (`weights.bin`, which QEMU's loader placed there), so the emulated part's
/// flash keeps it across a power cycle, as a part's flash would.
#[cfg(feature = "uds")]
struct FlashSlots {
    /// The partition file's semihosting handle (none: writes stay in RAM).
    file: Option<u32>,
}

#[cfg(feature = "uds")]
impl FlashSlots {
    fn open() -> Self {
        // "r+b": read and write, not truncated.
        Self { file: open(b"weights.bin\0", 3) }
    }

    fn at(offset: usize) -> *mut u8 {
        (core::ptr::addr_of!(__weights_start) as usize + offset) as *mut u8
    }

    /// Writes `data` at `offset` of the partition, then to its file.
    fn program(&self, offset: usize, data: impl Iterator<Item = u8>, len: usize) -> Result<(), StoreError> {
        if offset.checked_add(len).is_none_or(|end| end > crate::uds::PARTITION_BYTES) {
            return Err(StoreError);
        }
        let p = Self::at(offset);
        for (i, b) in data.take(len).enumerate() {
            // SAFETY: offset + i < PARTITION_BYTES, checked above; no
            // reference covers the partition while the server writes.
            unsafe { core::ptr::write_volatile(p.add(i), b) };
        }
        let Some(h) = self.file else { return Ok(()) };
        let seek = [h, offset as u32];
        let write = [h, p as u32, len as u32];
        // SYS_SEEK returns 0, SYS_WRITE the bytes not written.
        if semihost(SYS_SEEK, seek.as_ptr() as usize) != 0 || semihost(SYS_WRITE, write.as_ptr() as usize) != 0 {
            return Err(StoreError);
        }
        Ok(())
    }
}

#[cfg(feature = "uds")]
impl SlotStore for FlashSlots {
    fn capacity(&self) -> usize {
        crate::uds::SLOT_BYTES
    }
    fn erase(&mut self, slot: Slot) -> Result<(), StoreError> {
        self.program(crate::uds::slot_offset(slot), core::iter::repeat(0xFF), crate::uds::SLOT_BYTES)
    }
    fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), StoreError> {
        if offset.checked_add(data.len()).is_none_or(|end| end > crate::uds::SLOT_BYTES) {
            return Err(StoreError);
        }
        self.program(crate::uds::slot_offset(slot) + offset, data.iter().copied(), data.len())
    }
    fn read(&self, slot: Slot) -> &[u8] {
        // SAFETY: the slot's SLOT_BYTES of the weight partition; the server
        // reads them only between its writes.
        unsafe { core::slice::from_raw_parts(Self::at(crate::uds::slot_offset(slot)), crate::uds::SLOT_BYTES) }
    }
}

#[cfg(feature = "uds")]
impl RecordStore for FlashSlots {
    fn read_copy(&self, copy: RecordCopy) -> &[u8] {
        // SAFETY: the copy's unit of the weight partition, read between writes.
        unsafe { core::slice::from_raw_parts(Self::at(crate::uds::record_offset(copy)), RECORD_LEN) }
    }
    fn write_copy(&mut self, copy: RecordCopy, record: &[u8; RECORD_LEN]) -> Result<(), StoreError> {
        // The unit erased, then the record programmed into its start.
        let bytes = record.iter().copied().chain(core::iter::repeat(0xFF));
        self.program(crate::uds::record_offset(copy), bytes, crate::uds::RECORD_UNIT)
    }
}

/// The diagnostic mode, then the test vectors on the slot that drives.
#[cfg(feature = "uds")]
fn diagnostic(
    io: &mut Semihosting,
    provision: crate::uds::Provision,
    scratch: &mut Scratch<{ run::SCRATCH }>,
    input: &mut [f32],
) -> i32 {
    io.print("ecu: diagnostic mode: slcan on UART0, requests 0x7E0, responses 0x7E8\n");
    let mut uart = Uart::new();
    let store = FlashSlots::open();
    let choice = crate::uds::boot(&store, &provision, |args| run::say(io, args));
    let active = choice.drive.map_or(Slot::A, |r| r.slot);
    let (served, slots) = crate::uds::serve(&mut uart, store, provision, active, systick);
    if cfg!(not(feature = "deploy")) {
        let mut line = [0_u8; 64];
        let free = core::ptr::addr_of!(_stack_start) as usize - core::ptr::addr_of!(__sheap) as usize;
        io.print(run::stack_line(stack_high_water(), free, &mut line));
    }
    let blob = match (served.activated_len, choice.blob(&slots)) {
        (Some(len), _) => slots.read(served.active).get(..len),
        (None, Some(b)) => Some(b),
        (None, None) => {
            // SAFETY: as for the partition in `main`.
            let partition = unsafe {
                core::slice::from_raw_parts(
                    core::ptr::addr_of!(__weights_start),
                    core::ptr::addr_of!(__weights_length) as usize,
                )
            };
            run::partition_blob(io, partition)
        }
    };
    run::say(
        io,
        format_args!(
            "ecu: uds: {} frames, {} negative, {} transport errors, {} bad lines, {}; slot {:?} drives; check {} ticks{}",
            served.frames,
            served.negative,
            served.transport_errors,
            served.bad_lines,
            if served.reset { "reset" } else { "line closed" },
            served.active,
            served.check_ticks,
            if served.record_failed { "; the boot record was not written" } else { "" }
        ),
    );
    match blob {
        Some(b) => run::run_blob(io, b, scratch, input),
        None => 2,
    }
}
