//! What a log holds: frames per interface and id, time span, rates, gaps,
//! error frames, what the logger lost (`hugdrl log info`).

use crate::candump::{CanId, LogFrame, Record};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Silences on an interface longer than this are listed as gaps, by default.
pub const DEFAULT_GAP_MS: f64 = 100.0;

/// Gaps a summary lists (the longest); the rest are counted.
pub const MAX_GAPS_LISTED: usize = 20;

/// One id on one interface.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct IdStats {
    /// Frames.
    pub frames: u64,
    /// First and last time, ns.
    pub first_ns: u128,
    /// Last time, ns.
    pub last_ns: u128,
    /// Longest time between two of its frames, ns, and when it ended.
    pub max_gap_ns: u128,
    /// When the longest gap ended, ns.
    pub max_gap_at_ns: u128,
    /// Shortest and longest payload.
    pub min_len: usize,
    /// Longest payload.
    pub max_len: usize,
}

/// What kind of frame an id row counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Kind {
    /// Classic data or remote.
    Classic,
    /// CAN FD.
    Fd,
    /// CAN XL (by priority).
    Xl,
}

/// A silence on an interface.
#[derive(Clone, Debug, PartialEq)]
pub struct Gap {
    /// The interface.
    pub interface: String,
    /// Last frame before it, ns.
    pub from_ns: u128,
    /// First frame after it, ns.
    pub to_ns: u128,
}

/// A whole log's summary, built a frame at a time.
#[derive(Clone, Debug)]
pub struct Summary {
    /// Silences longer than this are gaps, ns.
    pub gap_ns: u128,
    /// Frames.
    pub frames: u64,
    /// Per (interface, kind, id).
    pub ids: BTreeMap<(String, Kind, u32, bool), IdStats>,
    /// Error frames per interface.
    pub error_frames: BTreeMap<String, u64>,
    /// Remote frames.
    pub remote_frames: u64,
    /// Frames earlier than the one before them in the file.
    pub out_of_order: u64,
    /// The longest gaps (at most [`MAX_GAPS_LISTED`]).
    pub gaps: Vec<Gap>,
    /// Gaps in all.
    pub gap_count: u64,
    /// First and last frame time, ns.
    pub span_ns: Option<(u128, u128)>,
    last_ns: Option<u128>,
    last_on: BTreeMap<String, u128>,
}

impl Summary {
    /// An empty summary listing silences over `gap_ms`.
    #[must_use]
    pub fn new(gap_ms: f64) -> Self {
        Self {
            gap_ns: (gap_ms.max(0.0) * 1e6) as u128,
            frames: 0,
            ids: BTreeMap::new(),
            error_frames: BTreeMap::new(),
            remote_frames: 0,
            out_of_order: 0,
            gaps: Vec::new(),
            gap_count: 0,
            span_ns: None,
            last_ns: None,
            last_on: BTreeMap::new(),
        }
    }

    /// Counts one frame.
    pub fn add(&mut self, r: &Record) {
        let t = r.timestamp.as_nanos();
        self.frames += 1;
        if self.last_ns.is_some_and(|l| t < l) {
            self.out_of_order += 1;
        }
        self.last_ns = Some(t);
        self.span_ns = Some(self.span_ns.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
        if let Some(&prev) = self.last_on.get(&r.interface) {
            if t > prev && t - prev > self.gap_ns {
                self.gap_count += 1;
                self.gaps.push(Gap { interface: r.interface.clone(), from_ns: prev, to_ns: t });
                self.gaps.sort_by_key(|g| std::cmp::Reverse(g.to_ns - g.from_ns));
                self.gaps.truncate(MAX_GAPS_LISTED);
            }
        }
        let on = self.last_on.entry(r.interface.clone()).or_insert(t);
        *on = (*on).max(t);
        let (kind, can_id, len) = match &r.frame {
            LogFrame::Data { id, data, .. } => (Kind::Classic, *id, data.len()),
            LogFrame::Remote { id, len, .. } => {
                self.remote_frames += 1;
                (Kind::Classic, *id, usize::from(*len))
            }
            LogFrame::Fd { id, data, .. } => (Kind::Fd, *id, data.len()),
            LogFrame::Xl(x) => (Kind::Xl, CanId::Standard(x.prio), x.data.len()),
            LogFrame::Error { .. } => {
                *self.error_frames.entry(r.interface.clone()).or_default() += 1;
                return;
            }
        };
        let (id, ext) = (can_id.raw(), matches!(can_id, CanId::Extended(_)));
        let s = self.ids.entry((r.interface.clone(), kind, id, ext)).or_insert_with(|| IdStats {
            first_ns: t,
            last_ns: t,
            min_len: len,
            max_len: len,
            ..IdStats::default()
        });
        if s.frames > 0 && t > s.last_ns && t - s.last_ns > s.max_gap_ns {
            s.max_gap_ns = t - s.last_ns;
            s.max_gap_at_ns = t;
        }
        s.frames += 1;
        s.first_ns = s.first_ns.min(t);
        s.last_ns = s.last_ns.max(t);
        s.min_len = s.min_len.min(len);
        s.max_len = s.max_len.max(len);
    }
}

/// `S.ffffff` of a time in ns.
#[must_use]
pub fn seconds(ns: u128) -> String {
    format!("{}.{:06}", ns / 1_000_000_000, ns % 1_000_000_000 / 1000)
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let Some((a, b)) = self.span_ns else { return writeln!(f, "no frames") };
        let span_s = (b - a) as f64 / 1e9;
        let interfaces: std::collections::BTreeSet<&String> = self.ids.keys().map(|k| &k.0).collect();
        writeln!(
            f,
            "{} frames on {} interfaces from {} to {} ({span_s:.3} s)",
            self.frames,
            interfaces.len(),
            seconds(a),
            seconds(b)
        )?;
        let errors: u64 = self.error_frames.values().sum();
        writeln!(
            f,
            "error frames {errors}, remote frames {}, out of time order {}",
            self.remote_frames, self.out_of_order
        )?;
        let mut t = String::new();
        let _ = writeln!(
            t,
            "\n{:<12} {:<5} {:>10} {:>10} {:>10} {:>12} {:>12} {:>9}",
            "interface", "kind", "id", "frames", "rate_hz", "period_ms", "max_gap_ms", "bytes"
        );
        for ((ifc, kind, id, ext), s) in &self.ids {
            let id_text = match (kind, ext) {
                (Kind::Xl, _) => format!("prio {id:03X}"),
                (_, true) => format!("{id:08X}"),
                (_, false) => format!("{id:03X}"),
            };
            let kind = match kind {
                Kind::Classic => "CAN",
                Kind::Fd => "FD",
                Kind::Xl => "XL",
            };
            let dur = (s.last_ns - s.first_ns) as f64 / 1e9;
            let (rate, period) = if s.frames > 1 && dur > 0.0 {
                let p = dur / (s.frames - 1) as f64;
                (format!("{:.2}", 1.0 / p), format!("{:.3}", p * 1e3))
            } else {
                ("-".into(), "-".into())
            };
            let bytes =
                if s.min_len == s.max_len { s.min_len.to_string() } else { format!("{}-{}", s.min_len, s.max_len) };
            let _ = writeln!(
                t,
                "{ifc:<12} {kind:<5} {id_text:>10} {:>10} {rate:>10} {period:>12} {:>12.3} {bytes:>9}",
                s.frames,
                s.max_gap_ns as f64 / 1e6
            );
        }
        write!(f, "{t}")?;
        if self.gap_count > 0 {
            writeln!(
                f,
                "\n{} silences over {:.1} ms on an interface (the longest):",
                self.gap_count,
                self.gap_ns as f64 / 1e6
            )?;
            for g in &self.gaps {
                writeln!(
                    f,
                    "  {}: {:.3} ms from {} to {}",
                    g.interface,
                    (g.to_ns - g.from_ns) as f64 / 1e6,
                    seconds(g.from_ns),
                    seconds(g.to_ns)
                )?;
            }
        }
        Ok(())
    }
}
