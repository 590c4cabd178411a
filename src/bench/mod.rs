//! `wavetank bench`: a sweep over method × pressure solver × grid × backend that measures
//! speed and accuracy of each configuration, writes `bench.csv` row by row and draws the
//! speed-vs-accuracy, stage-breakdown and scaling charts.
//!
//! Each configuration runs every scene of [`BenchSettings::scenes`] for the same number of
//! frames (so the same simulated time on every grid: the frame length is the scene's) and
//! derives, each measured, never assumed:
//! - speed: median wall ms per frame of the speed scene (`tilted` when present, else the
//!   first scene) after the warm-up frames, its per-stage medians and mean liquid cells;
//! - volume drift (%) at the end of `hat`, `tilted`, `block`, and the largest |drift|;
//! - the pressure solve's largest relative residual and the largest |div u| (1/s) after
//!   projection, over every frame of every scene;
//! - `still`: the largest speed (m/s) in the last frame and the bottom-pressure error
//!   against ρ·g·h, relative to ρ·g·(mean depth);
//! - self-convergence on `block` and `dam-break`: the area where the liquid region
//!   (phi < 0) at the end differs from the finest grid's run of the same method, solver
//!   and backend, over the fine run's liquid area (the coarse phi is resampled bilinearly
//!   onto the fine grid's cell centres); the finest grid is its own reference (0);
//! - energy: end/start ratio of the grid energy on the speed scene, and the largest rise
//!   above the start (%) over the moving scenes (all but `still`);
//! - `dam-break` against experiment: the least and largest lead of its surge front on
//!   Martin & Moyce's measured one ([`surge_front`]; ~0.2–0.4 in `T` for a converged
//!   solve, the same lead everywhere when the front runs at the measured speed).

use crate::charts::{self, ScalingChart, StackedBars, TradeoffChart, TradeoffPoint};
use crate::compare::failures_seen;
use crate::failure::Failure;
use crate::grid::{CellKind, Field2};
use crate::metrics::TimingLog;
use crate::scene::{MethodName as Method, Scene};
use crate::sim::{FrameMetrics, SimConfig, Simulation, STAGES};
use crate::state::State;
use crate::surge_front;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// Scenes whose volume drift is measured.
pub const VOLUME_SCENES: [&str; 3] = ["hat", "tilted", "block"];
/// Scenes whose self-convergence is measured.
pub const CONVERGENCE_SCENES: [&str; 2] = ["block", "dam-break"];
/// The hydrostatic scene.
pub const STILL_SCENE: &str = "still";
/// The scene timed for speed when present.
pub const SPEED_SCENE: &str = "tilted";
/// The default scene list: every measure.
pub const DEFAULT_SCENES: [&str; 5] = ["tilted", "hat", "block", "dam-break", "still"];
/// Backends the sweep drives.
pub const BACKENDS: [&str; 2] = ["cpu", "gpu"];
/// Pressure solvers (`jacobi:N` with any N ≥ 1; `miccg` on the CPU only).
pub const SOLVERS: [&str; 4] = ["miccg", "mgpcg", "jpcg", "jacobi:N"];

/// Builds the simulation of one scene run of a configuration (backend and solver from the
/// [`BenchPoint`]); the command layer passes one that opens GPU adapters.
pub type MakeBenchSim<'a> =
    dyn Fn(&Scene, SimConfig, &BenchPoint) -> Result<Simulation, String> + 'a;

/// The CPU factory: the point's solver on the CPU backend (refuses the GPU backend).
pub fn make_cpu_sim(scene: &Scene, cfg: SimConfig, p: &BenchPoint) -> Result<Simulation, String> {
    if p.backend != "cpu" {
        return Err(format!("backend {} needs a GPU-capable factory", p.backend));
    }
    let mut cfg = cfg;
    cfg.pressure.solver = p.solver.parse()?;
    Simulation::new(scene, cfg).map_err(|e| e.to_string())
}

/// Why a sweep could not finish (the sweeps' shared error).
pub use crate::sweep::SweepError as BenchError;

mod csv;
mod resume;
pub use csv::{csv_header, csv_row, parse_csv_row, BenchCsv, ReadRow, CSV_COLUMNS};
pub use resume::{load_bench, BenchRecord, ResumedBench};

/// One configuration of the sweep.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct BenchPoint {
    /// Advection method.
    pub method: Method,
    /// Pressure solver name (one of [`SOLVERS`]).
    pub solver: String,
    /// Grid cells along x.
    pub grid: usize,
    /// Backend name (one of [`BACKENDS`]).
    pub backend: String,
}

/// Settings shared by every configuration.
#[derive(Clone, Debug)]
pub struct BenchSettings {
    /// Frames per scene run (after frame 0).
    pub frames: u64,
    /// Leading frames left out of the speed median.
    pub warmup: u64,
    /// Worker threads of the CPU backend.
    pub threads: usize,
    /// Scenes to run (built-in names or files).
    pub scenes: Vec<String>,
}

/// The machine the sweep runs on.
#[derive(Clone, Debug, PartialEq)]
pub struct Machine {
    /// CPU model (`model name` of /proc/cpuinfo, else `unknown`).
    pub cpu_model: String,
    /// Logical cores available to this process.
    pub cores: usize,
}

impl Machine {
    /// Reads the CPU model and the available cores.
    pub fn detect() -> Machine {
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split(':').nth(1))
                    .map(|m| m.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".to_string());
        Machine {
            cpu_model,
            cores: crate::pool::cores(),
        }
    }
}

/// Every figure of one configuration (one row of `bench.csv`). `None` = not measured
/// (its scene was not in the sweep).
#[derive(Clone, Debug, PartialEq)]
pub struct BenchRow {
    /// The configuration.
    pub point: BenchPoint,
    /// Grid cells along y (of the speed scene).
    pub grid_y: usize,
    /// Worker threads.
    pub threads: usize,
    /// GPU adapter name (`-` on the CPU backend).
    pub adapter: String,
    /// The scene timed for speed.
    pub speed_scene: String,
    /// Median wall time per frame after the warm-up (ms).
    pub ms_per_frame: f64,
    /// Median per-stage wall time per frame after the warm-up (ms), in [`STAGES`] order.
    pub stage_ms: [f64; STAGES.len()],
    /// Mean substeps per frame of the speed scene.
    pub substeps_mean: f64,
    /// Mean liquid cells per frame of the speed scene.
    pub liquid_cells_mean: f64,
    /// Volume change at the end (%) per scene of [`VOLUME_SCENES`].
    pub volume_drift_pct: [Option<f64>; 3],
    /// Largest |volume change at the end| over those scenes (%).
    pub volume_drift_max_abs_pct: Option<f64>,
    /// Largest relative residual of any pressure solve.
    pub pressure_residual_max: f64,
    /// Largest |div u| after projection over every frame (1/s).
    pub max_divergence: f64,
    /// `still`: largest speed in the last frame (m/s).
    pub still_max_speed: Option<f64>,
    /// `still`: largest |p − ρ·g·depth| in the bottom row over ρ·g·(mean depth).
    pub still_bottom_pressure_rel_err: Option<f64>,
    /// Self-convergence error per scene of [`CONVERGENCE_SCENES`] (area fraction).
    pub self_convergence: [Option<f64>; 2],
    /// Grid cells along x of the reference run of the self-convergence measure.
    pub reference_grid: usize,
    /// `dam-break` against Martin & Moyce (1952): the least and the largest lead of the
    /// surge front over the measured positions from `T = 0.8` ([`surge_front::lead`], in
    /// `T = t·sqrt(2g/a)`); `None` when `dam-break` was not run or its front did not reach
    /// every position in the frames run.
    pub front_lead: Option<(f64, f64)>,
    /// Grid energy at the end over the start, speed scene.
    pub energy_end_ratio: f64,
    /// Largest rise of the grid energy above its start over the moving scenes (%).
    pub energy_max_rise_pct: f64,
    /// Failures seen in any run (see [`failures_seen`]), prefixed by the scene.
    pub failures: Vec<String>,
}

impl BenchRow {
    /// Mean of the measured self-convergence errors (`None` when none was measured).
    pub fn self_convergence_mean(&self) -> Option<f64> {
        let v: Vec<f64> = self.self_convergence.iter().flatten().copied().collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    }
}

/// Volume change from `first` to `last` (%); 0 for a zero start.
pub fn drift_pct(first: f64, last: f64) -> f64 {
    if first != 0.0 {
        100.0 * (last - first) / first
    } else {
        0.0
    }
}

/// `(end / start, largest rise above the start in %)` of an energy series that started at
/// `first`, ended at `last` and was at most `max` (NaN, NaN for a zero start).
pub fn energy_stats(first: f64, last: f64, max: f64) -> (f64, f64) {
    if first != 0.0 {
        (last / first, (100.0 * (max - first) / first.abs()).max(0.0))
    } else {
        (f64::NAN, f64::NAN)
    }
}

/// Bilinear sample of a cell-centred field of cell size `dx` (m) at `(x, y)` (m), clamped
/// to the outermost cell centres.
pub fn sample_centred(f: &Field2<f32>, dx: f64, x: f64, y: f64) -> f64 {
    let gx = (x / dx - 0.5).clamp(0.0, (f.w - 1) as f64);
    let gy = (y / dx - 0.5).clamp(0.0, (f.h - 1) as f64);
    let (i0, j0) = (gx.floor() as usize, gy.floor() as usize);
    let (i1, j1) = ((i0 + 1).min(f.w - 1), (j0 + 1).min(f.h - 1));
    let (tx, ty) = (gx - i0 as f64, gy - j0 as f64);
    let v = |i, j| f.at(i, j) as f64;
    (1.0 - ty) * ((1.0 - tx) * v(i0, j0) + tx * v(i1, j0))
        + ty * ((1.0 - tx) * v(i0, j1) + tx * v(i1, j1))
}

/// Symmetric-difference area of the liquid regions `phi < 0` of a run (`phi`, cell size
/// `dx` in m) and a reference run on a finer (or equal) grid (`reference`, `dx_ref`), over
/// the reference's liquid area. `phi` is resampled bilinearly at the reference's cell
/// centres. NaN when the reference has no liquid.
pub fn symmetric_difference(
    phi: &Field2<f32>,
    dx: f64,
    reference: &Field2<f32>,
    dx_ref: f64,
) -> f64 {
    let (mut diff, mut liquid) = (0usize, 0usize);
    for j in 0..reference.h {
        for i in 0..reference.w {
            let r = reference.at(i, j) < 0.0;
            let x = (i as f64 + 0.5) * dx_ref;
            let y = (j as f64 + 0.5) * dx_ref;
            let c = sample_centred(phi, dx, x, y) < 0.0;
            liquid += r as usize;
            diff += (r != c) as usize;
        }
    }
    if liquid == 0 {
        f64::NAN
    } else {
        diff as f64 / liquid as f64
    }
}

/// Largest error of the bottom-row pressure against hydrostatics, relative to
/// ρ·g·(mean depth): for every column whose bottom cell is liquid, the depth of that cell's
/// centre is the surface height (the zero crossing of phi going up the column, linear
/// between cell centres) minus its centre height, and the expected pressure ρ·|g|·depth
/// (Pa). NaN when no bottom cell is liquid.
pub fn bottom_pressure_error(state: &State, rho: f64, gravity: f64) -> f64 {
    let g = state.grid;
    let dx = g.dx as f64;
    let (mut worst, mut depth_sum, mut n) = (0.0f64, 0.0f64, 0usize);
    for i in 0..g.nx {
        if state.kinds.at(i, 0) != CellKind::Liquid {
            continue;
        }
        let mut surface = g.ny as f64 * dx;
        for j in 1..g.ny {
            let (a, b) = (state.phi.at(i, j - 1) as f64, state.phi.at(i, j) as f64);
            if a < 0.0 && b >= 0.0 {
                surface = (j as f64 - 0.5 + a / (a - b)) * dx;
                break;
            }
        }
        let depth = surface - 0.5 * dx;
        let want = rho * gravity * depth;
        worst = worst.max((state.pressure.at(i, 0) as f64 - want).abs());
        depth_sum += surface;
        n += 1;
    }
    if n == 0 || depth_sum <= 0.0 {
        return f64::NAN;
    }
    worst / (rho * gravity * depth_sum / n as f64)
}

/// Loads a scene of the sweep at `grid` cells along x.
pub fn scene_at(name: &str, grid: usize) -> Result<Scene, BenchError> {
    let s = Scene::load(name).map_err(|e| BenchError::Input(format!("--scenes: {e}")))?;
    let s = s
        .with_cells_x(grid)
        .map_err(|e| BenchError::Input(format!("--grids {grid} for scene {name}: {e}")))?;
    s.validate(&format!("{name} at --grids {grid}"))
        .map_err(|e| BenchError::Input(e.to_string()))?;
    Ok(s)
}

/// Running statistics of one scene's frames, in memory that does not grow with the run.
struct SceneStats {
    first: FrameMetrics,
    last: FrameMetrics,
    pressure_residual_max: f64,
    max_divergence: f64,
    /// Largest grid energy of any frame (J/m).
    energy_max: f64,
    /// Times and substeps of the frames after the warm-up.
    timed: TimingLog,
    /// Liquid cells summed over the frames after the warm-up.
    liquid_cells_sum: f64,
    front: Option<surge_front::FrontTrack>,
}

impl SceneStats {
    /// The statistics of frame 0 (`first`) of `scene`.
    fn new(first: FrameMetrics, scene: &Scene) -> SceneStats {
        SceneStats {
            pressure_residual_max: first.pressure_residual,
            max_divergence: first.m.max_divergence,
            energy_max: grid_energy(&first),
            timed: TimingLog::new(),
            liquid_cells_sum: 0.0,
            front: surge_front::Column::of(scene).map(|c| {
                let mut t = surge_front::FrontTrack::new(c);
                t.add(&first);
                t
            }),
            last: first.clone(),
            first,
        }
    }

    /// Folds in the next frame; frames up to `warmup` are not timed.
    fn add(&mut self, f: FrameMetrics, warmup: u64) {
        self.pressure_residual_max = self.pressure_residual_max.max(f.pressure_residual);
        self.max_divergence = self.max_divergence.max(f.m.max_divergence);
        self.energy_max = self.energy_max.max(grid_energy(&f));
        if f.step > warmup {
            self.timed.add(&f);
            self.liquid_cells_sum += f.m.liquid_cells as f64;
        }
        if let Some(front) = &mut self.front {
            front.add(&f);
        }
        self.last = f;
    }
}

/// What one scene's run left: its statistics, the final state, the backend's name and
/// what the failure detector saw.
struct SceneRun {
    stats: SceneStats,
    state: State,
    backend_name: String,
    failures: Vec<Failure>,
}

/// Grid energy (kinetic + potential) of a frame (J/m).
fn grid_energy(f: &FrameMetrics) -> f64 {
    f.m.kinetic_energy + f.m.potential_energy
}

/// Runs one scene for `frames` frames after frame 0, timing those after `warmup`; `None`
/// when interrupted.
fn run_scene(
    sim: Result<Simulation, String>,
    scene: &Scene,
    frames: u64,
    warmup: u64,
    interrupt: &AtomicBool,
) -> Result<Option<SceneRun>, BenchError> {
    let mut sim = sim.map_err(BenchError::Sim)?;
    let mut stats = SceneStats::new(sim.measure_now(), scene);
    for _ in 0..frames {
        if interrupt.load(Ordering::SeqCst) {
            return Ok(None);
        }
        stats.add(sim.step_frame(), warmup);
        if let Some(e) = sim.fault() {
            return Err(BenchError::Sim(e));
        }
    }
    Ok(Some(SceneRun {
        stats,
        state: sim.state(),
        backend_name: sim.backend_name(),
        failures: sim.failures().to_vec(),
    }))
}

/// Orders the sweep: for each backend, solver and method, grids from the finest down (the
/// finest run is the self-convergence reference of the coarser ones).
pub fn order_points(points: &mut [BenchPoint]) {
    points.sort_by(|a, b| {
        (&a.backend, &a.solver, a.method as u8)
            .cmp(&(&b.backend, &b.solver, b.method as u8))
            .then(b.grid.cmp(&a.grid))
    });
}

/// Relative work of a configuration (for the progress ETA): cells × frames, with the
/// CFL substeps growing with the grid.
pub fn work(p: &BenchPoint) -> u64 {
    (p.grid as u64).pow(3)
}

/// Final phi (m), its cell size (m) and grid cells along x of the finest run of each
/// (backend, solver, method, scene): the self-convergence references.
pub type References = HashMap<RefKey, (Field2<f32>, f64, usize)>;

/// A self-convergence reference's backend, solver, method and scene.
pub type RefKey = (String, String, Method, String);

/// Runs one configuration on the CPU ([`run_point_on`] with [`make_cpu_sim`]).
pub fn run_point(
    p: &BenchPoint,
    settings: &BenchSettings,
    refs: &mut References,
    interrupt: &AtomicBool,
) -> Result<Option<BenchRow>, BenchError> {
    run_point_on(p, settings, refs, interrupt, &make_cpu_sim)
}

/// Runs one configuration with the simulations built by `make`. `refs` holds the final phi
/// (and dx) of the finest run of each backend/solver/method/scene, filled by the first
/// (finest) run. `None` when interrupted.
pub fn run_point_on(
    p: &BenchPoint,
    settings: &BenchSettings,
    refs: &mut References,
    interrupt: &AtomicBool,
    make: &MakeBenchSim,
) -> Result<Option<BenchRow>, BenchError> {
    let speed_scene = if settings.scenes.iter().any(|s| s == SPEED_SCENE) {
        SPEED_SCENE.to_string()
    } else {
        settings
            .scenes
            .first()
            .cloned()
            .ok_or_else(|| BenchError::Input("--scenes: no scene given".into()))?
    };
    let mut row = BenchRow {
        point: p.clone(),
        grid_y: 0,
        threads: settings.threads,
        adapter: "-".into(),
        speed_scene: speed_scene.clone(),
        ms_per_frame: f64::NAN,
        stage_ms: [f64::NAN; STAGES.len()],
        substeps_mean: f64::NAN,
        liquid_cells_mean: f64::NAN,
        volume_drift_pct: [None; 3],
        volume_drift_max_abs_pct: None,
        pressure_residual_max: 0.0,
        max_divergence: 0.0,
        still_max_speed: None,
        still_bottom_pressure_rel_err: None,
        self_convergence: [None; 2],
        reference_grid: p.grid,
        front_lead: None,
        energy_end_ratio: f64::NAN,
        energy_max_rise_pct: 0.0,
        failures: vec![],
    };
    for name in &settings.scenes {
        let scene = scene_at(name, p.grid)?;
        let mut cfg = SimConfig::from_scene(&scene);
        cfg.method = p.method;
        cfg.threads = settings.threads;
        let sim = make(&scene, cfg, p);
        let Some(SceneRun {
            stats: run,
            state,
            backend_name,
            failures,
        }) = run_scene(sim, &scene, settings.frames, settings.warmup, interrupt)?
        else {
            return Ok(None);
        };
        if p.backend != "cpu" {
            row.adapter = backend_name;
        }
        row.pressure_residual_max = row.pressure_residual_max.max(run.pressure_residual_max);
        row.max_divergence = row.max_divergence.max(run.max_divergence);
        for e in failures_seen(&failures) {
            row.failures.push(format!("{name}: {e}"));
        }
        let (end_ratio, rise) = energy_stats(
            grid_energy(&run.first),
            grid_energy(&run.last),
            run.energy_max,
        );
        if name != STILL_SCENE {
            row.energy_max_rise_pct = row.energy_max_rise_pct.max(rise);
        }
        if *name == speed_scene {
            row.ms_per_frame = run.timed.median_ms_per_step();
            for (k, s) in row.stage_ms.iter_mut().enumerate() {
                *s = run.timed.median_ms_of_stage(k);
            }
            row.substeps_mean = run.timed.mean_substeps();
            row.liquid_cells_mean = run.liquid_cells_sum / run.timed.frames().max(1) as f64;
            row.energy_end_ratio = end_ratio;
            row.grid_y = state.grid.ny;
        }
        if let Some(k) = VOLUME_SCENES.iter().position(|s| s == name) {
            row.volume_drift_pct[k] = Some(drift_pct(run.first.m.volume, run.last.m.volume));
        }
        if name == STILL_SCENE {
            row.still_max_speed = Some(run.last.m.max_speed);
            let g = scene.physics.gravity;
            row.still_bottom_pressure_rel_err = Some(bottom_pressure_error(
                &state,
                scene.physics.density,
                g[0].hypot(g[1]),
            ));
        }
        if let Some(front) = &run.front {
            let lead = surge_front::lead(&front.points());
            if lead.iter().all(|p| p.1.is_some()) {
                row.front_lead = surge_front::lead_range(&lead);
            }
        }
        if let Some(k) = CONVERGENCE_SCENES.iter().position(|s| s == name) {
            let key = (p.backend.clone(), p.solver.clone(), p.method, name.clone());
            let dx = state.grid.dx as f64;
            let (rphi, rdx, rgrid) = refs
                .entry(key)
                .or_insert_with(|| (state.phi.clone(), dx, p.grid))
                .clone();
            row.reference_grid = rgrid;
            row.self_convergence[k] = Some(if rgrid == p.grid {
                0.0
            } else {
                symmetric_difference(&state.phi, dx, &rphi, rdx)
            });
        }
    }
    row.volume_drift_max_abs_pct = row
        .volume_drift_pct
        .iter()
        .flatten()
        .map(|v| v.abs())
        .reduce(f64::max);
    Ok(Some(row))
}

/// Fills `refs` for `p` by running its self-convergence scenes ([`CONVERGENCE_SCENES`] of
/// `settings`) again: for a resumed sweep whose finest configuration of a backend, solver
/// and method is already measured but coarser ones are not. The runs are deterministic,
/// so the final phi is the one that configuration's row was measured with. `false` when
/// interrupted.
pub fn fill_references(
    p: &BenchPoint,
    settings: &BenchSettings,
    refs: &mut References,
    interrupt: &AtomicBool,
    make: &MakeBenchSim,
) -> Result<bool, BenchError> {
    for name in settings
        .scenes
        .iter()
        .filter(|s| CONVERGENCE_SCENES.contains(&s.as_str()))
    {
        let key = (p.backend.clone(), p.solver.clone(), p.method, name.clone());
        if refs.contains_key(&key) {
            continue;
        }
        let scene = scene_at(name, p.grid)?;
        let mut cfg = SimConfig::from_scene(&scene);
        cfg.method = p.method;
        cfg.threads = settings.threads;
        let sim = make(&scene, cfg, p);
        let Some(run) = run_scene(sim, &scene, settings.frames, settings.warmup, interrupt)? else {
            return Ok(false);
        };
        let dx = run.state.grid.dx as f64;
        refs.insert(key, (run.state.phi, dx, p.grid));
    }
    Ok(true)
}

fn label(p: &BenchPoint) -> String {
    format!("{}/{}", p.backend, p.solver)
}

/// Draws every chart of a sweep into `dir`; returns the file names written.
pub fn write_charts(rows: &[BenchRow], dir: &Path) -> (Vec<String>, Option<BenchError>) {
    let mut files = Vec::new();
    let mut error = None;
    // a chart that cannot be written keeps the first error; the others are still written
    let mut emit = |name: &str, res: Result<Vec<PathBuf>, charts::ChartError>| match res {
        Ok(_) => {
            files.push(format!("{name}.png"));
            files.push(format!("{name}.svg"));
        }
        Err(e) => {
            error.get_or_insert(BenchError::Chart(e));
        }
    };
    let tradeoff = |err: &dyn Fn(&BenchRow) -> Option<f64>| -> Vec<TradeoffPoint> {
        rows.iter()
            .filter_map(|r| {
                err(r).map(|e| TradeoffPoint {
                    method: r.point.method.to_string(),
                    solver: label(&r.point),
                    grid: r.point.grid,
                    ms: r.ms_per_frame,
                    error: e,
                })
            })
            .collect()
    };
    let frames_note = |rows: &[BenchRow]| {
        rows.first()
            .map(|r| format!(" ({} scene, threads {})", r.speed_scene, r.threads))
            .unwrap_or_default()
    };
    emit(
        "speed_vs_volume_drift",
        charts::write_chart(
            &TradeoffChart {
                title: format!("speed vs volume drift{}", frames_note(rows)),
                y_label: "largest |volume drift| on hat, tilted, block (%)".into(),
                points: tradeoff(&|r| r.volume_drift_max_abs_pct),
            },
            &dir.join("speed_vs_volume_drift"),
        ),
    );
    emit(
        "speed_vs_self_convergence",
        charts::write_chart(
            &TradeoffChart {
                title: "speed vs self-convergence (finest grid is the reference, not drawn)".into(),
                y_label: "liquid region error vs finest grid (area fraction)".into(),
                points: tradeoff(&|r| {
                    (r.point.grid != r.reference_grid)
                        .then(|| r.self_convergence_mean())
                        .flatten()
                }),
            },
            &dir.join("speed_vs_self_convergence"),
        ),
    );
    emit(
        "speed_vs_still_water",
        charts::write_chart(
            &TradeoffChart {
                title: "speed vs still-water error".into(),
                y_label: "still: max speed after the run (m/s)".into(),
                points: tradeoff(&|r| r.still_max_speed),
            },
            &dir.join("speed_vs_still_water"),
        ),
    );
    // stage breakdown at 128² when swept, else at the largest grid
    let grid = if rows.iter().any(|r| r.point.grid == 128) {
        128
    } else {
        rows.iter().map(|r| r.point.grid).max().unwrap_or(0)
    };
    let used: Vec<usize> = (0..STAGES.len())
        .filter(|&k| {
            rows.iter()
                .any(|r| r.point.grid == grid && r.stage_ms[k].is_finite() && r.stage_ms[k] > 0.0)
        })
        .collect();
    emit(
        "stage_breakdown",
        charts::write_chart(
            &StackedBars {
                title: format!("median ms per stage per frame at {grid}² (speed scene)"),
                y_label: "ms per frame".into(),
                segments: used.iter().map(|&k| STAGES[k].to_string()).collect(),
                bars: rows
                    .iter()
                    .filter(|r| r.point.grid == grid)
                    .map(|r| {
                        (
                            format!("{} {}", r.point.method, label(&r.point)),
                            used.iter().map(|&k| r.stage_ms[k]).collect(),
                        )
                    })
                    .collect(),
            },
            &dir.join("stage_breakdown"),
        ),
    );
    let mut groups: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for r in rows {
        let name = format!("{} {}", label(&r.point), r.point.method);
        let pt = (r.liquid_cells_mean, r.ms_per_frame);
        match groups.iter_mut().find(|g| g.0 == name) {
            Some(g) => g.1.push(pt),
            None => groups.push((name, vec![pt])),
        }
    }
    emit(
        "scaling",
        charts::write_chart(
            &ScalingChart {
                title: "ms per frame vs liquid cells (fitted power law)".into(),
                x_label: "mean liquid cells".into(),
                y_label: "ms per frame".into(),
                groups,
            },
            &dir.join("scaling"),
        ),
    );
    (files, error)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::GridSize;

    fn disk(n: usize, dx: f64, c: (f64, f64), r: f64) -> Field2<f32> {
        let mut f = Field2::new(n, n, 0.0f32);
        for j in 0..n {
            for i in 0..n {
                let (x, y) = ((i as f64 + 0.5) * dx, (j as f64 + 0.5) * dx);
                f.set(i, j, ((x - c.0).hypot(y - c.1) - r) as f32);
            }
        }
        f
    }

    #[test]
    fn shifted_disk_has_the_lens_formula_error() {
        // two disks of radius r, centres d apart: symmetric difference = 2(πr² − lens)
        let (r, d) = (0.25f64, 0.1f64);
        let lens = 2.0 * r * r * (d / (2.0 * r)).acos() - 0.5 * d * (4.0 * r * r - d * d).sqrt();
        let want = 2.0 * (std::f64::consts::PI * r * r - lens) / (std::f64::consts::PI * r * r);
        let fine = disk(400, 1.0 / 400.0, (0.5, 0.5), r);
        let coarse = disk(100, 1.0 / 100.0, (0.5 + d, 0.5), r);
        let got = symmetric_difference(&coarse, 0.01, &fine, 1.0 / 400.0);
        assert!((got - want).abs() < 0.01, "got {got}, want {want}");
        // the same disk on a coarser grid: only a thin rim differs
        let same = disk(100, 0.01, (0.5, 0.5), r);
        let e = symmetric_difference(&same, 0.01, &fine, 1.0 / 400.0);
        assert!(e < 0.02, "{e}");
        // no reference liquid
        let dry = Field2::new(4, 4, 1.0f32);
        assert!(symmetric_difference(&same, 0.01, &dry, 0.25).is_nan());
    }

    #[test]
    fn constant_series_has_zero_drift_and_no_energy_rise() {
        assert_eq!(drift_pct(2.0, 2.0), 0.0);
        assert!((drift_pct(2.0, 2.2) - 10.0).abs() < 1e-12);
        assert_eq!(drift_pct(0.0, 1.0), 0.0);
        assert_eq!(energy_stats(3.0, 3.0, 3.0), (1.0, 0.0));
        let (r, rise) = energy_stats(10.0, 9.0, 12.0);
        assert!((r - 0.9).abs() < 1e-12 && (rise - 20.0).abs() < 1e-12);
    }

    #[test]
    fn hydrostatic_pressure_has_zero_bottom_error() {
        let (n, dx) = (8usize, 0.1f32);
        let mut st = State::empty(GridSize { nx: n, ny: n, dx });
        let h = 0.43f64; // surface height (m)
        for j in 0..n {
            for i in 0..n {
                let y = (j as f64 + 0.5) * dx as f64;
                st.phi.set(i, j, (y - h) as f32);
                if y < h {
                    st.kinds.set(i, j, CellKind::Liquid);
                    st.pressure.set(i, j, (1000.0 * 9.81 * (h - y)) as f32);
                }
            }
        }
        let e = bottom_pressure_error(&st, 1000.0, 9.81);
        assert!(e < 1e-5, "{e}");
        st.pressure.set(3, 0, st.pressure.at(3, 0) * 1.1);
        let e = bottom_pressure_error(&st, 1000.0, 9.81);
        // 10 % of the bottom depth (h − dx/2) relative to the mean surface height h
        assert!((e - 0.1 * (h - 0.05) / h).abs() < 1e-4, "{e}");
    }

    #[test]
    fn csv_rows_match_the_header_and_leave_unmeasured_cells_empty() {
        let m = Machine {
            cpu_model: "Test CPU, 2 GHz".into(),
            cores: 2,
        };
        let s = BenchSettings {
            frames: 10,
            warmup: 2,
            threads: 2,
            scenes: vec!["tilted".into()],
        };
        let r = BenchRow {
            point: BenchPoint {
                method: Method::Pic,
                solver: "miccg".into(),
                grid: 32,
                backend: "cpu".into(),
            },
            grid_y: 32,
            threads: 2,
            adapter: "-".into(),
            speed_scene: "tilted".into(),
            ms_per_frame: 1.5,
            stage_ms: [0.1; STAGES.len()],
            substeps_mean: 2.0,
            liquid_cells_mean: 300.0,
            volume_drift_pct: [None, Some(-1.5), None],
            volume_drift_max_abs_pct: Some(1.5),
            pressure_residual_max: 1e-7,
            max_divergence: 1e-4,
            still_max_speed: None,
            still_bottom_pressure_rel_err: None,
            self_convergence: [None; 2],
            reference_grid: 32,
            front_lead: Some((0.25, 0.375)),
            energy_end_ratio: 0.9,
            energy_max_rise_pct: 0.0,
            failures: vec!["tilted: a \"quoted\" failure".into()],
        };
        let header = csv_header();
        let row = csv_row(&m, &s, &r);
        // split outside quotes
        let mut cells = vec![String::new()];
        let mut quoted = false;
        for ch in row.chars() {
            match ch {
                '"' => quoted = !quoted,
                ',' if !quoted => cells.push(String::new()),
                c => cells.last_mut().unwrap().push(c),
            }
        }
        let cols: Vec<&str> = header.split(',').collect();
        assert_eq!(cells.len(), cols.len(), "{row}");
        let at = |name: &str| &cells[cols.iter().position(|c| *c == name).unwrap()];
        assert_eq!(at("cpu_model"), "Test CPU, 2 GHz");
        assert_eq!(at("volume_drift_hat_pct"), "");
        assert_eq!(at("volume_drift_tilted_pct").parse::<f64>().unwrap(), -1.5);
        assert_eq!(at("method"), "pic");
        assert_eq!(at("front_lead_max").parse::<f64>().unwrap(), 0.375);
        assert_eq!(at("failures"), "tilted: a 'quoted' failure");
    }

    #[test]
    fn an_interrupted_configuration_gives_no_row_and_the_csv_keeps_its_header() {
        let p = BenchPoint {
            method: Method::Pic,
            solver: "miccg".into(),
            grid: 16,
            backend: "cpu".into(),
        };
        let s = BenchSettings {
            frames: 3,
            warmup: 1,
            threads: 1,
            scenes: vec!["tilted".into()],
        };
        let stop = AtomicBool::new(true);
        let mut refs = References::new();
        assert!(run_point(&p, &s, &mut refs, &stop).unwrap().is_none());
        let go = AtomicBool::new(false);
        let row = run_point(&p, &s, &mut refs, &go).unwrap().unwrap();
        assert!(row.ms_per_frame > 0.0 && row.volume_drift_pct[1].is_some());
        assert!(row.volume_drift_pct[0].is_none(), "hat was not run");
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("bench.csv");
        let mut csv = BenchCsv::create(&path).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 1);
        csv.write(&Machine::detect(), &s, &row).unwrap();
        // flushed at once: readable while the writer is still open
        assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 2);
    }

    #[test]
    fn sweep_order_puts_the_finest_grid_first() {
        let p = |m, g| BenchPoint {
            method: m,
            solver: "miccg".into(),
            grid: g,
            backend: "cpu".into(),
        };
        let mut v = vec![
            p(Method::Flip, 16),
            p(Method::Pic, 16),
            p(Method::Flip, 32),
            p(Method::Pic, 32),
        ];
        order_points(&mut v);
        assert_eq!(
            v,
            vec![
                p(Method::Pic, 32),
                p(Method::Pic, 16),
                p(Method::Flip, 32),
                p(Method::Flip, 16)
            ]
        );
    }
}
