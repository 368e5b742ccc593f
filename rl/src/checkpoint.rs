//! Checkpoints: everything a resumed run needs, postcard-encoded behind a
//! magic with its format digit and a CRC-32, written atomically.

use crate::config::TrainConfig;
use crate::error::CheckpointError;
use crate::log::EpisodeLog;
use crate::replay::Replay;
use crate::td3::AgentState;
use hugdrl_sim::rng::Rng;
use hugdrl_sim::Normaliser;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Checkpoint file magic: "HGDLCKP" and the format version digit. Bump the
/// digit whenever `TrainState` changes (postcard is not self-describing).
const CHECKPOINT_MAGIC: &[u8; 8] = b"HGDLCKPA";

/// Whether `bytes` start as a checkpoint of any format version (the magic
/// without its version digit): how `hugdrl eval` tells a checkpoint from a
/// weight blob.
#[must_use]
pub fn is_checkpoint(bytes: &[u8]) -> bool {
    bytes.starts_with(&CHECKPOINT_MAGIC[..7])
}

/// Everything a resumed run needs.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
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
    pub replay: Replay,
    /// Observation normalisation.
    pub norm: Normaliser,
    /// Per-episode log.
    pub log: Vec<EpisodeLog>,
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
/// I/O, a wrong magic, a CRC mismatch or a decoding error, naming the file.
pub fn load_checkpoint(path: &Path) -> Result<TrainState, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        what: "reading",
        path: path.to_path_buf(),
        source,
    })?;
    let body_len = bytes.len().checked_sub(4).filter(|&n| n >= CHECKPOINT_MAGIC.len());
    let Some(body_len) = body_len else { return Err(CheckpointError::TooShort { path: path.to_path_buf() }) };
    let (body, crc) = bytes.split_at(body_len);
    if !body.starts_with(CHECKPOINT_MAGIC) {
        if body.starts_with(&CHECKPOINT_MAGIC[..7]) {
            return Err(CheckpointError::Format {
                path: path.to_path_buf(),
                found: char::from(body[7]),
                expected: char::from(CHECKPOINT_MAGIC[7]),
            });
        }
        return Err(CheckpointError::Magic { path: path.to_path_buf(), magic: body[..8].to_vec() });
    }
    let want = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let got = firmware_core::crc::crc32(body);
    if want != got {
        return Err(CheckpointError::Crc { path: path.to_path_buf(), stored: want, computed: got });
    }
    postcard::from_bytes(&body[CHECKPOINT_MAGIC.len()..])
        .map_err(|source| CheckpointError::Decode { path: path.to_path_buf(), source })
}
