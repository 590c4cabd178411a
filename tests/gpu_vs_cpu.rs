//! GPU against the CPU oracle, stage by stage: the same state goes to both backends, then
//! the stages of a substep run on both in the simulation's order and every field is compared
//! after each stage (max |gpu − cpu| relative to the field's max |cpu|).
//!
//! Needs a wgpu adapter (hardware, else lavapipe). Without one the tests print one line and
//! pass, unless `WAVETANK_REQUIRE_GPU=1` (set by `.ci/run`), where a missing adapter fails.

use wavetank::backend::Backend;
use wavetank::cpu::pressure::PressureParams;
use wavetank::cpu::transfer::G2p;
use wavetank::cpu::CpuBackend;
use wavetank::gpu::{AdapterChoice, GpuBackend, GpuContext};
use wavetank::state::State;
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

/// Relative max difference of two f32 slices (vs the max |cpu|, at least `floor`).
fn rel(cpu: &[f32], gpu: &[f32], floor: f32) -> (f32, f32) {
    assert_eq!(cpu.len(), gpu.len());
    let mut m = 0.0f32;
    let mut d = 0.0f32;
    for (a, b) in cpu.iter().zip(gpu) {
        m = m.max(a.abs());
        d = d.max((a - b).abs());
    }
    (d, d / m.max(floor))
}

struct Check {
    rows: Vec<(String, f32, f32, f32)>,
    /// Pressure scale (Pa) below which differences are measured against it: ρ·g·dx.
    p_floor: f32,
}

impl Check {
    fn field(&mut self, stage: &str, what: &str, c: &[f32], g: &[f32], floor: f32, tol: f32) {
        let (abs, r) = rel(c, g, floor);
        self.rows.push((format!("{stage}: {what}"), abs, r, tol));
    }
    fn state(&mut self, stage: &str, c: &State, g: &State, tol: f32) {
        self.field(stage, "u", &c.vel.u.data, &g.vel.u.data, 1e-3, tol);
        self.field(stage, "v", &c.vel.v.data, &g.vel.v.data, 1e-3, tol);
        self.field(stage, "phi", &c.phi.data, &g.phi.data, 1e-3, tol);
        self.field(
            stage,
            "p",
            &c.pressure.data,
            &g.pressure.data,
            self.p_floor,
            tol,
        );
        self.field(stage, "x", &c.particles.x, &g.particles.x, 1e-3, tol);
        self.field(stage, "y", &c.particles.y, &g.particles.y, 1e-3, tol);
        self.field(stage, "vx", &c.particles.vx, &g.particles.vx, 1e-3, tol);
        self.field(stage, "vy", &c.particles.vy, &g.particles.vy, 1e-3, tol);
        for k in 0..4 {
            self.field(
                stage,
                &format!("c{k}"),
                &c.particles.c[k],
                &g.particles.c[k],
                1e-3,
                tol,
            );
        }
        let kinds_differ = c
            .kinds
            .data
            .iter()
            .zip(&g.kinds.data)
            .filter(|(a, b)| a != b)
            .count();
        self.rows.push((
            format!("{stage}: kinds (cells differing)"),
            kinds_differ as f32,
            kinds_differ as f32,
            0.5,
        ));
    }
    fn finish(self, title: &str) {
        eprintln!("{title}");
        eprintln!(
            "{:<44} {:>11} {:>11} {:>8}",
            "stage: field", "max abs", "max rel", "tol"
        );
        let mut bad = vec![];
        for (name, a, r, tol) in &self.rows {
            let ok = *r <= *tol;
            eprintln!(
                "{name:<44} {a:>11.3e} {r:>11.3e} {tol:>8.0e} {}",
                if ok { "" } else { "FAIL" }
            );
            if !ok {
                bad.push(name.clone());
            }
        }
        assert!(bad.is_empty(), "{title}: over tolerance: {bad:?}");
    }
}

/// A state a few CPU frames into `scene` (so velocities and pressure are not trivial).
fn warm_state(scene: &Scene, method: Method, frames: usize) -> State {
    let mut cfg = SimConfig::from_scene(scene);
    cfg.method = method;
    cfg.threads = 2;
    cfg.max_substeps = 2;
    let mut sim = Simulation::new(scene, cfg).expect("sim");
    for _ in 0..frames {
        sim.step_frame();
    }
    sim.state()
}

fn cross_check(ctx: GpuContext, scene_name: &str, cells: usize, method: Method) {
    let scene = Scene::builtin(scene_name)
        .unwrap()
        .with_cells_x(cells)
        .unwrap();
    let st = warm_state(&scene, method, 3);
    let mut cpu = CpuBackend::new(&st, 2);
    let mut gpu = GpuBackend::with_context(ctx, &st).expect("gpu backend");
    let mut chk = Check {
        rows: vec![],
        p_floor: scene.physics.density as f32 * 9.81 * st.grid.dx,
    };
    let tol = 1e-4;
    let (dt, rho) = (0.004f32, scene.physics.density as f32);
    let layers = 4;
    let band = layers + 2;
    macro_rules! stage {
        ($name:expr, $tol:expr, |$b:ident| $body:expr) => {{
            {
                let $b = &mut cpu;
                $body;
            }
            {
                let $b = &mut gpu;
                $body;
            }
            assert_eq!(gpu.fault(), None, "GPU fault in {}", $name);
            chk.state($name, &cpu.download(), &gpu.download(), $tol);
        }};
    }
    stage!("build_level_set", tol, |b| b.build_level_set(band));
    stage!("classify_cells", tol, |b| b.classify_cells());
    if method == Method::Sl {
        stage!("advect_velocity", tol, |b| b.advect_velocity(dt));
    } else {
        stage!("particles_to_grid", tol, |b| b
            .particles_to_grid(method == Method::Apic));
        stage!("extrapolate_velocity", tol, |b| b
            .extrapolate_velocity(layers));
        if method == Method::Flip {
            stage!("save_old_velocity", tol, |b| b.save_old_velocity());
        }
    }
    let a = scene.acceleration_at(0.0);
    stage!("apply_forces", tol, |b| b
        .apply_forces([a[0] as f32, a[1] as f32], dt));
    let params = PressureParams {
        density_correction: 0.1,
        particles_per_cell: scene.particles.per_cell as f64,
        tolerance: 1e-6,
        ..PressureParams::default()
    };
    let sc = cpu.solve_pressure(dt, rho, &params);
    let sg = gpu.solve_pressure(dt, rho, &params);
    eprintln!("pressure: cpu {sc:?}\n          gpu {sg:?}");
    chk.state("solve_pressure", &cpu.download(), &gpu.download(), 1e-3);
    stage!("project", 1e-3, |b| b.project(dt, rho));
    stage!("extrapolate_velocity", 1e-3, |b| b
        .extrapolate_velocity(layers));
    let mode = match method {
        Method::Sl => None,
        Method::Pic => Some(G2p::Blend(0.0)),
        Method::Flip => Some(G2p::Blend(0.95)),
        Method::Apic => Some(G2p::Apic),
    };
    if let Some(m) = mode {
        stage!("grid_to_particles", 1e-3, |b| b.grid_to_particles(m));
    }
    stage!("advect_particles", 1e-3, |b| b.advect_particles(dt));
    let (ms, mg) = (cpu.max_speed(), gpu.max_speed());
    chk.field("max_speed", "value", &[ms], &[mg], 1e-3, 1e-3);
    stage!("build_level_set", tol, |b| b.build_level_set(band));
    stage!("classify_cells", tol, |b| b.classify_cells());
    let mp = wavetank::backend::MeasureParams {
        rho: scene.physics.density,
        gravity: scene.physics.gravity,
        particle_mass: 1e-3,
    };
    let (mc, mg) = (cpu.measure(&mp), gpu.measure(&mp));
    let mh = gpu.measure_on_host(&mp);
    let pairs = [
        ("volume", mc.volume, mg.volume, mh.volume),
        (
            "kinetic_energy",
            mc.kinetic_energy,
            mg.kinetic_energy,
            mh.kinetic_energy,
        ),
        (
            "potential_energy",
            mc.potential_energy,
            mg.potential_energy,
            mh.potential_energy,
        ),
        (
            "particle_energy",
            mc.particle_energy,
            mg.particle_energy,
            mh.particle_energy,
        ),
        (
            "mean_pressure",
            mc.mean_pressure,
            mg.mean_pressure,
            mh.mean_pressure,
        ),
        ("mean_speed", mc.mean_speed, mg.mean_speed, mh.mean_speed),
        ("max_speed", mc.max_speed, mg.max_speed, mh.max_speed),
        (
            "max_divergence",
            mc.max_divergence,
            mg.max_divergence,
            mh.max_divergence,
        ),
        ("front_x", mc.front_x, mg.front_x, mh.front_x),
        (
            "surface_left",
            mc.surface_left,
            mg.surface_left,
            mh.surface_left,
        ),
        (
            "surface_right",
            mc.surface_right,
            mg.surface_right,
            mh.surface_right,
        ),
    ];
    for (name, c, g, h) in pairs {
        // the divergence after projection is a residual-level quantity: compare in 1/s
        let scale = match name {
            "max_divergence" => 1.0,
            "mean_pressure" => c.abs().max(chk.p_floor as f64),
            _ => c.abs().max(1e-6),
        };
        chk.rows.push((
            format!("measure (device): {name}"),
            (g - c).abs() as f32,
            ((g - c).abs() / scale) as f32,
            if name == "max_divergence" { 1e-2 } else { 1e-4 },
        ));
        chk.rows.push((
            format!("measure (host): {name}"),
            (h - c).abs() as f32,
            ((h - c).abs() / scale) as f32,
            if name == "max_divergence" { 1e-2 } else { 1e-4 },
        ));
    }
    for (name, c, g) in [
        ("liquid_cells", mc.liquid_cells, mg.liquid_cells),
        (
            "max_particles_per_cell",
            mc.max_particles_per_cell,
            mg.max_particles_per_cell,
        ),
    ] {
        let d = (c as f32 - g as f32).abs();
        chk.rows
            .push((format!("measure (device): {name}"), d, d, 0.5));
    }
    chk.finish(&format!("{scene_name} {cells} {method}"));
}

#[test]
fn stages_match_the_cpu_on_small_scenes() {
    for (scene, cells, method) in [
        ("dam-break", 32, Method::Flip),
        ("hat", 32, Method::Apic),
        ("block", 32, Method::Pic),
        ("tilted", 32, Method::Sl),
        ("dam-break", 64, Method::Apic),
        ("tilted", 64, Method::Flip),
    ] {
        let Some(ctx) = context() else { return };
        cross_check(ctx, scene, cells, method);
    }
}

fn run_frames(
    scene: &Scene,
    method: Method,
    frames: usize,
    gpu: Option<GpuContext>,
) -> Vec<wavetank::FrameMetrics> {
    let mut cfg = SimConfig::from_scene(scene);
    cfg.method = method;
    cfg.threads = 2;
    cfg.max_substeps = 4;
    let st = wavetank::sim::initial_state(scene, method, cfg.seed);
    let backend: Option<Box<dyn Backend>> = gpu.map(|ctx| {
        Box::new(GpuBackend::with_context(ctx, &st).expect("gpu backend")) as Box<dyn Backend>
    });
    let mut sim = Simulation::from_state_on(scene, cfg, st, backend).expect("sim");
    let mut out = vec![sim.measure_now()];
    for _ in 0..frames {
        out.push(sim.step_frame());
        assert_eq!(sim.fault(), None);
    }
    out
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
        let scene = Scene::builtin(name).unwrap().with_cells_x(24).unwrap();
        let c = run_frames(&scene, method, 20, None);
        let g = run_frames(&scene, method, 20, Some(ctx));
        let e = |f: &wavetank::FrameMetrics| f.m.kinetic_energy + f.m.potential_energy;
        let (v0, e0) = (c[0].m.volume, e(&c[0]));
        let mut worst_v = 0.0f64;
        let mut worst_e = 0.0f64;
        for (a, b) in c.iter().zip(&g) {
            worst_v = worst_v.max((a.m.volume - b.m.volume).abs() / v0);
            worst_e = worst_e.max((e(a) - e(b)).abs() / e0);
        }
        eprintln!(
            "{name} {method}: max |volume gpu − cpu| {:.3} %, max |energy gpu − cpu| {:.3} % of the initial",
            100.0 * worst_v,
            100.0 * worst_e
        );
        assert!(worst_v < 0.01 && worst_e < 0.01, "{name} {method}");
    }
}

/// Two GPU runs with the same seed give identical metrics (no float atomics, fixed
/// reduction trees, a deterministic particle sort).
#[test]
fn gpu_runs_are_deterministic() {
    let Some(ctx) = context() else { return };
    let scene = Scene::builtin("dam-break")
        .unwrap()
        .with_cells_x(24)
        .unwrap();
    let a = run_frames(&scene, Method::Flip, 10, Some(ctx));
    let Some(ctx) = context() else { return };
    let b = run_frames(&scene, Method::Flip, 10, Some(ctx));
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.m, y.m, "frame {}", x.step);
        assert_eq!(x.pressure_iterations, y.pressure_iterations);
    }
}

/// Every GPU solver from the same assembled state: MGPCG and Jacobi-PCG reach the requested
/// residual and agree with the CPU's MICCG to it; `jacobi:N` reduces the residual with N.
#[test]
fn gpu_pressure_solvers_reach_the_tolerance_and_agree_with_miccg() {
    use wavetank::gpu::GpuSolver;
    let scene = Scene::builtin("dam-break")
        .unwrap()
        .with_cells_x(48)
        .unwrap();
    let st = warm_state(&scene, Method::Flip, 3);
    let rho = scene.physics.density as f32;
    let dt = 0.004f32;
    let params = PressureParams {
        tolerance: 1e-6,
        ..PressureParams::default()
    };
    let mut cpu = CpuBackend::new(&st, 2);
    cpu.build_level_set(6);
    cpu.classify_cells();
    cpu.apply_forces([0.0, -9.81], dt);
    let sc = cpu.solve_pressure(dt, rho, &params);
    let pc = cpu.download().pressure.data;
    let pmax = pc.iter().fold(0.0f32, |m, x| m.max(x.abs()));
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
        gpu.build_level_set(6);
        gpu.classify_cells();
        gpu.apply_forces([0.0, -9.81], dt);
        let sg = gpu.solve_pressure(dt, rho, &params);
        let pg = gpu.download().pressure.data;
        let (_, r) = rel(&pc, &pg, pmax);
        eprintln!("{solver:?}: {sg:?}, max |p − p_miccg| / max p = {r:.2e} (MICCG: {sc:?})");
        match solver {
            GpuSolver::Jacobi(_) => jacobi_res.push(sg.residual),
            _ => {
                assert!(sg.converged && sg.residual <= 1e-6, "{solver:?}: {sg:?}");
                assert!(r < 1e-4, "{solver:?} differs from MICCG by {r}");
            }
        }
    }
    assert!(
        jacobi_res[1] < jacobi_res[0],
        "jacobi residuals {jacobi_res:?}"
    );
}
