//! One file per subcommand; each is thin and calls the library.

pub mod check;
pub mod info;
pub mod run;
pub mod scenes;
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
