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
    self, order_points, run_point_on, scene_at, BenchCsv, BenchError, BenchPoint, BenchSettings,
    Machine, BACKENDS, DEFAULT_SCENES,
};
use wavetank::cpu::pressure::PressureSolver;

/// Arguments of `wavetank bench`.
#[derive(Args, Debug)]
#[command(
    after_help = "Ctrl-C, or SIGTERM / SIGHUP (a `kill`, a job scheduler's time limit), \
stops after the current frame (the configuration in progress is left out), writes bench.csv's finished rows, the table and the charts drawn from them and \
exits 130. Bad input exits 2; a file that cannot be written exits 1, after every other \
output has been written."
)]
pub struct BenchArgs {
    /// Smoke-test sweep (well under 2 minutes on 2 cores): grids 16,32,64, every method,
    /// 30 frames, 3 warm-up frames. Flags given explicitly still win.
    #[arg(long)]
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
    /// combination gpu × miccg does not exist and is skipped).
    #[arg(long, value_name = "LIST", default_value = "cpu")]
    pub backends: String,
    /// GPU adapter for the gpu backend: hardware (default) | lavapipe | a name filter
    /// [env: WAVETANK_ADAPTER].
    #[arg(long, value_name = "ADAPTER")]
    pub adapter: Option<String>,
    /// Pressure solvers, comma separated: miccg (CPU only), mgpcg, jpcg, jacobi:N.
    #[arg(long, value_name = "LIST", default_value = "miccg")]
    pub pressure: String,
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

/// `wavetank bench ...`
pub fn execute(a: BenchArgs) -> Result<ExitCode, CmdError> {
    let q = a.quick;
    let methods = parse_methods(
        "--methods",
        a.methods.as_deref().unwrap_or("sl,pic,flip,apic"),
    )?;
    let grids =
        parse_grids(
            a.grids
                .as_deref()
                .unwrap_or(if q { "16,32,64" } else { "64,128,256,512" }),
        )?;
    let backends = parse_backends(&a.backends)?;
    let solvers = parse_solvers(&a.pressure)?;
    let scenes = match &a.scenes {
        Some(s) => list(s),
        None => DEFAULT_SCENES.iter().map(|s| s.to_string()).collect(),
    };
    if scenes.is_empty() {
        return Err(CmdError::Input("--scenes: no scene given".into()));
    }
    let frames = a.frames.unwrap_or(if q { 30 } else { 60 });
    let warmup = a.warmup.unwrap_or(if q { 3 } else { 5 });
    if frames <= warmup {
        return Err(CmdError::Input(format!(
            "--frames ({frames}) must be larger than --warmup ({warmup})"
        )));
    }
    super::run::check_threads(a.threads)?;
    // every scene at every grid must load before anything runs
    for s in &scenes {
        for &g in &grids {
            scene_at(s, g).map_err(|e| CmdError::Input(e.to_string()))?;
        }
    }
    let machine = Machine::detect();
    let settings = BenchSettings {
        frames,
        warmup,
        threads: a.threads.unwrap_or(machine.cores),
        scenes,
    };
    let mut points = Vec::new();
    for b in &backends {
        for s in &solvers {
            if b == "gpu" && s == "miccg" {
                if !a.quiet {
                    eprintln!("note: skipping gpu × miccg (MIC(0) is CPU-only)");
                }
                continue;
            }
            for &m in &methods {
                for &g in &grids {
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
    order_points(&mut points);
    wavetank::run::prepare_out_dir(&a.out).map_err(|e| CmdError::Input(e.to_string()))?;
    let csv_path = a.out.join("bench.csv");
    let fail = |e: BenchError| match e {
        BenchError::Input(m) => CmdError::Input(m),
        e => CmdError::Failed(e.to_string()),
    };
    let mut csv = BenchCsv::create(&csv_path).map_err(fail)?;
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
            frames,
            machine.cpu_model,
            machine.cores,
            settings.threads
        );
    }
    let total: u64 = points.iter().map(bench::work).sum();
    let bar = wavetank::run::terminal_bar(!a.quiet, total, "{percent:>3}%");
    let start = Instant::now();
    let mut refs = HashMap::new();
    let mut rows = Vec::new();
    let mut done = 0u64;
    let mut interrupted = false;
    let mut output_error: Option<CmdError> = None;
    for (k, p) in points.iter().enumerate() {
        let name = format!("{} {}/{} {}²", p.method, p.backend, p.solver, p.grid);
        if let Some(b) = &bar {
            b.set_message(name.clone());
        }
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
        done += bench::work(p);
        match &bar {
            Some(b) => b.set_position(done),
            None if !a.quiet => {
                let el = start.elapsed().as_secs_f64();
                let eta = el / done.max(1) as f64 * (total - done) as f64;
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
    for r in &rows {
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
    let out = a.out.display();
    say!(
        "{} in {:.1} s; wrote {}",
        wavetank::run::count(rows.len() as u64, "row"),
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
            rows.len(),
            points.len()
        );
        return Err(e);
    }
    if interrupted {
        eprintln!(
            "interrupted: {} of {} configurations finished, their rows are in {out}/bench.csv",
            rows.len(),
            points.len()
        );
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}
