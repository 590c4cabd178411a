//! Reductions: the pressure solve's device-side CG loop, and the frame's measures.
//!
//! The CG dot products and max norms are tree reductions on the device (`shaders/cg.wgsl`);
//! the maxima of `max_speed` and the post-projection divergence are exact `atomicMax`es on
//! the bits of non-negative floats (order independent). The CG iterations are gated
//! (`shaders/cg_gate.wgsl`): past convergence they dispatch no workgroups. The frame's
//! *measures* (volume from the level set with sub-cell fractions, energies, surface probes)
//! are device reductions too (`shaders/measure.wgsl`, `measure_p.wgsl`), read back once per
//! frame together with the control words (under the frame plan also the checks kept on
//! the device); [`measure_on_host`] is the CPU-formula reference they are tested against.

use super::buffers::{CTL_MAXBITS, CTL_RS_REMOVED};
use super::kernels::{Kernel, Params};
use super::{Bound, GpuBackend, GpuSolver, MgLevel};
use crate::backend::{Backend, MeasureParams, Measures};
use crate::cpu::measure;
use crate::cpu::pressure::{PressureParams, SolveStats};
use crate::volume_control::VolumeControl;
use wgpu::util::DeviceExt;

/// Scalars the host reads from the CG (indices into the `SCAL` buffer of cg.wgsl).
const S_STATE: usize = 6;
const S_ITER: usize = 7;
const S_BNORM: usize = 4;
const S_RNORM: usize = 5;
const S_UNKNOWNS: usize = 8;
const S_ZERO: usize = 9;

/// Damping of the multigrid's Jacobi smoother.
pub const MG_OMEGA: f32 = 2.0 / 3.0;
/// Smoothing sweeps before and after the coarse correction.
pub const MG_SWEEPS: usize = 2;
/// Jacobi sweeps on the coarsest level (at most 4 cells along one axis).
pub const MG_COARSE_SWEEPS: usize = 16;
/// MGPCG iterations per submit after the first (`MG_BATCH / 2`) and the cap of the first
/// (`8 · MG_BATCH`), which follows the previous solve's count.
pub const MG_BATCH: usize = 8;

type Item<'a> = (&'a Kernel, &'a Bound, (u32, u32));

/// Bind groups of one V-cycle, in order, plus the per-solve coarsening.
struct VCycle {
    setup: Vec<(usize, Bound, (u32, u32))>,
    cycle: Vec<(usize, Bound, (u32, u32))>,
}

/// Kernel codes of the V-cycle lists.
const K_COARSEN: usize = 0;
const K_OPERATOR: usize = 1;
const K_FIRST: usize = 2;
const K_SWEEP: usize = 3;
const K_RESTRICT: usize = 4;
/// `jacobi_fused`: the two pre-smoothing sweeps from zero (`mode` 0), or the prolongation
/// with the first post-smoothing sweep (`mode` 1).
const K_FUSED: usize = 5;
const K_COARSE: usize = 6;
/// Largest coarsest level solved in one workgroup (`COARSE_MAX` in mg.wgsl).
const COARSE_MAX: usize = 1024;

fn mg_kernel(be: &GpuBackend, code: usize) -> &Kernel {
    match code {
        K_COARSEN => &be.k.mg_coarsen,
        K_OPERATOR => &be.k.mg_operator,
        K_FIRST => &be.k.mg_smooth_zero,
        K_SWEEP => &be.k.mg_smooth,
        K_RESTRICT => &be.k.mg_restrict,
        K_FUSED => &be.k.mg_fused,
        _ => &be.k.mg_coarse,
    }
}

fn groups8(nx: usize, ny: usize) -> (u32, u32) {
    ((nx as u32).div_ceil(8), (ny as u32).div_ceil(8))
}

/// The V-cycle z = M⁻¹ r with r in `cg_r` and z written to `cg_t` (shaders/mg.wgsl).
fn vcycle(be: &GpuBackend) -> Option<VCycle> {
    let lv = &be.mg;
    let [d0, d1, d2] = &be.spare;
    let mut p = be.params();
    p.f0 = MG_OMEGA;
    let mut setup = vec![];
    let mut cycle = vec![];
    let bind =
        |code: usize, p: Params, bufs: [&wgpu::Buffer; 7]| be.bind(mg_kernel(be, code), p, &bufs);
    let dims = |p: &mut Params, l: &MgLevel| {
        p.nx = l.nx as u32;
        p.ny = l.ny as u32;
    };
    for w in lv.windows(2) {
        let (f, c) = (&w[0], &w[1]);
        let mut q = p;
        dims(&mut q, c);
        q.u0 = f.nx as u32;
        q.u1 = f.ny as u32;
        let g = groups8(c.nx, c.ny);
        setup.push((
            K_COARSEN,
            bind(K_COARSEN, q, [&f.sys, &f.b, &f.x, d0, &f.kind, &c.kind, d1])?,
            g,
        ));
        setup.push((
            K_OPERATOR,
            bind(
                K_OPERATOR,
                q,
                [&f.sys, &f.b, &f.x, d0, &f.kind, &c.kind, &c.sys],
            )?,
            g,
        ));
    }
    let last = lv.len() - 1;
    // down: smooth, restrict
    for l in 0..last {
        let (f, c) = (&lv[l], &lv[l + 1]);
        let mut q = p;
        dims(&mut q, f);
        let g = groups8(f.nx, f.ny);
        // the two pre-smoothing sweeps from zero, fused (jacobi_first + jacobi_sweep)
        q.mode = 0;
        cycle.push((
            K_FUSED,
            bind(K_FUSED, q, [&f.sys, &f.b, &f.b, &f.x, &f.kind, d1, d2])?,
            g,
        ));
        let mut r = p;
        dims(&mut r, c);
        r.u0 = f.nx as u32;
        r.u1 = f.ny as u32;
        cycle.push((
            K_RESTRICT,
            bind(K_RESTRICT, r, [&f.sys, &f.b, &f.x, &c.b, &f.kind, d1, d2])?,
            groups8(c.nx, c.ny),
        ));
    }
    // coarsest: damped Jacobi sweeps from zero, ending in x — in one single-workgroup
    // dispatch when the level fits workgroup memory, else one dispatch per sweep
    {
        let c = &lv[last];
        let mut q = p;
        dims(&mut q, c);
        let g = groups8(c.nx, c.ny);
        let n = if last == 0 {
            MG_SWEEPS
        } else {
            MG_COARSE_SWEEPS
        };
        // the first sweep, then an odd number more so the last lands in x
        let extra = if n % 2 == 0 { n - 1 } else { n };
        if c.nx * c.ny <= COARSE_MAX {
            q.u2 = (1 + extra) as u32;
            cycle.push((
                K_COARSE,
                bind(K_COARSE, q, [&c.sys, &c.b, &c.b, &c.x, &c.kind, d1, d2])?,
                (1, 1),
            ));
        } else {
            cycle.push((
                K_FIRST,
                bind(K_FIRST, q, [&c.sys, &c.b, &c.b, &c.xt, &c.kind, d1, d2])?,
                g,
            ));
            let to_x = bind(K_SWEEP, q, [&c.sys, &c.b, &c.xt, &c.x, &c.kind, d1, d2])?;
            let to_xt = bind(K_SWEEP, q, [&c.sys, &c.b, &c.x, &c.xt, &c.kind, d1, d2])?;
            for s in 0..extra {
                let bg = if s % 2 == 0 { &to_x } else { &to_xt };
                cycle.push((K_SWEEP, bg.clone(), g));
            }
        }
    }
    // up: prolong-add fused with the first post-smoothing sweep (x + P x_c → xt), then
    // the second sweep (xt → x)
    for l in (0..last).rev() {
        let (f, c) = (&lv[l], &lv[l + 1]);
        let mut q = p;
        dims(&mut q, f);
        q.u0 = c.nx as u32;
        q.mode = 1;
        let g = groups8(f.nx, f.ny);
        cycle.push((
            K_FUSED,
            bind(
                K_FUSED,
                q,
                // the coarse x in the kinds' slot (see mg.wgsl x_fused)
                [&f.sys, &f.b, &f.x, &f.xt, &c.x, d1, d2],
            )?,
            g,
        ));
        let mut q = p;
        dims(&mut q, f);
        cycle.push((
            K_SWEEP,
            bind(K_SWEEP, q, [&f.sys, &f.b, &f.xt, &f.x, &f.kind, d1, d2])?,
            g,
        ));
    }
    Some(VCycle { setup, cycle })
}

fn items<'a>(be: &'a GpuBackend, list: &'a [(usize, Bound, (u32, u32))]) -> Vec<Item<'a>> {
    list.iter()
        .map(|(c, bg, g)| (mg_kernel(be, *c), bg, *g))
        .collect()
}

/// Assembles the ghost-fluid system and solves it on the device with the backend's
/// [`GpuSolver`]: MGPCG, Jacobi-PCG, or N plain Jacobi sweeps.
pub fn solve_pressure(
    be: &mut GpuBackend,
    dt: f32,
    rho: f32,
    params: &PressureParams,
) -> SolveStats {
    if be.faulted() {
        return SolveStats::default();
    }
    let g = be.grid;
    let dx = g.dx;
    let mut enc = be.encoder();
    let mut p = be.params();
    p.dt = dt;
    p.f0 = -(rho * dx / dt);
    p.f1 = params.density_correction as f32;
    p.f2 = params.particles_per_cell as f32;
    p.f3 = rho * dx * dx / dt;
    let b = &be.b;
    be.run(
        &mut enc,
        &be.k.assemble,
        p,
        &[
            &b.kinds,
            &b.phi,
            &b.u,
            &b.v,
            &b.start,
            &b.sys,
            &b.div_target,
        ],
        be.grid_groups(),
    );
    let mut q = be.params();
    q.f0 = params.tolerance as f32;
    q.u1 = b.partials;
    q.u2 = params.max_iterations as u32;
    let cg = be.cell_groups();
    let warm = [
        &b.sys,
        &b.cg_x,
        &b.cg_r,
        &b.cg_s,
        &b.pressure,
        &b.part,
        &b.scal,
    ];
    let vecs = [&b.sys, &b.cg_x, &b.cg_r, &b.cg_s, &b.cg_t, &b.part, &b.scal];
    be.run(&mut enc, &be.k.cg_warm, q, &warm, cg);
    let Some(bg) = be.bind(&be.k.cg_matvec, q, &vecs) else {
        return SolveStats::default();
    };
    let k = &be.k;
    let solver = be.solver;
    let mut sweeps_done = 0usize;
    let mut scal = vec![];
    match solver {
        GpuSolver::Jacobi(n) => {
            let one = [(&k.cg_jacobi, &bg, cg), (&k.cg_copy_sx, &bg, cg)];
            let list: Vec<Item> = (0..n).flat_map(|_| one.iter().copied()).collect();
            be.record(&mut enc, &list);
            be.record(
                &mut enc,
                &[(&k.cg_residual, &bg, cg), (&k.cg_finish0, &bg, (1, 1))],
            );
            be.submit(enc);
            sweeps_done = n;
        }
        GpuSolver::Jpcg => {
            be.record(
                &mut enc,
                &[
                    (&k.cg_residual, &bg, cg),
                    (&k.cg_finish0, &bg, (1, 1)),
                    (&k.cg_first_dir, &bg, cg),
                ],
            );
            be.submit(enc);
            let one = [
                (&k.cg_matvec, &bg, cg),
                (&k.cg_finish_alpha, &bg, (1, 1)),
                (&k.cg_update, &bg, cg),
                (&k.cg_finish_beta, &bg, (1, 1)),
                (&k.cg_update_dir, &bg, cg),
            ];
            scal = iterate(
                be,
                &one,
                (8, super::CG_BATCH * 4),
                super::CG_BATCH / 2,
                params.max_iterations,
            );
        }
        GpuSolver::Mgpcg => {
            let Some(vc) = vcycle(be) else {
                return SolveStats::default();
            };
            let setup = items(be, &vc.setup);
            let cyc = items(be, &vc.cycle);
            let mut first: Vec<Item> =
                vec![(&k.cg_residual, &bg, cg), (&k.cg_finish0, &bg, (1, 1))];
            first.extend(setup.iter().copied());
            first.extend(cyc.iter().copied());
            first.extend([
                (&k.cg_dot_rz, &bg, cg),
                (&k.cg_finish_rz0, &bg, (1, 1)),
                (&k.cg_first_dir_z, &bg, cg),
            ]);
            be.record(&mut enc, &first);
            be.submit(enc);
            let mut one: Vec<Item> = vec![
                (&k.cg_matvec, &bg, cg),
                (&k.cg_finish_alpha, &bg, (1, 1)),
                (&k.cg_update, &bg, cg),
            ];
            one.extend(cyc.iter().copied());
            one.extend([
                (&k.cg_dot_rz, &bg, cg),
                (&k.cg_finish_beta, &bg, (1, 1)),
                (&k.cg_update_dir_z, &bg, cg),
            ]);
            scal = iterate(
                be,
                &one,
                (4, 8 * MG_BATCH),
                MG_BATCH / 2,
                params.max_iterations,
            );
        }
    }
    let defer = be.defer;
    let scal = match solver {
        _ if defer => vec![],
        GpuSolver::Jacobi(_) => be.read_f32(&be.b.scal, 16),
        _ => scal,
    };
    let b = &be.b;
    let warm = [
        &b.sys,
        &b.cg_x,
        &b.cg_r,
        &b.cg_s,
        &b.pressure,
        &b.part,
        &b.scal,
    ];
    let mut enc = be.encoder();
    be.run(&mut enc, &be.k.cg_write_p, q, &warm, cg);
    be.run(&mut enc, &be.k.cg_pres_region, q, &warm, (1, 1));
    if defer {
        // the solve's figures stay on the device for the frame's measures to bring back
        let mut l = q;
        l.u3 = sweeps_done as u32;
        be.run(&mut enc, &be.k.cg_log, l, &warm, (1, 1));
        be.submit(enc);
        return SolveStats {
            converged: true,
            ..SolveStats::default()
        };
    }
    be.submit(enc);
    // nothing read back: a fault (bind failure) ended the solve before its first batch
    if scal.len() <= S_ZERO {
        return SolveStats::default();
    }
    let zero = scal[S_ZERO] != 0.0;
    let residual = if zero || scal[S_BNORM] == 0.0 {
        0.0
    } else {
        scal[S_RNORM] as f64 / scal[S_BNORM] as f64
    };
    match solver {
        GpuSolver::Jacobi(_) => SolveStats {
            iterations: sweeps_done,
            residual,
            converged: zero || residual <= params.tolerance,
            unknowns: scal[S_UNKNOWNS] as usize,
        },
        _ => SolveStats {
            iterations: scal[S_ITER] as usize,
            residual,
            converged: scal[S_STATE] == 1.0,
            unknowns: scal[S_UNKNOWNS] as usize,
        },
    }
}

/// The indirect arguments that gate a CG iteration's dispatches
/// (`shaders/cg_gate.wgsl`): one slot of 3 words per distinct workgroup count.
pub(crate) struct CgGate {
    sizes: Vec<(u32, u32)>,
    args: wgpu::Buffer,
    nominal: wgpu::Buffer,
}

/// One iteration's dispatches (`one`) opened by the gate: the gate first, then each
/// dispatch indirect from its slot, so an iteration recorded after the solve stopped
/// dispatches no workgroups.
fn gated<'a>(
    be: &'a GpuBackend,
    one: &[Item<'a>],
    gate: &'a CgGate,
    bg: &'a Bound,
) -> Vec<(&'a Kernel, &'a Bound, super::Groups<'a>)> {
    let mut list = vec![(&be.k.cg_gate, bg, super::Groups::Direct(1, 1))];
    for &(k, b, g) in one {
        let slot = gate.sizes.iter().position(|&s| s == g).expect("slot");
        list.push((k, b, super::Groups::Indirect(&gate.args, 12 * slot as u64)));
    }
    list
}

/// The gate for `one`'s workgroup counts: the kept one if its counts are the same, else new
/// buffers (the nominal counts written at creation).
fn ensure_gate(be: &GpuBackend, one: &[Item]) {
    let mut sizes: Vec<(u32, u32)> = vec![];
    for &(_, _, g) in one {
        if !sizes.contains(&g) {
            sizes.push(g);
        }
    }
    if be
        .cg_gate
        .borrow()
        .as_ref()
        .is_some_and(|c| c.sizes == sizes)
    {
        return;
    }
    let words: Vec<u32> = sizes.iter().flat_map(|&(x, y)| [x, y, 1]).collect();
    let dev = &be.ctx.device;
    let nominal = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("cg_gate_nominal"),
        contents: bytemuck::cast_slice(&words),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let args = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("cg_gate_args"),
        contents: bytemuck::cast_slice(&words),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::INDIRECT,
    });
    be.cg_gate.replace(Some(CgGate {
        sizes,
        args,
        nominal,
    }));
}

/// Records iterations (`one` is one iteration's dispatches) and reads the scalars after
/// each batch until the device says the solve stopped: first as many as the previous solve
/// needed (warm-started solves of consecutive substeps need similar counts; within
/// `first_range`), then `then` at a time. The first batch goes with the pending work of the
/// substep, without a readback before it; iterations past convergence dispatch no
/// workgroups (the gate), so a solve is usually one readback. Returns the last scalars
/// read. Under deferred checks: one batch of the previous count plus a margin, no readback,
/// nothing returned (the solve's figures are logged on the device).
fn iterate(
    be: &GpuBackend,
    one: &[Item],
    first_range: (usize, usize),
    then: usize,
    max_iterations: usize,
) -> Vec<f32> {
    ensure_gate(be, one);
    let gate_ref = be.cg_gate.borrow();
    let Some(gate) = gate_ref.as_ref() else {
        return vec![];
    };
    let mut p = be.params();
    p.u0 = gate.sizes.len() as u32;
    let Some(bg) = be.bind(&be.k.cg_gate, p, &[&be.b.scal, &gate.args, &gate.nominal]) else {
        return vec![];
    };
    let one = gated(be, one, gate, &bg);
    let mut done = 0usize;
    let mut n = be.last_iterations.get().clamp(first_range.0, first_range.1);
    if be.defer {
        // no readback: the previous solve's count and a margin of `then` (or a quarter,
        // whichever is more), gated on the device once converged; a solve still running
        // at the end is flagged and the frame is run again with host checks
        let budget = be
            .solve_budget
            .unwrap_or(n + then.max(n / 4))
            .min(max_iterations.max(1));
        let batch: Vec<_> = (0..budget).flat_map(|_| one.iter().copied()).collect();
        let mut enc = be.encoder();
        be.record_groups(&mut enc, &batch);
        be.submit(enc);
        return vec![];
    }
    let scal = loop {
        let batch: Vec<_> = (0..n).flat_map(|_| one.iter().copied()).collect();
        let mut enc = be.encoder();
        be.record_groups(&mut enc, &batch);
        be.submit(enc);
        done += n;
        n = then;
        let scal = be.read_f32(&be.b.scal, 16);
        if scal[S_STATE] != 0.0 || done >= max_iterations || be.faulted() {
            break scal;
        }
    };
    be.last_iterations.set(scal[S_ITER] as usize);
    scal
}

/// `shaders/measure.wgsl`'s storage buffers, in its binding order.
fn grid_measure_buffers(be: &GpuBackend) -> [&wgpu::Buffer; 7] {
    let b = &be.b;
    [&b.phi, &b.u, &b.v, &b.kinds, &b.pressure, &b.start, &b.meas]
}

/// Records `shaders/measure.wgsl`'s grid reductions (`cells`, then `finish`: the area,
/// energies and liquid statistics into `PART[0..3]`) with `p` (gravity and the lowest
/// corner in `f0..f3`); returns `p` with the group count `finish` reads.
fn record_grid_measures(be: &GpuBackend, enc: &mut wgpu::CommandEncoder, mut p: Params) -> Params {
    let gg = be.grid_groups();
    p.u1 = gg.0 * gg.1;
    let mb = grid_measure_buffers(be);
    be.run(enc, &be.k.m_cells, p, &mb, gg);
    be.run(enc, &be.k.m_finish, p, &mb, (1, 1));
    p
}

/// The volume controller's update on the device (`shaders/measure.wgsl`: the measure's
/// area reduction, then `control_volume`), at a substep's start: no readback, the state
/// stays in the control words for `assemble` and comes back with the frame's measures.
pub fn control_volume(be: &mut GpuBackend, vc: &VolumeControl, dt: f64) {
    if be.faulted() {
        return;
    }
    let cell_area = (be.grid.dx as f64).powi(2);
    let mut enc = be.encoder();
    // the area alone is used: gravity 0 for the potential column; a frame's first substep
    // finds the frame-end measure's area still in place
    if !be.area_measured.get() {
        record_grid_measures(be, &mut enc, be.params());
    }
    let mb = grid_measure_buffers(be);
    let mut q = be.params();
    q.dt = dt as f32;
    q.f0 = (vc.volume0 / cell_area) as f32;
    q.f1 = vc.kp as f32;
    q.f2 = vc.ki as f32;
    q.f3 = vc.cap as f32;
    be.run(&mut enc, &be.k.m_control_volume, q, &mb, (1, 1));
    be.submit(enc);
    be.vc_state.set(None);
}

/// The frame's measures, reduced on the device (`shaders/measure.wgsl`,
/// `shaders/measure_p.wgsl`): one 64-byte readback.
pub fn measure(be: &mut GpuBackend, mp: &MeasureParams) -> Measures {
    if be.faulted() {
        return Measures::default();
    }
    let g = be.grid;
    let (w, h) = (g.width() as f64, g.height() as f64);
    let gv = mp.gravity;
    let mut p = be.params();
    p.f0 = gv[0] as f32;
    p.f1 = gv[1] as f32;
    p.f2 = if gv[0] > 0.0 { w as f32 } else { 0.0 };
    p.f3 = if gv[1] > 0.0 { h as f32 } else { 0.0 };
    let mut enc = be.encoder();
    let p = record_grid_measures(be, &mut enc, p);
    let b = &be.b;
    // while a reseeding's counts are pending the particle kernels run over its bound and
    // take the count from the device; the control words read below bring the counts
    let pg = super::buffers::groups256(be.np_bound());
    let mut q = p;
    q.u0 = be.has_vel as u32;
    q.u1 = pg.0 * pg.1;
    let pb = [&b.pos, &b.vel, &b.u, &b.v, &b.meas];
    be.run(&mut enc, &be.k.mp_particles, q, &pb, pg);
    be.run(&mut enc, &be.k.mp_finish, q, &pb, (1, 1));
    be.record_coincident(&mut enc);
    // the next frame's first substep plan reads this state's max speed: it comes along
    if be.fold_speed {
        be.record_max_speed(&mut enc);
    }
    be.submit(enc);
    // one readback: the measures, the control words (divergence, coincident count) and the
    // frame's timestamps
    let words = super::buffers::CTL_WORDS as u64 * 4;
    let data = be.read_many(&[(&be.b.meas, 0, 64), (&be.b.ctl, 0, words)], true);
    let o: Vec<f32> = bytemuck::pod_collect_to_vec(&data[0]);
    let ctl: Vec<u32> = bytemuck::pod_collect_to_vec(&data[1]);
    be.settle_with(ctl[CTL_RS_REMOVED], ctl[CTL_RS_REMOVED + 1]);
    be.measured_ctl.replace(Some(ctl.clone()));
    be.vc_state.set(Some(GpuBackend::volume_control_in(&ctl)));
    be.area_measured.set(true);
    if be.fold_speed {
        let v = f32::from_bits(ctl[super::buffers::CTL_MAXBITS]);
        be.speed_cache.set(Some((be.epoch.get(), v)));
    }
    let projected_divergence = f32::from_bits(ctl[CTL_MAXBITS + 1]) as f64;
    let cell_area = (g.dx as f64).powi(2);
    let n_liq = o[6] as usize;
    let nn = n_liq.max(1) as f64;
    Measures {
        volume: o[0] as f64 * cell_area,
        kinetic_energy: 0.5 * mp.rho * o[2] as f64 * cell_area,
        potential_energy: mp.rho * o[1] as f64 * cell_area,
        particle_energy: mp.particle_mass * o[12] as f64,
        mean_pressure: o[5] as f64 / nn,
        mean_speed: o[3] as f64 / nn,
        max_speed: o[4] as f64,
        max_divergence: projected_divergence,
        front_x: o[8] as f64,
        surface_left: o[9] as f64,
        surface_right: o[10] as f64,
        max_particles_per_cell: o[7] as usize,
        coincident_particles: ctl[27] as usize,
        liquid_cells: n_liq,
    }
}

/// The frame's measures with the CPU's formulas (`cpu::measure::frame_measures`, f64 sums)
/// over a download of the device state: the reference the device reduction is tested
/// against.
pub fn measure_on_host(be: &GpuBackend, mp: &MeasureParams) -> Measures {
    let st = be.download();
    let ctl = be.read_ctl();
    let a = GpuBackend::region_at(&ctl, super::CTL_ACTIVE);
    let lr = GpuBackend::region_at(&ctl, super::CTL_LIQ);
    let projected_divergence = f32::from_bits(ctl[CTL_MAXBITS + 1]) as f64;
    let counts = be.cell_counts();
    let div_target = be.div_target();
    measure::frame_measures(
        &st,
        a,
        lr,
        &div_target,
        projected_divergence,
        counts.iter().copied().max().unwrap_or(0) as usize,
        None,
        mp,
    )
}
