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
use wavetank::sim::SubstepPlan;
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
/// on four scenes × all methods, at 32, 64 and 128 cells.
#[test]
fn stages_match_the_cpu_on_small_scenes() {
    for (name, cells, method) in [
        ("dam-break", 32, Method::Flip),
        ("hat", 32, Method::Apic),
        ("block", 32, Method::Pic),
        ("tilted", 32, Method::Sl),
        ("dam-break", 64, Method::Apic),
        ("tilted", 64, Method::Flip),
        ("hat", 64, Method::Pic),
        ("block", 64, Method::Sl),
        ("dam-break", 128, Method::Flip),
        ("block", 128, Method::Apic),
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

/// 100 frames of `dam-break`, `tilted`, `hat` and `block` (32 cells, the frame plan on both
/// backends): the splashes make these runs chaotic, so after 30–50 frames two runs that
/// differ at rounding level drift apart by a few % of the initial energy at a given
/// instant — the CPU against itself with MGPCG instead of MICCG (both to 1e-6) as much as
/// the GPU against the CPU (measured at 32–64 cells: up to 5–9 % of E0 at some frame, both
/// ways). So the GPU is held to the CPU's own spread: at every frame its volume and energy
/// differ from the CPU's by at most twice what the solver swap moves them (or 1 % of the
/// initial value, if more), and at frame 100 the volumes agree within 1 %. A GPU stage
/// that were wrong would leave that envelope within a few frames (hat, which does not
/// splash, agrees to 0.01 %).
#[test]
fn hundred_frame_runs_stay_within_the_cpus_own_spread() {
    for (name, method) in [
        ("dam-break", Method::Flip),
        ("tilted", Method::Apic),
        ("hat", Method::Pic),
        ("block", Method::Sl),
    ] {
        let sc = scene(name, 32);
        let mut cfg = SimConfig::from_scene(&sc);
        cfg.method = method;
        let Some(ctx) = context() else { return };
        // the frame plan on both (check_runs' default), the CPU run twice (MICCG, MGPCG)
        let rc = check_runs(&sc, &cfg, 100, ctx, GpuSolver::Mgpcg).expect("runs");
        eprintln!(
            "{name} {method}: gpu vs cpu max volume {:.2} % energy {:.2} %; cpu miccg vs mgpcg {:.2} % / {:.2} %; volume change at frame 100 cpu {:+.3} % gpu {:+.3} %",
            rc.volume_pct,
            rc.energy_pct,
            rc.cpu_spread_pct.0,
            rc.cpu_spread_pct.1,
            rc.final_volume_change.0,
            rc.final_volume_change.1
        );
        assert!(rc.passes(1.0), "{name} {method}: {rc:?}");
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
        assert_eq!(x.reseeded, y.reseeded, "frame {}", x.step);
        assert_eq!(x.particles, y.particles, "frame {}", x.step);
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
        images: false,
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
    let summary = std::fs::read_to_string(dir.path().join("summary.json")).unwrap();
    assert!(
        summary.contains(
            "\"stopped_by\": \"device_fault: device lost (Unknown): injected by the test\""
        ),
        "the summary names the fault: {summary}"
    );
}

/// A dam break against an interior solid block (solid masks, the solids' distance field,
/// particle push-out), and the shaken tank (horizontal scene acceleration): stages and
/// whole runs against the CPU, the runs held to the CPU's own spread as in
/// `hundred_frame_runs_stay_within_the_cpus_own_spread` (the dam break through the block is
/// chaotic: with the level set's nearest-particle bound, session 29, the CPU moved its own
/// energy by 2.3 % of E0 within 15 frames when its solver was swapped, and the GPU was
/// 3.1 % from it).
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
        assert!(rc.passes(1.0), "{}: {rc:?}", sc.name);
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

/// A GPU frame `x` against the CPU's `y`: volume and grid energy within 1e-4 relative.
fn assert_frame_close(x: &wavetank::FrameMetrics, y: &wavetank::FrameMetrics, what: &str) {
    let e = |f: &wavetank::FrameMetrics| f.m.kinetic_energy + f.m.potential_energy;
    let dv = (x.m.volume - y.m.volume).abs() / y.m.volume;
    let de = (e(x) - e(y)).abs() / e(y);
    assert!(
        dv <= 1e-4 && de <= 1e-4,
        "{what}: frame {}: volume {dv:.2e}, energy {de:.2e}",
        x.step
    );
}

/// A simulation of `sc` on a GPU backend set up by `configure`, and the backend's work
/// counters (`None` when no adapter: the test skips).
fn gpu_simulation(
    sc: &Scene,
    cfg: &SimConfig,
    configure: impl FnOnce(&mut GpuBackend),
) -> Option<(Simulation, std::sync::Arc<wavetank::gpu::GpuCounters>)> {
    let ctx = context()?;
    let st = wavetank::sim::initial_state(sc, cfg.method, cfg.seed);
    let mut gpu = GpuBackend::with_context(ctx, &st).unwrap();
    configure(&mut gpu);
    let counters = gpu.counters();
    let sim = Simulation::from_state_on(sc, cfg.clone(), st, Some(Box::new(gpu))).unwrap();
    Some((sim, counters))
}

/// In a simulation the GPU's reseeding counts come back with the frame's measures: the
/// same metrics (reseed counts and particle counts included) as reading them at once, one
/// readback per frame fewer, on a `sideways` run that adds and removes particles.
#[test]
fn deferred_reseed_counts_match_immediate_ones() {
    let sc = scene("sideways", 32);
    let mut cfg = SimConfig::from_scene(&sc);
    cfg.method = Method::Flip;
    // the readbacks are counted: no frame plan reruns (whose host checks add readbacks)
    cfg.plan = Some(SubstepPlan::Substep);
    let frames = 30;
    let mut runs = vec![];
    for deferred in [true, false] {
        let Some((mut sim, counters)) =
            gpu_simulation(&sc, &cfg, |g| g.set_reseed_deferred(deferred))
        else {
            return;
        };
        let c0 = counters.snapshot().3;
        let f: Vec<_> = (0..frames).map(|_| sim.step_frame()).collect();
        assert!(sim.fault().is_none(), "{:?}", sim.fault());
        runs.push((f, counters.snapshot().3 - c0));
    }
    let (a, b) = (&runs[0].0, &runs[1].0);
    let added: usize = a.iter().map(|f| f.reseeded.added).sum();
    let removed: usize = a.iter().map(|f| f.reseeded.removed).sum();
    eprintln!(
        "reseeding added {added}, removed {removed}; readbacks deferred {} immediate {}",
        runs[0].1, runs[1].1
    );
    assert!(added > 0 && removed > 0, "the run should reseed");
    let mut n = a[0].particles as i64 - a[0].reseeded.added as i64 + a[0].reseeded.removed as i64;
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.m, y.m, "frame {}", x.step);
        assert_eq!(x.reseeded, y.reseeded, "frame {}", x.step);
        assert_eq!(x.particles, y.particles, "frame {}", x.step);
        n += x.reseeded.added as i64 - x.reseeded.removed as i64;
        assert_eq!(x.particles as i64, n, "frame {}: count bookkeeping", x.step);
    }
    assert_eq!(
        runs[1].1 - runs[0].1,
        frames as u64,
        "one readback per frame fewer"
    );
}

/// The max speed that plans each substep comes back with the level set's readback (the
/// substeps after the first and the frame's end) and with the measures' (the next frame's
/// first substep): the same metrics and final state as giving it a readback of its own,
/// and exactly `substeps + 1` readbacks per frame fewer — on a `sideways` run whose speed
/// changes the substep count from frame to frame.
#[test]
fn folded_max_speed_matches_its_own_readback() {
    let sc = scene("sideways", 32);
    let mut cfg = SimConfig::from_scene(&sc);
    cfg.method = Method::Apic;
    // the substep plan: its per-substep level-set check is what the speed rides along with
    cfg.plan = Some(SubstepPlan::Substep);
    let frames = 12;
    let mut runs = vec![];
    for fold in [true, false] {
        let Some((mut sim, counters)) = gpu_simulation(&sc, &cfg, |g| g.set_speed_folding(fold))
        else {
            return;
        };
        // the first frame's first plan has no measures before it (construction measures
        // the state, but the frame reads it after): count from the second frame on
        sim.step_frame();
        let c0 = counters.snapshot().3;
        let f: Vec<_> = (0..frames).map(|_| sim.step_frame()).collect();
        assert!(sim.fault().is_none(), "{:?}", sim.fault());
        runs.push((f, counters.snapshot().3 - c0, sim.state()));
    }
    let (a, b) = (&runs[0].0, &runs[1].0);
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.m, y.m, "frame {}", x.step);
        assert_eq!(x.substeps, y.substeps, "frame {}", x.step);
        assert_eq!(x.cfl, y.cfl, "frame {}", x.step);
    }
    assert_eq!(runs[0].2, runs[1].2, "final state");
    let substeps: Vec<u32> = a.iter().map(|f| f.substeps).collect();
    assert!(
        substeps.iter().max() > substeps.iter().min(),
        "the substep count should vary: {substeps:?}"
    );
    let saved: u64 = a.iter().map(|f| f.substeps as u64 + 1).sum();
    eprintln!(
        "readbacks over {frames} frames ({} substeps): folded {}, own {}",
        substeps.iter().sum::<u32>(),
        runs[0].1,
        runs[1].1
    );
    assert_eq!(
        runs[1].1 - runs[0].1,
        saved,
        "substeps + 1 readbacks per frame fewer"
    );
}

/// The frame redo on the GPU (`Fixes::redo_fast_frames`; its CPU test is in
/// `tests/stability.rs`): on `block` at 48² with CFL 2 the GPU redoes the frame the CPU
/// redoes, no frame exceeds the CFL bound, the volume and energy follow the CPU's within
/// 1e-4 (relative), and saving each frame's start on the device costs no readback (the
/// frames before the redo take the same readbacks with the redo on and off).
#[test]
fn a_redone_frame_matches_the_cpu_and_costs_no_readback() {
    let sc = scene("block", 48);
    let mut cfg = SimConfig::from_scene(&sc);
    cfg.method = Method::Flip;
    cfg.cfl = 2.0;
    // both backends plan before each substep, as the CPU does by default
    cfg.plan = Some(SubstepPlan::Substep);
    let bound = cfg.detector.cfl_factor * cfg.cfl;
    let frames = 10;
    let mut cpu = Simulation::new(&sc, cfg.clone()).unwrap();
    let c: Vec<_> = (0..frames).map(|_| cpu.step_frame()).collect();
    let k = c
        .iter()
        .position(|f| f.redos > 0)
        .expect("the CPU redoes a frame");
    let mut readbacks = vec![];
    for redo in [true, false] {
        let mut cfg = cfg.clone();
        cfg.fixes.redo_fast_frames = redo;
        let Some((mut sim, counters)) = gpu_simulation(&sc, &cfg, |_| {}) else {
            return;
        };
        let c0 = counters.snapshot().3;
        let g: Vec<_> = (0..k).map(|_| sim.step_frame()).collect();
        readbacks.push(counters.snapshot().3 - c0);
        if !redo {
            continue;
        }
        let g: Vec<_> = g
            .into_iter()
            .chain((k..frames).map(|_| sim.step_frame()))
            .collect();
        assert!(sim.fault().is_none(), "{:?}", sim.fault());
        for (x, y) in g.iter().zip(&c) {
            assert_eq!(
                (x.redos, x.substeps),
                (y.redos, y.substeps),
                "frame {}",
                x.step
            );
            assert!(x.cfl <= bound, "frame {}: CFL {} > {bound}", x.step, x.cfl);
            assert_frame_close(x, y, "redo");
        }
    }
    assert_eq!(
        readbacks[0], readbacks[1],
        "readbacks before the redo, on vs off"
    );
}

/// The frame plan (the GPU's default, `SubstepPlan::Frame`): after the first frame, a
/// frame is one submit and one readback (the measures', which bring the deferred checks:
/// the substeps' speeds, the level sets' fixed points, the solves' iterations and
/// residuals); its substeps, volume and energy follow the CPU running the same plan within
/// 1e-4; and a frame whose deferred check fails (here: every solve given a budget of one
/// iteration) is run again with host checks, to the same result.
#[test]
fn a_frame_plan_frame_is_one_submit_and_one_readback() {
    let sc = scene("dam-break", 48);
    let mut cfg = SimConfig::from_scene(&sc);
    cfg.method = Method::Flip;
    cfg.plan = Some(SubstepPlan::Frame);
    let frames = 10;
    let mut cpu = Simulation::new(&sc, cfg.clone()).unwrap();
    let c: Vec<_> = (0..frames).map(|_| cpu.step_frame()).collect();
    let compare = |g: &[wavetank::FrameMetrics], what: &str| {
        for (x, y) in g.iter().zip(&c) {
            assert_eq!(x.substeps, y.substeps, "{what}: frame {}", x.step);
            assert!(x.pressure_converged, "{what}: frame {}", x.step);
            assert_frame_close(x, y, what);
        }
    };
    let Some((mut sim, counters)) = gpu_simulation(&sc, &cfg, |_| {}) else {
        return;
    };
    let mut g = vec![sim.step_frame()];
    let mut per_frame = vec![];
    for _ in 1..frames {
        let c0 = counters.snapshot();
        let f = sim.step_frame();
        let c1 = counters.snapshot();
        per_frame.push((f.step, f.redos, c1.2 - c0.2, c1.3 - c0.3));
        g.push(f);
    }
    assert!(sim.fault().is_none(), "{:?}", sim.fault());
    eprintln!("frame, redos, submits, readbacks: {per_frame:?}");
    for &(step, redos, submits, readbacks) in &per_frame {
        if redos == 0 {
            assert_eq!((submits, readbacks), (1, 1), "frame {step}");
        }
    }
    assert!(
        per_frame.iter().filter(|x| x.1 == 0).count() >= frames - 3,
        "frames redone: {per_frame:?}"
    );
    compare(&g, "deferred checks");
    let Some((mut sim, _)) = gpu_simulation(&sc, &cfg, |gpu| gpu.set_solve_budget(Some(1))) else {
        return;
    };
    let g: Vec<_> = (0..frames).map(|_| sim.step_frame()).collect();
    assert!(sim.fault().is_none(), "{:?}", sim.fault());
    for f in &g {
        assert_eq!(f.redos, 1, "frame {}: rerun with host checks", f.step);
    }
    compare(&g, "budget of one iteration");
}

/// The device's multi-block prefix sum (reseeding's compaction and want offsets) equals a
/// host sum, from one element to more than 256 blocks of 4096 (the block totals' scan then
/// runs several totals per thread), as a 1024² grid's wants or 4M particles' flags need.
#[test]
fn device_prefix_sums_match_the_host() {
    let Some(ctx) = context() else { return };
    let sc = scene("tilted", 16);
    let st = wavetank::sim::initial_state(&sc, Method::Flip, 1);
    let gpu = GpuBackend::with_context(ctx, &st).unwrap();
    let mut r = 0x9e37_79b9u32;
    for n in [1usize, 17, 4095, 4096, 4097, 300_001, 4 * 1024 * 1024 + 3] {
        let data: Vec<u32> = (0..n)
            .map(|_| {
                r ^= r << 13;
                r ^= r >> 17;
                r ^= r << 5;
                r % 5
            })
            .collect();
        let got = gpu.prefix_sum_selftest(&data);
        let mut s = 0u32;
        for (k, (&d, &g)) in data.iter().zip(&got).enumerate() {
            s += d;
            assert_eq!(s, g, "n {n}: element {k}");
        }
        assert_eq!(got.len(), n);
    }
}

/// The device's reseeding jitter hash (64-bit splitmix on u32 pairs) and its integer
/// stratum division give the CPU's f32 bit for bit, for many keys and seeds.
#[test]
fn reseed_hash_and_division_are_bit_identical_on_the_device() {
    let Some(ctx) = context() else { return };
    let sc = scene("tilted", 16);
    let st = wavetank::sim::initial_state(&sc, Method::Flip, 1);
    let gpu = GpuBackend::with_context(ctx, &st).unwrap();
    let mut x = 0x1234_5678_9abc_def0u64;
    let mut next = move || {
        // splitmix64 (a different one from the one under test: plain increments)
        x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = x;
        z = (z ^ (z >> 33)).wrapping_mul(0xFF51_AFD7_ED55_8CCD);
        z ^ (z >> 29)
    };
    let n = 50_000;
    for seed in [0u64, 1, 7, u64::MAX, next(), next()] {
        let mut keys: Vec<u64> = (0..n).map(|_| next()).collect();
        // the keys reseeding uses: 2·key and 2·key + 1 of (frame, j, i, q)
        for (k, slot) in keys.iter_mut().take(4096).enumerate() {
            let (frame, j, i, q) = (
                k as u64 / 512,
                (k as u64 / 64) % 8,
                k as u64 % 64,
                k as u64 % 4,
            );
            let key = ((((frame << 20) ^ j) << 20 ^ i) << 8) ^ q;
            *slot = 2u64.wrapping_mul(key) + (k as u64 & 1);
        }
        keys[4096] = 0;
        keys[4097] = u64::MAX;
        let nums = vec![0.5f32; n];
        let (h, _) = gpu.reseed_selftest(seed, &keys, &nums, 1);
        for (k, (&key, &g)) in keys.iter().zip(&h).enumerate() {
            let c = wavetank::cpu::maintain::hash01(seed, key);
            assert_eq!(
                c.to_bits(),
                g.to_bits(),
                "seed {seed:#x} key {key:#x} ({k}): cpu {c} gpu {g}"
            );
        }
    }
    // (a + jitter) / s for the strata counts of 1..=100 particles per cell and beyond
    for s in [1u32, 2, 3, 4, 5, 6, 7, 9, 10, 13, 16, 255, 256] {
        let nums: Vec<f32> = (0..n)
            .map(|k| {
                let a = (k as u32 % s) as f32;
                let j = (next() >> 40) as f32 / (1u64 << 24) as f32;
                if k % 97 == 0 {
                    a
                } else {
                    a + j
                }
            })
            .collect();
        let keys = vec![0u64; n];
        let (_, q) = gpu.reseed_selftest(0, &keys, &nums, s);
        for (&t, &g) in nums.iter().zip(&q) {
            let c = t / s as f32;
            assert_eq!(c.to_bits(), g.to_bits(), "{t} / {s}: cpu {c} gpu {g}");
        }
    }
}

/// A `sideways` state made to need reseeding — crowded cells (extra particles piled into
/// deep and shallow cells) and sparse deep ones (particles taken out) — reseeded on both
/// backends from the same bins, level set and kinds: the same particles in the same order,
/// positions bit-identical, velocities (and APIC's C) to float rounding; with the budget
/// unlimited, ending mid-cell (one short of every want, and a single particle), and none.
#[test]
fn gpu_reseeding_reproduces_the_cpus_particles() {
    use wavetank::cpu::maintain::MaintainParams;
    for method in [Method::Pic, Method::Apic] {
        let sc = scene("sideways", 32);
        let mut st = wavetank::gpu::check::warm_state(&sc, method, 3);
        let g = st.grid;
        let dx = g.dx;
        // deep liquid cells (phi ≤ −2dx) in row-major order
        let deep: Vec<(usize, usize)> = (0..g.ny)
            .flat_map(|j| (0..g.nx).map(move |i| (i, j)))
            .filter(|&(i, j)| st.phi.at(i, j) <= -2.0 * dx)
            .collect();
        assert!(deep.len() > 20, "{method}: {} deep cells", deep.len());
        let emptied: Vec<(usize, usize)> = deep.iter().step_by(7).copied().collect();
        let thinned: Vec<(usize, usize)> = deep.iter().skip(3).step_by(11).copied().collect();
        let crowded: Vec<(usize, usize)> = deep.iter().skip(5).step_by(13).copied().collect();
        let p = st.particles.clone();
        let cell = |k: usize| ((p.x[k] / dx) as usize, (p.y[k] / dx) as usize);
        let mut seen = std::collections::HashMap::new();
        let keep: Vec<usize> = (0..p.len())
            .filter(|&k| {
                let c = cell(k);
                let n = seen.entry(c).or_insert(0usize);
                *n += 1;
                let taken = emptied.contains(&c) || (thinned.contains(&c) && *n > 1);
                !taken
            })
            .collect();
        let mut q = wavetank::state::Particles::default();
        let pick = |v: &Vec<f32>| -> Vec<f32> {
            if v.is_empty() {
                vec![]
            } else {
                keep.iter().map(|&k| v[k]).collect()
            }
        };
        q.x = pick(&p.x);
        q.y = pick(&p.y);
        q.vx = pick(&p.vx);
        q.vy = pick(&p.vy);
        for c in 0..4 {
            q.c[c] = pick(&p.c[c]);
        }
        // 9..=20 extra particles in each crowded cell, and 14 in one cell at the surface
        let mut extra = vec![];
        for (m, &(i, j)) in crowded.iter().enumerate() {
            extra.push((i, j, 9 + m % 12));
        }
        let surface = (0..g.ny)
            .flat_map(|j| (0..g.nx).map(move |i| (i, j)))
            .find(|&(i, j)| st.phi.at(i, j).abs() < 0.5 * dx)
            .expect("a surface cell");
        extra.push((surface.0, surface.1, 14));
        let mut r = 0x2545_f491u32;
        let mut rnd = move || {
            r ^= r << 13;
            r ^= r >> 17;
            r ^= r << 5;
            (r >> 8) as f32 / (1u32 << 24) as f32
        };
        for &(i, j, n) in &extra {
            for _ in 0..n {
                q.x.push((i as f32 + 0.05 + 0.9 * rnd()) * dx);
                q.y.push((j as f32 + 0.05 + 0.9 * rnd()) * dx);
                if !q.vx.is_empty() {
                    q.vx.push(rnd() - 0.5);
                    q.vy.push(rnd() - 0.5);
                }
                if !q.c[0].is_empty() {
                    for c in 0..4 {
                        q.c[c].push(rnd() - 0.5);
                    }
                }
            }
        }
        st.particles = q;
        let len = st.particles.len();
        let reseed = |target: usize| -> Option<_> {
            let ctx = context()?;
            let mut cpu = CpuBackend::new(&st, 2);
            let mut gpu = GpuBackend::with_context(ctx, &st).unwrap();
            for b in [&mut cpu as &mut dyn Backend, &mut gpu] {
                b.build_level_set(6);
                b.classify_cells();
            }
            let (c0, g0) = (cpu.download(), gpu.download());
            assert_eq!(c0.kinds, g0.kinds, "{method}: kinds before reseeding");
            let params = MaintainParams {
                per_cell: sc.particles.per_cell as usize,
                target_count: target,
                seed: 0xdead_beef_1234,
                ..Default::default()
            };
            let counters = gpu.counters();
            let r0 = counters.snapshot().3;
            let sc_ = cpu.reseed_particles(&params, 5);
            let sg = gpu.reseed_particles(&params, 5);
            let readbacks = counters.snapshot().3 - r0;
            assert!(gpu.fault().is_none(), "{:?}", gpu.fault());
            let (c, gg) = (cpu.download().particles, gpu.download().particles);
            Some((sc_, sg, c, gg, readbacks, c0, g0))
        };
        // the unlimited budget first: it tells what thinning removes and what the sparse
        // cells ask for
        let Some((all, ..)) = reseed(len + 100_000) else {
            return;
        };
        assert!(all.removed > 0 && all.added > 6, "{method}: {all:?}");
        let at = |budget: usize| len - all.removed + budget;
        for (what, target) in [
            ("unlimited", len + 100_000),
            ("all but one", at(all.added - 1)),
            ("one", at(1)),
            ("none", len - all.removed - 3),
        ] {
            let (sc_, sg, c, gg, readbacks, c0, g0) = reseed(target).unwrap();
            eprintln!("{method} {what}: cpu {sc_:?} gpu {sg:?}, {readbacks} readback(s)");
            assert_eq!(sc_, sg, "{method} {what}: stats");
            assert_eq!(c.len(), gg.len(), "{method} {what}: count");
            assert_eq!(readbacks, 1, "{method} {what}: one small readback");
            let mismatch = (0..c.len()).find(|&k| {
                c.x[k].to_bits() != gg.x[k].to_bits() || c.y[k].to_bits() != gg.y[k].to_bits()
            });
            if let Some(k) = mismatch {
                let dphi = c0
                    .phi
                    .data
                    .iter()
                    .zip(&g0.phi.data)
                    .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
                panic!(
                    "{method} {what}: position {k} of {}: cpu ({}, {}) gpu ({}, {}); phi before differs by {dphi}",
                    c.len(),
                    c.x[k],
                    c.y[k],
                    gg.x[k],
                    gg.y[k],
                );
            }
            let close = |a: &[f32], b: &[f32], name: &str| {
                assert_eq!(a.len(), b.len(), "{method} {what}: {name} length");
                let scale = a.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
                for (k, (x, y)) in a.iter().zip(b).enumerate() {
                    assert!(
                        (x - y).abs() <= 1e-5 * scale,
                        "{method} {what}: {name}[{k}] cpu {x} gpu {y}"
                    );
                }
            };
            close(&c.vx, &gg.vx, "vx");
            close(&c.vy, &gg.vy, "vy");
            for k in 0..4 {
                close(&c.c[k], &gg.c[k], &format!("c{k}"));
            }
        }
    }
}

/// A reseeding that changes nothing skips its re-sort on the device (indirect dispatches
/// of zero workgroups) and leaves the particles and bins exactly as they were.
#[test]
fn a_reseeding_that_changes_nothing_leaves_the_particles_alone() {
    use wavetank::cpu::maintain::MaintainParams;
    let Some(ctx) = context() else { return };
    let sc = scene("sideways", 32);
    let st = wavetank::gpu::check::warm_state(&sc, Method::Apic, 2);
    let mut gpu = GpuBackend::with_context(ctx, &st).unwrap();
    gpu.build_level_set(6);
    gpu.classify_cells();
    let (before, bins) = (gpu.download(), gpu.cell_counts());
    let params = MaintainParams {
        per_cell: 4,
        reseed_low: 0.0,
        reseed_high: 1000.0,
        target_count: st.particles.len(),
        ..Default::default()
    };
    let counters = gpu.counters();
    let d0 = counters.snapshot().0;
    assert_eq!(
        gpu.reseed_particles_deferred(&params, 3),
        None,
        "counts left on the device"
    );
    let dispatched = counters.snapshot().0 - d0;
    let stats = gpu.take_reseed_stats().expect("settled");
    assert_eq!((stats.added, stats.removed), (0, 0));
    assert!(gpu.fault().is_none(), "{:?}", gpu.fault());
    assert_eq!(gpu.download().particles, before.particles);
    assert_eq!(gpu.cell_counts(), bins);
    eprintln!("{dispatched} dispatches recorded (the re-sort's with zero workgroups)");
}

/// Reseeding at a large grid (many prefix-sum blocks for the keep flags and the wants)
/// against the CPU, from an initial state (`WAVETANK_RESEED_SCENE`, default `sideways`)
/// with some deep cells emptied and some crowded. Slow on lavapipe: `cargo test --release
/// --test gpu_vs_cpu large_grid_reseed -- --ignored` (`WAVETANK_RESEED_CELLS`, default 512).
/// Run on lavapipe: sideways 256², 512², 1024² (1.35M particles, 20 s) and still 1024²
/// (2.39M) and 1448² (4.79M particles, 2.1M cells, 43 s): the CPU's counts and positions.
#[test]
#[ignore]
fn large_grid_reseed_matches_the_cpu() {
    use wavetank::cpu::maintain::MaintainParams;
    let cells: usize = std::env::var("WAVETANK_RESEED_CELLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(512);
    let name = std::env::var("WAVETANK_RESEED_SCENE").unwrap_or_else(|_| "sideways".into());
    let Some(ctx) = context() else { return };
    let sc = scene(&name, cells);
    let mut st = wavetank::sim::initial_state(&sc, Method::Apic, 1);
    let g = st.grid;
    let dx = g.dx;
    let t = std::time::Instant::now();
    // cells at least 3 cells deep in the initial level set: emptied (hash % 5 == 0) or
    // crowded (hash % 7 == 0)
    let phi = {
        let mut c = CpuBackend::new(&st, 2);
        c.build_level_set(6);
        c.download().phi
    };
    let p = st.particles.clone();
    let key = |k: usize| {
        let (i, j) = ((p.x[k] / dx) as usize, (p.y[k] / dx) as usize);
        (phi.at(i, j) <= -3.0 * dx, i * 31 + j * 17)
    };
    let mut q = wavetank::state::Particles::default();
    for k in 0..p.len() {
        let (deep, h) = key(k);
        let copies = if !deep {
            1
        } else if h % 5 == 0 {
            0
        } else if h % 7 == 0 {
            4
        } else {
            1
        };
        for c in 0..copies {
            q.x.push(p.x[k] + c as f32 * 0.01 * dx);
            q.y.push(p.y[k]);
            q.vx.push(p.vx[k]);
            q.vy.push(p.vy[k]);
            for m in 0..4 {
                q.c[m].push(p.c[m][k]);
            }
        }
    }
    st.particles = q;
    let len = st.particles.len();
    let mut cpu = CpuBackend::new(&st, 2);
    let mut gpu = GpuBackend::with_context(ctx, &st).unwrap();
    for b in [&mut cpu as &mut dyn Backend, &mut gpu] {
        b.build_level_set(6);
        b.classify_cells();
    }
    assert_eq!(cpu.download().kinds, gpu.download().kinds);
    let params = MaintainParams {
        per_cell: 4,
        target_count: p.len(),
        seed: 99,
        ..Default::default()
    };
    let (a, b) = (
        cpu.reseed_particles(&params, 2),
        gpu.reseed_particles(&params, 2),
    );
    eprintln!(
        "{cells}²: {len} particles, cpu {a:?} gpu {b:?} ({:.1} s)",
        t.elapsed().as_secs_f64()
    );
    assert_eq!(a, b);
    assert!(a.added > 0 && a.removed > 0);
    let (c, d) = (cpu.download().particles, gpu.download().particles);
    assert_eq!(c.len(), d.len());
    assert_eq!(c.x, d.x, "x");
    assert_eq!(c.y, d.y, "y");
    let scale = c.vx.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
    for (x, y) in c.vx.iter().zip(&d.vx).chain(c.vy.iter().zip(&d.vy)) {
        assert!((x - y).abs() <= 1e-5 * scale, "velocity {x} vs {y}");
    }
}

/// A frame's first `control_volume` takes the liquid area its closing measure found
/// (phi not rebuilt since) instead of reducing the same fractions again: the controller's
/// state must be the one a fresh reduction gives, bit for bit, on both backends, and a
/// level set rebuilt after the particles moved must not reuse the old area.
#[test]
fn control_volume_after_a_measure_equals_a_fresh_reduction() {
    use wavetank::volume_control::{VolumeControl, VolumeControlState};
    let sc = Scene::builtin("block").unwrap().with_cells_x(48).unwrap();
    let st = warm_state(&sc, Method::Flip, 12);
    let mp = wavetank::backend::MeasureParams {
        rho: 997.0,
        gravity: sc.physics.gravity,
        particle_mass: 1.0,
    };
    let start = VolumeControlState {
        divergence: 0.0,
        integral: 1e-4,
    };
    let ctx = context();
    let make = |st: &wavetank::state::State, gpu: bool| -> Box<dyn Backend> {
        if gpu {
            Box::new(GpuBackend::with_context(ctx.clone().unwrap(), st).unwrap())
        } else {
            Box::new(CpuBackend::new(st, 2))
        }
    };
    // the controller's state from `start` after a level-set build (and no measure)
    let control = |b: &mut dyn Backend, vc: &VolumeControl| {
        b.build_level_set(6);
        b.classify_cells();
        b.set_volume_control_state(start);
        b.control_volume(vc, 0.004);
        b.volume_control_state()
    };
    let backends: &[bool] = if ctx.is_some() {
        &[false, true]
    } else {
        &[false]
    };
    for &gpu in backends {
        let what = if gpu { "gpu" } else { "cpu" };
        let mut b = make(&st, gpu);
        b.build_level_set(6);
        b.classify_cells();
        let area = b.measure(&mp).volume;
        let vc = VolumeControl::for_substep(1.002 * area, 3.0, 0.004, 0.033);
        b.set_volume_control_state(start);
        b.control_volume(&vc, 0.004);
        let reused = b.volume_control_state();
        let fresh = control(make(&st, gpu).as_mut(), &vc);
        assert_eq!(reused, fresh, "{what}: the measured area reused");
        assert!(
            reused.divergence > 0.0,
            "{what}: 0.2 % too little liquid expands"
        );
        // the particles move and the level set is rebuilt: a new area
        b.advect_particles(0.02);
        let moved = control(b.as_mut(), &vc);
        let fresh = control(make(&b.download(), gpu).as_mut(), &vc);
        eprintln!("{what}: reused {reused:?}, after moving {moved:?}");
        assert_eq!(moved, fresh, "{what}: after the particles moved");
        assert_ne!(moved, reused, "{what}: the area did not change");
    }
}
