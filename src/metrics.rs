//! What is written each frame: `metrics.csv` (flushed row by row) and `summary.json`.

use crate::sim::{FrameMetrics, STAGES};
use hdrhistogram::Histogram;
use serde::Serialize;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Fixed columns of `metrics.csv`, before the `ms_<stage>` columns.
pub const COLUMNS: [&str; 32] = [
    "step",
    "time",
    "dt",
    "substeps",
    "cfl",
    "redos",
    "volume",
    "volume_change_pct",
    "kinetic_energy",
    "potential_energy",
    "grid_energy",
    "particle_energy",
    "mean_pressure",
    "mean_speed",
    "max_speed",
    "max_divergence",
    "pressure_iterations",
    "pressure_residual",
    "pressure_converged",
    "particles",
    "max_particles_per_cell",
    "coincident_particles",
    "reseed_added",
    "reseed_removed",
    "volume_divergence",
    "failures",
    "liquid_cells",
    "front_x",
    "surface_left",
    "surface_right",
    "step_ms",
    "wall_ms_total",
];

/// The full header line.
pub fn header() -> String {
    let mut cols: Vec<String> = COLUMNS.iter().map(|s| s.to_string()).collect();
    cols.extend(STAGES.iter().map(|s| format!("ms_{s}")));
    cols.join(",")
}

/// One CSV row. Timing columns come last so everything before them is reproducible.
pub fn row(f: &FrameMetrics, wall_ms_total: f64) -> String {
    let m = &f.m;
    let mut s = format!(
        "{},{:.6},{},{},{:.4},{},{:.9e},{:.6},{:.9e},{:.9e},{:.9e},{:.9e},{:.6e},{:.6e},{:.6e},{:.6e},{},{:.3e},{},{},{},{},{},{},{:.6e},{},{},{:.6},{:.6},{:.6},{:.4},{:.3}",
        f.step,
        f.time,
        f.dt,
        f.substeps,
        f.cfl,
        f.redos,
        m.volume,
        f.volume_change_pct,
        m.kinetic_energy,
        m.potential_energy,
        m.kinetic_energy + m.potential_energy,
        m.particle_energy,
        m.mean_pressure,
        m.mean_speed,
        m.max_speed,
        m.max_divergence,
        f.pressure_iterations,
        f.pressure_residual,
        f.pressure_converged as u8,
        f.particles,
        m.max_particles_per_cell,
        m.coincident_particles,
        f.reseeded.added,
        f.reseeded.removed,
        f.volume_divergence,
        f.failures.join(";"),
        m.liquid_cells,
        m.front_x,
        m.surface_left,
        m.surface_right,
        f.step_ms,
        wall_ms_total,
    );
    for t in f.stages.0 {
        s.push_str(&format!(",{t:.4}"));
    }
    s
}

/// `metrics.csv`, flushed after every row so an interrupted run keeps what it did.
pub struct CsvWriter {
    out: BufWriter<File>,
    path: PathBuf,
}

impl CsvWriter {
    /// Creates the file and writes the header.
    pub fn create(path: &Path) -> std::io::Result<CsvWriter> {
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{}", header())?;
        out.flush()?;
        Ok(CsvWriter {
            out,
            path: path.to_path_buf(),
        })
    }
    /// Appends and flushes one row.
    pub fn write(&mut self, f: &FrameMetrics, wall_ms_total: f64) -> std::io::Result<()> {
        writeln!(self.out, "{}", row(f, wall_ms_total))?;
        self.out.flush()
    }
    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Median of a sample (0 when empty).
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// The timing columns of a run's frames (`step_ms` and every `ms_<stage>`, frame 0
/// excluded) and their substep counts, for `summary.json`'s medians and mean.
///
/// The times go into HdrHistograms (1 ns to 1 h, three significant digits) rather than a
/// list, so a run holds them in a fixed ~4 MB however many frames it has (a list of every
/// frame's metrics, as before, took ~400 bytes a frame: 40 GB for 10⁸ frames). A median is
/// the middle of the histogram bucket holding the middle sample (of an even count, the
/// lower of the two middle ones): within 0.1 % of that sample of the `metrics.csv` column,
/// far inside the frame-to-frame spread of the times themselves.
#[derive(Clone, Debug)]
pub struct TimingLog {
    step: Histogram<u64>,
    stages: Vec<Histogram<u64>>,
    frames: u64,
    substeps: u64,
}

/// Range of [`TimingLog`]'s histograms (ns) and their significant digits.
const TIMING_MAX_NS: u64 = 3_600_000_000_000;
const TIMING_DIGITS: u8 = 3;

impl Default for TimingLog {
    fn default() -> Self {
        TimingLog::new()
    }
}

impl TimingLog {
    /// An empty log.
    pub fn new() -> TimingLog {
        let h = || {
            Histogram::new_with_bounds(1, TIMING_MAX_NS, TIMING_DIGITS)
                .expect("valid histogram bounds")
        };
        TimingLog {
            step: h(),
            stages: STAGES.iter().map(|_| h()).collect(),
            frames: 0,
            substeps: 0,
        }
    }

    /// The log of `frames` (frame 0 skipped).
    pub fn from_frames(frames: &[FrameMetrics]) -> TimingLog {
        let mut log = TimingLog::new();
        frames.iter().for_each(|f| log.add(f));
        log
    }

    /// Records one frame's times and substeps; frame 0 (the initial state) is skipped.
    pub fn add(&mut self, f: &FrameMetrics) {
        if f.step == 0 {
            return;
        }
        let ns = |ms: f64| (ms * 1e6).round().clamp(0.0, TIMING_MAX_NS as f64) as u64;
        self.step.saturating_record(ns(f.step_ms));
        for (h, &ms) in self.stages.iter_mut().zip(&f.stages.0) {
            h.saturating_record(ns(ms));
        }
        self.frames += 1;
        self.substeps += f.substeps as u64;
    }

    /// Median ms per frame (0 without frames).
    pub fn median_ms_per_step(&self) -> f64 {
        histogram_median_ms(&self.step)
    }

    /// Median ms per frame of stage `k` of [`STAGES`] (0 without frames).
    pub fn median_ms_of_stage(&self, k: usize) -> f64 {
        histogram_median_ms(&self.stages[k])
    }

    /// Frames recorded.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Mean substeps per frame (0 without frames).
    pub fn mean_substeps(&self) -> f64 {
        if self.frames == 0 {
            0.0
        } else {
            self.substeps as f64 / self.frames as f64
        }
    }
}

/// The middle of the bucket holding a histogram's median sample, in ms (0 when empty).
fn histogram_median_ms(h: &Histogram<u64>) -> f64 {
    if h.is_empty() {
        return 0.0;
    }
    h.median_equivalent(h.value_at_quantile(0.5)) as f64 / 1e6
}

/// Running statistics that go into `summary.json`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Summary {
    /// Scene name.
    pub scene: String,
    /// The fully resolved scene (TOML text, every default filled in).
    pub scene_toml: String,
    /// Method.
    pub method: String,
    /// FLIP fraction (flip only).
    pub flip_ratio: f64,
    /// Backend name.
    pub backend: String,
    /// Worker threads.
    pub threads: usize,
    /// Grid cells along x and y, and dx (m).
    pub grid: [usize; 2],
    /// Cell size (m).
    pub dx: f64,
    /// Frame length (s).
    pub dt: f64,
    /// CFL setting.
    pub cfl: f64,
    /// Substep cap.
    pub max_substeps: u32,
    /// How substeps were planned (`substep`: before each; `frame`: once per frame).
    pub substep_plan: String,
    /// Pressure tolerance.
    pub pressure_tolerance: f64,
    /// Pressure solver (`miccg`, `mgpcg`, `jpcg`, `jacobi:N`).
    pub pressure_solver: String,
    /// Jitter seed.
    pub seed: u64,
    /// Frames simulated.
    pub steps: u64,
    /// Simulated time at the end (s).
    pub end_time: f64,
    /// Wall time of the run (s).
    pub wall_time_s: f64,
    /// Median ms per frame.
    pub median_ms_per_step: f64,
    /// Median ms per frame for each stage.
    pub median_ms_per_stage: std::collections::BTreeMap<String, f64>,
    /// Mean substeps per frame.
    pub mean_substeps: f64,
    /// The most substeps any frame took (at `max_substeps`, the cap held a frame back).
    pub max_substeps_taken: u32,
    /// Volume at frame 0, at the end, min and max (m²).
    pub volume_start: f64,
    /// Volume at the end (m²).
    pub volume_end: f64,
    /// Smallest volume seen (m²).
    pub volume_min: f64,
    /// Largest volume seen (m²).
    pub volume_max: f64,
    /// Volume change at the end (%).
    pub volume_change_pct: f64,
    /// Grid energy (kinetic + potential) at frame 0 (J/m).
    pub energy_start: f64,
    /// Grid energy at the end (J/m).
    pub energy_end: f64,
    /// Largest grid energy seen relative to the start.
    pub energy_max_ratio: f64,
    /// Frames whose pressure solve hit the iteration cap.
    pub unconverged_frames: u64,
    /// Frames run again: because their substeps exceeded the CFL bound
    /// ([`crate::sim::Fixes::redo_fast_frames`]), or, under the frame plan on the GPU,
    /// because a check kept on the device failed ([`crate::sim::SubstepPlan::Frame`]).
    pub redone_frames: u64,
    /// Redos over the run (a frame may be redone up to [`crate::sim::MAX_FRAME_REDOS`]
    /// times for its CFL number, and once more with host checks).
    pub redos: u64,
    /// Whether the run was stopped by Ctrl-C.
    pub interrupted: bool,
    /// Why the run stopped early on its own, if it did: `non_finite` (the state went
    /// non-finite), `device_fault: <message>` (the GPU backend failed, e.g. a lost
    /// device or a wait past `WAVETANK_DEVICE_TIMEOUT_S`) or `output_error: <message>`
    /// (an output file could not be written).
    pub stopped_by: Option<String>,
    /// The level set's nearest-particle bound (cells; 0 = off;
    /// [`crate::cpu::level_set::LevelSetParams::nearest_bound`]).
    pub nearest_bound: f32,
    /// Stability fixes in use.
    pub fixes: FixesSummary,
    /// Every failure the detector saw: name, first frame, value, bound.
    pub failures: Vec<crate::failure::Failure>,
    /// Particles added / removed by reseeding over the run.
    pub reseed_added: u64,
    /// Particles removed by reseeding over the run.
    pub reseed_removed: u64,
    /// Most particles in one cell over the run.
    pub max_particles_per_cell: usize,
    /// Output files written.
    pub files: Vec<String>,
}

/// The fixes of a run as written to `summary.json`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FixesSummary {
    /// Separation radius / nominal spacing (0 = off).
    pub separation: f32,
    /// Reseeding.
    pub reseed: bool,
    /// Volume control.
    pub volume_control: bool,
    /// The volume controller's time constant (substeps).
    pub volume_steps: f64,
    /// Particle-density correction gain (0 = off).
    pub density_correction: f64,
    /// Frames that exceed the CFL bound are redone.
    pub redo_fast_frames: bool,
}

impl Summary {
    /// Folds one frame into the running statistics.
    pub fn add(&mut self, f: &FrameMetrics) {
        let v = f.m.volume;
        let e = f.m.kinetic_energy + f.m.potential_energy;
        if f.step == 0 {
            self.volume_start = v;
            self.volume_min = v;
            self.volume_max = v;
            self.energy_start = e;
            self.energy_max_ratio = 1.0;
        }
        self.steps = f.step;
        self.end_time = f.time;
        self.volume_end = v;
        self.volume_min = self.volume_min.min(v);
        self.volume_max = self.volume_max.max(v);
        self.volume_change_pct = f.volume_change_pct;
        self.energy_end = e;
        if self.energy_start > 0.0 {
            self.energy_max_ratio = self.energy_max_ratio.max(e / self.energy_start);
        }
        if !f.pressure_converged {
            self.unconverged_frames += 1;
        }
        self.max_substeps_taken = self.max_substeps_taken.max(f.substeps);
        self.redone_frames += (f.redos > 0) as u64;
        self.redos += f.redos as u64;
        self.reseed_added += f.reseeded.added as u64;
        self.reseed_removed += f.reseeded.removed as u64;
        self.max_particles_per_cell = self.max_particles_per_cell.max(f.m.max_particles_per_cell);
    }

    /// Sets the timing medians and the mean substep count from a run's [`TimingLog`].
    pub fn set_timings(&mut self, log: &TimingLog) {
        self.median_ms_per_step = log.median_ms_per_step();
        self.median_ms_per_stage = STAGES
            .iter()
            .enumerate()
            .map(|(k, s)| (s.to_string(), log.median_ms_of_stage(k)))
            .collect();
        self.mean_substeps = log.mean_substeps();
    }

    /// Writes `summary.json`.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(path, text + "\n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(step: u64, ms: f64, substeps: u32) -> FrameMetrics {
        let mut f = FrameMetrics {
            step,
            step_ms: ms,
            substeps,
            ..Default::default()
        };
        f.stages.0[0] = ms / 2.0;
        f
    }

    /// The histograms' medians are the exact ones to three significant digits, frame 0
    /// does not count, and an empty log reports zeros (not NaN or −0).
    #[test]
    fn timing_medians_match_the_exact_ones_to_a_thousandth() {
        assert_eq!(TimingLog::new().median_ms_per_step(), 0.0);
        assert_eq!(TimingLog::new().mean_substeps(), 0.0);
        // frame 0 at 1000 ms would be the median if it counted
        let mut frames = vec![frame(0, 1000.0, 0)];
        let times: Vec<f64> = (1..=999)
            .map(|k| 0.37 * (k as f64 * 0.7).sin().abs() + 2.5)
            .collect();
        for (k, &ms) in times.iter().enumerate() {
            frames.push(frame(k as u64 + 1, ms, 1 + (k % 3) as u32));
        }
        let log = TimingLog::from_frames(&frames);
        let exact = median(&times);
        let got = log.median_ms_per_step();
        assert!(
            (got - exact).abs() <= 1e-3 * exact,
            "median {got} against {exact}"
        );
        let half = log.median_ms_of_stage(0);
        assert!(
            (half - exact / 2.0).abs() <= 1e-3 * exact / 2.0,
            "stage median {half}"
        );
        assert!(
            (log.mean_substeps() - 2.0).abs() < 1e-12,
            "{}",
            log.mean_substeps()
        );
    }
}
