//! The simulation loop, written once: the seed's main loop (§2.6) as named stages over a
//! [`Backend`], with CFL substepping and per-stage timings.
//!
//! ```text
//! plan the substep         dt from the max speed (CFL); a substep after the first gets
//!                          its build_level_set in the same backend call
//!                          (max_speed_and_level_set: one GPU readback for both);
//!                          or, the frame plan (SubstepPlan::Frame, the GPU's default),
//!                          every substep planned at the frame's start and the speeds
//!                          checked at its end (no host round trip inside a frame)
//! step(dt):
//!   build_level_set        particles -> phi (Zhu–Bridson) -> fast sweeping
//!   classify_cells         phi < 0 -> liquid, else air; solids from the scene
//!   SL:   advect_velocity  RK3 backtrace + clamped Catmull-Rom, out of place
//!   PIC*: particles_to_grid  (+ extrapolate, + FLIP's u_old snapshot; APIC affine)
//!   apply_forces           gravity(t) + the scene's oscillating term
//!   control_volume         the volume controller's divergence target from phi's area
//!   solve_pressure         ghost-fluid Poisson, MICCG(0)
//!   project                u -= dt/rho grad p
//!   extrapolate_velocity   into the air band, >= CFL + 2 layers
//!   PIC*: grid_to_particles  PIC / FLIP blend / APIC
//!   advect_particles       RK3 through the grid, pushed out of solids
//! once per frame:
//!   separate_particles     push apart particles closer than 0.8 x their spacing
//!   build_level_set, classify_cells   (with the frame's end speed, the CFL column)
//!   reseed_particles       thin crowded cells, top up sparse deep ones
//!   measure                reductions, then the failure detector
//! redo the frame           from its start when its CFL number went past the detector's
//!                          bound, or when a check deferred to the device failed
//! ```

use crate::backend::{Backend, MeasureParams, Measures};
use crate::cpu::level_set::LevelSetParams;
use crate::cpu::maintain::{MaintainParams, ReseedStats};
use crate::cpu::pressure::{PressureParams, SolveStats};
use crate::cpu::transfer::G2p;
use crate::cpu::CpuBackend;
use crate::failure::{Detector, DetectorParams, FrameCheck};
use crate::grid::{CellKind, Field2, GridSize};
use crate::scene::{MethodName as Method, Scene};
use crate::state::{Particles, State};
use crate::volume_control::VolumeControl;
pub use crate::volume_control::VOLUME_CONTROL_MIN_TIME_S;
use std::time::Instant;

/// Stage names, in pipeline order; metrics carry one `ms_<stage>` column each.
pub const STAGES: [&str; 14] = [
    "build_level_set",
    "classify_cells",
    "advect_velocity",
    "particles_to_grid",
    "apply_forces",
    "control_volume",
    "solve_pressure",
    "project",
    "extrapolate_velocity",
    "grid_to_particles",
    "advect_particles",
    "separate_particles",
    "reseed_particles",
    "measure",
];

/// Index of each stage in [`STAGES`].
#[derive(Clone, Copy, Debug)]
#[allow(missing_docs)]
pub enum Stage {
    BuildLevelSet = 0,
    ClassifyCells,
    AdvectVelocity,
    ParticlesToGrid,
    ApplyForces,
    ControlVolume,
    SolvePressure,
    Project,
    ExtrapolateVelocity,
    GridToParticles,
    AdvectParticles,
    SeparateParticles,
    ReseedParticles,
    Measure,
}

/// Milliseconds spent per stage (a `Counters` struct instead of timing macros).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes(pub [f64; STAGES.len()]);

impl StageTimes {
    /// Total (ms).
    pub fn total(&self) -> f64 {
        self.0.iter().sum()
    }
}

/// Default gain of the particle-density correction (fraction of a cell's excess particle
/// density removed per substep); see [`PressureParams::density_correction`].
pub const DEFAULT_DENSITY_CORRECTION: f64 = 0.1;

/// The stability fixes of issue 5, each switchable (all on by default).
///
/// - `separation`: pairwise push-out of particles closer than this fraction of their
///   nominal spacing, once per frame (Bridson 2nd ed. §7.3; Ando & Tsuruno 2011); 0 = off.
/// - `reseed`: particles per liquid cell kept between ½ and 2× the nominal count, the
///   total held steady, new particles given the grid velocity (Bridson §7.4; seed §4.2).
/// - `volume_control`: a uniform divergence target from the volume error, a PI controller
///   of Kim et al. 2007's form (`k_p = 2.3/(N Δt)`, `k_i = k_p²/16`), so drift does not
///   accumulate; works for `sl` too, whose level set otherwise grows. It runs at every
///   substep ([`crate::volume_control`], the `control_volume` stage), with `Δt` the
///   substep. Kim et al. use `N = 25`; we use 3 steps: an error decays by about
///   `1 − 2.3/N` per step, `N = 3` is the fastest whole number that does not overshoot
///   (`N = 1` oscillates and grows, measured), and it halved the volume excursions of the
///   sloshing scenes against `N = 10` when the controller still acted once per frame
///   (`shake`, 128², 900 frames: sl −1.89…+2.40 % → −0.74…+1.03 %, flip −0.93…+2.30 →
///   −0.63…+0.90, apic −0.89…+2.05 → −0.93…+1.05; `N = 25` let apic end at −1.25 % at
///   64²). Acting every substep brought every method on `hat`, `tilted`, `block` and
///   `shake` within ±0.5 % on every frame (session 30, 128²).
///
/// - `redo_fast_frames`: step rejection for the CFL substepping. A frame whose substeps ran
///   faster than the failure detector's CFL bound (`cfl_factor ×` the setting, 2 by default:
///   the flow sped up within a substep, e.g. a splash closing an air pocket, faster than the
///   plan's gravity-plus-shaking allowance) is discarded and run again from its start with
///   every substep planned from at least the speed it reached, like an adaptive ODE
///   integrator rejecting a step whose error estimate is too large (Hairer, Nørsett & Wanner,
///   *Solving ODEs I*, §II.4). At most [`MAX_FRAME_REDOS`] times; not when the substep cap
///   bound the frame (more substeps are not allowed then). A frame that never exceeds the
///   bound runs exactly as without it.
///
/// The particle-density correction ([`PressureParams::density_correction`]) and CFL
/// substepping ([`SimConfig::max_substeps`]) are the other two fixes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fixes {
    /// Separation radius / nominal spacing (0 = off).
    pub separation: f32,
    /// Reseeding on/off.
    pub reseed: bool,
    /// Volume control on/off.
    pub volume_control: bool,
    /// The volume controller's time constant in substeps `N` (`k_p = 2.3/(N Δt)`, `Δt`
    /// the substep: a volume error decays tenfold in `N` substeps), never shorter than
    /// [`VOLUME_CONTROL_MIN_TIME_S`].
    pub volume_steps: f64,
    /// Redo a frame whose substeps exceeded the detector's CFL bound.
    pub redo_fast_frames: bool,
}

/// How many times one frame may be redone by [`Fixes::redo_fast_frames`].
pub const MAX_FRAME_REDOS: u32 = 2;

impl Default for Fixes {
    fn default() -> Self {
        Fixes {
            separation: 0.8,
            reseed: true,
            volume_control: true,
            volume_steps: 3.0,
            redo_fast_frames: true,
        }
    }
}

impl Fixes {
    /// Every fix off.
    pub fn off() -> Self {
        Fixes {
            separation: 0.0,
            reseed: false,
            volume_control: false,
            redo_fast_frames: false,
            ..Fixes::default()
        }
    }
}

/// Settings of a run that are not part of the scene (or override it).
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Advection method.
    pub method: Method,
    /// FLIP fraction of the PIC/FLIP blend (only for `flip`).
    pub flip_ratio: f32,
    /// Frame length (s).
    pub frame_dt: f64,
    /// Cells the fastest particle or face may travel per substep.
    pub cfl: f64,
    /// Cap on substeps per frame (1 = the seed's one step per frame).
    pub max_substeps: u32,
    /// Pressure solver settings.
    pub pressure: PressureParams,
    /// Worker threads (results are identical for any count).
    pub threads: usize,
    /// Seed of the particle jitter.
    pub seed: u64,
    /// Stability fixes.
    pub fixes: Fixes,
    /// Failure detector bounds.
    pub detector: DetectorParams,
    /// How substeps are planned; `None`: the backend's preference
    /// ([`Backend::prefers_frame_plan`]: the frame plan on the GPU, per substep on the CPU).
    pub plan: Option<SubstepPlan>,
    /// The level set's nearest-particle bound `r_u` in cells
    /// ([`LevelSetParams::nearest_bound`]; 0 = off); `None`: the method's default
    /// ([`SimConfig::level_set_params`]).
    pub nearest_bound: Option<f32>,
}

/// How a frame is split into substeps. Both use the rule of
/// `Simulation::plan_substep`: the fastest particle/face plus what the scene's
/// acceleration adds over the time left, at most `cfl` cells per substep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SubstepPlan {
    /// Re-planned before every substep from the speed then (the CPU's default).
    Substep,
    /// Planned once, at the frame's start, for the whole frame (equal substeps), with
    /// extrapolation layers for the detector's CFL bound when the frame may be redone (at
    /// the substep cap the plan is the substep plan's); the speed every substep started
    /// with is checked afterwards, and a frame that went past the bound is redone
    /// ([`Fixes::redo_fast_frames`]). Nothing inside the frame waits for the host, so a GPU
    /// frame is one batch of work and one readback (the GPU's default).
    Frame,
}

impl std::str::FromStr for SubstepPlan {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "substep" => Ok(SubstepPlan::Substep),
            "frame" => Ok(SubstepPlan::Frame),
            _ => Err(format!(
                "unknown substep plan `{s}` (allowed: substep, frame)"
            )),
        }
    }
}

impl std::fmt::Display for SubstepPlan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SubstepPlan::Substep => "substep",
            SubstepPlan::Frame => "frame",
        })
    }
}

impl SimConfig {
    /// The scene's own settings.
    pub fn from_scene(scene: &Scene) -> Self {
        SimConfig {
            method: scene.method.name,
            flip_ratio: scene.method.flip_ratio as f32,
            frame_dt: scene.time.dt,
            cfl: scene.time.cfl,
            max_substeps: scene.time.max_substeps,
            pressure: PressureParams {
                density_correction: DEFAULT_DENSITY_CORRECTION,
                particles_per_cell: scene.particles.per_cell as f64,
                ..PressureParams::default()
            },
            threads: crate::pool::cores(),
            seed: scene.particles.seed,
            fixes: Fixes::default(),
            detector: DetectorParams {
                volume_drift_frames: (1.0 / scene.time.dt).ceil() as u64,
                ..DetectorParams::default()
            },
            plan: None,
            nearest_bound: None,
        }
    }

    /// The particle level set's parameters for this run: the defaults, with the
    /// nearest-particle bound of [`SimConfig::nearest_bound`] or, when that is `None`,
    /// [`DEFAULT_NEAREST_BOUND`] for the particle methods and none for `sl`.
    pub fn level_set_params(&self) -> LevelSetParams {
        let mut p = level_set_for(self.method);
        if let Some(r) = self.nearest_bound {
            p.nearest_bound = r;
        }
        p
    }
}

/// The particle level set's default parameters for `method`: the nearest-particle bound
/// [`DEFAULT_NEAREST_BOUND`] for the particle methods, none for `sl`
/// ([`LevelSetParams::nearest_bound`] says why).
pub fn level_set_for(method: Method) -> LevelSetParams {
    LevelSetParams {
        nearest_bound: match method {
            Method::Sl => 0.0,
            _ => DEFAULT_NEAREST_BOUND,
        },
        ..LevelSetParams::default()
    }
}

/// The particle methods' nearest-particle bound of the level set (cells;
/// [`LevelSetParams::nearest_bound`]). Measured (session 29, 128², 900 frames, fixes on,
/// `block` with seeds 1–3): the largest volume excursion of flip and apic 0.84–1.42 %
/// instead of 1.23–1.89 %, and 54 frames beyond ±0.5 % instead of 93 over the six runs.
/// 0.6 and 0.65 cut `block`'s excursions about as much, but act on flat surfaces too, so
/// their φ follows the nearest particle's jitter: `still` at 64² moved at 5.5e-3 m/s
/// (flip, 0.6) and 1.5e-2 m/s (apic, 0.65) after 10 s, against 1.4e-3 and 2.8e-3 without
/// the bound and 1.3e-3 and 3.6e-3 with 0.7.
pub const DEFAULT_NEAREST_BOUND: f32 = 0.7;

/// One row of `metrics.csv`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameMetrics {
    /// Frame number (0 = the initial state).
    pub step: u64,
    /// Simulated time (s).
    pub time: f64,
    /// Frame length (s).
    pub dt: f64,
    /// Substeps taken this frame.
    pub substeps: u32,
    /// Largest CFL number of a substep (cells per substep).
    pub cfl: f64,
    /// Times this frame was run again from its start: because its substeps exceeded the
    /// CFL bound ([`Fixes::redo_fast_frames`]), or because a check the GPU kept on the
    /// device under the frame plan failed ([`SubstepPlan::Frame`]); the row describes the
    /// last run.
    pub redos: u32,
    /// The reductions of this frame.
    pub m: Measures,
    /// Change of volume since frame 0 (%).
    pub volume_change_pct: f64,
    /// Largest pressure iteration count of the frame's substeps.
    pub pressure_iterations: usize,
    /// Largest relative residual of the frame's substeps.
    pub pressure_residual: f64,
    /// Whether every solve of the frame reached the tolerance.
    pub pressure_converged: bool,
    /// Particle count.
    pub particles: usize,
    /// Wall time of the frame (ms).
    pub step_ms: f64,
    /// Per-stage time of the frame (ms): the backend's device time where it measures it
    /// (GPU timestamp queries), else wall time.
    pub stages: StageTimes,
    /// Uniform divergence target of the volume controller in the frame's last substep
    /// (1/s).
    pub volume_divergence: f64,
    /// What reseeding did at the end of the frame.
    pub reseeded: ReseedStats,
    /// Failures the detector saw in this frame (names of [`crate::failure::names`]).
    pub failures: Vec<&'static str>,
}

/// What one run of a frame's substeps did ([`Simulation::run_substeps`]).
struct SubstepRun {
    /// Substeps taken.
    n: u32,
    /// Largest planned CFL number.
    cfl: f64,
    /// The last substep's length (s).
    sub_dt: f64,
    /// The worst pressure solve.
    worst: SolveStats,
    /// The band the last substep's plan kept (cells).
    band: usize,
    /// Largest speed a substep was seen to start with on the host (m/s; the frame plan).
    speed_max: f32,
}

/// How phi and the cell kinds relate to the particles.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LevelSetState {
    /// Both match the particles (built and classified since they last moved).
    Fresh,
    /// phi was rebuilt with this band ([`Simulation::planning_speed`]); the kinds were not.
    Built(usize),
    /// The particles moved since the last build.
    Stale,
}

/// A running simulation.
pub struct Simulation {
    scene: Scene,
    cfg: SimConfig,
    backend: Box<dyn Backend>,
    pool: std::sync::Arc<crate::pool::FramePool>,
    grid: GridSize,
    time: f64,
    frame: u64,
    volume0: f64,
    measure_params: MeasureParams,
    /// Whether phi and the cell kinds match the particles.
    level_set: LevelSetState,
    /// Whether the note on an approximate (`jacobi:N`) solve was printed.
    said_approximate: bool,
    /// Particle maintenance settings (count target = the initial count).
    maintain: MaintainParams,
    /// Grid energy at frame 0 (J/m).
    energy0: f64,
    detector: Detector,
}

/// Why a simulation could not start.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The thread pool could not be built.
    #[error("cannot start {threads} worker threads: {msg}")]
    Threads {
        /// Requested threads.
        threads: usize,
        /// The error.
        msg: String,
    },
}

/// splitmix64: a small, well-mixed hash used as the seeded jitter generator.
fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Uniform in `[-0.5, 0.5)` from a key.
fn jitter(seed: u64, key: u64) -> f32 {
    (splitmix(seed ^ splitmix(key)) >> 40) as f32 / (1u64 << 24) as f32 - 0.5
}

/// The initial state of a scene: solids, and `per_cell` stratified, jittered particles in
/// every liquid cell. The jitter is mirror-symmetric about the box's vertical centre line,
/// so mirror-symmetric scenes start exactly symmetric.
pub fn initial_state(scene: &Scene, method: Method, seed: u64) -> State {
    let nx = scene.domain.cells_x;
    let ny = scene.cells_y();
    let dx = scene.dx() as f32;
    let grid = GridSize { nx, ny, dx };
    let mut st = State::empty(grid);
    for (k, &s) in scene.solid_cells().iter().enumerate() {
        st.solid.data[k] = s;
        if s {
            st.kinds.data[k] = CellKind::Solid;
        }
    }
    let liquid = scene.liquid_cells();
    let s = (scene.particles.per_cell as f64).sqrt().round() as usize;
    // `sl` markers carry no velocity, so the jitter that keeps PIC/FLIP/APIC transfers from
    // aliasing buys them nothing; jittered markers make a flat surface bumpy by ~5 % of a
    // cell, and sl (which barely damps) then sloshes at 0.04 m/s in still water. Markers
    // sit on the stratified lattice instead.
    let amp = if method == Method::Sl {
        0.0
    } else {
        scene.particles.jitter as f32
    };
    let mut p = Particles::default();
    for j in 0..ny {
        for i in 0..nx {
            if !liquid[j * nx + i] {
                continue;
            }
            for b in 0..s {
                for a in 0..s {
                    // mirror: cell i ↔ nx-1-i, sub-column a ↔ s-1-a, x jitter negated
                    let mirrored = 2 * i + 1 > nx;
                    let (ci, ca, sign) = if mirrored {
                        (nx - 1 - i, s - 1 - a, -1.0)
                    } else {
                        (i, a, 1.0)
                    };
                    let key = ((((j as u64) << 20 | ci as u64) << 8 | b as u64) << 8) | ca as u64;
                    let jx = sign * amp * jitter(seed, key * 2);
                    let jy = amp * jitter(seed, key * 2 + 1);
                    p.x.push((i as f32 + (a as f32 + 0.5 + jx) / s as f32) * dx);
                    p.y.push((j as f32 + (b as f32 + 0.5 + jy) / s as f32) * dx);
                }
            }
        }
    }
    let n = p.len();
    if method != Method::Sl {
        p.vx = vec![0.0; n];
        p.vy = vec![0.0; n];
    }
    if method == Method::Apic {
        p.c = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    }
    st.particles = p;
    st
}

impl Simulation {
    /// Builds the initial state of `scene` on the CPU backend and measures frame 0.
    pub fn new(scene: &Scene, cfg: SimConfig) -> Result<Simulation, SimError> {
        let st = initial_state(scene, cfg.method, cfg.seed);
        Self::from_state(scene, cfg, st)
    }

    /// Starts from a given state (tests, cross-checks).
    pub fn from_state(scene: &Scene, cfg: SimConfig, st: State) -> Result<Simulation, SimError> {
        Self::from_state_on(scene, cfg, st, None)
    }

    /// Starts from a given state on `backend` (which must already hold `st`), or on the
    /// CPU backend when `None`.
    pub fn from_state_on(
        scene: &Scene,
        cfg: SimConfig,
        st: State,
        backend: Option<Box<dyn Backend>>,
    ) -> Result<Simulation, SimError> {
        let threads = cfg.threads.max(1);
        let pool = crate::pool::FramePool::new(threads)
            .map(std::sync::Arc::new)
            .map_err(|e| SimError::Threads {
                threads,
                msg: e.to_string(),
            })?;
        let grid = st.grid;
        let liquid_cells = scene.liquid_cells().iter().filter(|&&l| l).count();
        let n = st.particles.len().max(1);
        let rho = scene.physics.density;
        let measure_params = MeasureParams {
            rho,
            gravity: scene.physics.gravity,
            particle_mass: rho * liquid_cells as f64 * (grid.dx as f64).powi(2) / n as f64,
        };
        let backend: Box<dyn Backend> = match backend {
            Some(b) => b,
            None => pool.install(|| Box::new(CpuBackend::new(&st, threads)) as Box<dyn Backend>),
        };
        let mut sim = Simulation {
            scene: scene.clone(),
            backend,
            pool,
            grid,
            time: st.time,
            frame: 0,
            volume0: 0.0,
            measure_params,
            level_set: LevelSetState::Fresh,
            said_approximate: false,
            maintain: MaintainParams {
                per_cell: scene.particles.per_cell as usize,
                separation: cfg.fixes.separation,
                reseed: cfg.fixes.reseed,
                target_count: st.particles.len(),
                seed: cfg.seed ^ 0x5EED_5EED,
                ..MaintainParams::default()
            },
            energy0: 0.0,
            detector: Detector::new(cfg.detector),
            cfg,
        };
        let band = sim.band_for(sim.cfg.cfl);
        let ls = sim.cfg.level_set_params();
        sim.backend.set_level_set_params(ls);
        sim.pool.install(|| {
            sim.backend.build_level_set(band);
            sim.backend.classify_cells();
        });
        Ok(sim)
    }

    /// Extrapolation layers for a substep CFL number: enough for the fastest particle's
    /// stencil to stay in known velocities (CFL + 2), at least 3.
    pub fn layers_for(cfl: f64) -> usize {
        (cfl.ceil() as usize + 2).clamp(3, 64)
    }

    fn band_for(&self, cfl: f64) -> usize {
        Self::layers_for(cfl) + 2
    }

    /// The run's settings.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }
    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }
    /// Grid dimensions.
    pub fn grid(&self) -> GridSize {
        self.grid
    }
    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Frames done.
    pub fn frame(&self) -> u64 {
        self.frame
    }
    /// Backend name, with its adapter or thread count (e.g. `cpu (2 threads)`).
    pub fn backend_name(&self) -> String {
        self.backend.name()
    }
    /// Backend kind: `"cpu"` or `"gpu"` ([`crate::backend::Backend::kind`]).
    pub fn backend_kind(&self) -> &'static str {
        self.backend.kind()
    }
    /// The failure that stopped the backend (e.g. a lost GPU device), if any.
    pub fn fault(&self) -> Option<String> {
        self.backend.fault()
    }
    /// A host copy of the state.
    pub fn state(&self) -> State {
        self.backend.download()
    }

    /// Measures the current state as frame `self.frame` (used for frame 0).
    pub fn measure_now(&mut self) -> FrameMetrics {
        let mp = self.measure_params;
        let t0 = Instant::now();
        self.backend.set_stage(Some(Stage::Measure as usize));
        let m = self.pool.install(|| self.backend.measure(&mp));
        self.backend.set_stage(None);
        if self.frame == 0 {
            self.volume0 = m.volume;
            self.energy0 = m.kinetic_energy + m.potential_energy;
        }
        let mut stages = StageTimes::default();
        stages.0[Stage::Measure as usize] = t0.elapsed().as_secs_f64() * 1e3;
        if let Some(device) = self.backend.device_stage_times() {
            stages = device;
        }
        let mut f = FrameMetrics {
            step: self.frame,
            time: self.time,
            dt: self.cfg.frame_dt,
            substeps: 0,
            cfl: 0.0,
            redos: 0,
            m,
            volume_change_pct: self.volume_change_pct(m.volume),
            pressure_iterations: 0,
            pressure_residual: 0.0,
            pressure_converged: true,
            particles: self.backend.particle_count(),
            step_ms: 0.0,
            stages,
            ..Default::default()
        };
        f.failures = self.detect(&f);
        f
    }

    /// Every failure the detector has seen so far.
    pub fn failures(&self) -> &[crate::failure::Failure] {
        self.detector.failures()
    }

    /// Runs the failure detector on a frame.
    fn detect(&mut self, f: &FrameMetrics) -> Vec<&'static str> {
        let m = &f.m;
        let e = m.kinetic_energy + m.potential_energy;
        let all_finite = [
            m.volume,
            m.kinetic_energy,
            m.potential_energy,
            m.particle_energy,
            m.mean_pressure,
            m.max_speed,
            m.max_divergence,
            f.pressure_residual,
        ]
        .iter()
        .all(|v| v.is_finite());
        let works = self.scene.physics.shake.is_some();
        let check = FrameCheck {
            frame: f.step,
            all_finite,
            volume_change_pct: f.volume_change_pct,
            max_particles_per_cell: m.max_particles_per_cell,
            per_cell: self.maintain.per_cell,
            coincident: m.coincident_particles,
            particles: f.particles,
            cfl: f.cfl,
            cfl_setting: self.cfg.cfl,
            // per unit liquid area: the level set's area swells with spray during a
            // splash, and the grid energy with it, with no energy created
            energy_ratio: (!works && self.energy0 > 0.0 && m.volume > 0.0)
                .then(|| (e / m.volume) / (self.energy0 / self.volume0)),
            pressure_converged: f.pressure_converged,
            pressure_residual: f.pressure_residual,
        };
        self.detector.check(&check)
    }

    fn volume_change_pct(&self, v: f64) -> f64 {
        if self.volume0 > 0.0 {
            100.0 * (v - self.volume0) / self.volume0
        } else {
            0.0
        }
    }

    /// The next substep's length (s) and CFL number, re-planned before every substep from
    /// the current `speed` (m/s, [`Self::planning_speed`]; adaptive substepping): the
    /// `remaining` time of the frame is split evenly into `ceil(remaining·v/(cfl·dx))`
    /// parts, `v` being the fastest particle/face plus what the acceleration adds over the
    /// remaining time. After `done` substeps, the one that reaches the cap takes all of the
    /// remaining time. Returns the length, the CFL number and the substep count the rest
    /// of the frame was split into.
    fn plan_substep(&self, remaining: f64, done: u32, speed: f32) -> (f64, f64, u32) {
        let a = self.scene.acceleration_at(self.time);
        let amag = (a[0] * a[0] + a[1] * a[1]).sqrt();
        let v = speed as f64 + amag * remaining;
        let cells = remaining * v / self.grid.dx as f64;
        let left = self.cfg.max_substeps.max(1).saturating_sub(done).max(1) as f64;
        // a non-finite speed (a blown-up state) takes the rest of the frame in one substep;
        // the failure detector then stops the run
        let n = if cells.is_finite() {
            (cells / self.cfg.cfl).ceil().clamp(1.0, left)
        } else {
            1.0
        };
        (remaining / n, cells / n, n as u32)
    }

    /// The backend's max speed (m/s) for [`Self::plan_substep`]. When the level set is
    /// stale (a substep ran since it was built), the rebuild the next substep needs is done
    /// in the same call ([`Backend::max_speed_and_level_set`], so the GPU reads both back
    /// at once) with `band`, the band the plan is expected to keep; the substep rebuilds
    /// again only if its band differs (when the substep cap binds). The speed is the one
    /// measured before the rebuild either way, so the results do not depend on it.
    fn planning_speed(&mut self, band: usize, times: &mut StageTimes) -> f32 {
        if self.level_set != LevelSetState::Stale {
            return self.backend.max_speed();
        }
        let t0 = Instant::now();
        self.backend.set_stage(Some(Stage::BuildLevelSet as usize));
        let v = self
            .pool
            .install(|| self.backend.max_speed_and_level_set(band));
        self.backend.set_stage(None);
        times.0[Stage::BuildLevelSet as usize] += t0.elapsed().as_secs_f64() * 1e3;
        self.level_set = LevelSetState::Built(band);
        v
    }

    /// The frame's substeps up to `frame_end` (s), each planned from at least `floor`
    /// (m/s; 0 normally, the speed a rejected run reached when the frame is redone):
    /// re-planned before each substep ([`SubstepPlan::Substep`]) or once for the whole
    /// frame ([`SubstepPlan::Frame`]).
    fn run_substeps(
        &mut self,
        frame_end: f64,
        floor: f32,
        plan: SubstepPlan,
        times: &mut StageTimes,
    ) -> SubstepRun {
        let mut worst = SolveStats {
            converged: true,
            ..Default::default()
        };
        let (mut n, mut cfl) = (0u32, 0.0f64);
        let mut sub_dt;
        let mut band = self.band_for(self.cfg.cfl);
        let mut speed_max = 0.0f32;
        // the frame plan: every substep as long, with extrapolation layers for the fastest
        // flow the frame may reach without being redone (the detector's CFL bound)
        let frame_plan = if plan == SubstepPlan::Frame {
            // the speed of the frame's start (the GPU brings it with the last measures)
            let measured = self.backend.max_speed();
            let speed = if floor > measured { floor } else { measured };
            let remaining = frame_end - self.time;
            let (h, c, n) = self.plan_substep(remaining, 0, speed);
            // a frame that may be redone runs on up to the detector's bound: layers for it
            // (a frame at the substep cap cannot be redone: layers for the plan, as the
            // substep plan gives it)
            let redoable = self.cfg.fixes.redo_fast_frames && n < self.cfg.max_substeps.max(1);
            let reach = if redoable {
                self.cfg.detector.cfl_factor
            } else {
                1.0
            };
            let layers = Self::layers_for(c.max(self.cfg.cfl) * reach);
            speed_max = speed;
            band = layers + 2;
            Some((h, c, layers))
        } else {
            None
        };
        loop {
            let remaining = frame_end - self.time;
            let (h, c, layers) = match frame_plan {
                Some((h, c, layers)) => {
                    if self.level_set == LevelSetState::Stale {
                        let v = self.planning_speed(band, times);
                        speed_max = if v > speed_max { v } else { speed_max };
                    }
                    // the last substep ends the frame exactly
                    (
                        if h >= 0.999_999 * remaining {
                            remaining
                        } else {
                            h
                        },
                        c,
                        layers,
                    )
                }
                None => {
                    let measured = self.planning_speed(band, times);
                    // (a NaN speed stays NaN: the plan gives a blown-up state one substep)
                    let speed = if floor > measured { floor } else { measured };
                    let (h, c, _) = self.plan_substep(remaining, n, speed);
                    let layers = Self::layers_for(c.max(self.cfg.cfl));
                    band = layers + 2;
                    (h, c, layers)
                }
            };
            let st = self.substep(h, layers, band, times);
            worst.iterations = worst.iterations.max(st.iterations);
            worst.residual = worst.residual.max(st.residual);
            worst.converged &= st.converged;
            n += 1;
            cfl = cfl.max(c);
            sub_dt = h;
            if h >= remaining || n >= self.cfg.max_substeps.max(1) {
                break;
            }
        }
        SubstepRun {
            n,
            cfl,
            sub_dt,
            worst,
            band,
            speed_max,
        }
    }

    /// The substep plan the frames use: the configured one, else the backend's preference.
    pub fn substep_plan(&self) -> SubstepPlan {
        self.cfg
            .plan
            .unwrap_or(if self.backend.prefers_frame_plan() {
                SubstepPlan::Frame
            } else {
                SubstepPlan::Substep
            })
    }

    /// Advances one frame (`frame_dt`), substepping by CFL, maintains the particles, and
    /// measures it. With [`Fixes::redo_fast_frames`] the backend's state is saved first,
    /// and a run of substeps whose CFL number ended above the detector's bound is thrown
    /// away and the frame run again with substeps planned for the speed it reached. With
    /// the frame plan on a backend that keeps its checks on the device, a frame whose
    /// deferred checks failed (a level set short of its fixed point, a solve out of its
    /// iteration budget) is run again with the host checking every substep.
    pub fn step_frame(&mut self) -> FrameMetrics {
        // the whole frame on one pool thread, the other workers kept awake while the
        // backend's stages are parallel loops on them (see `pool`)
        let pool = self.pool.clone();
        let keep_awake = self.backend.runs_on_host_threads();
        pool.run_frame(keep_awake, || self.step_frame_in_pool())
    }

    /// [`Self::step_frame`]'s work, on a thread of the pool.
    fn step_frame_in_pool(&mut self) -> FrameMetrics {
        let t_frame = Instant::now();
        let mut times = StageTimes::default();
        let frame_start = self.time;
        let frame_end = self.time + self.cfg.frame_dt;
        let cap = self.cfg.max_substeps.max(1);
        let plan = self.substep_plan();
        let may_redo = self.cfg.fixes.redo_fast_frames && cap > 1;
        // a deferred check that fails needs the frame's start back, whatever the fixes
        let snapshot = may_redo || plan == SubstepPlan::Frame;
        if snapshot {
            self.pool.install(|| self.backend.save_frame_start());
        }
        let cfl_bound = self.cfg.detector.cfl_factor * self.cfg.cfl;
        let mp = self.maintain;
        let (mut floor, mut redos, mut checked_rerun) = (0.0f32, 0u32, false);
        let (run, cfl, m, reseeded) = loop {
            let defer = plan == SubstepPlan::Frame && !checked_rerun;
            self.backend.set_deferred_checks(defer);
            let mut run = self.run_substeps(frame_end, floor, plan, &mut times);
            // particle maintenance, then phi and the kinds brought up to the particles'
            // new positions, so the frame's volume and energies describe one instant (the
            // next substep reuses them); reseeding only touches deep or crowded liquid
            // cells, so the level set it leaves behind still describes the liquid
            let t0 = Instant::now();
            self.backend
                .set_stage(Some(Stage::SeparateParticles as usize));
            self.pool.install(|| {
                if mp.separation > 0.0 && self.cfg.method != Method::Sl {
                    self.backend.separate_particles(&mp);
                }
            });
            times.0[Stage::SeparateParticles as usize] += t0.elapsed().as_secs_f64() * 1e3;
            // the CFL number the substeps actually had: the planned one, or the speed the
            // frame ended with if the flow sped up beyond the plan (measured after the
            // separation, which moves particles but keeps every velocity, and before the
            // level set replaces the active region: the speed of the substeps' end)
            let t0 = Instant::now();
            self.backend.set_stage(Some(Stage::BuildLevelSet as usize));
            let band = run.band;
            let end_speed = self.pool.install(|| {
                let v = self.backend.max_speed_and_level_set(band);
                self.backend.classify_cells();
                v
            });
            self.level_set = LevelSetState::Fresh;
            times.0[Stage::BuildLevelSet as usize] += t0.elapsed().as_secs_f64() * 1e3;
            self.frame += 1;
            let frame = self.frame;
            let mut reseeded = ReseedStats::default();
            let t0 = Instant::now();
            self.backend
                .set_stage(Some(Stage::ReseedParticles as usize));
            // the counts may come with the measures (the GPU's are read back with them)
            let mut deferred = false;
            self.pool.install(|| {
                if mp.reseed {
                    match self.backend.reseed_particles_deferred(&mp, frame) {
                        Some(s) => reseeded = s,
                        None => deferred = true,
                    }
                }
            });
            times.0[Stage::ReseedParticles as usize] += t0.elapsed().as_secs_f64() * 1e3;
            let mparams = self.measure_params;
            let t0 = Instant::now();
            self.backend.set_stage(Some(Stage::Measure as usize));
            let m = self.pool.install(|| self.backend.measure(&mparams));
            self.backend.set_stage(None);
            if deferred {
                reseeded = self.backend.take_reseed_stats().unwrap_or_default();
            }
            times.0[Stage::Measure as usize] += t0.elapsed().as_secs_f64() * 1e3;
            let mut end_speed = end_speed.max(run.speed_max);
            let mut checks_failed = false;
            if let Some(d) = self.backend.deferred_checks() {
                end_speed = end_speed.max(d.max_speed);
                run.worst = d.solve;
                checks_failed = !d.level_set_converged || d.budget_exhausted;
            }
            self.backend.set_deferred_checks(false);
            let cfl = run
                .cfl
                .max(end_speed as f64 * run.sub_dt / self.grid.dx as f64);
            // (a check can only fail while deferred: under the frame plan, which keeps the
            // snapshot, and before the rerun with host checks)
            let rerun = if checks_failed {
                // the same plan, every check on the host
                checked_rerun = true;
                true
            } else if may_redo
                && cfl > cfl_bound
                && end_speed.is_finite()
                && run.n < cap
                && redos < MAX_FRAME_REDOS
            {
                floor = floor.max(end_speed);
                true
            } else {
                false
            };
            if rerun {
                self.pool.install(|| self.backend.restore_frame_start());
                self.time = frame_start;
                self.frame -= 1;
                self.level_set = LevelSetState::Stale;
                redos += 1;
                continue;
            }
            break (run, cfl, m, reseeded);
        };
        let (n, worst) = (run.n, run.worst);
        self.time = frame_end;
        // a backend that times its stages on the device (GPU timestamp queries) reports
        // those; the wall-clock times above are the fallback
        if let Some(device) = self.backend.device_stage_times() {
            times = device;
        }
        if !worst.converged {
            match self.cfg.pressure.solver {
                // approximate by request: said once, the residuals are in metrics.csv
                crate::cpu::pressure::PressureSolver::Jacobi(n) => {
                    if !self.said_approximate {
                        self.said_approximate = true;
                        eprintln!(
                            "note: --pressure jacobi:{n} is approximate (frame {}: relative residual {:.2e} > {:.0e}); every frame's residual is in metrics.csv",
                            self.frame, worst.residual, self.cfg.pressure.tolerance
                        );
                    }
                }
                _ => eprintln!(
                    "warning: frame {}: pressure solve stopped at its iteration cap ({} iterations, relative residual {:.2e} > {:.0e})",
                    self.frame, worst.iterations, worst.residual, self.cfg.pressure.tolerance
                ),
            }
        }
        let mut f = FrameMetrics {
            step: self.frame,
            time: self.time,
            dt: self.cfg.frame_dt,
            substeps: n,
            cfl,
            redos,
            m,
            volume_change_pct: self.volume_change_pct(m.volume),
            pressure_iterations: worst.iterations,
            pressure_residual: worst.residual,
            pressure_converged: worst.converged,
            particles: self.backend.particle_count(),
            step_ms: t_frame.elapsed().as_secs_f64() * 1e3,
            stages: times,
            volume_divergence: self.backend.volume_control_state().divergence,
            reseeded,
            failures: vec![],
        };
        f.failures = self.detect(&f);
        f
    }

    /// One substep of `dt` (s): the stage sequence of the module docs.
    fn substep(
        &mut self,
        dt: f64,
        layers: usize,
        band: usize,
        times: &mut StageTimes,
    ) -> SolveStats {
        let cfg = &self.cfg;
        let control = (cfg.fixes.volume_control && self.volume0 > 0.0).then(|| {
            VolumeControl::for_substep(self.volume0, cfg.fixes.volume_steps, dt, cfg.frame_dt)
        });
        let level_set = std::mem::replace(&mut self.level_set, LevelSetState::Stale);
        let a = self.scene.acceleration_at(self.time + 0.5 * dt);
        let accel = [a[0] as f32, a[1] as f32];
        let rho = self.scene.physics.density as f32;
        let dtf = dt as f32;
        let be = &mut self.backend;
        let mut timed = |stage: Stage, f: &mut dyn FnMut(&mut Box<dyn Backend>)| {
            let t0 = Instant::now();
            be.set_stage(Some(stage as usize));
            f(be);
            be.set_stage(None);
            times.0[stage as usize] += t0.elapsed().as_secs_f64() * 1e3;
        };
        let mut stats = SolveStats::default();
        self.pool.install(|| {
            match level_set {
                LevelSetState::Fresh => {}
                LevelSetState::Built(b) if b == band => {
                    timed(Stage::ClassifyCells, &mut |b| b.classify_cells())
                }
                _ => {
                    timed(Stage::BuildLevelSet, &mut |b| b.build_level_set(band));
                    timed(Stage::ClassifyCells, &mut |b| b.classify_cells());
                }
            }
            match cfg.method {
                Method::Sl => timed(Stage::AdvectVelocity, &mut |b| b.advect_velocity(dtf)),
                m => timed(Stage::ParticlesToGrid, &mut |b| {
                    b.particles_to_grid(m == Method::Apic);
                    b.extrapolate_velocity(layers);
                    if m == Method::Flip {
                        b.save_old_velocity();
                    }
                }),
            }
            timed(Stage::ApplyForces, &mut |b| b.apply_forces(accel, dtf));
            if let Some(vc) = &control {
                timed(Stage::ControlVolume, &mut |b| b.control_volume(vc, dt));
            }
            timed(Stage::SolvePressure, &mut |b| {
                stats = b.solve_pressure(dtf, rho, &cfg.pressure)
            });
            timed(Stage::Project, &mut |b| b.project(dtf, rho));
            timed(Stage::ExtrapolateVelocity, &mut |b| {
                b.extrapolate_velocity(layers)
            });
            let mode = match cfg.method {
                Method::Sl => None,
                Method::Pic => Some(G2p::Blend(0.0)),
                Method::Flip => Some(G2p::Blend(cfg.flip_ratio)),
                Method::Apic => Some(G2p::Apic),
            };
            if let Some(mode) = mode {
                timed(Stage::GridToParticles, &mut |b| b.grid_to_particles(mode));
            }
            timed(Stage::AdvectParticles, &mut |b| b.advect_particles(dtf));
        });
        self.time += dt;
        stats
    }

    /// The backend's device buffers for drawing without a host copy, when the state lives
    /// on a GPU (see [`Backend::view_buffers`]).
    pub fn view_buffers(&self) -> Option<crate::view::render::FieldBuffers<'_>> {
        self.backend.view_buffers()
    }

    /// Adds `velocity` (m/s) to the liquid within `radius` (m) of `at` (m): to the grid's
    /// face velocities and to the particles' velocities (what PIC/FLIP/APIC carry), with a
    /// smooth falloff `(1 − (d/r)²)²`. Faces on the box walls and next to solids are left
    /// alone. This is the interactive view's left-drag; it goes through a download and an
    /// upload of the state, so it works on every backend.
    pub fn push(&mut self, at: [f32; 2], velocity: [f32; 2], radius: f32) {
        let ok = at.iter().chain(&velocity).all(|v| v.is_finite());
        let radius_ok = radius.is_finite() && radius > 0.0;
        if !ok || !radius_ok {
            return;
        }
        let mut st = self.backend.download();
        let g = st.grid;
        let dx = g.dx;
        let weight = |x: f32, y: f32| {
            let d2 = ((x - at[0]).powi(2) + (y - at[1]).powi(2)) / (radius * radius);
            if d2 < 1.0 {
                (1.0 - d2).powi(2)
            } else {
                0.0
            }
        };
        let solid = |i: usize, j: usize| st.solid.data[g.cell(i, j)];
        for j in 0..g.ny {
            for i in 1..g.nx {
                let w = weight(i as f32 * dx, (j as f32 + 0.5) * dx);
                if w > 0.0 && !solid(i - 1, j) && !solid(i, j) {
                    st.vel.u.data[g.uidx(i, j)] += w * velocity[0];
                }
            }
        }
        for j in 1..g.ny {
            for i in 0..g.nx {
                let w = weight((i as f32 + 0.5) * dx, j as f32 * dx);
                if w > 0.0 && !solid(i, j - 1) && !solid(i, j) {
                    st.vel.v.data[g.vidx(i, j)] += w * velocity[1];
                }
            }
        }
        let p = &mut st.particles;
        if p.has_velocity() {
            for k in 0..p.len() {
                let w = weight(p.x[k], p.y[k]);
                p.vx[k] += w * velocity[0];
                p.vy[k] += w * velocity[1];
            }
        }
        self.backend.upload(&st);
        // an upload drops the backends' particle bins: rebuild them (and phi, unchanged)
        // before the next substep
        self.level_set = LevelSetState::Stale;
    }

    /// Sets the scene's constant gravity (m/s²), e.g. the view's right-drag tilt; the
    /// potential energy is measured against the new gravity from then on.
    pub fn set_gravity(&mut self, gravity: [f64; 2]) {
        if gravity.iter().all(|g| g.is_finite()) {
            self.scene.physics.gravity = gravity;
            self.measure_params.gravity = gravity;
        }
    }

    /// Sets FLIP's blend fraction (clamped to 0..=1); takes effect at the next substep.
    pub fn set_flip_ratio(&mut self, r: f32) {
        if r.is_finite() {
            self.cfg.flip_ratio = r.clamp(0.0, 1.0);
        }
    }

    /// Sets the substep CFL number (cells per substep, > 0) and the substep cap (≥ 1).
    pub fn set_substepping(&mut self, cfl: f64, max_substeps: u32) {
        if cfl.is_finite() && cfl > 0.0 {
            self.cfg.cfl = cfl;
        }
        self.cfg.max_substeps = max_substeps.max(1);
    }

    /// A cell-centred speed field (m/s) of the current state, for drawing.
    pub fn speed_field(state: &State) -> Field2<f32> {
        let g = state.grid;
        let mut f = Field2::new(g.nx, g.ny, 0.0);
        for j in 0..g.ny {
            for i in 0..g.nx {
                f.set(i, j, crate::cpu::measure::centre_speed(&state.vel, i, j));
            }
        }
        f
    }
}
