//! The `wavetank` command: parses arguments and dispatches to `commands/`.

mod commands;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// wavetank: 2D liquid simulation (MAC grid; semi-Lagrangian, PIC, FLIP, APIC; particle
/// level sets; ghost-fluid MICCG pressure). With no command, runs the built-in default
/// scene (`dam-break`, FLIP) into `out/`.
#[derive(Parser, Debug)]
#[command(name = "wavetank", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate a scene headless and write metrics.csv, summary.json, PNG frames and a GIF.
    Run(commands::run::RunArgs),
    /// List the built-in scenes (or print one as TOML with --show NAME).
    Scenes(commands::scenes::ScenesArgs),
    /// List the GPU adapters wgpu finds: backend, type, driver, features, grid limits.
    Info(commands::info::InfoArgs),
    /// Run every stage on the CPU and the GPU from the same state and compare; then whole runs.
    Check(commands::check::CheckArgs),
    /// Open the interactive window: the simulation live, drawn on the GPU, with a panel.
    View(commands::view::ViewArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::Run(a)) => commands::run::execute(a),
        Some(Command::Scenes(a)) => commands::scenes::execute(a),
        Some(Command::Info(a)) => commands::info::execute(a),
        Some(Command::Check(a)) => commands::check::execute(a),
        Some(Command::View(a)) => commands::view::execute(a),
        None => commands::run::execute_default(),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
