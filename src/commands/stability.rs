//! `wavetank stability`: where each method fails, with the fixes off and on (see
//! [`wavetank::stability`]).

use super::compare::parse_methods;
use super::run::BackendChoice;
use super::CmdError;
use clap::Args;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use wavetank::charts::write_chart;
use wavetank::scene::MethodName;
use wavetank::stability::{
    load_sweep, run_point_with, setup, CsvOut, MakeSimulation, Outcome, Point, StabilityMap,
    SweepPlan, SweepRecord,
};

/// Arguments of `wavetank stability`.
#[derive(Args, Debug)]
#[command(
    after_help = "Ctrl-C, or SIGTERM / SIGHUP (a `kill`, a job scheduler's time limit), \
finishes the point in progress, writes stability.csv's finished points, the table and the maps drawn from them and \
exits 130; `--resume` then runs the rest. Bad input exits 2; a file that cannot be written exits 1, after every other \
output has been written."
)]
pub struct StabilityArgs {
    /// Methods, comma separated: sl, pic, flip, apic [default: all; with --resume, the
    /// resumed sweep's].
    #[arg(long, value_name = "LIST")]
    pub methods: Option<String>,
    /// Backend: cpu (the reference, whose maps the README shows), gpu (every point on one
    /// device; see `--adapter`), or auto (the GPU when `--adapter` or WAVETANK_ADAPTER names an
    /// adapter or a hardware GPU exists, else the CPU).
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
    /// GPU adapter for `--backend gpu`: hardware (default) | lavapipe | a name filter [env:
    /// WAVETANK_ADAPTER].
    #[arg(long, value_name = "ADAPTER")]
    pub adapter: Option<String>,
    /// Pressure solver: miccg (CPU default; CPU only) | mgpcg (GPU default) | jpcg |
    /// jacobi:N (approximate).
    #[arg(long, value_name = "SOLVER")]
    pub pressure: Option<String>,
    /// CI smoke sweep: the paper's failure point (15 m/s², 0.033 s) and a calm point, one
    /// shake point, 32², 3 s each.
    #[arg(long)]
    pub quick: bool,
    /// Grid cells along x [default: 48; --quick: 32].
    #[arg(long, value_name = "N")]
    pub grid: Option<usize>,
    /// Simulated seconds per point [default: 3].
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Worker threads, 1 to 8 per core [default: all cores]; results are identical for any
    /// count.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "out/stability")]
    pub out: PathBuf,
    /// Continue the sweep in `--out` (its sweep.json and stability.csv, e.g. one
    /// interrupted): its finished points are kept and not run again, the rest are run and
    /// added. The plan, grid, duration, backend, adapter and pressure solver are the earlier
    /// sweep's (a different one given is an error); `--methods` may add methods.
    #[arg(long)]
    pub resume: bool,
    /// No progress output.
    #[arg(long, short)]
    pub quiet: bool,
}

/// The plan the flags ask for: each setting given, else the resumed sweep's (`earlier`),
/// else the default; and whether it is `--quick`'s.
fn sweep_plan(
    a: &StabilityArgs,
    earlier: Option<&SweepRecord>,
) -> Result<(SweepPlan, bool), CmdError> {
    let methods = match (&a.methods, earlier) {
        (Some(list), _) => parse_methods("--methods", list)?,
        (None, Some(r)) => r.methods.clone(),
        (None, None) => MethodName::ALL.to_vec(),
    };
    super::run::check_threads(a.threads)?;
    let threads = a.threads.unwrap_or_else(wavetank::pool::cores);
    let quick = a.quick || earlier.is_some_and(|r| r.quick);
    let mut plan = if quick {
        SweepPlan::quick(methods, threads)
    } else {
        SweepPlan::full(methods, threads)
    };
    if let Some(n) = a.grid.or(earlier.map(|r| r.grid)) {
        if !(8..=1024).contains(&n) {
            return Err(CmdError::Input(format!(
                "--grid must be between 8 and 1024 cells (got {n})"
            )));
        }
        plan.cells = n;
    }
    if let Some(d) = a.duration.or(earlier.map(|r| r.duration)) {
        if !(d.is_finite() && d > 0.0) {
            return Err(CmdError::Input(format!(
                "--duration must be a positive, finite number of seconds (got {d})"
            )));
        }
        plan.duration = d;
    }
    Ok((plan, quick))
}

/// Runs `points` in order, appending each outcome to `csv` as it finishes, until done, a
/// Ctrl-C / SIGTERM (`interrupt`), or a row that cannot be written. Returns the outcomes,
/// whether it was interrupted, and the write error.
fn run_points(
    points: &[Point],
    plan: &SweepPlan,
    make: MakeSimulation,
    csv: &mut CsvOut,
    csv_path: &Path,
    quiet: bool,
    interrupt: &AtomicBool,
) -> Result<(Vec<Outcome>, bool, Option<String>), CmdError> {
    // progress and its estimate by frames (a point at 0.005 s frames runs ten times the
    // frames of one at 0.05 s)
    let frames: Vec<u64> = points
        .iter()
        .map(|p| setup(p, plan).map_or(1, |s| s.2))
        .collect();
    let total: u64 = frames.iter().sum();
    let bar = wavetank::run::terminal_bar(!quiet, total, "{percent:>3}%");
    let start = std::time::Instant::now();
    let mut frames_done = 0u64;
    let mut outcomes = vec![];
    let mut interrupted = false;
    // a file that cannot be written stops the sweep; the maps are still drawn from the
    // points done, and the first such error ends the command (exit 1)
    let mut output_error: Option<String> = None;
    for (k, p) in points.iter().enumerate() {
        if interrupt.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        let o = run_point_with(p, plan, make).map_err(|e| CmdError::Failed(e.to_string()))?;
        if let Err(e) = csv.write(&o) {
            output_error = Some(format!("cannot write {}: {e}", csv_path.display()));
            outcomes.push(o);
            break;
        }
        frames_done += frames[k];
        let msg = format!(
            "point {}/{}: {} fixes {} {}: {}",
            k + 1,
            points.len(),
            p.method,
            if p.fixes { "on" } else { "off" },
            p.kind,
            if o.pass { "pass" } else { "FAIL" }
        );
        match &bar {
            Some(b) => {
                b.set_position(frames_done);
                b.set_message(msg);
            }
            None if !quiet => {
                let el = start.elapsed().as_secs_f64();
                let eta = el / frames_done.max(1) as f64 * (total - frames_done) as f64;
                eprintln!("{msg}  (elapsed {el:.0} s, eta {eta:.0} s)");
            }
            None => {}
        }
        outcomes.push(o);
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    Ok((outcomes, interrupted, output_error))
}

/// The table on stdout: points, passed and failed per method, fixes off and on.
fn print_table(methods: &[MethodName], outcomes: &[Outcome]) {
    println!(
        "{:6} {:5} {:>8} {:>8} {:>8}",
        "method", "fixes", "points", "passed", "failed"
    );
    for &m in methods {
        for fixes in [false, true] {
            let v: Vec<_> = outcomes
                .iter()
                .filter(|o| o.point.method == m && o.point.fixes == fixes)
                .collect();
            let pass = v.iter().filter(|o| o.pass).count();
            println!(
                "{:6} {:5} {:>8} {:>8} {:>8}",
                m.to_string(),
                if fixes { "on" } else { "off" },
                v.len(),
                pass,
                v.len() - pass
            );
        }
    }
}

/// `wavetank stability ...`
pub fn execute(a: StabilityArgs) -> Result<ExitCode, CmdError> {
    // the sweep to continue, read before anything runs (a missing or broken file is bad
    // input)
    let resumed = if a.resume {
        Some(load_sweep(&a.out).map_err(|e| CmdError::Input(format!("--resume: {e}")))?)
    } else {
        None
    };
    let earlier = resumed.as_ref().map(|r| &r.record);
    let (plan, quick) = sweep_plan(&a, earlier)?;
    let (methods, threads) = (plan.methods.clone(), plan.threads);
    // the backend and solver asked for, checked on a small probe before anything runs (a
    // missing adapter or a solver the backend lacks is an input error, not a failure
    // halfway); the GPU's points then share one device (a device per point would be
    // hundreds in one process)
    super::run::warn_unused_adapter(a.backend, a.adapter.as_deref());
    let use_gpu = super::run::uses_gpu(a.backend, a.adapter.as_deref());
    let gpu_ctx = if use_gpu {
        Some(super::run::sweep_device(
            a.adapter.as_deref(),
            "--backend gpu",
        )?)
    } else {
        None
    };
    let backend = if use_gpu {
        BackendChoice::Gpu
    } else {
        BackendChoice::Cpu
    };
    let backend_name = super::run::probe_simulation(
        backend,
        a.adapter.as_deref(),
        a.pressure.as_deref(),
        gpu_ctx.as_ref(),
    )?
    .backend_name();
    let make = |scene: &wavetank::Scene, cfg: wavetank::SimConfig| {
        super::run::make_simulation_on(
            scene,
            cfg,
            backend,
            a.adapter.as_deref(),
            a.pressure.as_deref(),
            gpu_ctx.as_ref(),
        )
        .map_err(|e| e.to_string())
    };
    // what this sweep runs with; a resumed one must match it (the methods aside: the
    // record keeps every method swept into the directory)
    let done = resumed.as_ref().map_or(vec![], |r| r.outcomes.clone());
    let record = SweepRecord {
        quick,
        grid: plan.cells,
        duration: plan.duration,
        methods: MethodName::ALL
            .into_iter()
            .filter(|m| methods.contains(m) || done.iter().any(|o| o.point.method == *m))
            .collect(),
        backend: if use_gpu { "gpu" } else { "cpu" }.to_string(),
        adapter: gpu_ctx.as_ref().map(|c| c.adapter.name.clone()),
        pressure: a.pressure.clone(),
        nearest_bound: wavetank::sim::DEFAULT_NEAREST_BOUND,
        volume_control: wavetank::sweep::VOLUME_CONTROL_ACTS.into(),
    };
    if let Some(e) = earlier {
        if let Some((what, now, then)) = record.mismatch(e) {
            return Err(super::resume_mismatch(what, &now, &then, &a.out));
        }
    }
    if !a.quiet {
        eprintln!("wavetank stability: backend {backend_name}");
    }
    wavetank::run::prepare_out_dir(&a.out).map_err(|e| CmdError::Input(e.to_string()))?;
    if resumed.is_none() {
        // an earlier sweep's maps go first (one over more methods left maps this one does
        // not redraw)
        let earlier_maps = wavetank::run::method_names()
            .flat_map(|m| ["png", "svg"].map(|ext| format!("stability-{m}.{ext}")));
        wavetank::run::clear_outputs(&a.out, earlier_maps)
            .map_err(|e| CmdError::Input(e.to_string()))?;
    }
    let csv_path = a.out.join("stability.csv");
    let mut csv = CsvOut::create_with(&csv_path, &done)
        .map_err(|e| CmdError::Failed(format!("cannot write {}: {e}", csv_path.display())))?;
    let rec_path = SweepRecord::path(&a.out);
    record
        .save(&a.out)
        .map_err(|e| CmdError::Failed(format!("cannot write {}: {e}", rec_path.display())))?;
    let interrupt = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupt.clone();
        let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    }
    let planned = plan.points();
    let points: Vec<_> = planned
        .iter()
        .filter(|p| !done.iter().any(|o| o.point == **p))
        .copied()
        .collect();
    if let Some(r) = resumed.as_ref().filter(|_| !a.quiet) {
        let (n, left) = (planned.len(), points.len());
        let line = super::resuming_line(&a.out, n, left, "points", r.dropped_partial_row);
        eprintln!("{line}");
    }
    let (new, interrupted, mut output_error) = run_points(
        &points, &plan, &make, &mut csv, &csv_path, a.quiet, &interrupt,
    )?;
    let mut outcomes = done;
    outcomes.extend(new);
    let note = if use_gpu {
        format!(
            "{}x{} cells, {} s per point, {backend_name}",
            plan.cells, plan.cells, plan.duration
        )
    } else {
        format!(
            "{}x{} cells, {} s per point, {} threads",
            plan.cells, plan.cells, plan.duration, threads
        )
    };
    // the maps show every point of the sweep's methods, those not run yet greyed
    let every_point = SweepPlan {
        methods: record.methods.clone(),
        ..plan.clone()
    }
    .points();
    let mut files = vec![
        csv_path.display().to_string(),
        rec_path.display().to_string(),
    ];
    for &m in &record.methods {
        let map = StabilityMap {
            method: m,
            outcomes: outcomes.clone(),
            planned: every_point.clone(),
            note: note.clone(),
        };
        let stem = a.out.join(format!("stability-{m}"));
        match write_chart(&map, &stem) {
            Ok(written) => files.extend(written.iter().map(|f| f.display().to_string())),
            Err(e) => {
                output_error.get_or_insert(e.to_string());
            }
        }
    }
    print_table(&record.methods, &outcomes);
    for f in &files {
        println!("wrote {f}");
    }
    if let Some(e) = output_error {
        eprintln!(
            "note: {} of {} points done; the outputs other than the one below were written",
            planned
                .iter()
                .filter(|p| outcomes.iter().any(|o| o.point == **p))
                .count(),
            planned.len()
        );
        return Err(CmdError::Failed(e));
    }
    if interrupted {
        eprintln!(
            "interrupted: the finished points are written; `wavetank stability --resume --out {}` \
             continues the sweep",
            a.out.display()
        );
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}
