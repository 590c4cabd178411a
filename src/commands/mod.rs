//! One file per subcommand; each is thin and calls the library.

/// `println!` that ignores a closed stdout (e.g. piped into `head`) instead of panicking.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

/// `print!` that ignores a closed stdout.
macro_rules! say_raw {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout(), $($t)*);
    }};
}

pub mod bench;
pub mod check;
pub mod compare;
pub mod info;
pub mod run;
pub mod scenes;
pub mod stability;
pub mod view;

/// A command failure: bad input (exit 2) or a failure while running (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum CmdError {
    /// The user asked for something invalid.
    #[error("{0}")]
    Input(String),
    /// Something failed while running.
    #[error("{0}")]
    Failed(String),
}

impl CmdError {
    /// Process exit code.
    pub fn exit_code(&self) -> u8 {
        match self {
            CmdError::Input(_) => 2,
            CmdError::Failed(_) => 1,
        }
    }
}

/// The line a resumed sweep starts with: how many of its `planned` items (`noun`, plural)
/// are done and how many are left, and whether a last row cut short was left out.
fn resuming_line(
    dir: &std::path::Path,
    planned: usize,
    to_run: usize,
    noun: &str,
    dropped_partial_row: bool,
) -> String {
    format!(
        "resuming {}: {} of this sweep's {planned} {noun} done, {to_run} to run{}",
        dir.display(),
        planned - to_run,
        if dropped_partial_row {
            " (a last row cut short was left out)"
        } else {
            ""
        }
    )
}

/// The error of a resume whose `what` (a flag or setting) is `now` where the sweep in `dir`
/// ran with `then`.
fn resume_mismatch(what: &str, now: &str, then: &str, dir: &std::path::Path) -> CmdError {
    // a flag can be given again; anything else (the machine, this binary's level set) cannot
    let hint = if what.starts_with("--") {
        "give the same to resume it (or start a new sweep without --resume)"
    } else {
        "one sweep cannot mix the two: start a new sweep (without --resume, or into another --out)"
    };
    CmdError::Input(format!(
        "--resume: this sweep's {what} is {now}, but the sweep in {} ran with {then}; {hint}",
        dir.display()
    ))
}
