//! `wavetank stability`: where each method fails. Sweeps sideways acceleration × frame
//! length on `tilted` (gravity `(a, −9.8)`, the seed's §3.2 failure: 15 m/s² at 0.033 s),
//! and shake amplitude × period on `shake`, each with the fixes on and off, and records per
//! point whether the run passed, its first failure, volume drift, worst clump and cost.

use crate::failure::names;
use crate::scene::{MethodName as Method, Scene, Shake};
use crate::sim::{Fixes, SimConfig, Simulation};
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

/// Runs one point to its end (or to its first non-finite frame).
pub fn run_point(p: &Point, plan: &SweepPlan) -> Result<Outcome, StabilityError> {
    let (scene, cfg, frames) = setup(p, plan)?;
    let mut sim = Simulation::new(&scene, cfg).map_err(|e| StabilityError::Sim(e.to_string()))?;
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
    })
}

/// Header of `stability.csv`.
pub const CSV_HEADER: &str = "sweep,method,fixes,a,dt,shake_amplitude,shake_period,pass,first_failure,first_failure_frame,failures_seen,volume_drift_pct,max_volume_excursion_pct,max_clump,ms_per_frame,frames";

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
        "{sweep},{},{},{a},{dt},{amp},{per},{},{ff},{fff},{},{:.4},{:.4},{},{:.3},{}",
        p.method,
        if p.fixes { "on" } else { "off" },
        if o.pass { "pass" } else { "fail" },
        o.all_failures,
        o.volume_drift_pct,
        o.max_volume_excursion_pct,
        o.max_clump,
        o.ms_per_frame,
        o.frames
    )
}

/// Appends rows to `stability.csv` as they finish, so an interrupted sweep keeps them.
pub struct CsvOut {
    file: std::io::BufWriter<std::fs::File>,
}

impl CsvOut {
    /// Creates the file with its header.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mut file = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(file, "{CSV_HEADER}")?;
        file.flush()?;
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
