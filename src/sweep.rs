//! What the multi-run commands (`compare`, `bench`) share: why a sweep stopped.

use crate::charts;
use std::path::{Path, PathBuf};

/// Why a sweep (`compare`'s methods, `bench`'s configurations) could not finish.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// Bad input (a seed-data folder, a method, a grid list): exit code 2.
    #[error("{0}")]
    Input(String),
    /// An output could not be written.
    #[error("cannot write {path}: {msg}")]
    Output {
        /// The path.
        path: PathBuf,
        /// The error.
        msg: String,
    },
    /// A simulation could not start.
    #[error("{0}")]
    Sim(String),
    /// A chart could not be drawn or written (the error names the file).
    #[error(transparent)]
    Chart(#[from] charts::ChartError),
}

/// [`SweepError::Output`] for `path`.
pub fn out_err(path: &Path, e: impl std::fmt::Display) -> SweepError {
    SweepError::Output {
        path: path.to_path_buf(),
        msg: e.to_string(),
    }
}
