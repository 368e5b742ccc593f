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
const CHECKPOINT_MAGIC: &[u8; 8] = b"HGDLCKPB";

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

/// [`TrainState`] over the replay's stored form (only the replay changed
/// between the checkpoint formats).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainStateOf<R> {
    /// The run's settings (a resume must use the same).
    pub config: TrainConfig,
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

impl<R> TrainStateOf<R> {
    fn map_replay<S>(self, f: impl FnOnce(R) -> S) -> TrainStateOf<S> {
        TrainStateOf {
            config: self.config,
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
    let decoded = if digit == OLDEST_FORMAT {
        postcard::from_bytes::<TrainStateOf<ReplayFormatA>>(payload).map(|st| st.map_replay(Replay::from))
    } else {
        postcard::from_bytes(payload)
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
    /// where the values allow it, with every row as it was; a digit beyond
    /// this build's is refused by name.
    #[test]
    fn a_format_a_checkpoint_loads_and_a_newer_one_is_refused() {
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
        let legacy = st.clone().map_replay(|r| r.to_format_a());
        write_raw(&old, b"HGDLCKPA", &postcard::to_allocvec(&legacy).expect("encode"));
        let back = load_checkpoint(&old).expect("format A loads");
        assert!(back.replay.is_coded());
        assert_eq!(every_row(&back.replay), every_row(&st.replay));
        assert_eq!((back.replay.len(), back.replay.human_count()), (16, 8));
        assert_eq!(back.agent.nets, st.agent.nets);

        let now = dir.join("b.bin");
        save_checkpoint(&now, &st).expect("save");
        let again = load_checkpoint(&now).expect("format B loads");
        assert_eq!(again.replay, st.replay);
        assert!(std::fs::metadata(&now).expect("b").len() < std::fs::metadata(&old).expect("a").len());

        let newer = dir.join("c.bin");
        write_raw(&newer, b"HGDLCKPC", &[0; 16]);
        let e = load_checkpoint(&newer).expect_err("format C").to_string();
        assert!(e.contains("c.bin: checkpoint format C (this hugdrl reads formats A to B)"), "{e}");
    }
}
