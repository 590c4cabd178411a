//! `wavetank check`: every stage on both backends from the same state, then whole runs.

use super::CmdError;
use clap::Args;
use std::process::ExitCode;
use wavetank::gpu::check::{check_runs, check_stages, warm_state};
use wavetank::gpu::{AdapterChoice, GpuContext, GpuSolver};
use wavetank::{Method, Scene, SimConfig};

/// Largest volume / energy difference (% of the initial value) a whole run may show, or
/// twice the CPU's own spread if more ([`wavetank::gpu::check::RunCheck::passes`]).
pub const RUN_TOLERANCE_PCT: f64 = 1.0;

/// Arguments of `wavetank check`.
#[derive(Args, Debug)]
pub struct CheckArgs {
    /// A built-in scene name or a scene .toml file.
    #[arg(default_value = "dam-break")]
    pub scene: String,
    /// Advection method [default: the scene's].
    #[arg(long, value_name = "METHOD")]
    pub method: Option<String>,
    /// Grid cells along x.
    #[arg(long, value_name = "N", default_value_t = 64)]
    pub grid: usize,
    /// Frames of the whole-run comparison (0 skips it): GPU against CPU, judged against the
    /// CPU's own spread (a second CPU run with the other CPU solver), since splashing scenes
    /// are chaotic after a few dozen frames.
    #[arg(long, value_name = "N", default_value_t = 20)]
    pub steps: usize,
    /// GPU adapter: hardware (default) | lavapipe | a name filter [env: WAVETANK_ADAPTER].
    #[arg(long, value_name = "ADAPTER")]
    pub adapter: Option<String>,
    /// GPU pressure solver: mgpcg | jpcg | jacobi:N.
    #[arg(long, value_name = "SOLVER", default_value = "mgpcg")]
    pub pressure: String,
    /// Substep plan both backends run in the whole-run comparison: `frame` (the GPU's
    /// default, one readback per frame) or `substep` (re-planned before each substep, the
    /// CPU's default).
    #[arg(long, value_name = "PLAN", value_parser = ["substep", "frame"], default_value = "frame")]
    pub substep_plan: String,
}

fn context(a: &CheckArgs) -> Result<GpuContext, CmdError> {
    GpuContext::new(&AdapterChoice::resolve(a.adapter.as_deref()))
        .map_err(|e| super::run::gpu_error("--adapter", e))
}

/// `wavetank check ...`
pub fn execute(a: CheckArgs) -> Result<ExitCode, CmdError> {
    let mut scene = Scene::load(&a.scene).map_err(|e| CmdError::Input(e.to_string()))?;
    if a.grid == 0 {
        return Err(CmdError::Input("--grid must be at least 1 cell".into()));
    }
    scene = scene
        .with_cells_x(a.grid)
        .map_err(|e| CmdError::Input(e.to_string()))?;
    if let Some(m) = &a.method {
        scene.method.name = m
            .parse::<Method>()
            .map_err(|e| CmdError::Input(format!("--method: {e}")))?;
    }
    let solver = a
        .pressure
        .parse::<GpuSolver>()
        .map_err(|e| CmdError::Input(format!("--pressure: {e}")))?;
    let method = scene.method.name;
    let ctx = context(&a)?;
    println!(
        "check: {} {}x{} {method}, GPU {} ({}), pressure {} vs CPU miccg",
        scene.name,
        scene.domain.cells_x,
        scene.cells_y(),
        ctx.adapter.name,
        ctx.adapter.backend,
        a.pressure
    );
    let st = warm_state(&scene, method, 3);
    let sc = check_stages(&scene, method, &st, ctx, solver)
        .map_err(|e| CmdError::Failed(e.to_string()))?;
    println!(
        "{:<26} {:<22} {:>11} {:>11} {:>9}  result",
        "stage", "worst field", "max abs", "max rel", "tolerance"
    );
    for r in sc.worst_per_stage() {
        println!(
            "{:<26} {:<22} {:>11.3e} {:>11.3e} {:>9.0e}  {}",
            r.stage,
            r.field,
            r.max_abs,
            r.max_rel,
            r.tol,
            if r.pass() { "pass" } else { "FAIL" }
        );
    }
    println!(
        "pressure: cpu {} iterations (residual {:.1e}), gpu {} iterations (residual {:.1e}, converged {})",
        sc.cpu_solve.iterations,
        sc.cpu_solve.residual,
        sc.gpu_solve.iterations,
        sc.gpu_solve.residual,
        sc.gpu_solve.converged
    );
    let mut ok = sc.failures().is_empty();
    for r in sc.failures() {
        println!(
            "FAIL {} {}: {:.3e} > {:.0e}",
            r.stage, r.field, r.max_rel, r.tol
        );
    }
    if a.steps > 0 {
        let mut cfg = SimConfig::from_scene(&scene);
        cfg.plan = Some(a.substep_plan.parse().map_err(CmdError::Input)?);
        let rc = check_runs(&scene, &cfg, a.steps, context(&a)?, solver)
            .map_err(|e| CmdError::Failed(e.to_string()))?;
        let pass = rc.passes(RUN_TOLERANCE_PCT);
        println!(
            "{} frames ({} plan): max |volume gpu − cpu| {:.3} %, max |energy gpu − cpu| {:.3} % of the initial; the cpu against itself with the other solver {:.3} % / {:.3} % (tolerance: {RUN_TOLERANCE_PCT} % or twice that spread); volume change cpu {:+.2} %, gpu {:+.2} %  {}",
            rc.frames,
            a.substep_plan,
            rc.volume_pct,
            rc.energy_pct,
            rc.cpu_spread_pct.0,
            rc.cpu_spread_pct.1,
            rc.final_volume_change.0,
            rc.final_volume_change.1,
            if pass { "pass" } else { "FAIL" }
        );
        ok &= pass;
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
