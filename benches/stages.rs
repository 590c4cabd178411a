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
//! Run with `cargo bench --bench stages`; numbers go in the README with the machine they
//! came from.

use criterion::{criterion_group, criterion_main, Criterion};
use std::time::Duration;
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

criterion_group!(benches, frame_per_method, stage_per_method);
criterion_main!(benches);
