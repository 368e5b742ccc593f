//! The closed-loop HIL episode and its in-process reference.
//!
//! **Reference** ([`reference_episode`]): `hugdrl_sim::guided::GuidedEnv` (the
//! simulator, a human input, firmware-core's detector and switch) with the
//! int8 policy from firmware-core run on the observation *as the OBSERVATION
//! frame carries it* (Q7.8), and the applied action *as the GUIDANCE frame
//! carries it* (0.1°). The human's readings pass through the STEERING codec
//! (0.1°) and are logged; that log, as a candump file, is what canplayer
//! replays in the VM.
//!
//! **Closed loop** ([`closed_loop_episode`]): the same simulator publishes
//! each observation on iceoryx2 and applies the GUIDANCE the ECU sent back
//! through vcan0 and the bridge. With nothing lost, I and the applied angle
//! must equal the reference step for step.

use anyhow::Context as _;
use can_bridge::shm::{self, e2e_code, service, GuidanceMsg, ObservationMsg};
use firmware_core::e2e::Protector;
use firmware_core::policy::{Policy, Scratch};
use firmware_core::units::alpha_from_angle_deg;
use firmware_core::wire::guidance::GuidanceRepr;
use firmware_core::wire::observation::ObservationRepr;
use firmware_core::wire::STEERING;
use firmware_core::{DetectorConfig, SwitchConfig};
use hugdrl_policy::{calibration_set, quantize, FloatNet};
pub use hugdrl_session::{wire_guidance, wire_observation, Recorded, Replayed};
use hugdrl_sim::guided::GuidedEnv;
use hugdrl_sim::human::{GuidanceMode, HumanInput, ParticipantParams, SimulatedParticipant};
use hugdrl_sim::scenario::Scenario;
use hugdrl_sim::ObsKind;
use hugdrl_sim::{Env, SimConfig};
use std::time::{Duration, Instant};

/// One control step as both sides see it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StepRow {
    /// Step index.
    pub step: u32,
    /// I.
    pub intervention: bool,
    /// Authority code.
    pub authority: u8,
    /// Applied angle, 0.1° (GUIDANCE raw).
    pub applied_raw: i32,
    /// Agent angle, 0.1°.
    pub agent_raw: i32,
    /// GUIDANCE fault bits.
    pub faults: u8,
}

impl StepRow {
    /// CSV header.
    pub const HEADER: &'static str = "step,intervention,authority,applied_raw,agent_raw,faults";

    /// One CSV line.
    #[must_use]
    pub fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{}",
            self.step,
            u8::from(self.intervention),
            self.authority,
            self.applied_raw,
            self.agent_raw,
            self.faults
        )
    }

    /// Parses [`StepRow::csv`] output (also the ECU's trace, whose second
    /// column is the step time).
    ///
    /// # Errors
    /// A malformed line.
    pub fn parse(line: &str, ecu_trace: bool) -> anyhow::Result<Self> {
        let f: Vec<&str> = line.split(',').collect();
        let o = usize::from(ecu_trace);
        anyhow::ensure!(f.len() == 6 + o, "expected {} fields: {line:?}", 6 + o);
        Ok(Self {
            step: f[0].parse()?,
            intervention: f[1 + o] == "1",
            authority: f[2 + o].parse()?,
            applied_raw: f[3 + o].parse()?,
            agent_raw: f[4 + o].parse()?,
            faults: f[5 + o].parse()?,
        })
    }
}

/// Reads a CSV of rows.
///
/// # Errors
/// I/O or a malformed line (with its number).
pub fn read_rows(path: &std::path::Path, ecu_trace: bool) -> anyhow::Result<Vec<StepRow>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .enumerate()
        .skip(1)
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| StepRow::parse(l, ecu_trace).with_context(|| format!("{}:{}", path.display(), i + 1)))
        .collect()
}

/// The seed of the policy the HIL suite flashes over CAN (the loop's is the
/// episode seed).
pub const SECOND_POLICY_SEED: u64 = 0x005E_C00D;

/// An untrained compact MLP with the calibrated input normalisation,
/// quantised into a blob (the HIL checks transport, not driving).
#[must_use]
pub fn make_policy(seed: u64) -> Vec<u8> {
    let calib = calibration_set(ObsKind::Compact, 600, 3, seed);
    let mut net = FloatNet::mlp(&[64, 64], seed);
    net.fit_normalisation(&calib);
    // A gentle output layer: the agent weaves a little around straight
    // ahead, so the episode lasts and the participant takes over repeatedly.
    if let Some(hugdrl_policy::FloatLayer::Dense { weights, bias, .. }) =
        net.layers.iter_mut().rev().find(|l| matches!(l, hugdrl_policy::FloatLayer::Dense { .. }))
    {
        weights.iter_mut().for_each(|w| *w *= 0.08);
        bias.iter_mut().for_each(|b| *b = 0.0);
    }
    let mut q = quantize(&net, &calib);
    q.provenance = ("hil-untrained".into(), seed, 0, 0x4849_4c00 | (seed as u32 & 0xFF));
    q.to_blob()
}

/// The episode's environment.
///
/// # Errors
/// A built-in scenario failed to load.
pub fn make_env(scenario: usize) -> anyhow::Result<Env> {
    Ok(Env::new(Scenario::built_in(scenario)?, SimConfig::default())?)
}

fn row_of(k: u32, g: &GuidanceRepr) -> StepRow {
    StepRow {
        step: k,
        intervention: g.intervention,
        authority: g.authority.code(),
        applied_raw: (g.applied_angle_deg * 10.0).round() as i32,
        agent_raw: (g.agent_angle_deg * 10.0).round() as i32,
        faults: g.faults.bits(),
    }
}

/// Logged handwheel readings: (time µs, angle °).
pub type SteeringSamples = Vec<(u64, f32)>;

/// The in-process episode: rows, and the human's logged readings.
///
/// # Errors
/// Invalid blob or simulator failure.
pub fn reference_episode<H: HumanInput>(
    blob: &[u8],
    human: H,
    scenario: usize,
    seed: u64,
    max_steps: u32,
) -> anyhow::Result<(Vec<StepRow>, SteeringSamples, Vec<String>)> {
    let policy = Policy::<'_, { can_bridge::ecu::SCRATCH }>::from_bytes(blob).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut scratch = Box::new(Scratch::new());
    let env = make_env(scenario)?;
    let mut guided = GuidedEnv::new(env, Recorded::new(human), DetectorConfig::PAPER, SwitchConfig::PAPER)?;
    guided.reset(0, seed)?;
    let mut rows = Vec::new();
    let mut hashes = Vec::new();
    for k in 0..max_steps {
        let obs = wire_observation(guided.env(), k)?;
        hashes.push(format!("{:016x}", hugdrl_session::state_hash(obs.features())));
        let agent = policy.infer(obs.features(), &mut scratch).map_err(|e| anyhow::anyhow!("{e:?}"))?.alpha;
        let (s, g) =
            guided.step_mapped(f64::from(agent), |out| Ok::<_, anyhow::Error>(wire_guidance(out, k as u8)?))?;
        rows.push(row_of(k, &g));
        if s.step.terminated || s.step.truncated {
            break;
        }
    }
    Ok((rows, guided.human().log.clone(), hashes))
}

/// The session manifest of the closed-loop episode: the bridge's log of it
/// is a session recorded on a bus in real time (counter sample clock).
#[must_use]
pub fn manifest(
    blob: &[u8],
    scenario: usize,
    seed: u64,
    rows: &[StepRow],
    hashes: Vec<String>,
) -> hugdrl_session::Manifest {
    let (id, crc, algo) = Policy::<'_, { can_bridge::ecu::SCRATCH }>::from_bytes(blob)
        .map_or((0, 0, String::new()), |p| {
            (p.provenance().weights_id, p.blob_crc(), p.provenance().algorithm.to_owned())
        });
    hugdrl_session::Manifest {
        format: hugdrl_session::FORMAT.into(),
        scenario,
        control_hz: 20.0,
        steering_period_us: u64::from(STEERING.period_us),
        interface: "vcan0".into(),
        policy_id: id,
        policy_crc: crc,
        policy_algorithm: algo,
        detector: "paper".into(),
        frames: hugdrl_session::FrameIds::default(),
        steering_clock: hugdrl_session::SteeringClock::Counter,
        input: Some("can".into()),
        episodes: vec![hugdrl_session::EpisodeManifest {
            index: 0,
            seed,
            start_us: 0,
            steps: rows.len() as u32,
            outcome: String::new(),
            reward: 0.0,
            human: true,
            state_hashes: hashes,
            policy_id: None,
        }],
    }
}

/// A proficient simulated participant in continuous mode.
#[must_use]
pub fn participant(seed: u64) -> SimulatedParticipant {
    use hugdrl_sim::human::{Proficiency, Qualification};
    let p = ParticipantParams::draw(Proficiency::Proficient, Qualification::Qualified, seed);
    SimulatedParticipant::new(p, GuidanceMode::Continuous, seed)
}

/// Epoch of the steering log's timestamps, s.
pub const LOG_EPOCH_S: u64 = 1_700_000_000;

/// The human's readings as a candump log of STEERING frames on `iface`:
/// one sync frame one period before the first reading (the E2E `Initial`
/// frame a receiver does not use), then one frame per reading with the
/// alive counter counting sample periods.
///
/// # Errors
/// An angle outside the frame's range.
pub fn steering_log(samples: &[(u64, f32)], iface: &str) -> anyhow::Result<String> {
    let mut prot = Protector::new(STEERING.data_ids);
    let mut out = String::new();
    for (us, frame) in hugdrl_session::steering_frames(samples, LOG_EPOCH_S * 1_000_000, STEERING.id, &mut prot)? {
        hugdrl_session::write_line(&mut out, iface, us, frame);
    }
    Ok(out)
}

/// The closed loop over iceoryx2 (the bridge and the ECU on the other side).
/// An observation whose GUIDANCE does not come back usable within
/// `retry` is sent again (the ECU answers a repeat with the same content).
///
/// # Errors
/// iceoryx2 failures, or no GUIDANCE for a step within `timeout`.
pub fn closed_loop_episode(
    prefix: &str,
    scenario: usize,
    seed: u64,
    max_steps: u32,
    retry: Duration,
    timeout: Duration,
) -> anyhow::Result<(Vec<StepRow>, u64)> {
    let node = shm::node("hil-sim")?;
    let names = shm::Names { prefix: prefix.into() };
    let obs_pub = shm::publisher::<ObservationMsg>(&node, &names.of(service::OBSERVATION))?;
    let tx_event = shm::notifier(&node, &names.of(service::TX_EVENT))?;
    let guid_sub = shm::subscriber::<GuidanceMsg>(&node, &names.of(service::GUIDANCE))?;
    let rx_event = shm::listener(&node, &names.of(service::RX_EVENT))?;
    let mut env = make_env(scenario)?;
    env.reset(seed);
    let mut rows = Vec::new();
    let mut resent = 0_u64;
    let send = |o: &ObservationRepr| -> anyhow::Result<()> {
        let mut msg = ObservationMsg {
            sim_step: o.step,
            layout: o.layout,
            count: o.features().len() as u8,
            episode_start: u8::from(o.episode_start),
            terminal: u8::from(o.terminal),
            ..ObservationMsg::default()
        };
        msg.features[..o.features().len()].copy_from_slice(o.features());
        obs_pub.send_copy(msg).map_err(|e| anyhow::anyhow!("publish observation: {e:?}"))?;
        let _ = tx_event.notify();
        Ok(())
    };
    let mut last_k = 0;
    for k in 0..max_steps {
        last_k = k;
        let obs = wire_observation(&env, k)?;
        send(&obs)?;
        let started = Instant::now();
        let mut last_send = Instant::now();
        let g = loop {
            let _ = rx_event.timed_wait(|_| {}, Duration::from_millis(10));
            let mut found = None;
            while let Ok(Some(s)) = guid_sub.receive() {
                let g = *s.payload();
                let usable = g.e2e == e2e_code::OK || g.e2e == e2e_code::OK_SOME_LOST;
                if usable && g.step == k as u8 {
                    found = Some(g);
                }
            }
            if let Some(g) = found {
                break g;
            }
            anyhow::ensure!(started.elapsed() < timeout, "no usable GUIDANCE for step {k} within {timeout:?}");
            if last_send.elapsed() >= retry {
                send(&obs)?;
                resent += 1;
                last_send = Instant::now();
            }
        };
        let row = StepRow {
            step: k,
            intervention: g.intervention != 0,
            authority: g.authority,
            applied_raw: (g.applied_angle_deg * 10.0).round() as i32,
            agent_raw: (g.agent_angle_deg * 10.0).round() as i32,
            faults: g.faults,
        };
        rows.push(row);
        let s = env.step(f64::from(alpha_from_angle_deg(g.applied_angle_deg)))?;
        if s.terminated || s.truncated {
            break;
        }
    }
    // End of episode: the ECU resets on a terminal observation.
    let mut term = wire_observation(&env, last_k + 1)?;
    term.episode_start = false;
    term.terminal = true;
    send(&term)?;
    Ok((rows, resent))
}
