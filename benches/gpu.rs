//! GPU step bench: ms per frame, dispatches, submits and readbacks per frame, bytes bound
//! per frame (Σ over dispatches of the bound buffers' sizes: an upper bound of the memory
//! traffic) and the implied GB/s, per method and grid size; `rd extra`: redistancing chunks
//! per frame recorded after a level-set check (each one more readback).
//!
//! `cargo bench --bench gpu` (sizes: `WAVETANK_BENCH_SIZES=128,256,512`, frames:
//! `WAVETANK_BENCH_FRAMES=5`, adapter: `WAVETANK_ADAPTER`, default hardware then lavapipe;
//! `WAVETANK_BENCH_FOLD_SPEED=0`: the substep plan's max speed read back on its own, as
//! before it rode along with the level set's and the measures' readbacks;
//! `WAVETANK_BENCH_PLAN=substep|frame`: the substep plan, default the GPU's, `frame`;
//! `WAVETANK_BENCH_TOLERANCE`: the pressure solve's relative residual, default the run
//! default 1e-6). `.ci/gpu-bench` is the prepared hardware run (512²–2048², 1e-5).
//! `redos`: frames run again per frame (the frame redo, or a deferred check that failed).
//! Never asserted on time.

use std::sync::atomic::Ordering;
use std::time::Instant;
use wavetank::gpu::{AdapterChoice, GpuBackend, GpuContext, GpuSolver};
use wavetank::{Method, Scene, SimConfig, Simulation};

fn context() -> Option<GpuContext> {
    if std::env::var_os(wavetank::gpu::context::ADAPTER_ENV).is_some() {
        return GpuContext::new(&AdapterChoice::resolve(None)).ok();
    }
    GpuContext::new(&AdapterChoice::Hardware)
        .or_else(|_| GpuContext::new(&AdapterChoice::Software))
        .ok()
}

fn main() {
    let sizes: Vec<usize> = std::env::var("WAVETANK_BENCH_SIZES")
        .unwrap_or_else(|_| "64,128".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let frames: usize = std::env::var("WAVETANK_BENCH_FRAMES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let fold = std::env::var("WAVETANK_BENCH_FOLD_SPEED").map_or(true, |v| v != "0");
    let tolerance: Option<f64> = std::env::var("WAVETANK_BENCH_TOLERANCE")
        .ok()
        .and_then(|s| s.parse().ok());
    let plan: Option<wavetank::sim::SubstepPlan> = std::env::var("WAVETANK_BENCH_PLAN")
        .ok()
        .and_then(|s| s.parse().ok());
    let Some(probe) = context() else {
        println!("gpu bench skipped: no wgpu adapter");
        return;
    };
    println!(
        "adapter: {} ({}); pressure tolerance {}",
        probe.adapter.name,
        probe.adapter.backend,
        tolerance.map_or("1e-6 (default)".to_string(), |t| format!("{t:e}"))
    );
    drop(probe);
    println!(
        "{:>6} {:>6} {:>8} {:>11} {:>10} {:>9} {:>10} {:>11} {:>7} {:>8} {:>6}",
        "grid",
        "method",
        "substeps",
        "ms/frame",
        "dispatch",
        "submits",
        "readbacks",
        "MB bound",
        "GB/s",
        "rd extra",
        "redos"
    );
    for &n in &sizes {
        for method in [Method::Flip, Method::Apic] {
            let Some(ctx) = context() else { return };
            let scene = Scene::builtin("dam-break")
                .unwrap()
                .with_cells_x(n)
                .unwrap();
            let mut cfg = SimConfig::from_scene(&scene);
            cfg.method = method;
            cfg.plan = plan;
            if let Some(t) = tolerance {
                cfg.pressure.tolerance = t;
            }
            let st = wavetank::sim::initial_state(&scene, method, cfg.seed);
            let mut gpu = match GpuBackend::with_context(ctx, &st) {
                Ok(g) => g,
                Err(e) => {
                    println!("{n:>6} {method:>6} skipped: {e}");
                    continue;
                }
            };
            gpu.set_solver(GpuSolver::Mgpcg);
            gpu.set_speed_folding(fold);
            let counters = gpu.counters();
            let mut sim = Simulation::from_state_on(&scene, cfg, st, Some(Box::new(gpu))).unwrap();
            sim.step_frame(); // warm-up
            let c0 = counters.snapshot();
            let x0 = counters.redistance_extra_chunks.load(Ordering::Relaxed);
            let t0 = Instant::now();
            let (mut subs, mut redos) = (0u32, 0u32);
            for _ in 0..frames {
                let f = sim.step_frame();
                subs += f.substeps;
                redos += f.redos;
            }
            let secs = t0.elapsed().as_secs_f64();
            let c1 = counters.snapshot();
            let x1 = counters.redistance_extra_chunks.load(Ordering::Relaxed);
            let f = frames as f64;
            let bytes = (c1.1 - c0.1) as f64 / f;
            println!(
                "{:>6} {:>6} {:>8.1} {:>11.2} {:>10.0} {:>9.0} {:>10.0} {:>11.1} {:>7.2} {:>8.1} {:>6.1}",
                format!("{n}²"),
                method.to_string(),
                subs as f64 / f,
                1e3 * secs / f,
                (c1.0 - c0.0) as f64 / f,
                (c1.2 - c0.2) as f64 / f,
                (c1.3 - c0.3) as f64 / f,
                bytes / 1e6,
                bytes / (secs / f) / 1e9,
                (x1 - x0) as f64 / f,
                redos as f64 / f
            );
            if let Some(e) = sim.fault() {
                println!("fault: {e}");
            }
        }
    }
}
