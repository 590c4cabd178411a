//! Reductions: the pressure solve's device-side CG loop, and the frame's measures.
//!
//! The CG dot products and max norms are tree reductions on the device (`shaders/cg.wgsl`);
//! the maxima of `max_speed` and the post-projection divergence are exact `atomicMax`es on
//! the bits of non-negative floats (order independent). The frame's *measures* (volume from
//! the level set with sub-cell fractions, energies, surface probes) are, for now, computed
//! on the host from a download of the fields, with the CPU's formulas
//! (`cpu/measure.rs`) — one readback per frame, reported in the backend's name.

use super::buffers::CTL_MAXBITS;
use super::GpuBackend;
use crate::backend::{Backend, MeasureParams, Measures};
use crate::cpu::measure;
use crate::cpu::pressure::{PressureParams, SolveStats};
use crate::cpu::transfer;
use crate::grid::Region;

/// Scalars the host reads from the CG (indices into the `SCAL` buffer of cg.wgsl).
const S_STATE: usize = 6;
const S_ITER: usize = 7;
const S_BNORM: usize = 4;
const S_RNORM: usize = 5;
const S_UNKNOWNS: usize = 8;
const S_ZERO: usize = 9;

/// Assembles the ghost-fluid system and solves it by Jacobi-preconditioned CG on the device.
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
    be.run(&mut enc, &be.k.cg_residual, q, &vecs, cg);
    be.run(&mut enc, &be.k.cg_finish0, q, &vecs, (1, 1));
    be.run(&mut enc, &be.k.cg_first_dir, q, &vecs, cg);
    be.submit(enc);
    let mut scal = be.read_f32(&b.scal, 16);
    let Some(bg) = be.bind(&be.k.cg_matvec, q, &vecs) else {
        return SolveStats::default();
    };
    let one = [
        (&be.k.cg_matvec, &bg, cg),
        (&be.k.cg_finish_alpha, &bg, (1, 1)),
        (&be.k.cg_update, &bg, cg),
        (&be.k.cg_finish_beta, &bg, (1, 1)),
        (&be.k.cg_update_dir, &bg, cg),
    ];
    let batch: Vec<_> = (0..super::CG_BATCH)
        .flat_map(|_| one.iter().copied())
        .collect();
    let mut done = 0usize;
    while scal[S_STATE] == 0.0 && done < params.max_iterations && !be.faulted() {
        let mut enc = be.encoder();
        be.record(&mut enc, &batch);
        be.submit(enc);
        done += super::CG_BATCH;
        scal = be.read_f32(&b.scal, 16);
    }
    let mut enc = be.encoder();
    be.run(&mut enc, &be.k.cg_write_p, q, &warm, cg);
    be.run(&mut enc, &be.k.cg_pres_region, q, &warm, (1, 1));
    be.submit(enc);
    let zero = scal[S_ZERO] != 0.0;
    SolveStats {
        iterations: scal[S_ITER] as usize,
        residual: if zero || scal[S_BNORM] == 0.0 {
            0.0
        } else {
            scal[S_RNORM] as f64 / scal[S_BNORM] as f64
        },
        converged: scal[S_STATE] == 1.0,
        unknowns: scal[S_UNKNOWNS] as usize,
    }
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
    let gg = be.grid_groups();
    p.u1 = gg.0 * gg.1;
    let mut enc = be.encoder();
    let b = &be.b;
    let mb = [&b.phi, &b.u, &b.v, &b.kinds, &b.pressure, &b.start, &b.meas];
    be.run(&mut enc, &be.k.m_cells, p, &mb, gg);
    be.run(&mut enc, &be.k.m_finish, p, &mb, (1, 1));
    let pg = super::buffers::groups256(be.np);
    let mut q = p;
    q.u0 = be.has_vel as u32;
    q.u1 = pg.0 * pg.1;
    let pb = [&b.pos, &b.vel, &b.u, &b.v, &b.meas];
    be.run(&mut enc, &be.k.mp_particles, q, &pb, pg);
    be.run(&mut enc, &be.k.mp_finish, q, &pb, (1, 1));
    be.submit(enc);
    let o = be.read_f32(&b.meas, 16);
    let ctl = be.read_ctl();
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
        liquid_cells: n_liq,
    }
}

/// The frame's measures with the CPU's formulas (f64 sums) over a download of the device
/// state: the reference the device reduction is tested against.
pub fn measure_on_host(be: &GpuBackend, mp: &MeasureParams) -> Measures {
    let st = be.download();
    let g = st.grid;
    let ctl = be.read_ctl();
    let a = GpuBackend::region_at(&ctl, super::CTL_ACTIVE);
    let lr = GpuBackend::region_at(&ctl, super::CTL_LIQ);
    let projected_divergence = f32::from_bits(ctl[CTL_MAXBITS + 1]) as f64;
    let counts = be.cell_counts();
    let div_target = be.div_target();
    let dx = g.dx as f64;
    let frac = measure::liquid_fractions(&g, &st.phi, a);
    let aw = a.i1 - a.i0;
    let fr = |i: usize, j: usize| -> f64 {
        if a.contains(i, j) {
            frac[(j - a.j0) * aw + (i - a.i0)]
        } else {
            0.0
        }
    };
    let (w, h) = (g.width() as f64, g.height() as f64);
    let gv = mp.gravity;
    let x_low = [
        if gv[0] > 0.0 { w } else { 0.0 },
        if gv[1] > 0.0 { h } else { 0.0 },
    ];
    let pot = |x: f64, y: f64| -(gv[0] * (x - x_low[0]) + gv[1] * (y - x_low[1]));
    let (mut vol, mut pe) = (0.0f64, 0.0f64);
    for j in a.j0..a.j1 {
        for i in a.i0..a.i1 {
            let f = fr(i, j);
            if f > 0.0 {
                vol += f;
                pe += f * pot((i as f64 + 0.5) * dx, (j as f64 + 0.5) * dx);
            }
        }
    }
    let cell_area = dx * dx;
    let mut ke = 0.0f64;
    let wu = (a.i0, (a.i1 + 1).min(g.nx + 1), a.j0, a.j1);
    let wv = (a.i0, a.i1, a.j0, (a.j1 + 1).min(g.ny + 1));
    for j in wu.2..wu.3 {
        for i in wu.0..wu.1 {
            let f = 0.5
                * (if i > 0 { fr(i - 1, j) } else { 0.0 } + if i < g.nx { fr(i, j) } else { 0.0 });
            let u = st.vel.u.at(i, j) as f64;
            ke += f * u * u;
        }
    }
    for j in wv.2..wv.3 {
        for i in wv.0..wv.1 {
            let f = 0.5
                * (if j > 0 { fr(i, j - 1) } else { 0.0 } + if j < g.ny { fr(i, j) } else { 0.0 });
            let v = st.vel.v.at(i, j) as f64;
            ke += f * v * v;
        }
    }
    let p = &st.particles;
    let inv_dx = 1.0 / g.dx;
    let mut pe_p = 0.0f64;
    for k in 0..p.len() {
        let (u, v) = if p.has_velocity() {
            (p.vx[k], p.vy[k])
        } else {
            transfer::grid_velocity(&st.vel, inv_dx, p.x[k], p.y[k])
        };
        pe_p +=
            0.5 * (u as f64 * u as f64 + v as f64 * v as f64) + pot(p.x[k] as f64, p.y[k] as f64);
    }
    let (mean_s, max_s, _, mean_p, n_liq) =
        measure::liquid_stats(&g, &st.kinds, &st.vel, &st.pressure, &div_target, lr);
    let _ = Region::default();
    Measures {
        volume: vol * cell_area,
        kinetic_energy: 0.5 * mp.rho * ke * cell_area,
        potential_energy: mp.rho * pe * cell_area,
        particle_energy: mp.particle_mass * pe_p,
        mean_pressure: mean_p,
        mean_speed: mean_s,
        max_speed: max_s,
        max_divergence: projected_divergence,
        front_x: measure::front_x(&g, &st.phi),
        surface_left: measure::surface_height(&g, &st.phi, 0),
        surface_right: measure::surface_height(&g, &st.phi, g.nx - 1),
        max_particles_per_cell: counts.iter().copied().max().unwrap_or(0) as usize,
        liquid_cells: n_liq,
    }
}
