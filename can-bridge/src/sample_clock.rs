//! The STEERING sample clock of the ECU's sim clock ([`crate::ecu::Clock::Sim`])
//! and of a session's rebuild: each frame's sample index from its 4-bit
//! alive counter, with whole counter wraps (16 or more samples missed)
//! resolved against the sender's schedule.
//!
//! The counter step since the previous frame fixes the index modulo 16;
//! the receive time picks the wrap. A sender puts sample n on the bus no
//! earlier than `origin + n·T`, where the origin is the earliest
//! `rx − n·T` among the last [`ORIGIN_WINDOW`] frames. Frames lost on the bus
//! leave the later frames on that schedule, so their index is the one the
//! schedule allows; a sender that stalls and then sends what it owes in a
//! burst (canplayer, or a simulator host under load) only makes a frame
//! late, and late is never read as lost up to `16 − EARLY_SLACK` periods.
//! Nearest-wrap rounding from the previous frame alone took a stall of 8
//! periods (80 ms of STEERING) for 16 lost samples and shifted every later
//! sample by 160 ms.

/// Frames whose schedule gives the origin. 16 frames (160 ms of STEERING)
/// keep the frames before a stall in view when the next one arrives, and
/// let the origin follow a sender that restarts its schedule after a stall
/// or whose clock runs slow.
pub const ORIGIN_WINDOW: usize = 16;

/// How far a frame may arrive before the origin's schedule, in periods
/// (receive-time jitter, a sender clock running fast): 2 periods keep a
/// frame up to 14 periods late (140 ms of STEERING) from being read as 16
/// lost samples.
pub const EARLY_SLACK: i64 = 2;

/// Counter values of the alive counter (4 bits).
const COUNTER_MODULUS: i64 = 16;

use std::collections::VecDeque;

/// Sample indices from alive-counter steps and receive times.
#[derive(Clone, Debug, Default)]
pub struct SampleClock {
    last: Option<(u8, i64)>,
    /// `rx − index·T` of the last [`ORIGIN_WINDOW`] frames, ns.
    origins: VecDeque<i128>,
}

impl SampleClock {
    /// Sample index of a CRC-good frame with `counter` received at `rx_ns`
    /// (the first frame is index 0), on a schedule of `period_us`.
    pub fn index(&mut self, counter: u8, rx_ns: u64, period_us: u64) -> i64 {
        let period_ns = i128::from(period_us.max(1)) * 1000;
        let rx = i128::from(rx_ns);
        let idx = match (self.last, self.origins.iter().min()) {
            (Some((c, i)), Some(origin)) => {
                // An unchanged counter is a repeat to E2E, which does not
                // pass it on; here it can only be a whole wrap.
                let step = match i64::from(counter.wrapping_sub(c) & 0x0F) {
                    0 => COUNTER_MODULUS,
                    d => d,
                };
                let next = i + step;
                // The latest sample the schedule lets the sender have sent by now.
                let due = i64::try_from((rx - *origin).div_euclid(period_ns)).unwrap_or(i64::MAX);
                let wraps = (due.saturating_add(EARLY_SLACK) - next).div_euclid(COUNTER_MODULUS).max(0);
                next + COUNTER_MODULUS * wraps
            }
            _ => 0,
        };
        self.last = Some((counter, idx));
        if self.origins.len() == ORIGIN_WINDOW {
            self.origins.pop_front();
        }
        self.origins.push_back(rx - i128::from(idx) * period_ns);
        idx
    }
}
