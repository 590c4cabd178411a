//! Particles binned by cell: a stable counting sort each step.
//!
//! Sorting makes the particles of a cell, or of a row of cells, one contiguous range,
//! keeps neighbouring particles together in memory, and fixes the summation order of every
//! particle-to-grid sum (particle-index order), so results do not depend on the thread
//! count. The sort writes into a second particle buffer and
//! the two are swapped (no in-place permutation).

use crate::grid::{GridSize, Region};
use crate::state::Particles;
use rayon::prelude::*;
use std::ops::Range;

/// Where each cell's particles sit in the sorted arrays.
#[derive(Clone, Debug, Default)]
pub struct Bins {
    /// The cells that hold particles (bounding region of all particles).
    pub region: Region,
    /// `start[k]..start[k+1]` are the particles of region-local cell `k` (row-major).
    pub start: Vec<u32>,
}

/// The cell holding position `(x, y)` (m), clamped to the grid.
#[inline]
pub fn cell_of(g: &GridSize, inv_dx: f32, x: f32, y: f32) -> (usize, usize) {
    let i = ((x * inv_dx).max(0.0) as usize).min(g.nx - 1);
    let j = ((y * inv_dx).max(0.0) as usize).min(g.ny - 1);
    (i, j)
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
pub fn sort_by_cell(g: &GridSize, src: &mut Particles, dst: &mut Particles, bins: &mut Bins) {
    let n = src.len();
    let inv_dx = 1.0 / g.dx;
    let cells: Vec<(usize, usize)> = src
        .x
        .par_iter()
        .zip(src.y.par_iter())
        .map(|(&x, &y)| cell_of(g, inv_dx, x, y))
        .collect();
    let mut r = Region {
        i0: g.nx,
        i1: 0,
        j0: g.ny,
        j1: 0,
    };
    for &(i, j) in &cells {
        r.i0 = r.i0.min(i);
        r.i1 = r.i1.max(i + 1);
        r.j0 = r.j0.min(j);
        r.j1 = r.j1.max(j + 1);
    }
    if n == 0 {
        r = Region::default();
    }
    let w = r.i1 - r.i0;
    let mut start = vec![0u32; r.cells() + 1];
    let local: Vec<usize> = cells
        .iter()
        .map(|&(i, j)| (j - r.j0) * w + (i - r.i0))
        .collect();
    for &k in &local {
        start[k + 1] += 1;
    }
    for k in 0..r.cells() {
        start[k + 1] += start[k];
    }
    bins.region = r;
    if local.windows(2).all(|w| w[0] <= w[1]) {
        // already in cell order (nothing crossed a cell since the last sort): the stable
        // sort is the identity, so only the bins are new
        bins.start = start;
        return;
    }
    let mut cursor = start.clone();
    let order: Vec<usize> = {
        let mut order = vec![0usize; n];
        for (p, &k) in local.iter().enumerate() {
            order[cursor[k] as usize] = p;
            cursor[k] += 1;
        }
        order
    };
    permute(src, dst, &order);
    std::mem::swap(src, dst);
    bins.start = start;
}

/// `dst[k] = src[order[k]]` for every particle array that `src` carries.
fn permute(src: &Particles, dst: &mut Particles, order: &[usize]) {
    fn gather(s: &[f32], d: &mut Vec<f32>, order: &[usize]) {
        d.clear();
        if !s.is_empty() {
            d.par_extend(order.par_iter().map(|&k| s[k]));
        }
    }
    gather(&src.x, &mut dst.x, order);
    gather(&src.y, &mut dst.y, order);
    gather(&src.vx, &mut dst.vx, order);
    gather(&src.vy, &mut dst.vy, order);
    for c in 0..4 {
        gather(&src.c[c], &mut dst.c[c], order);
    }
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
}
