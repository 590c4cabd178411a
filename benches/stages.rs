//! Criterion benches: one whole frame per method on `tilted` at the paper's 128² grid with
//! one substep per frame (the seed's setting), and the pressure stage alone.
//! Run with `cargo bench`; numbers go in the README with the machine they came from.

use criterion::{criterion_group, criterion_main, Criterion};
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

fn pressure_stage(c: &mut Criterion) {
    let mut s = sim(Method::Flip, 1);
    c.bench_function("tilted_128_flip_ms_solve_pressure_per_frame", |b| {
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                let f = s.step_frame();
                total += std::time::Duration::from_secs_f64(
                    f.stages.0[wavetank::sim::Stage::SolvePressure as usize] / 1e3,
                );
            }
            total
        })
    });
}

criterion_group!(benches, frame_per_method, pressure_stage);
criterion_main!(benches);
