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
    /// Run one scene once per method (same settings): side-by-side GIF, contact sheet,
    /// volume and energy charts (PNG + SVG), compare.csv and a table; for a dam break
    /// (a 1:2 column) the surge front against Martin & Moyce's measurements too.
    Compare(commands::compare::CompareArgs),
    /// Sweep method x pressure solver x grid x backend: speed, per-stage times and
    /// measured accuracy into bench.csv, plus speed-vs-accuracy, stage and scaling charts.
    Bench(commands::bench::BenchArgs),
    /// Where each method fails: sideways acceleration x frame dt on `tilted` and shake
    /// amplitude x period, fixes off and on; stability.csv and a stability map per method.
    Stability(commands::stability::StabilityArgs),
    /// List the GPU adapters wgpu finds: backend, type, driver, features, grid limits.
    Info(commands::info::InfoArgs),
    /// Run every stage on the CPU and the GPU from the same state and compare; then whole runs.
    Check(commands::check::CheckArgs),
    /// Open the interactive window: the simulation live, drawn on the GPU, with a panel.
    View(commands::view::ViewArgs),
}

/// Mesa's Vulkan drivers (lavapipe included) print `error: XDG_RUNTIME_DIR is invalid or
/// not set in the environment.` on every adapter probe when the variable is missing, as on
/// headless machines and CI; `--backend auto` probes on every run. The message is harmless
/// but reads like a failure of wavetank, so where the variable is unset it is pointed at
/// the temporary directory before any thread exists (a desktop session sets it, and a
/// Wayland window needs the real one, so a set value is never touched).
fn quiet_vulkan_probe() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
}

fn main() -> ExitCode {
    quiet_vulkan_probe();
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::Run(a)) => commands::run::execute(a),
        Some(Command::Scenes(a)) => commands::scenes::execute(a),
        Some(Command::Compare(a)) => commands::compare::execute(a),
        Some(Command::Bench(a)) => commands::bench::execute(a),
        Some(Command::Stability(a)) => commands::stability::execute(a),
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
