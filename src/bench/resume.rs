//! `wavetank bench --resume`: what a sweep ran with (`bench.json`, beside its
//! `bench.csv`), and its finished configurations read back, so that a sweep cut short
//! (Ctrl-C, a `kill`, a job scheduler's or a lent device's time limit) continues where it
//! stopped instead of starting again.

use super::{parse_csv_row, ReadRow};
use crate::scene::MethodName as Method;
use crate::sweep::{bound_cells, read_record, read_rows, write_record, ResumeError};
use std::path::{Path, PathBuf};

/// What a bench sweep ran with. The settings every row shares (scenes, frames, warm-up,
/// threads, machine, GPU adapter) must be the same in a resumed sweep; the lists of
/// methods, grids, backends and solvers are the configurations swept so far, which a
/// resumed sweep may extend.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchRecord {
    /// Scenes of every configuration.
    pub scenes: Vec<String>,
    /// Frames per scene run.
    pub frames: u64,
    /// Leading frames left out of the speed median.
    pub warmup: u64,
    /// Worker threads (the timings depend on them, the results do not).
    pub threads: usize,
    /// CPU model of the machine.
    pub cpu_model: String,
    /// Its logical cores.
    pub cores: usize,
    /// The GPU adapter's name, once a `gpu` configuration is in the sweep.
    pub adapter: Option<String>,
    /// Methods swept.
    pub methods: Vec<Method>,
    /// Grids swept (cells along x).
    pub grids: Vec<usize>,
    /// Backends swept.
    pub backends: Vec<String>,
    /// Pressure solvers swept.
    pub solvers: Vec<String>,
    /// The particle methods' level-set nearest-particle bound, cells
    /// ([`crate::sim::DEFAULT_NEAREST_BOUND`]; 0 in a record from before it existed).
    #[serde(default)]
    pub nearest_bound: f32,
    /// How often the volume controller acts ([`crate::sweep::VOLUME_CONTROL_ACTS`]); a
    /// record from before session 30 reads as once per frame.
    #[serde(default = "crate::sweep::volume_control_before_session_30")]
    pub volume_control: String,
}

/// `earlier`'s items, then those of `now` it lacks.
fn union<T: Clone + PartialEq>(earlier: &[T], now: &[T]) -> Vec<T> {
    let mut v = earlier.to_vec();
    v.extend(now.iter().filter(|x| !earlier.contains(x)).cloned());
    v
}

impl BenchRecord {
    /// Where the record of a sweep into `dir` lives.
    pub fn path(dir: &Path) -> PathBuf {
        dir.join("bench.json")
    }
    /// Writes the record as `dir/bench.json`.
    pub fn save(&self, dir: &Path) -> std::io::Result<()> {
        write_record(&Self::path(dir), self)
    }
    /// The first shared setting in which `self` (this sweep) differs from `earlier` (the
    /// one being resumed), as `(setting, this sweep's value, the earlier one's)`.
    pub fn mismatch(&self, earlier: &BenchRecord) -> Option<(&'static str, String, String)> {
        let pair =
            |a: &dyn std::fmt::Display, b: &dyn std::fmt::Display| (a.to_string(), b.to_string());
        let differ =
            |what: &'static str, (a, b): (String, String)| (a != b).then_some((what, a, b));
        differ(
            "--scenes",
            pair(&self.scenes.join(","), &earlier.scenes.join(",")),
        )
        .or_else(|| differ("--frames", pair(&self.frames, &earlier.frames)))
        .or_else(|| differ("--warmup", pair(&self.warmup, &earlier.warmup)))
        .or_else(|| differ("--threads", pair(&self.threads, &earlier.threads)))
        .or_else(|| differ("CPU", pair(&self.cpu_model, &earlier.cpu_model)))
        .or_else(|| differ("core count", pair(&self.cores, &earlier.cores)))
        .or_else(|| match (&self.adapter, &earlier.adapter) {
            (Some(a), Some(b)) => differ("--adapter", (a.clone(), b.clone())),
            _ => None,
        })
        .or_else(|| {
            differ(
                "level-set nearest-particle bound",
                (
                    bound_cells(self.nearest_bound),
                    bound_cells(earlier.nearest_bound),
                ),
            )
        })
        .or_else(|| {
            differ(
                "volume controller",
                (self.volume_control.clone(), earlier.volume_control.clone()),
            )
        })
    }
    /// The record of `earlier` resumed by `self`: its lists grown by this sweep's.
    pub fn merged(&self, earlier: &BenchRecord) -> BenchRecord {
        BenchRecord {
            adapter: self.adapter.clone().or_else(|| earlier.adapter.clone()),
            methods: union(&earlier.methods, &self.methods),
            grids: union(&earlier.grids, &self.grids),
            backends: union(&earlier.backends, &self.backends),
            solvers: union(&earlier.solvers, &self.solvers),
            ..self.clone()
        }
    }
}

/// A bench sweep to continue: its record and the configurations `bench.csv` holds.
#[derive(Clone, Debug)]
pub struct ResumedBench {
    /// The record (`bench.json`).
    pub record: BenchRecord,
    /// The finished configurations, in file order (one listed twice: its first row).
    pub rows: Vec<ReadRow>,
    /// A last row cut short (a sweep killed while writing it) was left out.
    pub dropped_partial_row: bool,
}

/// Reads the sweep in `dir` (`bench.json` and `bench.csv`) to continue it. Every row must
/// have the record's machine, frames and warm-up.
pub fn load_bench(dir: &Path) -> Result<ResumedBench, ResumeError> {
    let record: BenchRecord = read_record(&BenchRecord::path(dir), "wavetank bench")?;
    let csv_path = dir.join("bench.csv");
    let (read, dropped_partial_row) = read_rows(
        &csv_path,
        &super::csv_header(),
        "wavetank bench",
        parse_csv_row,
    )?;
    let mut rows: Vec<ReadRow> = vec![];
    for (line, r) in read {
        let machine = (&r.machine.cpu_model, r.machine.cores, r.frames, r.warmup);
        if machine
            != (
                &record.cpu_model,
                record.cores,
                record.frames,
                record.warmup,
            )
        {
            return Err(ResumeError::Malformed {
                path: csv_path.display().to_string(),
                line,
                why: format!(
                    "measured on {} ({} cores) with {} frames, {} warm-up, but bench.json \
                     says {} ({} cores), {} frames, {} warm-up",
                    r.machine.cpu_model,
                    r.machine.cores,
                    r.frames,
                    r.warmup,
                    record.cpu_model,
                    record.cores,
                    record.frames,
                    record.warmup
                ),
            });
        }
        if !rows.iter().any(|e| e.row.point == r.row.point) {
            rows.push(r);
        }
    }
    Ok(ResumedBench {
        record,
        rows,
        dropped_partial_row,
    })
}
