//! `bench.csv`: its columns, the writer that appends a row per configuration as it
//! finishes, and the reader that takes them back for `wavetank bench --resume`.

use super::{BenchError, BenchRow, BenchSettings, Machine};
use crate::sim::STAGES;
use crate::sweep::{out_err, start_csv};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Columns of `bench.csv`, before the `ms_<stage>` columns.
pub const CSV_COLUMNS: [&str; 30] = [
    "cpu_model",
    "cores",
    "backend",
    "adapter",
    "threads",
    "solver",
    "method",
    "grid_x",
    "grid_y",
    "frames",
    "warmup",
    "speed_scene",
    "ms_per_frame_median",
    "substeps_mean",
    "liquid_cells_mean",
    "volume_drift_hat_pct",
    "volume_drift_tilted_pct",
    "volume_drift_block_pct",
    "volume_drift_max_abs_pct",
    "pressure_residual_max",
    "max_div_after_projection",
    "still_max_speed_mps",
    "still_bottom_pressure_rel_err",
    "selfconv_block",
    "selfconv_dam_break",
    "selfconv_reference_grid",
    "front_lead_min",
    "front_lead_max",
    "energy_end_over_start",
    "energy_max_rise_pct",
];

/// The header line of `bench.csv` (the `failures` column last).
pub fn csv_header() -> String {
    let mut c: Vec<String> = CSV_COLUMNS.iter().map(|s| s.to_string()).collect();
    c.extend(STAGES.iter().map(|s| format!("ms_{s}")));
    c.push("failures".into());
    c.join(",")
}

fn quote(s: &str) -> String {
    format!("\"{}\"", s.replace('"', "'"))
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.6e}")).unwrap_or_default()
}

/// One line of `bench.csv`.
pub fn csv_row(m: &Machine, s: &BenchSettings, r: &BenchRow) -> String {
    let p = &r.point;
    let mut c = vec![
        quote(&m.cpu_model),
        m.cores.to_string(),
        p.backend.clone(),
        quote(&r.adapter),
        r.threads.to_string(),
        p.solver.clone(),
        p.method.to_string(),
        p.grid.to_string(),
        r.grid_y.to_string(),
        s.frames.to_string(),
        s.warmup.to_string(),
        r.speed_scene.clone(),
        format!("{:.4}", r.ms_per_frame),
        format!("{:.3}", r.substeps_mean),
        format!("{:.1}", r.liquid_cells_mean),
    ];
    c.extend(r.volume_drift_pct.iter().map(|&v| opt(v)));
    c.push(opt(r.volume_drift_max_abs_pct));
    c.push(format!("{:.6e}", r.pressure_residual_max));
    c.push(format!("{:.6e}", r.max_divergence));
    c.push(opt(r.still_max_speed));
    c.push(opt(r.still_bottom_pressure_rel_err));
    c.extend(r.self_convergence.iter().map(|&v| opt(v)));
    c.push(r.reference_grid.to_string());
    c.push(opt(r.front_lead.map(|l| l.0)));
    c.push(opt(r.front_lead.map(|l| l.1)));
    c.push(format!("{:.6}", r.energy_end_ratio));
    c.push(format!("{:.4}", r.energy_max_rise_pct));
    c.extend(r.stage_ms.iter().map(|v| format!("{v:.4}")));
    c.push(quote(&r.failures.join("; ")));
    c.join(",")
}

/// `bench.csv`, flushed after every row so an interrupted sweep keeps its finished rows.
pub struct BenchCsv {
    out: BufWriter<File>,
    path: PathBuf,
}

impl BenchCsv {
    /// Creates the file and writes the header.
    pub fn create(path: &Path) -> Result<BenchCsv, BenchError> {
        Self::create_with(path, &[])
    }
    /// Creates the file with its header and the rows of `earlier` (a resumed sweep's
    /// finished configurations, each with its own machine and frames), written beside it
    /// and renamed over it, so that a failure on the way leaves the old file whole.
    pub fn create_with(path: &Path, earlier: &[ReadRow]) -> Result<BenchCsv, BenchError> {
        let rows = earlier.iter().map(|r| {
            let s = BenchSettings {
                frames: r.frames,
                warmup: r.warmup,
                threads: r.row.threads,
                scenes: vec![],
            };
            csv_row(&r.machine, &s, &r.row)
        });
        let out = start_csv(path, &csv_header(), rows).map_err(|e| out_err(path, e))?;
        Ok(BenchCsv {
            out,
            path: path.to_path_buf(),
        })
    }
    /// Appends and flushes one row.
    pub fn write(
        &mut self,
        m: &Machine,
        s: &BenchSettings,
        r: &BenchRow,
    ) -> Result<(), BenchError> {
        writeln!(self.out, "{}", csv_row(m, s, r))
            .and_then(|_| self.out.flush())
            .map_err(|e| out_err(&self.path, e))
    }
}

/// One row of `bench.csv` read back ([`parse_csv_row`]): the machine and frame settings it
/// was measured with, and its figures.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadRow {
    /// The machine of the row.
    pub machine: Machine,
    /// Frames per scene run.
    pub frames: u64,
    /// Leading frames left out of the speed median.
    pub warmup: u64,
    /// The figures.
    pub row: BenchRow,
}

/// Splits a line of [`csv_row`] into its fields; a field in `"…"` (the CPU model, the
/// adapter, the failures) may hold commas and loses its quotes (the writer puts none
/// inside).
fn fields(line: &str) -> Result<Vec<String>, String> {
    let (mut out, mut cur) = (vec![], String::new());
    let (mut quoted, mut at_start) = (false, true);
    for c in line.chars() {
        match c {
            '"' if at_start => quoted = true,
            '"' if quoted => quoted = false,
            ',' if !quoted => {
                out.push(std::mem::take(&mut cur));
                at_start = true;
                continue;
            }
            c => cur.push(c),
        }
        at_start = false;
    }
    if quoted {
        return Err("a quoted field is not closed".into());
    }
    out.push(cur);
    Ok(out)
}

/// Reads one row of [`csv_row`] back (the inverse: `csv_row` of what it returns is the
/// row again, for every row this version writes). The error names the column and value.
pub fn parse_csv_row(line: &str) -> Result<ReadRow, String> {
    let f = fields(line)?;
    let header = csv_header();
    let names: Vec<&str> = header.split(',').collect();
    if f.len() != names.len() {
        return Err(format!("{} columns, expected {}", f.len(), names.len()));
    }
    let bad = |k: usize, what: &str| format!("column {}: `{}` is not {what}", names[k], f[k]);
    let num = |k: usize| f[k].parse::<f64>().map_err(|_| bad(k, "a number"));
    let opt = |k: usize| -> Result<Option<f64>, String> {
        if f[k].is_empty() {
            Ok(None)
        } else {
            num(k).map(Some)
        }
    };
    let int = |k: usize| f[k].parse::<u64>().map_err(|_| bad(k, "a count"));
    let backend = f[2].clone();
    if !super::BACKENDS.contains(&backend.as_str()) {
        return Err(bad(2, "a backend (cpu, gpu)"));
    }
    let solver = f[5].clone();
    solver
        .parse::<crate::cpu::pressure::PressureSolver>()
        .map_err(|e| format!("column solver: {e}"))?;
    let method = f[6]
        .parse::<crate::scene::MethodName>()
        .map_err(|e| format!("column method: {e}"))?;
    let mut stage_ms = [0.0; STAGES.len()];
    for (k, s) in stage_ms.iter_mut().enumerate() {
        *s = num(CSV_COLUMNS.len() + k)?;
    }
    let front_lead = match (opt(26)?, opt(27)?) {
        (Some(a), Some(b)) => Some((a, b)),
        (None, None) => None,
        _ => return Err("columns front_lead_min/max: one is empty, the other not".into()),
    };
    let failures = f[names.len() - 1].as_str();
    let row = BenchRow {
        point: super::BenchPoint {
            method,
            solver,
            grid: int(7)? as usize,
            backend,
        },
        grid_y: int(8)? as usize,
        threads: int(4)? as usize,
        adapter: f[3].clone(),
        speed_scene: f[11].clone(),
        ms_per_frame: num(12)?,
        stage_ms,
        substeps_mean: num(13)?,
        liquid_cells_mean: num(14)?,
        volume_drift_pct: [opt(15)?, opt(16)?, opt(17)?],
        volume_drift_max_abs_pct: opt(18)?,
        pressure_residual_max: num(19)?,
        max_divergence: num(20)?,
        still_max_speed: opt(21)?,
        still_bottom_pressure_rel_err: opt(22)?,
        self_convergence: [opt(23)?, opt(24)?],
        reference_grid: int(25)? as usize,
        front_lead,
        energy_end_ratio: num(28)?,
        energy_max_rise_pct: num(29)?,
        failures: if failures.is_empty() {
            vec![]
        } else {
            failures.split("; ").map(str::to_string).collect()
        },
    };
    Ok(ReadRow {
        machine: Machine {
            cpu_model: f[0].clone(),
            cores: int(1)? as usize,
        },
        frames: int(9)?,
        warmup: int(10)?,
        row,
    })
}
