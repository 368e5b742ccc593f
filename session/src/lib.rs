//! Driving sessions recorded as CAN logs, for fine-tuning (`hugdrl session`).
//!
//! A session runs the simulator with a deployed int8 policy and a human input
//! through the same chain as the ECU (firmware-core's detector and switch)
//! and records every frame the bus would carry:
//!
//! * STEERING (0x0C1) for every handwheel reading (100 Hz), the E2E counter
//!   counting sample periods, plus one sync frame 10 ms before the first;
//! * OBSERVATION (0x3A0) for every control step, at its start;
//! * GUIDANCE (0x1A0) for every control step at its decision time, with the
//!   applied angle, the agent's angle and the flag I.
//!
//! All values go through the frame codecs before the simulator uses them
//! (observation Q7.8, angles 0.1°), so the log is a complete record: the
//! simulator can be replayed from it exactly. The directory holds
//! `session.log` (`candump -L` format) and `manifest.toml`:
//!
//! ```toml
//! format = "hugdrl-session/1"
//! scenario = 0
//! control_hz = 20.0
//! steering_period_us = 10000
//! interface = "vcan0"
//! policy_id = 1234            # the blob's weights id (POLICY_STATUS.WeightsId)
//! policy_crc = 305419896      # the blob's CRC-32
//! policy_algorithm = "HugDrl" # the blob's provenance
//! detector = "paper"          # DetectorConfig::PAPER, SwitchConfig::PAPER
//! [frames]
//! steering = 0x0C1            # ids as decimal integers in the file
//! guidance = 0x1A0
//! observation = 0x3A0
//! [[episodes]]
//! index = 0
//! seed = 99
//! start_us = 1700000000000000 # log time of simulated t = 0 of this episode
//! steps = 312
//! outcome = "Success"
//! reward = 187.2
//! human = true                # a human took part
//! state_hashes = ["9ae16a3b2f90404f", ...] # FNV-1a 64 of each step's f32 observation
//! ```
//!
//! Time mapping: in episode e, OBSERVATION k is logged at
//! `start_us + k·T`, GUIDANCE k at `start_us + (k+1)·T` (T = 10⁶/control_hz
//! µs) and the handwheel reading taken at simulated time t at `start_us + t`.
//! The GUIDANCE `ControlStep` field is k mod 256.

#![deny(unsafe_code)]

pub mod error;
#[cfg(feature = "finetune")]
pub mod finetune;
#[cfg(feature = "finetune")]
pub mod online;
mod record;
pub mod steering;

use can_log::candump::{format_record, CanId, LogFrame, Record, Timestamp};
pub use error::{Result, SessionError};
use firmware_core::authority::{Faults, SwitchOutput};
use firmware_core::e2e::Protector;
use firmware_core::units::{alpha_from_angle_deg, angle_deg_from_alpha};
use firmware_core::wire::guidance::GuidanceRepr;
use firmware_core::wire::observation::{Observation, ObservationRepr};
use firmware_core::wire::steering::{Steering, SteeringRepr};
use firmware_core::wire::{ClassicFrame, EncodeError, GUIDANCE, OBSERVATION, STEERING};
use hugdrl_sim::human::{HandwheelReading, HumanInput, HumanView};
use hugdrl_sim::{Env, SimConfig, OBS_DIM, OBS_LAYOUT_ID};
pub use record::{record, record_with, Between, Observer, RecordedStep, SessionPlan, StepView};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
pub use steering::SteeringSource;

/// Manifest format tag.
pub const FORMAT: &str = "hugdrl-session/1";
/// Log time of the first episode's t = 0, µs (2023-11-14, any fixed epoch).
pub const EPOCH_US: u64 = 1_700_000_000_000_000;
/// Log time between episode starts, µs (longer than any episode).
pub const EPISODE_SPACING_US: u64 = 1_000_000_000;
/// int8 scratch capacity (the paper's CNN fits).
pub const SCRATCH: usize = 18_000;

/// Frame ids of a session.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameIds {
    /// STEERING.
    pub steering: u16,
    /// GUIDANCE.
    pub guidance: u16,
    /// OBSERVATION.
    pub observation: u16,
}

impl Default for FrameIds {
    fn default() -> Self {
        Self { steering: STEERING.id, guidance: GUIDANCE.id, observation: OBSERVATION.id }
    }
}

/// One recorded episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeManifest {
    /// Episode index within the session.
    pub index: u64,
    /// Simulator spawn seed.
    pub seed: u64,
    /// Log time of simulated t = 0, µs.
    pub start_us: u64,
    /// Control steps.
    pub steps: u32,
    /// How it ended.
    pub outcome: String,
    /// Episodic reward (the simulator's).
    pub reward: f64,
    /// Whether a human took part.
    pub human: bool,
    /// FNV-1a 64 of each step's observation (f32 little-endian bytes, after
    /// the OBSERVATION codec), 16 hex digits each.
    #[serde(deserialize_with = "state_hashes")]
    pub state_hashes: Vec<String>,
    /// The weights id that drove the episode where it is not the session's
    /// `policy_id` (new weights flashed between episodes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_id: Option<u32>,
}

impl EpisodeManifest {
    /// The weights id that drove the episode.
    #[must_use]
    pub fn weights_id(&self, session: &Manifest) -> u32 {
        self.policy_id.unwrap_or(session.policy_id)
    }
}

/// `state_hashes`: each 16 hex digits, refused while parsing (with the
/// line) rather than found unequal to every rebuilt state.
fn state_hashes<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Vec<String>, D::Error> {
    let v = Vec::<String>::deserialize(d)?;
    if let Some((k, h)) = v.iter().enumerate().find(|(_, h)| h.len() != 16 || u64::from_str_radix(h, 16).is_err()) {
        return Err(serde::de::Error::custom(format!(
            "state_hashes[{k}] = {h:?}: expected 16 hex digits (FNV-1a 64 of the step's observation)"
        )));
    }
    Ok(v)
}

/// `control_hz`: a rate the simulator steps at (a whole number of physics
/// steps per control step: 100, 50, 25, 20, 10 … Hz).
fn control_hz<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    let hz = f64::deserialize(d)?;
    SimConfig { control_hz: hz, ..SimConfig::default() }
        .substeps()
        .map_err(|e| serde::de::Error::custom(format!("control_hz = {hz}: {e}")))?;
    Ok(hz)
}

/// Shortest and longest STEERING period a session takes, µs: the bridge's
/// `period_ms` range (1 ms to `can_bridge::config::PERIOD_MAX_MS`).
pub const STEERING_PERIOD_US: std::ops::RangeInclusive<u64> = 1_000..=can_bridge::config::PERIOD_MAX_MS as u64 * 1_000;

fn steering_period_us<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<u64, D::Error> {
    let us = u64::deserialize(d)?;
    if !STEERING_PERIOD_US.contains(&us) {
        return Err(serde::de::Error::custom(format!(
            "steering_period_us = {us}: expected {} to {} µs",
            STEERING_PERIOD_US.start(),
            STEERING_PERIOD_US.end()
        )));
    }
    Ok(us)
}

/// `manifest.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: String,
    /// Built-in scenario.
    pub scenario: usize,
    /// Control rate, Hz.
    #[serde(deserialize_with = "control_hz")]
    pub control_hz: f64,
    /// STEERING period, µs.
    #[serde(deserialize_with = "steering_period_us")]
    pub steering_period_us: u64,
    /// Interface name in the log.
    pub interface: String,
    /// The policy blob's weights id.
    pub policy_id: u32,
    /// The policy blob's CRC-32.
    pub policy_crc: u32,
    /// The policy's training algorithm (blob provenance).
    pub policy_algorithm: String,
    /// Detector and switch configuration name (`paper`).
    pub detector: String,
    /// Frame ids.
    pub frames: FrameIds,
    /// How STEERING samples are timed when the log is read back.
    #[serde(default)]
    pub steering_clock: SteeringClock,
    /// The input device a live session was driven with (`hugdrl drive`:
    /// `browser-keyboard`, `browser-gamepad "<id>"`, `can`); absent for a
    /// simulated participant or a replayed log.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<String>,
    /// Episodes.
    pub episodes: Vec<EpisodeManifest>,
}

/// How STEERING samples are placed in simulated time when a log is read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SteeringClock {
    /// Log time minus the episode's `start_us` (a session written by
    /// `hugdrl session`, whose log times are simulated times).
    #[default]
    LogTime,
    /// The ECU's sample clock (`can_bridge::ecu::SampleClock`): the first
    /// usable frame of the episode is t = 0, later ones counter steps × the
    /// period later (a log recorded on a bus in real time, e.g. by the
    /// bridge in the HIL suite).
    Counter,
}

impl Manifest {
    /// Control period, µs.
    #[must_use]
    pub fn period_us(&self) -> u64 {
        (1e6 / self.control_hz).round() as u64
    }

    /// Reads `manifest.toml`; errors name the file and line.
    ///
    /// # Errors
    /// I/O, syntax, or an unknown format.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| SessionError::Io {
            what: "reading",
            path: path.to_path_buf(),
            source,
        })?;
        let m: Self = toml::from_str(&text).map_err(|e| SessionError::Manifest {
            path: path.to_path_buf(),
            line: e.span().map_or(0, |s| text[..s.start.min(text.len())].matches('\n').count() + 1),
            message: e.message().to_string(),
        })?;
        if m.format != FORMAT {
            return Err(SessionError::Format { path: path.to_path_buf(), found: m.format, expected: FORMAT });
        }
        Ok(m)
    }
}

/// FNV-1a 64 of an observation's f32 bytes.
#[must_use]
pub fn state_hash(v: &[f32]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for x in v {
        for b in x.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

/// The handwheel sensor's range, ° (the STEERING signal's, docs/frames.md).
const STEERING_RANGE_DEG: f32 = 780.0;

/// The angle as a STEERING frame carries it (0.1°, saturated to the
/// sensor's ±780°); `None` for a non-finite reading, which no frame carries.
#[must_use]
pub fn wire_angle(angle_deg: f32) -> Option<f32> {
    let angle_deg = angle_deg.clamp(-STEERING_RANGE_DEG, STEERING_RANGE_DEG);
    let repr = SteeringRepr { angle_deg, rate_dps: 0.0, angle_valid: true, rate_valid: false };
    repr.quantized().ok().map(|r| r.angle_deg)
}

/// The agent's α as the GUIDANCE `AgentAngle` carries it (0.1°).
///
/// # Errors
/// An α that is not finite or outside [0, 1].
pub fn wire_alpha(alpha: f32) -> Result<f32, EncodeError> {
    let repr = GuidanceRepr {
        applied_angle_deg: 0.0,
        agent_angle_deg: angle_deg_from_alpha(alpha),
        intervention: false,
        authority: firmware_core::authority::Authority::Agent,
        transferring: false,
        faults: Faults::NONE,
        step: 0,
    };
    Ok(alpha_from_angle_deg(repr.quantized()?.agent_angle_deg))
}

/// The compact observation of `env` at step `k` as OBSERVATION carries it.
///
/// # Errors
/// A feature outside the frame's range.
pub fn wire_observation(env: &Env, k: u32) -> Result<ObservationRepr> {
    let mut v = [0.0_f32; OBS_DIM];
    env.observe_vector(&mut v);
    let mut o = ObservationRepr::new(OBS_LAYOUT_ID, k, &v)?;
    o.episode_start = k == 0;
    let mut buf = [0_u8; 64];
    o.emit(&mut Observation::new_unchecked(&mut buf[..]))?;
    Ok(ObservationRepr::parse(&Observation::new_unchecked(&buf[..]))?)
}

/// The GUIDANCE content of a switch output, as the frame carries it, and the
/// applied α the simulator uses.
///
/// # Errors
/// An angle the frame cannot carry (not finite, beyond ±135°).
pub fn wire_guidance(out: &SwitchOutput, step: u8) -> Result<(f64, GuidanceRepr), EncodeError> {
    let parsed = GuidanceRepr::from_output(out, Faults::NONE, step).quantized()?;
    Ok((f64::from(alpha_from_angle_deg(parsed.applied_angle_deg)), parsed))
}

/// A human input whose readings pass through the STEERING codec (0.1°) and
/// are kept with their times.
#[derive(Debug)]
pub struct Recorded<H> {
    inner: H,
    /// (simulated time µs, angle °) of every reading this episode.
    pub log: Vec<(u64, f32)>,
}

impl<H> Recorded<H> {
    /// Wraps `inner`.
    pub fn new(inner: H) -> Self {
        Self { inner, log: Vec::new() }
    }

    /// The wrapped input.
    pub fn inner(&self) -> &H {
        &self.inner
    }
}

impl<H: HumanInput> HumanInput for Recorded<H> {
    fn begin_episode(&mut self, episode: u64, seed: u64) {
        self.inner.begin_episode(episode, seed);
        self.log.clear();
    }
    fn available(&self) -> bool {
        self.inner.available()
    }
    fn handwheel(&mut self, view: &HumanView<'_>, t_us: u64) -> Option<HandwheelReading> {
        let r = self.inner.handwheel(view, t_us)?;
        let angle_deg = wire_angle(r.angle_deg)?;
        self.log.push((t_us, angle_deg));
        Some(HandwheelReading { angle_deg })
    }
}

/// Readings replayed at their simulated times (a session's STEERING frames).
#[derive(Clone, Debug, Default)]
pub struct Replayed {
    /// (simulated time µs, angle °), sorted by time.
    pub log: Vec<(u64, f32)>,
    /// Whether this episode had a human.
    pub present: bool,
}

impl HumanInput for Replayed {
    fn begin_episode(&mut self, _: u64, _: u64) {}
    fn available(&self) -> bool {
        self.present
    }
    fn handwheel(&mut self, _: &HumanView<'_>, t_us: u64) -> Option<HandwheelReading> {
        let i = self.log.binary_search_by_key(&t_us, |s| s.0).ok()?;
        self.log.get(i).map(|s| HandwheelReading { angle_deg: s.1 })
    }
}

/// A live handwheel: STEERING samples published by `can-bridge` on
/// `<prefix>/steering` (a real wheel on a CAN bus). The session then runs in
/// real time: each reading waits until the wall clock reaches its simulated
/// time, then takes the newest sample that passed E2E and whose angle the
/// sensor vouches for (none yet: no reading, as with a silent sensor).
pub struct LiveWheel {
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    sub: iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, can_bridge::shm::SteeringSample, ()>,
    start: std::time::Instant,
    latest: Option<f32>,
    /// Samples taken, and samples refused (E2E or validity).
    pub counts: (u64, u64),
    /// `counts.0` when the episode began.
    taken_before: u64,
}

impl std::fmt::Debug for LiveWheel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveWheel").field("latest", &self.latest).field("counts", &self.counts).finish()
    }
}

impl LiveWheel {
    /// Subscribes to `<prefix>/steering`.
    ///
    /// # Errors
    /// iceoryx2 failures.
    pub fn new(prefix: &str) -> Result<Self> {
        let name = can_bridge::shm::Names { prefix: prefix.into() }.of(can_bridge::shm::service::STEERING);
        let shm = |e: anyhow::Error| SessionError::Shm { service: name.clone(), message: format!("{e:#}") };
        let node = can_bridge::shm::node("hugdrl-session").map_err(shm)?;
        let sub = can_bridge::shm::subscriber::<can_bridge::shm::SteeringSample>(&node, &name).map_err(shm)?;
        Ok(Self { _node: node, sub, start: std::time::Instant::now(), latest: None, counts: (0, 0), taken_before: 0 })
    }
}

impl HumanInput for LiveWheel {
    fn begin_episode(&mut self, _: u64, _: u64) {
        self.start = std::time::Instant::now();
        self.latest = None;
        self.taken_before = self.counts.0;
    }
    /// A human took part in this episode if the bridge delivered a sample
    /// in it (none running: nobody steered, whatever the manifest would say).
    fn available(&self) -> bool {
        self.counts.0 > self.taken_before
    }
    fn handwheel(&mut self, _: &HumanView<'_>, t_us: u64) -> Option<HandwheelReading> {
        let due = self.start + std::time::Duration::from_micros(t_us);
        if let Some(wait) = due.checked_duration_since(std::time::Instant::now()) {
            std::thread::sleep(wait);
        }
        while let Ok(Some(s)) = self.sub.receive() {
            let v = *s.payload();
            let ok = v.e2e == can_bridge::shm::e2e_code::OK || v.e2e == can_bridge::shm::e2e_code::OK_SOME_LOST;
            if ok && v.angle_valid != 0 && v.angle_deg.is_finite() {
                self.latest = Some(v.angle_deg);
                self.counts.0 += 1;
            } else {
                self.counts.1 += 1;
            }
        }
        self.latest.map(|angle_deg| HandwheelReading { angle_deg })
    }
}

/// A log record's time stamp to the nearest µs (a BLF writer that keeps
/// time in floating-point seconds, as python-can's does, puts a frame of a
/// whole µs some ns either side of it).
#[must_use]
pub fn record_us(r: &Record) -> u64 {
    r.timestamp.secs.saturating_mul(1_000_000) + u64::from((r.timestamp.nanos + 500) / 1000)
}

/// An E2E receiver for frames read from a log: one that heard nothing for
/// its message's time-out re-initialises (a new episode, a pause in the
/// recording), so the next frame starts a new sequence instead of counting
/// as repeated or jumped.
#[derive(Debug)]
pub struct LogReceiver {
    rx: firmware_core::e2e::Receiver,
    timeout_us: u64,
    last_us: Option<u64>,
}

impl LogReceiver {
    /// A receiver for `spec`'s frames.
    #[must_use]
    pub fn new(spec: &firmware_core::wire::MessageSpec) -> Self {
        Self {
            rx: firmware_core::e2e::Receiver::new(spec.receiver_config()),
            timeout_us: u64::from(spec.timeout_cycles) * u64::from(spec.period_us),
            last_us: None,
        }
    }

    /// Checks the frame `data` logged at `t_us` (frames in time order).
    pub fn check(&mut self, t_us: u64, data: &[u8]) -> firmware_core::e2e::E2eStatus {
        if self.last_us.is_some_and(|l| t_us.saturating_sub(l) > self.timeout_us) {
            self.rx.reset();
        }
        self.last_us = Some(t_us);
        self.rx.check(Some(data))
    }
}

/// A handwheel replayed from a CAN log (candump, ASC, BLF): the STEERING
/// frames of a recorded wheel (a rig, a car, an earlier session), decoded and
/// E2E-checked as a receiver on the bus would (a receiver that heard nothing
/// for its time-out starts a new sequence), or a signal of the car's DBC
/// ([`steering::SignalSteering`]), then held sample by sample like
/// [`LiveWheel`], but at simulated time: the session does not wait.
///
/// * From a **session directory** (`session.log` + `manifest.toml`) each
///   episode starts at its recorded start time and has a human when the
///   recorded one had: with the same policy, scenario and seed the session
///   is re-driven exactly.
/// * From a **plain candump file** the log is one stream: episode 0 starts at
///   the first STEERING frame that passed E2E, each later episode one
///   control period after the previous one stopped, and an episode has a
///   human while the log has samples left.
#[derive(Clone, Debug)]
pub struct LoggedWheel {
    /// (log time µs, angle °) of the samples that passed E2E and validity.
    samples: Vec<(u64, f32)>,
    /// Recorded episodes: (start µs, had a human).
    episodes: Option<Vec<(u64, bool)>>,
    /// The last sample of each episode cut at the log's silences.
    ends: Vec<u64>,
    /// What was opened.
    path: PathBuf,
    until_us: u64,
    period_us: u64,
    offset_us: u64,
    last_t_us: u64,
    cursor: usize,
    latest: Option<f32>,
    present: bool,
    /// STEERING frames used, and refused (E2E, validity or decoding).
    pub counts: (u64, u64),
}

impl LoggedWheel {
    /// Reads `path`: a session directory or a log file (candump, ASC,
    /// BLF). `steering_id` is the STEERING frame's id (a session's manifest
    /// overrides it); `control_hz` spaces a plain log's episodes.
    ///
    /// # Errors
    /// Unreadable files, or a log without one usable STEERING frame.
    pub fn open(path: &Path, steering_id: u16, control_hz: f64) -> Result<Self> {
        Self::open_with(path, &SteeringSource::Frames, steering_id, control_hz)
    }

    /// [`LoggedWheel::open`] with the angle from `source`: the STEERING
    /// frames, or a signal of the car's DBC.
    ///
    /// # Errors
    /// Unreadable files, or a log without one usable sample.
    pub fn open_with(path: &Path, source: &SteeringSource, steering_id: u16, control_hz: f64) -> Result<Self> {
        let (log, manifest) = if path.is_dir() {
            (path.join("session.log"), Some(Manifest::load(&path.join("manifest.toml"))?))
        } else {
            (path.to_path_buf(), None)
        };
        let id = manifest.as_ref().map_or(steering_id, |m| m.frames.steering);
        let read = steering::read_log(&log)?;
        let (samples, counts) = match source {
            SteeringSource::Frames => steering_samples(&read.records, id),
            SteeringSource::Signal(s) => {
                let (samples, n) = s.samples(&read.records);
                (samples, (n.used, n.refused + n.repeated))
            }
        };
        if samples.is_empty() {
            let what = match source {
                SteeringSource::Frames => format!("no STEERING frame (id 0x{id:03X}) passed the E2E check"),
                SteeringSource::Signal(s) => format!("no frame of {} gave {}", s.angle.message, s.angle.name),
            };
            return Err(SessionError::Content { path: log, message: format!("{what} ({} refused)", counts.1) });
        }
        let episodes = manifest.map(|m| m.episodes.iter().map(|e| (e.start_us, e.human)).collect());
        Ok(Self {
            samples,
            episodes,
            ends: Vec::new(),
            path: path.to_path_buf(),
            until_us: u64::MAX,
            period_us: (1e6 / control_hz).round() as u64,
            offset_us: 0,
            last_t_us: 0,
            cursor: 0,
            latest: None,
            present: false,
            counts,
        })
    }
}

/// `(log time µs, angle °)` of the STEERING frames with `id` that pass
/// E2E and validity, and (used, refused) counts.
fn steering_samples(records: &[Record], id: u16) -> (Vec<(u64, f32)>, (u64, u64)) {
    let mut rx = LogReceiver::new(&STEERING);
    let (mut samples, mut counts) = (Vec::new(), (0_u64, 0_u64));
    for r in records {
        let LogFrame::Data { id: CanId::Standard(i), data, .. } = &r.frame else { continue };
        if *i != id {
            continue;
        }
        let reading = rx
            .check(record_us(r), data)
            .is_usable()
            .then(|| Steering::new_checked(&data[..]).ok().and_then(|v| SteeringRepr::parse(&v).ok()))
            .flatten()
            .filter(|s| s.angle_valid && s.angle_deg.is_finite());
        match reading {
            Some(s) => {
                samples.push((record_us(r), s.angle_deg));
                counts.0 += 1;
            }
            None => counts.1 += 1,
        }
    }
    (samples, counts)
}

impl LoggedWheel {
    /// Cuts a plain log into episodes at its silences: each stretch of
    /// samples no more than `gap_us` apart is one episode with a human,
    /// starting at its first sample; past its last the reading is held, as a
    /// wheel let go. Returns the number of episodes.
    ///
    /// # Errors
    /// A session directory, whose episodes are its manifest's.
    pub fn cut_at_gaps(&mut self, gap_us: u64) -> Result<usize> {
        if self.episodes.is_some() {
            return Err(SessionError::Content {
                path: self.path.clone(),
                message: "a session directory's episodes are its manifest's: cut a plain log".into(),
            });
        }
        let (mut starts, mut ends) = (Vec::new(), Vec::new());
        for (i, &(t, _)) in self.samples.iter().enumerate() {
            if i == 0 || t - self.samples[i - 1].0 > gap_us {
                if i > 0 {
                    ends.push(self.samples[i - 1].0);
                }
                starts.push((t, true));
            }
        }
        ends.extend(self.samples.last().map(|s| s.0));
        let n = starts.len();
        (self.episodes, self.ends) = (Some(starts), ends);
        Ok(n)
    }
}

impl HumanInput for LoggedWheel {
    fn begin_episode(&mut self, episode: u64, _: u64) {
        let first = self.samples.first().map_or(0, |s| s.0);
        (self.offset_us, self.present) = match &self.episodes {
            Some(eps) => usize::try_from(episode).ok().and_then(|e| eps.get(e)).copied().unwrap_or((u64::MAX, false)),
            None if episode == 0 => (first, true),
            None => {
                let next = self.offset_us.saturating_add(self.last_t_us).saturating_add(self.period_us);
                (next, self.samples.last().is_some_and(|s| s.0 >= next))
            }
        };
        self.until_us = usize::try_from(episode).ok().and_then(|e| self.ends.get(e)).copied().unwrap_or(u64::MAX);
        self.cursor = self.samples.partition_point(|s| s.0 < self.offset_us);
        self.latest = None;
        self.last_t_us = 0;
    }
    fn available(&self) -> bool {
        self.present
    }
    fn handwheel(&mut self, _: &HumanView<'_>, t_us: u64) -> Option<HandwheelReading> {
        self.last_t_us = t_us;
        let now = self.offset_us.saturating_add(t_us);
        while let Some(&(t, a)) = self.samples.get(self.cursor) {
            if t > now || t > self.until_us {
                break;
            }
            self.latest = Some(a);
            self.cursor += 1;
        }
        self.latest.map(|angle_deg| HandwheelReading { angle_deg })
    }
}

fn ts(us: u64) -> Timestamp {
    Timestamp::from_micros(us)
}

/// Appends one `candump -L` line for `frame` on `iface` at log time `us` (µs).
pub fn write_line(out: &mut String, iface: &str, us: u64, frame: LogFrame) {
    let rec = Record { timestamp: ts(us), interface: iface.into(), frame, direction: None };
    let _ = writeln!(out, "{}", format_record(&rec));
}

/// STEERING frames of handwheel readings `(simulated time µs, angle °)`
/// for an episode whose t = 0 is log time `start_us`: a sync frame one
/// period before the first reading (the E2E `Initial` frame a receiver does
/// not use), then one frame per reading, the alive counter counting sample
/// periods (a missing reading shows as a counter step).
///
/// # Errors
/// An angle outside the frame's range.
pub fn steering_frames(
    readings: &[(u64, f32)],
    start_us: u64,
    id: u16,
    prot: &mut Protector,
) -> Result<Vec<(u64, LogFrame)>> {
    let sp = u64::from(STEERING.period_us);
    let mut out = Vec::with_capacity(readings.len() + 1);
    let Some(&(t0, a0)) = readings.first() else { return Ok(out) };
    // (log time, counter index, angle): the sync frame is index t0/sp.
    let mut all = vec![((start_us + t0).saturating_sub(sp), t0 / sp, a0)];
    all.extend(readings.iter().map(|&(t, a)| (start_us + t, t / sp + 1, a)));
    for (at, idx, angle) in all {
        prot.set_next_counter((idx % 16) as u8);
        let repr = SteeringRepr { angle_deg: angle, rate_dps: 0.0, angle_valid: true, rate_valid: false };
        let f: ClassicFrame = repr.to_frame(prot)?;
        out.push((at, LogFrame::Data { id: CanId::Standard(id), data: f.payload().to_vec(), len8_dlc: None }));
    }
    Ok(out)
}
