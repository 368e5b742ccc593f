//! The ECU on Linux: firmware-core's E2E receivers, intervention detector,
//! authority switch and int8 policy, fed from CAN frames, producing GUIDANCE
//! and POLICY_STATUS frames. The `ecu` binary is this plus a socket.
//!
//! ## Time
//!
//! * [`Clock::Wall`] (a real vehicle): a control step every
//!   `control_period_us` of the monotonic clock; steering samples are
//!   timestamped with the kernel's receive time.
//! * [`Clock::Sim`] (a simulator in the loop, and the HIL suite): one control
//!   step per usable OBSERVATION frame, at simulated time
//!   t = (`SimStep` + 1)·T, the end of the interval whose handwheel samples
//!   it uses (the in-process chain, `hugdrl_sim::guided`, does the same). STEERING
//!   samples are timestamped by a **sample clock**: the first usable frame
//!   after start or a terminal observation is t = 0, and each later frame is
//!   `counter step × period` later (the alive counter counts samples; the
//!   receive time against the sender's schedule resolves wraps of more than
//!   15 samples, [`crate::sample_clock`]). Before a step at
//!   time t the binary waits until a sample at ≥ t has arrived (or its wait
//!   times out), then exactly the samples with time ≤ t go to the detector.
//!   A repeated OBSERVATION for a step already taken gets the same GUIDANCE
//!   again, so a simulator can re-send an observation that was lost or not
//!   yet usable (the E2E `Initial` frame) without changing the episode.
//!
//! ## Faults (docs/frames.md, "What the ECU does on each fault")
//!
//! STEERING failing E2E or decoding: `on_steering_fault` (GUIDANCE shows
//! `STEERING_INVALID`); none usable for the time-out: the switch's watchdog
//! forces I = 0 and resets the detector (`STEERING_TIMEOUT`). OBSERVATION not
//! usable: the policy does not run, the agent command ages
//! (`OBSERVATION_FAULT`, then `AGENT_STALE`). No valid blob: `POLICY_FAULT`.

use crate::config::Messages;
use crate::port::payload;
use crate::shm::RawFrame;
use firmware_core::authority::{Faults, SwitchOutput};
use firmware_core::detector::HandwheelSample;
use firmware_core::e2e::{Protector, Receiver};
use firmware_core::policy::{BlobError, Policy, Scratch};
use firmware_core::wire::guidance::GuidanceRepr;
use firmware_core::wire::observation::{Observation, ObservationRepr};
use firmware_core::wire::policy_status::{PolicyFaults, PolicyStatusRepr, UpdateStatus};
use firmware_core::wire::steering::{Steering, SteeringRepr};
use firmware_core::{ControlCore, DetectorConfig, SwitchConfig};
use std::collections::VecDeque;

/// Scratch capacity: the paper's CNN needs 18 000 bytes per buffer.
pub const SCRATCH: usize = 18_000;

/// How the ECU tells time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Clock {
    /// Periodic steps on the monotonic clock.
    Wall,
    /// One step per OBSERVATION, simulated time (a simulator in the loop).
    Sim,
}

/// ECU settings.
#[derive(Clone, Copy, Debug)]
pub struct EcuConfig {
    /// Frame ids, DataIDs, periods, time-outs.
    pub messages: Messages,
    /// Control period T, µs (50 000 at 20 Hz, 20 000 at 50 Hz).
    pub control_period_us: u64,
    /// POLICY_STATUS period, µs.
    pub status_period_us: u64,
    /// Time base.
    pub clock: Clock,
    /// Intervention detector (paper defaults).
    pub detector: DetectorConfig,
    /// Authority switch.
    pub switch: SwitchConfig,
}

impl EcuConfig {
    /// Defaults at a control rate of `hz`.
    #[must_use]
    pub fn at_hz(hz: u32, clock: Clock) -> Self {
        Self {
            messages: Messages::default(),
            control_period_us: 1_000_000 / u64::from(hz.max(1)),
            status_period_us: 100_000,
            clock,
            detector: DetectorConfig::PAPER,
            switch: SwitchConfig::PAPER,
        }
    }
}

/// Counts of what the ECU saw and did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EcuStats {
    /// Usable steering samples.
    pub steering_ok: u64,
    /// Steering frames failing E2E or decoding.
    pub steering_invalid: u64,
    /// Steering frames not usable for sequence reasons (initial, repeated, jump).
    pub steering_unusable: u64,
    /// Usable observations.
    pub observation_ok: u64,
    /// Observations not usable.
    pub observation_bad: u64,
    /// Control steps.
    pub steps: u64,
    /// Observations answered again (a step already taken).
    pub repeats: u64,
    /// Frames with ids the ECU does not read.
    pub foreign: u64,
}

pub use crate::sample_clock::SampleClock;

/// What one control step produced.
#[derive(Clone, Copy, Debug)]
pub struct StepResult {
    /// The switch output.
    pub output: SwitchOutput,
    /// The GUIDANCE content.
    pub guidance: GuidanceRepr,
    /// The GUIDANCE frame.
    pub frame: RawFrame,
    /// A repeated answer for a step already taken (sim clock).
    pub repeat: bool,
}

/// The ECU.
#[derive(Debug)]
pub struct Ecu {
    cfg: EcuConfig,
    core: ControlCore,
    policy: Result<Policy<'static, SCRATCH>, BlobError>,
    scratch: Box<Scratch<SCRATCH>>,
    steer_rx: Receiver,
    obs_rx: Receiver,
    guid_prot: Protector,
    status_prot: Protector,
    clock: SampleClock,
    clock_offset: Option<i64>,
    epoch_ns: u64,
    pending: VecDeque<HandwheelSample>,
    latest_sample_us: Option<u64>,
    steering_invalid: bool,
    observation: Option<(ObservationRepr, u64)>,
    observation_fault: bool,
    last_step: Option<(u32, StepResult)>,
    step_counter: u8,
    inference_us: u16,
    stats: EcuStats,
}

impl Ecu {
    /// An ECU running `blob` (an invalid blob gives `POLICY_FAULT` and
    /// `BLOB_INVALID`, never a failure to start).
    ///
    /// # Errors
    /// Invalid detector or switch settings.
    pub fn new(cfg: EcuConfig, blob: Option<&'static [u8]>) -> anyhow::Result<Self> {
        let policy = blob.map_or(Err(BlobError::TooShort(0)), Policy::from_bytes);
        let m = &cfg.messages;
        Ok(Self {
            core: ControlCore::new(cfg.detector, cfg.switch)?,
            policy,
            scratch: Box::new(Scratch::new()),
            steer_rx: Receiver::new(m.steering.receiver(8)),
            obs_rx: Receiver::new(m.observation.receiver(64)),
            guid_prot: Protector::new(m.guidance.data_ids()),
            status_prot: Protector::new(m.policy_status.data_ids()),
            clock: SampleClock::default(),
            clock_offset: None,
            epoch_ns: 0,
            pending: VecDeque::new(),
            latest_sample_us: None,
            steering_invalid: false,
            observation: None,
            observation_fault: false,
            last_step: None,
            step_counter: 0,
            inference_us: 0,
            stats: EcuStats::default(),
            cfg,
        })
    }

    /// Sets the wall-clock epoch (ns since the epoch that is t = 0).
    pub fn set_epoch_ns(&mut self, epoch_ns: u64) {
        self.epoch_ns = epoch_ns;
    }

    /// Counts.
    #[must_use]
    pub fn stats(&self) -> EcuStats {
        self.stats
    }

    /// Replaces the policy with `blob` (new weights activated at a
    /// control-step boundary); an invalid blob gives `BLOB_INVALID` as at
    /// start-up. Returns the new weights id.
    ///
    /// # Errors
    /// The blob's validation error; the ECU then has no policy.
    pub fn set_policy(&mut self, blob: &'static [u8]) -> Result<u32, BlobError> {
        self.policy = Policy::from_bytes(blob);
        self.policy.as_ref().map(|p| p.provenance().weights_id).map_err(Clone::clone)
    }

    /// The policy load error, if any.
    #[must_use]
    pub fn policy_error(&self) -> Option<&BlobError> {
        self.policy.as_ref().err()
    }

    /// The time of the newest usable steering sample, µs.
    #[must_use]
    pub fn latest_sample_us(&self) -> Option<u64> {
        self.latest_sample_us
    }

    /// The control time of an observation's step, µs (sim clock).
    #[must_use]
    pub fn step_time_us(&self, sim_step: u32) -> u64 {
        (u64::from(sim_step) + 1) * self.cfg.control_period_us
    }

    /// Restarts the episode state (detector, switch, sample clock).
    ///
    /// # Errors
    /// Never for a configuration that `new` accepted.
    pub fn reset_episode(&mut self) -> anyhow::Result<()> {
        self.core = ControlCore::new(self.cfg.detector, self.cfg.switch)?;
        self.steer_rx.reset();
        self.clock = SampleClock::default();
        self.clock_offset = None;
        self.pending.clear();
        self.latest_sample_us = None;
        self.steering_invalid = false;
        self.last_step = None;
        Ok(())
    }

    /// A received frame. Returns the observation if it is a usable
    /// OBSERVATION.
    pub fn on_frame(&mut self, raw: &RawFrame) -> Option<ObservationRepr> {
        let m = &self.cfg.messages;
        let p = payload(raw);
        if raw.can_id == u32::from(m.steering.id) {
            self.on_steering(p, raw.time_ns);
            None
        } else if raw.can_id == u32::from(m.observation.id) {
            self.on_observation(p, raw.time_ns)
        } else {
            self.stats.foreign += 1;
            None
        }
    }

    fn on_steering(&mut self, p: &[u8], rx_ns: u64) {
        use firmware_core::e2e::E2eStatus;
        let status = self.steer_rx.check(Some(p));
        match status {
            E2eStatus::Error(_) => {
                self.stats.steering_invalid += 1;
                self.steering_invalid = true;
            }
            E2eStatus::Repeated | E2eStatus::NoNewData | E2eStatus::Timeout => self.stats.steering_unusable += 1,
            E2eStatus::Initial | E2eStatus::WrongSequence { .. } | E2eStatus::Ok | E2eStatus::OkSomeLost { .. } => {
                let counter = p.get(1).copied().unwrap_or(0) & 0x0F;
                let period_us = u64::from(self.cfg.messages.steering.period_ms) * 1000;
                let index = self.clock.index(counter, rx_ns, period_us);
                if !status.is_usable() {
                    self.stats.steering_unusable += 1;
                    return;
                }
                match Steering::new_checked(p).and_then(|v| SteeringRepr::parse(&v)) {
                    Ok(r) if r.angle_valid => {
                        let t_us = match self.cfg.clock {
                            Clock::Wall => rx_ns.saturating_sub(self.epoch_ns) / 1000,
                            Clock::Sim => {
                                // The first usable sample of the episode is t = 0.
                                let offset = *self.clock_offset.get_or_insert(index);
                                u64::try_from(index - offset).unwrap_or(0) * period_us
                            }
                        };
                        self.pending.push_back(HandwheelSample { timestamp_us: t_us, angle_deg: r.angle_deg });
                        self.latest_sample_us = Some(t_us);
                        self.stats.steering_ok += 1;
                    }
                    _ => {
                        self.stats.steering_invalid += 1;
                        self.steering_invalid = true;
                    }
                }
            }
        }
    }

    fn on_observation(&mut self, p: &[u8], rx_ns: u64) -> Option<ObservationRepr> {
        let status = self.obs_rx.check(Some(p));
        let parsed = Observation::new_checked(p).and_then(|v| ObservationRepr::parse(&v));
        match parsed {
            Ok(r) if status.is_usable() => {
                self.stats.observation_ok += 1;
                self.observation = Some((r, rx_ns));
                self.observation_fault = false;
                Some(r)
            }
            _ => {
                self.stats.observation_bad += 1;
                if matches!(status, firmware_core::e2e::E2eStatus::Error(_)) || parsed.is_err() {
                    self.observation_fault = true;
                }
                None
            }
        }
    }

    /// Feeds the pending samples with time ≤ `now_us` to the detector.
    fn feed(&mut self, now_us: u64) {
        while let Some(s) = self.pending.front().copied() {
            if s.timestamp_us > now_us {
                break;
            }
            self.pending.pop_front();
            self.core.on_steering(s);
        }
        if std::mem::take(&mut self.steering_invalid) {
            self.core.on_steering_fault();
        }
    }

    /// One control step at `now_us` with `obs` (the observation of this
    /// step, if usable). In sim mode a step already taken is answered with
    /// the same GUIDANCE content (a new counter).
    pub fn control_step(&mut self, now_us: u64, obs: Option<&ObservationRepr>) -> StepResult {
        if self.cfg.clock == Clock::Sim {
            if let (Some(o), Some((s, prev))) = (obs, self.last_step) {
                if o.step == s {
                    self.stats.repeats += 1;
                    let frame =
                        crate::codec::guidance_frame(&prev.guidance, &mut self.guid_prot, &self.cfg.messages.guidance)
                            .map_or(prev.frame, |f| f);
                    return StepResult { frame, repeat: true, ..prev };
                }
            }
        }
        self.feed(now_us);
        let mut extra = Faults::NONE;
        match (&self.policy, obs) {
            (Err(_), _) => extra.insert(Faults::POLICY_FAULT),
            (Ok(_), None) => extra.insert(Faults::OBSERVATION_FAULT),
            (Ok(policy), Some(o)) => {
                let t0 = std::time::Instant::now();
                match policy.infer(o.features(), &mut self.scratch) {
                    Ok(inf) => {
                        // α ∈ [0, 1] by construction: always accepted.
                        let _ = self.core.on_agent(now_us, inf.alpha);
                    }
                    Err(_) => extra.insert(Faults::OBSERVATION_FAULT),
                }
                self.inference_us = u16::try_from(t0.elapsed().as_micros()).unwrap_or(u16::MAX);
            }
        }
        if self.observation_fault {
            extra.insert(Faults::OBSERVATION_FAULT);
        }
        let output = self.core.step(now_us);
        let guidance = GuidanceRepr::from_output(&output, extra, obs.map_or(self.step_counter, |o| o.step as u8));
        self.step_counter = self.step_counter.wrapping_add(1);
        self.stats.steps += 1;
        let frame = crate::codec::guidance_frame(&guidance, &mut self.guid_prot, &self.cfg.messages.guidance)
            .unwrap_or_default();
        let result = StepResult { output, guidance, frame, repeat: false };
        if let Some(o) = obs {
            self.last_step = Some((o.step, result));
        }
        result
    }

    /// The latest usable observation and its receive time (wall clock).
    #[must_use]
    pub fn latest_observation(&self) -> Option<(ObservationRepr, u64)> {
        self.observation
    }

    /// The POLICY_STATUS frame, with `update` (the diagnostic server's last
    /// update event, [`UpdateStatus::NONE`] without one).
    #[must_use]
    pub fn status_frame(&mut self, update: UpdateStatus) -> RawFrame {
        let repr = match &self.policy {
            Ok(p) => PolicyStatusRepr {
                loaded: true,
                weights_id: p.provenance().weights_id,
                format_version: p.model().format_version,
                weights_crc: p.blob_crc(),
                inference_time_us: self.inference_us,
                faults: PolicyFaults::NONE,
                update,
            },
            Err(e) => PolicyStatusRepr {
                loaded: false,
                weights_id: 0,
                format_version: 0,
                weights_crc: 0,
                inference_time_us: 0,
                faults: if matches!(e, BlobError::TooShort(0)) {
                    PolicyFaults::NO_POLICY
                } else {
                    PolicyFaults::BLOB_INVALID
                },
                update,
            },
        };
        crate::codec::policy_status_frame(&repr, &mut self.status_prot, &self.cfg.messages.policy_status)
            .unwrap_or_default()
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &EcuConfig {
        &self.cfg
    }
}
