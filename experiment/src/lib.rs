//! # hugdrl-experiment
//!
//! The paper's experiments with simulated cohorts: [`cohort`] draws the
//! participants, [`protocol`] says what each experiment runs under which
//! preset, [`run`] lays the runs out on disk (shards, resume), [`report`]
//! writes `report.md` beside the paper's figures, and [`stats`] holds the
//! tests its tables report, as scipy.stats computes them.
//!
//! Experiments A–F.

#![deny(unsafe_code)]

pub mod cohort;
pub mod protocol;
pub mod report;
pub mod run;
pub mod stats;

use std::path::PathBuf;

/// Why an experiment could not run or report.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// `--participants 0`.
    #[error("--participants 0: a cohort needs at least one participant")]
    EmptyCohort,
    /// A `--shard` that is not `i/n` with i < n.
    #[error("--shard {0:?}: expected i/n with 0 ≤ i < n (SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT)")]
    Shard(String),
    /// Reading a file or creating a directory.
    #[error("{what} {}: {source}", path.display())]
    Io {
        /// "reading" or "creating".
        what: &'static str,
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Writing a file (the message names it).
    #[error(transparent)]
    Write(#[from] std::io::Error),
    /// A TOML file that does not parse.
    #[error("{}:{line}: {message}", path.display())]
    Toml {
        /// The file.
        path: PathBuf,
        /// Line, from 1.
        line: usize,
        /// The parser's message.
        message: String,
    },
    /// Encoding a plan or result.
    #[error("encoding TOML: {0}")]
    Encode(#[from] toml::ser::Error),
    /// An experiment directory of another format.
    #[error("{}: format {found:?}, this hugdrl reads {:?}; use a new directory or the hugdrl that wrote it", path.display(), run::FORMAT)]
    Format {
        /// Its `experiment.toml`.
        path: PathBuf,
        /// The format found.
        found: String,
    },
    /// A directory (or a run in it) made for other settings.
    #[error("{}: made for other settings (experiment, preset, cohort or steps); give the same flags or a new directory", .0.display())]
    OtherPlan(PathBuf),
    /// `experiment report` on a directory without a plan.
    #[error("{}: no experiment.toml; run `hugdrl experiment a --out {}` first", .0.display(), .0.display())]
    NoPlan(PathBuf),
    /// Runs without a result yet.
    #[error("{}: {} of {total} runs have no result yet (shards still to run?): {}", dir.display(), runs.len(), runs.join(", "))]
    Missing {
        /// The experiment directory.
        dir: PathBuf,
        /// The runs missing.
        runs: Vec<String>,
        /// Runs in all.
        total: usize,
    },
    /// A run failed.
    #[error("run {id}: {source}")]
    Run {
        /// The run.
        id: String,
        /// Why.
        source: Box<hugdrl_rl::error::RlError>,
    },
    /// Encoding a figure.
    #[error("encoding {what}: {source}")]
    Plot {
        /// Which figure.
        what: &'static str,
        /// The encoder's error.
        source: hugdrl_rl::plot::PlotError,
    },
}
