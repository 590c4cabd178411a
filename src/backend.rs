//! The stage interface both backends implement (DESIGN.md, "The one idea").
//!
//! [`crate::sim::Simulation`] calls these in the order of the seed's main loop (its §2.6),
//! so the pipeline is written once; a cross-check is "upload the same state to two
//! backends, run one stage, download, compare".

use crate::cpu::maintain::{MaintainParams, ReseedStats};
use crate::cpu::pressure::{PressureParams, SolveStats};
use crate::cpu::transfer::G2p;
use crate::state::State;
use crate::volume_control::{VolumeControl, VolumeControlState};

/// Small per-frame reduction results (see [`crate::sim::FrameMetrics`] for units).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Measures {
    /// Liquid area from the level set (m²).
    pub volume: f64,
    /// Grid kinetic energy (J/m).
    pub kinetic_energy: f64,
    /// Gravity potential energy of the liquid (J/m).
    pub potential_energy: f64,
    /// Particle kinetic + potential energy (J/m).
    pub particle_energy: f64,
    /// Mean pressure over liquid cells (Pa).
    pub mean_pressure: f64,
    /// Mean speed over liquid cells (m/s).
    pub mean_speed: f64,
    /// Largest speed over liquid cells (m/s).
    pub max_speed: f64,
    /// Largest |∇·u| over liquid cells (1/s).
    pub max_divergence: f64,
    /// Largest x of liquid in the bottom cell row (m).
    pub front_x: f64,
    /// Surface height in the first column (m).
    pub surface_left: f64,
    /// Surface height in the last column (m).
    pub surface_right: f64,
    /// Most particles in one cell.
    pub max_particles_per_cell: usize,
    /// Particles sitting on (within 10⁻³ dx of) another particle.
    pub coincident_particles: usize,
    /// Liquid cells.
    pub liquid_cells: usize,
}

/// What a measure needs from the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeasureParams {
    /// Density (kg/m³).
    pub rho: f64,
    /// Constant gravity (m/s²) the potential energy is measured against.
    pub gravity: [f64; 2],
    /// Mass of one particle (kg/m): initial liquid area × ρ / particle count.
    pub particle_mass: f64,
}

/// The checks a frame's substeps kept on the device ([`Backend::set_deferred_checks`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DeferredChecks {
    /// Largest max speed any substep started with, or the frame ended with (m/s).
    pub max_speed: f32,
    /// Whether every level-set build reached its redistancing fixed point within the sweeps
    /// recorded for it.
    pub level_set_converged: bool,
    /// The worst pressure solve: most iterations, largest residual, and whether every one
    /// converged.
    pub solve: SolveStats,
    /// Whether some solve stopped at the iteration budget recorded for it (fewer than the
    /// solver's cap) without converging: the frame must run again with host checks.
    pub budget_exhausted: bool,
}

/// One method per stage of the step, plus state transfer.
pub trait Backend: Send {
    /// Human-readable backend name (e.g. `cpu (2 threads)`).
    fn name(&self) -> String;
    /// Which kind of backend this is, `"cpu"` or `"gpu"`: the word tables and CSVs
    /// (`stability.csv`'s `backend` column) use, where [`Backend::name`] adds the adapter
    /// or thread count.
    fn kind(&self) -> &'static str;
    /// Whether the stages are parallel loops on the simulation's thread pool (the CPU
    /// backend), whose workers are then kept awake through a frame
    /// ([`crate::pool::FramePool::run_frame`]); a GPU backend's host threads mostly wait.
    fn runs_on_host_threads(&self) -> bool {
        false
    }
    /// Replaces the backend's state.
    fn upload(&mut self, state: &State);
    /// A host copy of the backend's state.
    fn download(&self) -> State;
    /// Sets the particle level set's parameters (the simulation does, from its method,
    /// before the first [`Backend::build_level_set`]).
    fn set_level_set_params(&mut self, params: crate::cpu::level_set::LevelSetParams);
    /// Particles → phi at cell centres, then redistancing; also bins the particles. The
    /// active region is the particles' bounding box grown by `band` cells.
    fn build_level_set(&mut self, band: usize);
    /// phi < 0 → liquid, else air; scene solids stay solid.
    fn classify_cells(&mut self);
    /// Semi-Lagrangian RK3 + cubic advection of the face velocities over `dt` (s).
    fn advect_velocity(&mut self, dt: f32);
    /// Particle velocities → faces (`affine` for APIC); fills the validity masks.
    fn particles_to_grid(&mut self, affine: bool);
    /// Snapshot of the grid velocity for FLIP's `Δu`.
    fn save_old_velocity(&mut self);
    /// `u += a·dt` on every non-solid face near the liquid.
    fn apply_forces(&mut self, accel: [f32; 2], dt: f32);
    /// The volume controller's update ([`crate::volume_control`]): the current level set's
    /// liquid area (m², the measure's sub-cell fractions over the active region) into
    /// [`VolumeControl::update`] with the backend's controller state, which then holds the
    /// uniform divergence target the next [`Self::solve_pressure`] adds over the liquid.
    /// `dt` is the substep's length (s).
    fn control_volume(&mut self, vc: &VolumeControl, dt: f64);
    /// Replaces the controller's state (the target of the next solves and its integral):
    /// zero after [`Self::upload`]; the stage cross-checks set a target directly.
    fn set_volume_control_state(&mut self, s: VolumeControlState);
    /// The controller's state after the last [`Self::control_volume`] (for `metrics.csv`;
    /// a device backend may bring it with the frame's measures). Kept with the frame start
    /// by [`Self::save_frame_start`].
    fn volume_control_state(&self) -> VolumeControlState;
    /// Assembles and solves the ghost-fluid Poisson equation; the divergence target is the
    /// density correction of `params` plus the controller's uniform target.
    fn solve_pressure(&mut self, dt: f32, rho: f32, params: &PressureParams) -> SolveStats;
    /// `u −= dt/ρ ∇p`; solid faces 0.
    fn project(&mut self, dt: f32, rho: f32);
    /// Extends the liquid's face velocities `layers` faces into the air.
    fn extrapolate_velocity(&mut self, layers: usize);
    /// Grid → particle velocities.
    fn grid_to_particles(&mut self, mode: G2p);
    /// Particles by RK3 through the grid, pushed out of solids.
    fn advect_particles(&mut self, dt: f32);
    /// Pushes apart particles closer than the separation radius (bins them first).
    fn separate_particles(&mut self, params: &MaintainParams);
    /// Thins crowded liquid cells and tops up sparse deep ones, holding the total; uses
    /// the current phi and cell kinds; leaves the particles binned. `frame` varies the
    /// jitter.
    fn reseed_particles(&mut self, params: &MaintainParams, frame: u64) -> ReseedStats;
    /// [`Self::reseed_particles`] whose counts may arrive later: a backend that keeps them
    /// where it computed them (the GPU, until the frame's measures are read back) returns
    /// `None` and reports them from [`Self::take_reseed_stats`]; the default reseeds at
    /// once. Every other method sees the reseeded particles either way.
    fn reseed_particles_deferred(
        &mut self,
        params: &MaintainParams,
        frame: u64,
    ) -> Option<ReseedStats> {
        Some(self.reseed_particles(params, frame))
    }
    /// The counts of a [`Self::reseed_particles_deferred`] that returned `None`.
    fn take_reseed_stats(&mut self) -> Option<ReseedStats> {
        None
    }
    /// Number of particles (or markers).
    fn particle_count(&self) -> usize;
    /// Largest particle or face speed near the liquid (m/s), for the CFL substep count.
    fn max_speed(&self) -> f32;
    /// [`Self::max_speed`] of the current state, then [`Self::build_level_set`] with
    /// `band`: one call, so that a device backend can bring the speed back with the level
    /// set's own readback (the GPU's control words carry both) instead of a readback each.
    /// The speed is the one `max_speed` gives before the build (it reads the active region
    /// the build replaces).
    fn max_speed_and_level_set(&mut self, band: usize) -> f32 {
        let v = self.max_speed();
        self.build_level_set(band);
        v
    }
    /// Keeps a copy of everything a frame's substeps change (particles, face velocities,
    /// pressure, phi, cell kinds and the caches that describe them), for
    /// [`Self::restore_frame_start`]: the frame redo of [`crate::sim::Fixes`]. Called at
    /// the start of every frame that may be redone, so a device backend copies on the
    /// device.
    fn save_frame_start(&mut self);
    /// Puts back the state [`Self::save_frame_start`] kept (which stays kept, for another
    /// redo); the particles need binning again (the next level-set build does it).
    fn restore_frame_start(&mut self);
    /// Whether this backend would rather plan a frame's substeps once, at the frame's
    /// start, and keep its per-substep checks on the device ([`Self::set_deferred_checks`])
    /// — the GPU, whose every host check is a round trip (default `false`: the CPU plans
    /// before each substep, [`crate::sim::SubstepPlan`]).
    fn prefers_frame_plan(&self) -> bool {
        false
    }
    /// With `on`, the level-set builds and pressure solves recorded from now on keep their
    /// checks where they run (a device backend: the redistancing's fixed point, the CG's
    /// convergence within an iteration budget, and the max speed the substeps started
    /// with, accumulated into words that the frame's measures bring back, so a frame has
    /// one readback) and may return placeholders: [`Self::max_speed_and_level_set`] 0 and
    /// [`Self::solve_pressure`] a converged zero; [`Self::deferred_checks`] gives the
    /// frame's real figures after its [`Self::measure`]. Turning it on starts a new
    /// frame's accumulation. Default: ignored (the host checks at once).
    fn set_deferred_checks(&mut self, _on: bool) {}
    /// What the deferred checks saw since they were turned on (after the frame's
    /// [`Self::measure`]), or `None` when this backend checks at once.
    fn deferred_checks(&mut self) -> Option<DeferredChecks> {
        None
    }
    /// The frame's reductions.
    fn measure(&mut self, params: &MeasureParams) -> Measures;
    /// A failure that ended the backend's work (e.g. a lost GPU device), if any: stages
    /// after it do nothing, and a run stops with this message.
    fn fault(&self) -> Option<String> {
        None
    }
    /// Tags the work recorded from now on with a pipeline stage (an index into
    /// [`crate::sim::STAGES`]), or with none; a backend that times its stages on a device
    /// uses it (default: ignored).
    fn set_stage(&mut self, _stage: Option<usize>) {}
    /// The device time per stage (ms) since the last call, when the backend measures it
    /// itself (GPU timestamp queries); `None`: the caller's wall-clock stage timings stand.
    fn device_stage_times(&mut self) -> Option<crate::sim::StageTimes> {
        None
    }
    /// The device buffers the interactive view can draw from directly, when the state
    /// lives on a GPU (see [`crate::view::render::FieldBuffers`]); `None` on the host.
    fn view_buffers(&self) -> Option<crate::view::render::FieldBuffers<'_>> {
        None
    }
}
