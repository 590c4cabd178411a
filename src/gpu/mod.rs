//! The WGSL backend: every stage of [`crate::sim`] as compute dispatches over state that
//! stays resident on the device (fields, level set, kinds, particles, solver vectors).
//!
//! * Kernels mirror the CPU oracle (`src/cpu/*`) operation for operation in f32, so a
//!   cross-check compares like with like (`tests/gpu_vs_cpu.rs`).
//! * Particles are binned by cell with a counting sort whose per-cell segments are then put
//!   in particle order — the stable sort of `cpu/bins.rs`, deterministic whatever order the
//!   atomics ran in. Particle→grid and the level set are *gathers* over those bins (no float
//!   atomics), in the CPU's summation order.
//! * Pressure: the same ghost-fluid matrix, solved by multigrid-preconditioned CG (default;
//!   see [`GpuSolver`]) with device reductions; α and β are computed on the device, the
//!   host reads the small scalar buffer once per batch of iterations to stop.
//! * Stage timings: with `TIMESTAMP_QUERY`, every compute pass of a stage writes device
//!   timestamps ([`timing`]), read back with the frame's measures, and the stages are
//!   *batched*: their commands go into one pending command encoder that the next readback
//!   submits, so a substep is as many submits as it has readbacks. Without timestamps each
//!   stage is one submit and a wait, so the wall-clock stage timings of
//!   [`crate::sim::Simulation`] are the device's ([`GpuBackend::set_stage_sync`]).
//! * Readbacks: under the frame plan (the GPU's default, [`crate::sim::SubstepPlan::Frame`];
//!   [`Backend::set_deferred_checks`]) a frame is one submit and one readback, the
//!   measures', which also bring the checks kept on the device (control words 32–37: the
//!   substeps' largest speed, the level sets' fixed points, the solves' iterations,
//!   residuals and budgets); a frame whose check failed is run again with the host
//!   checking each substep, as below.
//! * Host-checked readbacks per substep (the substep plan, or such a rerun): the control words once after the level set (the redistancing
//!   runs a fixed number of gated chunks of sweeps, made no-ops on the device once one
//!   changes nothing, and is checked once) — they also bring the max speed the host plans
//!   the substep with ([`Backend::max_speed_and_level_set`]) — and the CG scalars after
//!   the first batch of iterations (more batches only if it did not converge); per frame:
//!   the maintenance's level set (with the frame's end speed), and one readback of the
//!   measures, the coincident count, reseeding's counts, the timestamps and the max speed
//!   the next frame's first substep is planned with. A frame of `n` substeps: about
//!   `2n + 1` readbacks. Reseeding runs on the device and leaves its counts there for that
//!   readback (`docs/gpu.md`); until then the particle kernels take the count from the
//!   device.
//!
//! Faults (validation errors, a lost device, a failed map) are recorded and reported by
//! [`Backend::fault`]; after one, stages do nothing and the run ends with the message.

pub mod buffers;
pub mod check;
pub mod context;
pub mod kernels;
pub mod reduce;
pub mod timing;

use crate::backend::{Backend, MeasureParams, Measures};
use crate::cpu::level_set::{self, LevelSetParams};
use crate::cpu::maintain::{MaintainParams, ReseedStats};
use crate::cpu::pressure::{PressureParams, PressureSolver, SolveStats};
use crate::cpu::transfer::G2p;
use crate::grid::{Field2, GridSize, MacVel, Region};
use crate::state::{Particles, State};
use crate::volume_control::{VolumeControl, VolumeControlState};
use buffers::{fold, groups256, Buffers, CTL_ACTIVE, CTL_LIQ, CTL_MAXBITS};
pub use context::{AdapterChoice, GpuContext, GpuError};
use kernels::{Kernel, Kernels, Params};
use std::cell::{Cell, RefCell};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use wgpu::util::DeviceExt;

/// Redistancing sweeps per gated chunk (even, so the result stays in `d0`).
pub const REDIST_CHUNK: usize = 8;
/// Jacobi iterations inside each 8×8 tile per redistancing dispatch.
pub const REDIST_INNER: u32 = 8;

/// Jacobi-PCG iterations per submit: the first batch follows the previous solve's count
/// (at most `4 · CG_BATCH`), later ones are `CG_BATCH / 2`.
pub const CG_BATCH: usize = 32;

/// Elements per workgroup of the prefix sums (`SCAN_BLOCK` in `shaders/scan.wgsl`).
pub const SCAN_BLOCK: usize = 4096;

/// The pressure solver of the GPU backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GpuSolver {
    /// CG preconditioned by one multigrid V-cycle (McAdams et al. 2010); the default.
    Mgpcg,
    /// CG preconditioned by the diagonal (Jacobi).
    Jpcg,
    /// `N` plain Jacobi sweeps from the warm start (approximate, fast per step).
    Jacobi(usize),
}

impl std::str::FromStr for GpuSolver {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mgpcg" => Ok(GpuSolver::Mgpcg),
            "jpcg" => Ok(GpuSolver::Jpcg),
            _ => match PressureSolver::jacobi_sweeps(s) {
                Some(n) => Ok(GpuSolver::Jacobi(n)),
                None => Err(format!(
                    "unknown GPU pressure solver '{s}' (expected mgpcg, jpcg or jacobi:N with 1 <= N <= {})",
                    PressureSolver::JACOBI_MAX_SWEEPS
                )),
            },
        }
    }
}

/// One multigrid level's buffers (level 0 aliases the solver's own).
pub(crate) struct MgLevel {
    nx: usize,
    ny: usize,
    kind: wgpu::Buffer,
    sys: wgpu::Buffer,
    b: wgpu::Buffer,
    x: wgpu::Buffer,
    xt: wgpu::Buffer,
}

/// Work counters of a backend (shared, so a caller can keep a handle while the backend is
/// boxed inside a `Simulation`).
#[derive(Debug, Default)]
pub struct GpuCounters {
    /// Compute dispatches recorded.
    pub dispatches: AtomicU64,
    /// Σ over dispatches of the sizes of the buffers bound to them (bytes): an upper bound of
    /// the memory traffic (a dispatch restricted to the active region touches less).
    pub bytes_bound: AtomicU64,
    /// Queue submits (every one: stages' and readbacks').
    pub submits: AtomicU64,
    /// Host readbacks (each one submit and a wait for the device).
    pub readbacks: AtomicU64,
    /// Redistancing chunks recorded after the level set's check found no fixed point yet
    /// (each one more readback; 0 while the chunk count holds from build to build).
    pub redistance_extra_chunks: AtomicU64,
}

impl GpuCounters {
    /// (dispatches, bytes bound, submits, readbacks) so far.
    pub fn snapshot(&self) -> (u64, u64, u64, u64) {
        (
            self.dispatches.load(Ordering::Relaxed),
            self.bytes_bound.load(Ordering::Relaxed),
            self.submits.load(Ordering::Relaxed),
            self.readbacks.load(Ordering::Relaxed),
        )
    }
}

/// A bind group and the bytes of the buffers it binds.
#[derive(Clone)]
pub(crate) struct Bound {
    bg: wgpu::BindGroup,
    bytes: u64,
}

/// Environment variable: `1` batches the stages into one pending command encoder per
/// readback even without timestamp queries, `0` makes every stage one submit and a wait
/// even with them (see [`GpuBackend::set_stage_sync`]).
pub const ASYNC_ENV: &str = "WAVETANK_GPU_ASYNC";

/// Environment variable: `0` leaves the timestamp queries unused (the stage times are then
/// wall-clock, each stage a submit and a wait, as on a device without `TIMESTAMP_QUERY`).
pub const TIMESTAMPS_ENV: &str = "WAVETANK_GPU_TIMESTAMPS";

/// One dispatch of a recorded pass: workgroups, or an indirect-arguments buffer (and the
/// arguments' byte offset in it) written on the device.
#[derive(Clone, Copy)]
pub(crate) enum Groups<'a> {
    Direct(u32, u32),
    Indirect(&'a wgpu::Buffer, u64),
}

/// The GPU backend.
pub struct GpuBackend {
    /// Whether each stage is submitted and waited for on its own (else its commands wait
    /// in `pending` for the next readback).
    stage_sync: bool,
    /// Commands recorded but not submitted yet (batched mode): the next readback submits
    /// them together with its copy.
    pending: RefCell<Option<wgpu::CommandEncoder>>,
    /// The stage ([`crate::sim::STAGES`] index) passes are timed under, if any.
    stage: Option<usize>,
    /// Timestamp queries, when the device has them.
    timer: Option<timing::Timer>,
    /// Gated redistancing chunks recorded per build (the last build's count).
    redist_chunks: Cell<usize>,
    /// Iterations of the last pressure solve (sizes the next solve's first batch).
    last_iterations: std::cell::Cell<usize>,
    counters: Arc<GpuCounters>,
    solver: GpuSolver,
    mg: Vec<MgLevel>,
    /// Spare read-write buffers for unused binding slots.
    spare: [wgpu::Buffer; 3],
    ctx: GpuContext,
    k: Kernels,
    b: Buffers,
    grid: GridSize,
    /// The particle count the host knows (see `reseed_pending`).
    np: Cell<usize>,
    /// A reseeding recorded whose counts (control words 29–30) the host has not read yet:
    /// its particle count before and the upper bound of the count after. Until the
    /// measures' readback brings them (or [`Self::settle`] reads them), only the kernels
    /// that take the count from the device (`live_n` in common.wgsl) run.
    reseed_pending: Cell<Option<(usize, usize)>>,
    /// The last reseeding's counts, once read.
    last_reseed: Cell<Option<ReseedStats>>,
    /// Whether [`Backend::reseed_particles_deferred`] leaves the counts for the measures'
    /// readback (default), else reads them at once.
    defer_reseed: bool,
    has_vel: bool,
    has_aff: bool,
    has_solid: bool,
    time: f64,
    level_set: LevelSetParams,
    /// Whether FLIP's snapshot exists (as `CpuBackend::old_vel.is_some()`).
    old_saved: bool,
    /// Counts the recorded stages and host writes: a value read back is current while
    /// the count has not moved.
    epoch: Cell<u64>,
    /// The max speed the measures' readback brought, and the epoch it holds for: the next
    /// frame's first [`Backend::max_speed`] needs no readback of its own.
    speed_cache: Cell<Option<(u64, f32)>>,
    /// Whether the max speed rides along with the level set's and the measures' readbacks
    /// (default; `false`: a readback of its own each time, see
    /// [`GpuBackend::set_speed_folding`]).
    fold_speed: bool,
    /// The frame start kept by [`Backend::save_frame_start`].
    saved: Option<FrameStart>,
    /// A fixed iteration budget for solves under deferred checks (tests: `Some(1)` makes
    /// every such solve run out of it), else the previous solve's count and a margin.
    solve_budget: Option<usize>,
    /// The indirect arguments that gate the CG iterations (kept while the workgroup counts
    /// hold).
    cg_gate: RefCell<Option<reduce::CgGate>>,
    /// Deferred checks on ([`Backend::set_deferred_checks`]): level-set builds and solves
    /// record without a readback and leave their checks in control words 32–37.
    defer: bool,
    /// The control words the last measures' readback brought (the frame's deferred checks
    /// come with them).
    measured_ctl: RefCell<Option<Vec<u32>>>,
    /// The volume controller's state as last read back (with the measures) or set; `None`
    /// after a [`Backend::control_volume`] not yet read back.
    vc_state: Cell<Option<VolumeControlState>>,
    /// Whether the measures buffer's `PART[0].x` still holds the liquid area of the
    /// current phi (the last measure's, phi not rebuilt since): a frame's first
    /// [`Backend::control_volume`] then skips the area reduction.
    area_measured: Cell<bool>,
}

/// What [`Backend::save_frame_start`] keeps: device copies of the state buffers (in the
/// order of [`GpuBackend::frame_state`]) and the host's view of them.
struct FrameStart {
    copies: Vec<wgpu::Buffer>,
    np: usize,
    old_saved: bool,
    last_iterations: usize,
    redist_chunks: usize,
}

impl GpuBackend {
    /// A backend on the adapter `choice` selects, holding `state`.
    pub fn new(state: &State, choice: &AdapterChoice) -> Result<GpuBackend, GpuError> {
        let ctx = GpuContext::new(choice)?;
        Self::with_context(ctx, state)
    }

    /// A backend on an existing context.
    pub fn with_context(ctx: GpuContext, state: &State) -> Result<GpuBackend, GpuError> {
        let g = state.grid;
        context::check_fits(&wgpu::Limits::default(), g.nx, g.ny, state.particles.len())?;
        let k = Kernels::new(&ctx.device);
        ctx.wait();
        if let Some(f) = ctx.fault() {
            return Err(GpuError::Fault(format!("creating the pipelines: {f}")));
        }
        let b = Buffers::new(&ctx.device, state, &[]);
        let spare = [
            buffers::zeroed(&ctx.device, "spare0", 16),
            buffers::zeroed(&ctx.device, "spare1", 16),
            buffers::zeroed(&ctx.device, "spare2", 16),
        ];
        let timer = (ctx.timestamps && std::env::var(TIMESTAMPS_ENV).map_or(true, |v| v != "0"))
            .then(|| timing::Timer::new(&ctx.queue));
        let stage_sync = match std::env::var(ASYNC_ENV).as_deref() {
            Ok("1") => false,
            Ok("0") => true,
            _ => timer.is_none(),
        };
        let mut be = GpuBackend {
            stage_sync,
            pending: RefCell::new(None),
            stage: None,
            timer,
            redist_chunks: Cell::new(4),
            last_iterations: std::cell::Cell::new(0),
            counters: Arc::new(GpuCounters::default()),
            solver: GpuSolver::Mgpcg,
            mg: vec![],
            spare,
            ctx,
            k,
            b,
            grid: g,
            np: Cell::new(0),
            reseed_pending: Cell::new(None),
            last_reseed: Cell::new(None),
            defer_reseed: true,
            has_vel: false,
            has_aff: false,
            has_solid: false,
            time: 0.0,
            level_set: LevelSetParams::default(),
            old_saved: false,
            epoch: Cell::new(0),
            speed_cache: Cell::new(None),
            fold_speed: true,
            saved: None,
            solve_budget: None,
            cg_gate: RefCell::new(None),
            defer: false,
            measured_ctl: RefCell::new(None),
            vc_state: Cell::new(Some(VolumeControlState::default())),
            area_measured: Cell::new(false),
        };
        be.upload(state);
        be.ctx.wait();
        if let Some(f) = be.ctx.fault() {
            return Err(GpuError::Fault(format!("uploading the state: {f}")));
        }
        Ok(be)
    }

    /// The frame's measures computed on the host with the CPU's f64 formulas over a
    /// download (the reference for the device reduction).
    pub fn measure_on_host(&self, mp: &MeasureParams) -> Measures {
        reduce::measure_on_host(self, mp)
    }

    /// A handle that records a fault as wgpu's error callbacks do (tests of the fault
    /// path: the next stage does nothing and the run ends with the message).
    pub fn fault_injector(&self) -> impl Fn(&str) + Send + Sync + 'static {
        let slot = self.ctx.fault_slot();
        move |msg: &str| {
            let mut s = slot.lock().unwrap_or_else(|p| p.into_inner());
            if s.is_none() {
                *s = Some(msg.to_string());
            }
        }
    }

    /// Whether each stage is one submit and a wait for the device (default without
    /// timestamp queries, so the simulation's per-stage wall times are device times). Off
    /// (the default with timestamp queries, or `WAVETANK_GPU_ASYNC=1`), stages record into
    /// one pending command encoder that the next readback (level-set check, CG batch,
    /// `max_speed`, measures) submits; results are identical either way.
    pub fn set_stage_sync(&mut self, on: bool) {
        self.flush();
        self.stage_sync = on;
    }

    /// Whether the stage times come from device timestamps.
    pub fn timestamps(&self) -> bool {
        self.timer.is_some()
    }

    /// Drops the timestamp queries, as on a device without `TIMESTAMP_QUERY`: the stages
    /// then submit and wait one by one and the simulation's wall-clock stage timings stand
    /// (tests of the fallback).
    pub fn disable_timestamps(&mut self) {
        self.flush();
        self.timer = None;
        self.stage_sync = true;
    }

    /// The work counters (dispatches, bytes bound, submits, readbacks).
    pub fn counters(&self) -> Arc<GpuCounters> {
        self.counters.clone()
    }

    /// Selects the pressure solver (default [`GpuSolver::Mgpcg`]).
    pub fn set_solver(&mut self, s: GpuSolver) {
        self.solver = s;
    }

    /// Whether the max speed for the substep plan comes back with the level set's
    /// readback ([`Backend::max_speed_and_level_set`]) and the measures' (the next frame's
    /// first plan) — default `true`; `false` gives it a readback of its own each time (the
    /// same results: tested).
    pub fn set_speed_folding(&mut self, on: bool) {
        self.fold_speed = on;
        self.speed_cache.set(None);
    }

    /// Whether a simulation's reseeding leaves its counts on the device for the frame's
    /// measures' readback (default `true`); `false` reads them at once (one more readback
    /// per frame, the same results: tested).
    pub fn set_reseed_deferred(&mut self, on: bool) {
        self.defer_reseed = on;
    }

    /// Fixes the iteration budget of the solves recorded under deferred checks (the frame
    /// plan), instead of the previous solve's count plus a margin: a test hook (`Some(1)`:
    /// every solve runs out of its budget, so every frame is run again with host checks).
    pub fn set_solve_budget(&mut self, budget: Option<usize>) {
        self.solve_budget = budget;
    }

    /// The pressure solver in use.
    pub fn solver(&self) -> GpuSolver {
        self.solver
    }

    fn build_levels(&mut self) {
        let g = self.grid;
        let dev = &self.ctx.device;
        let b = &self.b;
        let mut levels = vec![MgLevel {
            nx: g.nx,
            ny: g.ny,
            kind: b.kinds.clone(),
            sys: b.sys.clone(),
            b: b.cg_r.clone(),
            x: b.cg_t.clone(),
            xt: buffers::zeroed(dev, "mg_xt0", g.cells() * 4),
        }];
        // coarsen while both axes have more than 4 cells
        while levels.len() < 16 {
            let l = levels.last().expect("level 0");
            if l.nx <= 4 || l.ny <= 4 {
                break;
            }
            let (nx, ny) = (l.nx.div_ceil(2), l.ny.div_ceil(2));
            let n = nx * ny;
            levels.push(MgLevel {
                nx,
                ny,
                kind: buffers::zeroed(dev, "mg_kind", n * 4),
                sys: buffers::zeroed(dev, "mg_sys", n * 16),
                b: buffers::zeroed(dev, "mg_b", n * 4),
                x: buffers::zeroed(dev, "mg_x", n * 4),
                xt: buffers::zeroed(dev, "mg_xt", n * 4),
            });
        }
        self.mg = levels;
    }

    /// The device and queue the backend runs on.
    pub fn device(&self) -> (&wgpu::Device, &wgpu::Queue) {
        (&self.ctx.device, &self.ctx.queue)
    }

    /// The adapter the backend runs on.
    pub fn adapter(&self) -> &context::AdapterSummary {
        &self.ctx.adapter
    }

    fn far(&self) -> f32 {
        (self.grid.nx + self.grid.ny) as f32 * self.grid.dx
    }

    fn params(&self) -> Params {
        let g = self.grid;
        Params {
            nx: g.nx as u32,
            ny: g.ny as u32,
            n: self.np_bound() as u32,
            dx: g.dx,
            inv_dx: 1.0 / g.dx,
            ..Default::default()
        }
    }

    fn grid_groups(&self) -> (u32, u32) {
        (
            (self.grid.nx as u32 + 1).div_ceil(context::GRID_WG),
            (self.grid.ny as u32 + 1).div_ceil(context::GRID_WG),
        )
    }

    fn lin_groups(n: usize) -> (u32, u32) {
        fold((n.div_ceil(context::LINEAR_WG as usize)).max(1) as u32)
    }

    fn cell_groups(&self) -> (u32, u32) {
        groups256(self.grid.cells())
    }

    /// A bind group for `k` with params `p` and the family's storage buffers `bufs`
    /// (usable by every kernel of the same family).
    fn bind(&self, k: &Kernel, p: Params, bufs: &[&wgpu::Buffer]) -> Option<Bound> {
        if bufs.len() != k.storage {
            self.ctx.set_fault(format!(
                "internal: {} bound with {} buffers, layout has {}",
                k.label,
                bufs.len(),
                k.storage
            ));
            return None;
        }
        let dev = &self.ctx.device;
        let ub = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("params"),
            contents: bytemuck::bytes_of(&kernels::ParamsBlock::new(p)),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let mut entries = vec![
            wgpu::BindGroupEntry {
                binding: 0,
                resource: ub.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: self.b.ctl.as_entire_binding(),
            },
        ];
        for (n, b) in bufs.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry {
                binding: 2 + n as u32,
                resource: b.as_entire_binding(),
            });
        }
        let bytes = bufs.iter().map(|b| b.size()).sum::<u64>() + self.b.ctl.size() + 64;
        Some(Bound {
            bg: dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(&k.label),
                layout: &k.layout,
                entries: &entries,
            }),
            bytes,
        })
    }

    /// Records `items` (kernel, bind group, workgroups) as one compute pass; wgpu orders
    /// the dispatches and inserts the barriers between them.
    fn record(&self, enc: &mut wgpu::CommandEncoder, items: &[(&Kernel, &Bound, (u32, u32))]) {
        let list: Vec<_> = items
            .iter()
            .map(|&(k, b, g)| (k, b, Groups::Direct(g.0, g.1)))
            .collect();
        self.record_groups(enc, &list);
    }

    /// [`Self::record`] with direct or indirect dispatches. While a stage is set and the
    /// device has timestamp queries, the pass writes its beginning and end timestamps.
    fn record_groups(&self, enc: &mut wgpu::CommandEncoder, items: &[(&Kernel, &Bound, Groups)]) {
        let ts = match (&self.timer, self.stage) {
            (Some(t), Some(s)) => Some(t.next_pass(&self.ctx.device, s)),
            _ => None,
        };
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: None,
            timestamp_writes: ts.as_ref().map(|(qs, i)| wgpu::ComputePassTimestampWrites {
                query_set: qs,
                beginning_of_pass_write_index: Some(*i),
                end_of_pass_write_index: Some(*i + 1),
            }),
        });
        let mut bytes = 0u64;
        for (k, b, g) in items {
            pass.set_pipeline(&k.pipeline);
            pass.set_bind_group(0, &b.bg, &[]);
            match g {
                Groups::Direct(x, y) => pass.dispatch_workgroups(*x, *y, 1),
                Groups::Indirect(buf, off) => pass.dispatch_workgroups_indirect(buf, *off),
            }
            bytes += b.bytes;
        }
        let c = &self.counters;
        c.dispatches
            .fetch_add(items.len() as u64, Ordering::Relaxed);
        c.bytes_bound.fetch_add(bytes, Ordering::Relaxed);
    }

    /// Records one dispatch of `k` with `p` and the family's storage buffers `bufs`.
    fn run(
        &self,
        enc: &mut wgpu::CommandEncoder,
        k: &Kernel,
        p: Params,
        bufs: &[&wgpu::Buffer],
        groups: (u32, u32),
    ) {
        if let Some(bg) = self.bind(k, p, bufs) {
            self.record(enc, &[(k, &bg, groups)]);
        }
    }

    /// The encoder to record into: the pending one (batched mode), else a new one.
    fn encoder(&self) -> wgpu::CommandEncoder {
        self.pending.borrow_mut().take().unwrap_or_else(|| {
            self.ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
        })
    }

    /// Ends a stage's recording: submits and waits (stage sync), else keeps the commands
    /// pending for the next readback.
    fn submit(&self, enc: wgpu::CommandEncoder) {
        self.epoch.set(self.epoch.get() + 1);
        if self.stage_sync {
            self.queue_submit(enc);
            self.ctx.wait();
        } else {
            let mut p = self.pending.borrow_mut();
            debug_assert!(p.is_none(), "two encoders recorded at once");
            *p = Some(enc);
        }
    }

    fn queue_submit(&self, enc: wgpu::CommandEncoder) {
        self.counters.submits.fetch_add(1, Ordering::Relaxed);
        self.ctx.queue.submit(Some(enc.finish()));
    }

    /// Submits the pending commands, if any (before a `queue.write_buffer`, which would
    /// otherwise overtake them).
    fn flush(&self) {
        self.epoch.set(self.epoch.get() + 1);
        if let Some(enc) = self.pending.borrow_mut().take() {
            self.queue_submit(enc);
        }
    }

    fn faulted(&self) -> bool {
        self.ctx.fault().is_some()
    }

    /// Reads `bytes` bytes of `buf` from `offset` (blocking; zeros after a fault).
    fn read_bytes(&self, buf: &wgpu::Buffer, offset: u64, bytes: u64) -> Vec<u8> {
        self.read_many(&[(buf, offset, bytes)], false)
            .pop()
            .unwrap_or_default()
    }

    /// Reads several buffer ranges `(buffer, offset, bytes)` in one readback: the pending
    /// commands, the copies (and, with `timestamps`, the resolve of the timed passes) in one
    /// submit, one map, one wait. Zeros after a fault.
    fn read_many(&self, parts: &[(&wgpu::Buffer, u64, u64)], timestamps: bool) -> Vec<Vec<u8>> {
        let zeros = || parts.iter().map(|p| vec![0u8; p.2 as usize]).collect();
        if self.faulted() {
            return zeros();
        }
        let mut enc = self.encoder();
        let resolved = match (&self.timer, timestamps) {
            (Some(t), true) => t.resolve(&self.ctx.device, &mut enc),
            _ => None,
        };
        let ts_bytes = resolved.as_ref().map_or(0, |r| r.bytes);
        let mut offsets = vec![];
        let mut total = 0u64;
        for &(_, _, bytes) in parts {
            offsets.push(total);
            total += bytes.div_ceil(4) * 4;
        }
        let ts_offset = total;
        total += ts_bytes;
        if total == 0 {
            self.submit(enc);
            return zeros();
        }
        self.counters.readbacks.fetch_add(1, Ordering::Relaxed);
        let staging = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: total,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        for (&(buf, offset, bytes), &o) in parts.iter().zip(&offsets) {
            let b4 = bytes.div_ceil(4) * 4;
            if b4 > 0 {
                enc.copy_buffer_to_buffer(buf, offset, &staging, o, b4);
            }
        }
        if let (Some(t), Some(r)) = (&self.timer, &resolved) {
            enc.copy_buffer_to_buffer(&t.resolve_buffer(), 0, &staging, ts_offset, r.bytes);
        }
        self.queue_submit(enc);
        let done: Arc<Mutex<Option<Result<(), wgpu::BufferAsyncError>>>> =
            Arc::new(Mutex::new(None));
        {
            let d = done.clone();
            staging.map_async(wgpu::MapMode::Read, .., move |r| {
                *d.lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
            });
        }
        self.ctx.wait();
        let status = done.lock().unwrap_or_else(|p| p.into_inner()).take();
        match status {
            Some(Ok(())) => match staging.get_mapped_range(..) {
                Ok(view) => {
                    let out = parts
                        .iter()
                        .zip(&offsets)
                        .map(|(p, &o)| view[o as usize..(o + p.2) as usize].to_vec())
                        .collect();
                    if let (Some(t), Some(r)) = (&self.timer, &resolved) {
                        t.accumulate(r, &view[ts_offset as usize..]);
                    }
                    drop(view);
                    staging.unmap();
                    out
                }
                Err(e) => {
                    self.ctx.set_fault(format!("reading back a buffer: {e}"));
                    zeros()
                }
            },
            Some(Err(e)) => {
                self.ctx.set_fault(format!("mapping a buffer failed: {e}"));
                zeros()
            }
            None => {
                self.ctx
                    .set_fault("mapping a buffer did not complete (device hung or lost)".into());
                zeros()
            }
        }
    }

    fn read_f32(&self, buf: &wgpu::Buffer, n: usize) -> Vec<f32> {
        bytemuck::pod_collect_to_vec(&self.read_bytes(buf, 0, n as u64 * 4))
    }

    fn read_u32(&self, buf: &wgpu::Buffer, n: usize) -> Vec<u32> {
        bytemuck::pod_collect_to_vec(&self.read_bytes(buf, 0, n as u64 * 4))
    }

    fn read_ctl(&self) -> Vec<u32> {
        self.read_u32(&self.b.ctl, buffers::CTL_WORDS)
    }

    /// The volume controller's state in a read-back copy of the control words.
    fn volume_control_in(ctl: &[u32]) -> VolumeControlState {
        VolumeControlState {
            divergence: f32::from_bits(ctl[buffers::CTL_VC_DIV]) as f64,
            integral: f32::from_bits(ctl[buffers::CTL_VC_INT]) as f64,
        }
    }

    fn region_at(ctl: &[u32], o: usize) -> Region {
        Region {
            i0: ctl[o] as usize,
            i1: ctl[o + 1] as usize,
            j0: ctl[o + 2] as usize,
            j1: ctl[o + 3] as usize,
        }
    }

    /// The bins' per-cell particle counts (host copy).
    pub fn cell_counts(&self) -> Vec<u32> {
        let s = self.read_u32(&self.b.start, self.grid.cells() + 1);
        s.windows(2).map(|w| w[1] - w[0]).collect()
    }

    /// The divergence target of the last solve (1/s), a host copy.
    pub fn div_target(&self) -> Field2<f32> {
        let g = self.grid;
        Field2 {
            w: g.nx,
            h: g.ny,
            data: self.read_f32(&self.b.div_target, g.cells()),
        }
    }

    /// The face validity masks (host copy).
    pub fn valid_masks(&self) -> (Vec<u32>, Vec<u32>) {
        let g = self.grid;
        (
            self.read_u32(&self.b.valid_u, (g.nx + 1) * g.ny),
            self.read_u32(&self.b.valid_v, g.nx * (g.ny + 1)),
        )
    }

    /// (active region, liquid region) as the device holds them.
    pub fn regions(&self) -> (Region, Region) {
        let c = self.read_ctl();
        (
            Self::region_at(&c, CTL_ACTIVE),
            Self::region_at(&c, CTL_LIQ),
        )
    }

    /// Bins, the Zhu–Bridson gather, then redistancing without a host round trip per
    /// chunk: `REDIST_CHUNK` sweeps per chunk, each chunk opened by a one-thread `gate`
    /// that writes the sweeps' indirect workgroup counts — the grid's, or 0 once the
    /// previous chunk changed no value (the fixed point), so later chunks are no-ops. As many
    /// chunks are recorded as the last build executed (the last of them, changing nothing,
    /// confirms the fixed point when the count holds); one readback of the control
    /// words at the end checks the fixed point was reached (more chunks, one readback each,
    /// if not) and brings the active region to the host. With `speed`, the max-speed
    /// reduction of [`Backend::max_speed`] is recorded first and comes back with those control
    /// words (the returned value; else 0).
    fn build_level_set_with_speed(&mut self, band: usize, speed: bool) -> f32 {
        self.area_measured.set(false);
        self.settle();
        if self.faulted() {
            return 0.0;
        }
        let mut enc = self.encoder();
        if speed {
            self.record_max_speed(&mut enc);
            if self.defer {
                // into the frame's largest, CTL[CTL_FRAME_SPEED] (deferred checks)
                self.run_ctl(&mut enc, &self.k.speed_fold);
            }
        }
        self.record_sort(&mut enc, band, true);
        let far = self.far();
        let ls = self.level_set;
        let dx = self.grid.dx;
        let rk = ls.kernel_radius * dx;
        let mut q = self.params();
        q.f0 = far;
        let gg = self.grid_groups();
        {
            let b = &self.b;
            let lsb = [&b.pos, &b.start, &b.phi, &b.kinds, &b.solid];
            self.run(&mut enc, &self.k.reset_prev, q, &lsb, gg);
            q.f0 = rk;
            q.f1 = 1.0 / (rk * rk);
            q.f2 = ls.particle_radius * dx;
            q.f3 = self.grid.width();
            q.f4 = self.grid.height();
            q.u0 = ls.kernel_radius.ceil() as u32;
            q.u1 = (ls.nearest_bound * dx).to_bits();
            self.run(&mut enc, &self.k.phi_particles, q, &lsb, gg);
        }
        // redistancing: init (arms the first gate), gated chunks of sweeps, write back
        let mut r = self.params();
        // the narrow band's cap, as the CPU's `build_level_set`
        r.f0 = far.min(ls.distance_cap * dx);
        let spare = &self.spare[0];
        {
            let b = &self.b;
            let rb = [&b.phi, &b.d0, &b.d1, &b.flags, spare];
            self.run(&mut enc, &self.k.rd_init, r, &rb, gg);
            self.run(&mut enc, &self.k.rd_arm, r, &rb, (1, 1));
        }
        std::mem::swap(&mut self.b.d0, &mut self.b.d1);
        let b = &self.b;
        r.u0 = REDIST_INNER;
        r.u1 = gg.0;
        r.u2 = gg.1;
        // the gate binds the indirect arguments as storage; the sweeps, which read them as
        // dispatch arguments, bind a spare buffer in that slot
        let (Some(fwd), Some(back), Some(gate)) = (
            self.bind(
                &self.k.rd_tiled,
                r,
                &[&b.phi, &b.d0, &b.d1, &b.flags, spare],
            ),
            self.bind(
                &self.k.rd_tiled,
                r,
                &[&b.phi, &b.d1, &b.d0, &b.flags, spare],
            ),
            self.bind(
                &self.k.rd_gate,
                r,
                &[&b.phi, &b.d0, &b.d1, &b.flags, &b.rd_args],
            ),
        ) else {
            return 0.0;
        };
        let mut chunk: Vec<_> = vec![(&self.k.rd_gate, &gate, Groups::Direct(1, 1))];
        for s in 0..REDIST_CHUNK {
            let bg = if s % 2 == 0 { &fwd } else { &back };
            chunk.push((&self.k.rd_tiled, bg, Groups::Indirect(&b.rd_args, 0)));
        }
        // deferred: one chunk more than the last build opened (gated: closed if not
        // needed), the check left on the device (`ls_note`) for the frame's measures to
        // bring back, no readback
        let first = self.redist_chunks.get().max(1) + self.defer as usize;
        let list: Vec<_> = (0..first).flat_map(|_| chunk.iter().copied()).collect();
        self.record_groups(&mut enc, &list);
        let mut max_speed = 0.0;
        let mut enc = if self.defer {
            self.run_ctl(&mut enc, &self.k.ls_note);
            enc
        } else {
            self.submit(enc);
            let mut ctl = self.read_ctl();
            if speed {
                max_speed = f32::from_bits(ctl[CTL_MAXBITS]);
            }
            // the fixed point needs about the region's Manhattan depth in sweeps, at most
            // its cell count
            let cap = Self::region_at(&ctl, CTL_ACTIVE).cells().max(2);
            let mut done = first * REDIST_CHUNK;
            let mut executed = ctl[buffers::CTL_RD_CHUNKS] as usize;
            while ctl[buffers::CTL_CHANGED] != 0 && done < cap && !self.faulted() {
                let mut e = self.encoder();
                self.record_groups(&mut e, &chunk);
                self.submit(e);
                done += REDIST_CHUNK;
                self.counters
                    .redistance_extra_chunks
                    .fetch_add(1, Ordering::Relaxed);
                ctl = self.read_ctl();
                executed = ctl[buffers::CTL_RD_CHUNKS] as usize;
            }
            self.redist_chunks.set(executed.max(1));
            self.encoder()
        };
        self.run(
            &mut enc,
            &self.k.rd_finish,
            r,
            &[&self.b.phi, &self.b.d0, &self.b.d1, &self.b.flags, spare],
            gg,
        );
        self.submit(enc);
        max_speed
    }

    /// Records one single-thread kernel of `fields.wgsl` that works on the control words
    /// only (`max_reset`, `checks_reset`, `speed_fold`, `ls_note`); the family's storage
    /// slots get buffers it does not touch.
    fn run_ctl(&self, enc: &mut wgpu::CommandEncoder, k: &Kernel) {
        let b = &self.b;
        let sb = [&b.u_tmp, &b.valid_u_tmp, &b.u, &b.base_u];
        self.run(enc, k, self.params(), &sb, (1, 1));
    }

    /// Records the max-speed reduction of [`Backend::max_speed`] into `CTL[CTL_MAXBITS]`:
    /// |particle velocity components| (the live count, `CTL_NP`, so it may run while a
    /// reseeding's counts are pending) and |u|, |v| over the active window's faces (m/s).
    fn record_max_speed(&self, enc: &mut wgpu::CommandEncoder) {
        let mut p = self.params();
        let b = &self.b;
        let gg = self.grid_groups();
        self.run_ctl(enc, &self.k.max_reset);
        let np = self.np_bound();
        if self.has_vel && np > 0 {
            p.n = 2 * np as u32;
            self.run(
                enc,
                &self.k.max_abs_values,
                p,
                &[&b.u_tmp, &b.valid_u_tmp, &b.vel, &b.base_u],
                Self::lin_groups(2 * np),
            );
        }
        p.n = np as u32;
        for c in 0..2 {
            p.mode = c as u32;
            let (f, _, base) = self.comp(c);
            self.run(
                enc,
                &self.k.max_abs,
                p,
                &[&b.u_tmp, &b.valid_u_tmp, f, base],
                gg,
            );
        }
    }

    /// Records the stable counting sort of the particles by cell (bins in `count`/`start`,
    /// particle arrays permuted into bin order). With `regions`, the active region becomes
    /// the particles' bounding box grown by `band` and the old one is remembered for
    /// `reset_prev` (as `build_level_set`); without, the regions stay (as the CPU's
    /// re-sorts after particle maintenance).
    fn record_sort(&mut self, enc: &mut wgpu::CommandEncoder, band: usize, regions: bool) {
        self.record_sort_gated(enc, band, regions, None);
    }

    /// [`Self::record_sort`], with `gate` its dispatches indirect from the arguments a
    /// reseeding's `reseed_gate.wgsl` wrote (offset 0: one workgroup, 16: the particles'
    /// groups, 32: the grid's) — all zero when the reseeding changed nothing, so the sort
    /// is skipped on the device. Skipping leaves every buffer as the sort would: the
    /// particles were already sorted and the reseeding's copy in the twins equals them.
    fn record_sort_gated(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        band: usize,
        regions: bool,
        gate: Option<&wgpu::Buffer>,
    ) {
        enc.clear_buffer(&self.b.count, 0, None);
        let mut p = self.params();
        p.u0 = band as u32;
        let lin = Self::lin_groups(self.np_bound());
        let grid = self.grid_groups();
        let sel = |direct: (u32, u32), off: u64| match gate {
            Some(a) => Groups::Indirect(a, off),
            None => Groups::Direct(direct.0, direct.1),
        };
        let (one, many, cells) = (sel((1, 1), 0), sel(lin, 16), sel(grid, 32));
        {
            let b = &self.b;
            let bins = [&b.pos, &b.pcell, &b.count, &b.start, &b.order];
            let Some(bg) = self.bind(&self.k.bbox_reset, p, &bins) else {
                return;
            };
            let k = &self.k;
            let mut list = vec![
                (&k.bbox_reset, &bg, one),
                (&k.count, &bg, many),
                (&k.scan, &bg, one),
                (&k.scatter, &bg, many),
                (&k.sort_cells, &bg, cells),
            ];
            if regions {
                list.push((&k.region_final, &bg, one));
            }
            for item in list {
                self.record_groups(enc, &[item]);
            }
        }
        if self.np_bound() > 0 {
            let mut pp = p;
            let b = &self.b;
            let mut arrays = vec![(2, &b.pos, &b.pos_tmp)];
            if self.has_vel {
                arrays.push((2, &b.vel, &b.vel_tmp));
            }
            if self.has_aff {
                arrays.push((4, &b.aff, &b.aff_tmp));
            }
            for (mode, src, dst) in arrays {
                pp.mode = mode;
                if let Some(bg) = self.bind(&self.k.permute, pp, &[&b.order, src, dst]) {
                    self.record_groups(enc, &[(&self.k.permute, &bg, many)]);
                }
            }
            std::mem::swap(&mut self.b.pos, &mut self.b.pos_tmp);
            if self.has_vel {
                std::mem::swap(&mut self.b.vel, &mut self.b.vel_tmp);
            }
            if self.has_aff {
                std::mem::swap(&mut self.b.aff, &mut self.b.aff_tmp);
            }
        }
    }

    /// Grows the particle buffers to hold `cap` particles (a reseeding may add up to its
    /// target count), copying the current particles' arrays into the new buffers (recorded
    /// in `enc`, so no queue write overtakes pending work). The scratch twins, the sort's
    /// per-particle buffers and the measures' partials are reallocated to match.
    fn ensure_capacity(&mut self, enc: &mut wgpu::CommandEncoder, cap: usize) {
        if (cap * 8) as u64 <= self.b.pos.size() {
            return;
        }
        let dev = &self.ctx.device;
        let n = self.np.get() as u64;
        let b = &mut self.b;
        let grow = |enc: &mut wgpu::CommandEncoder, old: &mut wgpu::Buffer, label, per: usize| {
            let new = buffers::zeroed(dev, label, cap * per);
            let bytes = n * per as u64;
            if bytes > 0 {
                enc.copy_buffer_to_buffer(old, 0, &new, 0, bytes);
            }
            *old = new;
        };
        grow(enc, &mut b.pos, "pos", 8);
        b.pos_tmp = buffers::zeroed(dev, "pos_tmp", cap * 8);
        if self.has_vel {
            grow(enc, &mut b.vel, "vel", 8);
            b.vel_tmp = buffers::zeroed(dev, "vel_tmp", cap * 8);
        }
        if self.has_aff {
            grow(enc, &mut b.aff, "aff", 16);
            b.aff_tmp = buffers::zeroed(dev, "aff_tmp", cap * 16);
        }
        b.pcell = buffers::zeroed(dev, "pcell", cap * 4);
        b.order = buffers::zeroed(dev, "order", cap * 4);
        let g = self.grid;
        let cells = ((g.nx + 1).div_ceil(8) * (g.ny + 1).div_ceil(8)) as u32;
        let (px, py) = groups256(cap);
        b.meas = buffers::zeroed(dev, "measures", (4 + 2 * cells.max(px * py) as usize) * 16);
        self.area_measured.set(false);
    }

    /// Records the inclusive prefix sum of the first `n` u32 of `data` in place
    /// (`scan.wgsl`: blocks of 4096 scanned locally, their totals by one workgroup, then
    /// added back), with `sums` holding at least `n / 4096` words.
    fn record_scan(
        &self,
        enc: &mut wgpu::CommandEncoder,
        data: &wgpu::Buffer,
        sums: &wgpu::Buffer,
        n: usize,
    ) {
        if n == 0 {
            return;
        }
        let blocks = n.div_ceil(SCAN_BLOCK);
        let mut p = self.params();
        p.n = n as u32;
        p.u0 = blocks as u32;
        let (Some(bg),) = (self.bind(&self.k.scan_local, p, &[data, sums]),) else {
            return;
        };
        let gb = fold(blocks as u32);
        self.record(
            enc,
            &[
                (&self.k.scan_local, &bg, gb),
                (&self.k.scan_sums, &bg, (1, 1)),
                (&self.k.scan_add, &bg, gb),
            ],
        );
    }

    /// The device's inclusive prefix sum (`scan.wgsl`, as reseeding runs it) of `data`:
    /// the multi-block scan against a host sum in the tests.
    pub fn prefix_sum_selftest(&self, data: &[u32]) -> Vec<u32> {
        let dev = &self.ctx.device;
        let buf = buffers::init(dev, "selftest_scan", data);
        let sums = buffers::zeroed(dev, "selftest_sums", data.len().div_ceil(SCAN_BLOCK) * 4);
        let mut enc = self.encoder();
        self.record_scan(&mut enc, &buf, &sums, data.len());
        self.submit(enc);
        bytemuck::pod_collect_to_vec(&self.read_bytes(&buf, 0, data.len() as u64 * 4))
    }

    /// Runs the reseeding jitter hash (`hash01_64` in `shaders/reseed_add.wgsl`) on the
    /// device for `keys` with `seed`, and its correctly rounded division `t / s` for
    /// `nums` (as many as `keys`): the device side of the bit-exactness tests against
    /// `cpu::maintain::hash01` and f32 division.
    pub fn reseed_selftest(
        &self,
        seed: u64,
        keys: &[u64],
        nums: &[f32],
        s: u32,
    ) -> (Vec<f32>, Vec<f32>) {
        assert_eq!(keys.len(), nums.len(), "one number per key");
        let dev = &self.ctx.device;
        let n = keys.len();
        let words: Vec<u32> = keys
            .iter()
            .flat_map(|&k| [k as u32, (k >> 32) as u32])
            .collect();
        let kb = buffers::init(dev, "selftest_keys", &words);
        let nb = buffers::init(dev, "selftest_nums", nums);
        let o1 = buffers::zeroed(dev, "selftest_hash", n * 8);
        let o2 = buffers::zeroed(dev, "selftest_div", n * 8);
        let mut p = self.params();
        p.n = n as u32;
        p.u1 = s;
        p.u4 = seed as u32;
        p.u5 = (seed >> 32) as u32;
        let mut enc = self.encoder();
        let sp = &self.spare;
        self.run(
            &mut enc,
            &self.k.rs_selftest,
            p,
            &[&kb, &sp[0], &nb, &sp[1], &o1, &o2, &sp[2]],
            Self::lin_groups(n),
        );
        self.submit(enc);
        let d = self.read_many(&[(&o1, 0, n as u64 * 8), (&o2, 0, n as u64 * 8)], false);
        let h: Vec<f32> = bytemuck::pod_collect_to_vec(&d[0]);
        let q: Vec<f32> = bytemuck::pod_collect_to_vec(&d[1]);
        (
            h.into_iter().step_by(2).collect(),
            q.into_iter().step_by(2).collect(),
        )
    }

    /// Reseeding on the device, the same particles in the same order as the CPU's
    /// `maintain::reseed_particles` (positions bit-identical, velocities by the same
    /// bilinear formulas): a pass per cell over the bins (`reseed.wgsl`: thins crowded
    /// cells, marks sparse ones and what they ask for), prefix sums of the keep flags and of
    /// the wants in the CPU's (count, i, j) order (`scan.wgsl`), the kept particles
    /// compacted in order (`reseed_keep.wgsl`), the additions appended in sparse order
    /// within the budget (`reseed_add.wgsl`), the new count into control word 31 and the
    /// re-sort's indirect arguments (`reseed_gate.wgsl`: zero workgroups when nothing
    /// changed), and a re-sort that takes its count from word 31. Nothing is read back:
    /// the counts (removed, added) stay in control words 29–30 until [`Self::settle`] or
    /// the measures' readback brings them. Returns whether anything was recorded.
    fn record_reseed(&mut self, params: &MaintainParams, frame: u64) -> bool {
        if self.faulted() || !params.reseed {
            return false;
        }
        let g = self.grid;
        let cells = g.cells();
        let n0 = params.per_cell.max(1);
        let high = ((params.reseed_high * n0 as f32).round() as usize).max(n0);
        let low = (params.reseed_low * n0 as f32).round() as usize;
        let s = (n0 as f64).sqrt().ceil() as usize;
        if s > 256 {
            self.ctx.set_fault(format!(
                "reseeding on the device supports at most 65536 particles per cell (got {n0})"
            ));
            return false;
        }
        let len = self.np.get();
        let mut enc = self.encoder();
        self.ensure_capacity(&mut enc, len.max(params.target_count));
        // scratch: keep flags, sparse counts, wants (low planes of the grid), block sums
        let dev = &self.ctx.device;
        let sized = |buf: &mut wgpu::Buffer, label: &str, bytes: usize| {
            if (bytes as u64) > buf.size() {
                *buf = buffers::zeroed(dev, label, bytes);
            }
        };
        let b = &mut self.b;
        sized(&mut b.rs_keep, "reseed_keep", len * 4);
        sized(&mut b.rs_celln, "reseed_celln", cells * 4);
        sized(&mut b.rs_want, "reseed_want", low * cells * 4);
        sized(
            &mut b.rs_sums,
            "reseed_sums",
            len.max(low * cells).div_ceil(SCAN_BLOCK) * 4,
        );
        enc.clear_buffer(&self.b.ctl, buffers::CTL_RS_REMOVED as u64 * 4, Some(8));
        let mut p = self.params();
        p.n = len as u32;
        p.u0 = n0 as u32;
        p.u1 = high as u32;
        p.u2 = low as u32;
        let b = &self.b;
        self.run(
            &mut enc,
            &self.k.rs_mark,
            p,
            &[
                &b.pos,
                &b.start,
                &b.phi,
                &b.kinds,
                &b.rs_keep,
                &b.rs_celln,
                &b.rs_want,
            ],
            self.grid_groups(),
        );
        let flags = self.has_vel as u32 | (self.has_aff as u32) << 1;
        if len > 0 {
            self.record_scan(&mut enc, &b.rs_keep, &b.rs_sums, len);
            let mut q = self.params();
            q.n = len as u32;
            q.u0 = flags;
            self.run(
                &mut enc,
                &self.k.rs_keep,
                q,
                &[
                    &b.pos, &b.vel, &b.aff, &b.rs_keep, &b.pos_tmp, &b.vel_tmp, &b.aff_tmp,
                ],
                Self::lin_groups(len),
            );
        }
        if low > 0 {
            self.record_scan(&mut enc, &b.rs_want, &b.rs_sums, low * cells);
            let mut q = self.params();
            q.n = len as u32;
            q.u0 = n0 as u32;
            q.u1 = s as u32;
            q.u2 = flags;
            q.u3 = params.target_count as u32;
            q.u4 = params.seed as u32;
            q.u5 = (params.seed >> 32) as u32;
            let key = frame << 48;
            q.u6 = key as u32;
            q.u7 = (key >> 32) as u32;
            self.run(
                &mut enc,
                &self.k.rs_add,
                q,
                &[
                    &b.rs_celln,
                    &b.rs_want,
                    &b.u,
                    &b.v,
                    &b.pos_tmp,
                    &b.vel_tmp,
                    &b.aff_tmp,
                ],
                self.grid_groups(),
            );
        }
        let bound = len.max(params.target_count);
        let mut q = self.params();
        q.n = len as u32;
        (q.u0, q.u1) = Self::lin_groups(bound);
        (q.u2, q.u3) = self.grid_groups();
        self.run(&mut enc, &self.k.rs_gate, q, &[&b.rs_args], (1, 1));
        // the new arrays (a full copy when nothing changed), re-sorted with the count the
        // device holds: the host knows only its bound until the counts are read
        std::mem::swap(&mut self.b.pos, &mut self.b.pos_tmp);
        if self.has_vel {
            std::mem::swap(&mut self.b.vel, &mut self.b.vel_tmp);
        }
        if self.has_aff {
            std::mem::swap(&mut self.b.aff, &mut self.b.aff_tmp);
        }
        self.reseed_pending.set(Some((len, bound)));
        let args = self.b.rs_args.clone();
        self.record_sort_gated(&mut enc, 0, false, Some(&args));
        self.submit(enc);
        true
    }

    /// Reads a pending reseeding's counts (one 8-byte readback), if there is one.
    fn settle(&self) {
        if self.reseed_pending.get().is_some() {
            let words: Vec<u32> = bytemuck::pod_collect_to_vec(&self.read_bytes(
                &self.b.ctl,
                buffers::CTL_RS_REMOVED as u64 * 4,
                8,
            ));
            self.settle_with(words[0], words[1]);
        }
    }

    /// The buffers a frame's substeps change, with the bytes of each that hold state (the
    /// live particles' part of the particle arrays): the control words (active and liquid
    /// regions, particle count), phi, kinds, pressure (the warm start), the face velocities
    /// and their validity masks, the particles.
    fn frame_state(&self) -> Vec<(&wgpu::Buffer, u64)> {
        let b = &self.b;
        let n = self.np.get() as u64;
        let mut v = vec![
            (&b.ctl, b.ctl.size()),
            (&b.phi, b.phi.size()),
            (&b.kinds, b.kinds.size()),
            (&b.pressure, b.pressure.size()),
            (&b.u, b.u.size()),
            (&b.v, b.v.size()),
            (&b.valid_u, b.valid_u.size()),
            (&b.valid_v, b.valid_v.size()),
            (&b.pos, n * 8),
        ];
        if self.has_vel {
            v.push((&b.vel, n * 8));
        }
        if self.has_aff {
            v.push((&b.aff, n * 16));
        }
        v
    }

    /// Ends a pending reseeding with its counts (removed, added) read from the device.
    pub(crate) fn settle_with(&self, removed: u32, added: u32) {
        if let Some((len, _)) = self.reseed_pending.take() {
            let stats = ReseedStats {
                removed: removed as usize,
                added: added as usize,
            };
            self.np
                .set((len + stats.added).saturating_sub(stats.removed));
            self.last_reseed.set(Some(stats));
        }
    }

    /// The particle count, or its upper bound while a reseeding's counts are pending (the
    /// kernels that run then take the count from control word 31).
    fn np_bound(&self) -> usize {
        match self.reseed_pending.get() {
            Some((_, bound)) => bound,
            None => self.np.get(),
        }
    }

    /// Records the count of particles sharing a snapped position with another (the failure
    /// detector's coincident count, into control word 27; needs the particles binned).
    pub(crate) fn record_coincident(&self, enc: &mut wgpu::CommandEncoder) {
        enc.clear_buffer(&self.b.ctl, 27 * 4, Some(4));
        if self.np_bound() == 0 {
            return;
        }
        let mut p = self.params();
        p.f0 = 1e-3 * self.grid.dx;
        let b = &self.b;
        self.run(
            enc,
            &self.k.coincident,
            p,
            &[&b.pos, &b.start, &b.solid_phi, &b.pos_tmp],
            Self::lin_groups(self.np_bound()),
        );
    }

    fn comp(&self, c: usize) -> (&wgpu::Buffer, &wgpu::Buffer, &wgpu::Buffer) {
        if c == 0 {
            (&self.b.u, &self.b.valid_u, &self.b.base_u)
        } else {
            (&self.b.v, &self.b.valid_v, &self.b.base_v)
        }
    }

    fn swap_vel_tmp(&mut self, c: usize) {
        if c == 0 {
            std::mem::swap(&mut self.b.u, &mut self.b.u_tmp);
        } else {
            std::mem::swap(&mut self.b.v, &mut self.b.v_tmp);
        }
    }

    fn swap_valid_tmp(&mut self, c: usize) {
        if c == 0 {
            std::mem::swap(&mut self.b.valid_u, &mut self.b.valid_u_tmp);
        } else {
            std::mem::swap(&mut self.b.valid_v, &mut self.b.valid_v_tmp);
        }
    }
}

impl Backend for GpuBackend {
    fn set_level_set_params(&mut self, params: LevelSetParams) {
        self.level_set = params;
    }

    fn kind(&self) -> &'static str {
        "gpu"
    }
    fn name(&self) -> String {
        format!(
            "gpu ({}, {}{}, pressure {})",
            self.ctx.adapter.name,
            self.ctx.adapter.backend,
            if self.ctx.adapter.software {
                ", software"
            } else {
                ""
            },
            match self.solver {
                GpuSolver::Mgpcg => "mgpcg".to_string(),
                GpuSolver::Jpcg => "jpcg".to_string(),
                GpuSolver::Jacobi(n) => format!("jacobi:{n}"),
            }
        )
    }

    fn upload(&mut self, state: &State) {
        self.epoch.set(self.epoch.get() + 1);
        let g = state.grid;
        self.grid = g;
        self.np.set(state.particles.len());
        self.reseed_pending.set(None);
        self.last_reseed.set(None);
        self.has_vel = state.particles.has_velocity();
        self.has_aff = state.particles.has_affine();
        self.has_solid = state.has_solid_cells();
        self.time = state.time;
        // static: the solids' signed distance, on the host as CpuBackend::prepare_static
        let solid_phi = if self.has_solid {
            let mut sp = Field2::new(g.nx, g.ny, 0.0f32);
            for k in 0..g.cells() {
                sp.data[k] = if state.solid.data[k] {
                    -0.5 * g.dx
                } else {
                    0.5 * g.dx
                };
            }
            level_set::fast_sweep(&g, Region::full(&g), self.far(), &mut sp);
            sp.data
        } else {
            vec![]
        };
        self.b = Buffers::new(&self.ctx.device, state, &solid_phi);
        self.build_levels();
        self.old_saved = false;
        // the new control words start at zero: no target, no integral
        self.vc_state.set(Some(VolumeControlState::default()));
        self.area_measured.set(false);
    }

    fn download(&self) -> State {
        self.settle();
        let g = self.grid;
        let nc = g.cells();
        let mut st = State::empty(g);
        st.time = self.time;
        st.phi.data = self.read_f32(&self.b.phi, nc);
        st.kinds.data = self
            .read_u32(&self.b.kinds, nc)
            .into_iter()
            .map(buffers::kind_of)
            .collect();
        st.pressure.data = self.read_f32(&self.b.pressure, nc);
        st.solid.data = self
            .read_u32(&self.b.solid, nc)
            .into_iter()
            .map(|s| s != 0)
            .collect();
        st.vel = MacVel::zeros(&g);
        st.vel.u.data = self.read_f32(&self.b.u, (g.nx + 1) * g.ny);
        st.vel.v.data = self.read_f32(&self.b.v, g.nx * (g.ny + 1));
        let n = self.np.get();
        let pos = self.read_f32(&self.b.pos, 2 * n);
        let mut p = Particles {
            x: pos.iter().step_by(2).copied().collect(),
            y: pos.iter().skip(1).step_by(2).copied().collect(),
            ..Default::default()
        };
        if self.has_vel {
            let v = self.read_f32(&self.b.vel, 2 * n);
            p.vx = v.iter().step_by(2).copied().collect();
            p.vy = v.iter().skip(1).step_by(2).copied().collect();
        }
        if self.has_aff {
            let a = self.read_f32(&self.b.aff, 4 * n);
            for c in 0..4 {
                p.c[c] = a.iter().skip(c).step_by(4).copied().collect();
            }
        }
        st.particles = p;
        st
    }

    /// See `GpuBackend::build_level_set_with_speed` (private): the gated redistancing and its check.
    fn build_level_set(&mut self, band: usize) {
        self.build_level_set_with_speed(band, false);
    }

    fn classify_cells(&mut self) {
        self.settle();
        if self.faulted() {
            return;
        }
        let mut enc = self.encoder();
        let p = self.params();
        let b = &self.b;
        let cb = [&b.phi, &b.solid, &b.kinds];
        self.run(&mut enc, &self.k.liq_reset, p, &cb, (1, 1));
        self.run(&mut enc, &self.k.classify, p, &cb, self.grid_groups());
        self.run(&mut enc, &self.k.liq_final, p, &cb, (1, 1));
        self.submit(enc);
    }

    fn advect_velocity(&mut self, dt: f32) {
        self.settle();
        if self.faulted() {
            return;
        }
        let mut enc = self.encoder();
        let mut p = self.params();
        p.dt = dt;
        for c in 0..2 {
            p.mode = c as u32;
            let b = &self.b;
            let (dst, base) = if c == 0 {
                (&b.u_tmp, &b.base_u)
            } else {
                (&b.v_tmp, &b.base_v)
            };
            self.run(
                &mut enc,
                &self.k.advect,
                p,
                &[&b.u, &b.v, dst, base],
                self.grid_groups(),
            );
        }
        self.swap_vel_tmp(0);
        self.swap_vel_tmp(1);
        self.submit(enc);
    }

    fn particles_to_grid(&mut self, affine: bool) {
        self.settle();
        if self.faulted() || !self.has_vel {
            return;
        }
        let mut enc = self.encoder();
        let mut p = self.params();
        p.u0 = (affine && self.has_aff) as u32;
        for c in 0..2 {
            p.mode = c as u32;
            let (f, m, base) = self.comp(c);
            let b = &self.b;
            self.run(
                &mut enc,
                &self.k.p2g,
                p,
                &[&b.pos, &b.vel, &b.aff, &b.start, f, m, base],
                self.grid_groups(),
            );
        }
        self.submit(enc);
    }

    fn save_old_velocity(&mut self) {
        self.settle();
        if self.faulted() {
            return;
        }
        let mut enc = self.encoder();
        enc.copy_buffer_to_buffer(&self.b.u, 0, &self.b.u_old, 0, None);
        enc.copy_buffer_to_buffer(&self.b.v, 0, &self.b.v_old, 0, None);
        self.submit(enc);
        self.old_saved = true;
    }

    fn apply_forces(&mut self, accel: [f32; 2], dt: f32) {
        self.settle();
        if self.faulted() {
            return;
        }
        let mut enc = self.encoder();
        let mut p = self.params();
        for (c, a) in accel.iter().enumerate() {
            p.mode = c as u32;
            p.f0 = a * dt;
            let (f, m, base) = self.comp(c);
            let spare = if c == 0 { &self.b.u_tmp } else { &self.b.v_tmp };
            self.run(
                &mut enc,
                &self.k.forces,
                p,
                &[f, m, spare, base],
                self.grid_groups(),
            );
        }
        self.submit(enc);
    }

    fn solve_pressure(&mut self, dt: f32, rho: f32, params: &PressureParams) -> SolveStats {
        self.settle();
        reduce::solve_pressure(self, dt, rho, params)
    }

    fn project(&mut self, dt: f32, rho: f32) {
        self.settle();
        if self.faulted() {
            return;
        }
        let mut enc = self.encoder();
        let mut p = self.params();
        p.f0 = dt / (rho * self.grid.dx);
        for c in 0..2 {
            p.mode = c as u32;
            let (f, m, base) = self.comp(c);
            let b = &self.b;
            self.run(
                &mut enc,
                &self.k.project,
                p,
                &[f, m, base, &b.kinds, &b.phi, &b.pressure],
                self.grid_groups(),
            );
        }
        let b = &self.b;
        let db = [&b.u, &b.v, &b.kinds, &b.div_target];
        self.run(&mut enc, &self.k.div_reset, p, &db, (1, 1));
        self.run(&mut enc, &self.k.divmax, p, &db, self.grid_groups());
        self.submit(enc);
    }

    fn extrapolate_velocity(&mut self, layers: usize) {
        self.settle();
        if self.faulted() {
            return;
        }
        let mut enc = self.encoder();
        let mut p = self.params();
        for c in 0..2 {
            p.mode = c as u32;
            let gg = self.grid_groups();
            {
                let b = &self.b;
                let (f, m, t, tm) = if c == 0 {
                    (&b.u, &b.valid_u, &b.u_tmp, &b.valid_u_tmp)
                } else {
                    (&b.v, &b.valid_v, &b.v_tmp, &b.valid_v_tmp)
                };
                let (Some(fwd), Some(back)) = (
                    self.bind(&self.k.extrap_layer, p, &[t, tm, f, m]),
                    self.bind(&self.k.extrap_layer, p, &[f, m, t, tm]),
                ) else {
                    return;
                };
                let items: Vec<_> = (0..layers)
                    .map(|l| {
                        (
                            &self.k.extrap_layer,
                            if l % 2 == 0 { &fwd } else { &back },
                            gg,
                        )
                    })
                    .collect();
                self.record(&mut enc, &items);
            }
            if layers % 2 == 1 {
                self.swap_vel_tmp(c);
                self.swap_valid_tmp(c);
            }
            let b = &self.b;
            let (f, m, spare_f, spare_m) = if c == 0 {
                (&b.u, &b.valid_u, &b.u_tmp, &b.valid_u_tmp)
            } else {
                (&b.v, &b.valid_v, &b.v_tmp, &b.valid_v_tmp)
            };
            self.run(
                &mut enc,
                &self.k.zero_unknown,
                p,
                &[f, m, spare_f, spare_m],
                gg,
            );
        }
        self.submit(enc);
    }

    fn grid_to_particles(&mut self, mode: G2p) {
        self.settle();
        if self.faulted() || !self.has_vel || self.np.get() == 0 {
            return;
        }
        let mut enc = self.encoder();
        let mut p = self.params();
        let b = &self.b;
        let lin = Self::lin_groups(self.np.get());
        match mode {
            G2p::Blend(r) => {
                let use_old = r > 0.0 && self.old_saved;
                p.f0 = r;
                p.u0 = use_old as u32;
                let (uo, vo) = if use_old {
                    (&b.u_old, &b.v_old)
                } else {
                    (&b.u, &b.v)
                };
                self.run(
                    &mut enc,
                    &self.k.g2p_blend,
                    p,
                    &[&b.pos, &b.vel, &b.aff, &b.u, &b.v, uo, vo],
                    lin,
                );
            }
            G2p::Apic => {
                if !self.has_aff {
                    self.ctx.set_fault(
                        "APIC grid-to-particle transfer on particles without affine matrices"
                            .into(),
                    );
                    return;
                }
                self.run(
                    &mut enc,
                    &self.k.g2p_apic,
                    p,
                    &[&b.pos, &b.vel, &b.aff, &b.u, &b.v, &b.u, &b.v],
                    lin,
                );
            }
        }
        self.submit(enc);
    }

    fn advect_particles(&mut self, dt: f32) {
        self.settle();
        if self.faulted() || self.np.get() == 0 {
            return;
        }
        let mut enc = self.encoder();
        let mut p = self.params();
        p.dt = dt;
        p.u0 = self.has_solid as u32;
        let b = &self.b;
        self.run(
            &mut enc,
            &self.k.padvect,
            p,
            &[&b.pos, &b.u, &b.v, &b.solid_phi],
            Self::lin_groups(self.np.get()),
        );
        self.submit(enc);
    }

    fn separate_particles(&mut self, params: &MaintainParams) {
        self.settle();
        if self.faulted() || self.np.get() == 0 || params.separation <= 0.0 {
            return;
        }
        let band = 0;
        let mut enc = self.encoder();
        self.record_sort(&mut enc, band, false);
        let mut p = self.params();
        p.f0 = params.separation * self.grid.dx / (params.per_cell.max(1) as f32).sqrt();
        p.u0 = self.has_solid as u32;
        {
            let b = &self.b;
            self.run(
                &mut enc,
                &self.k.separate,
                p,
                &[&b.pos, &b.start, &b.solid_phi, &b.pos_tmp],
                Self::lin_groups(self.np.get()),
            );
        }
        std::mem::swap(&mut self.b.pos, &mut self.b.pos_tmp);
        self.record_sort(&mut enc, band, false);
        self.submit(enc);
    }

    /// Reseeding on the device (`GpuBackend::record_reseed`, `docs/gpu.md`), its counts
    /// read back at once (8 bytes).
    fn reseed_particles(&mut self, params: &MaintainParams, frame: u64) -> ReseedStats {
        self.settle();
        if !self.record_reseed(params, frame) {
            return ReseedStats::default();
        }
        self.settle();
        self.last_reseed.take().unwrap_or_default()
    }

    /// Reseeding with its counts left on the device: they come back with the measures'
    /// readback ([`Backend::take_reseed_stats`]), so a frame has no readback of its own
    /// for reseeding.
    fn reseed_particles_deferred(
        &mut self,
        params: &MaintainParams,
        frame: u64,
    ) -> Option<ReseedStats> {
        if !self.defer_reseed {
            return Some(self.reseed_particles(params, frame));
        }
        self.settle();
        if !self.record_reseed(params, frame) {
            return Some(ReseedStats::default());
        }
        None
    }

    fn take_reseed_stats(&mut self) -> Option<ReseedStats> {
        self.settle();
        self.last_reseed.take()
    }

    fn particle_count(&self) -> usize {
        self.settle();
        self.np.get()
    }

    fn max_speed(&self) -> f32 {
        self.settle();
        if self.faulted() {
            return 0.0;
        }
        if let Some((epoch, v)) = self.speed_cache.get() {
            if self.fold_speed && epoch == self.epoch.get() {
                return v;
            }
        }
        let mut enc = self.encoder();
        self.record_max_speed(&mut enc);
        self.submit(enc);
        f32::from_bits(self.read_ctl()[CTL_MAXBITS])
    }

    fn max_speed_and_level_set(&mut self, band: usize) -> f32 {
        if !self.fold_speed && !self.defer {
            let v = self.max_speed();
            self.build_level_set(band);
            return v;
        }
        self.build_level_set_with_speed(band, true)
    }

    fn save_frame_start(&mut self) {
        self.settle();
        if self.faulted() {
            return;
        }
        let mut copies = self.saved.take().map(|s| s.copies).unwrap_or_default();
        let state = self.frame_state();
        copies.truncate(state.len());
        for (k, &(buf, _)) in state.iter().enumerate() {
            if k == copies.len() {
                copies.push(buffers::zeroed(
                    &self.ctx.device,
                    "frame_start",
                    buf.size() as usize,
                ));
            } else if copies[k].size() < buf.size() {
                copies[k] = buffers::zeroed(&self.ctx.device, "frame_start", buf.size() as usize);
            }
        }
        let mut enc = self.encoder();
        for (&(buf, bytes), copy) in state.iter().zip(&copies) {
            if bytes > 0 {
                enc.copy_buffer_to_buffer(buf, 0, copy, 0, bytes);
            }
        }
        // the copy changes no state buffer: the values read back so far (the folded max
        // speed) stay current
        let epoch = self.epoch.get();
        self.submit(enc);
        self.epoch.set(epoch);
        self.saved = Some(FrameStart {
            copies,
            np: self.np.get(),
            old_saved: self.old_saved,
            last_iterations: self.last_iterations.get(),
            redist_chunks: self.redist_chunks.get(),
        });
    }

    fn restore_frame_start(&mut self) {
        self.settle();
        if self.faulted() {
            return;
        }
        let Some(saved) = self.saved.take() else {
            return;
        };
        self.np.set(saved.np);
        self.old_saved = saved.old_saved;
        self.last_iterations.set(saved.last_iterations);
        self.redist_chunks.set(saved.redist_chunks);
        self.speed_cache.set(None);
        // the control words (the volume controller's among them) come back from the copy
        self.vc_state.set(None);
        self.area_measured.set(false);
        let mut enc = self.encoder();
        for (&(buf, bytes), copy) in self.frame_state().iter().zip(&saved.copies) {
            if bytes > 0 {
                enc.copy_buffer_to_buffer(copy, 0, buf, 0, bytes);
            }
        }
        self.submit(enc);
        self.saved = Some(saved);
    }

    fn measure(&mut self, mp: &MeasureParams) -> Measures {
        reduce::measure(self, mp)
    }

    fn control_volume(&mut self, vc: &VolumeControl, dt: f64) {
        reduce::control_volume(self, vc, dt)
    }

    fn set_volume_control_state(&mut self, s: VolumeControlState) {
        if self.faulted() {
            return;
        }
        self.flush();
        let words = [
            (s.divergence as f32).to_bits(),
            (s.integral as f32).to_bits(),
        ];
        self.ctx.queue.write_buffer(
            &self.b.ctl,
            buffers::CTL_VC_DIV as u64 * 4,
            bytemuck::cast_slice(&words),
        );
        self.vc_state.set(Some(s));
    }

    fn volume_control_state(&self) -> VolumeControlState {
        if let Some(s) = self.vc_state.get() {
            return s;
        }
        let s = Self::volume_control_in(&self.read_ctl());
        self.vc_state.set(Some(s));
        s
    }

    fn prefers_frame_plan(&self) -> bool {
        true
    }

    fn set_deferred_checks(&mut self, on: bool) {
        self.defer = on;
        self.measured_ctl.replace(None);
        if !on || self.faulted() {
            return;
        }
        let mut enc = self.encoder();
        self.run_ctl(&mut enc, &self.k.checks_reset);
        // clears only the check words: a max speed read back so far stays current
        let epoch = self.epoch.get();
        self.submit(enc);
        self.epoch.set(epoch);
    }

    fn deferred_checks(&mut self) -> Option<crate::backend::DeferredChecks> {
        if !self.defer {
            return None;
        }
        let ctl = match self.measured_ctl.take() {
            Some(c) => c,
            None => self.read_ctl(),
        };
        let w = &ctl[buffers::CTL_FRAME_SPEED..buffers::CTL_FRAME_SPEED + 6];
        let solve = SolveStats {
            iterations: w[2] as usize,
            residual: f32::from_bits(w[3]) as f64,
            converged: w[4] & 1 == 0,
            unknowns: 0,
        };
        if w[2] > 0 {
            self.last_iterations.set(w[2] as usize);
        }
        if w[5] > 0 {
            self.redist_chunks.set(w[5] as usize);
        }
        Some(crate::backend::DeferredChecks {
            max_speed: f32::from_bits(w[0]),
            level_set_converged: w[1] == 0,
            solve,
            budget_exhausted: w[4] & 2 != 0,
        })
    }

    fn fault(&self) -> Option<String> {
        self.ctx.fault()
    }

    fn set_stage(&mut self, stage: Option<usize>) {
        self.stage = stage;
    }

    /// With timestamp queries: the device time per stage since the last call, resolved and
    /// read back with the frame's measures (a readback of its own only if passes were
    /// timed after them).
    fn device_stage_times(&mut self) -> Option<crate::sim::StageTimes> {
        self.settle();
        let t = self.timer.as_ref()?;
        if t.has_unresolved() {
            self.read_many(&[], true);
        }
        Some(t.take())
    }

    fn view_buffers(&self) -> Option<crate::view::render::FieldBuffers<'_>> {
        self.settle();
        Some(crate::view::render::FieldBuffers {
            grid: self.grid,
            particles: self.np.get(),
            phi: &self.b.phi,
            kinds: &self.b.kinds,
            pressure: &self.b.pressure,
            u: &self.b.u,
            v: &self.b.v,
            pos: &self.b.pos,
        })
    }
}
