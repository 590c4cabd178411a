//! `wavetank view`: the interactive window (see `wavetank::view`).

use super::run::{load_scene, scene_config, BackendChoice, SceneArgs};
use super::CmdError;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;
use wavetank::cpu::pressure::PressureSolver;
use wavetank::view::app::{run, AppError, ViewBackend, ViewOptions};

/// Arguments of `wavetank view`.
#[derive(Args, Debug)]
pub struct ViewArgs {
    /// A built-in scene name (see `wavetank scenes`) or a path to a scene .toml file.
    #[arg(default_value = "dam-break")]
    pub scene: String,
    /// Scene overrides.
    #[command(flatten)]
    pub sim: SceneArgs,
    /// Backend: auto runs on the drawing adapter when it is a hardware GPU, else the CPU.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// Adapter to draw on (and simulate on with the GPU backend): hardware | lavapipe | a
    /// name filter [env: WAVETANK_ADAPTER; default: hardware if present, else any].
    #[arg(long, value_name = "ADAPTER")]
    pub adapter: Option<String>,
    /// Pressure solver: miccg (CPU) | mgpcg (GPU default) | jpcg | jacobi:N.
    #[arg(long, value_name = "SOLVER")]
    pub pressure: Option<String>,
    /// Quit after drawing N frames (and print the frame rate).
    #[arg(long, value_name = "N")]
    pub frames: Option<u64>,
    /// Save the window's contents as PNG at the end (needs --frames, or on quit).
    #[arg(long, value_name = "PATH")]
    pub screenshot: Option<PathBuf>,
    /// Present without waiting for vertical sync (to measure the frame rate).
    #[arg(long)]
    pub no_vsync: bool,
    /// Window size in logical pixels, WxH.
    #[arg(long, value_name = "WxH", default_value = "1100x650")]
    pub size: String,
}

/// `wavetank view ...`
pub fn execute(a: ViewArgs) -> Result<ExitCode, CmdError> {
    if a.frames == Some(0) {
        return Err(CmdError::Input(
            "--frames must be at least 1 (got 0)".into(),
        ));
    }
    let window = parse_size(&a.size)?;
    // a screenshot that could not be written is bad input, found before a window opens
    if let Some(shot) = &a.screenshot {
        let dir = shot
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(std::path::Path::new("."));
        wavetank::run::prepare_out_dir(dir)
            .map_err(|e| CmdError::Input(format!("--screenshot {}: {e}", shot.display())))?;
    }
    let scene = load_scene(&a.scene, &a.sim)?;
    let cfg = scene_config(&scene, &a.scene, &a.sim)?;
    let backend = match a.backend {
        BackendChoice::Auto => ViewBackend::Auto,
        BackendChoice::Cpu => ViewBackend::Cpu,
        BackendChoice::Gpu => ViewBackend::Gpu,
    };
    match (backend, a.pressure.as_deref()) {
        (_, Some(p)) if p.parse::<PressureSolver>().is_err() => {
            return Err(CmdError::Input(format!(
                "--pressure: unknown pressure solver '{p}' (expected {})",
                PressureSolver::ALLOWED
            )))
        }
        (ViewBackend::Gpu, Some("miccg")) => {
            return Err(CmdError::Input(
                "--pressure miccg is CPU-only; the GPU backend offers mgpcg, jpcg, jacobi:N".into(),
            ))
        }
        _ => {}
    }
    let opts = ViewOptions {
        scene_arg: a.scene.clone(),
        scene,
        cfg,
        backend,
        adapter: a.adapter.clone(),
        pressure: a.pressure.clone(),
        frames: a.frames,
        screenshot: a.screenshot.clone(),
        vsync: !a.no_vsync,
        window,
    };
    let report = run(opts).map_err(|e| match e {
        AppError::Sim(m) => CmdError::Failed(format!("cannot start the simulation: {m}")),
        e => CmdError::Failed(e.to_string()),
    })?;
    println!(
        "{} frames in {:.2} s: {:.1} frames/s (simulation {:.2} ms, drawing {:.2} ms per frame); {}x{} on {}, drawn on {}",
        report.frames,
        report.seconds,
        report.fps,
        report.sim_ms,
        report.draw_ms,
        report.grid[0],
        report.grid[1],
        report.backend,
        report.adapter
    );
    for p in &report.screenshots {
        println!("wrote {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn parse_size(s: &str) -> Result<[u32; 2], CmdError> {
    let bad = || CmdError::Input(format!("--size must look like 1100x650 (got '{s}')"));
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    if !(200..=8192).contains(&w) || !(150..=8192).contains(&h) {
        return Err(CmdError::Input(format!(
            "--size must be between 200x150 and 8192x8192 (got {w}x{h})"
        )));
    }
    Ok([w, h])
}
