//! GPU against the CPU oracle (`wavetank check` and `tests/gpu_vs_cpu.rs`).
//!
//! * [`check_stages`]: the same state on both backends, then the stages of one substep in
//!   the simulation's order; after each stage every field is compared as
//!   `max |gpu − cpu| / max |cpu|` (pressure: relative to at least ρ·g·dx, APIC's C to at
//!   least max|u|/dx, so a free-fall state with p ≈ 0 and C ≈ 0 is not divided by ~0).
//!   Differences accumulate along the chain.
//! * [`check_runs`]: whole runs on both backends; the largest difference of volume and of
//!   grid energy over the frames, relative to the initial values.

use super::{GpuBackend, GpuContext, GpuError, GpuSolver};
use crate::backend::{Backend, MeasureParams};
use crate::cpu::pressure::{PressureParams, SolveStats};
use crate::cpu::transfer::G2p;
use crate::cpu::CpuBackend;
use crate::scene::{MethodName as Method, Scene};
use crate::sim::{FrameMetrics, SimConfig, Simulation, SubstepPlan};
use crate::state::State;

/// Tolerance of the stages before the pressure solve (f32 rounding of the same arithmetic).
pub const TOL_EXACT: f64 = 1e-4;
/// Tolerance after the solve (the solvers differ within their residual, 1e-6).
pub const TOL_SOLVE: f64 = 1e-3;
/// Tolerance of reseeded positions, relative to the domain (kept particles are copies and
/// added ones bit-identical: any difference is a bug).
pub const TOL_POS: f64 = 1e-6;
/// Tolerance of reseeded velocities and C (the same bilinear formulas in f32).
pub const TOL_VEL: f64 = 1e-4;

/// One compared field after one stage.
#[derive(Clone, Debug)]
pub struct Row {
    /// Stage just run.
    pub stage: String,
    /// Field compared.
    pub field: String,
    /// max |gpu − cpu| (field units; cells for kinds).
    pub max_abs: f64,
    /// `max_abs` relative to the field's scale.
    pub max_rel: f64,
    /// Tolerance on `max_rel`.
    pub tol: f64,
}

impl Row {
    /// Whether the row is within its tolerance.
    pub fn pass(&self) -> bool {
        self.max_rel <= self.tol
    }
}

/// Result of [`check_stages`].
#[derive(Clone, Debug)]
pub struct StageCheck {
    /// Every (stage, field) comparison.
    pub rows: Vec<Row>,
    /// The CPU's MICCG solve.
    pub cpu_solve: SolveStats,
    /// The GPU's solve.
    pub gpu_solve: SolveStats,
}

impl StageCheck {
    /// The worst row of each stage, in order, among the fields the stage changed (a
    /// difference carried unchanged from an earlier stage is not shown again).
    pub fn worst_per_stage(&self) -> Vec<Row> {
        let mut out: Vec<Row> = vec![];
        let mut last: Vec<(String, f64)> = vec![];
        for r in &self.rows {
            let carried = last.iter().any(|(f, a)| *f == r.field && *a == r.max_abs);
            last.retain(|(f, _)| *f != r.field);
            last.push((r.field.clone(), r.max_abs));
            if carried && r.pass() {
                if !out.iter().any(|o| o.stage == r.stage) {
                    let mut z = r.clone();
                    z.field = "(no new difference)".into();
                    z.max_abs = 0.0;
                    z.max_rel = 0.0;
                    out.push(z);
                }
                continue;
            }
            match out.iter_mut().find(|o| o.stage == r.stage) {
                Some(o) if o.field == "(no new difference)" => *o = r.clone(),
                Some(o) if r.max_rel / r.tol > o.max_rel / o.tol => *o = r.clone(),
                Some(_) => {}
                None => out.push(r.clone()),
            }
        }
        out
    }
    /// Rows over their tolerance.
    pub fn failures(&self) -> Vec<&Row> {
        self.rows.iter().filter(|r| !r.pass()).collect()
    }
}

fn rel(cpu: &[f32], gpu: &[f32], floor: f64) -> (f64, f64) {
    let mut m = 0.0f64;
    let mut d = 0.0f64;
    for (a, b) in cpu.iter().zip(gpu) {
        m = m.max(a.abs() as f64);
        d = d.max((*a as f64 - *b as f64).abs());
    }
    if cpu.len() != gpu.len() {
        d = f64::INFINITY;
    }
    (d, d / m.max(floor))
}

/// max |u|, |v| over the faces.
fn grid_speed(st: &State) -> f32 {
    st.vel
        .u
        .data
        .iter()
        .chain(&st.vel.v.data)
        .fold(0.0f32, |m, x| m.max(x.abs()))
}

struct Rows {
    rows: Vec<Row>,
    p_floor: f64,
}

impl Rows {
    fn push(&mut self, stage: &str, field: &str, abs: f64, rel: f64, tol: f64) {
        self.rows.push(Row {
            stage: stage.into(),
            field: field.into(),
            max_abs: abs,
            max_rel: rel,
            tol,
        });
    }
    fn field(&mut self, stage: &str, what: &str, c: &[f32], g: &[f32], floor: f64, tol: f64) {
        let (a, r) = rel(c, g, floor);
        self.push(stage, what, a, r, tol);
    }
    /// The particle arrays after a stage that should reproduce the CPU's particles (count,
    /// order): positions to `TOL_POS` of the domain, velocities to `TOL_VEL` of their
    /// largest, C to `TOL_VEL` of the gradient scale.
    fn particles(&mut self, stage: &str, c: &State, g: &State) {
        let (cp, gp) = (&c.particles, &g.particles);
        let domain = c.grid.width().max(c.grid.height()) as f64;
        for (name, a, b) in [("x", &cp.x, &gp.x), ("y", &cp.y, &gp.y)] {
            let (d, _) = rel(a, b, 1.0);
            self.push(stage, name, d, d / domain, TOL_POS);
        }
        self.field(stage, "vx", &cp.vx, &gp.vx, 1e-3, TOL_VEL);
        self.field(stage, "vy", &cp.vy, &gp.vy, 1e-3, TOL_VEL);
        let c_floor = (grid_speed(c).max(1e-3) / c.grid.dx) as f64;
        for k in 0..4 {
            self.field(
                stage,
                &format!("c{k}"),
                &cp.c[k],
                &gp.c[k],
                c_floor,
                TOL_VEL,
            );
        }
        let n = (cp.len() as f64 - gp.len() as f64).abs();
        self.push(stage, "particles (count)", n, n, 0.5);
    }
    fn state(&mut self, stage: &str, c: &State, g: &State, tol: f64) {
        let pf = self.p_floor;
        self.field(stage, "u", &c.vel.u.data, &g.vel.u.data, 1e-3, tol);
        self.field(stage, "v", &c.vel.v.data, &g.vel.v.data, 1e-3, tol);
        self.field(stage, "phi", &c.phi.data, &g.phi.data, 1e-3, tol);
        self.field(stage, "p", &c.pressure.data, &g.pressure.data, pf, tol);
        let (cp, gp) = (&c.particles, &g.particles);
        self.field(stage, "x", &cp.x, &gp.x, 1e-3, tol);
        self.field(stage, "y", &cp.y, &gp.y, 1e-3, tol);
        self.field(stage, "vx", &cp.vx, &gp.vx, 1e-3, tol);
        self.field(stage, "vy", &cp.vy, &gp.vy, 1e-3, tol);
        // APIC's C (1/s) is measured against the gradient scale max|u|/dx: in a uniform
        // flow (a free-falling block) C ≈ 0 and its own max would inflate rounding
        let c_floor = (grid_speed(c).max(1e-3) / c.grid.dx) as f64;
        for k in 0..4 {
            self.field(stage, &format!("c{k}"), &cp.c[k], &gp.c[k], c_floor, tol);
        }
        let n = c
            .kinds
            .data
            .iter()
            .zip(&g.kinds.data)
            .filter(|(a, b)| a != b)
            .count() as f64;
        self.push(stage, "kinds (cells)", n, n, 0.5);
    }
}

/// A state `frames` CPU frames into `scene` (so velocities and pressure are not trivial).
pub fn warm_state(scene: &Scene, method: Method, frames: usize) -> State {
    let mut cfg = SimConfig::from_scene(scene);
    cfg.method = method;
    cfg.max_substeps = 2;
    match Simulation::new(scene, cfg) {
        Ok(mut sim) => {
            for _ in 0..frames {
                sim.step_frame();
            }
            sim.state()
        }
        Err(_) => crate::sim::initial_state(scene, method, scene.particles.seed),
    }
}

/// Runs one substep's stages on both backends from `st` and compares after each.
pub fn check_stages(
    scene: &Scene,
    method: Method,
    st: &State,
    ctx: GpuContext,
    solver: GpuSolver,
) -> Result<StageCheck, GpuError> {
    let mut cpu = CpuBackend::new(st, 2);
    let mut gpu = GpuBackend::with_context(ctx, st)?;
    gpu.set_solver(solver);
    // the method's level set, as a run has it
    let ls = crate::sim::level_set_for(method);
    cpu.set_level_set_params(ls);
    gpu.set_level_set_params(ls);
    let rho = scene.physics.density as f32;
    let mut rows = Rows {
        rows: vec![],
        p_floor: rho as f64 * 9.81 * st.grid.dx as f64,
    };
    let dt = 0.004f32;
    let layers = 4;
    let band = layers + 2;
    let fault = |g: &GpuBackend| g.fault().map(GpuError::Fault);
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
            if let Some(e) = fault(&gpu) {
                return Err(e);
            }
            rows.state($name, &cpu.download(), &gpu.download(), $tol);
        }};
    }
    stage!("build_level_set", TOL_EXACT, |b| b.build_level_set(band));
    stage!("classify_cells", TOL_EXACT, |b| b.classify_cells());
    if method == Method::Sl {
        stage!("advect_velocity", TOL_EXACT, |b| b.advect_velocity(dt));
    } else {
        stage!("particles_to_grid", TOL_EXACT, |b| b
            .particles_to_grid(method == Method::Apic));
        stage!("extrapolate_velocity", TOL_EXACT, |b| b
            .extrapolate_velocity(layers));
        if method == Method::Flip {
            stage!("save_old_velocity", TOL_EXACT, |b| b.save_old_velocity());
        }
    }
    let a = scene.acceleration_at(0.0);
    stage!("apply_forces", TOL_EXACT, |b| b
        .apply_forces([a[0] as f32, a[1] as f32], dt));
    // the volume controller, from a start 1 % above the level set's area and a non-zero
    // integral: target and integral as the CPU computes them (the device's area is an f32
    // tree sum, so the relative error x carries ~1e-6 of rounding against x ≈ −0.01)
    let mp = MeasureParams {
        rho: rho as f64,
        gravity: scene.physics.gravity,
        particle_mass: 1.0,
    };
    let area = cpu.measure(&mp).volume;
    let vc = crate::volume_control::VolumeControl::for_substep(
        1.01 * area,
        3.0,
        dt as f64,
        scene.time.dt,
    );
    let start = crate::volume_control::VolumeControlState {
        divergence: 0.0,
        integral: 2e-4,
    };
    cpu.set_volume_control_state(start);
    gpu.set_volume_control_state(start);
    cpu.control_volume(&vc, dt as f64);
    gpu.control_volume(&vc, dt as f64);
    if let Some(e) = fault(&gpu) {
        return Err(e);
    }
    let (c, g) = (cpu.volume_control_state(), gpu.volume_control_state());
    for (what, a, b) in [
        ("divergence", c.divergence, g.divergence),
        ("integral", c.integral, g.integral),
    ] {
        let abs = (a - b).abs();
        rows.push(
            "control_volume",
            what,
            abs,
            abs / a.abs().max(1e-12),
            TOL_SOLVE,
        );
    }
    let params = PressureParams {
        density_correction: 0.1,
        particles_per_cell: scene.particles.per_cell as f64,
        tolerance: 1e-6,
        ..PressureParams::default()
    };
    // a uniform target as the volume controller would set it
    let target = crate::volume_control::VolumeControlState {
        divergence: 0.02,
        integral: 0.0,
    };
    cpu.set_volume_control_state(target);
    gpu.set_volume_control_state(target);
    let cpu_solve = cpu.solve_pressure(dt, rho, &params);
    let gpu_solve = gpu.solve_pressure(dt, rho, &params);
    if let Some(e) = fault(&gpu) {
        return Err(e);
    }
    let tol_p = if matches!(solver, GpuSolver::Jacobi(_)) {
        f64::INFINITY
    } else {
        TOL_SOLVE
    };
    rows.state("solve_pressure", &cpu.download(), &gpu.download(), tol_p);
    stage!("project", tol_p, |b| b.project(dt, rho));
    stage!("extrapolate_velocity (2)", tol_p, |b| b
        .extrapolate_velocity(layers));
    let mode = match method {
        Method::Sl => None,
        Method::Pic => Some(G2p::Blend(0.0)),
        Method::Flip => Some(G2p::Blend(0.95)),
        Method::Apic => Some(G2p::Apic),
    };
    if let Some(m) = mode {
        stage!("grid_to_particles", tol_p, |b| b.grid_to_particles(m));
    }
    stage!("advect_particles", tol_p, |b| b.advect_particles(dt));
    let (ms, mg) = (cpu.max_speed(), gpu.max_speed());
    rows.field("max_speed", "value", &[ms], &[mg], 1e-3, tol_p);
    stage!("build_level_set (2)", tol_p, |b| b.build_level_set(band));
    stage!("classify_cells (2)", tol_p, |b| b.classify_cells());
    let maint = crate::cpu::maintain::MaintainParams {
        per_cell: scene.particles.per_cell as usize,
        target_count: st.particles.len(),
        seed: 7,
        ..Default::default()
    };
    // positions pushed out of walls and solids take a margin hashed from their bits
    // (0.01–0.05 dx), so a one-ulp difference in the pushed position (the device may fuse
    // a multiply-add) can move a particle by up to 0.04 dx: the maintenance stages are
    // compared to 0.05 dx (relative to the particles' extent, the scale `rel` divides by)
    let g = st.grid;
    let extent = {
        let p = &cpu.download().particles;
        let mx = p.x.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let my = p.y.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        mx.min(my).max(g.dx) as f64
    };
    let tol_push = tol_p.max(0.05 * g.dx as f64 / extent);
    if method != Method::Sl {
        stage!("separate_particles", tol_push, |b| b
            .separate_particles(&maint));
    }
    // reseeding from one state on both backends (the separation above may leave ulp-level
    // differences that would move a particle across a cell boundary): the CPU's state on
    // both, the level set and kinds rebuilt from it, then the particle arrays compared —
    // same count and order, positions to 1e-6 of the domain (the additions are
    // bit-identical), velocities and C to 1e-4
    let synced = cpu.download();
    cpu.upload(&synced);
    gpu.upload(&synced);
    stage!("reseed input (level set)", TOL_EXACT, |b| {
        b.build_level_set(band);
        b.classify_cells();
    });
    let ca = cpu.reseed_particles(&maint, 1);
    let ga = gpu.reseed_particles(&maint, 1);
    if let Some(e) = fault(&gpu) {
        return Err(e);
    }
    rows.particles("reseed_particles", &cpu.download(), &gpu.download());
    let dn =
        (ca.added as f64 - ga.added as f64).abs() + (ca.removed as f64 - ga.removed as f64).abs();
    rows.push("reseed_particles", "added + removed (count)", dn, dn, 0.5);
    let mp = MeasureParams {
        rho: scene.physics.density,
        gravity: scene.physics.gravity,
        particle_mass: 1e-3,
    };
    let (mc, mg) = (cpu.measure(&mp), gpu.measure(&mp));
    if let Some(e) = fault(&gpu) {
        return Err(e);
    }
    let tol_m = if tol_p.is_finite() { TOL_EXACT } else { tol_p };
    for (name, c, g) in [
        ("volume", mc.volume, mg.volume),
        ("kinetic_energy", mc.kinetic_energy, mg.kinetic_energy),
        ("potential_energy", mc.potential_energy, mg.potential_energy),
        ("particle_energy", mc.particle_energy, mg.particle_energy),
        ("mean_pressure", mc.mean_pressure, mg.mean_pressure),
        ("mean_speed", mc.mean_speed, mg.mean_speed),
        ("max_speed", mc.max_speed, mg.max_speed),
        ("front_x", mc.front_x, mg.front_x),
        ("surface_left", mc.surface_left, mg.surface_left),
        ("surface_right", mc.surface_right, mg.surface_right),
    ] {
        let scale = if name == "mean_pressure" {
            c.abs().max(rows.p_floor)
        } else {
            c.abs().max(1e-6)
        };
        rows.push("measure", name, (g - c).abs(), (g - c).abs() / scale, tol_m);
    }
    // the post-projection divergence is a residual-level quantity: compared in 1/s
    let d = (mg.max_divergence - mc.max_divergence).abs();
    rows.push("measure", "max_divergence (1/s)", d, d, 1e-2);
    for (name, c, g) in [
        ("liquid_cells", mc.liquid_cells, mg.liquid_cells),
        (
            "max_particles_per_cell",
            mc.max_particles_per_cell,
            mg.max_particles_per_cell,
        ),
    ] {
        let d = (c as f64 - g as f64).abs();
        rows.push("measure", name, d, d, 0.5);
    }
    Ok(StageCheck {
        rows: rows.rows,
        cpu_solve,
        gpu_solve,
    })
}

/// Result of [`check_runs`].
#[derive(Clone, Debug)]
pub struct RunCheck {
    /// Frames compared (after frame 0).
    pub frames: usize,
    /// max over frames of |volume gpu − cpu| / initial volume (%).
    pub volume_pct: f64,
    /// max over frames of |grid energy gpu − cpu| / initial grid energy (%).
    pub energy_pct: f64,
    /// Volume change at the last frame, CPU and GPU (%).
    pub final_volume_change: (f64, f64),
    /// The CPU's own spread: max over frames of |volume|, |energy| of the CPU run minus a
    /// CPU run with the other CPU solver (MICCG ↔ MGPCG, same tolerance), % of the initial.
    /// A splashing scene is chaotic: after a few dozen frames two runs that differ at
    /// rounding level drift apart by a few % at a given instant.
    pub cpu_spread_pct: (f64, f64),
}

impl RunCheck {
    /// Whether the GPU run stays within the tolerance: its volume and energy differ from the
    /// CPU's by at most `tol_pct` or twice the CPU's own spread, whichever is more, at every
    /// frame, and its volume change at the last frame is within `tol_pct` of the CPU's.
    pub fn passes(&self, tol_pct: f64) -> bool {
        let (sv, se) = self.cpu_spread_pct;
        self.volume_pct <= tol_pct.max(2.0 * sv)
            && self.energy_pct <= tol_pct.max(2.0 * se)
            && (self.final_volume_change.0 - self.final_volume_change.1).abs() <= tol_pct
    }
}

/// `frames` frames of `scene` from its initial state.
pub fn run_frames(
    scene: &Scene,
    cfg: SimConfig,
    frames: usize,
    gpu: Option<(GpuContext, GpuSolver)>,
) -> Result<Vec<FrameMetrics>, GpuError> {
    let st = crate::sim::initial_state(scene, cfg.method, cfg.seed);
    let backend: Option<Box<dyn Backend>> = match gpu {
        Some((ctx, solver)) => {
            let mut g = GpuBackend::with_context(ctx, &st)?;
            g.set_solver(solver);
            Some(Box::new(g))
        }
        None => None,
    };
    let mut sim = Simulation::from_state_on(scene, cfg, st, backend)
        .map_err(|e| GpuError::Fault(e.to_string()))?;
    let mut out = vec![sim.measure_now()];
    for _ in 0..frames {
        out.push(sim.step_frame());
        if let Some(f) = sim.fault() {
            return Err(GpuError::Fault(f));
        }
    }
    Ok(out)
}

/// Whole runs of `frames` frames on both backends, with the same substep plan: `cfg`'s,
/// else the GPU's default ([`SubstepPlan::Frame`]), which the CPU then runs too, so the
/// oracle takes the GPU's substeps.
pub fn check_runs(
    scene: &Scene,
    cfg: &SimConfig,
    frames: usize,
    ctx: GpuContext,
    solver: GpuSolver,
) -> Result<RunCheck, GpuError> {
    use crate::cpu::pressure::PressureSolver;
    let mut cfg = cfg.clone();
    cfg.plan = Some(cfg.plan.unwrap_or(SubstepPlan::Frame));
    let c = run_frames(scene, cfg.clone(), frames, None)?;
    let mut other = cfg.clone();
    other.pressure.solver = match cfg.pressure.solver {
        PressureSolver::Miccg => PressureSolver::Mgpcg,
        _ => PressureSolver::Miccg,
    };
    let c2 = run_frames(scene, other, frames, None)?;
    let g = run_frames(scene, cfg.clone(), frames, Some((ctx, solver)))?;
    let e = |f: &FrameMetrics| f.m.kinetic_energy + f.m.potential_energy;
    let (v0, e0) = (c[0].m.volume.max(1e-12), e(&c[0]).abs().max(1e-12));
    let apart = |x: &[FrameMetrics], y: &[FrameMetrics]| {
        x.iter().zip(y).fold((0.0f64, 0.0f64), |(v, en), (a, b)| {
            (
                v.max((a.m.volume - b.m.volume).abs() / v0),
                en.max((e(a) - e(b)).abs() / e0),
            )
        })
    };
    let (vmax, emax) = apart(&c, &g);
    let (sv, se) = apart(&c, &c2);
    Ok(RunCheck {
        frames,
        cpu_spread_pct: (100.0 * sv, 100.0 * se),
        volume_pct: 100.0 * vmax,
        energy_pct: 100.0 * emax,
        final_volume_change: (
            c.last().map_or(0.0, |f| f.volume_change_pct),
            g.last().map_or(0.0, |f| f.volume_change_pct),
        ),
    })
}
