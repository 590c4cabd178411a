//! `wavetank run`: simulate a scene headless and write its outputs.

use super::CmdError;
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use wavetank::cpu::pressure::PressureSolver;
use wavetank::failure::names::CFL as CFL_EXCEEDED;
use wavetank::run::{count, run, RunOptions};
use wavetank::{Method, Scene, SimConfig, Simulation};

/// Where the simulation runs.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq)]
pub enum BackendChoice {
    /// A hardware GPU adapter when there is one, else the CPU reference.
    Auto,
    /// The CPU reference backend (rayon threads + SIMD).
    Cpu,
    /// The WGSL backend (wgpu); see `--adapter` and `wavetank info`.
    Gpu,
}

/// On or off.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq)]
pub enum Toggle {
    /// Enabled.
    On,
    /// Disabled.
    Off,
}

/// The scene overrides `run`, `view` (and the commands built on them) share.
#[derive(Args, Clone, Debug, Default)]
pub struct SceneArgs {
    /// Advection method [default: the scene's, usually flip]: sl | pic | flip | apic.
    #[arg(long, value_name = "METHOD")]
    pub method: Option<String>,
    /// FLIP fraction of the PIC/FLIP blend, 0..=1 [default: the scene's, 0.95].
    #[arg(long, value_name = "R", allow_negative_numbers = true)]
    pub flip_ratio: Option<f64>,
    /// Grid cells along x (the physical box is kept; dx = width / N).
    #[arg(long, value_name = "N")]
    pub grid: Option<usize>,
    /// Frame length in seconds [default: the scene's].
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub dt: Option<f64>,
    /// Cells the fastest particle or face may travel per substep [default: the scene's, 1].
    #[arg(long, value_name = "C", allow_negative_numbers = true)]
    pub cfl: Option<f64>,
    /// Cap on substeps per frame, 1..=1000 [default: the scene's, 32] (1 = one step per frame,
    /// as the seed paper); frames that would need more are reported (`cfl_exceeded`) with the
    /// count they needed.
    #[arg(long, value_name = "N",
          value_parser = clap::value_parser!(u32).range(1..=i64::from(wavetank::scene::MAX_SUBSTEPS_LIMIT)))]
    pub max_substeps: Option<u32>,
    /// Seed of the particle jitter [default: the scene's].
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Gravity GX,GY in m/s² [default: the scene's], e.g. `15,-9.8` (the seed paper's
    /// failure case; a `wavetank stability` point on `tilted` is `--gravity A,-9.8`).
    #[arg(long, value_name = "GX,GY", allow_hyphen_values = true)]
    pub gravity: Option<String>,
    /// Tank shaking AX,AY,PERIOD[,PHASE], added to gravity: (AX, AY)·sin(2πt/PERIOD +
    /// PHASE) in m/s², s and rad [default: the scene's]; `none` removes it (a `wavetank
    /// stability` shake point is `shake --shake AMPLITUDE,0,PERIOD`).
    #[arg(long, value_name = "AX,AY,PERIOD[,PHASE]", allow_hyphen_values = true)]
    pub shake: Option<String>,
    /// Worker threads, 1 to 8 per core [default: all cores]; results are identical for any
    /// count.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
}

/// Above this many frame images a run says so before it starts (a long run at the default
/// `--frames-every 3` would otherwise fill a disk with PNGs and one huge GIF unasked).
pub(crate) const MANY_IMAGES: u64 = 10_000;

/// Arguments of `wavetank run`.
#[derive(Args, Debug)]
#[command(
    after_help = "Ctrl-C, or SIGTERM / SIGHUP (a `kill`, a job scheduler's time limit), \
finishes the frame in progress, writes everything (metrics.csv, summary.json marked \
interrupted, the stopping frame's image, the GIF) and exits 130. Bad input exits 2, a \
failure while running 1."
)]
pub struct RunArgs {
    /// A built-in scene name (see `wavetank scenes`) or a path to a scene .toml file.
    #[arg(default_value = "dam-break")]
    pub scene: String,
    /// Scene overrides.
    #[command(flatten)]
    pub sim: SceneArgs,
    /// Backend; auto runs on the GPU when `--adapter` or WAVETANK_ADAPTER names an adapter
    /// (lavapipe included) or a hardware GPU exists, else on the CPU.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// GPU adapter for `--backend gpu`: hardware (default) | lavapipe | a name filter
    /// [env: WAVETANK_ADAPTER]. A device that stays busy with one submission past
    /// WAVETANK_DEVICE_TIMEOUT_S seconds (default 1800) is called hung and the run stops
    /// with its output written.
    #[arg(long, value_name = "ADAPTER")]
    pub adapter: Option<String>,
    /// Pressure solver: miccg (MIC(0)-PCG, CPU default; CPU only) | mgpcg (multigrid-PCG,
    /// GPU default) | jpcg (Jacobi-PCG) | jacobi:N (N plain Jacobi sweeps, approximate).
    #[arg(long, value_name = "SOLVER")]
    pub pressure: Option<String>,
    /// Number of frames to simulate.
    #[arg(long, value_name = "N", conflicts_with = "duration")]
    pub steps: Option<u64>,
    /// Simulated seconds [default: the scene's duration].
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "out")]
    pub out: PathBuf,
    /// Write a PNG frame (and GIF frame) every K frames.
    #[arg(long, value_name = "K", default_value_t = 3)]
    pub frames_every: u64,
    /// Write no PNG frames and no GIF (fields still, with --save-fields).
    #[arg(long)]
    pub no_frames: bool,
    /// Also write phi, u, v, p and the particles as .npy every K frames, with the images or,
    /// with --no-frames, without them (phi in m: the
    /// signed distance within 4 cells of the surface, ±4 dx beyond it inside the liquid's
    /// region, and the box's width + height outside).
    #[arg(long)]
    pub save_fields: bool,
    /// Draw the particles in the frames.
    #[arg(long, conflicts_with = "no_frames")]
    pub particles: bool,
    /// Relative residual the pressure solve must reach.
    #[arg(long, value_name = "TOL", default_value_t = 1e-6)]
    pub tolerance: f64,
    /// Stability fixes: `on` (default) or `off` (no separation, reseeding, volume control,
    /// density correction or frame redo; add --max-substeps 1 for the seed paper's
    /// configuration). The flags below override single fixes.
    #[arg(long, value_enum, default_value_t = Toggle::On)]
    pub fixes: Toggle,
    /// Particle-density correction gain (0 disables) [default: 0.1, 0 with --fixes off]:
    /// crowded liquid cells get a divergence target that spreads their particles out again.
    #[arg(long, value_name = "K")]
    pub density_correction: Option<f64>,
    /// Particle separation radius as a fraction of the nominal particle spacing, 0..=1
    /// (0 disables) [default: 0.8, 0 with --fixes off].
    #[arg(long, value_name = "F")]
    pub separation: Option<f64>,
    /// Turn particle reseeding off.
    #[arg(long)]
    pub no_reseed: bool,
    /// Turn the volume controller off.
    #[arg(long)]
    pub no_volume_control: bool,
    /// The volume controller's time constant in substeps, >= 1 [default: 3]: the
    /// controller runs at every substep, and a volume error shrinks by about 1 - 2.3/N
    /// per substep (N < 2.3 overshoots; larger N follows a splash more slowly). The
    /// correction time N x (substep) is never shorter than 10 ms.
    #[arg(long, value_name = "N")]
    pub volume_steps: Option<f64>,
    /// The level set's nearest-particle bound in cells, 0 (off) to 1.5 (the kernel
    /// radius) [default: 0.7 for pic, flip and apic; 0 for sl]: a cell centre farther than
    /// this from every particle is air, which opens the gaps Zhu–Bridson's averaging fills
    /// between two surfaces close together (a plunging lip, a jet by a wall).
    #[arg(long, value_name = "CELLS")]
    pub nearest_bound: Option<f64>,
    /// Do not redo a frame whose substeps exceeded the failure detector's CFL bound (by
    /// default such a frame is run again from its start, at most twice, with substeps
    /// planned for the speed it reached; the `redos` column counts it).
    #[arg(long)]
    pub no_frame_redo: bool,
    /// How substeps are planned: `substep` (re-planned before every substep from the
    /// speed then; the CPU's default) or `frame` (planned once per frame, the speeds the
    /// substeps start with checked afterwards and the frame redone past the CFL bound; no
    /// host check inside a frame, so a GPU frame is one batch and one readback: the GPU's
    /// default).
    #[arg(long, value_name = "PLAN", value_parser = ["substep", "frame"])]
    pub substep_plan: Option<String>,
    /// Write 0 in the timing columns of metrics.csv, so two runs can be compared byte for byte.
    #[arg(long)]
    pub no_timings: bool,
    /// No progress output.
    #[arg(long, short)]
    pub quiet: bool,
}

fn positive(name: &str, v: f64, unit: &str) -> Result<f64, CmdError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(CmdError::Input(format!(
            "--{name} must be a positive, finite number{unit} (got {v})"
        )))
    }
}

/// Loads `scene` and applies the overrides of `s` (not yet validated).
pub fn load_scene(scene: &str, s: &SceneArgs) -> Result<Scene, CmdError> {
    let mut scene = Scene::load(scene).map_err(|e| CmdError::Input(e.to_string()))?;
    if let Some(n) = s.grid {
        if n == 0 {
            return Err(CmdError::Input(
                "--grid must be at least 1 cell (got 0)".into(),
            ));
        }
        scene = scene
            .with_cells_x(n)
            .map_err(|e| CmdError::Input(e.to_string()))?;
    }
    if let Some(m) = &s.method {
        scene.method.name = m
            .parse::<Method>()
            .map_err(|e| CmdError::Input(format!("--method: {e}")))?;
    }
    if let Some(r) = s.flip_ratio {
        if !(0.0..=1.0).contains(&r) {
            return Err(CmdError::Input(format!(
                "--flip-ratio must be between 0 and 1 (got {r})"
            )));
        }
        scene.method.flip_ratio = r;
    }
    if let Some(dt) = s.dt {
        scene.time.dt = positive("dt", dt, " of seconds")?;
    }
    if let Some(c) = s.cfl {
        scene.time.cfl = positive("cfl", c, " of cells per substep")?;
    }
    if let Some(n) = s.max_substeps {
        // 1..=MAX_SUBSTEPS_LIMIT, checked by clap
        scene.time.max_substeps = n;
    }
    if let Some(g) = &s.gravity {
        let v = finite_list("--gravity", g, "GX,GY in m/s²", &[2])?;
        scene.physics.gravity = [v[0], v[1]];
    }
    if let Some(sh) = &s.shake {
        scene.physics.shake = if sh.trim() == "none" {
            None
        } else {
            let form = "AX,AY,PERIOD[,PHASE] in m/s², s, rad, or none";
            let v = finite_list("--shake", sh, form, &[3, 4])?;
            if v[2] <= 0.0 {
                return Err(CmdError::Input(format!(
                    "--shake: the period must be > 0 s (got {}); expected {form}",
                    v[2]
                )));
            }
            Some(wavetank::scene::Shake {
                amplitude: [v[0], v[1]],
                period: v[2],
                phase: v.get(3).copied().unwrap_or(0.0),
            })
        };
    }
    check_threads(s.threads)?;
    Ok(scene)
}

/// `value`, comma separated, as finite numbers, as many as one of `counts`; else an error
/// naming `flag`, the expected `form` and the value.
fn finite_list(
    flag: &str,
    value: &str,
    form: &str,
    counts: &[usize],
) -> Result<Vec<f64>, CmdError> {
    let v: Option<Vec<f64>> = value
        .split(',')
        .map(|x| x.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect();
    match v {
        Some(v) if counts.contains(&v.len()) => Ok(v),
        _ => Err(CmdError::Input(format!(
            "{flag}: expected {form} (finite numbers, comma separated), got `{value}`"
        ))),
    }
}

/// Worker threads allowed per core: more only slow a frame, and results are the same for
/// any count. On this project's 2-core VM (session 26, `tilted` pic 128², one step per
/// frame, median ms per frame of 900 frames, two rounds): 2 threads 2.79–2.89, 4 threads
/// 2.88–3.02, 8 threads 2.94–3.08, 16 threads 3.03–3.32, 64 threads 8.2; 1 000 threads
/// took 570 (200 frames).
pub const THREADS_PER_CORE: usize = 8;

/// Checks a `--threads` value: at least 1 and at most [`THREADS_PER_CORE`] per core of
/// this machine (an error naming the limit otherwise); more threads than cores is allowed
/// with a warning on stderr, since it can only slow the frames.
pub fn check_threads(threads: Option<usize>) -> Result<(), CmdError> {
    let Some(t) = threads else { return Ok(()) };
    let cores = wavetank::pool::cores();
    let most = THREADS_PER_CORE * cores;
    if t == 0 || t > most {
        return Err(CmdError::Input(format!(
            "--threads must be between 1 and {most} ({THREADS_PER_CORE} per core; this machine has \
             {cores} cores) (got {t}); results are the same for any count"
        )));
    }
    if t > cores {
        eprintln!(
            "warning: --threads {t} is more than this machine's {cores} cores: the results \
             are the same for any count, but threads beyond the cores can only slow the frames"
        );
    }
    Ok(())
}

/// Validates `scene` (named `arg` on the command line) and builds its default
/// configuration with the thread count and seed of `s`.
pub fn scene_config(scene: &Scene, arg: &str, s: &SceneArgs) -> Result<SimConfig, CmdError> {
    let origin = format!("{arg} (with command-line overrides)");
    scene
        .validate(&origin)
        .map_err(|e| CmdError::Input(e.to_string()))?;
    let mut cfg = SimConfig::from_scene(scene);
    if let Some(t) = s.threads {
        cfg.threads = t;
    }
    if let Some(seed) = s.seed {
        cfg.seed = seed;
    }
    Ok(cfg)
}

/// Builds the scene and configuration the arguments ask for.
pub fn resolve(a: &RunArgs) -> Result<(Scene, SimConfig, u64), CmdError> {
    let mut scene = load_scene(&a.scene, &a.sim)?;
    if let Some(d) = a.duration {
        scene.time.duration = positive("duration", d, " of seconds")?;
    }
    positive("tolerance", a.tolerance, "")?;
    if a.frames_every == 0 {
        return Err(CmdError::Input(
            "--frames-every must be at least 1 (got 0); --no-frames writes no images".into(),
        ));
    }
    let mut cfg = scene_config(&scene, &a.scene, &a.sim)?;
    cfg.pressure.tolerance = a.tolerance;
    if a.fixes == Toggle::Off {
        cfg.fixes = wavetank::sim::Fixes::off();
        cfg.pressure.density_correction = 0.0;
    }
    if let Some(k) = a.density_correction {
        if !(k.is_finite() && (0.0..=1.0).contains(&k)) {
            return Err(CmdError::Input(format!(
                "--density-correction must be between 0 (off) and 1 (got {k})"
            )));
        }
        cfg.pressure.density_correction = k;
    }
    if let Some(f) = a.separation {
        if !(f.is_finite() && (0.0..=1.0).contains(&f)) {
            return Err(CmdError::Input(format!(
                "--separation must be between 0 (off) and 1 (got {f})"
            )));
        }
        cfg.fixes.separation = f as f32;
    }
    if a.no_reseed {
        cfg.fixes.reseed = false;
    }
    if a.no_volume_control {
        cfg.fixes.volume_control = false;
    }
    if a.no_frame_redo {
        cfg.fixes.redo_fast_frames = false;
    }
    if let Some(r) = a.nearest_bound {
        let max = wavetank::cpu::level_set::LevelSetParams::default().kernel_radius as f64;
        if !(r.is_finite() && (0.0..=max).contains(&r)) {
            return Err(CmdError::Input(format!(
                "--nearest-bound must be between 0 (off) and {max} cells, the level set's \
                 kernel radius (got {r})"
            )));
        }
        cfg.nearest_bound = Some(r as f32);
    }
    if let Some(p) = &a.substep_plan {
        cfg.plan = Some(p.parse().map_err(CmdError::Input)?);
    }
    if let Some(n) = a.volume_steps {
        if !(n.is_finite() && n >= 1.0) {
            return Err(CmdError::Input(format!(
                "--volume-steps must be a number of substeps >= 1 (got {n})"
            )));
        }
        cfg.fixes.volume_steps = n;
    }
    let frames = match a.steps {
        Some(n) => n,
        None => frames_of_duration(&scene)?,
    };
    Ok((scene, cfg, frames))
}

/// Most frames a duration may ask for (`time.duration / time.dt`, rounded): 10⁹, days of
/// running at a millisecond a frame. More is almost surely a mistaken `dt` (a frame of
/// 1e-30 s made 3·10³¹ frames, which used to saturate to 2⁶⁴ − 1 without a word); `--steps`
/// asks for any count.
pub const MAX_DURATION_FRAMES: f64 = 1e9;

/// The frames `scene`'s duration takes at its `dt` (at least 1), or an error naming both
/// when that is more than [`MAX_DURATION_FRAMES`].
pub fn frames_of_duration(scene: &Scene) -> Result<u64, CmdError> {
    let (d, dt) = (scene.time.duration, scene.time.dt);
    let frames = (d / dt).round().max(1.0);
    if frames > MAX_DURATION_FRAMES {
        return Err(CmdError::Input(format!(
            "a duration of {d} s at a frame dt of {dt} s is {frames:.3e} frames, more than the \
             {MAX_DURATION_FRAMES:.0e} a duration may ask for; raise --dt (time.dt), lower \
             --duration (time.duration) or give the frames with --steps"
        )));
    }
    Ok(frames as u64)
}

/// The simulation on the backend asked for: `gpu` on the adapter `--adapter` /
/// `WAVETANK_ADAPTER` names (hardware by default), `auto` on a hardware GPU if there is
/// one, else the CPU.
pub fn make_simulation(
    scene: &Scene,
    cfg: SimConfig,
    backend: BackendChoice,
    adapter: Option<&str>,
    pressure: Option<&str>,
) -> Result<Simulation, CmdError> {
    make_simulation_on(scene, cfg, backend, adapter, pressure, None)
}

/// Says on stderr that `--adapter` does nothing with `--backend cpu` (once, before a
/// command's runs; `WAVETANK_ADAPTER` in the environment is not mentioned: it is meant for
/// whatever runs on a GPU).
pub fn warn_unused_adapter(backend: BackendChoice, adapter: Option<&str>) {
    if let (BackendChoice::Cpu, Some(name)) = (backend, adapter) {
        eprintln!("warning: --adapter {name} is ignored with --backend cpu");
    }
}

/// A 16-cell `tilted` on the backend, adapter and solver asked for (on the device `ctx`
/// when given): the checks a sweep's every run would make (a solver the backend lacks),
/// made once before the sweep starts, and the backend's name.
pub fn probe_simulation(
    backend: BackendChoice,
    adapter: Option<&str>,
    pressure: Option<&str>,
    ctx: Option<&wavetank::gpu::GpuContext>,
) -> Result<Simulation, CmdError> {
    let probe = Scene::builtin("tilted")
        .ok_or_else(|| CmdError::Failed("built-in scene tilted missing".into()))?
        .with_cells_x(16)
        .map_err(|e| CmdError::Failed(e.to_string()))?;
    let cfg = SimConfig::from_scene(&probe);
    make_simulation_on(&probe, cfg, backend, adapter, pressure, ctx)
}

/// Whether `backend` runs on the GPU: `gpu` always, `auto` when an adapter is named
/// (`--adapter`, `WAVETANK_ADAPTER`) or a hardware GPU exists.
pub fn uses_gpu(backend: BackendChoice, adapter: Option<&str>) -> bool {
    use wavetank::gpu::context;
    match backend {
        BackendChoice::Cpu => false,
        BackendChoice::Gpu => true,
        BackendChoice::Auto => {
            adapter.is_some()
                || std::env::var_os(context::ADAPTER_ENV).is_some()
                || context::hardware_present()
        }
    }
}

/// One device for every GPU run of a sweep, on the adapter `--adapter` names (a device per
/// run would be hundreds in one process; lavapipe aborts after about 50). A missing
/// adapter is bad input, named after `flag`.
pub fn sweep_device(
    adapter: Option<&str>,
    flag: &str,
) -> Result<wavetank::gpu::GpuContext, CmdError> {
    wavetank::gpu::GpuContext::new(&wavetank::gpu::AdapterChoice::resolve(adapter))
        .map_err(|e| gpu_error(flag, e))
}

/// [`make_simulation`], with the GPU backend on an existing device when `ctx` is given.
pub fn make_simulation_on(
    scene: &Scene,
    cfg: SimConfig,
    backend: BackendChoice,
    adapter: Option<&str>,
    pressure: Option<&str>,
    ctx: Option<&wavetank::gpu::GpuContext>,
) -> Result<Simulation, CmdError> {
    use wavetank::gpu::{AdapterChoice, GpuBackend, GpuSolver};
    let mut cfg = cfg;
    if !uses_gpu(backend, adapter) {
        if let Some(p) = pressure {
            cfg.pressure.solver = p
                .parse::<PressureSolver>()
                .map_err(|e| CmdError::Input(format!("--pressure: {e}")))?;
        }
        return Simulation::new(scene, cfg).map_err(|e| CmdError::Failed(e.to_string()));
    }
    let solver = match pressure {
        None => GpuSolver::Mgpcg,
        Some("miccg") => {
            return Err(CmdError::Input(
                "--pressure miccg is CPU-only (its factorisation is sequential); the GPU backend offers mgpcg, jpcg, jacobi:N".into(),
            ))
        }
        Some(p) => p
            .parse::<GpuSolver>()
            .map_err(|e| CmdError::Input(format!("--pressure: {e}")))?,
    };
    cfg.pressure.solver = match solver {
        GpuSolver::Mgpcg => PressureSolver::Mgpcg,
        GpuSolver::Jpcg => PressureSolver::Jpcg,
        GpuSolver::Jacobi(n) => PressureSolver::Jacobi(n),
    };
    let choice = AdapterChoice::resolve(adapter);
    let st = wavetank::sim::initial_state(scene, cfg.method, cfg.seed);
    let made = match ctx {
        Some(c) => GpuBackend::with_context(c.clone(), &st),
        None => GpuBackend::new(&st, &choice),
    };
    let mut gpu = made.map_err(|e| gpu_error("--backend gpu", e))?;
    gpu.set_solver(solver);
    Simulation::from_state_on(scene, cfg, st, Some(Box::new(gpu)))
        .map_err(|e| CmdError::Failed(e.to_string()))
}

/// A GPU setup error as a command error: an unmet request (no such adapter, a grid over
/// the device's limits) is bad input (exit 2), anything else a failure (exit 1). The
/// limits' messages name the grid already; the others get `flag` in front.
pub(crate) fn gpu_error(flag: &str, e: wavetank::gpu::GpuError) -> CmdError {
    match e {
        wavetank::gpu::GpuError::NoAdapter { .. } => CmdError::Input(format!("{flag}: {e}")),
        e if e.is_unmet_request() => CmdError::Input(e.to_string()),
        e => CmdError::Failed(format!("{flag}: {e}")),
    }
}

/// `wavetank run ...`
pub fn execute(a: RunArgs) -> Result<ExitCode, CmdError> {
    let (scene, cfg, frames) = resolve(&a)?;
    let opts = RunOptions {
        out_dir: a.out.clone(),
        frames,
        frames_every: a.frames_every,
        images: !a.no_frames,
        save_fields: a.save_fields,
        draw_particles: a.particles,
        progress: !a.quiet,
        timings: !a.no_timings,
    };
    wavetank::run::prepare_out_dir(&opts.out_dir).map_err(|e| CmdError::Input(e.to_string()))?;
    warn_unused_adapter(a.backend, a.adapter.as_deref());
    let interrupt = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupt.clone();
        let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    }
    let mut sim = make_simulation(
        &scene,
        cfg,
        a.backend,
        a.adapter.as_deref(),
        a.pressure.as_deref(),
    )?;
    if !a.quiet {
        eprintln!(
            "wavetank: {} ({}x{}, dx = {} m), {}, {} of {} s, {}",
            scene.name,
            sim.grid().nx,
            sim.grid().ny,
            sim.grid().dx,
            sim.config().method,
            count(frames, "frame"),
            scene.time.dt,
            sim.backend_name()
        );
        let images = if opts.images {
            frames.checked_div(opts.frames_every).map_or(0, |n| n + 1)
        } else {
            0
        };
        if images > MANY_IMAGES {
            eprintln!(
                "note: {images} frame images (every {} frames) and a GIF of as many frames \
                 will be written; --frames-every K writes fewer, --no-frames none",
                opts.frames_every
            );
        }
    }
    let report = run(&mut sim, &opts, &interrupt).map_err(|e| CmdError::Failed(e.to_string()))?;
    let s = &report.summary;
    let out = opts.out_dir.display();
    if report.removed_earlier > 0 {
        eprintln!(
            "note: removed {} of an earlier run in {out} first (frame images, fields, run.gif)",
            count(report.removed_earlier as u64, "file")
        );
    }
    if s.steps == 0 {
        println!("0 frames: the initial state only (frame 0 in metrics.csv and the images)");
    } else {
        println!(
            "{} in {:.1} s ({:.2} ms/frame median, {:.1} substeps/frame); volume {:+.2} %, energy end/start {:.3}",
            count(s.steps, "frame"),
            s.wall_time_s,
            s.median_ms_per_step,
            s.mean_substeps,
            s.volume_change_pct,
            if s.energy_start > 0.0 { s.energy_end / s.energy_start } else { 0.0 }
        );
    }
    println!("wrote {out}/metrics.csv and {out}/summary.json");
    if opts.images {
        println!("wrote {out}/frames/frame_*.png and {out}/run.gif");
    }
    if opts.save_fields {
        println!("wrote {out}/fields/*.npy");
    }
    if s.unconverged_frames > 0 {
        eprintln!(
            "warning: {} had a pressure solve that hit its iteration cap",
            count(s.unconverged_frames, "frame")
        );
    }
    for f in &s.failures {
        eprintln!(
            "failure: {} first at frame {} (value {:.4}, bound {:.4}; seen on {}, worst {:.4})",
            f.name,
            f.first_frame,
            f.value,
            f.bound,
            count(f.frames, "frame"),
            f.worst
        );
    }
    let cap = sim.config().max_substeps;
    if let Some(f) = s.failures.iter().find(|f| f.name == CFL_EXCEEDED) {
        if s.max_substeps_taken >= cap {
            // substeps the worst frame would have needed at the CFL number asked for
            let need = (f.worst / sim.config().cfl * cap as f64).ceil();
            eprintln!(
                "hint: frames were held to --max-substeps {cap} (time.max_substeps); at CFL {} the \
                 fastest frame would have needed about {need:.0} substeps: raise --max-substeps (at most {}) or \
                 shorten the frame (--dt)",
                sim.config().cfl,
                wavetank::scene::MAX_SUBSTEPS_LIMIT
            );
        }
    }
    if s.interrupted {
        eprintln!(
            "interrupted after frame {}: everything up to it is written",
            s.steps
        );
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}

/// `wavetank` with no arguments: the default scene into `out/`.
pub fn execute_default() -> Result<ExitCode, CmdError> {
    use clap::Parser;
    #[derive(Parser)]
    struct Wrap {
        #[command(flatten)]
        a: RunArgs,
    }
    let w = Wrap::parse_from(["wavetank"]);
    execute(w.a)
}
