//! `wavetank bench`: the speed/accuracy sweep (see [`wavetank::bench`]).

use super::compare::parse_methods;
use super::CmdError;
use clap::Args;
use std::collections::HashMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;
use wavetank::bench::{
    self, load_bench, order_points, run_point_on, scene_at, BenchCsv, BenchError, BenchPoint,
    BenchRecord, BenchRow, BenchSettings, Machine, ReadRow, BACKENDS, CONVERGENCE_SCENES,
    DEFAULT_SCENES,
};
use wavetank::cpu::pressure::PressureSolver;
use wavetank::scene::MethodName as Method;

/// Arguments of `wavetank bench`.
#[derive(Args, Debug)]
#[command(
    after_help = "Ctrl-C, or SIGTERM / SIGHUP (a `kill`, a job scheduler's time limit), \
stops after the current frame (the configuration in progress is left out), writes bench.csv's finished rows, the table and the charts drawn from them and \
exits 130; `--resume` then runs the rest. Bad input exits 2; a file that cannot be written exits 1, after every other \
output has been written."
)]
pub struct BenchArgs {
    /// Smoke-test sweep (well under 2 minutes on 2 cores): grids 16,32,64, every method,
    /// 30 frames, 3 warm-up frames. Flags given explicitly still win.
    #[arg(long, conflicts_with = "resume")]
    pub quick: bool,
    /// Scenes, comma separated [default: tilted,hat,block,dam-break,still, which feed every
    /// measure]. Speed is timed on `tilted` when present, else on the first scene.
    #[arg(long, value_name = "LIST")]
    pub scenes: Option<String>,
    /// Methods, comma separated: sl, pic, flip, apic [default: all].
    #[arg(long, value_name = "LIST")]
    pub methods: Option<String>,
    /// Grid sizes (cells along x), comma separated [default: 64,128,256,512; --quick: 16,32,64].
    #[arg(long, value_name = "LIST")]
    pub grids: Option<String>,
    /// Backends, comma separated: cpu, gpu (`gpu` opens the adapter of `--adapter`; the
    /// combination gpu × miccg does not exist and is skipped) [default: cpu].
    #[arg(long, value_name = "LIST")]
    pub backends: Option<String>,
    /// GPU adapter for the gpu backend: hardware (default) | lavapipe | a name filter
    /// [env: WAVETANK_ADAPTER].
    #[arg(long, value_name = "ADAPTER")]
    pub adapter: Option<String>,
    /// Pressure solvers, comma separated: miccg (CPU only), mgpcg, jpcg, jacobi:N
    /// [default: miccg].
    #[arg(long, value_name = "LIST")]
    pub pressure: Option<String>,
    /// Frames per scene run [default: 60 (2 s); --quick: 30].
    #[arg(long, value_name = "N")]
    pub frames: Option<u64>,
    /// Leading frames left out of the speed median [default: 5; --quick: 3].
    #[arg(long, value_name = "N")]
    pub warmup: Option<u64>,
    /// Worker threads, 1 to 8 per core [default: all cores]; results are identical for any
    /// count.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "out/bench")]
    pub out: PathBuf,
    /// Continue the sweep in `--out` (its bench.json and bench.csv, e.g. one interrupted):
    /// its finished configurations are kept and not run again, the rest are run and added.
    /// Every flag not given is the earlier sweep's; the scenes, frames, warm-up, threads,
    /// machine and adapter must be (a different one is an error), while `--methods`,
    /// `--grids`, `--backends` and `--pressure` may add configurations.
    #[arg(long)]
    pub resume: bool,
    /// No progress output.
    #[arg(long, short)]
    pub quiet: bool,
}

fn list(s: &str) -> Vec<String> {
    s.split(',')
        .map(|x| x.trim().to_string())
        .filter(|x| !x.is_empty())
        .collect()
}

fn parse_backends(s: &str) -> Result<Vec<String>, CmdError> {
    let v = list(s);
    if v.is_empty() {
        return Err(CmdError::Input(format!(
            "--backends: no backend given (allowed: {})",
            BACKENDS.join(", ")
        )));
    }
    for b in &v {
        if !BACKENDS.contains(&b.as_str()) {
            return Err(CmdError::Input(format!(
                "--backends: unknown backend `{b}`; allowed: {}",
                BACKENDS.join(", ")
            )));
        }
    }
    Ok(v)
}

fn parse_solvers(s: &str) -> Result<Vec<String>, CmdError> {
    let v = list(s);
    if v.is_empty() {
        return Err(CmdError::Input(format!(
            "--pressure: no solver given (allowed: {})",
            PressureSolver::ALLOWED
        )));
    }
    for p in &v {
        p.parse::<PressureSolver>()
            .map_err(|e| CmdError::Input(format!("--pressure: {e}")))?;
    }
    Ok(v)
}

fn parse_grids(s: &str) -> Result<Vec<usize>, CmdError> {
    let mut out = Vec::new();
    for g in list(s) {
        match g.parse::<usize>() {
            Ok(n) if (8..=4096).contains(&n) => {
                if !out.contains(&n) {
                    out.push(n)
                }
            }
            _ => {
                return Err(CmdError::Input(format!(
                    "--grids: `{g}` is not a grid size (allowed: whole numbers 8..=4096)"
                )))
            }
        }
    }
    if out.is_empty() {
        return Err(CmdError::Input("--grids: no grid size given".into()));
    }
    Ok(out)
}

/// What a sweep runs: each list and setting given, else the resumed sweep's, else the
/// default.
struct Plan {
    methods: Vec<Method>,
    grids: Vec<usize>,
    backends: Vec<String>,
    solvers: Vec<String>,
    scenes: Vec<String>,
    frames: u64,
    warmup: u64,
}

fn plan(a: &BenchArgs, earlier: Option<&BenchRecord>) -> Result<Plan, CmdError> {
    let q = a.quick;
    let methods = match (&a.methods, earlier) {
        (Some(m), _) => parse_methods("--methods", m)?,
        (None, Some(r)) => r.methods.clone(),
        (None, None) => Method::ALL.to_vec(),
    };
    let grids = match (&a.grids, earlier) {
        (Some(g), _) => parse_grids(g)?,
        (None, Some(r)) => r.grids.clone(),
        (None, None) => parse_grids(if q { "16,32,64" } else { "64,128,256,512" })?,
    };
    let backends = match (&a.backends, earlier) {
        (Some(b), _) => parse_backends(b)?,
        (None, Some(r)) => r.backends.clone(),
        (None, None) => vec!["cpu".to_string()],
    };
    let solvers = match (&a.pressure, earlier) {
        (Some(p), _) => parse_solvers(p)?,
        (None, Some(r)) => r.solvers.clone(),
        (None, None) => vec!["miccg".to_string()],
    };
    let scenes = match (&a.scenes, earlier) {
        (Some(s), _) => list(s),
        (None, Some(r)) => r.scenes.clone(),
        (None, None) => DEFAULT_SCENES.iter().map(|s| s.to_string()).collect(),
    };
    if scenes.is_empty() {
        return Err(CmdError::Input("--scenes: no scene given".into()));
    }
    let frames = a
        .frames
        .or(earlier.map(|r| r.frames))
        .unwrap_or(if q { 30 } else { 60 });
    let warmup = a
        .warmup
        .or(earlier.map(|r| r.warmup))
        .unwrap_or(if q { 3 } else { 5 });
    if frames <= warmup {
        return Err(CmdError::Input(format!(
            "--frames ({frames}) must be larger than --warmup ({warmup})"
        )));
    }
    Ok(Plan {
        methods,
        grids,
        backends,
        solvers,
        scenes,
        frames,
        warmup,
    })
}

/// Every configuration of `plan` (backend × solver × method × grid, gpu × miccg left
/// out), finest grid first within each backend, solver and method.
fn points_of(plan: &Plan, quiet: bool) -> Result<Vec<BenchPoint>, CmdError> {
    let mut points = Vec::new();
    for b in &plan.backends {
        for s in &plan.solvers {
            if b == "gpu" && s == "miccg" {
                if !quiet {
                    eprintln!("note: skipping gpu × miccg (MIC(0) is CPU-only)");
                }
                continue;
            }
            for &m in &plan.methods {
                for &g in &plan.grids {
                    points.push(BenchPoint {
                        method: m,
                        solver: s.clone(),
                        grid: g,
                        backend: b.clone(),
                    });
                }
            }
        }
    }
    if points.is_empty() {
        return Err(CmdError::Input(
            "--backends/--pressure: no configuration left (gpu × miccg does not exist)".into(),
        ));
    }
    order_points(&mut points);
    Ok(points)
}

/// The table on stdout, a row per configuration.
fn print_table(rows: &[BenchRow]) {
    say!(
        "{:<5} {:<10} {:>5} {:>9} {:>11} {:>10} {:>10} {:>10}  failures",
        "meth",
        "backend",
        "grid",
        "ms/frame",
        "|dV| max %",
        "selfconv",
        "still m/s",
        "E end/E0"
    );
    for r in rows {
        let f = |v: Option<f64>, p: usize| v.map(|x| format!("{x:.p$}")).unwrap_or("-".into());
        say!(
            "{:<5} {:<10} {:>5} {:>9.2} {:>11} {:>10} {:>10} {:>10.3}  {}",
            r.point.method.as_str(),
            format!("{}/{}", r.point.backend, r.point.solver),
            r.point.grid,
            r.ms_per_frame,
            f(r.volume_drift_max_abs_pct, 2),
            f(r.self_convergence_mean(), 4),
            f(r.still_max_speed, 4),
            r.energy_end_ratio,
            if r.failures.is_empty() {
                "none".to_string()
            } else {
                r.failures.join("; ")
            }
        );
    }
}

/// `wavetank bench ...`
pub fn execute(a: BenchArgs) -> Result<ExitCode, CmdError> {
    // the sweep to continue, read before anything runs (a missing or broken file is bad
    // input)
    let resumed = if a.resume {
        Some(load_bench(&a.out).map_err(|e| CmdError::Input(format!("--resume: {e}")))?)
    } else {
        None
    };
    let earlier = resumed.as_ref().map(|r| &r.record);
    let plan = plan(&a, earlier)?;
    super::run::check_threads(a.threads)?;
    // every scene at every grid must load before anything runs
    for s in &plan.scenes {
        for &g in &plan.grids {
            scene_at(s, g).map_err(|e| CmdError::Input(e.to_string()))?;
        }
    }
    let machine = Machine::detect();
    let settings = BenchSettings {
        frames: plan.frames,
        warmup: plan.warmup,
        threads: a
            .threads
            .or(earlier.map(|r| r.threads))
            .unwrap_or(machine.cores),
        scenes: plan.scenes.clone(),
    };
    let planned = points_of(&plan, a.quiet)?;
    let done: Vec<ReadRow> = resumed.as_ref().map_or(vec![], |r| r.rows.clone());
    let points: Vec<BenchPoint> = planned
        .iter()
        .filter(|p| !done.iter().any(|r| r.row.point == **p))
        .cloned()
        .collect();
    let mut gpu_ctx: Option<wavetank::gpu::GpuContext> = None;
    if points.iter().any(|p| p.backend == "gpu") {
        // one device for every gpu run of the sweep; a missing adapter is an input error
        // before anything runs
        let ctx = super::run::sweep_device(a.adapter.as_deref(), "--backends gpu")?;
        let sim = super::run::probe_simulation(
            super::run::BackendChoice::Gpu,
            a.adapter.as_deref(),
            Some("mgpcg"),
            Some(&ctx),
        )?;
        if !a.quiet {
            eprintln!("gpu backend: {}", sim.backend_name());
        }
        gpu_ctx = Some(ctx);
    }
    let record = BenchRecord {
        scenes: plan.scenes,
        frames: plan.frames,
        warmup: plan.warmup,
        threads: settings.threads,
        cpu_model: machine.cpu_model.clone(),
        cores: machine.cores,
        adapter: gpu_ctx.as_ref().map(|c| c.adapter.name.clone()),
        methods: plan.methods,
        grids: plan.grids,
        backends: plan.backends,
        solvers: plan.solvers,
        nearest_bound: wavetank::sim::DEFAULT_NEAREST_BOUND,
        volume_control: wavetank::sweep::VOLUME_CONTROL_ACTS.into(),
    };
    let record = match earlier {
        Some(e) => {
            if let Some((what, now, then)) = record.mismatch(e) {
                return Err(super::resume_mismatch(what, &now, &then, &a.out));
            }
            check_reference_grids(&record, e)?;
            record.merged(e)
        }
        None => record,
    };
    wavetank::run::prepare_out_dir(&a.out).map_err(|e| CmdError::Input(e.to_string()))?;
    let csv_path = a.out.join("bench.csv");
    let fail = |e: BenchError| match e {
        BenchError::Input(m) => CmdError::Input(m),
        e => CmdError::Failed(e.to_string()),
    };
    let mut csv = BenchCsv::create_with(&csv_path, &done).map_err(fail)?;
    let rec_path = BenchRecord::path(&a.out);
    record
        .save(&a.out)
        .map_err(|e| CmdError::Failed(format!("cannot write {}: {e}", rec_path.display())))?;
    if let Some(r) = resumed.as_ref().filter(|_| !a.quiet) {
        let (n, left) = (planned.len(), points.len());
        let line = super::resuming_line(&a.out, n, left, "configurations", r.dropped_partial_row);
        eprintln!("{line}");
    }
    let interrupt = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupt.clone();
        let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    }
    if !a.quiet {
        eprintln!(
            "wavetank bench: {} configurations x {} scenes x {} frames on {} ({} cores, {} threads)",
            points.len(),
            settings.scenes.len(),
            settings.frames,
            machine.cpu_model,
            machine.cores,
            settings.threads
        );
    }
    let total: u64 = points.iter().map(bench::work).sum();
    let bar = wavetank::run::terminal_bar(!a.quiet, total, "{percent:>3}%");
    let start = Instant::now();
    let make = |sc: &wavetank::scene::Scene, c: wavetank::SimConfig, p: &BenchPoint| {
        let backend = if p.backend == "gpu" {
            super::run::BackendChoice::Gpu
        } else {
            super::run::BackendChoice::Cpu
        };
        super::run::make_simulation_on(
            sc,
            c,
            backend,
            a.adapter.as_deref(),
            Some(&p.solver),
            gpu_ctx.as_ref(),
        )
        .map_err(|e| e.to_string())
    };
    let mut refs = HashMap::new();
    let mut rows: Vec<BenchRow> = done.iter().map(|r| r.row.clone()).collect();
    let rows_before = rows.len();
    let mut done_work = 0u64;
    let mut interrupted = false;
    let mut output_error: Option<CmdError> = None;
    for (k, p) in points.iter().enumerate() {
        let name = format!("{} {}/{} {}²", p.method, p.backend, p.solver, p.grid);
        if let Some(b) = &bar {
            b.set_message(name.clone());
        }
        // a resumed sweep whose finest grid of this backend, solver and method is already
        // measured runs that grid's self-convergence scenes again for the reference
        if let Some(finest) = finest_done(p, &done, &settings) {
            if !a.quiet
                && bar.is_none()
                && !refs.keys().any(|k: &bench::RefKey| {
                    (&k.0, &k.1, k.2) == (&finest.backend, &finest.solver, finest.method)
                })
            {
                eprintln!(
                    "reference runs: {} {}/{} {}² (measured earlier) for self-convergence",
                    finest.method, finest.backend, finest.solver, finest.grid
                );
            }
            if !bench::fill_references(&finest, &settings, &mut refs, &interrupt, &make)
                .map_err(fail)?
            {
                interrupted = true;
                break;
            }
        }
        let Some(row) = run_point_on(p, &settings, &mut refs, &interrupt, &make).map_err(fail)?
        else {
            interrupted = true;
            break;
        };
        if let Err(e) = csv.write(&machine, &settings, &row) {
            // the rows done still get their charts and table; the error ends the command
            output_error = Some(fail(e));
            rows.push(row);
            break;
        }
        done_work += bench::work(p);
        match &bar {
            Some(b) => b.set_position(done_work),
            None if !a.quiet => {
                let el = start.elapsed().as_secs_f64();
                let eta = el / done_work.max(1) as f64 * (total - done_work) as f64;
                eprintln!(
                    "[{}/{}] {name}: {:.2} ms/frame  (elapsed {:.0} s, eta {:.0} s)",
                    k + 1,
                    points.len(),
                    row.ms_per_frame,
                    el,
                    eta
                );
            }
            None => {}
        }
        rows.push(row);
        if interrupt.load(Ordering::SeqCst) {
            interrupted = k + 1 < points.len();
            break;
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let (mut files, chart_error) = bench::write_charts(&rows, &a.out);
    if let Some(e) = chart_error {
        output_error.get_or_insert(fail(e));
    }
    files.insert(0, "bench.csv".into());
    files.insert(1, "bench.json".into());
    print_table(&rows);
    let out = a.out.display();
    say!(
        "{} in {:.1} s; wrote {}",
        wavetank::run::count((rows.len() - rows_before) as u64, "new row"),
        start.elapsed().as_secs_f64(),
        files
            .iter()
            .map(|f| format!("{out}/{f}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    if let Some(e) = output_error {
        eprintln!(
            "note: {} of {} configurations done; the outputs other than the one below were written",
            rows.len() - rows_before + planned.len() - points.len(),
            planned.len()
        );
        return Err(e);
    }
    if interrupted {
        eprintln!(
            "interrupted: {} of {} configurations finished, their rows are in {out}/bench.csv; \
             `wavetank bench --resume --out {out}` runs the rest",
            rows.len() - rows_before + planned.len() - points.len(),
            planned.len()
        );
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}

/// The finest configuration of `p`'s backend, solver and method among the rows of a
/// resumed sweep (`done`), when it is finer than `p` and `settings` has a self-convergence
/// scene: `p`'s reference must then be run again ([`bench::fill_references`], which does
/// nothing when the reference is already there).
fn finest_done(p: &BenchPoint, done: &[ReadRow], settings: &BenchSettings) -> Option<BenchPoint> {
    if !settings
        .scenes
        .iter()
        .any(|s| CONVERGENCE_SCENES.contains(&s.as_str()))
    {
        return None;
    }
    done.iter()
        .map(|r| &r.row.point)
        .filter(|q| q.backend == p.backend && q.solver == p.solver && q.method == p.method)
        .filter(|q| q.grid > p.grid)
        .max_by_key(|q| q.grid)
        .cloned()
}

/// A resumed sweep may not add a grid finer than the earlier sweep's finest when the
/// scenes measure self-convergence: the earlier rows were measured against that finest
/// grid, and the new one would be the reference of the new rows only.
fn check_reference_grids(now: &BenchRecord, earlier: &BenchRecord) -> Result<(), CmdError> {
    if !now
        .scenes
        .iter()
        .any(|s| CONVERGENCE_SCENES.contains(&s.as_str()))
    {
        return Ok(());
    }
    let finest = earlier.grids.iter().copied().max().unwrap_or(0);
    match now.grids.iter().copied().filter(|&g| g > finest).max() {
        Some(g) => Err(CmdError::Input(format!(
            "--grids: {g} is finer than the resumed sweep's finest grid ({finest}), against \
             which its self-convergence was measured; start a new sweep (without --resume) to \
             add it"
        ))),
        None => Ok(()),
    }
}
