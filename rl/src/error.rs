//! Why training, evaluation or export stopped: one error type for the
//! crate, each variant naming the place (the file, the flag, the line).

use std::path::PathBuf;

/// An error of hugdrl-rl.
#[derive(Debug, thiserror::Error)]
pub enum RlError {
    /// A network operation failed.
    #[error(transparent)]
    Nn(#[from] hugdrl_nn::NnError),
    /// The simulator refused a step.
    #[error(transparent)]
    Sim(#[from] hugdrl_sim::SimError),
    /// A scenario did not load.
    #[error(transparent)]
    Scenario(#[from] hugdrl_sim::scenario::ScenarioError),
    /// The detector or switch configuration is invalid.
    #[error(transparent)]
    Control(#[from] firmware_core::ConfigError),
    /// Writing a file (the message names it).
    #[error(transparent)]
    Write(#[from] std::io::Error),
    /// Reading or creating a file or directory.
    #[error("{what} {}: {source}", path.display())]
    Io {
        /// "reading", "creating", …
        what: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A checkpoint did not load or save.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A weight blob does not validate.
    #[error(transparent)]
    Blob(#[from] firmware_core::policy::BlobError),
    /// The int8 policy refused an observation.
    #[error("int8 inference: {0}")]
    Inference(#[from] firmware_core::policy::InputError),
    /// The float-vs-int8 comparison could not run.
    #[error(transparent)]
    Compare(#[from] hugdrl_policy::CompareError),
    /// A setting outside the range where training can work.
    #[error("invalid training setting: {0}")]
    Invalid(#[from] Invalid),
    /// A setting that cannot be used, named by its flag.
    #[error("{flag} {value}: {reason}")]
    Setting {
        /// The flag (`--mirror`).
        flag: &'static str,
        /// The value given.
        value: String,
        /// Why it cannot be used.
        reason: &'static str,
    },
    /// A fine-tuning run whose settings do not fit its base run's networks.
    #[error("fine-tuning from a base run: its {field} differs from the base run's ({base} there, {run} here)")]
    BaseMismatch {
        /// The setting (`observation`, `td3`).
        field: &'static str,
        /// The base run's value.
        base: String,
        /// This run's.
        run: String,
    },
    /// A resume with other settings than the checkpoint's.
    #[error("{}: {diff}", checkpoint.display())]
    Resume {
        /// The checkpoint.
        checkpoint: PathBuf,
        /// What differs (boxed: the error stays small).
        diff: Box<ResumeDiff>,
    },
    /// A resume whose step budget is below what the run has trained.
    #[error("{}: the run has trained {trained} steps; a resume can extend max_steps, not cut it to {asked}", checkpoint.display())]
    ResumeShorter {
        /// The checkpoint.
        checkpoint: PathBuf,
        /// Steps trained.
        trained: u64,
        /// The `max_steps` asked for.
        asked: u64,
    },
    /// A malformed `episodes.csv` line.
    #[error("{}:{line}: column {column} ({name}) is not a number", path.display())]
    Log {
        /// The file.
        path: PathBuf,
        /// Line, from 1.
        line: usize,
        /// Column, from 1.
        column: usize,
        /// The column's name.
        name: &'static str,
    },
    /// Encoding a plot.
    #[error("encoding {what}: {source}")]
    Plot {
        /// Which plot.
        what: &'static str,
        /// The encoder's error.
        source: crate::plot::PlotError,
    },
    /// Encoding the configuration as TOML.
    #[error("encoding the configuration: {0}")]
    ConfigToml(#[from] toml::ser::Error),
    /// CUDA asked for but not there.
    #[error("opening CUDA device 0 (build with --features cuda): {0}")]
    Cuda(candle_core::Error),
    /// The checkpoint's networks do not fit its own configuration.
    #[error("restoring networks from {}: {source}", path.display())]
    Restore {
        /// The checkpoint.
        path: PathBuf,
        /// Why.
        source: hugdrl_nn::NnError,
    },
    /// The PyTorch reference of `hugdrl bench td3` failed.
    #[error("{command}: {message}")]
    Reference {
        /// The command run.
        command: String,
        /// What went wrong.
        message: String,
    },
}

/// Why a checkpoint did not load or save.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing the file.
    #[error("{what} checkpoint {}: {source}", path.display())]
    Io {
        /// "reading" or "writing".
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Shorter than a magic and a CRC.
    #[error("{}: too short for a checkpoint", path.display())]
    TooShort {
        /// The file.
        path: PathBuf,
    },
    /// Another format version.
    #[error("{}: checkpoint format {found} (this hugdrl reads formats {oldest} to {newest}); resume it with the hugdrl that wrote it", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// Its format digit.
        found: char,
        /// The oldest digit this build reads.
        oldest: char,
        /// The digit this build writes.
        newest: char,
    },
    /// No hugdrl magic.
    #[error("{}: not a hugdrl checkpoint (magic {magic:?})", path.display())]
    Magic {
        /// The file.
        path: PathBuf,
        /// Its first bytes.
        magic: Vec<u8>,
    },
    /// The stored CRC does not match.
    #[error("{}: checkpoint CRC mismatch (stored {stored:#010x}, computed {computed:#010x})", path.display())]
    Crc {
        /// The file.
        path: PathBuf,
        /// The CRC in the file.
        stored: u32,
        /// The CRC of its body.
        computed: u32,
    },
    /// The body does not decode.
    #[error("decoding checkpoint {}: {source}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// postcard's error.
        source: postcard::Error,
    },
    /// The state does not encode.
    #[error("encoding the checkpoint: {0}")]
    Encode(postcard::Error),
}

/// The crate's result.
pub type Result<T, E = RlError> = std::result::Result<T, E>;

/// A setting outside the range where training can work: the field (its
/// path in `config.toml`), the value and the rule.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field} = {value}: {rule}")]
pub struct Invalid {
    /// Dotted path of the field (`td3.gamma`).
    pub field: &'static str,
    /// The value as given.
    pub value: String,
    /// What it must be.
    pub rule: &'static str,
}

/// The first setting of a resume that differs from the checkpoint's.
#[derive(Debug, thiserror::Error)]
#[error(
    "the run was trained with {field} = {trained}, this resume asks for {asked}; resume with the run's settings \
     (`--resume` alone reads them from {})",
    config.display()
)]
pub struct ResumeDiff {
    /// The run's `config.toml`.
    pub config: PathBuf,
    /// The setting (dotted, as in `config.toml`).
    pub field: String,
    /// Its value in the checkpoint.
    pub trained: String,
    /// The value asked for.
    pub asked: String,
}
