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
use std::io::{BufWriter, Write};
use std::path::Path;

/// Checkpoint file magic: "HGDLCKP" and the format version digit. Bump the
/// digit whenever `TrainState` changes (postcard is not self-describing).
/// B: the replay's observations coded as bytes where they allow it.
/// C: [`TrainConfig::quant_aware`].
/// D: the actor's learned activation ranges ([`AgentState::act_ranges`]).
const CHECKPOINT_MAGIC: &[u8; 8] = b"HGDLCKPD";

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

/// [`TrainState`] over the replay's, the settings' and the agent's stored
/// forms (what changed between the checkpoint formats).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainStateOf<R, C = TrainConfig, A = AgentState> {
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
    pub agent: A,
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

/// [`AgentState`] as formats A to C stored it: without
/// [`AgentState::act_ranges`] (a quantisation-aware run of those formats
/// learned no activation ranges; resumed, it learns them from its next
/// batch on).
#[derive(Deserialize)]
#[cfg_attr(test, derive(Serialize))]
struct AgentStateC {
    nets: Vec<Vec<Vec<f32>>>,
    opts: Vec<hugdrl_nn::Adam>,
    updates: u64,
}

impl From<AgentStateC> for AgentState {
    fn from(a: AgentStateC) -> Self {
        Self { nets: a.nets, opts: a.opts, updates: a.updates, act_ranges: Vec::new() }
    }
}

impl<R, C, A> TrainStateOf<R, C, A> {
    fn map<S, D, B>(
        self,
        f: impl FnOnce(R) -> S,
        g: impl FnOnce(C) -> D,
        h: impl FnOnce(A) -> B,
    ) -> TrainStateOf<S, D, B> {
        TrainStateOf {
            config: g(self.config),
            episode: self.episode,
            steps: self.steps,
            explore_sd: self.explore_sd,
            rng_explore: self.rng_explore,
            rng_update: self.rng_update,
            agent: h(self.agent),
            replay: f(self.replay),
            norm: self.norm,
            log: self.log,
        }
    }
}

/// Writes a checkpoint atomically: the magic, postcard's encoding and the
/// CRC-32 of both, streamed into the file through a 1 MiB buffer (a
/// paper-CNN run's state is about 0.4 GB at 50 000 steps: encoded into one
/// buffer first, a save needed twice that and copied it as the buffer grew).
///
/// # Errors
/// I/O.
pub fn save_checkpoint(path: &Path, st: &TrainState) -> Result<(), CheckpointError> {
    let io = |source| CheckpointError::Io { what: "writing", path: path.to_path_buf(), source };
    let write = |f: &mut std::fs::File| match write_state(f, st) {
        Ok(()) => Ok(()),
        Err(WriteFailure::Io(e)) => Err(io(e)),
        Err(WriteFailure::Encode(e)) => Err(CheckpointError::Encode(e)),
    };
    hugdrl_sim::io::write_atomic_with(path, write, io)
}

/// The buffer between postcard, which writes a byte or a value at a time,
/// and the CRC and the file.
const WRITE_BUFFER: usize = 1 << 20;

/// Why [`write_state`] stopped.
#[derive(Debug)]
enum WriteFailure {
    Io(std::io::Error),
    Encode(postcard::Error),
}

/// The checkpoint's bytes into `out`.
fn write_state<W: Write>(out: W, st: &TrainState) -> Result<(), WriteFailure> {
    let mut w = BufWriter::with_capacity(WRITE_BUFFER, CrcWriter { out, crc: crc32fast::Hasher::new(), error: None });
    let encoded = w
        .write_all(CHECKPOINT_MAGIC)
        .map_err(WriteFailure::Io)
        .and_then(|()| postcard::to_io(st, &mut w).map(|_| ()).map_err(WriteFailure::Encode))
        .and_then(|()| w.flush().map_err(WriteFailure::Io));
    // postcard reports a failed write as a full buffer: the writer kept the cause.
    if let Some(e) = w.get_mut().error.take() {
        return Err(WriteFailure::Io(e));
    }
    encoded?;
    // Flushed: taking the writer back cannot fail.
    let CrcWriter { mut out, crc, .. } = w.into_inner().map_err(|e| WriteFailure::Io(e.into_error()))?;
    out.write_all(&crc.finalize().to_le_bytes()).map_err(WriteFailure::Io)
}

/// Passes bytes to `out` and keeps their CRC-32 (IEEE, as
/// `firmware_core::crc::crc32`, whose 16-entry table the ECU's flash
/// wants: `crc32fast` folds with carry-less multiplies, 0.01 s against
/// 0.73 s over a 173 MB checkpoint), and the first write error.
struct CrcWriter<W> {
    out: W,
    crc: crc32fast::Hasher,
    error: Option<std::io::Error>,
}

impl<W: Write> Write for CrcWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self.out.write(buf) {
            Ok(n) => {
                self.crc.update(&buf[..n]);
                Ok(n)
            }
            Err(e) => {
                let kind = e.kind();
                self.error.get_or_insert(e);
                Err(kind.into())
            }
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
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
    let got = crc32fast::hash(body);
    if want != got {
        return Err(CheckpointError::Crc { path: path.to_path_buf(), stored: want, computed: got });
    }
    let payload = &body[CHECKPOINT_MAGIC.len()..];
    let decoded = match digit {
        b'A' => postcard::from_bytes::<TrainStateOf<ReplayFormatA, TrainConfigB, AgentStateC>>(payload)
            .map(|st| st.map(Replay::from, TrainConfig::from, AgentState::from)),
        b'B' => postcard::from_bytes::<TrainStateOf<Replay, TrainConfigB, AgentStateC>>(payload)
            .map(|st| st.map(|r| r, TrainConfig::from, AgentState::from)),
        b'C' => postcard::from_bytes::<TrainStateOf<Replay, TrainConfig, AgentStateC>>(payload)
            .map(|st| st.map(|r| r, |c| c, AgentState::from)),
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
    /// (no `quant_aware`) loads as a float run; a format-C one (no
    /// activation ranges) with none learned; a digit beyond this build's
    /// is refused by name.
    #[test]
    fn formats_a_to_c_load_and_a_newer_one_is_refused() {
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
        let legacy = st.clone().map(|r| r.to_format_a(), |c| legacy_config(&c), legacy_agent);
        write_raw(&old, b"HGDLCKPA", &postcard::to_allocvec(&legacy).expect("encode"));
        let back = load_checkpoint(&old).expect("format A loads");
        assert!(back.replay.is_coded());
        assert_eq!(every_row(&back.replay), every_row(&st.replay));
        assert_eq!((back.replay.len(), back.replay.human_count()), (16, 8));
        assert_eq!(back.agent.nets, st.agent.nets);

        let b = dir.join("b.bin");
        let legacy = st.clone().map(|r| r, |c| legacy_config(&c), legacy_agent);
        write_raw(&b, b"HGDLCKPB", &postcard::to_allocvec(&legacy).expect("encode"));
        let from_b = load_checkpoint(&b).expect("format B loads");
        assert_eq!(from_b.replay, st.replay);
        assert_eq!(from_b.config, st.config);
        assert!(std::fs::metadata(&b).expect("b").len() < std::fs::metadata(&old).expect("a").len());

        let mut qat = st.clone();
        qat.config.quant_aware = true;
        let c = dir.join("c.bin");
        write_raw(
            &c,
            b"HGDLCKPC",
            &postcard::to_allocvec(&qat.clone().map(|r| r, |c| c, legacy_agent)).expect("encode"),
        );
        let from_c = load_checkpoint(&c).expect("format C loads");
        assert_eq!((&from_c.replay, &from_c.config), (&qat.replay, &qat.config));
        assert!(from_c.agent.act_ranges.is_empty());

        let now = dir.join("d.bin");
        qat.agent.act_ranges = vec![vec![Some((0.0, 1.5)), None], vec![Some((-0.5, 2.0)), None]];
        save_checkpoint(&now, &qat).expect("save");
        let again = load_checkpoint(&now).expect("format D loads");
        assert_eq!((again.replay, again.config, again.agent), (qat.replay, qat.config, qat.agent));

        let newer = dir.join("e.bin");
        write_raw(&newer, b"HGDLCKPE", &[0; 16]);
        let e = load_checkpoint(&newer).expect_err("format E").to_string();
        assert!(e.contains("e.bin: checkpoint format E (this hugdrl reads formats A to D)"), "{e}");
    }

    /// The streamed checkpoint is byte for byte the magic, postcard's
    /// encoding in one buffer and the ECU's CRC-32 of both, so every
    /// checkpoint written before still loads; a failed write reports the
    /// writer's own error, not postcard's "buffer full".
    #[test]
    fn a_streamed_checkpoint_is_the_buffered_encoding_and_a_failed_write_names_its_cause() {
        // Rows of distinct values (stored as f32), about 2.6 MB with the nets: the
        // encoding passes through the buffer more than once.
        let mut replay = Replay::new(10_000, 30);
        for k in 0..10_000 {
            let row: Vec<f32> = (0..30).map(|j| k as f32 * 1e-3 + j as f32).collect();
            let t = Transition {
                obs: &row,
                action: 0.1,
                reward: 0.5,
                done: k % 7 == 0,
                next_obs: &row,
                human: k % 3 == 0,
                steps: 1,
            };
            replay.push(t);
        }
        let st = state_with(replay);
        let mut streamed = Vec::new();
        write_state(&mut streamed, &st).expect("write");
        let mut buffered = CHECKPOINT_MAGIC.to_vec();
        buffered.extend(postcard::to_allocvec(&st).expect("encode"));
        let crc = firmware_core::crc::crc32(&buffered);
        buffered.extend_from_slice(&crc.to_le_bytes());
        assert!(streamed.len() > 2 * WRITE_BUFFER, "through the buffer more than once: {} bytes", streamed.len());
        assert_eq!(streamed, buffered);

        /// Takes `left` bytes, then fails as a full disk does.
        struct Full {
            left: usize,
        }
        impl Write for Full {
            fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
                if self.left == 0 {
                    return Err(std::io::Error::new(std::io::ErrorKind::StorageFull, "no space left on the disk"));
                }
                let n = buf.len().min(self.left);
                self.left -= n;
                Ok(n)
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        for left in [0, 100, streamed.len() / 2, streamed.len() - 2] {
            match write_state(Full { left }, &st) {
                Err(WriteFailure::Io(e)) => {
                    assert_eq!(e.kind(), std::io::ErrorKind::StorageFull, "{left}: {e}");
                    assert!(e.to_string().contains("no space left"), "{left}: {e}");
                }
                other => panic!("{left} bytes of room: {other:?}"),
            }
        }
        assert!(write_state(Full { left: streamed.len() }, &st).is_ok());
    }

    /// `a` as formats A to C stored it (no activation ranges).
    fn legacy_agent(a: AgentState) -> AgentStateC {
        assert!(a.act_ranges.is_empty());
        AgentStateC { nets: a.nets, opts: a.opts, updates: a.updates }
    }

    /// `c` as formats A and B stored it (`quant_aware` is false in every
    /// test that writes one), through its TOML form.
    fn legacy_config(c: &TrainConfig) -> TrainConfigB {
        assert!(!c.quant_aware);
        toml::from_str(&toml::to_string(c).expect("toml")).expect("a format-B configuration")
    }
}
