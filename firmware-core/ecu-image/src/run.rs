//! The program both builds run: load, validate, infer over the inputs.

use core::fmt::Write as _;
use firmware_core::policy::{Kernel, Policy, Scratch};

/// Scratch capacity per buffer: the paper CNN's largest activation
/// (40 × 75 × 6 after the first convolution).
pub const SCRATCH: usize = 18_000;
/// Largest input (the 45 × 80 image).
pub const MAX_INPUT: usize = 3_600;
/// The first this many inputs also run the portable kernel, which must agree
/// bit for bit with the default (DSP) one; both are timed (not in the
/// `deploy` build).
pub const KERNEL_CHECK: u32 = 100;

/// Bytes per output record: output_q i32, alpha f32, angle_deg f32, ticks
/// of the default kernel u32, ticks of the portable kernel u32 (0 if not
/// run), all little endian.
pub const RECORD: usize = 20;

/// What the program needs from its platform.
pub trait Io {
    /// Fills `buf` from the inputs; `Ok(false)` at a clean end of input.
    fn read_exact(&mut self, buf: &mut [u8]) -> Result<bool, ()>;
    /// Appends to the outputs.
    fn write(&mut self, buf: &[u8]) -> Result<(), ()>;
    /// Prints a message on the console.
    fn print(&mut self, s: &str);
    /// Restarts the instruction/tick counter.
    fn start_ticks(&mut self);
    /// Ticks since `start_ticks` (0 where there is no counter).
    fn ticks(&mut self) -> u32;
}

/// A fixed-capacity text buffer for console lines.
struct Line {
    buf: [u8; 160],
    len: usize,
}

impl core::fmt::Write for Line {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        for &b in s.as_bytes() {
            if let Some(slot) = self.buf.get_mut(self.len) {
                *slot = b;
                self.len = self.len.saturating_add(1);
            }
        }
        Ok(())
    }
}

/// Prints a console line; the `deploy` build prints nothing (its size is
/// what a production image's inference costs in flash, without
/// `core::fmt`).
#[cfg(feature = "deploy")]
pub(crate) fn say(_io: &mut impl Io, _args: core::fmt::Arguments<'_>) {}

#[cfg(not(feature = "deploy"))]
pub(crate) fn say(io: &mut impl Io, args: core::fmt::Arguments<'_>) {
    let mut l = Line { buf: [0; 160], len: 0 };
    let _ = l.write_fmt(args);
    let _ = l.write_str("\n");
    io.print(core::str::from_utf8(l.buf.get(..l.len).unwrap_or(&[])).unwrap_or("?\n"));
}

/// "ecu: calibration: N ticks for 200000 instructions" into `buf`.
#[cfg(target_os = "none")]
pub fn calibration_line(ticks: u32, buf: &mut [u8; 64]) -> &str {
    let mut l = Line { buf: [0; 160], len: 0 };
    let _ = writeln!(l, "ecu: calibration: {ticks} ticks for 200000 instructions");
    let n = l.len.min(buf.len());
    buf[..n].copy_from_slice(&l.buf[..n]);
    core::str::from_utf8(&buf[..n]).unwrap_or("ecu: calibration\n")
}

/// "ecu: stack high-water mark N bytes of M" into `buf`.
#[cfg(target_os = "none")]
pub fn stack_line(used: usize, free: usize, buf: &mut [u8; 64]) -> &str {
    let mut l = Line { buf: [0; 160], len: 0 };
    let _ = writeln!(l, "ecu: stack high-water mark {used} bytes of {free}");
    let n = l.len.min(buf.len());
    buf[..n].copy_from_slice(&l.buf[..n]);
    core::str::from_utf8(&buf[..n]).unwrap_or("ecu: stack\n")
}

/// The blob in a weight partition (u32 LE length, then the blob).
pub fn partition_blob<'a>(io: &mut impl Io, partition: &'a [u8]) -> Option<&'a [u8]> {
    let len = partition.get(..4).map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
    let blob = partition.get(4..4 + len);
    if blob.is_none() {
        say(
            io,
            format_args!("ecu: weight partition holds {} bytes, header says {len}", partition.len().saturating_sub(4)),
        );
    }
    blob
}

/// Runs every input in the inputs through the policy in `partition`
/// (u32 LE length, then the blob); returns the exit status.
pub fn run(io: &mut impl Io, partition: &[u8], scratch: &mut Scratch<SCRATCH>, input: &mut [f32]) -> i32 {
    match partition_blob(io, partition) {
        Some(blob) => run_blob(io, blob, scratch, input),
        None => 2,
    }
}

/// Runs every input through the policy of `blob`; returns the exit status.
pub fn run_blob(io: &mut impl Io, blob: &[u8], scratch: &mut Scratch<SCRATCH>, input: &mut [f32]) -> i32 {
    let policy = match Policy::<SCRATCH>::from_bytes(blob) {
        Ok(p) => p,
        Err(e) => {
            say(io, format_args!("ecu: {e}"));
            return 2;
        }
    };
    let n = policy.input_len();
    say(
        io,
        format_args!(
            "ecu: policy {:?} crc {:08x}, {} inputs, {} MACs",
            policy.kind(),
            policy.blob_crc(),
            n,
            policy.macs()
        ),
    );
    let Some(x) = input.get_mut(..n) else {
        say(io, format_args!("ecu: input of {n} values exceeds {MAX_INPUT}"));
        return 3;
    };
    // A dense network's weights are extended into the scratch's unused part
    // once, here (the prepared plan); the `deploy` build is the paper CNN's
    // production image, which the prepared plan does not take, so it leaves
    // that code out. Beside CMSIS-NN the image runs the blocked plan, which
    // like CMSIS-NN's kernels reads the int8 weights where they are (the
    // prepared plan's figure is the plain image's).
    #[cfg(not(any(feature = "deploy", feature = "cmsis-nn")))]
    let mut prep = {
        io.start_ticks();
        let p = policy.prepare(scratch);
        let t = io.ticks();
        say(
            io,
            format_args!("ecu: prepared plan {}, {t} ticks to prepare", if p.is_prepared() { "yes" } else { "no" }),
        );
        p
    };
    // The peer, on the same inputs (`ecu-bench --against cmsis-nn`).
    #[cfg(all(feature = "cmsis-nn", target_os = "none"))]
    let mut cmsis_words = [0_i32; crate::cmsis::PARAM_WORDS];
    #[cfg(all(feature = "cmsis-nn", target_os = "none"))]
    let mut peer = Peer::new(io, policy, &mut cmsis_words);
    let mut raw = [0_u8; 4 * 64];
    let mut count = 0_u32;
    let mut min_t = u32::MAX;
    let mut max_t = 0_u32;
    let mut sum_t = 0_u64;
    loop {
        // Read one input in 64-value chunks.
        let mut filled = 0;
        while filled < n {
            let take = (n - filled).min(64);
            match io.read_exact(&mut raw[..4 * take]) {
                Ok(true) => {}
                Ok(false) if filled == 0 => {
                    #[cfg(all(feature = "cmsis-nn", target_os = "none"))]
                    if let Some(p) = &peer {
                        p.report(io, count);
                    }
                    say(
                        io,
                        format_args!(
                            "ecu: {count} decisions; ticks per decision min {min_t} mean {} max {max_t}",
                            sum_t.checked_div(u64::from(count)).unwrap_or(0)
                        ),
                    );
                    return 0;
                }
                _ => {
                    say(io, format_args!("ecu: inputs end inside input {count}"));
                    return 4;
                }
            }
            for (v, b) in x[filled..filled + take].iter_mut().zip(raw.chunks_exact(4)) {
                *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
            filled += take;
        }
        io.start_ticks();
        #[cfg(not(any(feature = "deploy", feature = "cmsis-nn")))]
        let decided = prep.infer_with(x, Kernel::DEFAULT);
        #[cfg(any(feature = "deploy", feature = "cmsis-nn"))]
        let decided = policy.infer_with(x, scratch, Kernel::DEFAULT);
        let r = match decided {
            Ok(r) => r,
            Err(e) => {
                say(io, format_args!("ecu: input {count}: {e}"));
                return 3;
            }
        };
        let t = io.ticks();
        let mut t_portable = 0_u32;
        if cfg!(not(feature = "deploy")) && count < KERNEL_CHECK && Kernel::DEFAULT != Kernel::Portable {
            io.start_ticks();
            #[cfg(not(any(feature = "deploy", feature = "cmsis-nn")))]
            let p = prep.infer_with(x, Kernel::Portable);
            #[cfg(any(feature = "deploy", feature = "cmsis-nn"))]
            let p = policy.infer_with(x, scratch, Kernel::Portable);
            t_portable = io.ticks();
            if p != Ok(r) {
                say(io, format_args!("ecu: input {count}: DSP and portable kernels differ"));
                return 5;
            }
        }
        #[cfg(all(feature = "cmsis-nn", target_os = "none"))]
        if let Some(p) = &mut peer {
            if !p.decide(io, x, scratch, r.output_q, count) {
                return 6;
            }
        }
        min_t = min_t.min(t);
        max_t = max_t.max(t);
        sum_t += u64::from(t);
        let mut rec = [0_u8; RECORD];
        rec[0..4].copy_from_slice(&r.output_q.to_le_bytes());
        rec[4..8].copy_from_slice(&r.alpha.to_le_bytes());
        rec[8..12].copy_from_slice(&r.angle_deg.to_le_bytes());
        rec[12..16].copy_from_slice(&t.to_le_bytes());
        rec[16..20].copy_from_slice(&t_portable.to_le_bytes());
        if io.write(&rec).is_err() {
            say(io, format_args!("ecu: cannot write outputs"));
            return 4;
        }
        count += 1;
    }
}

/// CMSIS-NN beside firmware-core: its plan, and its ticks summed per layer
/// and per decision.
#[cfg(all(feature = "cmsis-nn", target_os = "none"))]
struct Peer<'a, 'w> {
    plan: crate::cmsis::Plan<'a, 'w, SCRATCH>,
    layer_ticks: [u64; crate::cmsis::MAX_LAYERS],
    /// firmware-core's blocked-plan kernels per layer.
    our_layer_ticks: [u64; crate::cmsis::MAX_LAYERS],
    sum: u64,
    min: u32,
    max: u32,
}

#[cfg(all(feature = "cmsis-nn", target_os = "none"))]
impl<'a, 'w> Peer<'a, 'w> {
    fn new(
        io: &mut impl Io,
        policy: Policy<'a, SCRATCH>,
        words: &'w mut [i32; crate::cmsis::PARAM_WORDS],
    ) -> Option<Self> {
        let plan = crate::cmsis::Plan::new(policy, words);
        if plan.is_none() {
            say(io, format_args!("ecu: cmsis-nn: cannot lay this network out for CMSIS-NN"));
        }
        let plan = plan?;
        let zero = [0; crate::cmsis::MAX_LAYERS];
        Some(Self { plan, layer_ticks: zero, our_layer_ticks: zero, sum: 0, min: u32::MAX, max: 0 })
    }

    /// CMSIS-NN's decision for `x`, which must equal firmware-core's
    /// `output_q`; false (and the reason printed) otherwise.
    fn decide(
        &mut self,
        io: &mut impl Io,
        x: &[f32],
        scratch: &mut Scratch<SCRATCH>,
        output_q: i32,
        count: u32,
    ) -> bool {
        let mut ticks = [0_u32; crate::cmsis::MAX_LAYERS];
        let Some((q, total)) = self.plan.run(io, x, scratch, &mut ticks) else {
            say(io, format_args!("ecu: cmsis-nn: input {count}: a kernel failed"));
            return false;
        };
        if q != output_q {
            say(io, format_args!("ecu: cmsis-nn: input {count}: output {q}, firmware-core's {output_q}"));
            return false;
        }
        for (s, t) in self.layer_ticks.iter_mut().zip(ticks) {
            *s += u64::from(t);
        }
        let mut ours = [0_u32; crate::cmsis::MAX_LAYERS];
        if self.plan.run_ours(io, x, scratch, &mut ours) != Some(output_q) {
            say(io, format_args!("ecu: cmsis-nn: input {count}: the blocked kernels layer by layer decide otherwise"));
            return false;
        }
        for (s, t) in self.our_layer_ticks.iter_mut().zip(ours) {
            *s += u64::from(t);
        }
        self.sum += u64::from(total);
        self.min = self.min.min(total);
        self.max = self.max.max(total);
        true
    }

    fn report(&self, io: &mut impl Io, count: u32) {
        let n = u64::from(count.max(1));
        say(
            io,
            format_args!(
                "ecu: cmsis-nn: {count} decisions equal; ticks per decision min {} mean {} max {}",
                self.min,
                self.sum / n,
                self.max
            ),
        );
        say(io, format_args!("ecu: cmsis-nn: convolution buffer {} bytes", self.plan.buffer_bytes));
        for (k, (s, o)) in self.layer_ticks.iter().zip(&self.our_layer_ticks).take(self.plan.layers()).enumerate() {
            say(io, format_args!("ecu: cmsis-nn: layer {k} mean {} ticks, firmware-core's {}", s / n, o / n));
        }
    }
}
