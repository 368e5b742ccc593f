//! Recording a session: the drive loop, its frames, and the files it writes
//! after every episode (an interrupted session keeps its finished episodes).

use crate::{
    state_hash, steering_frames, wire_alpha, wire_guidance, wire_observation, write_line, EpisodeManifest, FrameIds,
    Manifest, Recorded, Result, SessionError, SteeringClock, EPISODE_SPACING_US, EPOCH_US, FORMAT, SCRATCH,
};
use can_log::candump::{CanId, LogFrame};
use firmware_core::authority::SwitchOutput;
use firmware_core::e2e::Protector;
use firmware_core::policy::{Policy, Scratch};
use firmware_core::wire::guidance::GuidanceRepr;
use firmware_core::wire::{ClassicFrame, FdFrame, FdFrameBuf, GUIDANCE, OBSERVATION, STEERING};
use firmware_core::{DetectorConfig, SwitchConfig};
use hugdrl_sim::guided::GuidedEnv;
use hugdrl_sim::human::HumanInput;
use hugdrl_sim::scenario::Scenario;
use hugdrl_sim::{Env, SimConfig, OBS_DIM};
use std::path::Path;

/// What one recorded session step was (for tests and reports).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordedStep {
    /// I.
    pub intervention: bool,
    /// Applied α.
    pub applied_alpha: f64,
    /// Reward.
    pub reward: f64,
}

/// What a session drives.
#[derive(Clone, Copy, Debug)]
pub struct SessionPlan {
    /// Built-in scenario.
    pub scenario: usize,
    /// Seed of the episodes' spawns.
    pub seed: u64,
    /// Episodes.
    pub episodes: u64,
    /// Simulator settings (control rate, reward).
    pub sim: SimConfig,
    /// Steps after which an episode is stopped.
    pub max_steps: u32,
}

/// One control step as an observer sees it, after the simulator stepped.
#[derive(Debug)]
pub struct StepView<'a> {
    /// Episode index.
    pub episode: u64,
    /// Control step within the episode (0-based).
    pub step: u32,
    /// The simulator after the step.
    pub env: &'a Env,
    /// The switch's output at this step.
    pub output: &'a SwitchOutput,
    /// The GUIDANCE frame's content (angles as the frame carries them).
    pub guidance: &'a GuidanceRepr,
    /// The step's reward.
    pub reward: f64,
    /// Whether the episode ended here.
    pub done: bool,
}

/// Hooks into a recording (a live view; the default does nothing).
pub trait Observer {
    /// Before episode `episode` (its spawn drawn, the simulator reset):
    /// `false` ends the session before it.
    fn episode_start(&mut self, _episode: u64, _env: &Env) -> bool {
        true
    }
    /// After each control step.
    fn step(&mut self, _view: &StepView<'_>) {}
    /// After each episode, once its frames are in the files.
    fn episode_end(&mut self, _episode: &EpisodeManifest) {}
    /// After each episode (`last`: the session's final one): what happens
    /// on the bus before the next one starts.
    ///
    /// # Errors
    /// Whatever the observer's work between episodes fails with; the
    /// session stops with it, its finished episodes written.
    fn between_episodes(&mut self, _ended: &EpisodeManifest, _last: bool) -> Result<Between> {
        Ok(Between::default())
    }
}

/// What happens on the bus between two episodes.
#[derive(Debug, Default)]
pub struct Between {
    /// Frames to log after the episode's last GUIDANCE, each with its time
    /// after it, µs (in order, within the episodes' spacing).
    pub frames: Vec<(u64, LogFrame)>,
    /// The blob the ECU activated at the boundary: it drives from the next
    /// episode on.
    pub policy: Option<Vec<u8>>,
}

/// The observer that does nothing.
#[derive(Debug, Default)]
pub struct Unobserved;
impl Observer for Unobserved {}

/// Records the plan's episodes of `blob` driving with `human` into `dir`.
///
/// # Errors
/// Invalid blob, simulator failure, I/O.
pub fn record<H: HumanInput>(dir: &Path, blob: &[u8], human: H, plan: &SessionPlan) -> Result<Manifest> {
    record_with(dir, blob, human, plan, None, &mut Unobserved)
}

/// [`record`] with an observer, and `input` (the input device, for the
/// manifest). `session.log` and `manifest.toml` are rewritten after every
/// episode, so a session that stops early keeps what it drove.
///
/// # Errors
/// Invalid blob, simulator failure, I/O.
pub fn record_with<H: HumanInput>(
    dir: &Path,
    blob: &[u8],
    human: H,
    plan: &SessionPlan,
    input: Option<String>,
    observer: &mut dyn Observer,
) -> Result<Manifest> {
    let SessionPlan { scenario, seed, episodes, sim, max_steps } = *plan;
    let compact = |p: &Policy<'_, SCRATCH>| {
        if p.input_len() == OBS_DIM {
            Ok(())
        } else {
            Err(SessionError::NotCompact { found: p.input_len(), expected: OBS_DIM })
        }
    };
    let policy = Policy::<'_, SCRATCH>::from_bytes(blob)?;
    compact(&policy)?;
    let mut scratch = Box::new(Scratch::new());
    let env = Env::new(Scenario::built_in(scenario)?, sim)?;
    let period_us = (1e6 / sim.control_hz).round() as u64;
    let mut guided = GuidedEnv::new(env, Recorded::new(human), DetectorConfig::PAPER, SwitchConfig::PAPER)?;
    let iface = "vcan0";
    let ids = FrameIds::default();
    let mut log = String::new();
    let (mut p_steer, mut p_obs, mut p_guid) =
        (Protector::new(STEERING.data_ids), Protector::new(OBSERVATION.data_ids), Protector::new(GUIDANCE.data_ids));
    let mut manifest = Manifest {
        format: FORMAT.into(),
        scenario,
        control_hz: sim.control_hz,
        steering_period_us: u64::from(STEERING.period_us),
        interface: iface.into(),
        policy_id: policy.provenance().weights_id,
        policy_crc: policy.blob_crc(),
        policy_algorithm: policy.provenance().algorithm.to_owned(),
        detector: "paper".into(),
        frames: ids,
        steering_clock: SteeringClock::LogTime,
        input,
        episodes: Vec::new(),
    };
    std::fs::create_dir_all(dir).map_err(|source| SessionError::Io {
        what: "creating",
        path: dir.to_path_buf(),
        source,
    })?;
    // The blob that drives now (a new one may be activated between episodes).
    let mut blob = blob.to_vec();
    for e in 0..episodes {
        let policy = Policy::<'_, SCRATCH>::from_bytes(&blob)?;
        compact(&policy)?;
        let weights_id = policy.provenance().weights_id;
        let ep_seed = hugdrl_sim::episode_seed(seed ^ 0x5345_5353, e);
        guided.reset(e, ep_seed)?;
        if !observer.episode_start(e, guided.env()) {
            break;
        }
        let start_us = EPOCH_US + e * EPISODE_SPACING_US;
        // Frames of this episode, sorted by time before writing.
        let mut frames: Vec<(u64, u8, LogFrame)> = Vec::new();
        let mut hashes = Vec::new();
        let mut reward = 0.0;
        let mut steps = 0;
        let mut outcome = String::from("TimeLimit");
        for k in 0..max_steps.max(1) {
            let obs = wire_observation(guided.env(), k)?;
            hashes.push(format!("{:016x}", state_hash(obs.features())));
            let of: FdFrameBuf = obs.to_frame(&mut p_obs)?;
            frames.push((
                start_us + u64::from(k) * period_us,
                1,
                LogFrame::Fd { id: CanId::Standard(ids.observation), flags: 0x05, data: FdFrame::data(&of).to_vec() },
            ));
            let agent = policy.infer(obs.features(), &mut scratch)?.alpha;
            let (s, g) = guided.step_mapped(f64::from(wire_alpha(agent)?), |out| {
                Ok::<_, SessionError>(wire_guidance(out, k as u8)?)
            })?;
            let gf: ClassicFrame = g.to_frame(&mut p_guid)?;
            frames.push((
                start_us + u64::from(k + 1) * period_us,
                2,
                LogFrame::Data { id: CanId::Standard(ids.guidance), data: gf.payload().to_vec(), len8_dlc: None },
            ));
            reward += s.step.reward;
            steps = k + 1;
            let done = s.step.terminated || s.step.truncated;
            observer.step(&StepView {
                episode: e,
                step: k,
                env: guided.env(),
                output: &s.output,
                guidance: &g,
                reward: s.step.reward,
                done,
            });
            if done {
                outcome = format!("{:?}", s.step.info.outcome.unwrap_or(hugdrl_sim::Outcome::TimeLimit));
                break;
            }
            if k + 1 == max_steps {
                outcome = "Stopped".into();
            }
        }
        for (at, f) in steering_frames(&guided.human().log, start_us, ids.steering, &mut p_steer)? {
            frames.push((at, 0, f));
        }
        frames.sort_by_key(|f| (f.0, f.1));
        for (t, _, f) in frames {
            write_line(&mut log, iface, t, f);
        }
        manifest.episodes.push(EpisodeManifest {
            index: e,
            seed: ep_seed,
            start_us,
            steps,
            outcome,
            reward,
            human: guided.human().inner().available(),
            state_hashes: hashes,
            policy_id: (weights_id != manifest.policy_id).then_some(weights_id),
        });
        write_files(dir, &log, &manifest)?;
        let Some(ended) = manifest.episodes.last() else { continue };
        observer.episode_end(ended);
        let between = observer.between_episodes(ended, e + 1 == episodes)?;
        let end_us = start_us + u64::from(steps) * period_us;
        for (dt, f) in between.frames {
            write_line(&mut log, iface, end_us + dt, f);
        }
        if let Some(next) = between.policy {
            blob = next;
        }
    }
    write_files(dir, &log, &manifest)?;
    Ok(manifest)
}

fn write_files(dir: &Path, log: &str, manifest: &Manifest) -> Result<()> {
    hugdrl_sim::io::write_atomic(&dir.join("session.log"), log.as_bytes())?;
    let text = toml::to_string(manifest)?;
    hugdrl_sim::io::write_atomic(&dir.join("manifest.toml"), text.as_bytes())?;
    Ok(())
}
