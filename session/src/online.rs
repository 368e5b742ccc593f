//! Online fine-tuning (`hugdrl finetune --online`): the policy learns while
//! a session runs, and the ECU takes each new version over UDS between
//! episodes, as the paper's Experiment D learns during its guided episodes.
//!
//! The session is recorded as `hugdrl session` records one (the same log,
//! the same manifest). After each episode:
//!
//! 1. **Read back** that episode from the session's own log with
//!    [`crate::finetune::rebuild`], exactly as an offline fine-tune reads it:
//!    the transitions are the log's, so what was learned replays from it.
//! 2. **Learn**: its transitions join the base run's replay buffer (n-step,
//!    as the base stored its own), then `updates_per_transition` updates per
//!    transition with the chosen method (Hug-DRL: ω_I with k = the episode).
//! 3. **Export, sign, flash**: the int8 blob (the main job's quantiser),
//!    signed with the key, downloaded by the UDS tester into the ECU's
//!    inactive slot and checked and activated there. The ECU is
//!    [`EcuTarget::InProcess`] (firmware-core's ISO-TP endpoint and UDS
//!    server, with slots in memory: every frame of the download goes into
//!    the session log on 0x7E0/0x7E8 between the two episodes, 250 µs apart
//!    from 1 s after the episode's last GUIDANCE) or [`EcuTarget::Remote`],
//!    an ECU on a bus that `hugdrl flash`'s tester reaches (SocketCAN, the
//!    kernel's ISO-TP, an slcan line: the `ecu` process, the Cortex-M4
//!    image).
//! 4. **Switch** at the episode boundary: the next episode is driven by the
//!    blob the ECU activated (read from its slot), and the manifest records
//!    its weights id for that episode (`policy_id`), so the log replays
//!    step for step with the weights that drove each episode.
//!
//! The directory holds the session (`session.log`, `manifest.toml`), every
//! blob that drove under `weights/<id>.hgdl`, `online.csv` (per episode: the
//! weights id, reward, length, human steps, updates, the download's bytes
//! and frames, the weights id activated for the next), and the last
//! `checkpoint.bin` and `policy.hgdl`.

use crate::error::{Result, SessionError};
use crate::finetune::{add_episode, rebuild, update, LogInput};
use crate::record::{record_with, Between, Observer};
use crate::{EpisodeManifest, SessionPlan};
use can_bridge::diag::{public_key, sign_image, EcuDiag, Ed25519Verifier, FlashReport, FrameLink, RamSlots, Tester};
use can_bridge::diag::{FlashError, Transport, REQUEST_ID, RESPONSE_ID};
use can_log::candump::{CanId, LogFrame};
use firmware_core::isotp::IsoTpConfig;
use firmware_core::uds::{Slot, SlotStore, UdsConfig, UdsServer};
use hugdrl_rl::replay::{Batch, NStepWindow};
use hugdrl_rl::td3::Method;
use hugdrl_rl::train::Trainer;
use hugdrl_sim::human::HumanInput;
use hugdrl_sim::SimConfig;
use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Online fine-tuning settings.
#[derive(Clone, Debug)]
pub struct OnlineConfig {
    /// Base checkpoint (the deployed policy's training run).
    pub base: PathBuf,
    /// Output directory: the session and the fine-tune.
    pub out: PathBuf,
    /// The session's episodes (the reward is the base run's).
    pub plan: SessionPlan,
    /// Method of the updates.
    pub method: Method,
    /// Gradient updates per transition, after each episode.
    pub updates_per_transition: usize,
    /// The signing key's secret seed (`hugdrl key new`); the ECU holds its
    /// public key.
    pub key: [u8; 32],
    /// The ECU's SecurityAccess secret.
    pub secret: u32,
}

/// One episode of an online fine-tune.
#[derive(Clone, Debug, PartialEq)]
pub struct OnlineEpisode {
    /// Episode index.
    pub index: u64,
    /// The weights that drove it.
    pub weights_id: u32,
    /// Episodic reward.
    pub reward: f64,
    /// Control steps.
    pub steps: u32,
    /// Steps with I = 1.
    pub human_steps: u32,
    /// Gradient updates after it.
    pub updates: usize,
    /// The download after it (none after the last episode).
    pub flash: Option<FlashReport>,
    /// The weights learned after it (activated for the next episode).
    pub next_id: u32,
}

/// What an online fine-tune did.
#[derive(Clone, Debug, PartialEq)]
pub struct OnlineReport {
    /// Per episode.
    pub episodes: Vec<OnlineEpisode>,
    /// The start-up weights id.
    pub base_id: u32,
}

/// Classic CAN frames of a download, 250 µs apart in log time.
const FRAME_SPACING_US: u64 = 250;
/// The download starts this long after the episode's last GUIDANCE.
const DOWNLOAD_DELAY_US: u64 = 1_000_000;
/// Bytes of a slot of the in-memory ECU (the `ecu` process's).
const SLOT_BYTES: usize = 1 << 20;
/// The ECU's flow controls announce blocks of 32, as the `ecu` process's.
const BLOCK_SIZE: u8 = 32;

type Ecu = EcuDiag<RamSlots, Ed25519Verifier, { crate::SCRATCH }>;

/// A UDS tester that downloads an image into a slot and has the ECU check
/// and activate it ([`Tester::flash`], over any transport).
pub trait Flasher {
    /// The whole flash sequence for `image` into `slot`.
    ///
    /// # Errors
    /// The tester's [`FlashError`], naming the step.
    fn flash_image(&mut self, image: &[u8], slot: Slot, secret: u32) -> std::result::Result<FlashReport, FlashError>;
}

impl<T: Transport> Flasher for Tester<T> {
    fn flash_image(&mut self, image: &[u8], slot: Slot, secret: u32) -> std::result::Result<FlashReport, FlashError> {
        self.flash(image, slot, secret, |_, _| {})
    }
}

/// The ECU each new policy is downloaded into.
pub enum EcuTarget<'a> {
    /// firmware-core's endpoint and UDS server in this process, slots in
    /// memory; each download's frames go into the session log.
    InProcess,
    /// An ECU on a bus, through `tester`. A download goes into the slot the
    /// ECU does not drive: B first, A if the ECU refuses B as its active
    /// slot (0x70), then each time the other. The session log holds no
    /// frames of it (they are the bus's); the next episode is driven by the
    /// blob the ECU checked and activated.
    Remote(&'a mut dyn Flasher),
}

impl std::fmt::Debug for EcuTarget<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::InProcess => "InProcess",
            Self::Remote(_) => "Remote",
        })
    }
}

/// Where the downloads go, while the session runs.
enum Downloads<'a> {
    Local(Box<Ecu>),
    Remote { tester: &'a mut dyn Flasher, next: Slot },
}

/// The tester's link straight into the ECU's endpoint: a frame sent is
/// answered at once; every frame is kept for the log.
struct Loopback<'a> {
    ecu: &'a mut Ecu,
    queue: VecDeque<Vec<u8>>,
    wire: Vec<(u32, Vec<u8>)>,
    /// The seed's entropy (fixed per download: the log is reproducible).
    entropy: u32,
}

impl FrameLink for Loopback<'_> {
    fn send(&mut self, data: &[u8]) -> std::io::Result<()> {
        self.wire.push((REQUEST_ID, data.to_vec()));
        let now_us = self.wire.len() as u64 * FRAME_SPACING_US;
        for r in self.ecu.on_frame(now_us, data, self.entropy) {
            self.wire.push((RESPONSE_ID, r.clone()));
            self.queue.push_back(r);
        }
        Ok(())
    }
    fn recv(&mut self, _timeout: Duration) -> std::io::Result<Option<Vec<u8>>> {
        Ok(self.queue.pop_front())
    }
}

struct Learner<'a> {
    cfg: &'a OnlineConfig,
    t: Trainer,
    ecu: Downloads<'a>,
    sim: SimConfig,
    rows: Vec<OnlineEpisode>,
    batch: Batch,
}

impl Learner<'_> {
    /// Exports the trainer's policy into `weights/<id>.hgdl`; its blob and id.
    fn export(&mut self) -> Result<(Vec<u8>, u32)> {
        // The weights id is the CRC of the state's copy of the parameters.
        self.t.state.agent = self.t.agent.state();
        let tmp = self.cfg.out.join("weights/export.hgdl");
        let (blob, _) = hugdrl_rl::job::export(&self.t.float_policy(), &self.t.state, &tmp)?;
        let id = firmware_core::policy::Policy::<'_, { crate::SCRATCH }>::from_bytes(&blob)?.provenance().weights_id;
        let path = self.cfg.out.join(format!("weights/{id:08x}.hgdl"));
        std::fs::rename(&tmp, &path).map_err(|source| SessionError::Io { what: "writing", path, source })?;
        Ok((blob, id))
    }

    /// Learns from the ended episode as its log holds it; the updates run
    /// and the episode's steps with I = 1.
    fn learn(&mut self, ended: &EpisodeManifest) -> Result<(usize, u32)> {
        let c = self.t.state.config.clone();
        let (_, eps, issues) =
            rebuild(&self.cfg.out, &LogInput::default(), self.sim, c.observation, &self.t.state.norm)?;
        let e = eps.iter().find(|e| e.index == ended.index).ok_or_else(|| SessionError::Content {
            path: self.cfg.out.clone(),
            message: format!("episode {} is not in its own log", ended.index),
        })?;
        if !e.complete || !issues.intervention_mismatches.is_empty() {
            return Err(SessionError::Content {
                path: self.cfg.out.clone(),
                message: format!("episode {} does not rebuild from its own log: {issues:?}", ended.index),
            });
        }
        let mut window = NStepWindow::new(c.td3.n_step, c.td3.gamma);
        add_episode(&mut self.t.state.replay, &mut window, e);
        let updates = e.steps.len() * self.cfg.updates_per_transition;
        update(&mut self.t, updates, ended.index, &mut self.batch)?;
        Ok((updates, e.steps.iter().filter(|s| s.human).count() as u32))
    }
}

impl Observer for Learner<'_> {
    fn between_episodes(&mut self, ended: &EpisodeManifest, last: bool) -> Result<Between> {
        let (updates, human_steps) = self.learn(ended)?;
        let (blob, next_id) = self.export()?;
        let mut row = OnlineEpisode {
            index: ended.index,
            weights_id: 0,
            reward: ended.reward,
            steps: ended.steps,
            human_steps,
            updates,
            flash: None,
            next_id,
        };
        let mut between = Between::default();
        if !last {
            let image = sign_image(&blob, &self.cfg.key);
            let (report, between_) = match &mut self.ecu {
                Downloads::Local(ecu) => flash_local(ecu, &image, ended.index, self.cfg)?,
                Downloads::Remote { tester, next } => {
                    let flash = |t: &mut dyn Flasher, slot| t.flash_image(&image, slot, self.cfg.secret);
                    let report = match flash(&mut **tester, *next) {
                        Err(FlashError::Negative { service: "RequestDownload", nrc: 0x70 }) => {
                            *next = next.other();
                            flash(&mut **tester, *next)
                        }
                        other => other,
                    }
                    .map_err(|source| SessionError::Flash { episode: ended.index, source })?;
                    *next = next.other();
                    (report, Between { frames: Vec::new(), policy: Some(blob) })
                }
            };
            between = between_;
            row.flash = Some(report);
        }
        self.rows.push(row);
        Ok(between)
    }
}

/// Downloads `image` into the in-process ECU's inactive slot; the frames
/// and the blob it activated at the boundary.
fn flash_local(ecu: &mut Ecu, image: &[u8], episode: u64, cfg: &OnlineConfig) -> Result<(FlashReport, Between)> {
    let slot = ecu.server.active().other();
    let entropy = (episode as u32).wrapping_mul(0x9E37_79B9) ^ 0x5EED;
    let link = Loopback { ecu, queue: VecDeque::new(), wire: Vec::new(), entropy };
    let mut tester = Tester::new(link, IsoTpConfig::CLASSIC);
    let report =
        tester.flash(image, slot, cfg.secret, |_, _| {}).map_err(|source| SessionError::Flash { episode, source })?;
    let wire = tester.into_link().wire;
    let frames = wire
        .into_iter()
        .enumerate()
        .map(|(i, (id, data))| {
            let at = DOWNLOAD_DELAY_US + i as u64 * FRAME_SPACING_US;
            (at, LogFrame::Data { id: CanId::Standard(id as u16), data, len8_dlc: None })
        })
        .collect();
    // The episode boundary: the ECU switches to the slot it checked.
    let (active, len) = ecu.server.take_activation().ok_or_else(|| SessionError::Content {
        path: cfg.out.clone(),
        message: format!("the download after episode {episode} was not activated"),
    })?;
    let policy = Some(ecu.server.store().read(active).get(..len).unwrap_or(&[]).to_vec());
    Ok((report, Between { frames, policy }))
}

/// Records the session with `human`, learning after each episode and
/// flashing the new weights into `target` between episodes; writes
/// everything into `cfg.out`.
///
/// # Errors
/// The base, the session, the learning, a download or I/O.
pub fn finetune_online<H: HumanInput>(
    cfg: &OnlineConfig,
    human: H,
    device: &candle_core::Device,
    target: EcuTarget<'_>,
) -> Result<OnlineReport> {
    let mut t = Trainer::resume(&cfg.base, device)?;
    t.state.config.method = cfg.method;
    let sim = SimConfig { reward: t.state.config.reward, ..cfg.plan.sim };
    let plan = SessionPlan { sim, ..cfg.plan };
    let weights = cfg.out.join("weights");
    std::fs::create_dir_all(&weights).map_err(|source| SessionError::Io { what: "creating", path: weights, source })?;
    let ecu = match target {
        EcuTarget::InProcess => {
            let server = UdsServer::new(
                UdsConfig { secret: cfg.secret, ..UdsConfig::DEFAULT },
                RamSlots::new(SLOT_BYTES),
                Ed25519Verifier::new(public_key(&cfg.key)),
                Slot::A,
            );
            Downloads::Local(Box::new(EcuDiag::new(
                IsoTpConfig { block_size: BLOCK_SIZE, ..IsoTpConfig::CLASSIC },
                server,
            )))
        }
        EcuTarget::Remote(tester) => Downloads::Remote { tester, next: Slot::B },
    };
    let mut learner = Learner { cfg, t, ecu, sim, rows: Vec::new(), batch: Batch::default() };
    let (start_blob, base_id) = learner.export()?;
    let m = record_with(&cfg.out, &start_blob, human, &plan, None, &mut learner)?;
    // Each row's weights: those the manifest records as having driven.
    let mut rows = learner.rows;
    for (row, e) in rows.iter_mut().zip(&m.episodes) {
        row.weights_id = e.weights_id(&m);
    }
    learner.t.set_checkpoint(cfg.out.join("checkpoint.bin"));
    learner.t.save()?;
    if let Some(last) = rows.last() {
        let from = cfg.out.join(format!("weights/{:08x}.hgdl", last.next_id));
        let to = cfg.out.join("policy.hgdl");
        std::fs::copy(&from, &to).map_err(|source| SessionError::Io { what: "writing", path: to, source })?;
    }
    write_csv(&cfg.out, &rows)?;
    Ok(OnlineReport { episodes: rows, base_id })
}

fn write_csv(dir: &Path, rows: &[OnlineEpisode]) -> Result<()> {
    let mut s = String::from("episode,weights_id,reward,steps,human_steps,updates,flash_bytes,flash_frames,next_id\n");
    for r in rows {
        let (bytes, frames) = r.flash.map_or((0, 0), |f| (f.bytes, f.frames));
        let _ = writeln!(
            s,
            "{},{:08x},{:.5},{},{},{},{bytes},{frames},{:08x}",
            r.index, r.weights_id, r.reward, r.steps, r.human_steps, r.updates, r.next_id
        );
    }
    hugdrl_sim::io::write_atomic(&dir.join("online.csv"), s.as_bytes())?;
    Ok(())
}

/// Drives each episode with the weights an online session's manifest names
/// for it (`weights/<id>.hgdl` beside it), so that re-driving the session
/// with its logged wheel (`hugdrl session --human log --wheel-log DIR`)
/// equals it step for step.
#[derive(Debug)]
pub struct EpisodeWeights {
    dir: PathBuf,
    ids: Vec<u32>,
}

impl EpisodeWeights {
    /// The weights of the session in `dir`; `None` where one set of weights
    /// drove every episode.
    ///
    /// # Errors
    /// The manifest.
    pub fn open(dir: &Path) -> Result<Option<Self>> {
        let m = crate::Manifest::load(&dir.join("manifest.toml"))?;
        if m.episodes.iter().all(|e| e.policy_id.is_none()) {
            return Ok(None);
        }
        Ok(Some(Self { dir: dir.to_path_buf(), ids: m.episodes.iter().map(|e| e.weights_id(&m)).collect() }))
    }

    /// The weights id that drove episode `k`.
    #[must_use]
    pub fn id(&self, k: usize) -> Option<u32> {
        self.ids.get(k).copied()
    }

    /// The blob of weights `id`.
    ///
    /// # Errors
    /// The file is missing or unreadable.
    pub fn blob(&self, id: u32) -> Result<Vec<u8>> {
        let path = self.dir.join(format!("weights/{id:08x}.hgdl"));
        std::fs::read(&path).map_err(|source| SessionError::Io { what: "reading", path, source })
    }
}

impl Observer for EpisodeWeights {
    fn between_episodes(&mut self, ended: &EpisodeManifest, _last: bool) -> Result<Between> {
        let next = usize::try_from(ended.index).ok().and_then(|k| self.id(k + 1));
        Ok(Between { frames: Vec::new(), policy: next.map(|id| self.blob(id)).transpose()? })
    }
}
