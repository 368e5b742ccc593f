//! `hugdrl drive`: a person at the wheel of a live session.
//!
//! The simulator runs in real time at the control rate with the deployed
//! int8 policy, through firmware-core's detector and switch, exactly as
//! `hugdrl session` records it (`hugdrl_session::record_with`): the same
//! `session.log` and `manifest.toml`, so `hugdrl finetune` and
//! `--wheel-log` take a drive unchanged. A local web page
//! (`http://127.0.0.1:PORT`, static HTML and JavaScript in the binary)
//! draws the road from behind the ego at the display's frame rate, the
//! agent's 45×80 semantic image as an inset, who has authority, the
//! agent's and the applied steering, the handwheel, the speed and the
//! episode, and carries the driver's input back:
//!
//! * a USB wheel or a gamepad through the browser's Gamepad API
//!   ([`input::WheelMapping`]: range, dead zone, invert; `/calibrate`);
//! * the keyboard (arrow keys or A/D) through a rate-limited wheel
//!   ([`input::VirtualWheel`]);
//! * or a wheel on CAN through `can-bridge` (`--input can`), the page then
//!   only showing the road.
//!
//! Every page input becomes a handwheel sample every 10 ms that passes a
//! STEERING frame and its E2E check before the detector sees it
//! ([`input::BrowserWheel`]). A page that goes silent (closed, its tab
//! hidden, a lost gamepad) gives no samples: after the switch's 100 ms
//! steering time-out the agent has the vehicle, as on the ECU.

#![deny(unsafe_code)]

pub mod input;
mod server;
pub mod shared;
pub mod view;

use hugdrl_session::{LiveWheel, Manifest, SessionPlan};
use hugdrl_sim::human::{GuidanceMode, HandwheelReading, HumanInput, HumanView};
use input::{BrowserWheel, WheelMapping};
use serde::Serialize;
use shared::{percentile, Shared};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use view::{LiveView, ViewPlan};

/// Where the steering comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DriveInput {
    /// The page: a gamepad or wheel through the Gamepad API, else the keys.
    Browser,
    /// STEERING samples from `can-bridge` on `<prefix>/steering`.
    Can {
        /// The bridge's iceoryx2 service prefix.
        prefix: String,
    },
}

/// A drive's settings.
#[derive(Clone, Debug)]
pub struct DriveConfig {
    /// Session directory (`session.log`, `manifest.toml`, `latency.toml`).
    pub out: PathBuf,
    /// Address of the page (port 0: any free one).
    pub addr: SocketAddr,
    /// Scenario, seed, episodes, control rate.
    pub plan: SessionPlan,
    /// Continuous (every episode guided) or intermittent (30 of 100).
    pub mode: GuidanceMode,
    /// The input.
    pub input: DriveInput,
    /// Gamepad axis to angle.
    pub mapping: WheelMapping,
    /// Countdown before each episode, s.
    pub countdown_s: u32,
}

/// Why a drive failed.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    /// The page's address could not be bound.
    #[error("--port: cannot listen on {addr}: {source} (another program uses it? pick another port, or 0 for any)")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// A setting out of range.
    #[error("{0}")]
    Setting(String),
    /// The web server's runtime.
    #[error("web server: {0}")]
    Server(std::io::Error),
    /// Recording.
    #[error(transparent)]
    Session(#[from] hugdrl_session::SessionError),
    /// Writing `latency.toml`.
    #[error("writing {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// Latency from an input change on the page, ms (`latency.toml`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LatencySummary {
    /// Changes measured.
    pub changes: usize,
    /// To the STEERING sample that carried the change (what reaches the
    /// detector and the switch): median, 99th percentile, maximum.
    pub sample_p50_ms: Option<f64>,
    /// See `sample_p50_ms`.
    pub sample_p99_ms: Option<f64>,
    /// See `sample_p50_ms`.
    pub sample_max_ms: Option<f64>,
    /// To the control step that applied it: median, 99th percentile.
    pub applied_p50_ms: Option<f64>,
    /// See `applied_p50_ms`.
    pub applied_p99_ms: Option<f64>,
    /// One control period, the target for `sample_p99_ms`, ms.
    pub control_period_ms: f64,
}

/// What a drive did.
#[derive(Debug)]
pub struct DriveReport {
    /// The session's manifest.
    pub manifest: Manifest,
    /// Latencies.
    pub latency: LatencySummary,
}

/// A human input paced by the session clock (held while paused, restarted
/// after each countdown).
struct Paced<H> {
    inner: H,
    shared: Arc<Shared>,
}

impl<H: HumanInput> HumanInput for Paced<H> {
    fn begin_episode(&mut self, episode: u64, seed: u64) {
        self.inner.begin_episode(episode, seed);
    }
    fn available(&self) -> bool {
        self.inner.available()
    }
    fn handwheel(&mut self, view: &HumanView<'_>, t_us: u64) -> Option<HandwheelReading> {
        self.shared.wait_until(t_us);
        let r = self.inner.handwheel(view, t_us);
        self.shared.set_wheel(r.map(|r| r.angle_deg));
        r
    }
}

/// The session's settings as the page's first message.
fn hello(cfg: &DriveConfig) -> serde_json::Value {
    serde_json::json!({
        "t": "hello",
        "episodes": cfg.plan.episodes,
        "scenario": cfg.plan.scenario,
        "control_hz": cfg.plan.sim.control_hz,
        "input": match &cfg.input { DriveInput::Browser => "browser", DriveInput::Can { .. } => "can" },
        "mapping": cfg.mapping,
        "key_rate_dps": input::KEY_RATE_DPS,
        "handwheel_range_deg": firmware_core::units::HANDWHEEL_RANGE_DEG,
    })
}

/// Binds the page's address, serves it, and drives the session, calling
/// `ready` with the page's address once it can be opened.
///
/// # Errors
/// The address in use, a bad blob, simulator failures, I/O.
pub fn drive(cfg: &DriveConfig, blob: &[u8], ready: impl FnOnce(SocketAddr)) -> Result<DriveReport, DriveError> {
    cfg.mapping.validate().map_err(DriveError::Setting)?;
    if cfg.plan.episodes == 0 {
        return Err(DriveError::Setting("--episodes 0: a session needs at least one episode".into()));
    }
    let listener =
        std::net::TcpListener::bind(cfg.addr).map_err(|source| DriveError::Bind { addr: cfg.addr, source })?;
    listener.set_nonblocking(true).map_err(DriveError::Server)?;
    let addr = listener.local_addr().map_err(DriveError::Server)?;
    let shared = Arc::new(Shared::new(cfg.mode, cfg.plan.seed));
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .map_err(DriveError::Server)?;
    let app = server::router(Arc::clone(&shared), &hello(cfg));
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = runtime.spawn(async move {
        let listener = tokio::net::TcpListener::from_std(listener)?;
        axum::serve(listener, app)
            .with_graceful_shutdown(async {
                let _ = stop_rx.await;
            })
            .await
    });
    ready(addr);
    let mut view = LiveView::new(
        Arc::clone(&shared),
        ViewPlan { episodes: cfg.plan.episodes, countdown_s: cfg.countdown_s },
        cfg.input == DriveInput::Browser,
    );
    let recorded = match &cfg.input {
        DriveInput::Browser => {
            let wheel = BrowserWheel::new(Arc::clone(&shared), cfg.mapping);
            let m = hugdrl_session::record_with(&cfg.out, blob, wheel, &cfg.plan, Some("browser".into()), &mut view);
            m.map(|mut m| {
                let i = shared.input();
                m.input = Some(match i.kind {
                    shared::InputKind::Keyboard => "browser-keyboard".into(),
                    shared::InputKind::Gamepad => format!("browser-gamepad {:?}", i.device),
                });
                m
            })
        }
        DriveInput::Can { prefix } => {
            let wheel = Paced { inner: LiveWheel::new(prefix)?, shared: Arc::clone(&shared) };
            hugdrl_session::record_with(&cfg.out, blob, wheel, &cfg.plan, Some("can".into()), &mut view)
        }
    };
    shared.broadcast(&serde_json::json!({"t": "status", "state": "done"}));
    let _ = stop_tx.send(());
    let _ = runtime.block_on(server);
    let manifest = recorded?;
    // The input device is known only once the page has driven.
    write_toml(&cfg.out.join("manifest.toml"), &manifest)?;
    let l = shared.latency();
    let latency = LatencySummary {
        changes: l.sample_ms.len(),
        sample_p50_ms: percentile(&l.sample_ms, 50.0),
        sample_p99_ms: percentile(&l.sample_ms, 99.0),
        sample_max_ms: percentile(&l.sample_ms, 100.0),
        applied_p50_ms: percentile(&l.applied_ms, 50.0),
        applied_p99_ms: percentile(&l.applied_ms, 99.0),
        control_period_ms: 1e3 / cfg.plan.sim.control_hz,
    };
    write_toml(&cfg.out.join("latency.toml"), &latency)?;
    Ok(DriveReport { manifest, latency })
}

fn write_toml<T: Serialize>(path: &Path, v: &T) -> Result<(), DriveError> {
    let text =
        toml::to_string(v).map_err(|e| DriveError::Write { path: path.to_path_buf(), message: e.to_string() })?;
    hugdrl_sim::io::write_atomic(path, text.as_bytes())
        .map_err(|e| DriveError::Write { path: path.to_path_buf(), message: e.to_string() })
}
