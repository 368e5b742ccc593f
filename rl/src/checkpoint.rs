//! Checkpoints: everything a resumed run needs, postcard-encoded behind a
//! magic with its format digit and a CRC-32, written atomically.

use crate::config::TrainConfig;
use crate::error::CheckpointError;
use crate::log::EpisodeLog;
use crate::replay::{Replay, ReplayFormatA};
use crate::td3::AgentState;
use hugdrl_sim::rng::Rng;
use hugdrl_sim::Normaliser;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Checkpoint file magic: "HGDLCKP" and the format version digit. Bump the
/// digit whenever `TrainState` changes (postcard is not self-describing).
/// B: the replay's observations coded as bytes where they allow it.
/// C: [`TrainConfig::quant_aware`].
const CHECKPOINT_MAGIC: &[u8; 8] = b"HGDLCKPC";

/// The oldest format digit [`load_checkpoint`] reads: A, whose replay held
/// every observation as f32 (read into today's store, coded where it can).
const OLDEST_FORMAT: u8 = b'A';

/// Whether `bytes` start as a checkpoint of any format version (the magic
/// without its version digit): how `hugdrl eval` tells a checkpoint from a
/// weight blob.
#[must_use]
pub fn is_checkpoint(bytes: &[u8]) -> bool {
    bytes.starts_with(&CHECKPOINT_MAGIC[..7])
}

/// Everything a resumed run needs.
pub type TrainState = TrainStateOf<Replay>;

/// [`TrainState`] over the replay's and the settings' stored forms (what
/// changed between the checkpoint formats).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainStateOf<R, C = TrainConfig> {
    /// The run's settings (a resume must use the same).
    pub config: C,
    /// Next episode index.
    pub episode: u64,
    /// Environment steps taken.
    pub steps: u64,
    /// Current exploration σ.
    pub explore_sd: f32,
    /// Exploration-noise stream.
    pub rng_explore: Rng,
    /// Minibatch and target-noise stream.
    pub rng_update: Rng,
    /// Networks and optimisers.
    pub agent: AgentState,
    /// Replay (DRL) or the aggregated data set (imitation).
    pub replay: R,
    /// Observation normalisation.
    pub norm: Normaliser,
    /// Per-episode log.
    pub log: Vec<EpisodeLog>,
}

/// [`TrainConfig`] as formats A and B stored it: without
/// [`TrainConfig::quant_aware`] (such a run trained in float).
#[derive(Deserialize)]
#[cfg_attr(test, derive(Serialize))]
// serde ignores a field not named here, so a test reads one from today's TOML.
struct TrainConfigB {
    env: crate::config::EnvKind,
    method: crate::td3::Method,
    observation: hugdrl_sim::ObsKind,
    scenario: usize,
    proficiency: hugdrl_sim::human::Proficiency,
    qualification: hugdrl_sim::human::Qualification,
    guidance_mode: hugdrl_sim::human::GuidanceMode,
    reward: hugdrl_sim::reward::RewardConfig,
    augment: hugdrl_sim::SpawnAugment,
    mirror: f64,
    episodes: u64,
    max_steps: u64,
    seed: u64,
    pretrain: bool,
    checkpoint_every: u64,
    td3: crate::td3::Td3Config,
    guidance: crate::td3::GuidanceConfig,
    imitation: crate::config::ImitationConfig,
}

impl From<TrainConfigB> for TrainConfig {
    fn from(c: TrainConfigB) -> Self {
        Self {
            env: c.env,
            method: c.method,
            observation: c.observation,
            scenario: c.scenario,
            proficiency: c.proficiency,
            qualification: c.qualification,
            guidance_mode: c.guidance_mode,
            reward: c.reward,
            augment: c.augment,
            mirror: c.mirror,
            episodes: c.episodes,
            max_steps: c.max_steps,
            seed: c.seed,
            pretrain: c.pretrain,
            quant_aware: false,
            checkpoint_every: c.checkpoint_every,
            td3: c.td3,
            guidance: c.guidance,
            imitation: c.imitation,
        }
    }
}

impl<R, C> TrainStateOf<R, C> {
    fn map<S, D>(self, f: impl FnOnce(R) -> S, g: impl FnOnce(C) -> D) -> TrainStateOf<S, D> {
        TrainStateOf {
            config: g(self.config),
            episode: self.episode,
            steps: self.steps,
            explore_sd: self.explore_sd,
            rng_explore: self.rng_explore,
            rng_update: self.rng_update,
            agent: self.agent,
            replay: f(self.replay),
            norm: self.norm,
            log: self.log,
        }
    }
}

/// Writes a checkpoint atomically.
///
/// # Errors
/// I/O.
pub fn save_checkpoint(path: &Path, st: &TrainState) -> Result<(), CheckpointError> {
    let mut bytes = CHECKPOINT_MAGIC.to_vec();
    bytes.extend(postcard::to_allocvec(st).map_err(CheckpointError::Encode)?);
    let crc = firmware_core::crc::crc32(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    hugdrl_sim::io::write_atomic(path, &bytes).map_err(|source| CheckpointError::Io {
        what: "writing",
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a checkpoint.
///
/// # Errors
/// I/O, a wrong magic, a format older than A (`OLDEST_FORMAT`) or newer than
/// this hugdrl's, a CRC mismatch or a decoding error, naming the file.
pub fn load_checkpoint(path: &Path) -> Result<TrainState, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        what: "reading",
        path: path.to_path_buf(),
        source,
    })?;
    let body_len = bytes.len().checked_sub(4).filter(|&n| n >= CHECKPOINT_MAGIC.len());
    let Some(body_len) = body_len else { return Err(CheckpointError::TooShort { path: path.to_path_buf() }) };
    let (body, crc) = bytes.split_at(body_len);
    if !is_checkpoint(body) {
        return Err(CheckpointError::Magic { path: path.to_path_buf(), magic: body[..8].to_vec() });
    }
    let digit = body[7];
    if !(OLDEST_FORMAT..=CHECKPOINT_MAGIC[7]).contains(&digit) {
        return Err(CheckpointError::Format {
            path: path.to_path_buf(),
            found: char::from(digit),
            oldest: char::from(OLDEST_FORMAT),
            newest: char::from(CHECKPOINT_MAGIC[7]),
        });
    }
    let want = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let got = firmware_core::crc::crc32(body);
    if want != got {
        return Err(CheckpointError::Crc { path: path.to_path_buf(), stored: want, computed: got });
    }
    let payload = &body[CHECKPOINT_MAGIC.len()..];
    let decoded = match digit {
        b'A' => postcard::from_bytes::<TrainStateOf<ReplayFormatA, TrainConfigB>>(payload)
            .map(|st| st.map(Replay::from, TrainConfig::from)),
        b'B' => postcard::from_bytes::<TrainStateOf<Replay, TrainConfigB>>(payload)
            .map(|st| st.map(|r| r, TrainConfig::from)),
        _ => postcard::from_bytes(payload),
    };
    decoded.map_err(|source| CheckpointError::Decode { path: path.to_path_buf(), source })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::{Batch, Transition};

    fn state_with(replay: Replay) -> TrainState {
        let t = crate::train::Trainer::new(TrainConfig::default(), &candle_core::Device::Cpu).expect("trainer");
        TrainState { replay, ..t.state }
    }

    fn every_row(r: &Replay) -> Batch {
        let mut b = Batch::default();
        r.gather_into(&(0..r.len()).collect::<Vec<_>>(), &mut b);
        b
    }

    fn write_raw(path: &Path, magic: &[u8], payload: &[u8]) {
        let mut bytes = magic.to_vec();
        bytes.extend_from_slice(payload);
        let crc = firmware_core::crc::crc32(&bytes);
        bytes.extend_from_slice(&crc.to_le_bytes());
        std::fs::write(path, bytes).expect("write");
    }

    /// A format-A checkpoint (f32 rows) loads into today's replay, coded
    /// where the values allow it, with every row as it was; a format-B one
    /// (no `quant_aware`) loads as a float run; a digit beyond this build's
    /// is refused by name.
    #[test]
    fn formats_a_and_b_load_and_a_newer_one_is_refused() {
        use hugdrl_sim::observe::category as c;
        let mut image = Replay::new(16, 30);
        for k in 0..20 {
            let row: Vec<f32> = (0..30).map(|j| if (j + k) % 3 == 0 { c::VEHICLE } else { c::ROAD }).collect();
            image.push(Transition {
                obs: &row,
                action: 0.5,
                reward: -1.0,
                done: k == 19,
                next_obs: &row,
                human: k % 2 == 0,
                steps: 1,
            });
        }
        let st = state_with(image);
        let dir = hugdrl_sim::io::scratch_dir("checkpoint-format-a").expect("scratch");
        let old = dir.join("a.bin");
        let legacy = st.clone().map(|r| r.to_format_a(), |c| legacy_config(&c));
        write_raw(&old, b"HGDLCKPA", &postcard::to_allocvec(&legacy).expect("encode"));
        let back = load_checkpoint(&old).expect("format A loads");
        assert!(back.replay.is_coded());
        assert_eq!(every_row(&back.replay), every_row(&st.replay));
        assert_eq!((back.replay.len(), back.replay.human_count()), (16, 8));
        assert_eq!(back.agent.nets, st.agent.nets);

        let b = dir.join("b.bin");
        let legacy = st.clone().map(|r| r, |c| legacy_config(&c));
        write_raw(&b, b"HGDLCKPB", &postcard::to_allocvec(&legacy).expect("encode"));
        let from_b = load_checkpoint(&b).expect("format B loads");
        assert_eq!(from_b.replay, st.replay);
        assert_eq!(from_b.config, st.config);
        assert!(std::fs::metadata(&b).expect("b").len() < std::fs::metadata(&old).expect("a").len());

        let now = dir.join("c.bin");
        let mut qat = st.clone();
        qat.config.quant_aware = true;
        save_checkpoint(&now, &qat).expect("save");
        let again = load_checkpoint(&now).expect("format C loads");
        assert_eq!((again.replay, again.config), (qat.replay, qat.config));

        let newer = dir.join("d.bin");
        write_raw(&newer, b"HGDLCKPD", &[0; 16]);
        let e = load_checkpoint(&newer).expect_err("format D").to_string();
        assert!(e.contains("d.bin: checkpoint format D (this hugdrl reads formats A to C)"), "{e}");
    }

    /// `c` as formats A and B stored it (`quant_aware` is false in every
    /// test that writes one), through its TOML form.
    fn legacy_config(c: &TrainConfig) -> TrainConfigB {
        assert!(!c.quant_aware);
        toml::from_str(&toml::to_string(c).expect("toml")).expect("a format-B configuration")
    }
}
