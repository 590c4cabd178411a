//! Criterion benches at the paper's settings (`tilted`, 128², 4 particles per cell, dt
//! 0.033 s, one substep per frame as the seed does):
//!
//! * `tilted_128_frame_1_substep/<method>`: one whole frame per method;
//! * `tilted_128_<method>_stage/<stage>`: each stage alone, for PIC and FLIP — the time the
//!   stage took inside real frames (`FrameMetrics::stages`, wall clock around the stage
//!   call), so a stage is measured on the state the pipeline gives it, not on a replayed
//!   copy. Stages below 0.05 ms a frame (forces, classification, …) are left out: their
//!   bench would need tens of thousands of frames.
//!
//! * `pressure_kernels_128/<kernel>`: the MICCG solve's kernels alone on `tilted`'s
//!   starting system at 128² (the liquid triangle `i + j < 96`, 4 465 unknowns): the MIC(0)
//!   factorisation, one preconditioner application (both substitutions) and one
//!   matrix-vector product.
//!
//! Run with `cargo bench --bench stages`; numbers go in the README with the machine they
//! came from.

use criterion::{criterion_group, criterion_main, Criterion};
use std::time::Duration;
use wavetank::cpu::pressure::Poisson;
use wavetank::cpu::vecops;
use wavetank::grid::{CellKind, Field2, GridSize, MacVel, Region};
use wavetank::sim::STAGES;
use wavetank::{Method, Scene, SimConfig, Simulation};

fn sim(method: Method, max_substeps: u32) -> Simulation {
    let scene = Scene::builtin("tilted").unwrap();
    let mut cfg = SimConfig::from_scene(&scene);
    cfg.method = method;
    cfg.max_substeps = max_substeps;
    let mut s = Simulation::new(&scene, cfg).unwrap();
    // get past the initial transient
    for _ in 0..20 {
        s.step_frame();
    }
    s
}

fn frame_per_method(c: &mut Criterion) {
    let mut g = c.benchmark_group("tilted_128_frame_1_substep");
    g.sample_size(20);
    for m in [Method::Pic, Method::Flip, Method::Apic, Method::Sl] {
        let mut s = sim(m, 1);
        g.bench_function(m.to_string(), |b| b.iter(|| s.step_frame()));
    }
    g.finish();
}

/// Median ms per frame of each stage over `frames` frames of `s`.
fn stage_medians(s: &mut Simulation, frames: usize) -> Vec<f64> {
    let per: Vec<[f64; STAGES.len()]> = (0..frames).map(|_| s.step_frame().stages.0).collect();
    (0..STAGES.len())
        .map(|k| {
            let mut v: Vec<f64> = per.iter().map(|f| f[k]).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect()
}

fn stage_per_method(c: &mut Criterion) {
    for m in [Method::Pic, Method::Flip] {
        let mut s = sim(m, 1);
        let medians = stage_medians(&mut s, 20);
        let mut g = c.benchmark_group(format!("tilted_128_{m}_stage"));
        g.sample_size(10)
            .warm_up_time(Duration::from_millis(100))
            .measurement_time(Duration::from_millis(500));
        for (k, name) in STAGES.iter().enumerate() {
            if medians[k] < 0.05 {
                continue;
            }
            g.bench_function(*name, |b| {
                b.iter_custom(|iters| {
                    let mut total = Duration::ZERO;
                    for _ in 0..iters {
                        let f = s.step_frame();
                        total += Duration::from_secs_f64(f.stages.0[k] / 1e3);
                    }
                    total
                })
            });
        }
        g.finish();
    }
}

/// `tilted`'s starting system at 128² (dx 0.02 m, dt 0.033 s, at rest): the box walls
/// solid, liquid where `i + j < 96` (the seed's cells).
fn tilted_system() -> Poisson {
    let n = 128;
    let g = GridSize {
        nx: n,
        ny: n,
        dx: 0.02,
    };
    let (mut kinds, mut phi) = (Field2::new(n, n, CellKind::Air), Field2::new(n, n, 1.0f32));
    for j in 0..n {
        for i in 0..n {
            if i == 0 || j == 0 || i == n - 1 || j == n - 1 {
                kinds.set(i, j, CellKind::Solid);
            } else if i + j < 3 * n / 4 {
                kinds.set(i, j, CellKind::Liquid);
                phi.set(i, j, -0.01);
            }
        }
    }
    let region = Region {
        i0: 1,
        i1: 97,
        j0: 1,
        j1: 97,
    };
    Poisson::assemble(&g, &kinds, &phi, &MacVel::zeros(&g), 0.033, 997.0, region)
}

fn pressure_kernels(c: &mut Criterion) {
    let sys = tilted_system();
    let pc = sys.mic0(0.97, 0.25);
    let mut mic = sys.mic_factors(&pc);
    let r: Vec<f64> = (0..pc.len())
        .map(|k| {
            if pc[k] != 0.0 {
                (k % 17) as f64 - 8.0
            } else {
                0.0
            }
        })
        .collect();
    let (mut z, sup) = (vec![0.0; r.len()], sys.support());
    let mut g = c.benchmark_group("pressure_kernels_128");
    g.bench_function("mic_factorise", |b| b.iter(|| sys.mic0(0.97, 0.25)));
    g.bench_function("mic_apply", |b| b.iter(|| mic.apply(&r, &mut z)));
    g.bench_function("matvec", |b| b.iter(|| sys.apply_on(&r, &mut z, &sup)));
    // the rest of a CG iteration: its two dot products, the update of p and r with max |r|,
    // and the new search direction
    let (mut p, mut t) = (r.clone(), r.clone());
    g.bench_function("dot", |b| b.iter(|| vecops::dot_on(&r, &z, &sup)));
    g.bench_function("cg_update", |b| {
        b.iter(|| vecops::cg_update_on(1e-9, &r, &z, &mut p, &mut t, &sup))
    });
    g.bench_function("xpby", |b| {
        b.iter(|| vecops::xpby_on(&r, 0.5, &mut p, &sup))
    });
    g.finish();
}

criterion_group!(
    benches,
    frame_per_method,
    stage_per_method,
    pressure_kernels
);
criterion_main!(benches);
