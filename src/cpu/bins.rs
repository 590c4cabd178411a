//! Particles binned by cell: a stable counting sort each step.
//!
//! Sorting makes the particles of a cell, or of a row of cells, one contiguous range,
//! keeps neighbouring particles together in memory, and fixes the summation order of every
//! particle-to-grid sum (particle-index order), so results do not depend on the thread
//! count. The sort writes into a second particle buffer and
//! the two are swapped (no in-place permutation).

use super::interp::clamped_floor;
use crate::grid::{GridSize, Region};
use crate::state::Particles;
use std::ops::Range;

/// Where each cell's particles sit in the sorted arrays.
#[derive(Clone, Debug, Default)]
pub struct Bins {
    /// The cells that hold particles (bounding region of all particles).
    pub region: Region,
    /// `start[k]..start[k+1]` are the particles of region-local cell `k` (row-major).
    pub start: Vec<u32>,
    // The sort's scratch, kept so a sort allocates nothing once the sizes settle:
    /// Each particle's cell column `i` and row `j`.
    ci: Vec<u32>,
    cj: Vec<u32>,
    /// Each particle's region-local cell index.
    keys: Vec<u32>,
    /// The next free sorted slot of each cell.
    cursor: Vec<u32>,
    /// The source index of each sorted slot.
    order: Vec<u32>,
}

/// The cell holding position `(x, y)` (m), clamped to the grid.
#[inline]
pub fn cell_of(g: &GridSize, inv_dx: f32, x: f32, y: f32) -> (usize, usize) {
    (
        clamped_floor(x * inv_dx, g.nx - 1),
        clamped_floor(y * inv_dx, g.ny - 1),
    )
}

impl Bins {
    /// Particles of cells `ia..=ib` in row `j` (one contiguous range; clipped to the region).
    #[inline]
    pub fn row_range(&self, ia: isize, ib: isize, j: isize) -> Range<usize> {
        let r = &self.region;
        if j < r.j0 as isize || j >= r.j1 as isize {
            return 0..0;
        }
        let ia = ia.max(r.i0 as isize);
        let ib = ib.min(r.i1 as isize - 1);
        if ia > ib {
            return 0..0;
        }
        let w = r.i1 - r.i0;
        let row = (j as usize - r.j0) * w;
        let a = row + (ia as usize - r.i0);
        let b = row + (ib as usize - r.i0) + 1;
        self.start[a] as usize..self.start[b] as usize
    }

    /// Number of particles in cell `(i, j)`.
    pub fn count(&self, i: usize, j: usize) -> usize {
        self.row_range(i as isize, i as isize, j as isize).len()
    }

    /// The largest number of particles in one cell.
    pub fn max_count(&self) -> usize {
        self.start
            .windows(2)
            .map(|w| (w[1] - w[0]) as usize)
            .max()
            .unwrap_or(0)
    }
}

/// Sorts `src` by cell into `dst` (stable), fills `bins`, then swaps `src` and `dst` so
/// `src` holds the sorted particles. Particles already in cell order stay where they are
/// (`dst` untouched), which is what the stable sort would give.
///
/// Sequential passes over `u32` scratch kept in `bins` (each particle's cell column and
/// row; the bounding region; region-local keys; whether they are already in order; counts;
/// prefix sums; slots): at a few tens of thousands of particles, splitting these passes
/// over threads cost more than it saved (measured). Then one gather per particle array,
/// the arrays side by side on the thread pool (separation stage 0.91–0.96× with two
/// threads, session 21). The element-wise passes are kept apart so they vectorise;
/// counting in the same loop as the keys, or by runs of equal keys, was slower (0.066 and
/// 0.090 against 0.046 ms for the keys and counts of 18 600 particles, measured).
pub fn sort_by_cell(g: &GridSize, src: &mut Particles, dst: &mut Particles, bins: &mut Bins) {
    let n = src.len();
    let inv_dx = 1.0 / g.dx;
    // each particle's cell, one axis at a time (a clamp and a truncation per lane: these
    // loops vectorise), then the bounding region
    let axis = |c: &mut Vec<u32>, v: &[f32], cells: usize| {
        c.clear();
        c.extend(
            v.iter()
                .map(|&v| clamped_floor(v * inv_dx, cells - 1) as u32),
        );
    };
    axis(&mut bins.ci, &src.x, g.nx);
    axis(&mut bins.cj, &src.y, g.ny);
    let bounds = |c: &[u32]| {
        c.iter()
            .fold((u32::MAX, 0), |(lo, hi), &v| (lo.min(v), hi.max(v)))
    };
    let ((ilo, ihi), (jlo, jhi)) = (bounds(&bins.ci), bounds(&bins.cj));
    let r = if n == 0 {
        Region::default()
    } else {
        Region {
            i0: ilo as usize,
            i1: ihi as usize + 1,
            j0: jlo as usize,
            j1: jhi as usize + 1,
        }
    };
    let w = (r.i1 - r.i0) as u32;
    let (i0, j0) = (r.i0 as u32, r.j0 as u32);
    let start = &mut bins.start;
    start.clear();
    start.resize(r.cells() + 1, 0);
    bins.keys.clear();
    bins.keys.extend(
        bins.ci
            .iter()
            .zip(&bins.cj)
            .map(|(&i, &j)| (j - j0) * w + (i - i0)),
    );
    let keys = &bins.keys;
    let sorted = keys.windows(2).all(|k| k[0] <= k[1]);
    for &k in keys {
        start[k as usize + 1] += 1;
    }
    for k in 0..r.cells() {
        start[k + 1] += start[k];
    }
    bins.region = r;
    if sorted {
        // already in cell order (nothing crossed a cell since the last sort): the stable
        // sort is the identity, so only the bins are new
        return;
    }
    bins.cursor.clear();
    bins.cursor.extend_from_slice(&start[..r.cells()]);
    bins.order.clear();
    bins.order.resize(n, 0);
    for (p, &k) in bins.keys.iter().enumerate() {
        let c = &mut bins.cursor[k as usize];
        bins.order[*c as usize] = p as u32;
        *c += 1;
    }
    permute(src, dst, &bins.order);
    std::mem::swap(src, dst);
}

/// `dst[k] = src[order[k]]` for every particle array that `src` carries, the arrays
/// gathered side by side on the thread pool (each array's gather is the same sequential
/// loop whichever thread runs it, so the result does not depend on the threads).
fn permute(src: &Particles, dst: &mut Particles, order: &[u32]) {
    use rayon::prelude::*;
    let Particles { x, y, vx, vy, c } = dst;
    let [c0, c1, c2, c3] = c;
    let mut arrays: [(&[f32], &mut Vec<f32>); 8] = [
        (&src.x, x),
        (&src.y, y),
        (&src.vx, vx),
        (&src.vy, vy),
        (&src.c[0], c0),
        (&src.c[1], c1),
        (&src.c[2], c2),
        (&src.c[3], c3),
    ];
    // one array per job (see `cpu`'s module doc, "Threads")
    arrays.par_iter_mut().with_max_len(1).for_each(|(s, d)| {
        d.clear();
        if !s.is_empty() {
            d.extend(order.iter().map(|&k| s[k as usize]));
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sort_is_stable_and_bins_count_particles() {
        let g = GridSize {
            nx: 4,
            ny: 3,
            dx: 1.0,
        };
        let mut p = Particles {
            x: vec![3.5, 0.2, 3.6, 1.1, 0.3],
            y: vec![2.5, 0.1, 2.4, 1.9, 0.2],
            ..Default::default()
        };
        let mut scratch = Particles::default();
        let mut bins = Bins::default();
        sort_by_cell(&g, &mut p, &mut scratch, &mut bins);
        assert_eq!(p.x, vec![0.2, 0.3, 1.1, 3.5, 3.6]);
        assert_eq!(bins.count(0, 0), 2);
        assert_eq!(bins.count(3, 2), 2);
        assert_eq!(bins.count(1, 1), 1);
        assert_eq!(bins.count(2, 1), 0);
        assert_eq!(bins.max_count(), 2);
        assert_eq!(bins.row_range(0, 3, 2).len(), 2);
        // sorting sorted particles changes nothing (the identity shortcut)
        let (before, start) = (p.x.clone(), bins.start.clone());
        sort_by_cell(&g, &mut p, &mut scratch, &mut bins);
        assert_eq!((p.x, bins.start), (before, start));
    }

    #[test]
    fn sort_is_the_standard_stable_sort_by_cell() {
        let g = GridSize {
            nx: 13,
            ny: 7,
            dx: 0.25,
        };
        let mut t = 0.37_f32;
        let mut next = || {
            t = (t * 7.31 + 0.113) % 1.0;
            t
        };
        for n in [0, 1, 2, 9, 500, 3001] {
            // some outside the box and some not finite (clamped into the edge cells)
            let mut p = Particles::default();
            for k in 0..n {
                let (x, y) = match k % 97 {
                    5 => (f32::NAN, 0.3),
                    6 => (-0.2, 1e9),
                    _ => (next() * 3.4 - 0.05, next() * 1.8 - 0.02),
                };
                p.x.push(x);
                p.y.push(y);
                p.vx.push(k as f32);
                p.vy.push(-(k as f32));
                for (c, a) in p.c.iter_mut().enumerate() {
                    a.push((10 * k + c) as f32);
                }
            }
            let mut want: Vec<usize> = (0..n).collect();
            let cell = |k: usize| {
                let (i, j) = cell_of(&g, 1.0 / g.dx, p.x[k], p.y[k]);
                (j, i)
            };
            want.sort_by_key(|&k| cell(k));
            let (mut q, mut scratch, mut bins) = (p.clone(), Particles::default(), Bins::default());
            sort_by_cell(&g, &mut q, &mut scratch, &mut bins);
            let got: Vec<usize> = q.vx.iter().map(|&v| v as usize).collect();
            assert_eq!(got, want, "n = {n}");
            assert_eq!(q.vy, want.iter().map(|&k| -(k as f32)).collect::<Vec<_>>());
            // every array travels with its particle (each is gathered by its own job)
            for (c, a) in q.c.iter().enumerate() {
                let want_c: Vec<f32> = want.iter().map(|&k| (10 * k + c) as f32).collect();
                assert_eq!(a, &want_c, "n = {n}, c[{c}]");
            }
            // markers (positions only) sorted through a scratch buffer that still holds
            // another run's velocities come out with no velocities
            let mut markers = Particles {
                x: p.x.clone(),
                y: p.y.clone(),
                ..Default::default()
            };
            let mut dirty = p.clone();
            sort_by_cell(&g, &mut markers, &mut dirty, &mut bins);
            assert!(!markers.has_velocity() && !markers.has_affine());
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&markers.x), bits(&q.x), "n = {n}");
            for (slot, &k) in want.iter().enumerate() {
                let (j, i) = cell(k);
                assert!(bins
                    .row_range(i as isize, i as isize, j as isize)
                    .contains(&slot));
            }
        }
    }

    #[test]
    fn cell_of_clamps_like_floor_of_the_positive_part() {
        let g = GridSize {
            nx: 5,
            ny: 3,
            dx: 0.5,
        };
        let want = |v: f32, n: usize| ((v.max(0.0) as usize).min(n - 1), v);
        for v in [
            f32::NAN,
            -0.7,
            -0.0,
            -3.0,
            0.0,
            0.49,
            0.5,
            1.999,
            2.0,
            7.3,
            1e20,
            f32::INFINITY,
        ] {
            for (x, y) in [(v, 0.3), (0.3, v)] {
                let (i, j) = cell_of(&g, 1.0 / g.dx, x, y);
                assert_eq!(i, want(x * 2.0, g.nx).0, "x = {x}");
                assert_eq!(j, want(y * 2.0, g.ny).0, "y = {y}");
            }
        }
    }
}
