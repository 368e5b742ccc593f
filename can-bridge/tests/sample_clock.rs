//! The sim clock's sample indices: lost frames against a late sender.

use can_bridge::sample_clock::{SampleClock, EARLY_SLACK};

const T_US: u64 = 10_000;
const T_NS: u64 = T_US * 1000;
const EPOCH_NS: u64 = 1_700_000_000_000_000_000;

/// Indices the clock gives frames `(sample, rx_ns)` (the counter is the
/// sample's low 4 bits).
fn indices(frames: &[(i64, u64)]) -> Vec<i64> {
    let mut c = SampleClock::default();
    frames.iter().map(|&(n, rx)| c.index((n & 0x0F) as u8, rx, T_US)).collect()
}

/// Samples `from..to` on schedule.
fn on_time(from: i64, to: i64) -> Vec<(i64, u64)> {
    (from..to).map(|n| (n, EPOCH_NS + n as u64 * T_NS)).collect()
}

#[test]
fn frames_on_schedule_count_one_by_one() {
    let f = on_time(0, 100);
    assert_eq!(indices(&f), (0..100).collect::<Vec<_>>());
}

#[test]
fn lost_frames_are_counted_across_whole_counter_wraps() {
    for lost in [1, 5, 15, 16, 17, 20, 31, 32, 100] {
        let mut f = on_time(0, 30);
        f.extend(on_time(30 + lost, 60 + lost));
        let want: Vec<i64> = f.iter().map(|(n, _)| *n).collect();
        assert_eq!(indices(&f), want, "{lost} frames lost");
    }
}

#[test]
fn a_stalled_sender_that_catches_up_is_late_not_lost() {
    // The sender stops for `stall` periods, then sends what it owes at once
    // (canplayer does) and is back on schedule.
    for stall in [1, 8, 9, 12, 16 - EARLY_SLACK - 1] {
        let mut f = on_time(0, 30);
        let resume = EPOCH_NS + (30 + stall as u64) * T_NS;
        f.extend((30..30 + stall).map(|n| (n, resume + (n - 30) as u64 * 1000)));
        f.extend(on_time(30 + stall, 80));
        let want: Vec<i64> = f.iter().map(|(n, _)| *n).collect();
        assert_eq!(indices(&f), want, "a stall of {stall} periods");
    }
}

#[test]
fn a_sender_that_restarts_its_schedule_after_stalls_stays_counted() {
    // Each stall of 10 periods shifts the sender's schedule for good; five of
    // them add up to 500 ms, far beyond one counter wrap.
    let mut f = Vec::new();
    let mut shift = 0;
    for k in 0..5 {
        let lo = k * 40;
        f.extend((lo..lo + 40).map(|n| (n, EPOCH_NS + (n as u64 + shift) * T_NS)));
        shift += 10;
    }
    let want: Vec<i64> = f.iter().map(|(n, _)| *n).collect();
    assert_eq!(indices(&f), want);
}

#[test]
fn early_frames_within_the_slack_keep_their_wrap() {
    // 20 frames lost, and the next one arrives up to EARLY_SLACK periods
    // before its schedule (a sender clock running fast).
    for early_ns in [1, T_NS, EARLY_SLACK as u64 * T_NS] {
        let mut f = on_time(0, 30);
        f.push((50, EPOCH_NS + 50 * T_NS - early_ns));
        assert_eq!(indices(&f).last(), Some(&50), "{early_ns} ns early");
    }
}
