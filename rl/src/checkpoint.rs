//! Checkpoints: everything a resumed run needs, postcard-encoded behind a
//! magic with its format digit and a CRC-32, written atomically.

use crate::config::TrainConfig;
use crate::log::EpisodeLog;
use crate::replay::Replay;
use crate::td3::AgentState;
use anyhow::Context as _;
use hugdrl_sim::rng::Rng;
use hugdrl_sim::Normaliser;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Checkpoint file magic: "HGDLCKP" and the format version digit. Bump the
/// digit whenever `TrainState` changes (postcard is not self-describing).
const CHECKPOINT_MAGIC: &[u8; 8] = b"HGDLCKPA";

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
pub fn save_checkpoint(path: &Path, st: &TrainState) -> anyhow::Result<()> {
    let mut bytes = CHECKPOINT_MAGIC.to_vec();
    bytes.extend(postcard::to_allocvec(st).context("encoding the checkpoint")?);
    let crc = firmware_core::crc::crc32(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    hugdrl_sim::io::write_atomic(path, &bytes).with_context(|| format!("writing checkpoint {}", path.display()))
}

/// Reads a checkpoint.
///
/// # Errors
/// I/O, a wrong magic, a CRC mismatch or a decoding error, naming the file.
pub fn load_checkpoint(path: &Path) -> anyhow::Result<TrainState> {
    let bytes = std::fs::read(path).with_context(|| format!("reading checkpoint {}", path.display()))?;
    let body_len = bytes.len().checked_sub(4).filter(|&n| n >= CHECKPOINT_MAGIC.len());
    let Some(body_len) = body_len else { anyhow::bail!("{}: too short for a checkpoint", path.display()) };
    let (body, crc) = bytes.split_at(body_len);
    if !body.starts_with(CHECKPOINT_MAGIC) {
        if body.starts_with(&CHECKPOINT_MAGIC[..7]) {
            anyhow::bail!(
                "{}: checkpoint format {} (this hugdrl reads format {}); resume it with the hugdrl that wrote it",
                path.display(),
                char::from(body[7]),
                char::from(CHECKPOINT_MAGIC[7])
            );
        }
        anyhow::bail!("{}: not a hugdrl checkpoint (magic {:?})", path.display(), &body[..8]);
    }
    let want = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let got = firmware_core::crc::crc32(body);
    if want != got {
        anyhow::bail!("{}: checkpoint CRC mismatch (stored {want:#010x}, computed {got:#010x})", path.display());
    }
    postcard::from_bytes(&body[CHECKPOINT_MAGIC.len()..])
        .with_context(|| format!("decoding checkpoint {}", path.display()))
}
