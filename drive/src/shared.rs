//! What the drive loop (a real-time thread) and the web server share: the
//! page's input, the run state (start, pause, stop), the session clock, the
//! latency figures, and the channel of messages to every page.

use hugdrl_sim::human::{GuidanceMode, SimulatedParticipant};
use serde::Serialize;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Which of the page's inputs drives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputKind {
    /// The arrow keys (or A/D) through [`crate::input::VirtualWheel`].
    #[default]
    Keyboard,
    /// A Gamepad API axis (a USB wheel or a gamepad).
    Gamepad,
}

/// The page's newest input.
#[derive(Clone, Debug, Default)]
pub struct InputState {
    /// A driving page is connected.
    pub connected: bool,
    /// When its last message arrived.
    pub received: Option<Instant>,
    /// Which input it reports.
    pub kind: InputKind,
    /// Keys held.
    pub left: bool,
    /// See `left`.
    pub right: bool,
    /// The gamepad axis, −1 (left) to 1.
    pub axis: f32,
    /// The gamepad's id (the Gamepad API's), for the manifest.
    pub device: String,
    /// Sequence number of the page's last input change.
    pub seq: u64,
    /// When the page saw that change, ms since the Unix epoch (its clock).
    pub sent_ms: f64,
}

/// Run state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunState {
    /// The driver pressed Start.
    pub started: bool,
    /// Paused since.
    pub paused_at: Option<Instant>,
    /// The driver asked to end the session after this episode.
    pub stop: bool,
}

/// Latencies from an input change on the page, ms.
#[derive(Clone, Debug, Default)]
pub struct Latency {
    /// To the STEERING sample that carried it.
    pub sample_ms: Vec<f64>,
    /// To the control step whose switch used it.
    pub applied_ms: Vec<f64>,
    pending: Vec<f64>,
}

/// The shared state.
#[derive(Debug)]
pub struct Shared {
    input: Mutex<InputState>,
    run: Mutex<RunState>,
    changed: Condvar,
    clock: Mutex<Instant>,
    /// [`epoch_ms`] when the clock last restarted: earlier input changes
    /// are not latencies (made while no episode ran).
    clock_epoch_ms: Mutex<f64>,
    latency: Mutex<Latency>,
    wheel: Mutex<Option<f32>>,
    /// Messages to every connected page (JSON text).
    pub to_pages: tokio::sync::broadcast::Sender<Arc<str>>,
    /// The connection that drives, if any.
    pub driver: Mutex<Option<u64>>,
    mode: GuidanceMode,
    mode_seed: u64,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Wall-clock time, ms since the Unix epoch (the page's clock on this machine).
#[must_use]
pub fn epoch_ms() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64() * 1e3)
}

impl Shared {
    /// Fresh state for a session in `mode` (intermittent's guided episodes
    /// drawn from `mode_seed`).
    #[must_use]
    pub fn new(mode: GuidanceMode, mode_seed: u64) -> Self {
        Self {
            input: Mutex::default(),
            run: Mutex::default(),
            changed: Condvar::new(),
            clock: Mutex::new(Instant::now()),
            clock_epoch_ms: Mutex::new(epoch_ms()),
            latency: Mutex::default(),
            wheel: Mutex::default(),
            to_pages: tokio::sync::broadcast::channel(256).0,
            driver: Mutex::default(),
            mode,
            mode_seed,
        }
    }

    /// The guidance mode.
    #[must_use]
    pub fn mode(&self) -> GuidanceMode {
        self.mode
    }

    /// Whether the driver guides episode `episode` (intermittent mode: 30 of
    /// every 100, as the simulated participants).
    #[must_use]
    pub fn guided(&self, episode: u64) -> bool {
        SimulatedParticipant::active_in(self.mode, self.mode_seed, episode)
    }

    /// A copy of the input.
    #[must_use]
    pub fn input(&self) -> InputState {
        lock(&self.input).clone()
    }

    /// Changes the input.
    pub fn with_input(&self, f: impl FnOnce(&mut InputState)) {
        f(&mut lock(&self.input));
    }

    /// A copy of the run state.
    #[must_use]
    pub fn run(&self) -> RunState {
        *lock(&self.run)
    }

    /// Changes the run state and wakes whoever waits on it.
    pub fn with_run(&self, f: impl FnOnce(&mut RunState)) {
        let mut r = lock(&self.run);
        let was_paused = r.paused_at;
        f(&mut r);
        if let (Some(at), None) = (was_paused, r.paused_at) {
            // Resumed: the session clock skips the pause, and changes made
            // during it are not latencies.
            *lock(&self.clock) += at.elapsed();
            *lock(&self.clock_epoch_ms) = epoch_ms();
        }
        self.changed.notify_all();
    }

    /// Waits until `ready` holds for the run state, or `timeout` passes;
    /// gives the state then.
    pub fn wait_run(&self, timeout: Duration, ready: impl Fn(&RunState) -> bool) -> RunState {
        let g = lock(&self.run);
        let (g, _) = self
            .changed
            .wait_timeout_while(g, timeout, |r| !ready(r))
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        *g
    }

    /// Simulated t = 0 is now.
    pub fn restart_clock(&self) {
        *lock(&self.clock) = Instant::now();
        *lock(&self.clock_epoch_ms) = epoch_ms();
    }

    /// Waits until the wall clock reaches simulated time `t_us` (held while
    /// paused).
    pub fn wait_until(&self, t_us: u64) {
        loop {
            if self.run().paused_at.is_some() {
                self.wait_run(Duration::from_millis(50), |r| r.paused_at.is_none());
                continue;
            }
            let due = *lock(&self.clock) + Duration::from_micros(t_us);
            let now = Instant::now();
            if now >= due {
                return;
            }
            // In slices, so that a pause takes effect within one.
            std::thread::sleep((due - now).min(Duration::from_millis(20)));
        }
    }

    /// The wheel's last sample (`None`: no sample, the input was stale).
    pub fn set_wheel(&self, angle_deg: Option<f32>) {
        *lock(&self.wheel) = angle_deg;
    }

    /// See [`Self::set_wheel`].
    #[must_use]
    pub fn wheel(&self) -> Option<f32> {
        *lock(&self.wheel)
    }

    /// A STEERING sample carried the page's input change made at `sent_ms`
    /// (changes from before the episode's start are left out).
    pub fn latency_sampled(&self, sent_ms: f64) {
        let since = *lock(&self.clock_epoch_ms);
        let mut l = lock(&self.latency);
        let now = epoch_ms();
        if sent_ms >= since && now >= sent_ms {
            l.sample_ms.push(now - sent_ms);
            l.pending.push(sent_ms);
        }
    }

    /// A control step's switch ran: every sampled change since the last is applied.
    pub fn latency_applied(&self) {
        let mut l = lock(&self.latency);
        let now = epoch_ms();
        let pending = std::mem::take(&mut l.pending);
        l.applied_ms.extend(pending.into_iter().map(|s| now - s));
    }

    /// A copy of the latencies.
    #[must_use]
    pub fn latency(&self) -> Latency {
        let l = lock(&self.latency);
        Latency { sample_ms: l.sample_ms.clone(), applied_ms: l.applied_ms.clone(), pending: Vec::new() }
    }

    /// Sends `msg` (JSON) to every page; none listening is fine.
    pub fn broadcast(&self, msg: &serde_json::Value) {
        let _ = self.to_pages.send(Arc::from(msg.to_string()));
    }
}

/// Percentile `p` (0–100) of `v` by the nearest rank; `None` for none.
#[must_use]
pub fn percentile(v: &[f64], p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * s.len() as f64).ceil().max(1.0) as usize;
    s.get(rank.min(s.len()) - 1).copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_the_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 99.0), Some(99.0));
        assert_eq!(percentile(&v, 50.0), Some(50.0));
        assert_eq!(percentile(&v, 100.0), Some(100.0));
        assert_eq!(percentile(&[3.0], 99.0), Some(3.0));
        assert_eq!(percentile(&[], 99.0), None);
    }

    #[test]
    fn a_pause_is_left_out_of_the_session_clock() {
        let s = Shared::new(GuidanceMode::Continuous, 1);
        let t0 = Instant::now();
        s.restart_clock();
        s.with_run(|r| r.paused_at = Some(Instant::now()));
        std::thread::sleep(Duration::from_millis(100));
        s.with_run(|r| r.paused_at = None);
        // 50 ms of simulated time after a 100 ms pause: due 150 ms after t0,
        // not at once.
        s.wait_until(50_000);
        assert!(t0.elapsed() >= Duration::from_millis(150), "{:?}", t0.elapsed());
    }
}
