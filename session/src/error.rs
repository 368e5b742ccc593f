//! Why a session could not be recorded, read or fine-tuned from: one error
//! type for the crate, each variant naming the file, the line, the frame or
//! the step.

use std::path::PathBuf;

/// An error of hugdrl-session.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// Reading a file or creating a directory.
    #[error("{what} {}: {source}", path.display())]
    Io {
        /// "reading" or "creating".
        what: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Writing a file (the message names it).
    #[error(transparent)]
    Write(#[from] std::io::Error),
    /// A manifest that does not parse.
    #[error("{}:{line}: {message}", path.display())]
    Manifest {
        /// The file.
        path: PathBuf,
        /// Line, from 1 (0: unknown).
        line: usize,
        /// The parser's message.
        message: String,
    },
    /// A manifest of another format.
    #[error("{}: format {found:?}, expected {expected:?}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// Its `format`.
        found: String,
        /// The format this build reads.
        expected: &'static str,
    },
    /// Encoding the manifest as TOML.
    #[error("encoding the manifest: {0}")]
    ManifestToml(#[from] toml::ser::Error),
    /// A value no frame can carry.
    #[error(transparent)]
    Encode(#[from] firmware_core::wire::EncodeError),
    /// A frame that does not decode.
    #[error(transparent)]
    Decode(#[from] firmware_core::wire::DecodeError),
    /// A candump line that does not parse.
    #[error(transparent)]
    Log(#[from] can_log::candump::LogError),
    /// The policy blob does not validate.
    #[error(transparent)]
    Blob(#[from] firmware_core::policy::BlobError),
    /// The policy refused an observation.
    #[error("policy input: {0}")]
    Inference(#[from] firmware_core::policy::InputError),
    /// A policy for another observation.
    #[error("sessions record the compact policy ({expected} inputs), the blob takes {found}")]
    NotCompact {
        /// The blob's inputs.
        found: usize,
        /// The compact observation's.
        expected: usize,
    },
    /// The simulator refused a step.
    #[error(transparent)]
    Sim(#[from] hugdrl_sim::SimError),
    /// A scenario did not load.
    #[error(transparent)]
    Scenario(#[from] hugdrl_sim::scenario::ScenarioError),
    /// The detector or switch configuration is invalid.
    #[error(transparent)]
    Control(#[from] firmware_core::ConfigError),
    /// Shared memory (the live wheel).
    #[error("{service}: {message}")]
    Shm {
        /// The service.
        service: String,
        /// iceoryx2's message.
        message: String,
    },
    /// A DBC signal that cannot be used.
    #[error("{what}: {source}")]
    Signal {
        /// Which signal (the angle, its sign, its counter).
        what: &'static str,
        /// Why it cannot be used.
        source: can_log::dbc::DbcError,
    },
    /// A log or session that does not hold what it must.
    #[error("{}: {message}", path.display())]
    Content {
        /// The file or session directory.
        path: PathBuf,
        /// What is missing or wrong.
        message: String,
    },
    /// A base checkpoint that is not the session's policy's training run.
    #[error(
        "--checkpoint {}: its weights id is 0x{base_id:08X}, and session {} was driven by the policy with weights id 0x{session_id:08X} \
         (manifest.toml policy_id); fine-tune from the checkpoint that policy was exported from",
        base.display(),
        session.display()
    )]
    OtherBase {
        /// The session directory.
        session: PathBuf,
        /// The checkpoint given.
        base: PathBuf,
        /// The manifest's `policy_id`.
        session_id: u32,
        /// The checkpoint's weights id.
        base_id: u32,
    },
    /// A rebuilt step that differs from the recorded one.
    #[error("episode {episode} step {step} (log time {}.{:06}): the rebuilt state differs from the recorded one", log_us / 1_000_000, log_us % 1_000_000)]
    Diverged {
        /// Episode index.
        episode: u64,
        /// Control step.
        step: u32,
        /// Log time of the step, µs.
        log_us: u64,
    },
    /// Sessions carry the compact observation only.
    #[error("sessions carry the compact observation")]
    Observation,
    /// A download of new weights into the session's ECU failed.
    #[error("the download after episode {episode}: {source}")]
    Flash {
        /// The episode it followed.
        episode: u64,
        /// The tester's error.
        source: can_bridge::diag::FlashError,
    },
    /// The trainer failed.
    #[cfg(feature = "finetune")]
    #[error(transparent)]
    Rl(#[from] hugdrl_rl::error::RlError),
    /// The trainer's checkpoint did not load.
    #[cfg(feature = "finetune")]
    #[error(transparent)]
    Checkpoint(#[from] hugdrl_rl::error::CheckpointError),
    /// A network operation failed.
    #[cfg(feature = "finetune")]
    #[error(transparent)]
    Nn(#[from] hugdrl_nn::NnError),
    /// Encoding a plot.
    #[cfg(feature = "finetune")]
    #[error("encoding {what}: {source}")]
    Plot {
        /// Which plot.
        what: &'static str,
        /// The encoder's error.
        source: hugdrl_rl::plot::PlotError,
    },
}

/// The crate's result.
pub type Result<T, E = SessionError> = std::result::Result<T, E>;
