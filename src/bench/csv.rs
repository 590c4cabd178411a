//! `bench.csv`: its columns, the writer that appends a row per configuration as it
//! finishes, and the reader that takes them back for `wavetank bench --resume`.

use super::{BenchError, BenchRow, BenchSettings, Machine};
use crate::sim::STAGES;
use crate::sweep::out_err;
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
        let f = File::create(path).map_err(|e| out_err(path, e))?;
        let mut out = BufWriter::new(f);
        writeln!(out, "{}", csv_header())
            .and_then(|_| out.flush())
            .map_err(|e| out_err(path, e))?;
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
