//! GPU against the CPU oracle (`src/gpu/check.rs`): stage by stage from the same state,
//! whole runs, the pressure solvers, determinism.
//!
//! Needs a wgpu adapter (hardware, else lavapipe). Without one the tests print one line and
//! pass, unless `WAVETANK_REQUIRE_GPU=1` (set by `.ci/run`), where a missing adapter fails.

use wavetank::backend::Backend;
use wavetank::cpu::pressure::PressureParams;
use wavetank::cpu::CpuBackend;
use wavetank::gpu::check::{check_runs, check_stages, run_frames, warm_state};
use wavetank::gpu::{AdapterChoice, GpuBackend, GpuContext, GpuSolver};
use wavetank::{Method, Scene, SimConfig, Simulation};

fn context() -> Option<GpuContext> {
    for choice in [AdapterChoice::Hardware, AdapterChoice::Software] {
        if let Ok(c) = GpuContext::new(&choice) {
            return Some(c);
        }
    }
    if std::env::var("WAVETANK_REQUIRE_GPU").is_ok_and(|v| v == "1") {
        panic!("WAVETANK_REQUIRE_GPU=1 but no GPU adapter (hardware or lavapipe) was found");
    }
    eprintln!("skipping GPU tests: no wgpu adapter (install mesa-vulkan-drivers for lavapipe)");
    None
}

fn scene(name: &str, cells: usize) -> Scene {
    Scene::builtin(name).unwrap().with_cells_x(cells).unwrap()
}

/// Every stage within tolerance (1e-4 relative before the solve, 1e-3 after; kinds exact)
/// on four scenes × all methods, at 32 and 64 cells.
#[test]
fn stages_match_the_cpu_on_small_scenes() {
    for (name, cells, method) in [
        ("dam-break", 32, Method::Flip),
        ("hat", 32, Method::Apic),
        ("block", 32, Method::Pic),
        ("tilted", 32, Method::Sl),
        ("dam-break", 64, Method::Apic),
        ("tilted", 64, Method::Flip),
    ] {
        let Some(ctx) = context() else { return };
        let sc = scene(name, cells);
        let st = warm_state(&sc, method, 3);
        let r = check_stages(&sc, method, &st, ctx, GpuSolver::Mgpcg).expect("check");
        eprintln!(
            "{name} {cells} {method}: solve cpu {:?} gpu {:?}",
            r.cpu_solve, r.gpu_solve
        );
        for w in r.worst_per_stage() {
            eprintln!(
                "  {:<26} {:<22} {:>10.3e} {:>10.3e} (tol {:.0e})",
                w.stage, w.field, w.max_abs, w.max_rel, w.tol
            );
        }
        let bad = r.failures();
        assert!(bad.is_empty(), "{name} {cells} {method}: {bad:?}");
    }
}

/// Whole runs: 20 frames at 24 cells on both backends agree in volume and energy within
/// 1 % of the initial value. The runs are chaotic, so agreement is checked on integrals:
/// `block` with `sl` is bit-identical for 7 frames, then rounding-level differences grow
/// after the splash (measured: 0.6 % volume, 1.8 % energy apart by frame 30).
#[test]
fn whole_runs_agree_with_the_cpu_in_volume_and_energy() {
    for (name, method) in [
        ("dam-break", Method::Flip),
        ("tilted", Method::Apic),
        ("hat", Method::Pic),
        ("block", Method::Sl),
    ] {
        let Some(ctx) = context() else { return };
        let sc = scene(name, 24);
        let mut cfg = SimConfig::from_scene(&sc);
        cfg.method = method;
        cfg.threads = 2;
        cfg.max_substeps = 4;
        let r = check_runs(&sc, &cfg, 20, ctx, GpuSolver::Mgpcg).expect("runs");
        eprintln!(
            "{name} {method}: max |volume gpu − cpu| {:.3} %, max |energy gpu − cpu| {:.3} % of the initial",
            r.volume_pct, r.energy_pct
        );
        assert!(
            r.volume_pct < 1.0 && r.energy_pct < 1.0,
            "{name} {method}: {r:?}"
        );
    }
}

/// Two GPU runs with the same seed give identical metrics (no float atomics, fixed
/// reduction trees, a deterministic particle sort).
#[test]
fn gpu_runs_are_deterministic() {
    let sc = scene("dam-break", 24);
    let mut cfg = SimConfig::from_scene(&sc);
    cfg.method = Method::Flip;
    cfg.max_substeps = 4;
    let Some(ctx) = context() else { return };
    let a = run_frames(&sc, cfg.clone(), 10, Some((ctx, GpuSolver::Mgpcg))).unwrap();
    let Some(ctx) = context() else { return };
    let b = run_frames(&sc, cfg, 10, Some((ctx, GpuSolver::Mgpcg))).unwrap();
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.m, y.m, "frame {}", x.step);
        assert_eq!(x.pressure_iterations, y.pressure_iterations);
    }
}

/// Pressure (Pa) and solve statistics of one substep's solve from `st` on `be`: level set,
/// classification and gravity first, as a substep does.
fn solve_from(
    be: &mut dyn Backend,
    rho: f32,
    dt: f32,
    params: &PressureParams,
) -> (wavetank::cpu::pressure::SolveStats, Vec<f32>) {
    be.build_level_set(6);
    be.classify_cells();
    be.apply_forces([0.0, -9.81], dt);
    let stats = be.solve_pressure(dt, rho, params);
    (stats, be.download().pressure.data)
}

/// max |a − b| / max |a|.
fn rel_diff(a: &[f32], b: &[f32]) -> f32 {
    let amax = a.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
        / amax
}

/// Every GPU solver from the same assembled state: MGPCG and Jacobi-PCG reach the requested
/// residual and agree with the CPU's MICCG to it; `jacobi:N` reduces the residual with N.
#[test]
fn gpu_pressure_solvers_reach_the_tolerance_and_agree_with_miccg() {
    let sc = scene("dam-break", 48);
    let st = warm_state(&sc, Method::Flip, 3);
    let rho = sc.physics.density as f32;
    let dt = 0.004f32;
    let params = PressureParams {
        tolerance: 1e-6,
        ..PressureParams::default()
    };
    let (sc_cpu, pc) = solve_from(&mut CpuBackend::new(&st, 2), rho, dt, &params);
    let mut jacobi_res = vec![];
    for solver in [
        GpuSolver::Mgpcg,
        GpuSolver::Jpcg,
        GpuSolver::Jacobi(20),
        GpuSolver::Jacobi(200),
    ] {
        let Some(ctx) = context() else { return };
        let mut gpu = GpuBackend::with_context(ctx, &st).unwrap();
        gpu.set_solver(solver);
        let (sg, pg) = solve_from(&mut gpu, rho, dt, &params);
        let d = rel_diff(&pc, &pg);
        eprintln!("{solver:?}: {sg:?}, max |p − p_miccg| / max p = {d:.2e} (MICCG: {sc_cpu:?})");
        match solver {
            GpuSolver::Jacobi(_) => jacobi_res.push(sg.residual),
            _ => {
                assert!(sg.converged && sg.residual <= 1e-6, "{solver:?}: {sg:?}");
                assert!(d < 1e-4, "{solver:?} differs from MICCG by {d}");
            }
        }
    }
    assert!(
        jacobi_res[1] < jacobi_res[0],
        "jacobi residuals {jacobi_res:?}"
    );
}

/// A device fault mid-run (as a validation error or a lost device reports it) ends the run
/// with a clear error naming the backend and the frame, with the output so far written.
#[test]
fn a_device_fault_ends_the_run_with_the_output_written() {
    use std::sync::atomic::AtomicBool;
    use wavetank::run::{run, RunError, RunOptions};
    let Some(ctx) = context() else { return };
    let sc = scene("tilted", 16);
    let cfg = SimConfig::from_scene(&sc);
    let st = wavetank::sim::initial_state(&sc, cfg.method, cfg.seed);
    let gpu = GpuBackend::with_context(ctx, &st).unwrap();
    let inject = gpu.fault_injector();
    let mut sim = Simulation::from_state_on(&sc, cfg, st, Some(Box::new(gpu))).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let opts = RunOptions {
        out_dir: dir.path().to_path_buf(),
        frames: 5,
        frames_every: 0,
        save_fields: false,
        draw_particles: false,
        progress: false,
        timings: false,
    };
    inject("device lost (Unknown): injected by the test");
    let err = run(&mut sim, &opts, &AtomicBool::new(false)).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, RunError::Backend { frame: 0, .. }), "{msg}");
    assert!(
        msg.contains("gpu (") && msg.contains("injected by the test"),
        "{msg}"
    );
    let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 2, "header + frame 0: {csv}");
    assert!(dir.path().join("summary.json").exists());
}

/// A dam break against an interior solid block (solid masks, the solids' distance field,
/// particle push-out), and the shaken tank (horizontal scene acceleration): stages and
/// whole runs against the CPU.
#[test]
fn solids_and_shaking_match_the_cpu() {
    let src = format!(
        "{}\n[[solid]]\nshape = \"box\"\nmin = [0.9, 0.0]\nmax = [1.3, 0.4]\n",
        include_str!("../scenes/dam-break.toml")
    );
    let obstacle = Scene::from_toml_str(&src, "dam-break + obstacle")
        .unwrap()
        .with_cells_x(48)
        .unwrap();
    assert!(obstacle.solid_cells().contains(&true));
    for (sc, method, frames) in [
        (obstacle, Method::Flip, 12),
        (scene("shake", 32), Method::Apic, 3),
    ] {
        // a state where the front has reached the block
        let st = warm_state(&sc, method, frames);
        let Some(ctx) = context() else { return };
        let r = check_stages(&sc, method, &st, ctx, GpuSolver::Mgpcg).expect("check");
        let bad = r.failures();
        assert!(bad.is_empty(), "{}: {bad:?}", sc.name);
        let Some(ctx) = context() else { return };
        let mut cfg = SimConfig::from_scene(&sc);
        cfg.method = method;
        cfg.max_substeps = 4;
        let rc = check_runs(&sc, &cfg, 15, ctx, GpuSolver::Mgpcg).expect("runs");
        eprintln!("{}: {rc:?}", sc.name);
        assert!(
            rc.volume_pct < 1.0 && rc.energy_pct < 1.0,
            "{}: {rc:?}",
            sc.name
        );
    }
}

/// Stages that only queue their work (no wait per stage) give exactly the results of the
/// synchronous mode.
#[test]
fn asynchronous_stages_give_identical_results() {
    let sc = scene("tilted", 24);
    let mut cfg = SimConfig::from_scene(&sc);
    cfg.method = Method::Apic;
    cfg.max_substeps = 4;
    let mut runs = vec![];
    for sync in [true, false] {
        let Some(ctx) = context() else { return };
        let st = wavetank::sim::initial_state(&sc, cfg.method, cfg.seed);
        let mut gpu = GpuBackend::with_context(ctx, &st).unwrap();
        gpu.set_stage_sync(sync);
        let mut sim = Simulation::from_state_on(&sc, cfg.clone(), st, Some(Box::new(gpu))).unwrap();
        let f: Vec<_> = (0..8).map(|_| sim.step_frame().m).collect();
        runs.push((f, sim.state()));
    }
    assert_eq!(runs[0].0, runs[1].0);
    assert_eq!(runs[0].1, runs[1].1);
}

/// Solver for solver: the CPU's MGPCG and Jacobi-PCG run the GPU's algorithms, so from the
/// same state they need about the same iterations (f32 on the device, f64 on the host) and
/// give the same pressure to the tolerance.
#[test]
fn cpu_and_gpu_run_the_same_solvers() {
    use wavetank::cpu::pressure::PressureSolver;
    let sc = scene("dam-break", 48);
    let st = warm_state(&sc, Method::Flip, 3);
    let rho = sc.physics.density as f32;
    let dt = 0.004f32;
    for (cpu_solver, gpu_solver) in [
        (PressureSolver::Mgpcg, GpuSolver::Mgpcg),
        (PressureSolver::Jpcg, GpuSolver::Jpcg),
    ] {
        let params = PressureParams {
            solver: cpu_solver,
            tolerance: 1e-6,
            ..PressureParams::default()
        };
        let (sc_cpu, pc) = solve_from(&mut CpuBackend::new(&st, 2), rho, dt, &params);
        let Some(ctx) = context() else { return };
        let mut gpu = GpuBackend::with_context(ctx, &st).unwrap();
        gpu.set_solver(gpu_solver);
        let (sg, pg) = solve_from(&mut gpu, rho, dt, &params);
        let d = rel_diff(&pc, &pg);
        eprintln!("{cpu_solver}: cpu {sc_cpu:?}, gpu {sg:?}, max |Δp| / max p = {d:.2e}");
        assert!(sc_cpu.converged && sg.converged, "{cpu_solver}");
        let (a, b) = (sc_cpu.iterations as f64, sg.iterations as f64);
        assert!(
            (a - b).abs() <= 2.0 + 0.15 * a.max(b),
            "{cpu_solver}: cpu {a} vs gpu {b} iterations"
        );
        assert!(d < 1e-4, "{cpu_solver}: pressures differ by {d}");
    }
}

/// With timestamp queries (lavapipe has them) the stages are batched — one submit per
/// readback — and the `ms_<stage>` columns are device times; without them (the fallback:
/// a submit and a wait per stage, wall-clock stage times) every metric and the final state
/// are the same.
#[test]
fn timestamped_batched_stages_match_the_synchronous_fallback() {
    let sc = scene("dam-break", 32);
    let mut cfg = SimConfig::from_scene(&sc);
    cfg.method = Method::Flip;
    cfg.max_substeps = 4;
    let mut runs = vec![];
    for timestamps in [true, false] {
        let Some(ctx) = context() else { return };
        let has = ctx.timestamps;
        let st = wavetank::sim::initial_state(&sc, cfg.method, cfg.seed);
        let mut gpu = GpuBackend::with_context(ctx, &st).unwrap();
        if !timestamps {
            gpu.disable_timestamps();
        } else if !has {
            eprintln!("adapter without TIMESTAMP_QUERY: only the fallback is tested");
        }
        let on = gpu.timestamps();
        let counters = gpu.counters();
        let mut sim = Simulation::from_state_on(&sc, cfg.clone(), st, Some(Box::new(gpu))).unwrap();
        let c0 = counters.snapshot();
        let f: Vec<_> = (0..6).map(|_| sim.step_frame()).collect();
        let c1 = counters.snapshot();
        let (submits, readbacks) = (c1.2 - c0.2, c1.3 - c0.3);
        if on {
            // batched: every submit is a readback's
            assert_eq!(
                submits, readbacks,
                "batched stages submit only with readbacks"
            );
            for fr in &f[1..] {
                let s = &fr.stages.0;
                let ms = |st: wavetank::sim::Stage| s[st as usize];
                use wavetank::sim::Stage;
                assert!(ms(Stage::SolvePressure) > 0.0, "{s:?}");
                assert!(ms(Stage::BuildLevelSet) > 0.0, "{s:?}");
                assert!(ms(Stage::Measure) > 0.0, "{s:?}");
                assert_eq!(
                    ms(Stage::AdvectVelocity),
                    0.0,
                    "flip has no velocity advection"
                );
                assert!(
                    fr.stages.total() <= fr.step_ms * 1.05 + 1.0,
                    "{s:?} vs {}",
                    fr.step_ms
                );
            }
        } else {
            assert!(submits > readbacks, "a submit per stage");
        }
        runs.push((f.iter().map(|x| x.m).collect::<Vec<_>>(), sim.state()));
    }
    assert_eq!(runs[0].0, runs[1].0);
    assert_eq!(runs[0].1, runs[1].1);
}
