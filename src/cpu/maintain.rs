//! Particle maintenance between frames: separation (no two particles on one point) and
//! reseeding (particles per liquid cell kept within a band, the total held steady).
//!
//! Both read cell-sorted particles ([`super::bins`]) and write a new particle buffer (no
//! in-place update while neighbours are read), so the result is the same for any thread
//! count.
//!
//! Sources: Bridson, *Fluid Simulation for Computer Graphics* (2nd ed.), §7.3–7.4 (particle
//! reseeding and keeping particles apart); the seed paper's §4.2 (its corner collapse, which
//! these two fix); Ando & Tsuruno 2011 for the pairwise push used in separation.

use super::bins::{cell_of, Bins};
use super::interp::{floor_isize, lanes8, sample_bilinear_grad};
use super::particles::{push_inside_box, push_out_of_solid};
use super::transfer::grid_velocity;
use crate::grid::{CellKind, Field2, GridSize, MacVel, U_FACE, V_FACE};
use crate::state::Particles;
use rayon::prelude::*;
use wide::{f32x8, CmpGt, CmpLt, CmpNe};

/// Settings of the maintenance stages.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaintainParams {
    /// Nominal particles per cell `n₀`.
    pub per_cell: usize,
    /// Separation radius as a fraction of the nominal spacing `dx/√n₀` (0 = off).
    pub separation: f32,
    /// Whether reseeding runs.
    pub reseed: bool,
    /// A deep liquid cell (centre at least one cell below the surface) with fewer than
    /// `reseed_low · n₀` particles is topped up to `n₀`.
    pub reseed_low: f32,
    /// A cell with more than `reseed_high · n₀` particles is thinned to that count.
    pub reseed_high: f32,
    /// Particle count the reseeding holds (the initial count): additions never take the
    /// total above it.
    pub target_count: usize,
    /// Seed of the reseeding jitter.
    pub seed: u64,
}

impl Default for MaintainParams {
    fn default() -> Self {
        MaintainParams {
            per_cell: 4,
            separation: 0.8,
            reseed: true,
            reseed_low: 0.5,
            reseed_high: 2.0,
            target_count: 0,
            seed: 0,
        }
    }
}

/// What reseeding did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReseedStats {
    /// Particles added in sparse cells.
    pub added: usize,
    /// Particles removed from crowded cells.
    pub removed: usize,
}

/// How [`reseed_particles`] left its output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reseeded {
    /// Nothing added or removed: `dst` is untouched, and `src` with its bins stands.
    Unchanged,
    /// `dst` holds the result, sorted by cell, with the bins describing it.
    Sorted,
    /// `dst` holds the result with the new particles last (one rounded into a
    /// neighbouring cell); the bins are as they were, and the caller sorts.
    Appended,
}

/// A reproducible number in `[0, 1)` from a key (the reseeding jitter; `hash01_64` in
/// `shaders/reseed_add.wgsl` is the same on 32-bit pairs).
#[inline]
pub fn hash01(seed: u64, key: u64) -> f32 {
    let mut z = seed ^ key.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 24) as f32
}

/// A number in `[0, 1)` from a pair of particle indices (the same 32-bit mix as
/// `pair_hash` in `shaders/maintain.wgsl`).
#[inline]
pub fn pair_hash(a: u32, b: u32) -> f32 {
    let mut h = a.wrapping_mul(0x9E37_79B1) ^ b.wrapping_mul(0x85EB_CA77).wrapping_add(0x27D4_EB2F);
    h ^= h >> 15;
    h = h.wrapping_mul(0xC2B2_AE3D);
    h ^= h >> 13;
    h = h.wrapping_mul(0x27D4_EB2F);
    h ^= h >> 16;
    (h >> 8) as f32 / (1u32 << 24) as f32
}

/// The direction particle `k` leaves particle `l` in when the two sit on one point: a
/// unit vector hashed from the pair, opposite for the two.
fn pair_direction(k: usize, l: usize) -> (f32, f32) {
    let (a, b) = if k < l { (k, l) } else { (l, k) };
    let ang = std::f32::consts::TAU * pair_hash(a as u32, b as u32);
    let s = if k < l { 1.0 } else { -1.0 };
    (s * ang.cos(), s * ang.sin())
}

/// Pushes apart particles closer than `r = separation · dx/√n₀`: each particle moves by
/// `¼ (r − d)` away from every neighbour at distance `d < r` (so a pair closes half its
/// overlap per call), then back inside the walls and out of solids. Particles on one point
/// separate along a direction hashed from the pair. `src` must be sorted by cell with
/// `bins`; the result goes to `dst` (velocities copied).
///
/// Particle by particle: the cells its neighbours within `r` can lie in are those that
/// `[x − r, x + r] × [y − r, y + r]` touches (2 × 2 cells at the default `r = 0.4 dx`),
/// whose sorted particles are one contiguous range per cell row; each range is tested
/// eight at a time for `d² < r²` straight from the sorted arrays, and the eight lanes'
/// pushes (+0 in the lanes out of reach) are added in lane order. So the neighbours within
/// `r` are pushed in index order (rows upwards, cells left to right), and every particle's
/// sum is that of a plain loop over its neighbours, for any thread count. A chunk holding
/// a pair on one point takes its neighbours one by one.
pub fn separate_particles(
    g: &GridSize,
    src: &Particles,
    bins: &Bins,
    solid_phi: Option<&Field2<f32>>,
    params: &MaintainParams,
    dst: &mut Particles,
) {
    dst.clone_from(src);
    if params.separation <= 0.0 || src.is_empty() {
        return;
    }
    let r = params.separation * g.dx / (params.per_cell.max(1) as f32).sqrt();
    let r2 = r * r;
    // half-width of the window of cells searched (1 % past r: far beyond rounding, so no
    // neighbour is missed)
    let reach = 1.01 * r;
    let inv_dx = 1.0 / g.dx;
    let (xs, ys) = (&src.x, &src.y);
    let n = xs.len();
    let br = bins.region;
    // the sorted particles of each band of cell rows are one contiguous range of `dst`
    let mut outs = Vec::new();
    let (mut rest_x, mut rest_y) = (&mut dst.x[..], &mut dst.y[..]);
    let mut at = 0;
    for ja in (br.j0..br.j1).step_by(SEPARATION_BAND_ROWS) {
        let jb = (ja + SEPARATION_BAND_ROWS).min(br.j1);
        let end = bins
            .row_range(br.i0 as isize, br.i1 as isize - 1, jb as isize - 1)
            .end;
        let (hx, tx) = std::mem::take(&mut rest_x).split_at_mut(end - at);
        let (hy, ty) = std::mem::take(&mut rest_y).split_at_mut(end - at);
        outs.push((at, hx, hy));
        (rest_x, rest_y, at) = (tx, ty, end);
    }
    let vr2 = f32x8::splat(r2);
    let (vr, vquarter, vtiny) = (
        f32x8::splat(r),
        f32x8::splat(0.25),
        f32x8::splat(1e-6 * g.dx),
    );
    // each lane's offset from the chunk's first candidate
    let lane_index = f32x8::from([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    // one band per job (see `cpu`'s module doc, "Threads")
    let jobs = outs.into_par_iter().with_max_len(1);
    jobs.for_each(|(first, ox, oy)| {
        for (o, (ox, oy)) in ox.iter_mut().zip(oy.iter_mut()).enumerate() {
            let k = first + o;
            let (px, py) = (xs[k], ys[k]);
            let (vpx, vpy) = (f32x8::splat(px), f32x8::splat(py));
            let (ia, ja) = cell_of(g, inv_dx, px - reach, py - reach);
            let (ib, jb) = cell_of(g, inv_dx, px + reach, py + reach);
            let (mut dx, mut dy) = (0.0f32, 0.0f32);
            // the pushes of the neighbours flagged in `near` (candidates from `q`), one by
            // one: for a chunk holding a pair on one point
            let push_one_by_one = |mut near: i32, q: usize, dx: &mut f32, dy: &mut f32| {
                while near != 0 {
                    let l = q + near.trailing_zeros() as usize;
                    near &= near - 1;
                    let (ex, ey) = (px - xs[l], py - ys[l]);
                    let d = (ex * ex + ey * ey).sqrt();
                    let (nx, ny) = if d > 1e-6 * g.dx {
                        (ex / d, ey / d)
                    } else {
                        pair_direction(k, l)
                    };
                    *dx += 0.25 * (r - d) * nx;
                    *dy += 0.25 * (r - d) * ny;
                }
            };
            for jj in ja..=jb {
                let range = bins.row_range(ia as isize, ib as isize, jj as isize);
                let mut q = range.start;
                while q < range.end {
                    // eight candidates from q (past the range's end: masked off; past the
                    // arrays' end: padded with +∞, which fails d² < r²)
                    let (cx, cy) = if q + 8 <= n {
                        (lanes8(&xs[q..]), lanes8(&ys[q..]))
                    } else {
                        let (mut tx, mut ty) = ([f32::INFINITY; 8], [f32::INFINITY; 8]);
                        tx[..n - q].copy_from_slice(&xs[q..]);
                        ty[..n - q].copy_from_slice(&ys[q..]);
                        (f32x8::from(tx), f32x8::from(ty))
                    };
                    let (ex, ey) = (vpx - cx, vpy - cy);
                    // within r, inside the row's range (the lanes past it hold other cells'
                    // particles) and not the particle itself
                    let near_v = (ex * ex + ey * ey).cmp_lt(vr2)
                        & lane_index.cmp_lt(f32x8::splat((range.end - q) as f32))
                        & lane_index.cmp_ne(f32x8::splat(k.wrapping_sub(q) as f32));
                    let near = near_v.move_mask();
                    if near == 0 {
                        // no neighbour among the eight: their pushes would all be +0
                        q += 8;
                        continue;
                    }
                    let d = (ex * ex + ey * ey).sqrt();
                    if (near_v & d.cmp_gt(vtiny)).move_mask() == near {
                        // every neighbour's push in lane order; the lanes out of reach
                        // are skipped (they would add exactly +0 to a sum that starts at
                        // +0 and so is never −0, which leaves it as it is)
                        let c = vquarter * (vr - d);
                        let px8 = (c * (ex / d)).to_array();
                        let py8 = (c * (ey / d)).to_array();
                        let mut lanes = near;
                        while lanes != 0 {
                            let l = lanes.trailing_zeros() as usize;
                            lanes &= lanes - 1;
                            dx += px8[l];
                            dy += py8[l];
                        }
                    } else {
                        push_one_by_one(near, q, &mut dx, &mut dy);
                    }
                    q += 8;
                }
            }
            let (mut nx, mut ny) = push_inside_box(g, px + dx, py + dy);
            if let Some(s) = solid_phi {
                (nx, ny) = push_out_of_solid(g, s, nx, ny);
            }
            *ox = nx;
            *oy = ny;
        }
    });
}

/// Cell rows per parallel work item of [`separate_particles`] (fixed, so the split does
/// not depend on the thread count; the result does not depend on it either way).
const SEPARATION_BAND_ROWS: usize = 4;

/// The cell's particle indices to drop, thinning it to `keep`: repeatedly the particle of
/// the closest pair with the higher index (the most redundant one) — of the pairs at the
/// smallest distance the first in index order, and the cell's first particle if no
/// distance is below +∞ (non-finite positions).
///
/// Each particle keeps its nearest later neighbour (the first on ties), so a step finds
/// the closest pair in one pass and recomputes only the neighbours of those that pointed
/// at the dropped particle: O(n²) for the cell instead of O(n²) per dropped particle, and
/// the same choices as comparing every pair at every step (tested against that loop).
fn thin_cell(src: &Particles, range: std::ops::Range<usize>, keep: usize) -> Vec<usize> {
    let first = range.start;
    let n = range.len();
    let d2 = |a: usize, b: usize| {
        let (p, q) = (first + a, first + b);
        (src.x[p] - src.x[q]).powi(2) + (src.y[p] - src.y[q]).powi(2)
    };
    let mut alive = vec![true; n];
    // the nearest alive particle after `a` and its squared distance (+∞ and `n` if none)
    let nearest_after = |a: usize, alive: &[bool]| {
        let mut best = (f32::INFINITY, n);
        for (b, _) in alive.iter().enumerate().skip(a + 1).filter(|(_, &x)| x) {
            let d = d2(a, b);
            if d < best.0 {
                best = (d, b);
            }
        }
        best
    };
    let mut next: Vec<(f32, usize)> = (0..n).map(|a| nearest_after(a, &alive)).collect();
    let mut dropped = vec![];
    for _ in keep..n {
        let mut best = (f32::INFINITY, n);
        for (a, &(d, b)) in next.iter().enumerate() {
            if alive[a] && d < best.0 {
                best = (d, b);
            }
        }
        let gone = if best.1 < n {
            best.1
        } else {
            alive.iter().position(|&x| x).unwrap_or(0)
        };
        alive[gone] = false;
        dropped.push(first + gone);
        for a in 0..gone {
            if alive[a] && next[a].1 == gone {
                next[a] = nearest_after(a, &alive);
            }
        }
    }
    dropped
}

/// Reseeding (Bridson §7.4): cells holding more than `reseed_high · n₀` particles (liquid
/// or not: a dense sheet whose cell centre lies outside the level set is crowded too) are
/// thinned to that count; deep liquid cells (`phi ≤ −dx` at the centre) holding fewer
/// than `reseed_low · n₀` are topped up to `n₀` with stratified, seeded-jittered particles
/// carrying the interpolated grid velocity (and, for APIC, the grid's velocity gradient).
/// Additions are limited so the total never exceeds `target_count`; sparse cells are
/// served emptiest first. `src` must be sorted by cell with `bins`; the result goes to
/// `dst`. `frame` varies the jitter from call to call.
///
/// `dst` comes out sorted by cell, with `bins` describing it ([`Reseeded::Sorted`]): each
/// cell's kept particles in order, then its new ones — what the stable sort of the kept
/// particles followed by the new ones gives, without the sort. Should a new particle's
/// position round into a neighbouring cell, the new particles are appended instead and
/// the bins left as they were ([`Reseeded::Appended`]: the caller sorts). When no cell
/// needs a change, `dst` is not written ([`Reseeded::Unchanged`]: `src` is the result).
#[allow(clippy::too_many_arguments)]
pub fn reseed_particles(
    g: &GridSize,
    src: &Particles,
    bins: &mut Bins,
    phi: &Field2<f32>,
    kinds: &Field2<CellKind>,
    vel: &MacVel,
    params: &MaintainParams,
    frame: u64,
    dst: &mut Particles,
) -> (ReseedStats, Reseeded) {
    let n0 = params.per_cell.max(1);
    let high = ((params.reseed_high * n0 as f32).round() as usize).max(n0);
    let low = (params.reseed_low * n0 as f32).round() as usize;
    let r = bins.region;
    let mut drop = vec![false; src.len()];
    let mut removed = 0usize;
    let mut sparse: Vec<(usize, usize, usize)> = vec![]; // (count, i, j)
    for j in r.j0..r.j1 {
        for i in r.i0..r.i1 {
            let range = bins.row_range(i as isize, i as isize, j as isize);
            let n = range.len();
            if n > high {
                for k in thin_cell(src, range, high) {
                    drop[k] = true;
                    removed += 1;
                }
            } else if n < low && kinds.at(i, j) == CellKind::Liquid && phi.at(i, j) <= -g.dx {
                sparse.push((n, i, j));
            }
        }
    }
    sparse.sort();
    let mut budget = (params.target_count + removed).saturating_sub(src.len());
    // the new particles, cell by cell in the sparse cells' order
    let mut fresh = Particles::default();
    let has_vel = src.has_velocity();
    let has_c = src.has_affine();
    let s = (n0 as f64).sqrt().ceil() as usize;
    let inv_dx = 1.0 / g.dx;
    // (region-local cell, first new particle, count), and whether every new particle lies
    // in the cell it was made for (in f32, a jittered position can round onto the next)
    let mut groups: Vec<(usize, usize, usize)> = vec![];
    let mut in_their_cells = true;
    for &(n, i, j) in &sparse {
        let want = (n0 - n).min(budget);
        if want == 0 {
            break;
        }
        budget -= want;
        groups.push(((j - r.j0) * (r.i1 - r.i0) + (i - r.i0), fresh.len(), want));
        for q in 0..want {
            let key = ((((frame << 20) ^ j as u64) << 20 ^ i as u64) << 8) ^ q as u64;
            let sub = q % (s * s);
            let (a, b) = (sub % s, sub / s);
            let jx = hash01(params.seed, 2 * key);
            let jy = hash01(params.seed, 2 * key + 1);
            let x = (i as f32 + (a as f32 + jx) / s as f32) * g.dx;
            let y = (j as f32 + (b as f32 + jy) / s as f32) * g.dx;
            in_their_cells &= cell_of(g, inv_dx, x, y) == (i, j);
            fresh.x.push(x);
            fresh.y.push(y);
            if has_vel {
                let (u, v) = grid_velocity(vel, inv_dx, x, y);
                fresh.vx.push(u);
                fresh.vy.push(v);
            }
            if has_c {
                let (_, gu) = sample_bilinear_grad(&vel.u, U_FACE, inv_dx, x, y);
                let (_, gv) = sample_bilinear_grad(&vel.v, V_FACE, inv_dx, x, y);
                fresh.c[0].push(gu[0]);
                fresh.c[1].push(gu[1]);
                fresh.c[2].push(gv[0]);
                fresh.c[3].push(gv[1]);
            }
        }
    }
    let added = fresh.len();
    let stats = ReseedStats { added, removed };
    if added == 0 && removed == 0 {
        return (stats, Reseeded::Unchanged);
    }
    dst.x.clear();
    dst.y.clear();
    dst.vx.clear();
    dst.vy.clear();
    for c in dst.c.iter_mut() {
        c.clear();
    }
    let copy = |dst: &mut Particles, from: &Particles, range: std::ops::Range<usize>| {
        dst.x.extend_from_slice(&from.x[range.clone()]);
        dst.y.extend_from_slice(&from.y[range.clone()]);
        if has_vel {
            dst.vx.extend_from_slice(&from.vx[range.clone()]);
            dst.vy.extend_from_slice(&from.vy[range.clone()]);
        }
        if has_c {
            for (d, s) in dst.c.iter_mut().zip(from.c.iter()) {
                d.extend_from_slice(&s[range.clone()]);
            }
        }
    };
    // The kept particles in order, as runs between the dropped ones, with each cell's new
    // particles after its kept ones: the stable sort by cell of the kept particles
    // followed by the new ones (the kept ones are sorted, and each cell's new ones come
    // in order). Where a new particle rounded into another cell, the new ones go last
    // and the caller sorts.
    groups.sort_unstable();
    let mut inserts = groups.iter().peekable();
    let next_drop = |from: usize| (from..src.len()).find(|&l| drop[l]).unwrap_or(src.len());
    let (mut k, mut dropped_at) = (0, next_drop(0));
    loop {
        // the next event: the end of a cell that gains particles (before a dropped
        // particle at the same slot, which belongs to the next cell), or a dropped one
        let insert_at = inserts
            .peek()
            .filter(|_| in_their_cells)
            .map(|&&(cell, _, _)| bins.start[cell + 1] as usize);
        match insert_at {
            Some(at) if at <= dropped_at => {
                copy(dst, src, k..at);
                k = at;
                let &(_, first, count) = inserts.next().unwrap();
                copy(dst, &fresh, first..first + count);
            }
            _ if dropped_at == src.len() => {
                copy(dst, src, k..src.len());
                break;
            }
            _ => {
                copy(dst, src, k..dropped_at);
                k = dropped_at + 1;
                dropped_at = next_drop(k);
            }
        }
    }
    if !in_their_cells {
        copy(dst, &fresh, 0..added);
        return (stats, Reseeded::Appended);
    }
    // the bins of the new order: each cell's count changes by what it gained or lost
    let mut delta = vec![0i64; r.cells()];
    for &(cell, _, count) in &groups {
        delta[cell] += count as i64;
    }
    for (kk, _) in drop.iter().enumerate().filter(|(_, &d)| d) {
        // the cell holding sorted slot kk
        let cell = bins.start.partition_point(|&st| st as usize <= kk) - 1;
        delta[cell] -= 1;
    }
    let mut acc = 0i64;
    let mut next = bins.start[0];
    for (c, d) in delta.iter().enumerate() {
        let count = (bins.start[c + 1] - next) as i64 + d;
        next = bins.start[c + 1];
        bins.start[c] = acc as u32;
        acc += count;
    }
    bins.start[r.cells()] = acc as u32;
    debug_assert_eq!(acc as usize, dst.len());
    (stats, Reseeded::Sorted)
}

/// [`coincident_particles`] for particles sorted by cell with `bins`: the same count (the
/// same lattice keys, the same equality), found by comparing each particle's key with
/// those of its own cell only — particles with one key lie within `eps` of each other, so
/// only a particle closer than `4 eps` to its cell's edge (about 1.6 % of them) also looks
/// at the eight cells around. Rows of cells in parallel (an integer sum: any split gives
/// the same count). Particles outside the box or not finite (where the keys' 32-bit
/// lattice could wrap), or an `eps` that is not small against a cell, take the general
/// [`coincident_particles`].
pub fn coincident_particles_binned(g: &GridSize, p: &Particles, bins: &Bins, eps: f32) -> usize {
    let n = p.len();
    if n < 2 {
        return 0;
    }
    let eps_small = 4.0 * eps < g.dx;
    if !eps_small {
        return coincident_particles(p, eps);
    }
    let (w, h) = (g.width(), g.height());
    let inv = 1.0 / eps;
    let inv_dx = 1.0 / g.dx;
    // a particle this far (in cells) from its cell's edges has every particle of its key
    // in its own cell
    let margin = 4.0 * eps * inv_dx;
    let br = bins.region;
    let bw = br.i1 - br.i0;
    let row = |j: usize| -> Option<usize> {
        let mut count = 0;
        // the keys of the cell's particles (and, in a crowded cell, sorted)
        let mut keys = Vec::new();
        let mut sorted = Vec::new();
        let starts = &bins.start[(j - br.j0) * bw..=(j - br.j0 + 1) * bw];
        for (c, s) in starts.windows(2).enumerate() {
            let own = s[0] as usize..s[1] as usize;
            if own.is_empty() {
                continue;
            }
            let i = br.i0 + c;
            keys.clear();
            for k in own.clone() {
                let (x, y) = (p.x[k], p.y[k]);
                if !((0.0..=w).contains(&x) && (0.0..=h).contains(&y)) {
                    return None;
                }
                keys.push(lattice_key(x, y, inv));
            }
            // a crowded cell (a collapse piles thousands into one) looks its keys up in a
            // sorted copy instead of comparing every pair
            sorted.clear();
            if keys.len() > SORT_KEYS_ABOVE {
                sorted.extend_from_slice(&keys);
                sorted.sort_unstable();
            }
            for (a, k) in own.enumerate() {
                let key = keys[a];
                let (fx, fy) = (p.x[k] * inv_dx - i as f32, p.y[k] * inv_dx - j as f32);
                let shared = if fx > margin && fx < 1.0 - margin && fy > margin && fy < 1.0 - margin
                {
                    if sorted.is_empty() {
                        keys.iter().enumerate().any(|(b, &kb)| b != a && kb == key)
                    } else {
                        // `key` is in `sorted`: shared when it is there twice
                        let first = sorted.partition_point(|&kb| kb < key);
                        sorted.get(first + 1) == Some(&key)
                    }
                } else {
                    let (i, j) = (i as isize, j as isize);
                    (j - 1..=j + 1).any(|jj| {
                        bins.row_range(i - 1, i + 1, jj)
                            .any(|l| l != k && lattice_key(p.x[l], p.y[l], inv) == key)
                    })
                };
                count += shared as usize;
            }
        }
        Some(count)
    };
    match (br.j0..br.j1)
        .into_par_iter()
        // two rows per job (see `cpu`'s module doc, "Threads"); the count is exact
        .with_max_len(2)
        .map(row)
        .sum::<Option<usize>>()
    {
        Some(count) => count,
        // somewhere outside the box or not finite
        None => coincident_particles(p, eps),
    }
}

/// Particles in one cell above which [`coincident_particles_binned`] sorts the cell's keys
/// (below it, comparing every pair is cheaper).
const SORT_KEYS_ABOVE: usize = 32;

/// The lattice point of spacing `1/inv` (m) nearest `(x, y)` as one `u64` (32 bits per
/// axis: positions inside the box are far below 2³¹ lattice steps); only equality matters.
#[inline]
fn lattice_key(x: f32, y: f32, inv: f32) -> u64 {
    let kx = floor_isize(x * inv + 0.5) as i32 as u32 as u64;
    let ky = floor_isize(y * inv + 0.5) as i32 as u32 as u64;
    (kx << 32) | ky
}

/// Particles sharing a position with another: positions are snapped to a lattice of
/// spacing `eps` (m) and every particle whose lattice point holds another is counted.
/// The lattice keys are partitioned by a hash of the key into about one bucket per
/// particle (a counting sort: equal keys share a bucket), and only each bucket's few keys
/// are sorted — O(n) on average, and a total collapse (the seed's failure: every particle
/// in one bucket) is one O(n log n) sort, still cheap to detect.
pub fn coincident_particles(p: &Particles, eps: f32) -> usize {
    let n = p.len();
    if n < 2 {
        return 0;
    }
    let inv = 1.0 / eps;
    let keys: Vec<u64> =
        p.x.par_iter()
            .zip(&p.y)
            .map(|(&x, &y)| lattice_key(x, y, inv))
            .collect();
    let bits = n.next_power_of_two().trailing_zeros().max(1);
    // Fibonacci hashing: the top `bits` bits of key · 2⁶⁴/φ
    let bucket = |k: u64| (k.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - bits)) as usize;
    let mut start = vec![0u32; (1 << bits) + 1];
    for &k in &keys {
        start[bucket(k) + 1] += 1;
    }
    for b in 0..1 << bits {
        start[b + 1] += start[b];
    }
    let mut cursor = start.clone();
    let mut grouped = vec![0u64; n];
    for &k in &keys {
        let b = bucket(k);
        grouped[cursor[b] as usize] = k;
        cursor[b] += 1;
    }
    let mut count = 0;
    for b in 0..1 << bits {
        let group = &mut grouped[start[b] as usize..start[b + 1] as usize];
        if group.len() < 2 {
            continue;
        }
        if group.len() <= 8 {
            // a bucket holds one or two keys on average: count the keys another key of the
            // bucket equals, pair by pair, without sorting
            count += (0..group.len())
                .filter(|&a| (0..group.len()).any(|b| b != a && group[b] == group[a]))
                .count();
            continue;
        }
        group.sort_unstable();
        let mut k = 0;
        while k < group.len() {
            let mut l = k + 1;
            while l < group.len() && group[l] == group[k] {
                l += 1;
            }
            if l - k > 1 {
                count += l - k;
            }
            k = l;
        }
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::bins::sort_by_cell;

    fn grid() -> GridSize {
        GridSize {
            nx: 8,
            ny: 8,
            dx: 0.1,
        }
    }

    fn sorted(g: &GridSize, mut p: Particles) -> (Particles, Bins) {
        let mut dst = Particles::default();
        let mut bins = Bins::default();
        sort_by_cell(g, &mut p, &mut dst, &mut bins);
        (p, bins)
    }

    #[test]
    fn particles_on_one_point_are_pushed_apart_symmetrically() {
        let g = grid();
        let p = Particles {
            x: vec![0.35; 2],
            y: vec![0.45; 2],
            vx: vec![1.0; 2],
            vy: vec![0.0; 2],
            ..Default::default()
        };
        let (p, bins) = sorted(&g, p);
        let params = MaintainParams::default();
        let mut out = Particles::default();
        separate_particles(&g, &p, &bins, None, &params, &mut out);
        let d = ((out.x[0] - out.x[1]).powi(2) + (out.y[0] - out.y[1]).powi(2)).sqrt();
        let r = 0.8 * 0.1 / 2.0;
        // each moves r/4 away from the other: the pair closes half the overlap
        assert!(
            (d - 0.5 * r).abs() < 1e-5,
            "distance {d}, expected {}",
            0.5 * r
        );
        // the centre of mass stays put, velocities are copied
        assert!(((out.x[0] + out.x[1]) * 0.5 - 0.35).abs() < 1e-6);
        assert!(((out.y[0] + out.y[1]) * 0.5 - 0.45).abs() < 1e-6);
        assert_eq!(out.vx, vec![1.0; 2]);
    }

    #[test]
    fn coincident_particles_are_counted() {
        let p = Particles {
            x: vec![0.1, 0.1, 0.1, 0.3, 0.5],
            y: vec![0.2, 0.2, 0.2, 0.3, 0.5],
            ..Default::default()
        };
        assert_eq!(coincident_particles(&p, 1e-4), 3);
    }

    #[test]
    fn coincidence_counts_match_a_sort_of_all_keys() {
        // reference: sort every lattice key (the same snapping, x·(1/eps) rounded),
        // count the members of runs longer than one
        let reference = |p: &Particles, eps: f32| {
            let inv = 1.0 / eps;
            let mut keys: Vec<(i64, i64)> =
                p.x.iter()
                    .zip(&p.y)
                    .map(|(&x, &y)| {
                        (
                            (x * inv + 0.5).floor() as i64,
                            (y * inv + 0.5).floor() as i64,
                        )
                    })
                    .collect();
            keys.sort();
            let mut n = 0;
            let mut k = 0;
            while k < keys.len() {
                let l = (k..keys.len())
                    .find(|&l| keys[l] != keys[k])
                    .unwrap_or(keys.len());
                if l - k > 1 {
                    n += l - k;
                }
                k = l;
            }
            n
        };
        let mut t = 0.123_f32;
        let mut next = || {
            t = (t * 9.17 + 0.41) % 1.0;
            t
        };
        let mut p = Particles::default();
        for k in 0..5000 {
            let (x, y) = (next() * 2.56, next() * 2.56);
            // every 7th particle lands on an earlier one (within a tenth of a lattice step)
            let (x, y) = if k % 7 == 6 {
                (p.x[k / 2] + 1e-6, p.y[k / 2])
            } else {
                (x, y)
            };
            p.x.push(x);
            p.y.push(y);
        }
        let eps = 1e-3 * 0.02;
        let n = coincident_particles(&p, eps);
        assert!(n > 1000, "{n}");
        assert_eq!(n, reference(&p, eps));
        // the seed's collapse: everything on one point
        let all = Particles {
            x: vec![1.0; 3000],
            y: vec![0.5; 3000],
            ..Default::default()
        };
        assert_eq!(coincident_particles(&all, eps), 3000);
        assert_eq!(coincident_particles(&Particles::default(), eps), 0);
        // the cell-by-cell count, over particles sorted by cell, is the same count: the
        // set above, the collapse, and pairs straddling cell edges (and corners) by less
        // than a lattice step, some sharing their lattice point and some not
        let g = GridSize {
            nx: 128,
            ny: 128,
            dx: 0.02,
        };
        let mut edges = Particles::default();
        for k in 0..4000u64 {
            let (a, b) = (hash01(7, 2 * k), hash01(7, 2 * k + 1));
            let (i, j) = ((a * 127.0) as u32 + 1, (b * 127.0) as u32 + 1);
            let (xe, ye) = (i as f32 * g.dx, j as f32 * g.dx);
            let off = eps * (hash01(8, k) - 0.5) * 1.2;
            let (x, y) = match k % 4 {
                0 => (xe, (b * 2.5) + 0.01),
                1 => ((a * 2.5) + 0.01, ye),
                _ => (xe, ye),
            };
            edges.x.extend([x - off, x + off]);
            edges.y.extend([y + off * (k % 3) as f32, y - off]);
        }
        // and particles on the box's walls and corners
        edges.x.extend([0.0, 0.0, 2.56, 2.56, 2.56, 0.0]);
        edges.y.extend([0.0, 0.0, 2.56, 2.56, 1.0, 1.0]);
        let n_edges = reference(&edges, eps);
        assert!(n_edges > 1000 && n_edges < edges.len(), "{n_edges}");
        // crowded cells (more than `SORT_KEYS_ABOVE`, looked up in sorted keys): 400
        // particles inside cell (10, 10), every fifth on the lattice point of an earlier
        // one, and 40 inside cell (20, 5) at two points
        let mut crowded = Particles::default();
        for k in 0..400usize {
            let (x, y) = if k % 5 == 4 {
                (crowded.x[k / 3], crowded.y[k / 3] + 0.2 * eps)
            } else {
                ((10.1 + 0.8 * next()) * g.dx, (10.1 + 0.8 * next()) * g.dx)
            };
            crowded.x.push(x);
            crowded.y.push(y);
        }
        for k in 0..40 {
            crowded.x.push((20.3 + 0.4 * (k % 2) as f32) * g.dx);
            crowded.y.push(5.5 * g.dx);
        }
        let n_crowded = reference(&crowded, eps);
        assert!(
            n_crowded >= 40 + 80 && n_crowded < crowded.len(),
            "{n_crowded}"
        );
        for (q, want) in [(p, n), (all, 3000), (edges, n_edges), (crowded, n_crowded)] {
            let (q, bins) = sorted(&g, q);
            assert_eq!(coincident_particles_binned(&g, &q, &bins, eps), want);
        }
        // outside the box or not finite: the general count
        let (out, bins) = sorted(
            &g,
            Particles {
                x: vec![-1.0, -1.0, f32::NAN, f32::NAN, 0.5],
                y: vec![0.5, 0.5, 0.1, 0.1, 0.5],
                ..Default::default()
            },
        );
        let general = coincident_particles(&out, eps);
        assert_eq!(coincident_particles_binned(&g, &out, &bins, eps), general);
    }

    #[test]
    fn separation_is_a_plain_loop_over_all_pairs_bit_for_bit() {
        // reference: every other particle in index order (the sorted order, so rows
        // upwards and cells left to right), the same expressions; a windowed search that
        // missed a neighbour or met them in another order would differ
        let reference =
            |g: &GridSize, p: &Particles, solid: Option<&Field2<f32>>, m: &MaintainParams| {
                let r = m.separation * g.dx / (m.per_cell.max(1) as f32).sqrt();
                let mut out = p.clone();
                for k in 0..p.len() {
                    let (px, py) = (p.x[k], p.y[k]);
                    let (mut dx, mut dy) = (0.0f32, 0.0f32);
                    for l in 0..p.len() {
                        let (ex, ey) = (px - p.x[l], py - p.y[l]);
                        if l == k || ex * ex + ey * ey >= r * r {
                            continue;
                        }
                        let d = (ex * ex + ey * ey).sqrt();
                        let (nx, ny) = if d > 1e-6 * g.dx {
                            (ex / d, ey / d)
                        } else {
                            pair_direction(k, l)
                        };
                        dx += 0.25 * (r - d) * nx;
                        dy += 0.25 * (r - d) * ny;
                    }
                    let (mut nx, mut ny) = push_inside_box(g, px + dx, py + dy);
                    if let Some(s) = solid {
                        (nx, ny) = push_out_of_solid(g, s, nx, ny);
                    }
                    (out.x[k], out.y[k]) = (nx, ny);
                }
                out
            };
        let g = GridSize {
            nx: 12,
            ny: 9,
            dx: 0.1,
        };
        // a solid disk in the middle of the box
        let mut solid = Field2::new(g.nx, g.ny, 0.0f32);
        for j in 0..g.ny {
            for i in 0..g.nx {
                let (x, y) = ((i as f32 + 0.5) * g.dx, (j as f32 + 0.5) * g.dx);
                solid.set(i, j, ((x - 0.6).hypot(y - 0.45) - 0.15).max(-0.3));
            }
        }
        for case in 0..12u64 {
            // clumps, coincident pairs, particles on cell edges and near the walls
            let mut p = Particles::default();
            let n = 150 + 40 * case as usize;
            for k in 0..n as u64 {
                let (a, b) = (hash01(case, 2 * k), hash01(case, 2 * k + 1));
                let (x, y) = match k % 5 {
                    0 => (0.3 + 0.02 * a, 0.3 + 0.02 * b),
                    1 => ((1 + k % 11) as f32 * g.dx, 0.9 * b),
                    2 => (1.2 * a, 0.005 * b),
                    3 if k > 3 => (p.x[k as usize - 3], p.y[k as usize - 3]),
                    _ => (1.2 * a, 0.9 * b),
                };
                p.x.push(x);
                p.y.push(y);
                p.vx.push(a);
                p.vy.push(b);
            }
            let (p, bins) = sorted(&g, p);
            let m = MaintainParams {
                separation: [0.8, 1.0, 0.3][case as usize % 3],
                per_cell: [4, 1, 2, 4][case as usize % 4],
                ..MaintainParams::default()
            };
            let s = (case % 2 == 1).then_some(&solid);
            let mut out = Particles::default();
            separate_particles(&g, &p, &bins, s, &m, &mut out);
            let want = reference(&g, &p, s, &m);
            assert_eq!(out.x, want.x, "case {case}");
            assert_eq!(out.y, want.y, "case {case}");
            assert_eq!(out.vx, p.vx);
        }
    }

    #[test]
    fn well_spaced_particles_do_not_move() {
        let g = grid();
        let mut p = Particles::default();
        for j in 0..4 {
            for i in 0..4 {
                p.x.push(0.2 + 0.05 * i as f32 + 0.025);
                p.y.push(0.2 + 0.05 * j as f32 + 0.025);
            }
        }
        let (p, bins) = sorted(&g, p);
        let mut out = Particles::default();
        separate_particles(&g, &p, &bins, None, &MaintainParams::default(), &mut out);
        assert_eq!(out.x, p.x);
        assert_eq!(out.y, p.y);
    }

    #[test]
    fn reseeding_moves_particles_from_crowded_to_sparse_cells_and_keeps_the_count() {
        let g = grid();
        let mut kinds = Field2::new(8, 8, CellKind::Air);
        let mut phi = Field2::new(8, 8, 1.0f32);
        for j in 0..8 {
            for i in 0..8 {
                kinds.set(i, j, CellKind::Liquid);
                phi.set(i, j, -0.5);
            }
        }
        // 4 per cell everywhere, except cell (2,2) holds 20 and (5,5) none
        let mut p = Particles::default();
        for j in 0..8 {
            for i in 0..8 {
                let n = match (i, j) {
                    (2, 2) => 20,
                    (5, 5) => 0,
                    _ => 4,
                };
                for q in 0..n {
                    p.x.push((i as f32 + 0.1 + 0.8 * (q as f32 / 20.0)) * 0.1);
                    p.y.push((j as f32 + 0.5) * 0.1);
                }
            }
        }
        let target = p.len();
        p.vx = vec![0.0; target];
        p.vy = vec![0.0; target];
        let (p, bins) = sorted(&g, p);
        let mut vel = MacVel::zeros(&g);
        vel.u.data.iter_mut().for_each(|u| *u = 2.0);
        let params = MaintainParams {
            target_count: target,
            ..Default::default()
        };
        let mut out = Particles::default();
        let (old, mut bins) = (p.clone(), bins);
        let (st, how) =
            reseed_particles(&g, &p, &mut bins, &phi, &kinds, &vel, &params, 1, &mut out);
        assert_eq!(st.removed, 12, "20 thinned to 8");
        assert_eq!(st.added, 4, "the empty cell topped up to 4");
        assert!(out.len() <= target);
        // the output is in cell order and the bins describe it: what a sort gives
        assert_eq!(how, Reseeded::Sorted);
        let (resorted, rebinned) = sorted(&g, out.clone());
        assert_eq!((&resorted.x, &resorted.y), (&out.x, &out.y));
        assert_eq!(
            (bins.region, &bins.start),
            (rebinned.region, &rebinned.start)
        );
        // each cell's kept particles in their old order, then its new ones
        let kept: Vec<(f32, f32)> = old.x.iter().copied().zip(old.y.iter().copied()).collect();
        let mut last = 0;
        for k in bins.row_range(2, 2, 2) {
            let at = kept
                .iter()
                .position(|&q| q == (out.x[k], out.y[k]))
                .unwrap();
            assert!(at >= last, "kept particles stay in order");
            last = at;
        }
        assert_eq!(bins.count(2, 2), 8);
        assert_eq!(bins.count(5, 5), 4);
        // new particles carry the grid velocity
        for k in bins.row_range(5, 5, 5) {
            assert!((out.vx[k] - 2.0).abs() < 1e-6 && out.vy[k].abs() < 1e-6);
        }
    }

    /// [`thin_cell`]'s rule written out: compare every alive pair at every step.
    fn thin_cell_every_pair(
        src: &Particles,
        range: std::ops::Range<usize>,
        keep: usize,
    ) -> Vec<usize> {
        let mut alive: Vec<usize> = range.collect();
        let mut dropped = vec![];
        while alive.len() > keep {
            let mut best = (f32::INFINITY, 0usize);
            for a in 0..alive.len() {
                for b in a + 1..alive.len() {
                    let (p, q) = (alive[a], alive[b]);
                    let d = (src.x[p] - src.x[q]).powi(2) + (src.y[p] - src.y[q]).powi(2);
                    if d < best.0 {
                        best = (d, b);
                    }
                }
            }
            dropped.push(alive.remove(best.1));
        }
        dropped
    }

    #[test]
    fn thinning_drops_what_comparing_every_pair_drops() {
        let mut v = 0.61_f32;
        let mut next = || {
            v = (v * 9.17 + 0.31) % 1.0;
            v
        };
        let mut cases = vec![];
        for n in [9, 12, 20, 33] {
            // scattered, on a coarse lattice (many equal distances) and with repeats
            let scattered: Vec<(f32, f32)> = (0..n).map(|_| (next(), next())).collect();
            let lattice: Vec<(f32, f32)> = (0..n)
                .map(|_| ((next() * 4.0).floor() * 0.25, (next() * 4.0).floor() * 0.25))
                .collect();
            cases.push(scattered);
            cases.push(lattice);
        }
        cases.push(vec![(0.5, 0.5); 12]);
        let mut odd = vec![(f32::NAN, 0.1), (f32::INFINITY, 0.2), (0.3, 0.3)];
        odd.extend((0..8).map(|k| (0.1 * k as f32, f32::NAN)));
        cases.push(odd);
        cases.push(vec![(f32::NAN, f32::NAN); 10]);
        for (c, pts) in cases.iter().enumerate() {
            let mut p = Particles::default();
            // a particle before the cell's range, so the indices are offset
            p.x.push(9.0);
            p.y.push(9.0);
            for &(x, y) in pts {
                p.x.push(x);
                p.y.push(y);
            }
            for keep in [8, 4, 1] {
                let range = 1..p.len();
                assert_eq!(
                    thin_cell(&p, range.clone(), keep),
                    thin_cell_every_pair(&p, range, keep),
                    "case {c}, keep {keep}"
                );
            }
        }
    }

    #[test]
    fn reseeding_adds_nothing_beyond_the_target_count() {
        let g = grid();
        let mut kinds = Field2::new(8, 8, CellKind::Liquid);
        kinds.data.iter_mut().for_each(|k| *k = CellKind::Liquid);
        let phi = Field2::new(8, 8, -1.0f32);
        let mut p = Particles::default();
        p.x.push(0.05);
        p.y.push(0.05);
        let (p, mut bins) = sorted(&g, p);
        let params = MaintainParams {
            target_count: 3,
            ..Default::default()
        };
        let mut out = Particles::default();
        let vel = MacVel::zeros(&g);
        let (st, how) =
            reseed_particles(&g, &p, &mut bins, &phi, &kinds, &vel, &params, 0, &mut out);
        assert_eq!(st.added, 2);
        assert_eq!(out.len(), 3);
        assert_eq!(how, Reseeded::Sorted);
        let (_, rebinned) = sorted(&g, out.clone());
        assert_eq!(
            (bins.region, &bins.start),
            (rebinned.region, &rebinned.start)
        );
    }
}
