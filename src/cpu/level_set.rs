//! Particles → signed distance at cell centres, then fast sweeping for the far field.
//!
//! * Near the particles: Zhu & Bridson 2005, "Animating sand as a fluid", §4 (also
//!   Bridson 2nd ed., §7.5.2): `phi(x) = |x − x̄| − r` with `x̄` the kernel-weighted mean of
//!   the particles within `R` and kernel `k(s) = max(0, 1 − s²)³`.
//! * Everywhere else: the cells next to the zero crossing keep their values (so the surface
//!   does not move) and the rest are recomputed by fast sweeping (Zhao 2005, "A fast sweeping
//!   method for eikonal equations"), four Gauss–Seidel orderings of the upwind update, giving
//!   `|∇phi| = 1`.

use super::bins::Bins;
use super::interp::floor_isize;
use crate::grid::{Field2, GridSize, Region};
use crate::state::Particles;
use rayon::prelude::*;
use wide::{f32x4, CmpLt};

/// Parameters of the particle level set, in cells.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelSetParams {
    /// Kernel radius `R` (cells). 1.0 gathers the 3×3 neighbouring cells.
    pub kernel_radius: f32,
    /// Particle radius `r` (cells). With `R = 1`, 0.3 puts a flat layer seeded 2×2 per cell
    /// 0.12 cells below the seeded cells' top edge and a particle disk's surface within
    /// 0.5 cells of the circle (calibrated by the tests below; 0.4 is flatter but rounder
    /// shapes come out 0.57 cells off).
    pub particle_radius: f32,
    /// Narrow band (cells): phi is the signed distance up to this far from the surface and
    /// `±distance_cap·dx` beyond. Every reader of phi uses its sign or its values within two
    /// cells of the zero crossing (where the ghost-fluid θ, the liquid fractions, the
    /// surface heights and the frames' coverage come from; |phi| ≤ 1 cell at the crossing
    /// itself, Zhu–Bridson's `R − r`), so 4 leaves a margin and confines the fast sweep's
    /// work to a band around the surface.
    pub distance_cap: f32,
    /// Nearest-particle bound `r_u` (cells; 0 = off): a cell centre farther than `r_u`
    /// from every particle (wall images included) is not inside the liquid,
    /// `phi ≥ min_p |x − x_p| − r_u` — the union of the particles' disks of radius `r_u`
    /// (Bridson 2nd ed. §7.5.1's simplest particle surface) bounds Zhu–Bridson's.
    /// Zhu–Bridson's `x̄` falls into the gap when two surfaces come within the kernel of
    /// each other (a plunging lip over the water, a wave curling over an air pocket, a
    /// jet beside a wall) and draws the gap as liquid; the bound opens gaps wider than
    /// about `2 r_u`. The particle methods use [`crate::sim::DEFAULT_NEAREST_BOUND`];
    /// `sl`'s marker particles are neither separated nor reseeded and leave gaps wider
    /// than that inside the liquid, so it is off there.
    pub nearest_bound: f32,
}

impl Default for LevelSetParams {
    fn default() -> Self {
        LevelSetParams {
            kernel_radius: 1.5,
            particle_radius: 0.5,
            distance_cap: 4.0,
            nearest_bound: 0.0,
        }
    }
}

/// Adds a particle at `(px, py)` at squared kernel distance `s2 = |x − x_c|²/R²` to a
/// cell's sums `[Σw, Σw·x, Σw·y]`, with Zhu–Bridson's kernel `w = max(0, 1 − s²)³`.
#[inline(always)]
fn add_weighted(a: &mut [f32; 3], s2: f32, px: f32, py: f32) {
    if s2 < 1.0 {
        let t = 1.0 - s2;
        let w = t * t * t;
        a[0] += w;
        a[1] += w * px;
        a[2] += w * py;
    }
}

/// Per-cell kernel sums `Σw`, `Σw·x`, `Σw·y` of a band, one array each (so a row of cells
/// takes one particle's terms in SIMD lanes), and the smallest squared kernel distance
/// `min s²` of a particle (for [`LevelSetParams::nearest_bound`]).
struct Sums {
    w: Vec<f32>,
    x: Vec<f32>,
    y: Vec<f32>,
    m: Vec<f32>,
}

impl Sums {
    fn zeros(n: usize) -> Self {
        Sums {
            w: vec![0.0; n],
            x: vec![0.0; n],
            y: vec![0.0; n],
            m: vec![f32::INFINITY; n],
        }
    }

    /// [`add_weighted`] into cell `k`.
    #[inline(always)]
    fn add(&mut self, k: usize, s2: f32, px: f32, py: f32) {
        let mut a = [self.w[k], self.x[k], self.y[k]];
        add_weighted(&mut a, s2, px, py);
        [self.w[k], self.x[k], self.y[k]] = a;
        self.m[k] = self.m[k].min(s2);
    }

    /// [`add_weighted`] into cells `k..k + 4` at squared kernel distances
    /// `(ex2[l] + ey2)·inv_r2`, bit for bit the scalar calls: a lane outside the kernel
    /// adds exactly `+0` (the sums are sums of non-negative terms, never `−0`).
    #[inline(always)]
    fn add_x4(&mut self, k: usize, ex2: &[f32], ey2: f32, inv_r2: f32, px: f32, py: f32) {
        let load = |v: &[f32]| f32x4::from(<[f32; 4]>::try_from(&v[..4]).unwrap());
        let s2 = (load(ex2) + f32x4::splat(ey2)) * f32x4::splat(inv_r2);
        let inside = s2.cmp_lt(f32x4::ONE);
        let t = f32x4::ONE - s2;
        let w = t * t * t;
        let zero = f32x4::ZERO;
        let add = |dst: &mut [f32], v: f32x4| {
            let sum = load(&dst[k..]) + inside.blend(v, zero);
            dst[k..k + 4].copy_from_slice(&sum.to_array());
        };
        add(&mut self.w, w);
        add(&mut self.x, w * f32x4::splat(px));
        add(&mut self.y, w * f32x4::splat(py));
        let m = load(&self.m[k..]).min(s2);
        self.m[k..k + 4].copy_from_slice(&m.to_array());
    }
}

/// A block of 4 columns × `rows` rows of a band's sums ([`Sums::add_block`]).
struct BlockAt {
    /// Global column and row of the block's first cell.
    i: isize,
    j: isize,
    /// Rows in the block (0..=4).
    rows: usize,
    /// Index of the first cell in the band's sums, and the sums' row length.
    k0: usize,
    rw: usize,
}

impl Sums {
    /// [`Sums::add_x4`] of every particle in `range` (in order) to every row of the block,
    /// with the block's sums held in registers: bit for bit the per-row calls, since each
    /// lane adds the same term (`+0` outside the kernel) in the same order.
    #[inline(always)]
    fn add_block(
        &mut self,
        at: &BlockAt,
        range: std::ops::Range<usize>,
        p: &Particles,
        dx: f32,
        inv_r2: f32,
    ) {
        let load = |v: &[f32], k: usize| f32x4::from(<[f32; 4]>::try_from(&v[k..k + 4]).unwrap());
        let rows = at.rows.min(4);
        let (mut bw, mut bx, mut by) = ([f32x4::ZERO; 4], [f32x4::ZERO; 4], [f32x4::ZERO; 4]);
        let mut bm = [f32x4::ZERO; 4];
        let mut cy = [0.0f32; 4];
        for r in 0..rows {
            let k = at.k0 + r * at.rw;
            (bw[r], bx[r], by[r]) = (load(&self.w, k), load(&self.x, k), load(&self.y, k));
            bm[r] = load(&self.m, k);
            cy[r] = ((at.j + r as isize) as f32 + 0.5) * dx;
        }
        // the columns' centres, as `(i as f32 + 0.5) * dx` per column
        let cx = f32x4::from(std::array::from_fn::<f32, 4, _>(|l| {
            ((at.i + l as isize) as f32 + 0.5) * dx
        }));
        let (one, zero, vr2) = (f32x4::ONE, f32x4::ZERO, f32x4::splat(inv_r2));
        for k in range {
            let (px, py) = (p.x[k], p.y[k]);
            let ex = f32x4::splat(px) - cx;
            let ex2 = ex * ex;
            let (vpx, vpy) = (f32x4::splat(px), f32x4::splat(py));
            for r in 0..rows {
                let ddy = py - cy[r];
                let s2 = (ex2 + f32x4::splat(ddy * ddy)) * vr2;
                let inside = s2.cmp_lt(one);
                let t = one - s2;
                let w = t * t * t;
                bw[r] += inside.blend(w, zero);
                bx[r] += inside.blend(w * vpx, zero);
                by[r] += inside.blend(w * vpy, zero);
                bm[r] = bm[r].min(s2);
            }
        }
        for r in 0..rows {
            let k = at.k0 + r * at.rw;
            self.w[k..k + 4].copy_from_slice(&bw[r].to_array());
            self.x[k..k + 4].copy_from_slice(&bx[r].to_array());
            self.y[k..k + 4].copy_from_slice(&by[r].to_array());
            self.m[k..k + 4].copy_from_slice(&bm[r].to_array());
        }
    }
}

/// Cell rows per band of the level-set scatter (fixed, so the work split does not depend
/// on the thread count).
const BAND_ROWS: usize = 16;

/// Zhu–Bridson estimate at every cell centre of `region`; cells with no particle within
/// `R` get `R − r` (a lower bound on their distance). Cells outside `region` are not written.
///
/// Particles within `R` of a box wall also count with their mirror image across it, so the
/// weighted mean `x̄` of a cell beside a wall is not pulled away from the wall. Without the
/// ghosts, wall and corner cells full of particles read as air (p = 0), become pressure
/// sinks, and particles pile up there (the seed's corner collapse, its §3.2).
///
/// Computed as a *scatter* in bands of `BAND_ROWS` cell rows: each band walks the
/// cell-sorted particles that can reach it, in index order, and adds each one (and its
/// images) to the cells within `R`. Every cell therefore sums the same terms in the same
/// order as a gather over its `(2⌈R⌉+1)²` neighbouring bins (the GPU's
/// `level_set.wgsl`), bit for bit, for any thread count — at a third of the kernel
/// evaluations, since a gather tests every particle of 25 bins and the scatter only the
/// ≤ 16 cells around each particle.
pub fn phi_from_particles(
    g: &GridSize,
    p: &Particles,
    bins: &Bins,
    params: &LevelSetParams,
    region: Region,
    phi: &mut Field2<f32>,
) {
    let dx = g.dx;
    let inv_dx = 1.0 / dx;
    let rk = params.kernel_radius * dx;
    let inv_r2 = 1.0 / (rk * rk);
    let r = params.particle_radius * dx;
    let ru = params.nearest_bound * dx;
    let reach = params.kernel_radius.ceil() as isize;
    let kr = params.kernel_radius;
    let nx = g.nx;
    let (width, height) = (g.width(), g.height());
    let (i0, i1) = (region.i0, region.i1);
    if i0 >= i1 || region.j0 >= region.j1 {
        return;
    }
    let rw = i1 - i0;
    // mirror planes per column and per row of the region (they depend on the cell only)
    let planes_x: Vec<_> = (i0..i1)
        .map(|i| mirror_planes((i as f32 + 0.5) * dx, rk, width))
        .collect();
    // the columns / rows (global indices, half-open) whose cells count no wall image
    let plain = |n: usize, extent: f32| {
        let lo = (0..n as isize)
            .find(|&i| mirror_planes((i as f32 + 0.5) * dx, rk, extent).1 == 1)
            .unwrap_or(n as isize);
        let hi = (0..n as isize)
            .rev()
            .find(|&i| mirror_planes((i as f32 + 0.5) * dx, rk, extent).1 == 1)
            .map_or(lo, |i| i + 1);
        (lo, hi)
    };
    let (plain_i, plain_j) = (plain(g.nx, width), plain(g.ny, height));
    let br = bins.region;
    phi.data[region.j0 * nx..region.j1 * nx]
        .par_chunks_mut(BAND_ROWS * nx)
        // one band per job (see `cpu`'s module doc, "Threads")
        .with_max_len(1)
        .enumerate()
        .for_each(|(b, rows)| {
            let ja = region.j0 + b * BAND_ROWS;
            let jb = (ja + BAND_ROWS).min(region.j1);
            let planes_y: Vec<_> = (ja..jb)
                .map(|j| mirror_planes((j as f32 + 0.5) * dx, rk, height))
                .collect();
            // Σw, Σw·x, Σw·y per cell of the band (padded by one SIMD width, which the
            // row updates below may touch with zero weights)
            let n_acc = (jb - ja) * rw;
            let mut acc = Sums::zeros(n_acc + 4);
            let add = |acc: &mut Sums, k: usize, cx: f32, cy: f32, px: f32, py: f32| {
                let (ddx, ddy) = (px - cx, py - cy);
                acc.add(k, (ddx * ddx + ddy * ddy) * inv_r2, px, py);
            };
            // squared x offsets of one particle's cells (at most 2·reach + 1 of them,
            // padded with +∞ to whole SIMD widths: +∞ fails the kernel's s² < 1 test)
            let n_ex = (2 * reach as usize + 1).div_ceil(4) * 4;
            let mut ex2 = vec![f32::INFINITY; n_ex];
            // bin rows whose particles can reach the band, walked cell by cell in
            // index order (so each cell's sum has a gather's order)
            let cj0 = (ja as isize - reach).max(br.j0 as isize);
            let cj1 = (jb as isize - 1 + reach).min(br.j1 as isize - 1);
            for cj in cj0..=cj1 {
                for ci in br.i0 as isize..br.i1 as isize {
                    let range = bins.row_range(ci, ci, cj);
                    if range.is_empty() {
                        continue;
                    }
                    // cells a gather would visit for this bin: within `reach` bins,
                    // inside the region and the band
                    let ia_c = (ci - reach).max(i0 as isize);
                    let ib_c = (ci + reach).min(i1 as isize - 1);
                    let ja_c = (cj - reach).max(ja as isize);
                    let jb_c = (cj + reach).min(jb as isize - 1);
                    // cells whose centre can lie within R of a particle at (x, y) (a margin
                    // past the bound; the s² < 1 test decides): columns ia..=ib, rows
                    // jlo..=jhi
                    let cells_at = |x: f32, y: f32| {
                        let fx = x * inv_dx - 0.5;
                        let fy = y * inv_dx - 0.5;
                        (
                            ia_c.max(floor_isize(fx - kr - 1e-3) + 1),
                            ib_c.min(floor_isize(fx + kr + 1e-3)),
                            ja_c.max(floor_isize(fy - kr - 1e-3) + 1),
                            jb_c.min(floor_isize(fy + kr + 1e-3)),
                        )
                    };
                    let cells = |k: usize| cells_at(p.x[k], p.y[k]);
                    // The usual bin (no wall image, every particle's cells inside one block
                    // of 4 columns × ≤ 4 rows): the block's sums stay in registers while
                    // the bin's particles add to them in index order. Each cell gets the
                    // terms the per-particle loop below would add, in its order, and cells
                    // of the block beyond a particle's kernel get exactly +0 (their s² ≥ 1:
                    // the margin above is far beyond rounding).
                    // The union of the particles' cells: every step of `cells_at` is
                    // monotonic in x and in y (rounding included), so it is the cells of the
                    // bin's smallest and largest coordinates.
                    let (mut x0, mut x1, mut y0, mut y1) = (
                        p.x[range.start],
                        p.x[range.start],
                        p.y[range.start],
                        p.y[range.start],
                    );
                    for k in range.clone() {
                        (x0, x1) = (x0.min(p.x[k]), x1.max(p.x[k]));
                        (y0, y1) = (y0.min(p.y[k]), y1.max(p.y[k]));
                    }
                    let (ua, _, ul, _) = cells_at(x0, y0);
                    let (_, ub, _, uh) = cells_at(x1, y1);
                    if ub - ua < 4
                        && uh - ul < 4
                        && ua >= plain_i.0
                        && ub < plain_i.1
                        && ul >= plain_j.0
                        && uh < plain_j.1
                        && ua + 4 <= i1 as isize
                    {
                        let at = BlockAt {
                            i: ua,
                            j: ul,
                            rows: (uh - ul + 1).max(0) as usize,
                            k0: (ul as usize - ja) * rw + (ua as usize - i0),
                            rw,
                        };
                        acc.add_block(&at, range, p, dx, inv_r2);
                        continue;
                    }
                    for k in range {
                        let (px, py) = (p.x[k], p.y[k]);
                        let (ia, ib, jlo, jhi) = cells(k);
                        let all_plain = ia >= plain_i.0
                            && ib < plain_i.1
                            && jlo >= plain_j.0
                            && jhi < plain_j.1;
                        if all_plain {
                            // no wall images for any of these cells: squared offsets per
                            // column and row once, then one test per cell (the same IEEE
                            // operations as `add`)
                            ex2.fill(f32::INFINITY);
                            for (e, i) in ex2.iter_mut().zip(ia..=ib) {
                                let ddx = px - (i as f32 + 0.5) * dx;
                                *e = ddx * ddx;
                            }
                            let nxw = (ib - ia + 1) as usize;
                            for j in jlo..=jhi {
                                let jl = j as usize - ja;
                                let ddy = py - (j as f32 + 0.5) * dx;
                                let ey2 = ddy * ddy;
                                let row = jl * rw + (ia as usize - i0);
                                for q in (0..nxw).step_by(4) {
                                    acc.add_x4(row + q, &ex2[q..q + 4], ey2, inv_r2, px, py);
                                }
                            }
                            continue;
                        }
                        for j in jlo..=jhi {
                            let jl = j as usize - ja;
                            let cy = (j as f32 + 0.5) * dx;
                            let (my, ny_img) = planes_y[jl];
                            for i in ia..=ib {
                                let il = i as usize - i0;
                                let cx = (i as f32 + 0.5) * dx;
                                let (mx, nx_img) = planes_x[il];
                                for ox in &mx[..nx_img] {
                                    for oy in &my[..ny_img] {
                                        add(
                                            &mut acc,
                                            jl * rw + il,
                                            cx,
                                            cy,
                                            ox.map_or(px, |w| 2.0 * w - px),
                                            oy.map_or(py, |h| 2.0 * h - py),
                                        );
                                    }
                                }
                            }
                        }
                    }
                }
            }
            for (jl, row) in rows.chunks_mut(nx).enumerate() {
                let cy = ((ja + jl) as f32 + 0.5) * dx;
                for (il, out) in row[i0..i1].iter_mut().enumerate() {
                    let cx = ((i0 + il) as f32 + 0.5) * dx;
                    let k = jl * rw + il;
                    let (sw, sx, sy) = (acc.w[k], acc.x[k], acc.y[k]);
                    *out = if sw > 0.0 {
                        let (mx, my) = (sx / sw - cx, sy / sw - cy);
                        let zb = (mx * mx + my * my).sqrt() - r;
                        if ru > 0.0 {
                            // sw > 0: the nearest particle is within R, so m < 1
                            zb.max(acc.m[k].sqrt() * rk - ru)
                        } else {
                            zb
                        }
                    } else {
                        rk - r
                    };
                }
            }
        });
}

/// The images a kernel centred at coordinate `c` must count along one axis: the particle
/// itself (`None`) and, within `rk` of a box wall at 0 or `extent`, its mirror across that
/// wall (`Some(plane)`). Returns the images and how many of them are used.
#[inline]
fn mirror_planes(c: f32, rk: f32, extent: f32) -> ([Option<f32>; 2], usize) {
    if c < rk {
        ([None, Some(0.0)], 2)
    } else if c > extent - rk {
        ([None, Some(extent)], 2)
    } else {
        ([None, None], 1)
    }
}

/// Redistances `phi` inside `region` to a signed distance with `|∇phi| = 1`, keeping the
/// values of cells that have a 4-neighbour of the opposite sign (the zero crossing).
/// Values are capped at `cap` (m) in magnitude. Outside `region`, `phi` is left alone.
///
/// Two rounds of the four Gauss–Seidel orderings of Zhao 2005, with *locking* (Bak,
/// McLaurin & Museth 2010, "Improved fast iterative algorithm for eikonal equations"): a
/// cell is evaluated only if a 4-neighbour changed since its last evaluation, because
/// otherwise the upwind update would compute the same candidate as last time, which did not
/// lower it; and each row is scanned only over the span that holds such cells. Skipping
/// those no-op updates gives the plain sweeps' result bit for bit (tested against them). A
/// candidate at or above `cap` changes nothing, so with a cap of a few cells (the level
/// set's narrow band, [`LevelSetParams::distance_cap`]) the work is confined to a band
/// around the surface instead of the whole region.
pub fn fast_sweep(g: &GridSize, region: Region, cap: f32, phi: &mut Field2<f32>) {
    let (w, h) = (region.i1 - region.i0, region.j1 - region.j0);
    if w == 0 || h == 0 {
        return;
    }
    let mut s = Sweeper::new(g, region, cap, phi);
    for _round in 0..2 {
        for j in 0..h {
            s.row_forward(j);
        }
        for j in 0..h {
            s.row_backward(j);
        }
        for j in (0..h).rev() {
            s.row_backward(j);
        }
        for j in (0..h).rev() {
            s.row_forward(j);
        }
    }
    s.write(g, region, cap, phi);
}

/// Per padded cell of [`Sweeper`]: a zero-crossing or border cell, never updated.
const FIXED: u8 = 1;
/// A 4-neighbour changed since the cell's last evaluation.
const DIRTY: u8 = 2;
/// `phi < 0` (the sign to put back).
const NEG: u8 = 4;

/// The state of [`fast_sweep`]: region-local `|phi|` with a one-cell border of `+∞` (what
/// the plain sweeps read beyond the region's edge, so the update needs no bounds checks),
/// per-cell flags, and per row the span `lo..hi` (local columns) that holds its dirty cells.
struct Sweeper {
    w: usize,
    pw: usize,
    dx: f32,
    d: Vec<f32>,
    flags: Vec<u8>,
    lo: Vec<usize>,
    hi: Vec<usize>,
}

impl Sweeper {
    fn new(g: &GridSize, region: Region, cap: f32, phi: &Field2<f32>) -> Self {
        let (w, h) = (region.i1 - region.i0, region.j1 - region.j0);
        let pw = w + 2;
        let mut d = vec![f32::INFINITY; pw * (h + 2)];
        let mut flags = vec![FIXED; pw * (h + 2)];
        let row = |j: usize| &phi.data[(region.j0 + j) * g.nx + region.i0..][..w];
        for j in 0..h {
            let cur = row(j);
            let below = (j > 0).then(|| row(j - 1));
            let above = (j + 1 < h).then(|| row(j + 1));
            let (dr, fr) = (
                &mut d[(j + 1) * pw + 1..][..w],
                &mut flags[(j + 1) * pw + 1..][..w],
            );
            for i in 0..w {
                let v = cur[i];
                let neg = v < 0.0;
                let opposite = |x: f32| (x < 0.0) != neg;
                let crossing = (i > 0 && opposite(cur[i - 1]))
                    || (i + 1 < w && opposite(cur[i + 1]))
                    || below.is_some_and(|b| opposite(b[i]))
                    || above.is_some_and(|a| opposite(a[i]));
                let sign = if neg { NEG } else { 0 };
                if crossing {
                    dr[i] = v.abs().min(cap);
                    fr[i] = FIXED | sign;
                } else {
                    dr[i] = cap;
                    fr[i] = sign;
                }
            }
        }
        let mut s = Sweeper {
            w,
            pw,
            dx: g.dx,
            d,
            flags,
            lo: vec![usize::MAX; h],
            hi: vec![0; h],
        };
        // The first evaluations that can lower a value are next to a fixed cell below the
        // cap: a cell whose neighbours are all at `cap` (or +∞ beyond the edge) gets a
        // candidate above `cap`.
        for j in 0..h {
            for i in 0..w {
                let k = s.at(i, j);
                let seeded = |n: usize| s.flags[n] & FIXED != 0 && s.d[n] < cap;
                if s.flags[k] & FIXED == 0
                    && (seeded(k - 1) || seeded(k + 1) || seeded(k - pw) || seeded(k + pw))
                {
                    s.mark(i, j);
                }
            }
        }
        s
    }

    /// Padded index of local cell `(i, j)`.
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> usize {
        (j + 1) * self.pw + i + 1
    }

    /// Marks local cell `(i, j)` (which may be a border cell, one outside) dirty unless it is
    /// fixed, widening its row's span.
    #[inline(always)]
    fn mark(&mut self, i: usize, j: usize) {
        let k = self.at(i, j);
        if self.flags[k] & FIXED == 0 {
            self.flags[k] |= DIRTY;
            self.lo[j] = self.lo[j].min(i);
            self.hi[j] = self.hi[j].max(i + 1);
        }
    }

    /// Zhao's upwind update of a dirty cell (Zhao 2005, eq. 2.4); true if it lowered the
    /// value. The caller marks the neighbours.
    #[inline(always)]
    fn update(&mut self, k: usize) -> bool {
        if self.flags[k] & DIRTY == 0 {
            return false;
        }
        self.flags[k] &= !DIRTY;
        let (d, pw, dx) = (&mut self.d, self.pw, self.dx);
        let a = d[k - 1].min(d[k + 1]);
        let b = d[k - pw].min(d[k + pw]);
        let cand = if (a - b).abs() >= dx {
            a.min(b) + dx
        } else {
            0.5 * (a + b + (2.0 * dx * dx - (a - b) * (a - b)).sqrt())
        };
        if cand < d[k] {
            d[k] = cand;
            true
        } else {
            false
        }
    }

    /// Marks the neighbours of `(i, j)` in the rows above and below.
    #[inline(always)]
    fn mark_vertical(&mut self, i: usize, j: usize) {
        if j > 0 {
            self.mark(i, j - 1);
        }
        if j + 1 < self.lo.len() {
            self.mark(i, j + 1);
        }
    }

    /// Row `j` left to right over its dirty span, which grows as the scan lowers values.
    fn row_forward(&mut self, j: usize) {
        let (mut i, mut end) = (self.lo[j], self.hi[j]);
        (self.lo[j], self.hi[j]) = (usize::MAX, 0);
        while i < end {
            if self.update(self.at(i, j)) {
                self.mark_vertical(i, j);
                if i > 0 {
                    // behind the scan: the row's span for the next sweep
                    self.mark(i - 1, j);
                }
                let n = self.at(i + 1, j);
                if i + 1 < self.w && self.flags[n] & FIXED == 0 {
                    // ahead: this scan reaches it
                    self.flags[n] |= DIRTY;
                    end = end.max(i + 2);
                }
            }
            i += 1;
        }
    }

    /// Row `j` right to left over its dirty span, which grows as the scan lowers values.
    fn row_backward(&mut self, j: usize) {
        let (mut start, mut i) = (self.lo[j], self.hi[j]);
        (self.lo[j], self.hi[j]) = (usize::MAX, 0);
        while i > start {
            i -= 1;
            if self.update(self.at(i, j)) {
                self.mark_vertical(i, j);
                if i + 1 < self.w {
                    self.mark(i + 1, j);
                }
                let n = self.at(i, j) - 1;
                if i > 0 && self.flags[n] & FIXED == 0 {
                    self.flags[n] |= DIRTY;
                    start = start.min(i - 1);
                }
            }
        }
    }

    /// Writes `±min(d, cap)` back into `phi`.
    fn write(&self, g: &GridSize, region: Region, cap: f32, phi: &mut Field2<f32>) {
        for j in 0..self.lo.len() {
            let out = &mut phi.data[(region.j0 + j) * g.nx + region.i0..][..self.w];
            let k0 = self.at(0, j);
            for (i, o) in out.iter_mut().enumerate() {
                let sign = if self.flags[k0 + i] & NEG != 0 {
                    -1.0
                } else {
                    1.0
                };
                *o = sign * self.d[k0 + i].min(cap);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plain sweeps (no locking): the reference [`fast_sweep`] is tested against.
    /// Redistances `phi` inside `region` to a signed distance with `|∇phi| = 1`, keeping the
    /// values of cells that have a 4-neighbour of the opposite sign (the zero crossing).
    /// Values are capped at `cap` (m) in magnitude. Outside `region`, `phi` is left alone.
    fn fast_sweep_plain(g: &GridSize, region: Region, cap: f32, phi: &mut Field2<f32>) {
        let (w, h) = (region.i1 - region.i0, region.j1 - region.j0);
        if w == 0 || h == 0 {
            return;
        }
        let dx = g.dx;
        // Work on a region-local copy of |phi| with a fixed flag per cell.
        let mut d = vec![cap; w * h];
        let mut fixed = vec![false; w * h];
        let mut sign = vec![1.0f32; w * h];
        let at = |i: usize, j: usize| phi.data[(region.j0 + j) * g.nx + region.i0 + i];
        for j in 0..h {
            for i in 0..w {
                let v = at(i, j);
                let k = j * w + i;
                sign[k] = if v < 0.0 { -1.0 } else { 1.0 };
                let neg = v < 0.0;
                let opposite = |ii: usize, jj: usize| (at(ii, jj) < 0.0) != neg;
                let crossing = (i > 0 && opposite(i - 1, j))
                    || (i + 1 < w && opposite(i + 1, j))
                    || (j > 0 && opposite(i, j - 1))
                    || (j + 1 < h && opposite(i, j + 1));
                if crossing {
                    fixed[k] = true;
                    d[k] = v.abs().min(cap);
                }
            }
        }
        let update = |d: &mut [f32], i: usize, j: usize| {
            let k = j * w + i;
            if fixed[k] {
                return;
            }
            let a = if i > 0 { d[k - 1] } else { f32::INFINITY }.min(if i + 1 < w {
                d[k + 1]
            } else {
                f32::INFINITY
            });
            let b = if j > 0 { d[k - w] } else { f32::INFINITY }.min(if j + 1 < h {
                d[k + w]
            } else {
                f32::INFINITY
            });
            let cand = if (a - b).abs() >= dx {
                a.min(b) + dx
            } else {
                0.5 * (a + b + (2.0 * dx * dx - (a - b) * (a - b)).sqrt())
            };
            if cand < d[k] {
                d[k] = cand;
            }
        };
        for _round in 0..2 {
            for j in 0..h {
                for i in 0..w {
                    update(&mut d, i, j);
                }
            }
            for j in 0..h {
                for i in (0..w).rev() {
                    update(&mut d, i, j);
                }
            }
            for j in (0..h).rev() {
                for i in (0..w).rev() {
                    update(&mut d, i, j);
                }
            }
            for j in (0..h).rev() {
                for i in 0..w {
                    update(&mut d, i, j);
                }
            }
        }
        for j in 0..h {
            let row = (region.j0 + j) * g.nx + region.i0;
            for i in 0..w {
                let k = j * w + i;
                phi.data[row + i] = sign[k] * d[k].min(cap);
            }
        }
    }

    use crate::cpu::bins::sort_by_cell;

    fn disk_particles(g: &GridSize, c: (f32, f32), rad: f32) -> Particles {
        let mut p = Particles::default();
        for j in 0..g.ny {
            for i in 0..g.nx {
                for (sx, sy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                    let x = (i as f32 + sx) * g.dx;
                    let y = (j as f32 + sy) * g.dx;
                    if ((x - c.0).powi(2) + (y - c.1).powi(2)).sqrt() < rad {
                        p.x.push(x);
                        p.y.push(y);
                    }
                }
            }
        }
        p
    }

    /// The gather the scatter replaces (and `level_set.wgsl` runs): per cell, the
    /// particles of the `(2⌈R⌉+1)²` bins around it in index order, with wall images.
    fn gathered(g: &GridSize, p: &Particles, bins: &Bins, prm: &LevelSetParams) -> Vec<f32> {
        let dx = g.dx;
        let rk = prm.kernel_radius * dx;
        let inv_r2 = 1.0 / (rk * rk);
        let reach = prm.kernel_radius.ceil() as isize;
        let mut out = vec![0.0; g.cells()];
        for j in 0..g.ny {
            let cy = (j as f32 + 0.5) * dx;
            let (my, nyi) = mirror_planes(cy, rk, g.height());
            for i in 0..g.nx {
                let cx = (i as f32 + 0.5) * dx;
                let (mx, nxi) = mirror_planes(cx, rk, g.width());
                let mut acc = [0.0f32; 3];
                let mut s2min = f32::INFINITY;
                for jj in j as isize - reach..=j as isize + reach {
                    for k in bins.row_range(i as isize - reach, i as isize + reach, jj) {
                        for ox in &mx[..nxi] {
                            for oy in &my[..nyi] {
                                let px = ox.map_or(p.x[k], |w| 2.0 * w - p.x[k]);
                                let py = oy.map_or(p.y[k], |h| 2.0 * h - p.y[k]);
                                let (ddx, ddy) = (px - cx, py - cy);
                                let s2 = (ddx * ddx + ddy * ddy) * inv_r2;
                                s2min = s2min.min(s2);
                                add_weighted(&mut acc, s2, px, py);
                            }
                        }
                    }
                }
                let [sw, sx, sy] = acc;
                out[j * g.nx + i] = if sw > 0.0 {
                    let (mx, my) = (sx / sw - cx, sy / sw - cy);
                    let zb = (mx * mx + my * my).sqrt() - prm.particle_radius * dx;
                    let ru = prm.nearest_bound * dx;
                    if ru > 0.0 {
                        zb.max(s2min.sqrt() * rk - ru)
                    } else {
                        zb
                    }
                } else {
                    rk - prm.particle_radius * dx
                };
            }
        }
        out
    }

    #[test]
    fn scatter_equals_the_gather_bit_for_bit() {
        let g = GridSize {
            nx: 37,
            ny: 29,
            dx: 0.02,
        };
        // random particles over the whole box (walls and corners included), some
        // clustered, some exactly on cell edges
        let mut seed = 7u64;
        let mut p = Particles::default();
        for n in 0..3000 {
            let a = crate::cpu::pressure::tests::lcg(&mut seed) as f32 + 0.5;
            let b = crate::cpu::pressure::tests::lcg(&mut seed) as f32 + 0.5;
            let (x, y) = match n % 3 {
                0 => (a * g.width(), b * g.height()),
                1 => (0.3 + 0.05 * a, 0.02 * b),
                _ => ((a * 37.0).floor() * g.dx, (b * 29.0).floor() * g.dx),
            };
            p.x.push(x);
            p.y.push(y);
        }
        let mut tmp = Particles::default();
        let mut bins = Bins::default();
        sort_by_cell(&g, &mut p, &mut tmp, &mut bins);
        for prm in [
            LevelSetParams::default(),
            LevelSetParams {
                kernel_radius: 1.0,
                particle_radius: 0.3,
                ..Default::default()
            },
            LevelSetParams {
                nearest_bound: 0.6,
                ..Default::default()
            },
        ] {
            let want = gathered(&g, &p, &bins, &prm);
            let mut phi = Field2::new(g.nx, g.ny, 0.0f32);
            phi_from_particles(&g, &p, &bins, &prm, Region::full(&g), &mut phi);
            for (k, (a, b)) in phi.data.iter().zip(&want).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "cell {k}: {a} vs {b} ({prm:?})");
            }
        }
    }

    #[test]
    fn disk_of_particles_gives_a_circle_signed_distance() {
        let g = GridSize {
            nx: 48,
            ny: 48,
            dx: 1.0 / 48.0,
        };
        let (c, rad) = ((0.5, 0.5), 0.3);
        let mut p = disk_particles(&g, c, rad);
        let mut bins = Bins::default();
        sort_by_cell(&g, &mut p, &mut Particles::default(), &mut bins);
        let mut phi = Field2::new(g.nx, g.ny, 1.0);
        let all = Region::full(&g);
        phi_from_particles(&g, &p, &bins, &LevelSetParams::default(), all, &mut phi);
        fast_sweep(&g, all, 10.0, &mut phi);
        let (mut near, mut far) = (0.0f32, 0.0f32);
        for j in 0..g.ny {
            for i in 0..g.nx {
                let x = (i as f32 + 0.5) * g.dx;
                let y = (j as f32 + 0.5) * g.dx;
                let exact = ((x - c.0).powi(2) + (y - c.1).powi(2)).sqrt() - rad;
                let e = (phi.at(i, j) - exact).abs();
                if exact.abs() <= 1.5 * g.dx {
                    near = near.max(e);
                } else {
                    far = far.max(e);
                }
            }
        }
        // the band the ghost-fluid solve, the volume and the drawing read
        assert!(near <= 0.5 * g.dx, "near-surface error {} dx", near / g.dx);
        // first-order sweeping accumulates up to about a cell towards the disk centre
        assert!(far <= 1.0 * g.dx, "far-field error {} dx", far / g.dx);
    }

    /// φ at every cell centre of a pool seeded 2×2 per cell `depth` cells deep (regular,
    /// no jitter) under a slab `gap` cells above it, `slab` cells thick, in a box of
    /// `n × n` cells; returns the grid, φ and whether each cell centre lies in the air
    /// between them.
    fn two_surfaces(gap: f32, prm: &LevelSetParams) -> (GridSize, Field2<f32>, Vec<bool>) {
        let n = 24;
        let g = GridSize {
            nx: n,
            ny: n,
            dx: 0.04,
        };
        let (depth, slab) = (8.0, 2.0);
        let mut p = Particles::default();
        let top = depth + gap + slab;
        for j2 in 0..2 * n {
            let y = (j2 as f32 + 0.5) * 0.5;
            let in_pool = y < depth;
            let in_slab = y > depth + gap && y < top;
            if !(in_pool || in_slab) {
                continue;
            }
            for i2 in 0..2 * n {
                p.x.push((i2 as f32 + 0.5) * 0.5 * g.dx);
                p.y.push(y * g.dx);
            }
        }
        let mut bins = Bins::default();
        sort_by_cell(&g, &mut p, &mut Particles::default(), &mut bins);
        let mut phi = Field2::new(g.nx, g.ny, 1.0);
        phi_from_particles(&g, &p, &bins, prm, Region::full(&g), &mut phi);
        let in_gap = (0..g.cells())
            .map(|k| {
                let y = (k / n) as f32 + 0.5;
                y > depth + 0.25 && y < depth + gap - 0.25
            })
            .collect();
        (g, phi, in_gap)
    }

    /// Zhu–Bridson's weighted mean falls into the gap between two surfaces within its
    /// kernel and draws the gap as liquid; the nearest-particle bound opens it, and leaves
    /// a flat surface where it was.
    #[test]
    fn the_nearest_particle_bound_opens_a_gap_between_two_surfaces() {
        let zb = LevelSetParams::default();
        let bound = LevelSetParams {
            nearest_bound: crate::sim::DEFAULT_NEAREST_BOUND,
            ..zb
        };
        // an air gap of 1 cell (the particles' rows 1.5 cells apart), a row of cell centres
        // in its middle, 0.79 cells from the nearest particles
        let (g, phi_zb, gap) = two_surfaces(1.0, &zb);
        let (_, phi_b, _) = two_surfaces(1.0, &bound);
        let gap_cells: Vec<usize> = (0..g.cells()).filter(|&k| gap[k]).collect();
        assert_eq!(gap_cells.len(), g.nx, "one row of centres in the gap");
        // Zhu–Bridson alone: the gap is liquid in the middle of the box
        let zb_liquid = gap_cells.iter().filter(|&&k| phi_zb.data[k] < 0.0).count();
        assert!(
            zb_liquid >= g.nx - 4,
            "Zhu–Bridson draws the gap as liquid ({zb_liquid} of {} cells)",
            g.nx
        );
        // with the bound every gap cell is air
        for &k in &gap_cells {
            assert!(phi_b.data[k] >= 0.0, "gap cell {k}: phi {}", phi_b.data[k]);
        }
        // away from the gap nothing changes sides: every cell of the pool's bulk, more
        // than a cell below its surface, stays liquid (its centres have a particle within
        // 0.36 cells)
        for k in 0..g.cells() {
            let y = (k / g.nx) as f32 + 0.5;
            if y < 6.0 {
                assert!(phi_b.data[k] < 0.0, "cell {k}: phi {}", phi_b.data[k]);
            }
        }
        // a single pool seeded 8 cells deep (no slab): the same cells liquid, and the
        // surface, where φ crosses zero between the centres of rows 7 and 8, nearer the
        // seeded 8 cells and not below it by more than 0.05 (Zhu–Bridson alone: 8.075
        // cells; with a bound of 0.7 cells 8.061, of 0.6 cells 7.977)
        let (_, phi_zb, _) = two_surfaces(30.0, &zb);
        let (_, phi_b, _) = two_surfaces(30.0, &bound);
        let crossing = |phi: &Field2<f32>, i: usize| {
            let (a, b) = (phi.at(i, 7), phi.at(i, 8));
            assert!(a < 0.0 && b >= 0.0, "column {i}: {a}, {b}");
            7.5 + a / (a - b)
        };
        for k in 0..g.cells() {
            assert_eq!(phi_zb.data[k] < 0.0, phi_b.data[k] < 0.0, "cell {k}");
        }
        for i in 0..g.nx {
            let (h_zb, h_b) = (crossing(&phi_zb, i), crossing(&phi_b, i));
            assert!(
                h_b > 7.95 && (h_b - 8.0).abs() < (h_zb - 8.0).abs(),
                "column {i}: surface at {h_b} cells with the bound, {h_zb} without"
            );
        }
    }

    #[test]
    fn sweeping_gives_unit_gradient_away_from_the_surface() {
        let g = GridSize {
            nx: 32,
            ny: 32,
            dx: 0.1,
        };
        let mut phi = Field2::new(g.nx, g.ny, 0.0);
        for j in 0..g.ny {
            for i in 0..g.nx {
                // correct sign, wrong magnitude
                let y = (j as f32 + 0.5) * g.dx;
                phi.set(i, j, if y < 1.62 { -0.01 } else { 0.01 });
            }
        }
        // keep the crossing exact
        for i in 0..g.nx {
            phi.set(i, 15, 1.55 - 1.62);
            phi.set(i, 16, 1.65 - 1.62);
        }
        fast_sweep(&g, Region::full(&g), 100.0, &mut phi);
        for j in 0..g.ny {
            let y = (j as f32 + 0.5) * g.dx;
            assert!((phi.at(7, j) - (y - 1.62)).abs() < 1e-4, "row {j}");
        }
    }

    #[test]
    fn locked_sweeps_are_the_plain_sweeps_bit_for_bit() {
        let mut seed = 11u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        for trial in 0..24 {
            let g = GridSize {
                nx: 8 + (rnd() * 40.0) as usize,
                ny: 8 + (rnd() * 40.0) as usize,
                dx: 0.02,
            };
            // a union of random disks, its distances perturbed, plus scattered specks
            // (cells of their own sign: spray), so fronts meet from every side
            let disks: Vec<(f32, f32, f32)> = (0..1 + (rnd() * 5.0) as usize)
                .map(|_| {
                    (
                        rnd() * g.width(),
                        rnd() * g.height(),
                        rnd() * 0.3 * g.width(),
                    )
                })
                .collect();
            let mut phi = Field2::new(g.nx, g.ny, 0.0);
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let (x, y) = ((i as f32 + 0.5) * g.dx, (j as f32 + 0.5) * g.dx);
                    let mut v = disks
                        .iter()
                        .map(|&(cx, cy, r)| ((x - cx).powi(2) + (y - cy).powi(2)).sqrt() - r)
                        .fold(f32::INFINITY, f32::min);
                    v *= 0.5 + rnd();
                    if rnd() < 0.03 {
                        v = -0.4 * g.dx * rnd();
                    }
                    phi.set(i, j, v);
                }
            }
            // the whole grid, or a sub-region (the level set's active region)
            let region = if trial % 2 == 0 {
                Region::full(&g)
            } else {
                let i0 = (rnd() * g.nx as f32 * 0.4) as usize;
                let j0 = (rnd() * g.ny as f32 * 0.4) as usize;
                Region {
                    i0,
                    i1: g.nx - (rnd() * (g.nx - i0 - 1) as f32 * 0.5) as usize,
                    j0,
                    j1: g.ny - (rnd() * (g.ny - j0 - 1) as f32 * 0.5) as usize,
                }
            };
            // the default cap (beyond any distance) and a tight one that clips
            let cap = if trial % 3 == 0 {
                3.0 * g.dx
            } else {
                (g.nx + g.ny) as f32 * g.dx
            };
            let (mut a, mut b) = (phi.clone(), phi);
            fast_sweep(&g, region, cap, &mut a);
            fast_sweep_plain(&g, region, cap, &mut b);
            for (k, (x, y)) in a.data.iter().zip(&b.data).enumerate() {
                assert_eq!(
                    x.to_bits(),
                    y.to_bits(),
                    "trial {trial}: cell {k}: {x} vs {y}"
                );
            }
        }
    }
}
