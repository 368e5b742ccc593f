//! Fine-tuning a deployed policy from a recorded session (`hugdrl finetune`),
//! the paper's Experiment D: human-guided episodes (here: read back from the
//! session's CAN log), then episodes without guidance, online.
//!
//! 1. **Read** the log in any format `can_log::open` takes (candump, ASC,
//!    BLF), skipping and counting what it cannot take; sort by time (counting
//!    out-of-order records); check every STEERING, OBSERVATION and GUIDANCE
//!    frame with its E2E receiver (CRC errors, repeated counters, counter
//!    jumps are counted; only usable frames are used); count foreign ids. The
//!    handwheel angle may instead be a signal of the car's DBC
//!    ([`crate::steering`]).
//! 2. **Align** with the manifest's time mapping: GUIDANCE k at
//!    `start + (k+1)·T` (its `ControlStep` must be k mod 256), OBSERVATION k
//!    at `start + k·T`, handwheel samples at `start + t`.
//! 3. **Rebuild**: replay the simulator from the episode's seed with the
//!    logged applied actions; s, r, done, s′ come from the simulator. Each
//!    rebuilt state must equal the logged OBSERVATION exactly and hash to
//!    the manifest's value (a mismatch is an error naming the step). I(s_t) is
//!    recomputed with firmware-core's detector and switch from the logged
//!    steering and the logged agent command, and compared with GUIDANCE's I
//!    (mismatches are reported with their times; replay stores the logged I,
//!    what the vehicle actually did). An episode whose GUIDANCE for a step is
//!    missing is rebuilt up to that step and the gap reported. A log without
//!    any GUIDANCE (a car's) has the deployed policy recompute the agent's
//!    command and the detector decide I.
//! 4. **Fine-tune**: the base checkpoint's agent and replay buffer with the
//!    session's transitions added (n-step, as the base run stored its own;
//!    `fresh_replay`: the session's alone), `updates_per_transition` updates per transition
//!    (Hug-DRL's loss on the human samples, ω_I with k = the fine-tuning
//!    episode), then `online_episodes` episodes without guidance, online.
//! 5. **Report**: `finetune.csv`, `finetune.png` (reward during the guided
//!    stage and after, against the base level), `lengths.png` (episode
//!    lengths after fine-tuning, the paper's Fig. 5), `report.md`, the new
//!    `policy.hgdl` and `checkpoint.bin`.

use crate::error::{Result, SessionError};
use crate::steering::{read_log, SignalCounts, SteeringSource};
use crate::SCRATCH;
use crate::{record_us, LogReceiver, Manifest};
use can_log::candump::{CanId, LogFrame};
use firmware_core::detector::HandwheelSample;
use firmware_core::policy::{Policy, Scratch};
use firmware_core::units::alpha_from_angle_deg;
use firmware_core::wire::guidance::{Guidance, GuidanceRepr};
use firmware_core::wire::observation::{Observation as ObsView, ObservationRepr};
use firmware_core::wire::steering::{Steering, SteeringRepr};
use firmware_core::wire::{GUIDANCE, OBSERVATION, STEERING};
use firmware_core::{ControlCore, DetectorConfig, SwitchConfig};
use hugdrl_rl::checkpoint::load_checkpoint;
use hugdrl_rl::env::{Control, RlEnv};
use hugdrl_rl::replay::mirror_rows;
use hugdrl_rl::replay::{Batch, NStepWindow, Replay, Transition};
use hugdrl_rl::td3::Method;
use hugdrl_rl::train::{build_env, Trainer};
use hugdrl_sim::scenario::Scenario;
use hugdrl_sim::{episode_seed, observe_env, ObsKind};
use hugdrl_sim::{Env, SimConfig};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where a session's drive is read from.
#[derive(Clone, Debug, Default)]
pub struct LogInput {
    /// The log, in any format `can_log::open` reads; `None`: the session
    /// directory's `session.log`.
    pub log: Option<PathBuf>,
    /// The handwheel angle's source.
    pub steering: SteeringSource,
    /// The deployed int8 blob: it recomputes the agent's command where the
    /// log has no GUIDANCE frame (a car's log). Its CRC must be the
    /// manifest's.
    pub policy: Option<Vec<u8>>,
}

/// Fine-tuning settings.
#[derive(Clone, Debug)]
pub struct FinetuneConfig {
    /// Session directory (`session.log`, `manifest.toml`).
    pub session: PathBuf,
    /// The log and its steering signal. Without a policy blob, the base
    /// checkpoint's `policy.hgdl` beside it, if there is one.
    pub input: LogInput,
    /// Base checkpoint (the deployed policy's training run).
    pub base: PathBuf,
    /// Output directory.
    pub out: PathBuf,
    /// Method for the fine-tuning updates.
    pub method: Method,
    /// Gradient updates per session transition (offline stage).
    pub updates_per_transition: usize,
    /// Episodes without guidance after the guided stage (paper: 20).
    pub online_episodes: u64,
    /// Noise-free evaluation episodes before and after (base level, result).
    pub eval_episodes: u64,
    /// Seed of the online and evaluation episodes.
    pub seed: u64,
    /// Fine-tune on the session's transitions alone. By default they join
    /// the base run's replay buffer (restored from its checkpoint), so the
    /// critic keeps the states it learned from: on the session's few
    /// thousand transitions alone it over-fits them and the policy lost
    /// what it knew (docs/finetune.md).
    pub fresh_replay: bool,
}

/// Everything unusual found in a log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LogIssues {
    /// The log's format (`candump`, `Vector ASC`, `Vector BLF`).
    pub format: &'static str,
    /// What it counts in (`line`, BLF's `object`).
    pub unit: &'static str,
    /// Lines (BLF: objects) read.
    pub lines: usize,
    /// Lines skipped, with their number and reason (the first
    /// [`can_log::candump::MAX_KEPT`]).
    pub skipped: Vec<(usize, String)>,
    /// Lines skipped in all.
    pub skipped_lines: usize,
    /// Lines whose timestamp was earlier than the line before (sorted).
    pub out_of_order: usize,
    /// Frames with other ids.
    pub foreign: usize,
    /// CAN XL frames (no session frame is one).
    pub xl_frames: usize,
    /// The log's own drop notices (candump's DROPCOUNT lines): line, frames
    /// lost, interface (the first [`can_log::candump::MAX_KEPT`]).
    pub log_drops: Vec<(usize, u64, String)>,
    /// Frames lost by the logger, by all its drop notices.
    pub logger_lost: u64,
    /// Blank lines.
    pub blank_lines: usize,
    /// Frames failing the E2E CRC or length check.
    pub crc_errors: usize,
    /// Frames repeating the last counter (not used).
    pub repeated: usize,
    /// Counter steps beyond the accepted (frames lost in between).
    pub sequence_jumps: usize,
    /// Frames inferred lost from counter steps.
    pub lost_frames: usize,
    /// Frames that failed to decode (field out of range).
    pub decode_errors: usize,
    /// Gaps of more than one period between usable steering samples.
    pub steering_gaps: usize,
    /// (episode, step, log time µs) of steps without a usable GUIDANCE.
    pub missing_guidance: Vec<(u64, u32, u64)>,
    /// (episode, step, log time µs, logged I, recomputed I).
    pub intervention_mismatches: Vec<(u64, u32, u64, bool, bool)>,
    /// What the DBC steering signal's frames gave, if the angle came from one.
    pub signal: Option<SignalCounts>,
    /// The log had no GUIDANCE frame (a car's log): I came from the
    /// detector and the agent's command from the deployed policy.
    pub detector_only: bool,
}

/// One rebuilt transition.
#[derive(Clone, Debug, PartialEq)]
pub struct Rebuilt {
    /// Normalised observation.
    pub obs: Vec<f32>,
    /// Applied α.
    pub action: f32,
    /// Reward.
    pub reward: f32,
    /// Terminal.
    pub done: bool,
    /// Next normalised observation.
    pub next_obs: Vec<f32>,
    /// Logged I.
    pub human: bool,
    /// Hash of the rebuilt (wire) state, as in the manifest.
    pub state_hash: u64,
}

/// One rebuilt episode.
#[derive(Clone, Debug, PartialEq)]
pub struct RebuiltEpisode {
    /// Index in the session.
    pub index: u64,
    /// Transitions.
    pub steps: Vec<Rebuilt>,
    /// Episodic reward (under the fine-tuning reward).
    pub reward: f64,
    /// Whether the whole episode was rebuilt.
    pub complete: bool,
}

/// A CRC-good STEERING frame.
#[derive(Clone, Copy, Debug)]
struct SteeringFrame {
    t_us: u64,
    counter: u8,
    /// E2E says usable (in sequence); the first after a re-synchronisation is not.
    usable: bool,
    angle_deg: f32,
}

/// CRC-good frames by id, in time order, after E2E checks.
#[derive(Debug, Default)]
struct Frames {
    steering: Vec<SteeringFrame>,
    observation: Vec<(u64, ObservationRepr)>,
    guidance: Vec<(u64, GuidanceRepr)>,
    /// GUIDANCE frames in the log, usable or not.
    guidance_frames: usize,
}

/// Reads and checks a session's log (any format `can_log::open` takes).
///
/// # Errors
/// The file cannot be read, or no line in it can be.
fn read_frames(path: &Path, m: &Manifest, steering: &SteeringSource, issues: &mut LogIssues) -> Result<Frames> {
    let log = read_log(path)?;
    issues.format = log.format.name();
    issues.unit = log.format.unit();
    issues.out_of_order = log.out_of_order;
    issues.skipped = log.skipped;
    issues.skipped_lines = log.skipped_count;
    issues.logger_lost = log.logger_lost;
    issues.log_drops = log.drops;
    issues.blank_lines = log.blank_lines;
    issues.lines = log.lines;
    let recs = log.records;
    if recs.is_empty() {
        return Err(SessionError::Content {
            path: path.to_path_buf(),
            message: format!("no readable frame in {} {}s", issues.lines, issues.unit),
        });
    }
    let mut f = Frames::default();
    let signal = match steering {
        SteeringSource::Frames => None,
        SteeringSource::Signal(s) => {
            let (samples, n) = s.samples(&recs);
            f.steering = samples
                .into_iter()
                .map(|(t_us, angle_deg)| SteeringFrame { t_us, counter: 0, usable: true, angle_deg })
                .collect();
            issues.signal = Some(n);
            Some(s)
        }
    };
    let mut rx_s = LogReceiver::new(&STEERING);
    let mut rx_o = LogReceiver::new(&OBSERVATION);
    let mut rx_g = LogReceiver::new(&GUIDANCE);
    for r in &recs {
        let (id, data) = match &r.frame {
            LogFrame::Data { id, .. } | LogFrame::Fd { id, .. } if signal.is_some_and(|s| s.uses(*id)) => continue,
            LogFrame::Data { id: CanId::Standard(id), data, .. }
            | LogFrame::Fd { id: CanId::Standard(id), data, .. } => (*id, data.as_slice()),
            LogFrame::Xl(_) => {
                issues.xl_frames += 1;
                continue;
            }
            _ => {
                issues.foreign += 1;
                continue;
            }
        };
        let rx = if id == m.frames.steering && signal.is_none() {
            &mut rx_s
        } else if id == m.frames.observation {
            &mut rx_o
        } else if id == m.frames.guidance {
            f.guidance_frames += 1;
            &mut rx_g
        } else {
            issues.foreign += 1;
            continue;
        };
        use firmware_core::e2e::E2eStatus as S;
        let t = record_us(r);
        let status = rx.check(t, data);
        match status {
            S::Error(_) => {
                issues.crc_errors += 1;
                continue;
            }
            S::Repeated => {
                issues.repeated += 1;
                continue;
            }
            S::WrongSequence { .. } => issues.sequence_jumps += 1,
            S::OkSomeLost { lost } => issues.lost_frames += usize::from(lost),
            _ => {}
        }
        // Frames whose CRC is good carry valid data even when their counter
        // restarts a sequence (the first after a gap); only STEERING's
        // sample clock needs to know which were in sequence.
        let usable = status.is_usable();
        let counter = data.get(1).copied().unwrap_or(0) & 0x0F;
        let ok = if id == m.frames.steering && signal.is_none() {
            Steering::new_checked(data)
                .and_then(|v| SteeringRepr::parse(&v))
                .map(|s| f.steering.push(SteeringFrame { t_us: t, counter, usable, angle_deg: s.angle_deg }))
        } else if id == m.frames.observation {
            ObsView::new_checked(data).and_then(|v| ObservationRepr::parse(&v)).map(|o| f.observation.push((t, o)))
        } else {
            Guidance::new_checked(data).and_then(|v| GuidanceRepr::parse(&v)).map(|g| f.guidance.push((t, g)))
        };
        if ok.is_err() {
            issues.decode_errors += 1;
        }
    }
    Ok(f)
}

/// Reads, aligns and rebuilds a session.
///
/// # Errors
/// Unreadable files, or a rebuilt state that differs from the logged one
/// (the error names the episode, the step and the log time).
pub fn rebuild(
    dir: &Path,
    input: &LogInput,
    sim: SimConfig,
    observation: ObsKind,
    norm: &hugdrl_sim::Normaliser,
) -> Result<(Manifest, Vec<RebuiltEpisode>, LogIssues)> {
    let m = Manifest::load(&dir.join("manifest.toml"))?;
    let mut issues = LogIssues::default();
    let log_path = input.log.clone().unwrap_or_else(|| dir.join("session.log"));
    let frames = read_frames(&log_path, &m, &input.steering, &mut issues)?;
    if observation != ObsKind::Compact {
        return Err(SessionError::Observation);
    }
    // A car's log has no GUIDANCE: the deployed policy recomputes the
    // agent's command from each rebuilt state, the detector decides I.
    issues.detector_only = frames.guidance_frames == 0;
    let policy = match (&input.policy, issues.detector_only) {
        (_, false) => None,
        (None, true) => {
            return Err(SessionError::Content {
                path: log_path,
                message: format!(
                    "no GUIDANCE frame (id 0x{:03X}): the agent's commands must be recomputed by the deployed \
                     policy blob, which was not given",
                    m.frames.guidance
                ),
            })
        }
        (Some(blob), true) => {
            let p = Policy::<'_, SCRATCH>::from_bytes(blob)?;
            if p.blob_crc() != m.policy_crc {
                return Err(SessionError::Content {
                    path: dir.join("manifest.toml"),
                    message: format!(
                        "the session was driven by the blob with CRC-32 {:08x}, the policy given has {:08x}",
                        m.policy_crc,
                        p.blob_crc()
                    ),
                });
            }
            Some(p)
        }
    };
    let mut scratch = Box::new(Scratch::new());
    let steering_clock = match input.steering {
        SteeringSource::Frames => m.steering_clock,
        // A DBC signal has no sample counter to time it by.
        SteeringSource::Signal(_) => crate::SteeringClock::LogTime,
    };
    let period = m.period_us();
    let sp = m.steering_period_us;
    let sim = SimConfig { control_hz: m.control_hz, ..sim };
    let mut env = Env::new(Scenario::built_in(m.scenario)?, sim)?;
    // Episodes begin at OBSERVATION frames with EpisodeStart and step 0 (a
    // re-sent copy right after is the same start).
    let mut starts = Vec::new();
    for (i, (_, o)) in frames.observation.iter().enumerate() {
        let start = o.episode_start && o.step == 0;
        let prev_start = i > 0 && frames.observation[i - 1].1.episode_start && frames.observation[i - 1].1.step == 0;
        if start && !prev_start {
            starts.push(i);
        }
    }
    if frames.observation.is_empty() {
        // No OBSERVATION (a car's log): the manifest's start times cut the
        // episodes, each state checked by its hash alone.
    } else if starts.len() < m.episodes.len() {
        return Err(SessionError::Content {
            path: dir.to_path_buf(),
            message: format!(
                "the manifest lists {} episodes, the log has {} OBSERVATION frames with EpisodeStart",
                m.episodes.len(),
                starts.len()
            ),
        });
    }
    let mut out = Vec::new();
    for (ei, e) in m.episodes.iter().enumerate() {
        env.reset(e.seed);
        let mut core: ControlCore = ControlCore::new(DetectorConfig::PAPER, SwitchConfig::PAPER)?;
        let (lo, hi, t_lo, t_hi) = match starts.get(ei) {
            Some(&lo) => {
                let hi = starts.get(ei + 1).copied().unwrap_or(frames.observation.len());
                (lo, hi, frames.observation[lo].0, frames.observation.get(hi).map_or(u64::MAX, |o| o.0))
            }
            None => (0, 0, e.start_us, m.episodes.get(ei + 1).map_or(u64::MAX, |n| n.start_us)),
        };
        // The first copy of each step's observation, with its time.
        let mut first_obs: BTreeMap<u32, (u64, ObservationRepr)> = BTreeMap::new();
        for (t, o) in &frames.observation[lo..hi] {
            first_obs.entry(o.step).or_insert((*t, *o));
        }
        // Steering samples in simulated time.
        let samples: Vec<(u64, f32)> = match steering_clock {
            crate::SteeringClock::LogTime => frames
                .steering
                .iter()
                .filter(|s| s.t_us >= e.start_us && s.t_us <= e.start_us + (u64::from(e.steps) + 1) * period)
                .map(|s| (s.t_us - e.start_us, s.angle_deg))
                .collect(),
            crate::SteeringClock::Counter => {
                let mut clock = can_bridge::ecu::SampleClock::default();
                let mut offset = None;
                let mut v = Vec::new();
                // The ECU restarts its sample clock at an episode's terminal
                // observation: an episode's samples are those between the
                // terminal observations before and after it. Where one is
                // not logged, from 1 s before the episode's first
                // observation to 1 s before the next episode's.
                let margin = 1_000_000;
                let terminal = |i: Option<usize>| {
                    i.and_then(|i| frames.observation.get(i)).filter(|(_, o)| o.terminal).map(|(t, _)| *t)
                };
                let after = terminal(lo.checked_sub(1)).unwrap_or(0);
                let until = terminal(hi.checked_sub(1)).unwrap_or(t_hi.saturating_sub(margin + 1));
                for s in frames.steering.iter().filter(|s| s.t_us + margin >= t_lo && s.t_us > after && s.t_us <= until)
                {
                    let idx = clock.index(s.counter, s.t_us * 1000, sp);
                    if s.usable {
                        let off = *offset.get_or_insert(idx);
                        v.push((u64::try_from(idx - off).unwrap_or(0) * sp, s.angle_deg));
                    }
                }
                v
            }
        };
        issues.steering_gaps += samples.windows(2).filter(|w| w[1].0 - w[0].0 > sp).count();
        let mut si = 0;
        if let Some(&(0, a)) = samples.first() {
            core.on_steering(HandwheelSample { timestamp_us: 0, angle_deg: a });
            si = 1;
        }
        let mut ep = RebuiltEpisode { index: e.index, steps: Vec::new(), reward: 0.0, complete: true };
        let mut obs = Vec::new();
        let mut next = Vec::new();
        observe_env(&env, observation, norm, &mut obs);
        for k in 0..e.steps {
            let t_step = u64::from(k + 1) * period;
            let logged = first_obs.get(&k);
            let at = logged.map_or(e.start_us + t_step, |o| o.0);
            // The state must be what was logged.
            let wire = crate::wire_observation(&env, k)?;
            let h = crate::state_hash(wire.features());
            let want = e.state_hashes.get(k as usize).and_then(|s| u64::from_str_radix(s, 16).ok());
            if want != Some(h) || !logged.is_none_or(|(_, o)| o.features() == wire.features()) {
                return Err(SessionError::Diverged { episode: e.index, step: k, log_us: at });
            }
            // GUIDANCE k: the first with ControlStep k mod 256 after
            // OBSERVATION k and before the next step's observation; without
            // GUIDANCE in the log, the deployed policy's command (Eq. 2a as
            // the ECU computes it).
            let logged_g = match &policy {
                Some(_) => None,
                None => {
                    let until = first_obs.range(k + 1..).next().map_or(t_hi, |(_, o)| o.0);
                    let from = logged.map_or(t_lo, |o| o.0);
                    let g = frames.guidance.iter().find(|(t, g)| *t >= from && *t <= until && g.step == k as u8);
                    let Some(&(_, g)) = g else {
                        issues.missing_guidance.push((e.index, k, at));
                        ep.complete = false;
                        break;
                    };
                    Some(g)
                }
            };
            let agent = match (&policy, &logged_g) {
                (_, Some(g)) => alpha_from_angle_deg(g.agent_angle_deg),
                (Some(p), None) => crate::wire_alpha(p.infer(wire.features(), &mut scratch)?.alpha)?,
                (None, None) => break,
            };
            // I recomputed from the logged steering and agent command.
            while let Some(&(t, a)) = samples.get(si) {
                if t > t_step {
                    break;
                }
                core.on_steering(HandwheelSample { timestamp_us: t, angle_deg: a });
                si += 1;
            }
            let _ = core.on_agent(t_step, agent);
            let out_sw = core.step(t_step);
            // The logged GUIDANCE is what the vehicle did; without it, the
            // switch's output as the frame would have carried it.
            let g = match logged_g {
                Some(g) => g,
                None => crate::wire_guidance(&out_sw, k as u8)?.1,
            };
            if out_sw.intervention != g.intervention {
                issues.intervention_mismatches.push((e.index, k, at, g.intervention, out_sw.intervention));
            }
            let applied = alpha_from_angle_deg(g.applied_angle_deg);
            let s = env.step(f64::from(applied))?;
            observe_env(&env, observation, norm, &mut next);
            ep.reward += s.reward;
            ep.steps.push(Rebuilt {
                obs: obs.clone(),
                action: applied,
                reward: s.reward as f32,
                done: s.terminated,
                next_obs: next.clone(),
                human: g.intervention,
                state_hash: h,
            });
            std::mem::swap(&mut obs, &mut next);
            if s.terminated || s.truncated {
                break;
            }
        }
        out.push(ep);
    }
    let rebuilt: usize = out.iter().map(|e| e.steps.len()).sum();
    if rebuilt == 0 {
        return Err(SessionError::Content {
            path: dir.to_path_buf(),
            message: format!("no step could be aligned (first gap: {:?})", issues.missing_guidance.first()),
        });
    }
    Ok((m, out, issues))
}

fn evaluate(t: &Trainer, env: &mut dyn RlEnv, seed: u64, n: u64, stage: &'static str) -> Result<Vec<ReportRow>> {
    let mut rows = Vec::new();
    let mut obs = Vec::new();
    for k in 0..n {
        env.reset(k, episode_seed(seed ^ 0x4556_414c, k))?;
        env.observe(&mut obs);
        loop {
            let a = t.agent.act(&obs)?;
            let s = env.step(a, Control::Switch)?;
            env.observe(&mut obs);
            if s.terminated || s.truncated {
                break;
            }
        }
        let m = env.metrics();
        rows.push(ReportRow {
            stage,
            episode: k,
            reward: m.reward,
            length: m.length,
            success: m.success,
            human_steps: m.human_steps,
        });
    }
    Ok(rows)
}

/// Adds a rebuilt episode's transitions to `replay` through `window`
/// (n-step returns, as the base run stored its own).
pub(crate) fn add_episode(replay: &mut Replay, window: &mut NStepWindow, e: &RebuiltEpisode) {
    let last = e.steps.len().saturating_sub(1);
    for (i, s) in e.steps.iter().enumerate() {
        let t1 = Transition {
            obs: &s.obs,
            action: s.action,
            reward: s.reward,
            done: s.done,
            next_obs: &s.next_obs,
            human: s.human,
            steps: 1,
        };
        window.push(replay, t1, i == last);
    }
}

/// `n` updates of `t`'s agent on minibatches of its replay buffer (mirrored
/// as the base run's), ω_I's k = `k`.
pub(crate) fn update(t: &mut Trainer, n: usize, k: u64, batch: &mut Batch) -> Result<()> {
    let c = &t.state.config;
    let (size, observation, mirror) = (c.td3.batch, c.observation, c.mirror);
    for _ in 0..n {
        t.state.replay.sample_into(size, &mut t.state.rng_update, batch);
        mirror_rows(batch, observation, &t.state.norm, mirror, &mut t.state.rng_update);
        t.agent.update(batch, k, &mut t.state.rng_update)?;
    }
    Ok(())
}

/// Runs the whole fine-tune.
///
/// # Errors
/// Reading, alignment, training or I/O failures.
pub fn finetune(cfg: &FinetuneConfig, device: &candle_core::Device) -> Result<FinetuneReport> {
    let base = load_checkpoint(&cfg.base)?;
    let c = base.config.clone();
    let sim = SimConfig { reward: c.reward, ..SimConfig::default() };
    let policy = match &cfg.input.policy {
        Some(p) => Some(p.clone()),
        None => std::fs::read(cfg.base.with_file_name("policy.hgdl")).ok(),
    };
    let input = LogInput { policy, ..cfg.input.clone() };
    let (m, episodes, issues) = rebuild(&cfg.session, &input, sim, c.observation, &base.norm)?;
    // The session's transitions are the deployed policy's: fine-tuning
    // another run's networks on them would train on someone else's actions.
    let base_id = hugdrl_rl::job::weights_id(&base);
    if base_id != m.policy_id {
        return Err(SessionError::OtherBase {
            session: cfg.session.clone(),
            base: cfg.base.clone(),
            session_id: m.policy_id,
            base_id,
        });
    }
    let mut t = Trainer::resume(&cfg.base, device)?;
    t.state.config.method = cfg.method;
    t.state.config.seed = cfg.seed;
    // Evaluation and the online stage drive without a human.
    let alone = hugdrl_rl::config::TrainConfig { method: Method::Td3, ..t.state.config.clone() };
    let mut env = build_env(&alone, &t.state.norm)?;
    let mut rows = evaluate(&t, env.as_mut(), cfg.seed, cfg.eval_episodes, "base-eval")?;
    let base_level = mean(rows.iter().map(|r| r.reward));
    // The session's transitions join the base run's buffer (or a fresh
    // one), with the base run's n-step returns.
    if cfg.fresh_replay {
        let dim = t.agent.obs_shape().len();
        t.state.replay = Replay::new(c.td3.buffer, dim);
    }
    let mut window = NStepWindow::new(c.td3.n_step, c.td3.gamma);
    let mut transitions = 0;
    for (k, e) in episodes.iter().enumerate() {
        add_episode(&mut t.state.replay, &mut window, e);
        transitions += e.steps.len();
        rows.push(ReportRow {
            stage: "guided",
            episode: k as u64,
            reward: e.reward,
            length: e.steps.len() as u32,
            success: e.complete && e.steps.last().is_some_and(|s| s.done && s.reward > 0.0),
            human_steps: e.steps.iter().filter(|s| s.human).count() as u32,
        });
    }
    // Offline updates on the guided stage, episode by episode (ω_I's k).
    let mut batch = Batch::default();
    for (k, e) in episodes.iter().enumerate() {
        update(&mut t, e.steps.len() * cfg.updates_per_transition, k as u64, &mut batch)?;
    }
    // Online, without guidance. The base run stopped at its step budget;
    // the online stage is counted in episodes, so the budget must not end
    // each of them after its first step.
    t.state.config.max_steps = u64::MAX;
    t.state.episode = episodes.len() as u64;
    for k in 0..cfg.online_episodes {
        let log = t.run_episode(env.as_mut())?;
        rows.push(ReportRow {
            stage: "online",
            episode: k,
            reward: log.metrics.reward,
            length: log.metrics.length,
            success: log.metrics.success,
            human_steps: log.metrics.human_steps,
        });
        t.state.log.push(log);
        t.state.episode += 1;
    }
    let fin = evaluate(&t, env.as_mut(), cfg.seed, cfg.eval_episodes, "final-eval")?;
    let final_level = mean(fin.iter().map(|r| r.reward));
    rows.extend(fin);
    std::fs::create_dir_all(&cfg.out).map_err(|source| SessionError::Io {
        what: "creating",
        path: cfg.out.clone(),
        source,
    })?;
    t.set_checkpoint(cfg.out.join("checkpoint.bin"));
    t.save()?;
    let (blob, _) = hugdrl_rl::job::export(&t.float_policy(), &t.state, &cfg.out.join("policy.hgdl"))?;
    let report = FinetuneReport { rows, issues, transitions, blob, base_level, final_level };
    write_report(&cfg.out, &report)?;
    Ok(report)
}

mod report;
use report::mean;
pub use report::{write_report, FinetuneReport, ReportRow};
