//! `wavetank stability`: where each method fails. Sweeps sideways acceleration × frame
//! length on `tilted` (gravity `(a, −9.8)`, the seed's §3.2 failure: 15 m/s² at 0.033 s),
//! and shake amplitude × period on `shake`, each with the fixes on and off, and records per
//! point whether the run passed, its first failure, volume drift, worst clump and cost.

use crate::failure::names;
use crate::scene::{MethodName as Method, Scene, Shake};
use crate::sim::{Fixes, SimConfig, Simulation};
pub use crate::sweep::ResumeError;
use crate::sweep::{bound_cells, read_record, read_rows, start_csv, write_record};
use std::io::Write;
use std::path::Path;

/// The failures that make a point fail. `cfl_exceeded` and `pressure_not_converged` are
/// causes, recorded in the CSV but not failures of the result by themselves.
pub const FAILING: [&str; 5] = [
    names::NON_FINITE,
    names::VOLUME_DRIFT,
    names::CLUMPING,
    names::COINCIDENT,
    names::ENERGY,
];

/// The paper's failure point: sideways acceleration (m/s²) and frame length (s).
pub const PAPER_FAILURE: (f64, f64) = (15.0, 0.033);

/// What to sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepPlan {
    /// Methods.
    pub methods: Vec<Method>,
    /// Sideways accelerations on `tilted` (m/s²).
    pub accelerations: Vec<f64>,
    /// Frame lengths (s).
    pub dts: Vec<f64>,
    /// Shake amplitudes along x (m/s²).
    pub shake_amplitudes: Vec<f64>,
    /// Shake periods (s).
    pub shake_periods: Vec<f64>,
    /// Grid cells along x.
    pub cells: usize,
    /// Simulated time per point (s).
    pub duration: f64,
    /// Worker threads.
    pub threads: usize,
}

impl SweepPlan {
    /// The full sweep: 0–30 m/s² × 0.005–0.05 s, shake 2–20 m/s² × 0.5–4 s, 48², 3 s.
    pub fn full(methods: Vec<Method>, threads: usize) -> Self {
        SweepPlan {
            methods,
            accelerations: vec![0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0],
            dts: vec![0.005, 0.01, 0.02, 0.033, 0.05],
            shake_amplitudes: vec![2.0, 5.0, 10.0, 20.0],
            shake_periods: vec![0.5, 1.0, 2.0, 4.0],
            cells: 48,
            duration: 3.0,
            threads,
        }
    }

    /// The CI smoke sweep: the paper's failure point and a calm one, one shake point, 32².
    pub fn quick(methods: Vec<Method>, threads: usize) -> Self {
        SweepPlan {
            methods,
            accelerations: vec![0.0, 15.0],
            dts: vec![0.033],
            shake_amplitudes: vec![5.0],
            shake_periods: vec![1.0],
            cells: 32,
            duration: 3.0,
            threads,
        }
    }

    /// All points in sweep order.
    pub fn points(&self) -> Vec<Point> {
        let mut v = vec![];
        for &m in &self.methods {
            for fixes in [false, true] {
                for &dt in &self.dts {
                    for &a in &self.accelerations {
                        v.push(Point {
                            method: m,
                            fixes,
                            kind: PointKind::Tilted { a, dt },
                        });
                    }
                }
                for &period in &self.shake_periods {
                    for &amp in &self.shake_amplitudes {
                        v.push(Point {
                            method: m,
                            fixes,
                            kind: PointKind::Shake { amp, period },
                        });
                    }
                }
            }
        }
        v
    }
}

/// Which experiment a point belongs to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PointKind {
    /// `tilted` with gravity `(a, −9.8)` and frame length `dt` (s).
    Tilted {
        /// Sideways acceleration (m/s²).
        a: f64,
        /// Frame length (s).
        dt: f64,
    },
    /// `shake` with amplitude `amp` (m/s², along x) and `period` (s).
    Shake {
        /// Amplitude (m/s²).
        amp: f64,
        /// Period (s).
        period: f64,
    },
}

/// `tilted a = 15 m/s², dt = 0.033 s` / `shake amplitude = 2 m/s², period = 2 s`: how the
/// progress lines name a point.
impl std::fmt::Display for PointKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PointKind::Tilted { a, dt } => write!(f, "tilted a = {a} m/s², dt = {dt} s"),
            PointKind::Shake { amp, period } => {
                write!(f, "shake amplitude = {amp} m/s², period = {period} s")
            }
        }
    }
}

/// One sweep point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Method.
    pub method: Method,
    /// Fixes on (adaptive substeps, separation, reseeding, volume and density correction)
    /// or off (the seed's configuration: one step per frame, none of the fixes).
    pub fixes: bool,
    /// Experiment.
    pub kind: PointKind,
}

/// The outcome of one point.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// The point.
    pub point: Point,
    /// No failure of [`FAILING`] was seen.
    pub pass: bool,
    /// First failing failure's name and frame (`None` when passed).
    pub first_failure: Option<(String, u64)>,
    /// Every failure name seen (causes included), `;`-separated.
    pub all_failures: String,
    /// Volume change at the end (%).
    pub volume_drift_pct: f64,
    /// Largest |volume change| over the run (%).
    pub max_volume_excursion_pct: f64,
    /// Most particles in one cell over the run.
    pub max_clump: usize,
    /// Median wall time per frame (ms).
    pub ms_per_frame: f64,
    /// Frames run.
    pub frames: u64,
    /// The backend that ran it: `cpu` or `gpu`.
    pub backend: String,
}

/// Why a point could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum StabilityError {
    /// The built-in scene is missing or invalid (a bug).
    #[error("scene setup failed: {0}")]
    Scene(String),
    /// The simulation could not start.
    #[error("simulation setup failed: {0}")]
    Sim(String),
}

/// Builds the scene and configuration of a point.
pub fn setup(p: &Point, plan: &SweepPlan) -> Result<(Scene, SimConfig, u64), StabilityError> {
    let base = match p.kind {
        PointKind::Tilted { .. } => "tilted",
        PointKind::Shake { .. } => "shake",
    };
    let mut scene = Scene::builtin(base)
        .ok_or_else(|| StabilityError::Scene(format!("built-in `{base}` missing")))?
        .with_cells_x(plan.cells)
        .map_err(|e| StabilityError::Scene(e.to_string()))?;
    match p.kind {
        PointKind::Tilted { a, dt } => {
            scene.physics.gravity = [a, -9.8];
            scene.time.dt = dt;
        }
        PointKind::Shake { amp, period } => {
            scene.physics.shake = Some(Shake {
                amplitude: [amp, 0.0],
                period,
                phase: 0.0,
            });
        }
    }
    scene.time.duration = plan.duration;
    scene.method.name = p.method;
    if !p.fixes {
        scene.time.max_substeps = 1;
    }
    scene
        .validate("stability sweep")
        .map_err(|e| StabilityError::Scene(e.to_string()))?;
    let mut cfg = SimConfig::from_scene(&scene);
    cfg.threads = plan.threads;
    if !p.fixes {
        cfg.fixes = Fixes::off();
        cfg.pressure.density_correction = 0.0;
    }
    let frames = (plan.duration / scene.time.dt).round().max(1.0) as u64;
    Ok((scene, cfg, frames))
}

/// Runs one point to its end (or to its first non-finite frame) on the CPU backend.
pub fn run_point(p: &Point, plan: &SweepPlan) -> Result<Outcome, StabilityError> {
    run_point_with(p, plan, &|scene, cfg| {
        Simulation::new(scene, cfg).map_err(|e| e.to_string())
    })
}

/// How a sweep builds each point's simulation from its scene and configuration: on the
/// CPU ([`run_point`]), or on a GPU device shared by every point, with a chosen pressure
/// solver (`wavetank stability --backend`, `--adapter`, `--pressure`).
pub type MakeSimulation<'a> = &'a dyn Fn(&Scene, SimConfig) -> Result<Simulation, String>;

/// [`run_point`] on the simulation `make` builds.
pub fn run_point_with(
    p: &Point,
    plan: &SweepPlan,
    make: MakeSimulation,
) -> Result<Outcome, StabilityError> {
    let (scene, cfg, frames) = setup(p, plan)?;
    let mut sim = make(&scene, cfg).map_err(StabilityError::Sim)?;
    // "cpu" or "gpu" (the adapter and threads are in the maps' note)
    let backend = sim.backend_kind().to_string();
    let f0 = sim.measure_now();
    let mut max_clump = f0.m.max_particles_per_cell;
    let mut max_exc = 0.0f64;
    let mut end = 0.0;
    let mut ms = vec![];
    let mut done = 0;
    for _ in 0..frames {
        let f = sim.step_frame();
        done += 1;
        max_clump = max_clump.max(f.m.max_particles_per_cell);
        if f.volume_change_pct.is_finite() {
            max_exc = max_exc.max(f.volume_change_pct.abs());
        }
        end = f.volume_change_pct;
        ms.push(f.step_ms);
        if f.failures.contains(&names::NON_FINITE) {
            break;
        }
    }
    let failing: Vec<_> = sim
        .failures()
        .iter()
        .filter(|f| FAILING.contains(&f.name))
        .collect();
    let first = failing
        .iter()
        .min_by_key(|f| f.first_frame)
        .map(|f| (f.name.to_string(), f.first_frame));
    Ok(Outcome {
        point: *p,
        pass: failing.is_empty(),
        first_failure: first,
        all_failures: sim
            .failures()
            .iter()
            .map(|f| f.name)
            .collect::<Vec<_>>()
            .join(";"),
        volume_drift_pct: end,
        max_volume_excursion_pct: max_exc,
        max_clump,
        ms_per_frame: crate::metrics::median(&ms),
        frames: done,
        backend,
    })
}

/// Header of `stability.csv`.
pub const CSV_HEADER: &str = "sweep,method,fixes,a,dt,shake_amplitude,shake_period,pass,first_failure,first_failure_frame,failures_seen,volume_drift_pct,max_volume_excursion_pct,max_clump,ms_per_frame,frames,backend";

/// One CSV row.
pub fn csv_row(o: &Outcome) -> String {
    let p = &o.point;
    let (sweep, a, dt, amp, per) = match p.kind {
        PointKind::Tilted { a, dt } => (
            "tilted",
            format!("{a}"),
            format!("{dt}"),
            "".into(),
            "".into(),
        ),
        PointKind::Shake { amp, period } => (
            "shake",
            "".to_string(),
            "".to_string(),
            format!("{amp}"),
            format!("{period}"),
        ),
    };
    let (ff, fff) = match &o.first_failure {
        Some((n, f)) => (n.clone(), f.to_string()),
        None => (String::new(), String::new()),
    };
    format!(
        "{sweep},{},{},{a},{dt},{amp},{per},{},{ff},{fff},{},{:.4},{:.4},{},{:.3},{},{}",
        p.method,
        if p.fixes { "on" } else { "off" },
        if o.pass { "pass" } else { "fail" },
        o.all_failures,
        o.volume_drift_pct,
        o.max_volume_excursion_pct,
        o.max_clump,
        o.ms_per_frame,
        o.frames,
        o.backend
    )
}

/// Reads one row of [`csv_row`] back (the inverse: `csv_row(&parse_csv_row(r)?) == r` for
/// every row this version writes). The error names the column and the value.
pub fn parse_csv_row(line: &str) -> Result<Outcome, String> {
    let f: Vec<&str> = line.split(',').collect();
    let columns = CSV_HEADER.split(',').count();
    if f.len() != columns {
        return Err(format!("{} columns, expected {columns}", f.len()));
    }
    let num = |k: usize| -> Result<f64, String> {
        f[k].parse::<f64>()
            .ok()
            .ok_or_else(|| format!("column {}: `{}` is not a number", column_name(k), f[k]))
    };
    let int = |k: usize| -> Result<u64, String> {
        f[k].parse::<u64>()
            .map_err(|_| format!("column {}: `{}` is not a count", column_name(k), f[k]))
    };
    let kind = match f[0] {
        "tilted" => PointKind::Tilted {
            a: num(3)?,
            dt: num(4)?,
        },
        "shake" => PointKind::Shake {
            amp: num(5)?,
            period: num(6)?,
        },
        other => return Err(format!("column sweep: `{other}` (allowed: tilted, shake)")),
    };
    let method = f[1]
        .parse::<Method>()
        .map_err(|e| format!("column method: {e}"))?;
    let fixes = match f[2] {
        "on" => true,
        "off" => false,
        other => return Err(format!("column fixes: `{other}` (allowed: on, off)")),
    };
    let pass = match f[7] {
        "pass" => true,
        "fail" => false,
        other => return Err(format!("column pass: `{other}` (allowed: pass, fail)")),
    };
    let first_failure = match (f[8], f[9]) {
        ("", "") => None,
        (name, _) => Some((name.to_string(), int(9)?)),
    };
    let backend = match f[16] {
        b @ ("cpu" | "gpu") => b.to_string(),
        other => return Err(format!("column backend: `{other}` (allowed: cpu, gpu)")),
    };
    Ok(Outcome {
        point: Point {
            method,
            fixes,
            kind,
        },
        pass,
        first_failure,
        all_failures: f[10].to_string(),
        volume_drift_pct: num(11)?,
        max_volume_excursion_pct: num(12)?,
        max_clump: int(13)? as usize,
        ms_per_frame: num(14)?,
        frames: int(15)?,
        backend,
    })
}

/// The name of column `k` of [`CSV_HEADER`].
fn column_name(k: usize) -> &'static str {
    CSV_HEADER.split(',').nth(k).unwrap_or("?")
}

/// What a sweep ran with, saved as `sweep.json` beside its `stability.csv`, so that
/// `wavetank stability --resume` continues that sweep and no other: the axes, grid and
/// duration of its [`SweepPlan`], the backend and pressure solver, and the methods swept
/// so far. The thread count is not in it (results are the same for any count).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepRecord {
    /// `--quick`'s plan or the full one.
    pub quick: bool,
    /// Grid cells along x.
    pub grid: usize,
    /// Simulated seconds per point.
    pub duration: f64,
    /// Methods with points in `stability.csv` or in the sweep that wrote the record.
    pub methods: Vec<Method>,
    /// `cpu` or `gpu`.
    pub backend: String,
    /// The GPU adapter's name (`None` on the CPU).
    pub adapter: Option<String>,
    /// The `--pressure` asked for (`None`: the backend's default).
    pub pressure: Option<String>,
    /// The particle methods' level-set nearest-particle bound, cells
    /// ([`crate::sim::DEFAULT_NEAREST_BOUND`]); 0 in a record written before the bound
    /// existed (session 29), whose points a sweep with the bound must not be mixed with.
    #[serde(default)]
    pub nearest_bound: f32,
    /// How often the volume controller acts ([`crate::sweep::VOLUME_CONTROL_ACTS`]); a
    /// record from before session 30 reads as once per frame.
    #[serde(default = "crate::sweep::volume_control_before_session_30")]
    pub volume_control: String,
}

impl SweepRecord {
    /// Where the record of a sweep into `dir` lives.
    pub fn path(dir: &Path) -> std::path::PathBuf {
        dir.join("sweep.json")
    }
    /// Writes the record as `dir/sweep.json`.
    pub fn save(&self, dir: &Path) -> std::io::Result<()> {
        write_record(&Self::path(dir), self)
    }
    /// The first setting in which `self` (this sweep) differs from `earlier` (the one being
    /// resumed), as `(setting, this sweep's value, the earlier one's)`; the methods may
    /// differ (a resumed sweep may add methods).
    pub fn mismatch(&self, earlier: &SweepRecord) -> Option<(&'static str, String, String)> {
        let show = |o: &Option<String>| o.clone().unwrap_or_else(|| "the default".into());
        if self.quick != earlier.quick {
            let plan = |q: bool| if q { "--quick" } else { "the full plan" }.to_string();
            return Some(("plan", plan(self.quick), plan(earlier.quick)));
        }
        if self.grid != earlier.grid {
            let (a, b) = (self.grid.to_string(), earlier.grid.to_string());
            return Some(("--grid", a, b));
        }
        if self.duration != earlier.duration {
            let (a, b) = (self.duration.to_string(), earlier.duration.to_string());
            return Some(("--duration", a, b));
        }
        if self.backend != earlier.backend {
            return Some(("--backend", self.backend.clone(), earlier.backend.clone()));
        }
        if self.adapter != earlier.adapter {
            return Some(("--adapter", show(&self.adapter), show(&earlier.adapter)));
        }
        if self.pressure != earlier.pressure {
            return Some(("--pressure", show(&self.pressure), show(&earlier.pressure)));
        }
        if self.nearest_bound != earlier.nearest_bound {
            return Some((
                "level-set nearest-particle bound",
                bound_cells(self.nearest_bound),
                bound_cells(earlier.nearest_bound),
            ));
        }
        if self.volume_control != earlier.volume_control {
            return Some((
                "volume controller",
                self.volume_control.clone(),
                earlier.volume_control.clone(),
            ));
        }
        None
    }
}

/// A sweep to continue: its record and the points `stability.csv` holds.
#[derive(Clone, Debug)]
pub struct Resumed {
    /// The record (`sweep.json`).
    pub record: SweepRecord,
    /// The finished points, in file order (a point listed twice: its first row).
    pub outcomes: Vec<Outcome>,
    /// A last row cut short (a sweep killed while writing it) was left out.
    pub dropped_partial_row: bool,
}

/// Reads the sweep in `dir` (`sweep.json` and `stability.csv`) to continue it.
pub fn load_sweep(dir: &Path) -> Result<Resumed, ResumeError> {
    let rec_path = SweepRecord::path(dir);
    let record: SweepRecord = read_record(&rec_path, "wavetank stability")?;
    let csv_path = dir.join("stability.csv");
    let (rows, dropped_partial_row) =
        read_rows(&csv_path, CSV_HEADER, "wavetank stability", parse_csv_row)?;
    let mut outcomes: Vec<Outcome> = vec![];
    for (line, o) in rows {
        if o.backend != record.backend {
            return Err(ResumeError::Malformed {
                path: csv_path.display().to_string(),
                line,
                why: format!(
                    "a {} point in a sweep on the {} backend (sweep.json)",
                    o.backend, record.backend
                ),
            });
        }
        if !outcomes.iter().any(|e| e.point == o.point) {
            outcomes.push(o);
        }
    }
    Ok(Resumed {
        record,
        outcomes,
        dropped_partial_row,
    })
}

/// Appends rows to `stability.csv` as they finish, so an interrupted sweep keeps them.
pub struct CsvOut {
    file: std::io::BufWriter<std::fs::File>,
}

impl CsvOut {
    /// Creates the file with its header.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Self::create_with(path, &[])
    }
    /// Creates the file with its header and the rows of `earlier` (a resumed sweep's
    /// finished points), written beside it and renamed over it, so that a failure on the
    /// way leaves the old file whole.
    pub fn create_with(path: &Path, earlier: &[Outcome]) -> std::io::Result<Self> {
        let file = start_csv(path, CSV_HEADER, earlier.iter().map(csv_row))?;
        Ok(CsvOut { file })
    }
    /// Appends and flushes one row.
    pub fn write(&mut self, o: &Outcome) -> std::io::Result<()> {
        writeln!(self.file, "{}", csv_row(o))?;
        self.file.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_visits_every_point_with_fixes_on_and_off() {
        let plan = SweepPlan::quick(vec![Method::Pic, Method::Flip], 1);
        let pts = plan.points();
        assert_eq!(pts.len(), 2 * 2 * (2 + 1));
        assert!(pts
            .iter()
            .any(|p| !p.fixes && p.kind == PointKind::Tilted { a: 15.0, dt: 0.033 }));
    }

    #[test]
    fn csv_rows_read_back_to_the_same_rows() {
        let o = Outcome {
            point: Point {
                method: Method::Apic,
                fixes: false,
                kind: PointKind::Tilted { a: 15.0, dt: 0.033 },
            },
            pass: false,
            first_failure: Some(("clumping".into(), 17)),
            all_failures: "clumping;volume_drift;cfl_exceeded".into(),
            volume_drift_pct: -97.12345,
            max_volume_excursion_pct: f64::NAN,
            max_clump: 11448,
            ms_per_frame: 0.6411,
            frames: 90,
            backend: "gpu".into(),
        };
        let shake = Outcome {
            point: Point {
                method: Method::Sl,
                fixes: true,
                kind: PointKind::Shake {
                    amp: 2.0,
                    period: 0.5,
                },
            },
            pass: true,
            first_failure: None,
            all_failures: String::new(),
            backend: "cpu".into(),
            ..o.clone()
        };
        for o in [o, shake] {
            let row = csv_row(&o);
            let back = parse_csv_row(&row).unwrap();
            assert_eq!(csv_row(&back), row);
            assert_eq!(back.point, o.point);
            assert_eq!(back.first_failure, o.first_failure);
        }
        for (bad, want) in [
            ("tilted,pic,on,15", "4 columns"),
            (
                "wave,pic,on,15,0.033,,,pass,,,,0.0,0.0,4,0.5,90,cpu",
                "column sweep: `wave`",
            ),
            (
                "tilted,pic,maybe,15,0.033,,,pass,,,,0.0,0.0,4,0.5,90,cpu",
                "column fixes",
            ),
            (
                "tilted,pic,on,fast,0.033,,,pass,,,,0.0,0.0,4,0.5,90,cpu",
                "column a: `fast`",
            ),
            (
                "tilted,pic,on,15,0.033,,,pass,,,,0.0,0.0,4,0.5,90,tpu",
                "column backend",
            ),
        ] {
            let e = parse_csv_row(bad).unwrap_err();
            assert!(e.contains(want), "{bad}: {e}");
        }
    }

    #[test]
    fn a_map_of_a_sweep_cut_short_greys_the_points_not_run() {
        let plan = SweepPlan::quick(vec![Method::Pic], 1);
        let planned = plan.points();
        let first = Outcome {
            point: planned[0],
            pass: false,
            first_failure: Some(("clumping".into(), 15)),
            all_failures: "clumping".into(),
            volume_drift_pct: -50.0,
            max_volume_excursion_pct: 50.0,
            max_clump: 100,
            ms_per_frame: 1.0,
            frames: 90,
            backend: "cpu".into(),
        };
        let dir = tempfile::tempdir().unwrap();
        let map = StabilityMap {
            method: Method::Pic,
            outcomes: vec![first],
            planned: planned.clone(),
            note: "test".into(),
        };
        crate::charts::write_chart(&map, &dir.path().join("m")).unwrap();
        let svg = std::fs::read_to_string(dir.path().join("m.svg")).unwrap();
        // (plotters writes each text on a line of its own)
        let cells = svg.lines().filter(|l| l.trim() == "not run").count();
        assert_eq!(cells, planned.len() - 1, "{svg}");
        assert!(svg.contains("1 of 6 points run"), "{svg}");
        // a whole sweep says nothing of it
        let map = StabilityMap {
            planned: vec![],
            ..map
        };
        crate::charts::write_chart(&map, &dir.path().join("w")).unwrap();
        let svg = std::fs::read_to_string(dir.path().join("w.svg")).unwrap();
        assert!(!svg.contains("not run"));
    }

    #[test]
    fn a_point_is_named_in_units() {
        let t = PointKind::Tilted { a: 15.0, dt: 0.033 };
        assert_eq!(t.to_string(), "tilted a = 15 m/s², dt = 0.033 s");
        let s = PointKind::Shake {
            amp: 2.0,
            period: 0.5,
        };
        assert_eq!(s.to_string(), "shake amplitude = 2 m/s², period = 0.5 s");
    }

    #[test]
    fn fixes_off_is_the_seed_configuration() {
        let plan = SweepPlan::quick(vec![Method::Pic], 1);
        let p = Point {
            method: Method::Pic,
            fixes: false,
            kind: PointKind::Tilted { a: 15.0, dt: 0.033 },
        };
        let (scene, cfg, frames) = setup(&p, &plan).unwrap();
        assert_eq!(scene.physics.gravity, [15.0, -9.8]);
        assert_eq!(cfg.max_substeps, 1);
        assert_eq!(cfg.fixes, Fixes::off());
        assert_eq!(cfg.pressure.density_correction, 0.0);
        assert_eq!(frames, 91);
    }
}

/// The stability map of one method: pass/fail grids coloured by volume drift, fixes off
/// beside fixes on, the `tilted` sweep (sideways acceleration × frame length, the paper's
/// failure point ringed) above the `shake` sweep (amplitude × period).
#[derive(Clone, Debug)]
pub struct StabilityMap {
    /// Method drawn.
    pub method: Method,
    /// All outcomes (others are ignored).
    pub outcomes: Vec<Outcome>,
    /// The points the sweep plans (others are ignored): those without an outcome (a sweep
    /// cut short) are drawn as "not run" cells. Empty: the outcomes' points only.
    pub planned: Vec<Point>,
    /// Machine and grid, for the caption.
    pub note: String,
}

/// Pass colour for a drift (%): green at 0 to yellow at 5 % and beyond.
fn pass_colour(drift: f64) -> plotters::style::RGBColor {
    let t = (drift.abs() / 5.0).clamp(0.0, 1.0);
    plotters::style::RGBColor(
        (60.0 + 170.0 * t) as u8,
        (170.0 + 30.0 * t) as u8,
        (80.0 - 40.0 * t) as u8,
    )
}

/// Fail colour: dark red, lighter for a smaller loss.
fn fail_colour(drift: f64) -> plotters::style::RGBColor {
    let t = (drift.abs() / 100.0).clamp(0.0, 1.0);
    plotters::style::RGBColor(
        (230.0 - 90.0 * t) as u8,
        (120.0 - 100.0 * t) as u8,
        (110.0 - 90.0 * t) as u8,
    )
}

impl StabilityMap {
    fn panel<DB: plotters::prelude::DrawingBackend>(
        &self,
        area: &plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
        fixes: bool,
        tilted: bool,
    ) -> Result<(), String> {
        use plotters::prelude::*;
        let in_panel = |p: &Point| {
            p.method == self.method
                && p.fixes == fixes
                && matches!(p.kind, PointKind::Tilted { .. }) == tilted
        };
        let pts: Vec<&Outcome> = self
            .outcomes
            .iter()
            .filter(|o| in_panel(&o.point))
            .collect();
        let not_run: Vec<&Point> = self
            .planned
            .iter()
            .filter(|p| in_panel(p) && !pts.iter().any(|o| o.point == **p))
            .collect();
        let key = |p: &Point| match p.kind {
            PointKind::Tilted { a, dt } => (a, dt),
            PointKind::Shake { amp, period } => (amp, period),
        };
        let keys = || {
            pts.iter()
                .map(|o| key(&o.point))
                .chain(not_run.iter().map(|p| key(p)))
        };
        let mut xs: Vec<f64> = keys().map(|k| k.0).collect();
        let mut ys: Vec<f64> = keys().map(|k| k.1).collect();
        xs.sort_by(f64::total_cmp);
        xs.dedup();
        ys.sort_by(f64::total_cmp);
        ys.dedup();
        let title = format!(
            "{} — fixes {}: {}",
            self.method,
            if fixes { "on" } else { "off" },
            if tilted {
                "tilted, gravity (a, -9.8)"
            } else {
                "shake, amplitude x period"
            }
        );
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        if xs.is_empty() || ys.is_empty() {
            area.draw(&Text::new(
                format!("{title}: no points"),
                (10, 10),
                ("sans-serif", 16).into_font(),
            ))
            .map_err(e)?;
            return Ok(());
        }
        let (nx, ny) = (xs.len(), ys.len());
        let xl = xs.clone();
        let yl = ys.clone();
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5..nx as f64 - 0.5, -0.5..ny as f64 - 0.5)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(nx)
            .y_labels(ny)
            .x_label_formatter(&|v| {
                let k = v.round();
                if (v - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < xl.len() {
                    format!("{}", xl[k as usize])
                } else {
                    String::new()
                }
            })
            .y_label_formatter(&|v| {
                let k = v.round();
                if (v - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < yl.len() {
                    format!("{}", yl[k as usize])
                } else {
                    String::new()
                }
            })
            .x_desc(if tilted {
                "a (m/s²)"
            } else {
                "amplitude (m/s²)"
            })
            .y_desc(if tilted { "frame dt (s)" } else { "period (s)" })
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| e.to_string())?;
        let cell = |(x, y): (f64, f64)| {
            (
                xs.iter().position(|&v| v == x).unwrap_or(0) as f64,
                ys.iter().position(|&v| v == y).unwrap_or(0) as f64,
            )
        };
        for p in &not_run {
            let (i, j) = cell(key(p));
            if tilted && key(p) == PAPER_FAILURE {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(i - 0.5, j - 0.5), (i + 0.5, j + 0.5)],
                        BLACK.stroke_width(3),
                    )))
                    .map_err(|e| e.to_string())?;
            }
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(i - 0.48, j - 0.48), (i + 0.48, j + 0.48)],
                    RGBColor(225, 225, 225).filled(),
                )))
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(std::iter::once(Text::new(
                    "not run",
                    (i - 0.4, j + 0.1),
                    ("sans-serif", 11)
                        .into_font()
                        .color(&RGBColor(110, 110, 110)),
                )))
                .map_err(|e| e.to_string())?;
        }
        for o in &pts {
            let (x, y) = key(&o.point);
            let (i, j) = cell((x, y));
            let c = if o.pass {
                pass_colour(o.volume_drift_pct)
            } else {
                fail_colour(o.volume_drift_pct)
            };
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(i - 0.48, j - 0.48), (i + 0.48, j + 0.48)],
                    c.filled(),
                )))
                .map_err(|e| e.to_string())?;
            let label = if o.pass {
                format!("{:+.1}%", o.volume_drift_pct)
            } else {
                let n = o.first_failure.as_ref().map(|f| f.0.as_str()).unwrap_or("");
                let short = match n {
                    names::NON_FINITE => "NaN",
                    names::VOLUME_DRIFT => "drift",
                    names::CLUMPING => "clump",
                    names::COINCIDENT => "coinc.",
                    names::ENERGY => "energy",
                    _ => "fail",
                };
                format!("{short} {:+.0}%", o.volume_drift_pct)
            };
            chart
                .draw_series(std::iter::once(Text::new(
                    label,
                    (i - 0.4, j + 0.1),
                    ("sans-serif", 11).into_font(),
                )))
                .map_err(|e| e.to_string())?;
            if tilted && (x, y) == PAPER_FAILURE {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(i - 0.5, j - 0.5), (i + 0.5, j + 0.5)],
                        BLACK.stroke_width(3),
                    )))
                    .map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    }
}

impl crate::charts::Chart for StabilityMap {
    fn draw<DB: plotters::prelude::DrawingBackend>(
        &self,
        root: &plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), String> {
        use plotters::prelude::*;
        let (w, _) = root.dim_in_pixel();
        let (top, rest) = root.split_vertically(50);
        let mine = |p: &Point| p.method == self.method;
        let planned = self.planned.iter().filter(|p| mine(p)).count();
        let run = self
            .planned
            .iter()
            .filter(|p| mine(p) && self.outcomes.iter().any(|o| o.point == **p))
            .count();
        let mut lines = vec![
            format!("Stability map: {} ({}).", self.method, self.note),
            "Green→yellow: passed, |volume change| 0→5 %; red: failed (first failure). Black \
             frame: the paper's failure point (15 m/s², 0.033 s)."
                .to_string(),
        ];
        if run < planned {
            lines.push(format!(
                "{run} of {planned} points run; grey: not run yet (`wavetank stability \
                 --resume` continues the sweep)."
            ));
        }
        for (k, line) in lines.into_iter().enumerate() {
            top.draw(&Text::new(
                line,
                (8, 3 + 15 * k as i32),
                ("sans-serif", 13).into_font(),
            ))
            .map_err(|e| e.to_string())?;
        }
        let _ = w;
        let panels = rest.split_evenly((2, 2));
        self.panel(&panels[0], false, true)?;
        self.panel(&panels[1], true, true)?;
        self.panel(&panels[2], false, false)?;
        self.panel(&panels[3], true, false)?;
        Ok(())
    }
}
