//! MIC(0), the CPU's default pressure preconditioner (Bridson 2nd ed., §5.3, Figure 5.7):
//! its factorisation and its two triangular substitutions, run in a skewed row order.
//!
//! Both are recurrences: an entry needs its left and lower neighbours (the factorisation,
//! the forward substitution) or its right and upper ones (the backward substitution), so a
//! row cannot be vectorised along itself. The rows are taken [`MIC_ROWS`] at a time
//! instead, row `j + e` trailing row `j` by `e` columns: at step `t` row `j + e` is at
//! column `t − e`, and an entry's left neighbour (same row) and lower neighbour (row
//! `j + e − 1`, column `t − e`) were both reached at step `t − 1` — a wavefront of four
//! independent entries per step.
//!
//! * The factorisation (once per solve) visits the wavefront entry by entry, which keeps
//!   four square-root-and-division recurrences in flight instead of one.
//! * The substitutions (twice per CG iteration) store the wavefront in a skewed layout
//!   (`SkewGroup`): one 4-lane vector per step, so a step is one lane-wise expression the
//!   compiler vectorises; `r` is gathered into that layout before the sweeps and `z`
//!   scattered back after them.
//!
//! Every entry is computed by the same expression, in the same operation order, as the
//! row-major loops of Bridson's Figure 5.7 (tested bit for bit), so the grouping does not
//! change a single bit of the result.

use super::pressure::Poisson;

/// Rows a sweep advances together (skewed by one entry per row): the lanes of one step.
pub const MIC_ROWS: usize = 4;

/// One step of a row group: lane `e` is row `j + e`.
type Lanes = [f64; MIC_ROWS];

impl Poisson {
    /// The MIC(0) factorisation: `1/√e` per entry (Bridson Figure 5.7), 0 off the unknowns.
    ///
    /// The rows are factored [`MIC_ROWS`] at a time (`upward_sweep`), over the columns
    /// between the group's first and last unknown: the same expression per entry as the
    /// row-major loop, in an order that keeps four recurrences in flight.
    pub fn mic0(&self, tau: f64, sigma: f64) -> Vec<f64> {
        let (w, h) = (self.w, self.h);
        let mut pc = vec![0.0; self.diag.len()];
        let spans = &self.spans;
        let entry = |k: usize| {
            let d = self.diag[k];
            if d == 0.0 {
                return;
            }
            let (axl, ayl, pl) = (self.ax[k - 1], self.ay[k - 1], pc[k - 1]);
            let (ayd, axd, pd) = (self.ay[k - w], self.ax[k - w], pc[k - w]);
            let mut e = d
                - (axl * pl).powi(2)
                - (ayd * pd).powi(2)
                - tau * (axl * ayl * pl * pl + ayd * axd * pd * pd);
            if e < sigma * d {
                e = d;
            }
            pc[k] = 1.0 / e.sqrt();
        };
        upward_sweep(spans, w, h, entry);
        pc
    }

    /// The MIC(0) factors `pc` ([`Self::mic0`]) with this matrix's couplings, laid out for
    /// the substitutions ([`MicFactors`]).
    pub fn mic_factors(&self, pc: &[f64]) -> MicFactors {
        MicFactors::new(self, pc)
    }
}

/// Visits every entry `k` of the rows' spans (`spans` per row of length `w`, `h` rows,
/// the padding ring excluded) after its left and lower neighbours: [`MIC_ROWS`] rows at a
/// time, upwards, each group over the columns of its rows' spans, skewed
/// ([`skewed_sweep`]). The order of the MIC(0) factorisation.
fn upward_sweep(spans: &[(usize, usize)], w: usize, h: usize, mut f: impl FnMut(usize)) {
    let mut j = 1;
    while j + 1 < h {
        let m = MIC_ROWS.min(h - 1 - j);
        let (lo, hi) = union_span(&spans[j..j + m]);
        // the padding ring holds no unknown
        assert!(lo > hi || (lo >= 1 && hi + 1 < w));
        skewed_sweep(lo, hi, m, |d, i| f((j + d) * w + i));
        j += m;
    }
}

/// Columns `lo..=hi` holding every row's span (`lo > hi`: none).
#[inline]
fn union_span(spans: &[(usize, usize)]) -> (usize, usize) {
    spans.iter().fold((usize::MAX, 0), |(a, b), &(lo, hi)| {
        if lo <= hi {
            (a.min(lo), b.max(hi))
        } else {
            (a, b)
        }
    })
}

/// Visits `(d, s)` for rows `d < m` and steps `s` in `first..=last`, row `d` trailing row
/// `d − 1` by one step: at time `t` row `d` does step `t − d`. The steady state (all `m`
/// rows inside) runs without bounds tests.
#[inline(always)]
fn skewed_sweep(first: usize, last: usize, m: usize, mut f: impl FnMut(usize, usize)) {
    if first > last {
        return;
    }
    let t_end = last + m - 1;
    let mut t = first;
    while t <= t_end {
        if m == MIC_ROWS && t >= first + m - 1 && t <= last {
            // steady state
            f(0, t);
            f(1, t - 1);
            f(2, t - 2);
            f(3, t - 3);
        } else {
            for d in 0..m {
                if t >= first + d && t - d <= last {
                    f(d, t - d);
                }
            }
        }
        t += 1;
    }
}

/// [`MIC_ROWS`] rows `j..j + m` of the padded system (`m < MIC_ROWS` only for the top
/// group; its missing lanes hold zeros) over the columns `lo..=hi` holding every unknown of
/// those rows, in the skewed layout: step `s` (the vectors at `off + s`, `s` in
/// `0..hi − lo + MIC_ROWS`) holds row `j + e` at column `lo + s − e` in lane `e`. Lanes
/// outside `lo..=hi` hold zeros. `lo > hi`: no unknown, no steps.
#[derive(Clone, Copy, Debug)]
struct SkewGroup {
    j: usize,
    m: usize,
    lo: usize,
    hi: usize,
    off: usize,
}

impl SkewGroup {
    /// Steps (vectors) in the group.
    fn steps(&self) -> usize {
        if self.lo > self.hi {
            0
        } else {
            self.hi - self.lo + MIC_ROWS
        }
    }
}

/// MIC(0) preconditioner `M = (F + E) E⁻¹ (F + E)ᵀ` (Bridson 2nd ed., §5.3, Figure 5.7)
/// in the form the substitutions use: with `pc = 1/√e` per entry, the forward solve is
/// `q_k = (pc_k r_k − ly_k q_{k−w}) − lx_k q_{k−1}` and the backward one
/// `z_k = (pc_k q_k − uy_k z_{k+w}) − ux_k z_{k+1}`, where `lx_k = (A_{k−1,k} pc_{k−1}) pc_k`,
/// `ly_k = (A_{k−w,k} pc_{k−w}) pc_k`, `ux_k = (A_{k,k+1} pc_k) pc_k` and
/// `uy_k = (A_{k,k+w} pc_k) pc_k`, all stored per step of the skewed layout
/// (`SkewGroup`; zeros off the unknowns, so the sweeps need no branch), with the
/// substitutions' scratch vectors.
#[derive(Clone, Debug)]
pub struct MicFactors {
    groups: Vec<SkewGroup>,
    /// Per step: `pc`, `ly`, `lx` (forward).
    fwd: Vec<[Lanes; 3]>,
    /// Per step: `pc`, `uy`, `ux` (backward).
    bwd: Vec<[Lanes; 3]>,
    /// Scratch: `r` gathered, `q` (forward result), `z` (backward result), skewed.
    rs: Vec<Lanes>,
    qs: Vec<Lanes>,
    zs: Vec<Lanes>,
    /// Scratch: one padded row (column `c` at `c + 3`) carrying the row between two
    /// groups — the group below's top row (forward) or the group above's bottom row
    /// (backward); zero where that row has no entry.
    edge: Vec<f64>,
    w: usize,
    h: usize,
}

/// Forward step: lane `e` is `(pc r − ly q_below) − lx q_left` with `q_left` this row's
/// entry of the step before and `q_below` the lane below's (lane 0: `below0`, the top row
/// of the group below).
#[inline(always)]
fn forward_step(c: &[Lanes; 3], r: &Lanes, prev: &Lanes, below0: f64) -> Lanes {
    let below = [below0, prev[0], prev[1], prev[2]];
    let mut v = [0.0; MIC_ROWS];
    for e in 0..MIC_ROWS {
        v[e] = (c[0][e] * r[e] - c[1][e] * below[e]) - c[2][e] * prev[e];
    }
    v
}

/// Backward step: lane `e` is `(pc q − uy z_above) − ux z_right` with `z_right` this
/// row's entry of the step after and `z_above` the lane above's (the top lane: `above3`,
/// the bottom row of the group above).
#[inline(always)]
fn backward_step(c: &[Lanes; 3], q: &Lanes, next: &Lanes, above3: f64) -> Lanes {
    let above = [next[1], next[2], next[3], above3];
    let mut v = [0.0; MIC_ROWS];
    for e in 0..MIC_ROWS {
        v[e] = (c[0][e] * q[e] - c[1][e] * above[e]) - c[2][e] * next[e];
    }
    v
}

/// One group's substitution in progress: its coefficients and input per step, its output,
/// its first column, and the vector of the step it did last.
struct Sweep<'a> {
    c: &'a [[Lanes; 3]],
    x: &'a [Lanes],
    y: &'a mut [Lanes],
    lo: usize,
    last: Lanes,
}

impl<'a> Sweep<'a> {
    fn new(c: &'a [[Lanes; 3]], x: &'a [Lanes], y: &'a mut [Lanes], lo: usize) -> Self {
        Sweep {
            c,
            x,
            y,
            lo,
            last: [0.0; MIC_ROWS],
        }
    }

    /// Forward step `s` (after step `s − 1`), passing the top lane on in `edge`.
    #[inline(always)]
    fn forward(&mut self, s: usize, edge: &mut [f64]) {
        let t = self.lo + s;
        let v = forward_step(&self.c[s], &self.x[s], &self.last, edge[t + 3]);
        self.y[s] = v;
        edge[t] = v[MIC_ROWS - 1];
        self.last = v;
    }

    /// Backward step `s` (after step `s + 1`), passing the bottom lane on in `edge`.
    #[inline(always)]
    fn backward(&mut self, s: usize, edge: &mut [f64]) {
        let t = self.lo + s;
        let v = backward_step(&self.c[s], &self.x[s], &self.last, edge[t]);
        self.y[s] = v;
        edge[t + 3] = v[0];
        self.last = v;
    }
}

/// Zeroes `edge[a..=b]` outside `keep` (the entries a group left from the one before);
/// nothing for an empty `a > b`.
fn clear_stale(edge: &mut [f64], (a, b): (usize, usize), keep: (usize, usize)) {
    for (i, x) in edge.iter_mut().enumerate().take(b + 1).skip(a) {
        if i < keep.0 || i > keep.1 {
            *x = 0.0;
        }
    }
}

impl MicFactors {
    /// Lays out the factors `pc` of `sys` and the couplings they scale.
    pub fn new(sys: &Poisson, pc: &[f64]) -> MicFactors {
        let (w, h) = (sys.w, sys.h);
        assert_eq!(pc.len(), w * h);
        // the unknowns' spans: `pc` > 0 exactly where `diag` > 0
        let spans = &sys.spans;
        // groups in pairs over the columns of both groups' rows (see `apply`)
        let mut groups = vec![];
        let (mut j, mut off) = (1, 0);
        while j + 1 < h {
            let m = MIC_ROWS.min(h - 1 - j);
            let m_up = MIC_ROWS.min(h - 1 - (j + m));
            let (lo, hi) = union_span(&spans[j..j + m + m_up]);
            // the padding ring holds no unknown
            assert!(lo > hi || (lo >= 1 && hi + 1 < w));
            for (j, m) in [(j, m), (j + m, m_up)] {
                if m > 0 {
                    let g = SkewGroup { j, m, lo, hi, off };
                    off += g.steps();
                    groups.push(g);
                }
            }
            j += m + m_up;
        }
        let zero = [0.0; MIC_ROWS];
        let (mut fwd, mut bwd) = (vec![[zero; 3]; off], vec![[zero; 3]; off]);
        let (ax, ay) = (&sys.ax, &sys.ay);
        for g in groups.iter().filter(|g| g.lo <= g.hi) {
            for e in 0..g.m {
                let k0 = (g.j + e) * w + g.lo;
                let steps = g.off + e..g.off + e + g.hi - g.lo + 1;
                for ((k, f), b) in (k0..).zip(&mut fwd[steps.clone()]).zip(&mut bwd[steps]) {
                    let d = pc[k];
                    f[0][e] = d;
                    f[1][e] = ay[k - w] * pc[k - w] * d;
                    f[2][e] = ax[k - 1] * pc[k - 1] * d;
                    b[0][e] = d;
                    b[1][e] = ay[k] * d * d;
                    b[2][e] = ax[k] * d * d;
                }
            }
        }
        MicFactors {
            groups,
            fwd,
            bwd,
            rs: vec![zero; off],
            qs: vec![zero; off],
            zs: vec![zero; off],
            edge: vec![0.0; w + 2 * MIC_ROWS],
            w,
            h,
        }
    }

    /// `z = M⁻¹ r`: `r` gathered into the skewed layout, the forward substitution up the
    /// row groups, the backward one down them, `z` scattered back. Only the columns between
    /// a row group's first and last unknown are written: every other entry of `z` (the
    /// padding ring included) is 0 and must already be (a fresh buffer, or one only this
    /// function wrote).
    pub fn apply(&mut self, r: &[f64], z: &mut [f64]) {
        let w = self.w;
        assert!(r.len() == w * self.h && z.len() == w * self.h);
        let MicFactors {
            groups,
            fwd,
            bwd,
            rs,
            qs,
            zs,
            edge,
            ..
        } = self;
        for g in groups.iter().filter(|g| g.lo <= g.hi) {
            let len = g.hi - g.lo + 1;
            for e in 0..g.m {
                let row = &r[(g.j + e) * w + g.lo..][..len];
                for (v, &x) in rs[g.off + e..][..len].iter_mut().zip(row) {
                    v[e] = x;
                }
            }
        }
        // forward, groups upwards, steps rightwards; `edge` holds the top row of the group
        // below: read at column t (index t + 3) for lane 0 before lane 3 writes column
        // t − 3 (index t). The groups go in pairs over the same columns, the upper one
        // `MIC_ROWS` steps behind the lower one (by then the lower group has written the
        // column the upper one's lane 0 reads): two independent recurrences in flight.
        edge.iter_mut().for_each(|x| *x = 0.0);
        let mut held = (1, 0); // indices of `edge` the last pair wrote
        for pair in groups.chunks(2) {
            let (lo, n, off) = (pair[0].lo, pair[0].steps(), pair[0].off);
            if n > 0 {
                let (qa, qb) = qs[off..].split_at_mut(n);
                let mut a = Sweep::new(&fwd[off..off + n], &rs[off..off + n], qa, lo);
                if pair.len() == 2 {
                    let mut b = Sweep::new(
                        &fwd[off + n..off + 2 * n],
                        &rs[off + n..off + 2 * n],
                        &mut qb[..n],
                        lo,
                    );
                    for s in 0..MIC_ROWS {
                        a.forward(s, edge);
                    }
                    for s in MIC_ROWS..n {
                        a.forward(s, edge);
                        b.forward(s - MIC_ROWS, edge);
                    }
                    for s in n..n + MIC_ROWS {
                        b.forward(s - MIC_ROWS, edge);
                    }
                } else {
                    for s in 0..n {
                        a.forward(s, edge);
                    }
                }
            }
            let wrote = if n == 0 { (1, 0) } else { (lo, lo + n - 1) };
            clear_stale(edge, held, wrote);
            held = wrote;
        }
        // backward, groups downwards, steps leftwards; `edge` holds the bottom row of the
        // group above: read at column t − 3 (index t) for lane 3 before lane 0 writes
        // column t (index t + 3). In a pair the lower group trails the upper one by
        // `MIC_ROWS` steps.
        edge.iter_mut().for_each(|x| *x = 0.0);
        let mut held = (1, 0);
        for pair in groups.chunks(2).rev() {
            let (lo, n, off) = (pair[0].lo, pair[0].steps(), pair[0].off);
            if n > 0 {
                let (za, zb) = zs[off..].split_at_mut(n);
                let mut a = Sweep::new(&bwd[off..off + n], &qs[off..off + n], za, lo);
                if pair.len() == 2 {
                    let mut b = Sweep::new(
                        &bwd[off + n..off + 2 * n],
                        &qs[off + n..off + 2 * n],
                        &mut zb[..n],
                        lo,
                    );
                    for i in 0..MIC_ROWS {
                        b.backward(n - 1 - i, edge);
                    }
                    for i in MIC_ROWS..n {
                        b.backward(n - 1 - i, edge);
                        a.backward(n - 1 + MIC_ROWS - i, edge);
                    }
                    for i in n..n + MIC_ROWS {
                        a.backward(n - 1 + MIC_ROWS - i, edge);
                    }
                } else {
                    for s in (0..n).rev() {
                        a.backward(s, edge);
                    }
                }
            }
            let wrote = if n == 0 { (1, 0) } else { (lo + 3, lo + n + 2) };
            clear_stale(edge, held, wrote);
            held = wrote;
        }
        for g in groups.iter().filter(|g| g.lo <= g.hi) {
            let len = g.hi - g.lo + 1;
            for e in 0..g.m {
                let row = &mut z[(g.j + e) * w + g.lo..][..len];
                for (x, v) in row.iter_mut().zip(&zs[g.off + e..][..len]) {
                    *x = v[e];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::pressure::tests::{lcg, wavy_pool};
    use crate::grid::{CellKind, MacVel, Region};

    /// The wavy pool (a solid block, ragged surface rows) plus drops of spray scattered
    /// over the air, so row spans are wide and full of gaps.
    fn spray_pool() -> Poisson {
        let (g, mut kinds, mut phi) = wavy_pool(40, 32);
        let mut seed = 5u64;
        for j in 0..g.ny {
            for i in 0..g.nx {
                if kinds.at(i, j) == CellKind::Air && lcg(&mut seed) > 0.42 {
                    kinds.set(i, j, CellKind::Liquid);
                    phi.set(i, j, -0.3 * g.dx);
                }
            }
        }
        let vel = MacVel::zeros(&g);
        Poisson::assemble(&g, &kinds, &phi, &vel, 0.01, 1000.0, Region::full(&g))
    }

    #[test]
    fn skewed_factorisation_is_the_row_major_one_bit_for_bit() {
        let sys = spray_pool();
        // reference: Bridson's Figure 5.7 loop in row-major order
        let (tau, sigma) = (0.97, 0.25);
        let w = sys.w;
        let mut want = vec![0.0f64; sys.diag.len()];
        for k in w + 1..sys.diag.len() - w - 1 {
            let d = sys.diag[k];
            if d == 0.0 {
                continue;
            }
            let (axl, ayl, pl) = (sys.ax[k - 1], sys.ay[k - 1], want[k - 1]);
            let (ayd, axd, pd) = (sys.ay[k - w], sys.ax[k - w], want[k - w]);
            let mut e = d
                - (axl * pl).powi(2)
                - (ayd * pd).powi(2)
                - tau * (axl * ayl * pl * pl + ayd * axd * pd * pd);
            if e < sigma * d {
                e = d;
            }
            want[k] = 1.0 / e.sqrt();
        }
        let got = sys.mic0(tau, sigma);
        assert!(sys.unknowns > 600);
        assert!(got
            .iter()
            .zip(&want)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn skewed_substitutions_are_the_row_major_ones_bit_for_bit() {
        // spray; 29 rows: the last pair's upper group one row high; 19 rows: five groups,
        // the last one unpaired
        let pool = |nx, ny| {
            let (g, kinds, phi) = wavy_pool(nx, ny);
            let vel = MacVel::zeros(&g);
            Poisson::assemble(&g, &kinds, &phi, &vel, 0.01, 1000.0, Region::full(&g))
        };
        for sys in [spray_pool(), pool(37, 29), pool(23, 19)] {
            let (w, n) = (sys.w, sys.diag.len());
            let pc = sys.mic0(0.97, 0.25);
            let mut seed = 3u64;
            let r: Vec<f64> = (0..n)
                .map(|k| {
                    if pc[k] != 0.0 {
                        lcg(&mut seed) - 0.5
                    } else {
                        0.0
                    }
                })
                .collect();
            // reference: the row-major substitutions of Bridson's Figure 5.7
            let (ax, ay) = (&sys.ax, &sys.ay);
            let mut q = vec![0.0f64; n];
            for k in w + 1..n - w - 1 {
                let d = pc[k];
                let lx = ax[k - 1] * pc[k - 1] * d;
                let ly = ay[k - w] * pc[k - w] * d;
                q[k] = (d * r[k] - ly * q[k - w]) - lx * q[k - 1];
            }
            let mut want = vec![0.0f64; n];
            for k in (w + 1..n - w - 1).rev() {
                let d = pc[k];
                let ux = ax[k] * d * d;
                let uy = ay[k] * d * d;
                want[k] = (d * q[k] - uy * want[k + w]) - ux * want[k + 1];
            }
            let mut mic = sys.mic_factors(&pc);
            let mut got = vec![0.0f64; n];
            // twice: the scratch a first call leaves must not change the second
            for _ in 0..2 {
                mic.apply(&r, &mut got);
                let same = got
                    .iter()
                    .zip(&want)
                    .filter(|(a, b)| a.to_bits() == b.to_bits());
                assert_eq!(same.count(), n);
            }
            assert!(want.iter().filter(|x| **x != 0.0).count() > 200);
        }
    }
}
