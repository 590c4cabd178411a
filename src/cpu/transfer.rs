//! Particle ↔ grid transfers: PIC, the PIC/FLIP blend, and APIC.
//!
//! * PIC / FLIP: Zhu & Bridson 2005; Bridson 2nd ed., §7.6. Particle→grid is the
//!   bilinear-weighted average of particle velocities on each face; FLIP adds the grid's
//!   *change* back to the particle (`u_p ← (1−r)·u_pic + r·(u_p + Δu)`, the seed's §4.2).
//! * APIC: Jiang et al. 2015, "The affine particle-in-cell method": particles carry the
//!   velocity gradient `C`, particle→grid transfers `u_p + C·(x_f − x_p)`, grid→particle sets
//!   `C = Σ u_f ∇w_f` (multilinear weights, their §5.3).
//!
//! Particle→grid sums, per face, the particles of the cells its kernel touches, from the
//! cell-sorted arrays, in particle-index order — deterministic for any thread count. The
//! GPU gathers those sums face by face; the CPU scatters the particles in bands of rows
//! in the same order ([`particles_to_grid`]), which gives the same sums bit for bit.

use super::bins::Bins;
use super::interp::{bilinear_stencil, bilinear_stencil_x8, lanes8, sample_bilinear};
use crate::grid::{Field2, GridSize, MacVel, Region, Stagger, U_FACE, V_FACE};
use crate::state::Particles;
use rayon::prelude::*;
use wide::{f32x8, CmpGt};

/// A face whose velocity is known this step (source for extrapolation).
pub const VALID: u8 = 1;
/// A face with no information yet (target for extrapolation).
pub const UNKNOWN: u8 = 0;
/// A solid face: velocity fixed at 0, never a source.
pub const FIXED: u8 = 2;

/// Face rows per band of the particle→grid scatter (fixed, so the work split does not
/// depend on the thread count).
const BAND_ROWS: usize = 8;

/// Which face component a transfer works on.
#[derive(Clone, Copy)]
enum Comp {
    U,
    V,
}

/// Particle velocities onto the faces of one component inside `region` (cell region;
/// faces on its border included). `affine` selects APIC.
///
/// A scatter in bands of [`BAND_ROWS`] face rows: each band walks the cell-sorted
/// particles that reach it in index order and adds each to the faces of its bin cell's
/// stencil, so every face sums the same terms in the same order as a gather over the
/// 2×3 bins around it (the GPU's `p2g.wgsl`) — bit for bit, with each particle visited
/// once per face it can touch instead of once per face of six bins.
#[allow(clippy::too_many_arguments)]
fn transfer_component(
    g: &GridSize,
    p: &Particles,
    bins: &Bins,
    comp: Comp,
    affine: bool,
    region: Region,
    field: &mut Field2<f32>,
    valid: &mut [u8],
) {
    let dx = g.dx;
    let inv_dx = 1.0 / dx;
    let w = field.w;
    let (ia, ib, ja, jb) = match comp {
        Comp::U => (
            region.i0,
            (region.i1 + 1).min(g.nx + 1),
            region.j0,
            region.j1,
        ),
        Comp::V => (
            region.i0,
            region.i1,
            region.j0,
            (region.j1 + 1).min(g.ny + 1),
        ),
    };
    let (s, vel, cx, cy): (Stagger, &[f32], &[f32], &[f32]) = match comp {
        Comp::U => (U_FACE, &p.vx, &p.c[0], &p.c[1]),
        Comp::V => (V_FACE, &p.vy, &p.c[2], &p.c[3]),
    };
    let src = BinSource {
        p,
        vel,
        cx,
        cy,
        inv_dx,
    };
    let br = bins.region;
    field.data[ja * w..jb * w]
        .par_chunks_mut(BAND_ROWS * w)
        .zip(valid[ja * w..jb * w].par_chunks_mut(BAND_ROWS * w))
        // one band per job (see `cpu`'s module doc, "Threads")
        .with_max_len(1)
        .enumerate()
        .for_each(|(band, (frows, vrows))| {
            let fa = ja + band * BAND_ROWS;
            let fb = (fa + BAND_ROWS).min(jb);
            let faces = FaceWindow {
                i: ia..ib,
                j: fa..fb,
                w,
                s,
                dx,
            };
            // Σw and Σw·u per face of the band
            let mut sw = vec![0.0f32; (fb - fa) * w];
            let mut su = vec![0.0f32; (fb - fa) * w];
            // Faces of bin cell (ci, cj) that a gather would visit: u faces ci..=ci+1 in
            // rows cj-1..=cj+1 (2 × 3); v faces ci-1..=ci+1 in rows cj..=cj+1 (3 × 2).
            match (comp, affine) {
                (Comp::U, false) => {
                    scatter_band::<2, 3, false>(&src, bins, br, &faces, &mut sw, &mut su)
                }
                (Comp::U, true) => {
                    scatter_band::<2, 3, true>(&src, bins, br, &faces, &mut sw, &mut su)
                }
                (Comp::V, false) => {
                    scatter_band::<3, 2, false>(&src, bins, br, &faces, &mut sw, &mut su)
                }
                (Comp::V, true) => {
                    scatter_band::<3, 2, true>(&src, bins, br, &faces, &mut sw, &mut su)
                }
            }
            // the band's faces row by row, over the window's columns `ia..ib`
            let faces = frows
                .chunks_mut(w)
                .zip(vrows.chunks_mut(w))
                .zip(sw.chunks(w).zip(su.chunks(w)))
                .flat_map(|((fr, vr), (swr, sur))| {
                    fr[ia..ib]
                        .iter_mut()
                        .zip(&mut vr[ia..ib])
                        .zip(swr[ia..ib].iter().zip(&sur[ia..ib]))
                });
            for ((out, v), (&w, &u)) in faces {
                if *v == FIXED {
                    *out = 0.0;
                } else if w > 1e-6 {
                    *out = u / w;
                    *v = VALID;
                } else {
                    *out = 0.0;
                    *v = UNKNOWN;
                }
            }
        });
}

/// What a bin's particles bring to the faces of one component: positions, the
/// component's velocities and (APIC) the matrix row's two entries.
struct BinSource<'a> {
    p: &'a Particles,
    vel: &'a [f32],
    cx: &'a [f32],
    cy: &'a [f32],
    inv_dx: f32,
}

/// The faces one band of the scatter writes: columns `i`, rows `j` (face indices), in
/// band-local arrays of row length `w`; the component's stagger and the cell size (m).
struct FaceWindow {
    i: std::ops::Range<usize>,
    j: std::ops::Range<usize>,
    w: usize,
    s: Stagger,
    dx: f32,
}

/// The band's sums `sw` (Σw) and `su` (Σw·u): every bin whose `NC × NR` face block (u:
/// 2 × 3 from face `(ci, cj − 1)`; v: 3 × 2 from `(ci − 1, cj)`) meets the band, in bin
/// order, each adding its particles in index order — the order of a gather over the 2 × 3
/// (u) or 3 × 2 (v) bins around a face.
///
/// A bin's block is held as the lanes `r·NC + c` of one vector (`NC · NR = 6` of its
/// eight lanes): each particle's weights and terms for all six faces are one lane-wise
/// expression, the same IEEE operations per lane as the scalar formula of each face. Faces
/// outside the band or the window are computed and not stored, so the blocks that a band's
/// edge clips take the same code.
fn scatter_band<const NC: usize, const NR: usize, const AFFINE: bool>(
    src: &BinSource,
    bins: &Bins,
    br: Region,
    faces: &FaceWindow,
    sw: &mut [f32],
    su: &mut [f32],
) {
    debug_assert!(NC * NR <= 8);
    // the block's first face relative to the bin: u (NC 2) columns ci.., rows cj−1..;
    // v (NC 3) columns ci−1.., rows cj..
    let (di0, dj0) = if NC == 2 { (0isize, -1isize) } else { (-1, 0) };
    let (fa, fb) = (faces.j.start as isize, faces.j.end as isize);
    let (s, dx, w) = (faces.s, faces.dx, faces.w);
    let cj0 = (fa - dj0 - (NR as isize - 1)).max(br.j0 as isize);
    let cj1 = (fb - 1 - dj0).min(br.j1 as isize - 1);
    // each lane's column within the block
    let mut cols = [0.0f32; 8];
    for (l, c) in cols.iter_mut().enumerate().take(NC * NR) {
        *c = (l % NC) as f32;
    }
    let (cols, ox, vdx) = (f32x8::from(cols), f32x8::splat(s.ox), f32x8::splat(dx));
    let (ia, ib) = (faces.i.start as isize, faces.i.end as isize);
    // cells per row of the bins' region
    let bins_w = br.i1 - br.i0;
    for cj in cj0..=cj1 {
        let fj0 = cj + dj0;
        // each lane's face row, its y (m), and whether the row is the band's
        let mut fy = [0.0f32; 8];
        let mut row_in = [false; 8];
        for l in 0..NC * NR {
            let fj = fj0 + (l / NC) as isize;
            fy[l] = (fj as f32 + s.oy) * dx;
            row_in[l] = fj >= fa && fj < fb;
        }
        let fy = f32x8::from(fy);
        let rows_in = fj0 >= fa && fj0 + NR as isize <= fb;
        // the bins of row cj (inside the bins' region by the range of cj)
        let row0 = (cj as usize - br.j0) * bins_w;
        for (c, st) in bins.start[row0..=row0 + bins_w].windows(2).enumerate() {
            if st[0] == st[1] {
                continue;
            }
            let range = st[0] as usize..st[1] as usize;
            let fi0 = (br.i0 + c) as isize + di0;
            // the lanes' face x (m): `((fi0 + c) as f32 + ox) · dx`, the integer sum exact
            // in f32 as it is in the scalar form
            let fx = (f32x8::splat(fi0 as f32) + cols + ox) * vdx;
            if rows_in && fi0 >= ia && fi0 + NC as isize <= ib {
                // the whole block is the band's: `NR` runs of `NC` faces from `at`
                let at = (fj0 - fa) as usize * w + fi0 as usize;
                let load = |a: &[f32]| {
                    let mut v = [0.0f32; 8];
                    for r in 0..NR {
                        v[r * NC..(r + 1) * NC].copy_from_slice(&a[at + r * w..][..NC]);
                    }
                    f32x8::from(v)
                };
                let (mut bw, mut bu) = (load(sw), load(su));
                scatter_bin::<AFFINE>(src, range, fx, fy, &mut bw, &mut bu);
                let (bw, bu) = (bw.to_array(), bu.to_array());
                for r in 0..NR {
                    sw[at + r * w..][..NC].copy_from_slice(&bw[r * NC..(r + 1) * NC]);
                    su[at + r * w..][..NC].copy_from_slice(&bu[r * NC..(r + 1) * NC]);
                }
                continue;
            }
            // a block the band's edge or the window clips: each lane's slot in the band's
            // arrays (`None`: not stored)
            let mut slot = [None; 8];
            for l in 0..NC * NR {
                let fi = fi0 + (l % NC) as isize;
                if row_in[l] && fi >= ia && fi < ib {
                    slot[l] = Some((fj0 + (l / NC) as isize - fa) as usize * w + fi as usize);
                }
            }
            let load = |a: &[f32]| {
                let mut v = [0.0f32; 8];
                for (x, k) in v.iter_mut().zip(&slot) {
                    if let Some(k) = *k {
                        *x = a[k];
                    }
                }
                f32x8::from(v)
            };
            let (mut bw, mut bu) = (load(sw), load(su));
            scatter_bin::<AFFINE>(src, range, fx, fy, &mut bw, &mut bu);
            let (bw, bu) = (bw.to_array(), bu.to_array());
            for (l, k) in slot.iter().enumerate() {
                if let Some(k) = *k {
                    sw[k] = bw[l];
                    su[k] = bu[l];
                }
            }
        }
    }
}

/// Adds the particles of `range`, in order, to a face block's sums `bw` (Σw) and `bu`
/// (Σw·u), one face per lane at `(fx, fy)` (m). Per lane, bit for bit the scalar
/// transfer: `w = max(0, 1 − |fx − x|/dx) · max(0, 1 − |fy − y|/dx)`, `bw += w`,
/// `bu += w · u` with `u = u_p` (APIC: `u_p + (c_x (fx − x) + c_y (fy − y))`). A particle
/// with a non-finite value adds only to the faces whose two factors are `> 0` (NaN
/// factors skip the face), as the gather's `w > 0` tests do.
#[inline(always)]
fn scatter_bin<const AFFINE: bool>(
    src: &BinSource,
    range: std::ops::Range<usize>,
    fx: f32x8,
    fy: f32x8,
    bw: &mut f32x8,
    bu: &mut f32x8,
) {
    let (xs, ys, vel) = (
        &src.p.x[range.clone()],
        &src.p.y[range.clone()],
        &src.vel[range.clone()],
    );
    let (cxs, cys) = if AFFINE {
        (&src.cx[range.clone()], &src.cy[range])
    } else {
        (&[][..], &[][..])
    };
    let (one, zero, inv) = (
        f32x8::splat(1.0),
        f32x8::splat(0.0),
        f32x8::splat(src.inv_dx),
    );
    for k in 0..xs.len() {
        let (px, py, u) = (xs[k], ys[k], vel[k]);
        let (cx, cy) = if AFFINE { (cxs[k], cys[k]) } else { (0.0, 0.0) };
        let ddx = fx - f32x8::splat(px);
        let ddy = fy - f32x8::splat(py);
        let wx = one - (ddx * inv).abs();
        let wy = one - (ddy * inv).abs();
        let value = if AFFINE {
            f32x8::splat(u) + (f32x8::splat(cx) * ddx + f32x8::splat(cy) * ddy)
        } else {
            f32x8::splat(u)
        };
        let finite = px.is_finite()
            && py.is_finite()
            && u.is_finite()
            && (!AFFINE || (cx.is_finite() && cy.is_finite()));
        if finite {
            // a face beyond the particle's reach gets weight +0 and adds exactly +0 or −0
            // to sums that are never −0, which leaves them as they were
            let wgt = wx.fast_max(zero) * wy.fast_max(zero);
            *bw += wgt;
            *bu += wgt * value;
        } else {
            let reach = wx.cmp_gt(zero) & wy.cmp_gt(zero);
            let wgt = wx * wy;
            *bw += reach.blend(wgt, zero);
            *bu += reach.blend(wgt * value, zero);
        }
    }
}

/// Particle → grid on every face of `region` (PIC/FLIP average, or APIC with `affine`).
/// Faces marked [`FIXED`] in the masks stay 0. Faces reached by no particle become
/// [`UNKNOWN`].
#[allow(clippy::too_many_arguments)]
pub fn particles_to_grid(
    g: &GridSize,
    p: &Particles,
    bins: &Bins,
    affine: bool,
    region: Region,
    vel: &mut MacVel,
    valid_u: &mut [u8],
    valid_v: &mut [u8],
) {
    // the two components side by side (each also splits its bands over the threads)
    rayon::join(
        || transfer_component(g, p, bins, Comp::U, affine, region, &mut vel.u, valid_u),
        || transfer_component(g, p, bins, Comp::V, affine, region, &mut vel.v, valid_v),
    );
}

/// How grid velocities return to the particles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum G2p {
    /// PIC/FLIP blend with FLIP fraction `r` (0 = PIC).
    Blend(f32),
    /// APIC: velocity and affine matrix from the grid.
    Apic,
}

/// Particles per parallel work item of [`grid_to_particles`] (a multiple of 8).
const G2P_CHUNK: usize = 512;

/// Grid → particle. `old` is the grid right after particle→grid (FLIP's reference). Eight
/// particles at a time in SIMD lanes, bit for bit the scalar formulas (which take the
/// remainder).
pub fn grid_to_particles(
    g: &GridSize,
    new: &MacVel,
    old: Option<&MacVel>,
    mode: G2p,
    p: &mut Particles,
) {
    let inv_dx = 1.0 / g.dx;
    let Particles { x, y, vx, vy, c } = p;
    match mode {
        G2p::Blend(r) => {
            let old = if r > 0.0 { old } else { None };
            // one particle: the scalar reference
            let one = |px: f32, py: f32, pu: &mut f32, pv: &mut f32| {
                let su = bilinear_stencil(new.u.w, new.u.h, U_FACE, inv_dx, px, py);
                let sv = bilinear_stencil(new.v.w, new.v.h, V_FACE, inv_dx, px, py);
                let dot = |f: &Field2<f32>, s: &super::interp::Stencil4| {
                    s.w[0] * f.data[s.idx[0]]
                        + s.w[1] * f.data[s.idx[1]]
                        + s.w[2] * f.data[s.idx[2]]
                        + s.w[3] * f.data[s.idx[3]]
                };
                let (un, vn) = (dot(&new.u, &su), dot(&new.v, &sv));
                match old {
                    Some(o) => {
                        let (uo, vo) = (dot(&o.u, &su), dot(&o.v, &sv));
                        *pu = (1.0 - r) * un + r * (*pu + un - uo);
                        *pv = (1.0 - r) * vn + r * (*pv + vn - vo);
                    }
                    None => {
                        *pu = un;
                        *pv = vn;
                    }
                }
            };
            // eight particles in SIMD lanes, bit for bit `one`
            let eight = |px: &[f32], py: &[f32], pu: &mut [f32], pv: &mut [f32]| -> bool {
                let (x, y) = (lanes8(px), lanes8(py));
                let (Some(su), Some(sv)) = (
                    bilinear_stencil_x8(new.u.w, new.u.h, U_FACE, inv_dx, x, y),
                    bilinear_stencil_x8(new.v.w, new.v.h, V_FACE, inv_dx, x, y),
                ) else {
                    return false;
                };
                let (un, vn) = (su.dot(&new.u.data), sv.dot(&new.v.data));
                let (nu, nv) = match old {
                    Some(o) => {
                        let (uo, vo) = (su.dot(&o.u.data), sv.dot(&o.v.data));
                        let (keep, rr) = (f32x8::splat(1.0 - r), f32x8::splat(r));
                        (
                            keep * un + rr * (lanes8(pu) + un - uo),
                            keep * vn + rr * (lanes8(pv) + vn - vo),
                        )
                    }
                    None => (un, vn),
                };
                pu.copy_from_slice(&nu.to_array());
                pv.copy_from_slice(&nv.to_array());
                true
            };
            x.par_chunks(G2P_CHUNK)
                .zip(y.par_chunks(G2P_CHUNK))
                .zip(
                    vx.par_chunks_mut(G2P_CHUNK)
                        .zip(vy.par_chunks_mut(G2P_CHUNK)),
                )
                // one chunk per job (see `cpu`'s module doc, "Threads")
                .with_max_len(1)
                .for_each(|((xs, ys), (us, vs))| {
                    let n8 = xs.len() / 8 * 8;
                    let mut done = 0;
                    while done < n8 {
                        let q = done..done + 8;
                        if !eight(
                            &xs[q.clone()],
                            &ys[q.clone()],
                            &mut us[q.clone()],
                            &mut vs[q],
                        ) {
                            break;
                        }
                        done += 8;
                    }
                    for k in done..xs.len() {
                        one(xs[k], ys[k], &mut us[k], &mut vs[k]);
                    }
                });
        }
        G2p::Apic => {
            let [c0, c1, c2, c3] = c;
            let cols = (
                (vx.par_chunks_mut(G2P_CHUNK), vy.par_chunks_mut(G2P_CHUNK)),
                (c0.par_chunks_mut(G2P_CHUNK), c1.par_chunks_mut(G2P_CHUNK)),
                (c2.par_chunks_mut(G2P_CHUNK), c3.par_chunks_mut(G2P_CHUNK)),
            );
            let ((us, vs), (cuxs, cuys), (cvxs, cvys)) = cols;
            x.par_chunks(G2P_CHUNK)
                .zip(y.par_chunks(G2P_CHUNK))
                .zip(us.zip(vs))
                .zip(cuxs.zip(cuys).zip(cvxs.zip(cvys)))
                // one chunk per job (see `cpu`'s module doc, "Threads")
                .with_max_len(1)
                .for_each(|(((xs, ys), (us, vs)), ((cux, cuy), (cvx, cvy)))| {
                    let n8 = xs.len() / 8 * 8;
                    let mut done = 0;
                    while done < n8 {
                        let q = done..done + 8;
                        let (px, py) = (lanes8(&xs[q.clone()]), lanes8(&ys[q.clone()]));
                        let (Some(su), Some(sv)) = (
                            bilinear_stencil_x8(new.u.w, new.u.h, U_FACE, inv_dx, px, py),
                            bilinear_stencil_x8(new.v.w, new.v.h, V_FACE, inv_dx, px, py),
                        ) else {
                            break;
                        };
                        let (u, gu) = su.dot_grad(&new.u.data, inv_dx);
                        let (v, gv) = sv.dot_grad(&new.v.data, inv_dx);
                        for (dst, val) in [
                            (&mut us[q.clone()], u),
                            (&mut vs[q.clone()], v),
                            (&mut cux[q.clone()], gu[0]),
                            (&mut cuy[q.clone()], gu[1]),
                            (&mut cvx[q.clone()], gv[0]),
                            (&mut cvy[q.clone()], gv[1]),
                        ] {
                            dst.copy_from_slice(&val.to_array());
                        }
                        done += 8;
                    }
                    // the remainder: the scalar reference
                    for k in done..xs.len() {
                        let (u, gu) = super::interp::sample_bilinear_grad(
                            &new.u, U_FACE, inv_dx, xs[k], ys[k],
                        );
                        let (v, gv) = super::interp::sample_bilinear_grad(
                            &new.v, V_FACE, inv_dx, xs[k], ys[k],
                        );
                        (us[k], vs[k]) = (u, v);
                        (cux[k], cuy[k], cvx[k], cvy[k]) = (gu[0], gu[1], gv[0], gv[1]);
                    }
                });
        }
    }
}

/// Velocity of the grid field at `(x, y)` (m/s), bilinear.
#[inline]
pub fn grid_velocity(vel: &MacVel, inv_dx: f32, x: f32, y: f32) -> (f32, f32) {
    (
        sample_bilinear(&vel.u, U_FACE, inv_dx, x, y),
        sample_bilinear(&vel.v, V_FACE, inv_dx, x, y),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::bins::sort_by_cell;

    fn grid() -> GridSize {
        GridSize {
            nx: 16,
            ny: 16,
            dx: 0.1,
        }
    }

    /// The gather the scatter replaces (and `p2g.wgsl` runs): per face, the particles of
    /// the 2×3 bins around it in index order.
    fn gathered(g: &GridSize, p: &Particles, bins: &Bins, affine: bool) -> (Vec<f32>, Vec<f32>) {
        let inv_dx = 1.0 / g.dx;
        let face = |fx: f32, fy: f32, cells: (isize, isize, isize, isize), u: bool| {
            let (vel, cx, cy) = if u {
                (&p.vx, &p.c[0], &p.c[1])
            } else {
                (&p.vy, &p.c[2], &p.c[3])
            };
            let (mut sw, mut su) = (0.0f32, 0.0f32);
            for cj in cells.2..=cells.3 {
                for k in bins.row_range(cells.0, cells.1, cj) {
                    let (ddx, ddy) = (fx - p.x[k], fy - p.y[k]);
                    let wx = 1.0 - (ddx * inv_dx).abs();
                    let wy = 1.0 - (ddy * inv_dx).abs();
                    if wx > 0.0 && wy > 0.0 {
                        let mut val = vel[k];
                        if affine {
                            val += cx[k] * ddx + cy[k] * ddy;
                        }
                        sw += wx * wy;
                        su += wx * wy * val;
                    }
                }
            }
            if sw > 1e-6 {
                su / sw
            } else {
                0.0
            }
        };
        let mut u = vec![];
        for j in 0..g.ny {
            for i in 0..=g.nx {
                let (fx, fy) = (i as f32 * g.dx, (j as f32 + 0.5) * g.dx);
                let (i, j) = (i as isize, j as isize);
                u.push(face(fx, fy, (i - 1, i, j - 1, j + 1), true));
            }
        }
        let mut v = vec![];
        for j in 0..=g.ny {
            for i in 0..g.nx {
                let (fx, fy) = ((i as f32 + 0.5) * g.dx, j as f32 * g.dx);
                let (i, j) = (i as isize, j as isize);
                v.push(face(fx, fy, (i - 1, i + 1, j - 1, j), false));
            }
        }
        (u, v)
    }

    #[test]
    fn scatter_equals_the_gather_bit_for_bit() {
        let g = GridSize {
            nx: 23,
            ny: 19,
            dx: 0.05,
        };
        for affine in [false, true] {
            let mut seed = 11u64;
            let mut rnd = || crate::cpu::pressure::tests::lcg(&mut seed) as f32 + 0.5;
            let mut p = Particles::default();
            for n in 0..2500 {
                let (a, b) = (rnd(), rnd());
                let (x, y) = if n % 4 == 3 {
                    // on face lines and cell corners
                    ((a * 23.0).floor() * g.dx, (b * 19.0).floor() * g.dx * 0.5)
                } else {
                    (a * g.width(), b * g.height())
                };
                p.x.push(x);
                p.y.push(y);
                p.vx.push(rnd() - 0.5);
                p.vy.push(rnd() - 0.5);
                if affine {
                    for c in 0..4 {
                        p.c[c].push(rnd() - 0.5);
                    }
                }
            }
            // a few non-finite velocities (and matrices): their faces, and only theirs,
            // turn non-finite, as in the gather
            p.vx[17] = f32::NAN;
            p.vy[33] = f32::INFINITY;
            // and positions: such a particle reaches no face
            p.x[70] = f32::NAN;
            p.y[71] = f32::INFINITY;
            if affine {
                p.c[0][50] = f32::NAN;
                p.c[3][61] = f32::NEG_INFINITY;
            }
            let mut tmp = Particles::default();
            let mut bins = Bins::default();
            sort_by_cell(&g, &mut p, &mut tmp, &mut bins);
            let (wu, wv) = gathered(&g, &p, &bins, affine);
            let non_finite = wu.iter().chain(&wv).filter(|v| !v.is_finite()).count();
            assert!(non_finite > 0 && non_finite < 40, "{non_finite}");
            let mut vel = MacVel::zeros(&g);
            let mut valid_u = vec![UNKNOWN; vel.u.data.len()];
            let mut valid_v = vec![UNKNOWN; vel.v.data.len()];
            let region = Region::full(&g);
            particles_to_grid(
                &g,
                &p,
                &bins,
                affine,
                region,
                &mut vel,
                &mut valid_u,
                &mut valid_v,
            );
            for (k, (a, b)) in vel.u.data.iter().zip(&wu).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "u face {k}: {a} vs {b}");
            }
            for (k, (a, b)) in vel.v.data.iter().zip(&wv).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "v face {k}: {a} vs {b}");
            }
        }
    }

    /// 4 jittered particles per cell in the middle 8×8 cells.
    fn particles(g: &GridSize, f: impl Fn(f32, f32) -> (f32, f32), apic: bool) -> Particles {
        let mut p = Particles::default();
        let mut seed = 12345u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        for j in 4..12 {
            for i in 4..12 {
                for (sx, sy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                    let x = (i as f32 + sx + 0.2 * (rnd() - 0.5)) * g.dx;
                    let y = (j as f32 + sy + 0.2 * (rnd() - 0.5)) * g.dx;
                    let (u, v) = f(x, y);
                    p.x.push(x);
                    p.y.push(y);
                    p.vx.push(u);
                    p.vy.push(v);
                }
            }
        }
        if apic {
            let n = p.len();
            p.c = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        }
        p
    }

    fn round_trip(g: &GridSize, p: &mut Particles, mode: G2p) {
        let mut bins = Bins::default();
        sort_by_cell(g, p, &mut Particles::default(), &mut bins);
        let mut vel = MacVel::zeros(g);
        let mut vu = vec![0u8; vel.u.data.len()];
        let mut vv = vec![0u8; vel.v.data.len()];
        let affine = mode == G2p::Apic;
        particles_to_grid(
            g,
            p,
            &bins,
            affine,
            Region::full(g),
            &mut vel,
            &mut vu,
            &mut vv,
        );
        grid_to_particles(g, &vel, Some(&vel.clone()), mode, p);
    }

    #[test]
    fn uniform_field_round_trip_is_exact_for_pic_and_apic() {
        let g = grid();
        for mode in [G2p::Blend(0.0), G2p::Apic] {
            let mut p = particles(&g, |_, _| (0.7, -0.3), mode == G2p::Apic);
            round_trip(&g, &mut p, mode);
            for k in 0..p.len() {
                assert!((p.vx[k] - 0.7).abs() < 1e-5 && (p.vy[k] + 0.3).abs() < 1e-5);
            }
        }
    }

    fn angular_momentum(p: &Particles, c: (f32, f32)) -> f64 {
        (0..p.len())
            .map(|k| ((p.x[k] - c.0) * p.vy[k] - (p.y[k] - c.1) * p.vx[k]) as f64)
            .sum()
    }

    #[test]
    fn apic_keeps_angular_momentum_of_a_rigid_rotation() {
        let g = grid();
        let c = (0.8, 0.8);
        let rot = |x: f32, y: f32| (-(y - c.1), x - c.0);
        let mut apic = particles(&g, rot, true);
        // initial affine matrix of the rotation
        for k in 0..apic.len() {
            apic.c[1][k] = -1.0;
            apic.c[2][k] = 1.0;
        }
        let mut pic = particles(&g, rot, false);
        let l0 = angular_momentum(&apic, c);
        for _ in 0..100 {
            round_trip(&g, &mut apic, G2p::Apic);
            round_trip(&g, &mut pic, G2p::Blend(0.0));
        }
        let la = angular_momentum(&apic, c);
        let lp = angular_momentum(&pic, c);
        let apic_err = ((la - l0) / l0).abs();
        let pic_loss = (lp - l0) / l0;
        eprintln!(
            "angular momentum after 100 round trips: APIC {apic_err:.2e}, PIC {pic_loss:+.3}"
        );
        assert!(apic_err < 1e-4, "APIC error {apic_err}");
        assert!(
            pic_loss < -0.05,
            "PIC should lose angular momentum, lost {pic_loss}"
        );
    }
}
