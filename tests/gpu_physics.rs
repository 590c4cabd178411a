//! The physics tests of `tests/physics.rs` on the GPU backend (lavapipe in CI), at
//! smaller grids: still water stays still with the hydrostatic pressure, the projection
//! leaves no divergence on any frame of a violent scene, for every method, 900 frames of
//! the paper's scenes hold volume and energy, and symmetric scenes stay symmetric as long
//! as they do on the CPU.

mod common;

use wavetank::gpu::{AdapterChoice, GpuBackend, GpuContext};
use wavetank::{FrameMetrics, Method, Scene, SimConfig, Simulation};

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

fn gpu_run(sc: &Scene, method: Method, frames: u64) -> Option<(Simulation, Vec<FrameMetrics>)> {
    let ctx = context()?;
    let mut cfg = SimConfig::from_scene(sc);
    cfg.method = method;
    cfg.max_substeps = 16;
    let st = wavetank::sim::initial_state(sc, method, cfg.seed);
    let gpu = GpuBackend::with_context(ctx, &st).expect("gpu backend");
    let mut sim = Simulation::from_state_on(sc, cfg, st, Some(Box::new(gpu))).unwrap();
    let mut out = vec![sim.measure_now()];
    for _ in 0..frames {
        out.push(sim.step_frame());
        assert_eq!(sim.fault(), None);
    }
    Some((sim, out))
}

/// The dam break's surge front against Martin & Moyce on the GPU, as
/// `dam_break_front_follows_martin_and_moyce` in `tests/physics.rs`, at 80 × 40 (dx
/// 0.04 m; lavapipe takes ~10 s a run, so flip only). Measured on lavapipe: flip leads by
/// 0.27 … 0.40 (CPU at 80 × 40: 0.27 … 0.40), pic 0.21 … 0.37.
#[test]
fn dam_break_front_follows_martin_and_moyce_on_the_gpu() {
    let sc = Scene::builtin("dam-break")
        .unwrap()
        .with_cells_x(80)
        .unwrap();
    let Some((_, f)) = gpu_run(&sc, Method::Flip, 24) else {
        return;
    };
    common::assert_front_follows_martin_and_moyce(&sc, &f, "gpu flip");
}

/// Still water stays still on the GPU at a frame length of 1e-8 s, as
/// `still_water_stays_still_at_tiny_frame_lengths` in `tests/physics.rs` (the volume
/// controller's 10 ms floor is shared code; measured 4.1e-4 m/s on lavapipe at 32²).
#[test]
fn still_water_stays_still_at_a_tiny_frame_length_on_the_gpu() {
    let mut sc = Scene::builtin("still").unwrap().with_cells_x(32).unwrap();
    sc.time.dt = 1e-8;
    let Some((sim, f)) = gpu_run(&sc, Method::Flip, 8) else {
        return;
    };
    let worst = f.iter().map(|x| x.m.max_speed).fold(0.0f64, f64::max);
    assert!(worst <= 1e-3 && worst.is_finite(), "max speed {worst} m/s");
    assert!(sim.failures().is_empty(), "{:?}", sim.failures());
}

/// `still` at 64 cells for 10 s, as `tests/physics.rs`: the fastest liquid cell moves
/// ≤ 5e-3 m/s, the bottom pressure is within 1 % of ρ·g·(h − dx/2), the volume within
/// 0.5 %. (At 32 cells FLIP reaches 1.2e-2 m/s on both backends alike.)
#[test]
fn still_water_stays_still_on_the_gpu() {
    let sc = Scene::builtin("still").unwrap().with_cells_x(64).unwrap();
    let frames = (10.0 / sc.time.dt).round() as u64;
    for m in [Method::Pic, Method::Flip] {
        let Some((sim, f)) = gpu_run(&sc, m, frames) else {
            return;
        };
        let last = f.last().unwrap();
        eprintln!(
            "{m}: max speed {:.2e} m/s, volume {:+.3} % after 10 s",
            last.m.max_speed, last.volume_change_pct
        );
        assert!(
            last.m.max_speed <= 5e-3,
            "{m}: max speed {}",
            last.m.max_speed
        );
        common::assert_bottom_pressure_hydrostatic(
            &sim.state(),
            sc.physics.density,
            1.28,
            &m.to_string(),
        );
        assert!(
            last.volume_change_pct.abs() < 0.5,
            "{m}: {}",
            last.volume_change_pct
        );
    }
}

/// After projection `max|∇·u|·dx / max|u| ≤ 1e-4` and the solve converged to 1e-6, on every
/// frame of a 40-cell dam break, for every method.
#[test]
fn projection_leaves_no_divergence_on_the_gpu() {
    let sc = Scene::builtin("dam-break")
        .unwrap()
        .with_cells_x(40)
        .unwrap();
    for m in [Method::Sl, Method::Pic, Method::Flip, Method::Apic] {
        let Some((_, f)) = gpu_run(&sc, m, 20) else {
            return;
        };
        let mut worst = 0.0f64;
        for fr in f.iter().skip(1) {
            let rel = fr.m.max_divergence * sc.dx() / fr.m.max_speed.max(1e-6);
            worst = worst.max(rel);
            assert!(
                rel <= 1e-4,
                "{m}: frame {} relative divergence {rel:e}",
                fr.step
            );
            assert!(
                fr.pressure_converged && fr.pressure_residual <= 1e-6,
                "{m}: frame {} residual {}",
                fr.step,
                fr.pressure_residual
            );
        }
        eprintln!("{m}: worst relative divergence {worst:.2e}");
    }
}

/// Resident memory (kB) of this process, from `/proc/self/status` (Linux).
fn rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// A long GPU run does not grow: 60 frames of `shake` at 32² after a 20-frame warm-up
/// add less than 60 MB. Regression guard for lavapipe's uniform inlining, which compiled and
/// kept a shader variant per distinct params value (6.4 MB per frame here, 384 MB over
/// these 60 frames; `docs/gpu.md`, "Memory on lavapipe").
#[test]
fn gpu_memory_stays_flat_over_a_long_run() {
    let Some(ctx) = context() else { return };
    if rss_kb().is_none() {
        eprintln!("skipping: no /proc/self/status on this system");
        return;
    }
    let sc = Scene::builtin("shake").unwrap().with_cells_x(32).unwrap();
    let mut cfg = SimConfig::from_scene(&sc);
    cfg.method = Method::Apic;
    let st = wavetank::sim::initial_state(&sc, cfg.method, cfg.seed);
    let gpu = GpuBackend::with_context(ctx, &st).expect("gpu backend");
    let mut sim = Simulation::from_state_on(&sc, cfg, st, Some(Box::new(gpu))).unwrap();
    for _ in 0..20 {
        sim.step_frame();
    }
    let before = rss_kb().unwrap();
    for _ in 0..60 {
        sim.step_frame();
        assert_eq!(sim.fault(), None);
    }
    let grown = rss_kb().unwrap().saturating_sub(before);
    assert!(
        grown < 60 * 1024,
        "resident memory grew by {} MB over 60 frames",
        grown / 1024
    );
}

/// 900 frames of the paper's `hat` (pic) and `block` (flip) at 32² on the GPU (its default
/// frame plan), as `tests/physics.rs` at 64²/128²: the volume ends within ±0.5 %, stays
/// within ±2 % on every frame (a cell is 8 cm here: a sheet drawn a cell thick is four
/// times the 128² one), and the energy per unit liquid area (and the particles') never
/// rises above 1.01× the start. Measured (lavapipe, session 30, the volume controller at
/// every substep on the device): hat/pic +0.00 % (−0.28 … +0.39 % on the way), block/flip
/// −0.08 % (−0.77 … +1.17 %; session 7, once per frame: −2.30 … +3.22 %).
#[test]
fn paper_scenes_hold_volume_and_energy_on_the_gpu() {
    for (name, method) in [("hat", Method::Pic), ("block", Method::Flip)] {
        let sc = Scene::builtin(name).unwrap().with_cells_x(32).unwrap();
        let Some((sim, f)) = gpu_run(&sc, method, 900) else {
            return;
        };
        assert!(sim.failures().is_empty(), "{name}: {:?}", sim.failures());
        let end = f.last().unwrap().volume_change_pct;
        let per_area = |x: &FrameMetrics| (x.m.kinetic_energy + x.m.potential_energy) / x.m.volume;
        let e0 = per_area(&f[0]);
        let emax = f.iter().map(per_area).fold(0.0, f64::max);
        let p0 = f[0].m.particle_energy;
        let pmax = f.iter().map(|x| x.m.particle_energy).fold(0.0, f64::max);
        let lo = f.iter().map(|x| x.volume_change_pct).fold(0.0, f64::min);
        let hi = f.iter().map(|x| x.volume_change_pct).fold(0.0, f64::max);
        eprintln!(
            "{name} {method}: volume end {end:+.2} % ({lo:+.2} … {hi:+.2} %), E_max/E0 per area {:.4}, particles {:.4}",
            emax / e0,
            pmax / p0
        );
        assert!(end.abs() <= 0.5, "{name} {method}: volume {end:+.2} %");
        assert!(
            lo >= -2.0 && hi <= 2.0,
            "{name} {method}: volume passed through {lo:+.2} … {hi:+.2} % (bound ±2 %)"
        );
        assert!(
            emax <= 1.01 * e0 && pmax <= 1.01 * p0,
            "{name} {method}: energy {:.4} / {:.4} of its start",
            emax / e0,
            pmax / p0
        );
    }
}

/// `block` and `still` at 64² stay mirror-symmetric through the fall on the GPU (10
/// frames: every liquid cell mirrored, phi within 2e-3 dx of its mirror; measured at most
/// 6.4e-4 dx, block/flip, whose impact on the floor starts a frame earlier here than on
/// the CPU), as on the CPU (`tests/physics.rs`,
/// `symmetric_scenes_stay_symmetric_through_the_fall`, 1e-3 dx there).
#[test]
fn symmetric_scenes_stay_symmetric_on_the_gpu() {
    for name in ["block", "still"] {
        let sc = Scene::builtin(name).unwrap().with_cells_x(64).unwrap();
        for method in [Method::Sl, Method::Flip] {
            let Some((sim, _)) = gpu_run(&sc, method, 10) else {
                return;
            };
            let st = sim.state();
            let (_, _, worst) = common::mirror_asymmetry(&st);
            eprintln!("{name} {method}: frame 10, phi asymmetry {worst:.2e} dx");
            common::assert_mirror_symmetric(&st, 0.0, 2e-3, &format!("{name} {method} (gpu)"));
        }
    }
}
