//! `wavetank scenes`: the built-in scenes.

use super::CmdError;
use clap::Args;
use std::process::ExitCode;
use wavetank::Scene;

/// Arguments of `wavetank scenes`.
#[derive(Args, Debug)]
pub struct ScenesArgs {
    /// Print this built-in scene's TOML (a starting point for your own scene file).
    #[arg(long, value_name = "NAME")]
    show: Option<String>,
}

/// Lists the built-ins, or prints one.
pub fn execute(a: ScenesArgs) -> Result<ExitCode, CmdError> {
    if let Some(name) = a.show {
        let src = Scene::builtin_source(&name).ok_or_else(|| {
            CmdError::Input(format!(
                "unknown scene `{name}`: built-in scenes are {}",
                Scene::builtin_names().join(", ")
            ))
        })?;
        print!("{src}");
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{:<15} {:>9} {:>11} {:>8}  description",
        "name", "grid", "box (m)", "frames"
    );
    for name in Scene::builtin_names() {
        if let Some(s) = Scene::builtin(name) {
            let frames = (s.time.duration / s.time.dt).round();
            println!(
                "{:<15} {:>9} {:>11} {:>8}  {}",
                name,
                format!("{}x{}", s.domain.cells_x, s.cells_y()),
                format!("{}x{}", s.domain.width, s.domain.height),
                frames,
                s.description
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
