//! Pressure projection: the ghost-fluid Poisson matrix and its MICCG(0) solve.
//!
//! * Matrix: Bridson 2nd ed., §5.3–5.4 (ch. 5, "Making fluids incompressible"), assembled
//!   from one loop over faces so it is symmetric by construction. A face between two liquid
//!   cells couples them; a face to air adds `1/θ` to the liquid cell's diagonal, with
//!   `θ = φ_l / (φ_l − φ_a)` the fraction of the way to the surface (ghost fluid, Gibou et
//!   al. 2002; Enright et al. 2003), clamped below at [`THETA_MIN`]; a solid face adds
//!   nothing (Neumann, `u_solid = 0`).
//! * Units: `A p = b` with `A` dimensionless (1, −1, 1/θ) and `b = −ρ·dx/dt·(Σ outward
//!   face velocities)`, so `p` is in pascals.
//! * Solver: conjugate gradients preconditioned with modified incomplete Cholesky MIC(0)
//!   (Bridson 2nd ed., §5.4 and Figure 5.7; tuning τ = 0.97, safety σ = 0.25), in
//!   [`super::mic`]. The factorisation and the triangular solves are sequential recurrences
//!   and stay on one thread; they advance four rows at a time along a wavefront, the
//!   substitutions as 4-lane vectors.
//!   (So does the whole solve: a two-thread version — vector kernels by halves, the
//!   substitutions split at a column — was bit for bit but slower, 5.7 → 7.0 ms at 128²;
//!   see the README, session 12.)
//!
//! * `--pressure mgpcg`: CG preconditioned by one multigrid V-cycle ([`super::multigrid`],
//!   the GPU's cycle); `jpcg`: CG preconditioned by the diagonal; `jacobi:N`: N plain
//!   Jacobi sweeps from the last pressure (approximate, for the speed/accuracy chart).
//!
//! The system lives on a padded copy of the liquid's bounding region (a ring of zero
//! coefficients), so stencil offsets never leave the arrays and non-liquid entries stay 0.

use super::mic::MicFactors;
use super::vecops::{cg_update_on, dot_on, for_each_range, max_abs, xpby_on, Support};
use crate::grid::{CellKind, Field2, GridSize, MacVel, Region};

/// Smallest surface fraction θ used in the ghost-fluid coefficient (as Batty and Jet).
pub const THETA_MIN: f64 = 0.01;

/// Which linear solver the pressure stage uses (`--pressure`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PressureSolver {
    /// CG + modified incomplete Cholesky MIC(0) (the CPU default; sequential factorisation).
    #[default]
    Miccg,
    /// CG + one multigrid V-cycle (McAdams et al. 2010; the GPU default).
    Mgpcg,
    /// CG + the diagonal (Jacobi) preconditioner.
    Jpcg,
    /// N plain Jacobi sweeps from the last pressure: approximate, never "converged" unless
    /// the residual happens to reach the tolerance.
    Jacobi(usize),
}

impl PressureSolver {
    /// What `--pressure` accepts.
    pub const ALLOWED: &'static str = "miccg, mgpcg, jpcg or jacobi:N with 1 <= N <= 100000";
    /// The most Jacobi sweeps `jacobi:N` takes per solve: 50× CG's iteration cap, about
    /// 2 s a solve at 128² here; a larger N is a frame that never ends, not a setting.
    pub const JACOBI_MAX_SWEEPS: usize = 100_000;

    /// The sweep count of `jacobi:N` when `s` is one with N in
    /// `1..=`[`Self::JACOBI_MAX_SWEEPS`] (the CPU's and the GPU's parser both use it).
    pub fn jacobi_sweeps(s: &str) -> Option<usize> {
        s.strip_prefix("jacobi:")?
            .parse::<usize>()
            .ok()
            .filter(|n| (1..=Self::JACOBI_MAX_SWEEPS).contains(n))
    }
}

impl std::str::FromStr for PressureSolver {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "miccg" => Ok(PressureSolver::Miccg),
            "mgpcg" => Ok(PressureSolver::Mgpcg),
            "jpcg" => Ok(PressureSolver::Jpcg),
            _ => match Self::jacobi_sweeps(s) {
                Some(n) => Ok(PressureSolver::Jacobi(n)),
                None => Err(format!(
                    "unknown pressure solver '{s}' (expected {})",
                    Self::ALLOWED
                )),
            },
        }
    }
}

impl std::fmt::Display for PressureSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PressureSolver::Miccg => write!(f, "miccg"),
            PressureSolver::Mgpcg => write!(f, "mgpcg"),
            PressureSolver::Jpcg => write!(f, "jpcg"),
            PressureSolver::Jacobi(n) => write!(f, "jacobi:{n}"),
        }
    }
}

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PressureParams {
    /// The linear solver.
    pub solver: PressureSolver,
    /// Stop when `max|r| ≤ tolerance · max|b|`.
    pub tolerance: f64,
    /// Iteration cap; hitting it is reported, never silent.
    pub max_iterations: usize,
    /// MIC(0) tuning constant τ.
    pub tau: f64,
    /// MIC(0) safety constant σ.
    pub sigma: f64,
    /// Particle-density correction gain κ (0 = off): an interior liquid cell whose 3×3
    /// neighbourhood holds `n̄` particles per cell gets the divergence target
    /// `κ·(n̄/n₀ − 1)/Δt`, so crowded regions expand and sparse ones close up again (a local
    /// form of Kim et al. 2007's volume control, in the spirit of Kugelstadt et al. 2019's
    /// implicit density projection). Surface cells are left alone.
    pub density_correction: f64,
    /// Nominal particles per cell `n₀` for the density correction.
    pub particles_per_cell: f64,
}

impl Default for PressureParams {
    fn default() -> Self {
        PressureParams {
            solver: PressureSolver::Miccg,
            tolerance: 1e-6,
            max_iterations: 2000,
            tau: 0.97,
            sigma: 0.25,
            density_correction: 0.0,
            particles_per_cell: 4.0,
        }
    }
}

/// What a solve did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveStats {
    /// CG iterations.
    pub iterations: usize,
    /// Final `max|r| / max|b|` (0 for an empty or already-divergence-free system).
    pub residual: f64,
    /// Whether the tolerance was reached.
    pub converged: bool,
    /// Liquid cells (unknowns).
    pub unknowns: usize,
}

/// The assembled system on the padded region.
#[derive(Clone, Debug, Default)]
pub struct Poisson {
    /// The cell region (global indices) the system covers.
    pub region: Region,
    /// Padded width (`region width + 2`).
    pub w: usize,
    /// Padded height.
    pub h: usize,
    /// Diagonal; 0 for non-liquid entries.
    pub diag: Vec<f64>,
    /// Coupling of entry `k` with `k + 1` (+x neighbour).
    pub ax: Vec<f64>,
    /// Coupling of entry `k` with `k + w` (+y neighbour).
    pub ay: Vec<f64>,
    /// Right-hand side (Pa).
    pub rhs: Vec<f64>,
    /// Number of liquid cells.
    pub unknowns: usize,
    /// Per padded row, the first and last column holding an unknown (`(1, 0)`, `lo > hi`:
    /// none) — `row_spans` of `diag`, found once at assembly for the solver's kernels.
    pub spans: Vec<(usize, usize)>,
}

/// Whether the u face `(i, j)` is solid (box wall or touching a solid cell).
#[inline]
pub fn u_face_solid(g: &GridSize, kinds: &Field2<CellKind>, i: usize, j: usize) -> bool {
    i == 0
        || i == g.nx
        || kinds.at(i - 1, j) == CellKind::Solid
        || kinds.at(i, j) == CellKind::Solid
}

/// Whether the v face `(i, j)` is solid.
#[inline]
pub fn v_face_solid(g: &GridSize, kinds: &Field2<CellKind>, i: usize, j: usize) -> bool {
    j == 0
        || j == g.ny
        || kinds.at(i, j - 1) == CellKind::Solid
        || kinds.at(i, j) == CellKind::Solid
}

/// Ghost-fluid surface fraction between a liquid cell and an air cell.
#[inline]
pub fn theta(phi_liquid: f32, phi_air: f32) -> f64 {
    let (l, a) = (phi_liquid as f64, phi_air as f64);
    let d = l - a;
    if d >= 0.0 {
        return 1.0;
    }
    (l / d).clamp(THETA_MIN, 1.0)
}

impl Poisson {
    /// Padded index of global cell `(i, j)`.
    #[inline]
    pub fn at(&self, i: usize, j: usize) -> usize {
        (j - self.region.j0 + 1) * self.w + (i - self.region.i0 + 1)
    }

    /// Assembles `A` and `b` over `region` (which must hold every liquid cell).
    pub fn assemble(
        g: &GridSize,
        kinds: &Field2<CellKind>,
        phi: &Field2<f32>,
        vel: &MacVel,
        dt: f32,
        rho: f32,
        region: Region,
    ) -> Poisson {
        let w = region.i1 - region.i0 + 2;
        let h = region.j1 - region.j0 + 2;
        let n = w * h;
        let mut s = Poisson {
            region,
            w,
            h,
            diag: vec![0.0; n],
            ax: vec![0.0; n],
            ay: vec![0.0; n],
            rhs: vec![0.0; n],
            unknowns: 0,
            spans: vec![],
        };
        let liquid = |i: usize, j: usize| kinds.at(i, j) == CellKind::Liquid;
        let scale = -(rho as f64) * g.dx as f64 / dt as f64;
        // Faces with no liquid on either side add nothing (most of a region a splash has
        // stretched), so they are passed over before the solid test.
        // u faces between cells (i-1, j) and (i, j), the box walls excluded
        for j in region.j0..region.j1 {
            for i in region.i0.max(1)..=region.i1.min(g.nx - 1) {
                let (la, lb) = (liquid(i - 1, j), liquid(i, j));
                if (la || lb) && !u_face_solid(g, kinds, i, j) {
                    let (ka, kb) = (s.at_opt(i - 1, j, la), s.at_opt(i, j, lb));
                    let flux = scale * vel.u.at(i, j) as f64;
                    s.add_face(la, lb, ka, kb, 1, phi.at(i - 1, j), phi.at(i, j), flux);
                }
            }
        }
        // v faces between cells (i, j-1) and (i, j)
        for j in region.j0.max(1)..=region.j1.min(g.ny - 1) {
            for i in region.i0..region.i1 {
                let (la, lb) = (liquid(i, j - 1), liquid(i, j));
                if (la || lb) && !v_face_solid(g, kinds, i, j) {
                    let (ka, kb) = (s.at_opt(i, j - 1, la), s.at_opt(i, j, lb));
                    let flux = scale * vel.v.at(i, j) as f64;
                    s.add_face(la, lb, ka, kb, w, phi.at(i, j - 1), phi.at(i, j), flux);
                }
            }
        }
        s.unknowns = s.diag.iter().filter(|&&d| d > 0.0).count();
        s.spans = row_spans(&s.diag, w);
        s
    }

    /// Asks the projection for `∇·u = target(i, j)` (1/s) instead of 0 in each liquid cell:
    /// `b += ρ·dx²·target/Δt`.
    pub fn add_divergence_target(&mut self, g: &GridSize, dt: f32, rho: f32, target: &Field2<f32>) {
        let c = rho as f64 * (g.dx as f64).powi(2) / dt as f64;
        let r = self.region;
        for j in r.j0..r.j1 {
            for i in r.i0..r.i1 {
                let k = self.at(i, j);
                if self.diag[k] > 0.0 {
                    self.rhs[k] += c * target.at(i, j) as f64;
                }
            }
        }
    }

    #[inline]
    fn at_opt(&self, i: usize, j: usize, inside: bool) -> usize {
        if inside {
            self.at(i, j)
        } else {
            usize::MAX
        }
    }

    /// Adds one non-solid face between entries `ka` (lower) and `kb` (upper, `ka + stride`):
    /// its coupling (or ghost-fluid diagonal term) and its scaled flux `flux`, which leaves
    /// `ka` and enters `kb`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn add_face(
        &mut self,
        la: bool,
        lb: bool,
        ka: usize,
        kb: usize,
        stride: usize,
        pa: f32,
        pb: f32,
        flux: f64,
    ) {
        if la {
            self.rhs[ka] += flux;
        }
        if lb {
            self.rhs[kb] -= flux;
        }
        match (la, lb) {
            (true, true) => {
                self.diag[ka] += 1.0;
                self.diag[kb] += 1.0;
                if stride == 1 {
                    self.ax[ka] = -1.0;
                } else {
                    self.ay[ka] = -1.0;
                }
            }
            (true, false) => self.diag[ka] += 1.0 / theta(pa, pb),
            (false, true) => self.diag[kb] += 1.0 / theta(pb, pa),
            (false, false) => {}
        }
    }

    /// `out = A s`.
    pub fn apply(&self, s: &[f64], out: &mut [f64]) {
        let w = self.w;
        let n = s.len();
        out[..w + 1].iter_mut().for_each(|x| *x = 0.0);
        out[n - w - 1..].iter_mut().for_each(|x| *x = 0.0);
        // interior entries only: the padding ring is always zero. Equal-length slices
        // shifted by -w, -1, 0, +1, +w, so the loop carries no bounds checks
        let r = w + 1..n - w - 1;
        let m = r.len();
        let (d, sc) = (&self.diag[r.clone()], &s[r.clone()]);
        let (axc, axl) = (&self.ax[r.clone()], &self.ax[w..w + m]);
        let (ayc, ayd) = (&self.ay[r.clone()], &self.ay[1..1 + m]);
        let (sr, sl) = (&s[w + 2..w + 2 + m], &s[w..w + m]);
        let (su, sd) = (&s[2 * w + 1..2 * w + 1 + m], &s[1..1 + m]);
        for (k, o) in out[r].iter_mut().enumerate() {
            *o = d[k] * sc[k] + axc[k] * sr[k] + axl[k] * sl[k] + ayc[k] * su[k] + ayd[k] * sd[k];
        }
    }

    /// The rows' unknowns (from the first to the last of each row) as a [`Support`] for
    /// the solver's vector kernels.
    pub fn support(&self) -> Support {
        let w = self.w;
        Support::new(
            self.diag.len(),
            self.spans
                .iter()
                .copied()
                .enumerate()
                .filter(|&(_, (lo, hi))| lo <= hi)
                .map(|(j, (lo, hi))| (j * w + lo, j * w + hi + 1)),
        )
    }

    /// [`Self::apply`] on the entries of `sup` only, bit for bit the same there. Every
    /// entry of `out` outside `sup` must already be 0 (it is left alone; the dense form
    /// writes 0 there).
    pub fn apply_on(&self, s: &[f64], out: &mut [f64], sup: &Support) {
        let w = self.w;
        let n = s.len();
        for_each_range(sup, |r| {
            let (a, b) = (r.start.max(w + 1), r.end.min(n - w - 1));
            if a >= b {
                return;
            }
            let (d, sc) = (&self.diag[a..b], &s[a..b]);
            let (axc, axl) = (&self.ax[a..b], &self.ax[a - 1..b - 1]);
            let (ayc, ayd) = (&self.ay[a..b], &self.ay[a - w..b - w]);
            let (sr, sl) = (&s[a + 1..b + 1], &s[a - 1..b - 1]);
            let (su, sd) = (&s[a + w..b + w], &s[a - w..b - w]);
            for (k, o) in out[a..b].iter_mut().enumerate() {
                *o = d[k] * sc[k]
                    + axc[k] * sr[k]
                    + axl[k] * sl[k]
                    + ayc[k] * su[k]
                    + ayd[k] * sd[k];
            }
        });
    }
}

/// Per row of a padded vector of row length `w`, the first and last column holding a
/// nonzero entry (an unknown, for the diagonal or the preconditioner); `(1, 0)` (`lo > hi`)
/// for a row without one.
pub(super) fn row_spans(v: &[f64], w: usize) -> Vec<(usize, usize)> {
    v.chunks(w)
        .map(|row| match row.iter().position(|&x| x != 0.0) {
            Some(lo) => (lo, row.iter().rposition(|&x| x != 0.0).unwrap_or(lo)),
            None => (1, 0),
        })
        .collect()
}

/// Solves `A p = b` by MICCG(0), starting from `p` (warm start).
pub fn solve_miccg(sys: &Poisson, p: &mut [f64], params: &PressureParams) -> SolveStats {
    let mut mic: Option<MicFactors> = None;
    solve_pcg(sys, p, params, |r, z| {
        mic.get_or_insert_with(|| sys.mic_factors(&sys.mic0(params.tau, params.sigma)))
            .apply(r, z);
    })
}

/// Solves `A p = b` by CG preconditioned with one multigrid V-cycle, from `p`.
pub fn solve_mgpcg(
    g: &GridSize,
    kinds: &Field2<CellKind>,
    sys: &Poisson,
    p: &mut [f64],
    params: &PressureParams,
) -> SolveStats {
    let mut mg: Option<super::multigrid::Multigrid> = None;
    solve_pcg(sys, p, params, |r, z| {
        mg.get_or_insert_with(|| super::multigrid::Multigrid::build(g, kinds, sys))
            .vcycle(r, z)
    })
}

/// Solves `A p = b` by CG preconditioned with the diagonal, from `p`.
pub fn solve_jpcg(sys: &Poisson, p: &mut [f64], params: &PressureParams) -> SolveStats {
    solve_pcg(sys, p, params, |r, z| {
        for ((zk, &rk), &d) in z.iter_mut().zip(r).zip(&sys.diag) {
            *zk = if d > 0.0 { rk / d } else { 0.0 };
        }
    })
}

/// `sweeps` plain Jacobi sweeps `p ← p + (b − A p)/diag` from `p`; the stats carry the
/// final residual, `converged` only if it reached the tolerance.
pub fn solve_jacobi(
    sys: &Poisson,
    p: &mut [f64],
    sweeps: usize,
    params: &PressureParams,
) -> SolveStats {
    let n = sys.diag.len();
    let (mut stats, bnorm) = match start(sys, p) {
        Ok(v) => v,
        Err(done) => return done,
    };
    let mut ap = vec![0.0; n];
    for _ in 0..sweeps {
        sys.apply(p, &mut ap);
        for k in 0..n {
            let d = sys.diag[k];
            if d > 0.0 {
                p[k] += (sys.rhs[k] - ap[k]) / d;
            }
        }
    }
    sys.apply(p, &mut ap);
    let rnorm = sys
        .rhs
        .iter()
        .zip(&ap)
        .zip(&sys.diag)
        .filter(|(_, &d)| d > 0.0)
        .fold(0.0f64, |m, ((b, a), _)| m.max((b - a).abs()));
    stats.iterations = sweeps;
    stats.residual = rnorm / bnorm;
    stats.converged = stats.residual <= params.tolerance;
    stats
}

/// The start of every solve: non-liquid entries of the guess set to 0, and the stats and
/// `max|b|`; `Err` with the finished stats (and `p = 0`) when there is nothing to solve
/// (no unknowns, or `b = 0`).
fn start(sys: &Poisson, p: &mut [f64]) -> Result<(SolveStats, f64), SolveStats> {
    for (pk, &d) in p.iter_mut().zip(&sys.diag) {
        if d == 0.0 {
            *pk = 0.0;
        }
    }
    let stats = SolveStats {
        unknowns: sys.unknowns,
        ..Default::default()
    };
    let bnorm = max_abs(&sys.rhs);
    if sys.unknowns == 0 || bnorm == 0.0 {
        p.iter_mut().for_each(|x| *x = 0.0);
        return Err(SolveStats {
            converged: true,
            ..stats
        });
    }
    Ok((stats, bnorm))
}

/// Preconditioned conjugate gradients on `A p = b` from the guess `p`, stopping when
/// `max|r| ≤ tolerance·max|b|` (Bridson 2nd ed., Figure 5.5). `precond(r, z)` writes
/// `z = M⁻¹ r` and is first called only once the warm start is known not to be converged.
pub fn solve_pcg(
    sys: &Poisson,
    p: &mut [f64],
    params: &PressureParams,
    mut precond: impl FnMut(&[f64], &mut [f64]),
) -> SolveStats {
    let n = sys.diag.len();
    let (mut stats, bnorm) = match start(sys, p) {
        Ok(v) => v,
        Err(done) => return done,
    };
    // the vector kernels visit the rows' unknowns only (bit for bit the dense kernels:
    // every other entry of p, r, z, s and t is 0 — b and A p are 0 there), not the whole
    // padded region, which a splash can stretch to the whole grid around a few thousand
    // unknowns
    let sup = sys.support();
    let mut r = vec![0.0; n];
    sys.apply_on(p, &mut r, &sup);
    for_each_range(&sup, |k| {
        for (rk, &b) in r[k.clone()].iter_mut().zip(&sys.rhs[k]) {
            *rk = b - *rk;
        }
    });
    let target = params.tolerance * bnorm;
    let mut rnorm = max_abs(&r);
    if rnorm <= target {
        stats.residual = rnorm / bnorm;
        stats.converged = true;
        return stats;
    }
    let mut z = vec![0.0; n];
    precond(&r, &mut z);
    let mut s = z.clone();
    let mut t = vec![0.0; n];
    let mut sigma = dot_on(&r, &z, &sup);
    for it in 1..=params.max_iterations {
        sys.apply_on(&s, &mut t, &sup);
        let st = dot_on(&s, &t, &sup);
        if st <= 0.0 {
            stats.iterations = it;
            break;
        }
        let alpha = sigma / st;
        rnorm = cg_update_on(alpha, &s, &t, p, &mut r, &sup);
        stats.iterations = it;
        if rnorm <= target {
            stats.converged = true;
            break;
        }
        precond(&r, &mut z);
        let sigma_new = dot_on(&r, &z, &sup);
        let beta = sigma_new / sigma;
        xpby_on(&z, beta, &mut s, &sup);
        sigma = sigma_new;
    }
    stats.residual = rnorm / bnorm;
    stats
}

/// `u ← u − dt/ρ ∇p` on every non-solid face touching liquid, with the ghost-fluid
/// pressure `p_air = p_l (1 − 1/θ)` across the surface. Marks updated faces in the masks.
#[allow(clippy::too_many_arguments)]
pub fn project(
    g: &GridSize,
    kinds: &Field2<CellKind>,
    phi: &Field2<f32>,
    sys: &Poisson,
    p: &[f64],
    dt: f32,
    rho: f32,
    vel: &mut MacVel,
    valid_u: &mut [u8],
    valid_v: &mut [u8],
) {
    use super::transfer::VALID;
    let region = sys.region;
    let c = dt as f64 / (rho as f64 * g.dx as f64);
    let liquid = |i: usize, j: usize| kinds.at(i, j) == CellKind::Liquid;
    let pair = |la: bool, lb: bool, pa: f64, pb: f64, fa: f32, fb: f32| -> f64 {
        match (la, lb) {
            (true, true) => pb - pa,
            (true, false) => -pa / theta(fa, fb),
            (false, true) => pb / theta(fb, fa),
            (false, false) => 0.0,
        }
    };
    for j in region.j0..region.j1 {
        for i in region.i0..=region.i1.min(g.nx) {
            if u_face_solid(g, kinds, i, j) {
                continue;
            }
            let (la, lb) = (liquid(i - 1, j), liquid(i, j));
            if !(la || lb) {
                continue;
            }
            let pa = if la { p[sys.at(i - 1, j)] } else { 0.0 };
            let pb = if lb { p[sys.at(i, j)] } else { 0.0 };
            let gp = pair(la, lb, pa, pb, phi.at(i - 1, j), phi.at(i, j));
            let k = g.uidx(i, j);
            vel.u.data[k] = (vel.u.data[k] as f64 - c * gp) as f32;
            valid_u[k] = VALID;
        }
    }
    for j in region.j0..=region.j1.min(g.ny) {
        for i in region.i0..region.i1 {
            if v_face_solid(g, kinds, i, j) {
                continue;
            }
            let (la, lb) = (liquid(i, j - 1), liquid(i, j));
            if !(la || lb) {
                continue;
            }
            let pa = if la { p[sys.at(i, j - 1)] } else { 0.0 };
            let pb = if lb { p[sys.at(i, j)] } else { 0.0 };
            let gp = pair(la, lb, pa, pb, phi.at(i, j - 1), phi.at(i, j));
            let k = g.vidx(i, j);
            vel.v.data[k] = (vel.v.data[k] as f64 - c * gp) as f32;
            valid_v[k] = VALID;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::cpu::vecops::dot;

    fn column(
        nx: usize,
        ny: usize,
        depth_cells: usize,
        dx: f32,
    ) -> (GridSize, Field2<CellKind>, Field2<f32>) {
        let g = GridSize { nx, ny, dx };
        let mut kinds = Field2::new(nx, ny, CellKind::Air);
        let mut phi = Field2::new(nx, ny, 0.0);
        let surf = depth_cells as f32 * dx;
        for j in 0..ny {
            for i in 0..nx {
                let y = (j as f32 + 0.5) * dx;
                phi.set(i, j, y - surf);
                if y < surf {
                    kinds.set(i, j, CellKind::Liquid);
                }
            }
        }
        (g, kinds, phi)
    }

    #[test]
    fn three_cell_column_gets_hydrostatic_pressure() {
        let (g, kinds, phi) = column(1, 5, 3, 0.1);
        let (dt, rho, grav) = (0.01f32, 1000.0f32, 9.81f32);
        let mut vel = MacVel::zeros(&g);
        for j in 1..g.ny {
            vel.v.set(0, j, -grav * dt);
        }
        let region = Region {
            i0: 0,
            i1: 1,
            j0: 0,
            j1: 3,
        };
        let sys = Poisson::assemble(&g, &kinds, &phi, &vel, dt, rho, region);
        let mut p = vec![0.0; sys.diag.len()];
        let st = solve_miccg(&sys, &mut p, &PressureParams::default());
        assert!(st.converged && st.residual <= 1e-6);
        for j in 0..3 {
            let exact = rho as f64 * grav as f64 * (0.3 - (j as f64 + 0.5) * 0.1);
            let got = p[sys.at(0, j)];
            assert!(
                (got - exact).abs() <= 1e-4 * exact,
                "cell {j}: {got} vs {exact}"
            );
        }
        let mut vu = vec![0u8; vel.u.data.len()];
        let mut vv = vec![0u8; vel.v.data.len()];
        project(
            &g, &kinds, &phi, &sys, &p, dt, rho, &mut vel, &mut vu, &mut vv,
        );
        for j in 1..=3 {
            assert!(
                vel.v.at(0, j).abs() < 1e-6,
                "v at face {j} = {}",
                vel.v.at(0, j)
            );
        }
    }

    /// A deterministic pseudo-random value in [−0.5, 0.5) (test vectors).
    pub(crate) fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    /// A wavy free surface (y = 1 + 0.2 sin 3x, m) over `nx × ny` cells of 0.05 m with a
    /// solid block inside: kinds and phi (shared by the solver and multigrid tests).
    pub(crate) fn wavy_pool(nx: usize, ny: usize) -> (GridSize, Field2<CellKind>, Field2<f32>) {
        let g = GridSize { nx, ny, dx: 0.05 };
        let mut kinds = Field2::new(nx, ny, CellKind::Air);
        let mut phi = Field2::new(nx, ny, 0.0);
        for j in 0..ny {
            for i in 0..nx {
                let x = (i as f32 + 0.5) * g.dx;
                let y = (j as f32 + 0.5) * g.dx;
                let f = y - (1.0 + 0.2 * (3.0 * x).sin());
                phi.set(i, j, f);
                let solid = (15..20).contains(&i) && (4..8).contains(&j);
                let k = if solid {
                    CellKind::Solid
                } else if f < 0.0 {
                    CellKind::Liquid
                } else {
                    CellKind::Air
                };
                kinds.set(i, j, k);
            }
        }
        (g, kinds, phi)
    }

    #[test]
    fn matrix_vector_product_on_the_support_is_the_dense_one_bit_for_bit() {
        // a wavy pool in the whole grid: empty rows above it, ragged rows at its surface
        let (g, kinds, phi) = wavy_pool(40, 32);
        let vel = MacVel::zeros(&g);
        let sys = Poisson::assemble(&g, &kinds, &phi, &vel, 0.01, 1000.0, Region::full(&g));
        let n = sys.diag.len();
        let sup = sys.support();
        let mut seed = 11u64;
        let s: Vec<f64> = (0..n)
            .map(|k| {
                if sys.diag[k] > 0.0 {
                    lcg(&mut seed)
                } else {
                    0.0
                }
            })
            .collect();
        let (mut dense, mut on) = (vec![0.0; n], vec![0.0; n]);
        sys.apply(&s, &mut dense);
        sys.apply_on(&s, &mut on, &sup);
        assert!(dense
            .iter()
            .zip(&on)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        // the support holds every unknown, and far fewer entries than the padded region
        let mut covered = vec![false; n];
        crate::cpu::vecops::for_each_range(&sup, |r| r.for_each(|k| covered[k] = true));
        assert!((0..n).all(|k| sys.diag[k] == 0.0 || covered[k]));
        let visited = covered.iter().filter(|&&c| c).count();
        assert!(visited < n * 3 / 4, "{visited} of {n} entries visited");
    }

    #[test]
    fn matrix_is_symmetric_and_manufactured_problem_solves() {
        let (g, kinds, phi) = wavy_pool(40, 32);
        let vel = MacVel::zeros(&g);
        let region = Region::full(&g);
        let mut sys = Poisson::assemble(&g, &kinds, &phi, &vel, 0.01, 1000.0, region);
        let n = sys.diag.len();
        let mut seed = 7u64;
        let mut rv = |sys: &Poisson| -> Vec<f64> {
            (0..n)
                .map(|k| {
                    if sys.diag[k] > 0.0 {
                        lcg(&mut seed)
                    } else {
                        0.0
                    }
                })
                .collect()
        };
        let (x, y) = (rv(&sys), rv(&sys));
        let (mut ax, mut ay) = (vec![0.0; n], vec![0.0; n]);
        sys.apply(&x, &mut ax);
        sys.apply(&y, &mut ay);
        let (xay, yax) = (dot(&x, &ay), dot(&y, &ax));
        assert!(
            (xay - yax).abs() <= 1e-12 * xay.abs().max(1.0),
            "not symmetric: {xay} vs {yax}"
        );
        // manufactured solution
        let exact = rv(&sys);
        let mut b = vec![0.0; n];
        sys.apply(&exact, &mut b);
        sys.rhs = b;
        let mut p = vec![0.0; n];
        let st = solve_miccg(&sys, &mut p, &PressureParams::default());
        assert!(st.converged, "{st:?}");
        assert!(st.iterations < 200, "{st:?}");
        let err = exact
            .iter()
            .zip(&p)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-3, "max error {err}");
        // every solver on the same system
        let params = PressureParams::default();
        let mut its = vec![];
        for solver in [
            PressureSolver::Miccg,
            PressureSolver::Mgpcg,
            PressureSolver::Jpcg,
            PressureSolver::Jacobi(50),
            PressureSolver::Jacobi(500),
        ] {
            let mut p = vec![0.0; n];
            let st = match solver {
                PressureSolver::Miccg => solve_miccg(&sys, &mut p, &params),
                PressureSolver::Mgpcg => solve_mgpcg(&g, &kinds, &sys, &mut p, &params),
                PressureSolver::Jpcg => solve_jpcg(&sys, &mut p, &params),
                PressureSolver::Jacobi(k) => solve_jacobi(&sys, &mut p, k, &params),
            };
            let err = exact
                .iter()
                .zip(&p)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            eprintln!("{solver}: {st:?}, max error {err:.2e}");
            its.push((st.iterations, st.residual));
            if let PressureSolver::Jacobi(_) = solver {
                assert!(!st.converged && st.residual > 1e-6, "{solver}: {st:?}");
            } else {
                assert!(st.converged && st.residual <= 1e-6, "{solver}: {st:?}");
                assert!(err < 1e-3, "{solver}: max error {err}");
            }
        }
        // the multigrid preconditioner beats the diagonal one and MIC(0); more Jacobi
        // sweeps reduce the residual
        assert!(its[1].0 < its[0].0 && its[1].0 < its[2].0, "{its:?}");
        assert!(its[4].1 < its[3].1, "{its:?}");
    }

    #[test]
    fn solver_names_round_trip_and_bad_ones_are_named() {
        for s in ["miccg", "mgpcg", "jpcg", "jacobi:7"] {
            assert_eq!(s.parse::<PressureSolver>().unwrap().to_string(), s);
        }
        for bad in ["jacobi:0", "jacobi:x", "cg", ""] {
            let e = bad.parse::<PressureSolver>().unwrap_err();
            assert!(
                e.contains(&format!("'{bad}'")) && e.contains("mgpcg"),
                "{e}"
            );
        }
    }
}

#[cfg(test)]
mod target_tests {
    use super::*;

    #[test]
    fn divergence_target_is_met_with_outward_flow() {
        let (nx, ny) = (9, 9);
        let g = GridSize { nx, ny, dx: 0.1 };
        let kinds = Field2::new(nx, ny, CellKind::Liquid);
        let phi = Field2::new(nx, ny, -1.0f32);
        let mut vel = MacVel::zeros(&g);
        let region = Region::full(&g);
        let mut target = Field2::new(nx, ny, 0.0f32);
        target.set(4, 4, 2.0);
        target.set(2, 6, -2.0);
        let mut sys = Poisson::assemble(&g, &kinds, &phi, &vel, 0.01, 1000.0, region);
        sys.add_divergence_target(&g, 0.01, 1000.0, &target);
        let mut p = vec![0.0; sys.diag.len()];
        let st = solve_miccg(&sys, &mut p, &PressureParams::default());
        assert!(st.converged);
        let mut vu = vec![0u8; vel.u.data.len()];
        let mut vv = vec![0u8; vel.v.data.len()];
        project(
            &g, &kinds, &phi, &sys, &p, 0.01, 1000.0, &mut vel, &mut vu, &mut vv,
        );
        let div = |i: usize, j: usize| {
            (vel.u.at(i + 1, j) - vel.u.at(i, j) + vel.v.at(i, j + 1) - vel.v.at(i, j)) / g.dx
        };
        assert!((div(4, 4) - 2.0).abs() < 1e-3, "div {}", div(4, 4));
        assert!((div(2, 6) + 2.0).abs() < 1e-3, "div {}", div(2, 6));
        assert!(
            vel.u.at(5, 4) > 0.0 && vel.u.at(4, 4) < 0.0,
            "flow leaves the expanding cell"
        );
    }
}
