//! `wavetank compare`: one scene, several methods, the same settings (see
//! [`wavetank::compare`]).

use super::run::BackendChoice;
use super::CmdError;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use wavetank::compare::{compare_on, table, CompareError, CompareOptions};
use wavetank::{Method, Scene, SimConfig};

/// The scenes of the seed paper's experiment, run when no scene is given.
pub const PAPER_SCENES: [&str; 2] = ["tilted", "shake"];

/// Arguments of `wavetank compare`.
#[derive(Args, Debug)]
#[command(
    after_help = "Ctrl-C, or SIGTERM / SIGHUP (a `kill`, a job scheduler's time limit), \
finishes the frame in progress, writes every output from the frames done (compare.csv counts them) and \
exits 130. Bad input exits 2; a file that cannot be written exits 1, after every other \
output has been written."
)]
pub struct CompareArgs {
    /// A built-in scene name or a scene .toml file [default: the paper's experiment, `tilted`
    /// and `shake`, each into its own subfolder of --out].
    pub scene: Option<String>,
    /// Methods to compare, comma separated: sl, pic, flip, apic.
    #[arg(long, value_name = "LIST", default_value = "sl,pic,flip,apic")]
    pub methods: String,
    /// Backend: auto (the GPU when `--adapter` or WAVETANK_ADAPTER names an adapter or a
    /// hardware GPU exists, else the CPU), cpu, or gpu.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// GPU adapter for `--backend gpu`: hardware (default) | lavapipe | a name filter (or WAVETANK_ADAPTER).
    #[arg(long, value_name = "ADAPTER")]
    pub adapter: Option<String>,
    /// Pressure solver: miccg (CPU) | mgpcg | jpcg | jacobi:N (GPU) [default: the backend's].
    #[arg(long, value_name = "SOLVER")]
    pub pressure: Option<String>,
    /// Grid cells along x (the physical box is kept) [default: the scene's].
    #[arg(long, value_name = "N")]
    pub grid: Option<usize>,
    /// Simulated seconds [default: the scene's duration].
    #[arg(
        long,
        value_name = "S",
        allow_negative_numbers = true,
        conflicts_with = "steps"
    )]
    pub duration: Option<f64>,
    /// Number of frames instead of --duration.
    #[arg(long, value_name = "N")]
    pub steps: Option<u64>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "out/compare")]
    pub out: PathBuf,
    /// A folder with the seed paper's conservation-*.csv series (e.g. ../shared/seed/data),
    /// drawn in the volume and energy charts of scene `tilted`.
    #[arg(long, value_name = "DIR")]
    pub seed_data: Option<PathBuf>,
    /// Add a frame to the side-by-side GIF every K frames.
    #[arg(long, value_name = "K", default_value_t = 2)]
    pub gif_every: u64,
    /// Instants (rows) of the contact sheet, evenly spaced over the run.
    #[arg(long, value_name = "N", default_value_t = 4)]
    pub instants: usize,
    /// Worker threads, 1 to 8 per core [default: all cores]; results are identical for any
    /// count.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// No progress output.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Parses a comma-separated method list (`--methods`).
pub fn parse_methods(flag: &str, list: &str) -> Result<Vec<Method>, CmdError> {
    let mut out = Vec::new();
    for part in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let m = part
            .parse::<Method>()
            .map_err(|e| CmdError::Input(format!("{flag}: {e}")))?;
        if !out.contains(&m) {
            out.push(m);
        }
    }
    if out.is_empty() {
        return Err(CmdError::Input(format!(
            "{flag}: no method given (allowed: sl, pic, flip, apic)"
        )));
    }
    Ok(out)
}

fn setup(a: &CompareArgs, name: &str) -> Result<(Scene, SimConfig, u64), CmdError> {
    let mut scene = Scene::load(name).map_err(|e| CmdError::Input(e.to_string()))?;
    if let Some(n) = a.grid {
        if n < 4 {
            return Err(CmdError::Input(format!(
                "--grid must be at least 4 cells (got {n})"
            )));
        }
        scene = scene
            .with_cells_x(n)
            .map_err(|e| CmdError::Input(format!("--grid {n}: {e}")))?;
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(CmdError::Input(format!(
                "--duration must be a positive, finite number of seconds (got {d})"
            )));
        }
        scene.time.duration = d;
    }
    scene
        .validate(&format!("{name} (with command-line overrides)"))
        .map_err(|e| CmdError::Input(e.to_string()))?;
    let mut cfg = SimConfig::from_scene(&scene);
    if let Some(t) = a.threads {
        cfg.threads = t;
    }
    let frames = match a.steps {
        Some(0) => return Err(CmdError::Input("--steps must be at least 1 (got 0)".into())),
        Some(n) => n,
        None => super::run::frames_of_duration(&scene)?,
    };
    Ok((scene, cfg, frames))
}

/// `wavetank compare ...`
pub fn execute(a: CompareArgs) -> Result<ExitCode, CmdError> {
    let methods = parse_methods("--methods", &a.methods)?;
    super::run::check_threads(a.threads)?;
    if a.gif_every == 0 {
        return Err(CmdError::Input(
            "--gif-every must be at least 1 (got 0)".into(),
        ));
    }
    if a.instants < 2 {
        return Err(CmdError::Input(format!(
            "--instants must be at least 2 (got {})",
            a.instants
        )));
    }
    if let Some(d) = &a.seed_data {
        if !d.is_dir() {
            return Err(CmdError::Input(format!(
                "--seed-data {}: not a folder (it should hold the seed paper's conservation-*.csv)",
                d.display()
            )));
        }
    }
    let jobs: Vec<(String, PathBuf)> = match &a.scene {
        Some(s) => vec![(s.clone(), a.out.clone())],
        None => PAPER_SCENES
            .iter()
            .map(|s| (s.to_string(), a.out.join(s)))
            .collect(),
    };
    // check every job's input before running any
    let mut prepared = Vec::new();
    for (name, out) in jobs {
        let (scene, cfg, frames) = setup(&a, &name)?;
        prepared.push((scene, cfg, frames, out));
    }
    super::run::warn_unused_adapter(a.backend, a.adapter.as_deref());
    let interrupt = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupt.clone();
        let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    }
    for (scene, cfg, frames, out) in prepared {
        if interrupt.load(Ordering::SeqCst) {
            break;
        }
        if !a.quiet {
            eprintln!(
                "wavetank compare: {} ({}x{}), {} frames of {} s, methods {}",
                scene.name,
                scene.domain.cells_x,
                scene.cells_y(),
                frames,
                cfg.frame_dt,
                methods
                    .iter()
                    .map(|m| m.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        let gif_frames = frames / a.gif_every + 1 + u64::from(frames % a.gif_every != 0);
        if !a.quiet && gif_frames > super::run::MANY_IMAGES {
            eprintln!(
                "note: the side-by-side GIF will have {gif_frames} frames (one every {} \
                 frames); --gif-every K writes fewer",
                a.gif_every
            );
        }
        let opts = CompareOptions {
            out_dir: out.clone(),
            frames,
            gif_every: a.gif_every,
            sheet_instants: a.instants,
            seed_data: a.seed_data.clone(),
            progress: !a.quiet,
        };
        // every method on the backend asked for (checked once up front, so a missing
        // adapter is a clear input error, not a failure halfway)
        let probe = super::run::make_simulation(
            &scene,
            cfg.clone(),
            a.backend,
            a.adapter.as_deref(),
            a.pressure.as_deref(),
        )?;
        if !a.quiet {
            eprintln!("backend: {}", probe.backend_name());
        }
        drop(probe);
        let make = |sc: &Scene, c: SimConfig| {
            super::run::make_simulation(
                sc,
                c,
                a.backend,
                a.adapter.as_deref(),
                a.pressure.as_deref(),
            )
            .map_err(|e| e.to_string())
        };
        let rep =
            compare_on(&scene, &cfg, &methods, &opts, &interrupt, &make).map_err(|e| match e {
                CompareError::Input(m) => CmdError::Input(m),
                e => CmdError::Failed(e.to_string()),
            })?;
        say!("{} ({} frames):", scene.name, rep.runs[0].summary.steps);
        say_raw!("{}", table(&rep.rows));
        if wavetank::surge_front::Column::of(&scene).is_some() {
            say!("{}", front_report(&rep.runs));
        }
        say!(
            "wrote {}",
            rep.files
                .iter()
                .map(|f| format!("{}/{f}", out.display()))
                .collect::<Vec<_>>()
                .join(", ")
        );
        if rep.interrupted {
            eprintln!("interrupted: everything up to the last frame is written");
            return Ok(ExitCode::from(130));
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// One line per method: how much earlier its surge front reaches Martin & Moyce's measured
/// positions (`ΔT` from [`wavetank::surge_front::lead`]).
fn front_report(runs: &[wavetank::compare::MethodRun]) -> String {
    let mut out = String::from(
        "surge front against Martin & Moyce 1952 (T = t sqrt(2g/a), from T = 0.8): reaches each measured position earlier by",
    );
    for r in runs {
        let points = r.front.as_ref().map(|f| f.points()).unwrap_or_default();
        let lead = wavetank::surge_front::lead(&points);
        let reached = lead.iter().filter(|p| p.1.is_some()).count();
        let method = r.method.to_string();
        out.push_str(&match wavetank::surge_front::lead_range(&lead) {
            None => format!("\n  {method:5} (the front reached none of them)"),
            Some((lo, hi)) => format!(
                "\n  {method:5} dT {lo:.2} … {hi:.2} at {reached} of {} positions",
                lead.len()
            ),
        });
    }
    out
}
