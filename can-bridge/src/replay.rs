//! Replay of a candump log with its timing, like can-utils' `canplayer`:
//! interface mapping (`vcan0=can1`), a speed factor, onto CAN interfaces or
//! into shared memory.

use crate::port::from_log_frame;
use crate::shm::RawFrame;
use can_log::candump::{OnError, Reader, Record};
use std::collections::HashMap;
use std::io::BufRead;
use std::time::{Duration, Instant};

/// Replay settings.
#[derive(Clone, Debug)]
pub struct ReplayConfig {
    /// Log interface → output name; unmapped interfaces keep their name.
    /// With `only_mapped`, frames of unmapped interfaces are skipped.
    pub map: HashMap<String, String>,
    /// Only replay mapped interfaces.
    pub only_mapped: bool,
    /// Speed factor: 2.0 replays twice as fast; 0 sends without delays.
    pub speed: f64,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self { map: HashMap::new(), only_mapped: false, speed: 1.0 }
    }
}

/// Parses `from=to` mappings.
///
/// # Errors
/// A mapping without `=`.
pub fn parse_map(items: &[String]) -> anyhow::Result<HashMap<String, String>> {
    items
        .iter()
        .map(|m| {
            m.split_once('=')
                .map(|(a, b)| (a.to_owned(), b.to_owned()))
                .ok_or_else(|| anyhow::anyhow!("interface mapping {m:?} is not FROM=TO"))
        })
        .collect()
}

/// What a replay did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplayStats {
    /// Frames sent.
    pub sent: u64,
    /// Frames skipped (unmapped interface).
    pub skipped: u64,
    /// Frames the sink refused.
    pub failed: u64,
    /// CAN XL frames, not sent (a classic or FD socket cannot carry them).
    pub xl_skipped: u64,
    /// Frames the log itself says were lost (its DROPCOUNT notices).
    pub log_dropped: u64,
    /// Largest lateness behind the log's schedule, µs.
    pub max_late_us: u64,
}

/// Replays `log` into `sink(interface, frame)` with the log's timing. The
/// sink gives `Ok(true)` for a frame sent, `Ok(false)` for one refused
/// (counted in [`ReplayStats::failed`]: a full queue, a bus that is down),
/// and an error where no later frame can go either (an interface that does
/// not exist): the replay stops there.
///
/// # Errors
/// A line of the log cannot be read, or the sink's error (with the line).
pub fn replay<R: BufRead>(
    log: R,
    cfg: &ReplayConfig,
    mut sink: impl FnMut(&str, &RawFrame) -> anyhow::Result<bool>,
) -> anyhow::Result<ReplayStats> {
    let mut stats = ReplayStats::default();
    let start = Instant::now();
    let mut t0: Option<u128> = None;
    let mut reader = Reader::new(log, OnError::Fail);
    for rec in reader.by_ref() {
        let (line, rec): (usize, Record) = rec?;
        let iface = match cfg.map.get(&rec.interface) {
            Some(to) => to.clone(),
            None if cfg.only_mapped => {
                stats.skipped += 1;
                continue;
            }
            None => rec.interface.clone(),
        };
        let t = rec.timestamp.as_nanos();
        let base = *t0.get_or_insert(t);
        if cfg.speed > 0.0 {
            let due = Duration::from_nanos((t.saturating_sub(base) as f64 / cfg.speed) as u64);
            let now = start.elapsed();
            if due > now {
                std::thread::sleep(due - now);
            } else {
                stats.max_late_us = stats.max_late_us.max(u64::try_from((now - due).as_micros()).unwrap_or(u64::MAX));
            }
        }
        let Some(raw) = from_log_frame(&rec.frame) else {
            stats.xl_skipped += 1;
            continue;
        };
        if sink(&iface, &raw).map_err(|e| anyhow::anyhow!("line {line}: {e}"))? {
            stats.sent += 1;
        } else {
            stats.failed += 1;
        }
    }
    stats.log_dropped = reader.dropped_frames();
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_log_timing_and_maps_interfaces() {
        let log = "(100.000000) vcan0 0C1#0011\n(100.050000) vcan1 1A0#22\n(100.100000) vcan0 0C1#33\n";
        let cfg = ReplayConfig { map: parse_map(&["vcan0=can9".into()]).expect("map"), only_mapped: true, speed: 2.0 };
        let start = Instant::now();
        let mut got = Vec::new();
        let stats = replay(log.as_bytes(), &cfg, |i, f| {
            got.push((i.to_owned(), f.can_id, start.elapsed()));
            Ok(true)
        })
        .expect("replays");
        assert_eq!(stats.sent, 2);
        assert_eq!(stats.skipped, 1);
        assert_eq!(got[0].0, "can9");
        // 100 ms of log at speed 2 is 50 ms.
        assert!(got[1].2 >= Duration::from_millis(49), "{:?}", got[1].2);
        let bad = "(1.000000) vcan0 0C1#00\nnot a line\n";
        let e = replay(bad.as_bytes(), &ReplayConfig { speed: 0.0, ..ReplayConfig::default() }, |_, _| Ok(true))
            .expect_err("bad line");
        assert!(e.to_string().contains("line 2"), "{e}");
        // A sink that cannot go on stops the replay at the frame's line.
        let mut calls = 0;
        let e = replay(log.as_bytes(), &ReplayConfig { speed: 0.0, ..ReplayConfig::default() }, |i, _| {
            calls += 1;
            if i == "vcan1" {
                anyhow::bail!("no such interface {i}")
            }
            Ok(true)
        })
        .expect_err("a missing interface");
        assert_eq!(e.to_string(), "line 2: no such interface vcan1");
        assert_eq!(calls, 2, "nothing after the failing frame");
    }
}
