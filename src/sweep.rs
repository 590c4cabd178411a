//! What the multi-run commands (`compare`, `bench`, `stability`) share: why a sweep
//! stopped, and how one is read back to be resumed.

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

/// Why a sweep cannot be resumed (`bench --resume`, `stability --resume`): exit code 2.
#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    /// A file is missing or unreadable.
    #[error("cannot resume from {path}: {why}")]
    Read {
        /// The file.
        path: String,
        /// What went wrong.
        why: String,
    },
    /// A file is not what a sweep writes.
    #[error("cannot resume from {path}, line {line}: {why}")]
    Malformed {
        /// The file.
        path: String,
        /// Its line (1-based).
        line: usize,
        /// What is wrong with it.
        why: String,
    },
}

/// The text of a file a sweep wrote; a missing one is said to be written by `command`.
fn read_text(path: &Path, command: &str) -> Result<String, ResumeError> {
    std::fs::read_to_string(path).map_err(|e| ResumeError::Read {
        path: path.display().to_string(),
        why: if e.kind() == std::io::ErrorKind::NotFound {
            format!("no such file (an earlier `{command}` into this directory writes it)")
        } else {
            e.to_string()
        },
    })
}

/// A sweep's JSON record (`sweep.json`, `bench.json`), written by `command`.
pub fn read_record<T: serde::de::DeserializeOwned>(
    path: &Path,
    command: &str,
) -> Result<T, ResumeError> {
    let text = read_text(path, command)?;
    serde_json::from_str(&text).map_err(|e| ResumeError::Malformed {
        path: path.display().to_string(),
        line: e.line(),
        why: e.to_string(),
    })
}

/// The rows of a sweep's CSV (written by `command`) under `header`, each parsed by `parse`,
/// with its line number (1-based). A last row without its newline that does not parse is
/// a row cut short by a kill while it was written: it is left out, and the flag returned
/// says so. Any other row that does not parse is an error naming its line.
pub fn read_rows<T>(
    path: &Path,
    header: &str,
    command: &str,
    parse: impl Fn(&str) -> Result<T, String>,
) -> Result<(Vec<(usize, T)>, bool), ResumeError> {
    let text = read_text(path, command)?;
    let malformed = |line: usize, why: String| ResumeError::Malformed {
        path: path.display().to_string(),
        line,
        why,
    };
    let lines: Vec<&str> = text.lines().collect();
    match lines.first() {
        Some(&h) if h == header => {}
        Some(h) => {
            return Err(malformed(
                1,
                format!("header `{h}` is not this version's `{header}`"),
            ))
        }
        None => return Err(malformed(1, "the file is empty (no header)".into())),
    }
    let mut rows = vec![];
    let mut dropped = false;
    for (k, line) in lines.iter().enumerate().skip(1) {
        match parse(line) {
            Ok(r) => rows.push((k + 1, r)),
            Err(_) if k + 1 == lines.len() && !text.ends_with('\n') => dropped = true,
            Err(why) => return Err(malformed(k + 1, why)),
        }
    }
    Ok((rows, dropped))
}

/// Writes a sweep's JSON record (`sweep.json`, `bench.json`) to `path`, read back by
/// [`read_record`].
pub fn write_record<T: serde::Serialize>(path: &Path, record: &T) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(record).map_err(std::io::Error::other)?;
    std::fs::write(path, text + "\n")
}

/// Starts a sweep's CSV at `path`: `header`, then `rows` (a resumed sweep's finished
/// ones), written beside it and renamed over it, so that a failure on the way leaves the
/// old file whole; returns the file opened for appending the rows to come.
pub fn start_csv(
    path: &Path,
    header: &str,
    rows: impl IntoIterator<Item = String>,
) -> std::io::Result<std::io::BufWriter<std::fs::File>> {
    use std::io::Write;
    let tmp = path.with_extension("csv.partial");
    {
        let mut out = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        writeln!(out, "{header}")?;
        for r in rows {
            writeln!(out, "{r}")?;
        }
        out.flush()?;
    }
    std::fs::rename(&tmp, path)?;
    let f = std::fs::OpenOptions::new().append(true).open(path)?;
    Ok(std::io::BufWriter::new(f))
}

/// A sweep record's level-set nearest-particle bound (cells; 0 in a record from before
/// the bound existed) as a resume's mismatch message shows it.
pub fn bound_cells(r: f32) -> String {
    if r > 0.0 {
        format!("{r} cells")
    } else {
        "none (a sweep from before session 29)".into()
    }
}

/// How often this binary's volume controller acts, as sweep and bench records keep it
/// ([`crate::volume_control`]): a record from before session 30 has none and reads as
/// [`volume_control_before_session_30`], whose points must not be mixed with this one's.
pub const VOLUME_CONTROL_ACTS: &str = "every substep";

/// What a record without the field read as: the controller of sessions 1–29.
pub fn volume_control_before_session_30() -> String {
    "once per frame (a sweep from before session 30)".into()
}
