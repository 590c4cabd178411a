//! The multigrid V-cycle that preconditions CG in `--pressure mgpcg` (McAdams, Sifakis &
//! Teran 2010, "A parallel multigrid Poisson solver for fluids simulation on large grids"),
//! the same cycle as the GPU's `shaders/mg.wgsl`, so the two backends can be compared
//! solver for solver.
//!
//! * Level 0 is the ghost-fluid system itself ([`Poisson`], on the liquid's padded region).
//! * Level `l + 1` halves each axis on the *global* cell lattice: coarse cell `(I, J)` covers
//!   cells `(2I + a, 2J + b)` of level `l`, so its cells are the GPU's coarse cells
//!   (the GPU coarsens the whole grid; here only the blocks over the liquid's region exist,
//!   plus a ring of inactive cells). A coarse cell is liquid if any cell of its block is,
//!   else air if any is, else solid; its operator is the rediscretised dimensionless 5-point
//!   stencil (diag = non-solid neighbours, −1 to liquid neighbours, air = Dirichlet 0).
//! * Prolongation is piecewise constant and restriction its transpose (the sum over the
//!   children); with the dimensionless stencil at spacing `2h` being 4× the one at `h` that
//!   is also the right scaling.
//! * Smoother: damped Jacobi (ω = 2/3), [`MG_SWEEPS`] sweeps before and after the coarse
//!   correction from a zero guess, [`MG_COARSE_SWEEPS`] on the coarsest level (coarsening
//!   stops once an axis has ≤ 4 cells). Equal sweeps before and after make the cycle a
//!   symmetric positive definite preconditioner, as CG needs.
//!
//! Jacobi sweeps are order independent, so the sweeps run row-parallel on large levels
//! and the result does not depend on the thread count.

use super::pressure::{row_spans, Poisson};
use crate::grid::{CellKind, Field2, GridSize};
use rayon::prelude::*;

/// Damping of the Jacobi smoother (the GPU's `MG_OMEGA`).
pub const MG_OMEGA: f64 = 2.0 / 3.0;
/// Smoothing sweeps before and after the coarse correction (the GPU's `MG_SWEEPS`).
pub const MG_SWEEPS: usize = 2;
/// Jacobi sweeps on the coarsest level (the GPU's `MG_COARSE_SWEEPS`).
pub const MG_COARSE_SWEEPS: usize = 16;
/// Levels with at least this many cells sweep their rows in parallel.
const PAR_CELLS: usize = 32 * 1024;

/// One level of the hierarchy, on a padded array (a ring of inactive cells around the
/// interior, so stencil offsets never leave the arrays).
#[derive(Clone, Debug, Default)]
struct Level {
    /// Global cell index (in this level's units) of the first interior column / row.
    i0: usize,
    j0: usize,
    /// Padded width and height (interior + 2).
    w: usize,
    h: usize,
    /// Dimensionless operator: diagonal (0 = inactive) and +x / +y couplings.
    diag: Vec<f64>,
    ax: Vec<f64>,
    ay: Vec<f64>,
    /// Right-hand side, solution and the Jacobi ping-pong buffer.
    b: Vec<f64>,
    x: Vec<f64>,
    xt: Vec<f64>,
    /// Per padded row, the first and last column with an active entry (`lo > hi`: none):
    /// the sweeps visit only these; every entry outside them is 0 in `x` and `xt` (fresh
    /// buffers, and whatever a sweep writes at an inactive entry is 0).
    spans: Vec<(usize, usize)>,
}

impl Level {
    fn at(&self, i: usize, j: usize) -> usize {
        (j + 1 - self.j0) * self.w + (i + 1 - self.i0)
    }
}

/// Damped Jacobi sweep `out = x + ω (b − A x)/diag` (or `ω b/diag` from a zero guess when
/// `x` is `None`) over the active spans ([`Level::spans`]) of the interior rows of `lv`.
fn sweep(lv: &Level, x: Option<&[f64]>, out: &mut [f64]) {
    let w = lv.w;
    // an inactive entry computes a throwaway value and selects 0: no branch, so the loop
    // over the span vectorises
    let row = |j: usize, o: &mut [f64]| {
        let (lo, hi) = lv.spans[j];
        if lo > hi {
            return;
        }
        let (a, b) = (j * w + lo, j * w + hi + 1);
        let o = &mut o[lo..=hi];
        let (d, rhs) = (&lv.diag[a..b], &lv.b[a..b]);
        match x {
            Some(x) => {
                let st = RowStencil::new(lv, x, a, b);
                for (k, ok) in o.iter_mut().enumerate() {
                    let v = st.xc[k] + MG_OMEGA * (rhs[k] - st.ax(k)) / d[k];
                    *ok = if d[k] > 0.0 { v } else { 0.0 };
                }
            }
            None => {
                for (k, ok) in o.iter_mut().enumerate() {
                    let v = MG_OMEGA * rhs[k] / d[k];
                    *ok = if d[k] > 0.0 { v } else { 0.0 };
                }
            }
        }
    };
    if lv.w * lv.h >= PAR_CELLS {
        out.par_chunks_mut(w)
            .enumerate()
            .filter(|(j, _)| *j >= 1 && *j + 1 < lv.h)
            .for_each(|(j, o)| row(j, o));
    } else {
        for (j, o) in out.chunks_mut(w).enumerate().take(lv.h - 1).skip(1) {
            row(j, o);
        }
    }
}

/// The hierarchy for one pressure solve (rebuilt whenever the liquid changes, i.e. every
/// solve), and the V-cycle that applies it.
#[derive(Clone, Debug, Default)]
pub struct Multigrid {
    levels: Vec<Level>,
}

/// Kind of the block of `2^l × 2^l` grid cells under level-`l` cell `(i, j)` (signed, so
/// ring cells left of or below the grid are solid).
fn block_kind(g: &GridSize, kinds: &Field2<CellKind>, l: u32, i: isize, j: isize) -> CellKind {
    let s = 1isize << l;
    let (x0, y0) = (i * s, j * s);
    let (x1, y1) = ((x0 + s).min(g.nx as isize), (y0 + s).min(g.ny as isize));
    let (x0, y0) = (x0.max(0), y0.max(0));
    let mut air = false;
    for y in y0..y1 {
        for x in x0..x1 {
            match kinds.at(x as usize, y as usize) {
                CellKind::Liquid => return CellKind::Liquid,
                CellKind::Air => air = true,
                CellKind::Solid => {}
            }
        }
    }
    if air {
        CellKind::Air
    } else {
        CellKind::Solid
    }
}

impl Multigrid {
    /// Builds the levels over `sys` (level 0) from the grid's cell kinds.
    pub fn build(g: &GridSize, kinds: &Field2<CellKind>, sys: &Poisson) -> Multigrid {
        let r = sys.region;
        let n0 = sys.diag.len();
        let mut levels = vec![Level {
            i0: r.i0,
            j0: r.j0,
            w: sys.w,
            h: sys.h,
            diag: sys.diag.clone(),
            ax: sys.ax.clone(),
            ay: sys.ay.clone(),
            b: vec![0.0; n0],
            x: vec![0.0; n0],
            xt: vec![0.0; n0],
            spans: sys.spans.clone(),
        }];
        // interior extent of the current level: [i0, i1) × [j0, j1)
        let (mut i0, mut i1, mut j0, mut j1) = (r.i0, r.i1, r.j0, r.j1);
        let mut l = 0u32;
        while i1 - i0 > 4 && j1 - j0 > 4 && levels.len() < 16 {
            l += 1;
            (i0, i1, j0, j1) = (i0 / 2, i1.div_ceil(2), j0 / 2, j1.div_ceil(2));
            let (w, h) = (i1 - i0 + 2, j1 - j0 + 2);
            // kinds on the padded array, then the operator from them
            let mut kind = vec![CellKind::Solid; w * h];
            for b in 0..h {
                for a in 0..w {
                    let (gi, gj) = (i0 as isize + a as isize - 1, j0 as isize + b as isize - 1);
                    kind[b * w + a] = block_kind(g, kinds, l, gi, gj);
                }
            }
            let n = w * h;
            let (mut diag, mut ax, mut ay) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            for b in 1..h - 1 {
                for a in 1..w - 1 {
                    let k = b * w + a;
                    if kind[k] != CellKind::Liquid {
                        continue;
                    }
                    let nb = [kind[k - 1], kind[k + 1], kind[k - w], kind[k + w]];
                    diag[k] = nb.iter().filter(|&&c| c != CellKind::Solid).count() as f64;
                    // ring cells are never liquid, so these couplings stay inside
                    if kind[k + 1] == CellKind::Liquid {
                        ax[k] = -1.0;
                    }
                    if kind[k + w] == CellKind::Liquid {
                        ay[k] = -1.0;
                    }
                }
            }
            levels.push(Level {
                i0,
                j0,
                w,
                h,
                ax,
                ay,
                b: vec![0.0; n],
                x: vec![0.0; n],
                xt: vec![0.0; n],
                spans: row_spans(&diag, w),
                diag,
            });
        }
        Multigrid { levels }
    }

    /// Number of levels (1 = the fine system alone).
    pub fn depth(&self) -> usize {
        self.levels.len()
    }

    /// `z = M⁻¹ r`: one V-cycle from a zero guess (`r`, `z` on the fine system's padded
    /// layout).
    pub fn vcycle(&mut self, r: &[f64], z: &mut [f64]) {
        let last = self.levels.len() - 1;
        self.levels[0].b.copy_from_slice(r);
        for l in 0..last {
            let (fine, coarse) = self.levels.split_at_mut(l + 1);
            let f = &mut fine[l];
            smooth(f, MG_SWEEPS);
            restrict_residual(f, &mut coarse[0]);
        }
        {
            let c = &mut self.levels[last];
            smooth(
                c,
                if last == 0 {
                    MG_SWEEPS
                } else {
                    MG_COARSE_SWEEPS
                },
            );
        }
        for l in (0..last).rev() {
            let (fine, coarse) = self.levels.split_at_mut(l + 1);
            let f = &mut fine[l];
            prolong_add(&coarse[0], f);
            let mut xt = std::mem::take(&mut f.xt);
            sweep(f, Some(&f.x), &mut xt);
            let mut x = std::mem::take(&mut f.x);
            sweep(f, Some(&xt), &mut x);
            f.x = x;
            f.xt = xt;
        }
        z.copy_from_slice(&self.levels[0].x);
    }
}

/// `n ≥ 1` damped Jacobi sweeps from a zero guess, ending in `x` (an even count gets one
/// more sweep so the last lands in `x`, as on the GPU).
fn smooth(lv: &mut Level, n: usize) {
    let extra = if n.is_multiple_of(2) { n - 1 } else { n };
    let mut xt = std::mem::take(&mut lv.xt);
    let mut x = std::mem::take(&mut lv.x);
    sweep(lv, None, &mut xt);
    for s in 0..extra {
        if s % 2 == 0 {
            sweep(lv, Some(&xt), &mut x);
        } else {
            sweep(lv, Some(&x), &mut xt);
        }
    }
    lv.x = x;
    lv.xt = xt;
}

/// The slices of `x` and of the operator that `(A x)_k` reads for the entries `a..b` of one
/// padded row, all of length `b − a`, so loops over them have no bounds checks and
/// vectorise.
struct RowStencil<'a> {
    d: &'a [f64],
    axc: &'a [f64],
    axl: &'a [f64],
    ayc: &'a [f64],
    ayd: &'a [f64],
    xc: &'a [f64],
    xr: &'a [f64],
    xl: &'a [f64],
    xu: &'a [f64],
    xd: &'a [f64],
}

impl<'a> RowStencil<'a> {
    #[inline(always)]
    fn new(lv: &'a Level, x: &'a [f64], a: usize, b: usize) -> Self {
        let w = lv.w;
        RowStencil {
            d: &lv.diag[a..b],
            axc: &lv.ax[a..b],
            axl: &lv.ax[a - 1..b - 1],
            ayc: &lv.ay[a..b],
            ayd: &lv.ay[a - w..b - w],
            xc: &x[a..b],
            xr: &x[a + 1..b + 1],
            xl: &x[a - 1..b - 1],
            xu: &x[a + w..b + w],
            xd: &x[a - w..b - w],
        }
    }

    /// `(A x)` at entry `a + k`, summed in a fixed order (centre, right, left, up, down).
    #[inline(always)]
    fn ax(&self, k: usize) -> f64 {
        self.d[k] * self.xc[k]
            + self.axc[k] * self.xr[k]
            + self.axl[k] * self.xl[k]
            + self.ayc[k] * self.xu[k]
            + self.ayd[k] * self.xd[k]
    }
}

/// `out = b − A x` on the active spans of `lv` (0 at inactive entries inside them; the
/// rest is left as it is), `(A x)_k` summed as in [`sweep`].
fn residual(lv: &Level, out: &mut [f64]) {
    let w = lv.w;
    for j in 1..lv.h - 1 {
        let (lo, hi) = lv.spans[j];
        if lo > hi {
            continue;
        }
        let (a, b) = (j * w + lo, j * w + hi + 1);
        let (d, rhs) = (&lv.diag[a..b], &lv.b[a..b]);
        let st = RowStencil::new(lv, &lv.x, a, b);
        for (k, ok) in out[a..b].iter_mut().enumerate() {
            let v = rhs[k] - st.ax(k);
            *ok = if d[k] > 0.0 { v } else { 0.0 };
        }
    }
}

/// Coarse `b` = the sum over each coarse cell's children of the fine residual `b − A x`
/// (children in the order (0,0), (1,0), (0,1), (1,1), as the GPU sums them). The residual
/// goes through `f.xt` (free between the pre-smoothing and the post-smoothing, whose first
/// sweep rewrites every entry of the spans; the rest stays 0); an inactive child adds +0, which
/// leaves the sum as it is (a sum from +0 is never −0).
fn restrict_residual(f: &mut Level, c: &mut Level) {
    let mut r = std::mem::take(&mut f.xt);
    residual(f, &mut r);
    for b in 1..c.h - 1 {
        for a in 1..c.w - 1 {
            let (ci, cj) = (c.i0 + a - 1, c.j0 + b - 1);
            let mut s = 0.0;
            for db in 0..2 {
                for da in 0..2 {
                    let (fi, fj) = (2 * ci + da, 2 * cj + db);
                    if fi < f.i0 || fj < f.j0 || fi + 2 >= f.i0 + f.w || fj + 2 >= f.j0 + f.h {
                        continue; // outside the fine interior: inactive
                    }
                    s += r[f.at(fi, fj)];
                }
            }
            c.b[b * c.w + a] = s;
        }
    }
    f.xt = r;
}

/// Fine `x += P x_coarse` on the active fine cells (piecewise constant).
fn prolong_add(c: &Level, f: &mut Level) {
    for b in 1..f.h - 1 {
        let fj = f.j0 + b - 1;
        // `c.at(fi / 2, fj / 2)`: this coarse row's start + the column's offset
        let crow = (fj / 2 + 1 - c.j0) * c.w;
        for a in 1..f.w - 1 {
            let k = b * f.w + a;
            if f.diag[k] > 0.0 {
                let fi = f.i0 + a - 1;
                f.x[k] += c.x[crow + (fi / 2 + 1 - c.i0)];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::pressure::tests::{lcg, wavy_pool};
    use crate::cpu::vecops::dot;
    use crate::grid::{MacVel, Region};

    /// The MICCG test's wavy pool, assembled on a region that is not aligned to 2.
    fn pool(nx: usize, ny: usize) -> (GridSize, Field2<CellKind>, Poisson) {
        let (g, kinds, phi) = wavy_pool(nx, ny);
        let vel = MacVel::zeros(&g);
        let region = Region {
            i0: 1,
            i1: nx,
            j0: 0,
            j1: 28,
        };
        let sys = Poisson::assemble(&g, &kinds, &phi, &vel, 0.01, 1000.0, region);
        (g, kinds, sys)
    }

    #[test]
    fn vcycle_is_symmetric_positive_definite() {
        let (g, kinds, sys) = pool(40, 32);
        let mut mg = Multigrid::build(&g, &kinds, &sys);
        assert!(mg.depth() >= 3, "depth {}", mg.depth());
        let n = sys.diag.len();
        let mut seed = 3u64;
        let mut rv = || -> Vec<f64> {
            (0..n)
                .map(|k| {
                    let v = lcg(&mut seed);
                    if sys.diag[k] > 0.0 {
                        v
                    } else {
                        0.0
                    }
                })
                .collect()
        };
        let (x, y) = (rv(), rv());
        let (mut mx, mut my) = (vec![0.0; n], vec![0.0; n]);
        mg.vcycle(&x, &mut mx);
        mg.vcycle(&y, &mut my);
        let (a, b) = (dot(&y, &mx), dot(&x, &my));
        assert!((a - b).abs() <= 1e-10 * a.abs().max(1.0), "{a} vs {b}");
        assert!(dot(&x, &mx) > 0.0 && dot(&y, &my) > 0.0);
        // inactive entries stay zero
        for (d, m) in sys.diag.iter().zip(&mx) {
            if *d == 0.0 {
                assert_eq!(*m, 0.0);
            }
        }
    }

    #[test]
    fn coarse_cells_follow_the_global_lattice() {
        let (g, kinds, sys) = pool(40, 32);
        let mg = Multigrid::build(&g, &kinds, &sys);
        // region i0 = 1: level 1 starts at global coarse column 0, level 2 at 0
        assert_eq!(mg.levels[1].i0, 0);
        assert_eq!(mg.levels[1].w, 20 + 2);
        assert_eq!(mg.levels[1].h, 14 + 2);
        // a coarse cell over the solid block and liquid is liquid; its diag counts
        // non-solid neighbours only
        let l1 = &mg.levels[1];
        let k = l1.at(8, 2); // children (16..18, 4..6): all solid
        assert_eq!(l1.diag[k], 0.0);
        let k = l1.at(3, 3); // deep liquid, interior
        assert_eq!(l1.diag[k], 4.0);
        assert_eq!(l1.ax[k], -1.0);
    }
}
