//! The CPU reference backend: every stage over host arrays, threaded with rayon, SIMD in
//! the solver's vector kernels. It is both the fallback and the oracle the GPU is checked
//! against.
//!
//! Work is restricted to the *active region*: the bounding box of the particles grown by
//! a band wide enough for the velocity extrapolation, so cost follows the water, not the box.
//!
//! Threads: the parallel loops hand rayon small jobs (`with_max_len`: one band of rows or
//! one particle chunk per job). Left to itself, rayon splits a loop into about four pieces
//! per two threads and steals from there, so a loop over a few dozen bands of very unequal
//! cost (a sloped water body puts most particles in the bottom bands) ran mostly on one
//! thread; small jobs let the idle thread take the next band. Each job writes only its own
//! rows or particles, so the split changes no result.

pub mod advect;
pub mod bins;
pub mod extrapolate;
pub mod interp;
pub mod level_set;
pub mod maintain;
pub mod measure;
pub mod mic;
pub mod multigrid;
pub mod particles;
pub mod pressure;
pub mod transfer;
pub mod vecops;

use crate::backend::{Backend, MeasureParams, Measures};
use crate::grid::{CellKind, Field2, GridSize, MacVel, Region};
use crate::state::{Particles, State};
use crate::volume_control::{VolumeControl, VolumeControlState};
use bins::Bins;
use level_set::LevelSetParams;
use maintain::{MaintainParams, ReseedStats};
use pressure::{Poisson, PressureParams, PressureSolver, SolveStats};
use transfer::{G2p, FIXED, UNKNOWN};

/// Excess particle density (relative) tolerated before the density correction acts: only
/// neighbourhoods more than 50 % over the nominal count are spread out, so the counting
/// noise of a calm flow does not inflate it.
pub const DENSITY_DEADBAND: f64 = 0.5;

/// Face window `(i0, i1, j0, j1)` of the u faces of a cell region.
fn u_window(g: &GridSize, r: Region) -> (usize, usize, usize, usize) {
    (r.i0, (r.i1 + 1).min(g.nx + 1), r.j0, r.j1)
}

/// Face window of the v faces of a cell region.
fn v_window(g: &GridSize, r: Region) -> (usize, usize, usize, usize) {
    (r.i0, r.i1, r.j0, (r.j1 + 1).min(g.ny + 1))
}

/// The reference backend.
pub struct CpuBackend {
    st: State,
    scratch_particles: Particles,
    bins: Bins,
    /// Whether `bins` (and the particle order) matches the current particle positions.
    binned: bool,
    level_set: LevelSetParams,
    /// The regions the stages work on and the face validity masks.
    cov: Coverage,
    /// Which faces are solid (`FIXED`) and which are not (`UNKNOWN`): the mask to reset to.
    base_u: Vec<u8>,
    base_v: Vec<u8>,
    /// Destination buffers for out-of-place stages.
    vel_scratch: MacVel,
    /// FLIP's grid snapshot.
    old_vel: Option<MacVel>,
    /// Signed distance to scene solids (m), only when the scene has any.
    solid_phi: Option<Field2<f32>>,
    poisson: Poisson,
    /// Divergence the projection aims for per cell (1/s): 0, or the density correction.
    div_target: Field2<f32>,
    /// max |∇·u − target| over the liquid right after the last projection (1/s).
    projected_divergence: f64,
    threads: usize,
    /// The volume controller's state ([`Backend::control_volume`]).
    volume_control: VolumeControlState,
    /// The liquid area (m²) the last [`Backend::measure`] found, while phi is still the one
    /// it measured: a frame's first [`Backend::control_volume`] takes it instead of summing
    /// the same fractions again (the same value, bit for bit).
    measured_area: Option<f64>,
    /// The frame start kept by [`Backend::save_frame_start`].
    saved: Option<Box<FrameStart>>,
}

/// Where the state lives: the regions every stage is restricted to and the face validity
/// masks, caches derived from the state (and kept with it by
/// [`Backend::save_frame_start`]).
#[derive(Clone, Debug)]
struct Coverage {
    /// Cells every stage works on this step.
    active: Region,
    /// Last step's active region (reset before the new one is filled).
    prev_active: Region,
    /// Bounding region of the liquid cells.
    liquid_region: Region,
    /// The region the last pressure solve wrote.
    pressure_region: Region,
    /// Validity of each face: `VALID`, `UNKNOWN`, or `FIXED` (solid).
    valid_u: Vec<u8>,
    valid_v: Vec<u8>,
}

/// What [`Backend::save_frame_start`] keeps: the state and the caches that describe it.
struct FrameStart {
    st: State,
    cov: Coverage,
    volume_control: VolumeControlState,
}

impl CpuBackend {
    /// A backend for `state`, reporting `threads` in its name.
    pub fn new(state: &State, threads: usize) -> Self {
        let g = state.grid;
        let mut b = CpuBackend {
            st: State::empty(g),
            scratch_particles: Particles::default(),
            bins: Bins::default(),
            binned: false,
            level_set: LevelSetParams::default(),
            cov: Coverage {
                active: Region::full(&g),
                prev_active: Region::full(&g),
                liquid_region: Region::default(),
                pressure_region: Region::default(),
                valid_u: vec![],
                valid_v: vec![],
            },
            base_u: vec![],
            base_v: vec![],
            vel_scratch: MacVel::zeros(&g),
            old_vel: None,
            solid_phi: None,
            poisson: Poisson::default(),
            div_target: Field2::new(0, 0, 0.0),
            projected_divergence: 0.0,
            threads,
            volume_control: VolumeControlState::default(),
            measured_area: None,
            saved: None,
        };
        b.upload(state);
        b
    }

    /// Bins the particles by cell (a stable counting sort, `bins::sort_by_cell`) unless the
    /// bins already describe their positions: separation and reseeding leave them binned,
    /// so the level set that follows them does not sort again.
    fn bin_particles(&mut self) {
        if !self.binned {
            let g = self.st.grid;
            bins::sort_by_cell(
                &g,
                &mut self.st.particles,
                &mut self.scratch_particles,
                &mut self.bins,
            );
            self.binned = true;
        }
    }

    /// The level-set parameters in use.
    pub fn level_set_params(&self) -> LevelSetParams {
        self.level_set
    }

    /// The cells the last step worked on.
    pub fn active_region(&self) -> Region {
        self.cov.active
    }

    /// Read access to the live state (no copy).
    pub fn state(&self) -> &State {
        &self.st
    }

    fn far(&self) -> f32 {
        (self.st.grid.nx + self.st.grid.ny) as f32 * self.st.grid.dx
    }

    /// Builds the static masks and the solid distance field from `st.solid`.
    fn prepare_static(&mut self) {
        let g = self.st.grid;
        let solid = |i: usize, j: usize| self.st.solid.at(i, j);
        let mut bu = vec![UNKNOWN; (g.nx + 1) * g.ny];
        for j in 0..g.ny {
            for i in 0..=g.nx {
                if i == 0 || i == g.nx || solid(i - 1, j) || solid(i, j) {
                    bu[g.uidx(i, j)] = FIXED;
                }
            }
        }
        let mut bv = vec![UNKNOWN; g.nx * (g.ny + 1)];
        for j in 0..=g.ny {
            for i in 0..g.nx {
                if j == 0 || j == g.ny || solid(i, j - 1) || solid(i, j) {
                    bv[g.vidx(i, j)] = FIXED;
                }
            }
        }
        self.solid_phi = if self.st.has_solid_cells() {
            let mut sp = Field2::new(g.nx, g.ny, 0.0f32);
            for k in 0..g.cells() {
                sp.data[k] = if self.st.solid.data[k] {
                    -0.5 * g.dx
                } else {
                    0.5 * g.dx
                };
            }
            level_set::fast_sweep(&g, Region::full(&g), self.far(), &mut sp);
            Some(sp)
        } else {
            None
        };
        self.cov.valid_u = bu.clone();
        self.cov.valid_v = bv.clone();
        self.base_u = bu;
        self.base_v = bv;
    }

    /// Resets the masks of the active window to the static solid/unknown pattern.
    fn reset_masks(&mut self) {
        let g = self.st.grid;
        let reset = |valid: &mut [u8],
                     base: &[u8],
                     w: usize,
                     (ia, ib, ja, jb): (usize, usize, usize, usize)| {
            for j in ja..jb {
                valid[j * w + ia..j * w + ib].copy_from_slice(&base[j * w + ia..j * w + ib]);
            }
        };
        reset(
            &mut self.cov.valid_u,
            &self.base_u,
            g.nx + 1,
            u_window(&g, self.cov.active),
        );
        reset(
            &mut self.cov.valid_v,
            &self.base_v,
            g.nx,
            v_window(&g, self.cov.active),
        );
    }

    /// Base kind of a cell when no liquid is there.
    fn empty_kind(&self, i: usize, j: usize) -> CellKind {
        if self.st.solid.at(i, j) {
            CellKind::Solid
        } else {
            CellKind::Air
        }
    }
}

impl Backend for CpuBackend {
    fn set_level_set_params(&mut self, params: LevelSetParams) {
        self.level_set = params;
    }

    fn runs_on_host_threads(&self) -> bool {
        true
    }
    fn kind(&self) -> &'static str {
        "cpu"
    }
    fn name(&self) -> String {
        format!(
            "cpu ({} thread{})",
            self.threads,
            if self.threads == 1 { "" } else { "s" }
        )
    }

    fn upload(&mut self, state: &State) {
        self.st = state.clone();
        self.vel_scratch = MacVel::zeros(&state.grid);
        self.div_target = Field2::new(state.grid.nx, state.grid.ny, 0.0);
        self.prepare_static();
        self.cov.active = Region::full(&state.grid);
        self.cov.prev_active = self.cov.active;
        self.old_vel = None;
        self.bins = Bins::default();
        self.binned = false;
        self.volume_control = VolumeControlState::default();
        self.measured_area = None;
    }

    fn download(&self) -> State {
        self.st.clone()
    }

    fn build_level_set(&mut self, band: usize) {
        self.measured_area = None;
        let g = self.st.grid;
        self.bin_particles();
        let new_active = if self.st.particles.is_empty() {
            Region::default()
        } else {
            self.bins.region.dilate(band, &g)
        };
        // forget what the previous region held
        let far = self.far();
        for j in self.cov.prev_active.j0..self.cov.prev_active.j1 {
            for i in self.cov.prev_active.i0..self.cov.prev_active.i1 {
                self.st.phi.set(i, j, far);
                let kind = self.empty_kind(i, j);
                self.st.kinds.set(i, j, kind);
            }
        }
        self.cov.active = new_active;
        self.cov.prev_active = new_active;
        level_set::phi_from_particles(
            &g,
            &self.st.particles,
            &self.bins,
            &self.level_set,
            new_active,
            &mut self.st.phi,
        );
        let cap = far.min(self.level_set.distance_cap * g.dx);
        level_set::fast_sweep(&g, new_active, cap, &mut self.st.phi);
    }

    fn classify_cells(&mut self) {
        let a = self.cov.active;
        let mut lr = Region {
            i0: usize::MAX,
            i1: 0,
            j0: usize::MAX,
            j1: 0,
        };
        for j in a.j0..a.j1 {
            for i in a.i0..a.i1 {
                let kind = if self.st.solid.at(i, j) {
                    CellKind::Solid
                } else if self.st.phi.at(i, j) < 0.0 {
                    lr = Region {
                        i0: lr.i0.min(i),
                        i1: lr.i1.max(i + 1),
                        j0: lr.j0.min(j),
                        j1: lr.j1.max(j + 1),
                    };
                    CellKind::Liquid
                } else {
                    CellKind::Air
                };
                self.st.kinds.set(i, j, kind);
            }
        }
        self.cov.liquid_region = if lr.i1 == 0 { Region::default() } else { lr };
    }

    fn advect_velocity(&mut self, dt: f32) {
        let g = self.st.grid;
        let (wu, wv) = (u_window(&g, self.cov.active), v_window(&g, self.cov.active));
        // faces outside the window keep their values in the destination too
        self.vel_scratch.u.data.copy_from_slice(&self.st.vel.u.data);
        self.vel_scratch.v.data.copy_from_slice(&self.st.vel.v.data);
        advect::advect_velocity(
            &self.st.vel,
            &mut self.vel_scratch,
            &self.base_u,
            &self.base_v,
            g.dx,
            dt,
            wu,
            wv,
        );
        std::mem::swap(&mut self.st.vel, &mut self.vel_scratch);
    }

    fn particles_to_grid(&mut self, affine: bool) {
        let g = self.st.grid;
        self.reset_masks();
        transfer::particles_to_grid(
            &g,
            &self.st.particles,
            &self.bins,
            affine,
            self.cov.active,
            &mut self.st.vel,
            &mut self.cov.valid_u,
            &mut self.cov.valid_v,
        );
    }

    fn save_old_velocity(&mut self) {
        match &mut self.old_vel {
            Some(o) => {
                o.u.data.copy_from_slice(&self.st.vel.u.data);
                o.v.data.copy_from_slice(&self.st.vel.v.data);
            }
            None => self.old_vel = Some(self.st.vel.clone()),
        }
    }

    fn apply_forces(&mut self, accel: [f32; 2], dt: f32) {
        let g = self.st.grid;
        let add = |f: &mut Field2<f32>,
                   mask: &[u8],
                   (ia, ib, ja, jb): (usize, usize, usize, usize),
                   dv: f32| {
            for j in ja..jb {
                for i in ia..ib {
                    let k = j * f.w + i;
                    if mask[k] != FIXED {
                        f.data[k] += dv;
                    }
                }
            }
        };
        add(
            &mut self.st.vel.u,
            &self.base_u,
            u_window(&g, self.cov.active),
            accel[0] * dt,
        );
        add(
            &mut self.st.vel.v,
            &self.base_v,
            v_window(&g, self.cov.active),
            accel[1] * dt,
        );
    }

    fn control_volume(&mut self, vc: &VolumeControl, dt: f64) {
        let volume = self
            .measured_area
            .unwrap_or_else(|| measure::liquid_area(&self.st.grid, &self.st.phi, self.cov.active));
        self.volume_control = vc.update(volume, dt, self.volume_control);
    }

    fn set_volume_control_state(&mut self, s: VolumeControlState) {
        self.volume_control = s;
    }

    fn volume_control_state(&self) -> VolumeControlState {
        self.volume_control
    }

    fn solve_pressure(&mut self, dt: f32, rho: f32, params: &PressureParams) -> SolveStats {
        let g = self.st.grid;
        let volume_divergence = self.volume_control.divergence;
        let lr = self.cov.liquid_region;
        use rayon::prelude::*;
        // the matrix, and the divergence targets (rows in parallel) beside it
        let (st, bins) = (&self.st, &self.bins);
        let targets = &mut self.div_target;
        let target = |i: usize, j: usize| -> f32 {
            if st.kinds.at(i, j) != CellKind::Liquid {
                return 0.0;
            }
            let density = if params.density_correction > 0.0 {
                density_excess(&g, &st.kinds, bins, i, j, params.particles_per_cell)
                    .map_or(0.0, |e| {
                        params.density_correction * (e - DENSITY_DEADBAND).max(0.0) / dt as f64
                    })
            } else {
                0.0
            };
            (density + volume_divergence) as f32
        };
        let (poisson, ()) = rayon::join(
            || Poisson::assemble(&g, &st.kinds, &st.phi, &st.vel, dt, rho, lr),
            || {
                let w = targets.w;
                targets.data[lr.j0 * w..lr.j1 * w]
                    .par_chunks_mut(w)
                    // four rows per job (see the module doc, "Threads")
                    .with_max_len(4)
                    .enumerate()
                    .for_each(|(r, row)| {
                        for (i, t) in row.iter_mut().enumerate().take(lr.i1).skip(lr.i0) {
                            *t = target(i, lr.j0 + r);
                        }
                    })
            },
        );
        self.poisson = poisson;
        if params.density_correction > 0.0 || volume_divergence != 0.0 {
            self.poisson
                .add_divergence_target(&g, dt, rho, &self.div_target);
        }
        let sys = &self.poisson;
        // warm start from the last pressure
        let mut p = vec![0.0f64; sys.diag.len()];
        for j in lr.j0..lr.j1 {
            for i in lr.i0..lr.i1 {
                p[sys.at(i, j)] = self.st.pressure.at(i, j) as f64;
            }
        }
        let stats = match params.solver {
            PressureSolver::Miccg => pressure::solve_miccg(sys, &mut p, params),
            PressureSolver::Mgpcg => pressure::solve_mgpcg(&g, &self.st.kinds, sys, &mut p, params),
            PressureSolver::Jpcg => pressure::solve_jpcg(sys, &mut p, params),
            PressureSolver::Jacobi(n) => pressure::solve_jacobi(sys, &mut p, n, params),
        };
        // cells that held liquid last solve but not now carry no stale pressure
        let old = self.cov.pressure_region;
        for j in old.j0..old.j1 {
            for i in old.i0..old.i1 {
                if !lr.contains(i, j) {
                    self.st.pressure.set(i, j, 0.0);
                }
            }
        }
        self.cov.pressure_region = lr;
        for j in lr.j0..lr.j1 {
            for i in lr.i0..lr.i1 {
                let v = if self.st.kinds.at(i, j) == CellKind::Liquid {
                    p[sys.at(i, j)] as f32
                } else {
                    0.0
                };
                self.st.pressure.set(i, j, v);
            }
        }
        stats
    }

    fn project(&mut self, dt: f32, rho: f32) {
        let g = self.st.grid;
        self.reset_masks();
        let sys = &self.poisson;
        // Applies the pressure as stored (f32), not the solver's f64 vector: the stored
        // field is what upload/download carry, so a backend restarted from a State projects
        // identically. (Switching to the f64 vector changes results at rounding level, and
        // the runs are sensitive to that: see the note on issue 2.)
        let lr = self.cov.liquid_region;
        let mut p = vec![0.0f64; sys.diag.len()];
        for j in lr.j0..lr.j1 {
            for i in lr.i0..lr.i1 {
                p[sys.at(i, j)] = self.st.pressure.at(i, j) as f64;
            }
        }
        pressure::project(
            &g,
            &self.st.kinds,
            &self.st.phi,
            sys,
            &p,
            dt,
            rho,
            &mut self.st.vel,
            &mut self.cov.valid_u,
            &mut self.cov.valid_v,
        );
        let st = &self.st;
        self.projected_divergence = measure::liquid_stats(
            &g,
            &st.kinds,
            &st.vel,
            &st.pressure,
            &self.div_target,
            self.cov.liquid_region,
        )
        .2;
    }

    fn extrapolate_velocity(&mut self, layers: usize) {
        let g = self.st.grid;
        // one component: its layers, then the faces they did not reach carry no stale
        // velocity
        let component =
            |f: &mut Field2<f32>, valid: &mut [u8], window: (usize, usize, usize, usize)| {
                extrapolate::extrapolate(f, valid, window, layers);
                let (ia, ib, ja, jb) = window;
                for j in ja..jb {
                    for i in ia..ib {
                        if valid[j * f.w + i] == UNKNOWN {
                            f.data[j * f.w + i] = 0.0;
                        }
                    }
                }
            };
        // u and v are independent: side by side (the same numbers either way)
        let (wu, wv) = (u_window(&g, self.cov.active), v_window(&g, self.cov.active));
        let (u, v) = (&mut self.st.vel.u, &mut self.st.vel.v);
        let (valid_u, valid_v) = (&mut self.cov.valid_u, &mut self.cov.valid_v);
        rayon::join(|| component(u, valid_u, wu), || component(v, valid_v, wv));
    }

    fn grid_to_particles(&mut self, mode: G2p) {
        let g = self.st.grid;
        transfer::grid_to_particles(
            &g,
            &self.st.vel,
            self.old_vel.as_ref(),
            mode,
            &mut self.st.particles,
        );
    }

    fn advect_particles(&mut self, dt: f32) {
        let g = self.st.grid;
        particles::advect_particles(
            &g,
            &self.st.vel,
            self.solid_phi.as_ref(),
            dt,
            &mut self.st.particles,
        );
        self.binned = false;
    }

    fn separate_particles(&mut self, params: &MaintainParams) {
        let g = self.st.grid;
        self.bin_particles();
        maintain::separate_particles(
            &g,
            &self.st.particles,
            &self.bins,
            self.solid_phi.as_ref(),
            params,
            &mut self.scratch_particles,
        );
        std::mem::swap(&mut self.st.particles, &mut self.scratch_particles);
        self.binned = false;
        self.bin_particles();
    }

    fn reseed_particles(&mut self, params: &MaintainParams, frame: u64) -> ReseedStats {
        let g = self.st.grid;
        self.bin_particles();
        let (stats, how) = maintain::reseed_particles(
            &g,
            &self.st.particles,
            &mut self.bins,
            &self.st.phi,
            &self.st.kinds,
            &self.st.vel,
            params,
            frame,
            &mut self.scratch_particles,
        );
        match how {
            // the particles and their bins stand as they are
            maintain::Reseeded::Unchanged => {}
            // the new order is the sorted one, and the bins describe it
            maintain::Reseeded::Sorted => {
                std::mem::swap(&mut self.st.particles, &mut self.scratch_particles)
            }
            // a new particle rounded into another cell: sort again
            maintain::Reseeded::Appended => {
                std::mem::swap(&mut self.st.particles, &mut self.scratch_particles);
                self.binned = false;
                self.bin_particles();
            }
        }
        stats
    }

    fn particle_count(&self) -> usize {
        self.st.particles.len()
    }

    fn max_speed(&self) -> f32 {
        let g = self.st.grid;
        let p = &self.st.particles;
        let mut m = 0.0f32;
        if p.has_velocity() {
            for k in 0..p.len() {
                m = m.max(p.vx[k].abs().max(p.vy[k].abs()));
            }
        }
        let fmax = |f: &Field2<f32>, (ia, ib, ja, jb): (usize, usize, usize, usize)| {
            let mut m = 0.0f32;
            for j in ja..jb {
                for i in ia..ib {
                    m = m.max(f.data[j * f.w + i].abs());
                }
            }
            m
        };
        m.max(fmax(&self.st.vel.u, u_window(&g, self.cov.active)))
            .max(fmax(&self.st.vel.v, v_window(&g, self.cov.active)))
    }

    fn save_frame_start(&mut self) {
        self.saved = Some(Box::new(FrameStart {
            st: self.st.clone(),
            cov: self.cov.clone(),
            volume_control: self.volume_control,
        }));
    }

    fn restore_frame_start(&mut self) {
        let Some(s) = self.saved.as_ref() else {
            return;
        };
        self.st.clone_from(&s.st);
        self.cov.clone_from(&s.cov);
        self.volume_control = s.volume_control;
        self.measured_area = None;
        self.binned = false;
    }

    fn measure(&mut self, mp: &MeasureParams) -> Measures {
        let m = measure::frame_measures(
            &self.st,
            self.cov.active,
            self.cov.liquid_region,
            &self.div_target,
            self.projected_divergence,
            self.bins.max_count(),
            self.binned.then_some(&self.bins),
            mp,
        );
        self.measured_area = Some(m.volume);
        m
    }
}

/// Relative particle-density excess `n̄/n₀ − 1` of an interior liquid cell, with `n̄` the
/// mean count over its 3×3 neighbourhood; `None` unless all nine cells are liquid (the
/// surface layer is sparse by nature and is left alone).
fn density_excess(
    g: &GridSize,
    kinds: &Field2<CellKind>,
    bins: &Bins,
    i: usize,
    j: usize,
    n0: f64,
) -> Option<f64> {
    if i == 0 || j == 0 || i + 1 >= g.nx || j + 1 >= g.ny {
        return None;
    }
    let mut n = 0usize;
    for jj in j - 1..=j + 1 {
        for ii in i - 1..=i + 1 {
            if kinds.at(ii, jj) != CellKind::Liquid {
                return None;
            }
        }
        n += bins
            .row_range(i as isize - 1, i as isize + 1, jj as isize)
            .len();
    }
    Some(n as f64 / (9.0 * n0) - 1.0)
}
