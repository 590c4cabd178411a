//! Device buffers mirroring [`State`], and the host ↔ device moves.
//!
//! Layout: cell fields `nx·ny` (f32, kinds as u32), face fields as in `grid.rs`, particles
//! as struct-of-arrays of vectors (`pos: vec2`, `vel: vec2`, `aff: vec4` = APIC's
//! `[cux, cuy, cvx, cvy]`). Every stencil stage has a destination twin (`*_tmp`) so nothing
//! is updated in place while its neighbours are read.

use crate::cpu::transfer::{FIXED, UNKNOWN};
use crate::grid::{CellKind, Field2, GridSize};
use crate::state::State;
use wgpu::util::DeviceExt;

/// Words of the control buffer (`CTL_WORDS` in common.wgsl).
pub const CTL_WORDS: usize = 40;
/// Index of the active region in the control words.
pub const CTL_ACTIVE: usize = 4;
/// Index of the previous active region.
pub const CTL_PREV: usize = 8;
/// Index of the liquid region.
pub const CTL_LIQ: usize = 16;
/// Index of the max-|value| reduction (f32 bits).
pub const CTL_MAXBITS: usize = 24;
/// Index of the redistancing 'a value changed' flag.
pub const CTL_CHANGED: usize = 26;
/// Index of the count of redistancing chunks the gates opened in the last build.
pub const CTL_RD_CHUNKS: usize = 28;
/// Index of the particles the last reseeding removed (the next word: added).
pub const CTL_RS_REMOVED: usize = 29;
/// Index of the particle count as the device holds it (`live_n` in common.wgsl).
pub const CTL_NP: usize = 31;
/// First of the frame's deferred-check words (common.wgsl, `CTL_FRAME_SPEED` ..
/// `CTL_RD_MAX`): frame max speed bits, level set open, CG iterations, CG residual bits,
/// CG flags, most redistancing chunks.
pub const CTL_FRAME_SPEED: usize = 32;
/// The volume controller's divergence target and integral (f32 bits; common.wgsl
/// `CTL_VC_DIV`, `CTL_VC_INT`).
pub const CTL_VC_DIV: usize = 38;
/// See [`CTL_VC_DIV`].
pub const CTL_VC_INT: usize = 39;

/// All device state of a run.
#[allow(missing_docs)]
pub struct Buffers {
    pub ctl: wgpu::Buffer,
    // cells
    pub phi: wgpu::Buffer,
    pub kinds: wgpu::Buffer,
    pub solid: wgpu::Buffer,
    pub solid_phi: wgpu::Buffer,
    pub pressure: wgpu::Buffer,
    pub div_target: wgpu::Buffer,
    pub sys: wgpu::Buffer,
    pub d0: wgpu::Buffer,
    pub d1: wgpu::Buffer,
    pub flags: wgpu::Buffer,
    pub count: wgpu::Buffer,
    pub start: wgpu::Buffer,
    pub cg_x: wgpu::Buffer,
    pub cg_r: wgpu::Buffer,
    pub cg_s: wgpu::Buffer,
    pub cg_t: wgpu::Buffer,
    pub part: wgpu::Buffer,
    pub scal: wgpu::Buffer,
    // faces
    pub u: wgpu::Buffer,
    pub v: wgpu::Buffer,
    pub u_tmp: wgpu::Buffer,
    pub v_tmp: wgpu::Buffer,
    pub u_old: wgpu::Buffer,
    pub v_old: wgpu::Buffer,
    pub valid_u: wgpu::Buffer,
    pub valid_v: wgpu::Buffer,
    pub valid_u_tmp: wgpu::Buffer,
    pub valid_v_tmp: wgpu::Buffer,
    pub base_u: wgpu::Buffer,
    pub base_v: wgpu::Buffer,
    // particles
    pub pos: wgpu::Buffer,
    pub pos_tmp: wgpu::Buffer,
    pub vel: wgpu::Buffer,
    pub vel_tmp: wgpu::Buffer,
    pub aff: wgpu::Buffer,
    pub aff_tmp: wgpu::Buffer,
    pub pcell: wgpu::Buffer,
    pub order: wgpu::Buffer,
    /// Reseeding's scratch (grown on demand): per-particle keep flags, per-cell sparse
    /// counts, the sparse cells' wants, the prefix sums' block totals.
    pub rs_keep: wgpu::Buffer,
    pub rs_celln: wgpu::Buffer,
    pub rs_want: wgpu::Buffer,
    pub rs_sums: wgpu::Buffer,
    /// Indirect arguments of the re-sort after a reseeding (3 × 16 bytes, zero workgroups
    /// when it changed nothing).
    pub rs_args: wgpu::Buffer,
    /// Indirect dispatch arguments of the redistancing sweeps (3 × u32 workgroups).
    pub rd_args: wgpu::Buffer,
    /// The measures' outputs (4 vec4) and partials.
    pub meas: wgpu::Buffer,
    /// Partial-sum slots of the 256-wide reductions.
    pub partials: u32,
}

fn usage() -> wgpu::BufferUsages {
    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST
}

/// A buffer holding `data` (at least 16 bytes, so an empty array can still be bound).
pub fn init<T: bytemuck::Pod>(device: &wgpu::Device, label: &str, data: &[T]) -> wgpu::Buffer {
    let mut bytes = bytemuck::cast_slice::<T, u8>(data).to_vec();
    if bytes.len() < 16 {
        bytes.resize(16, 0);
    }
    bytes.resize(bytes.len().div_ceil(4) * 4, 0);
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: &bytes,
        usage: usage(),
    })
}

/// A zeroed buffer of `bytes` (at least 16).
pub fn zeroed(device: &wgpu::Device, label: &str, bytes: usize) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).div_ceil(4) as u64 * 4,
        usage: usage(),
        mapped_at_creation: false,
    })
}

/// The static face masks (`FIXED` on box walls and faces touching solid cells, else
/// `UNKNOWN`), as `CpuBackend::prepare_static`.
pub fn base_masks(g: &GridSize, solid: &Field2<bool>) -> (Vec<u32>, Vec<u32>) {
    let s = |i: usize, j: usize| solid.at(i, j);
    let mut bu = vec![UNKNOWN as u32; (g.nx + 1) * g.ny];
    for j in 0..g.ny {
        for i in 0..=g.nx {
            if i == 0 || i == g.nx || s(i - 1, j) || s(i, j) {
                bu[g.uidx(i, j)] = FIXED as u32;
            }
        }
    }
    let mut bv = vec![UNKNOWN as u32; g.nx * (g.ny + 1)];
    for j in 0..=g.ny {
        for i in 0..g.nx {
            if j == 0 || j == g.ny || s(i, j - 1) || s(i, j) {
                bv[g.vidx(i, j)] = FIXED as u32;
            }
        }
    }
    (bu, bv)
}

/// Number of 256-wide workgroups (as dispatched, folded into 2D) for `n` elements.
pub fn groups256(n: usize) -> (u32, u32) {
    fold(n.div_ceil(256).max(1) as u32)
}

/// Folds a 1D workgroup count into (x, y) within 65535 per axis.
pub fn fold(groups: u32) -> (u32, u32) {
    let x = groups.clamp(1, 65535);
    (x, groups.div_ceil(x).max(1))
}

impl Buffers {
    /// Allocates and fills every buffer from `st`. `solid_phi` is the scene solids' signed
    /// distance (static, computed on the host at upload).
    pub fn new(device: &wgpu::Device, st: &State, solid_phi: &[f32]) -> Buffers {
        let g = st.grid;
        let nc = g.cells();
        let nu = (g.nx + 1) * g.ny;
        let nv = g.nx * (g.ny + 1);
        let np = st.particles.len();
        let p = &st.particles;
        let kinds: Vec<u32> = st.kinds.data.iter().map(|&k| k as u32).collect();
        let solid: Vec<u32> = st.solid.data.iter().map(|&s| s as u32).collect();
        let (bu, bv) = base_masks(&g, &st.solid);
        let pos: Vec<f32> = (0..np).flat_map(|k| [p.x[k], p.y[k]]).collect();
        let vel: Vec<f32> = if p.has_velocity() {
            (0..np).flat_map(|k| [p.vx[k], p.vy[k]]).collect()
        } else {
            vec![]
        };
        let aff: Vec<f32> = if p.has_affine() {
            (0..np)
                .flat_map(|k| [p.c[0][k], p.c[1][k], p.c[2][k], p.c[3][k]])
                .collect()
        } else {
            vec![]
        };
        // control words: active = previous = the whole grid (as CpuBackend::upload)
        let mut ctl = vec![0u32; CTL_WORDS];
        let full = [0, g.nx as u32, 0, g.ny as u32];
        ctl[CTL_ACTIVE..CTL_ACTIVE + 4].copy_from_slice(&full);
        ctl[CTL_PREV..CTL_PREV + 4].copy_from_slice(&full);
        ctl[CTL_NP] = np as u32;
        let (gx, gy) = groups256(nc);
        let partials = gx * gy;
        let f = 4usize;
        Buffers {
            ctl: init(device, "ctl", &ctl),
            phi: init(device, "phi", &st.phi.data),
            kinds: init(device, "kinds", &kinds),
            solid: init(device, "solid", &solid),
            solid_phi: init(device, "solid_phi", solid_phi),
            pressure: init(device, "pressure", &st.pressure.data),
            div_target: zeroed(device, "div_target", nc * f),
            sys: zeroed(device, "sys", nc * 16),
            d0: zeroed(device, "d0", nc * f),
            d1: zeroed(device, "d1", nc * f),
            flags: zeroed(device, "flags", nc * f),
            count: zeroed(device, "count", nc * f),
            start: zeroed(device, "start", (nc + 1) * f),
            cg_x: zeroed(device, "cg_x", nc * f),
            cg_r: zeroed(device, "cg_r", nc * f),
            cg_s: zeroed(device, "cg_s", nc * f),
            cg_t: zeroed(device, "cg_t", nc * f),
            part: zeroed(device, "partials", partials as usize * 16),
            scal: zeroed(device, "scalars", 16 * f),
            u: init(device, "u", &st.vel.u.data),
            v: init(device, "v", &st.vel.v.data),
            u_tmp: init(device, "u_tmp", &st.vel.u.data),
            v_tmp: init(device, "v_tmp", &st.vel.v.data),
            u_old: zeroed(device, "u_old", nu * f),
            v_old: zeroed(device, "v_old", nv * f),
            valid_u: init(device, "valid_u", &bu),
            valid_v: init(device, "valid_v", &bv),
            valid_u_tmp: init(device, "valid_u_tmp", &bu),
            valid_v_tmp: init(device, "valid_v_tmp", &bv),
            base_u: init(device, "base_u", &bu),
            base_v: init(device, "base_v", &bv),
            pos: init(device, "pos", &pos),
            pos_tmp: zeroed(device, "pos_tmp", pos.len() * f),
            vel: init(device, "vel", &vel),
            vel_tmp: zeroed(device, "vel_tmp", vel.len() * f),
            aff: init(device, "aff", &aff),
            aff_tmp: zeroed(device, "aff_tmp", aff.len() * f),
            pcell: zeroed(device, "pcell", np * f),
            order: zeroed(device, "order", np * f),
            rs_keep: zeroed(device, "reseed_keep", np * f),
            rs_celln: zeroed(device, "reseed_celln", nc * f),
            rs_want: zeroed(device, "reseed_want", 2 * nc * f),
            rs_sums: zeroed(device, "reseed_sums", (2 * nc).max(np).div_ceil(4096) * f),
            rs_args: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("rs_args"),
                size: 48,
                usage: usage() | wgpu::BufferUsages::INDIRECT,
                mapped_at_creation: false,
            }),
            rd_args: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("rd_args"),
                size: 16,
                usage: usage() | wgpu::BufferUsages::INDIRECT,
                mapped_at_creation: false,
            }),
            meas: {
                let cells = ((g.nx + 1).div_ceil(8) * (g.ny + 1).div_ceil(8)) as u32;
                let (px, py) = groups256(np);
                zeroed(
                    device,
                    "measures",
                    (4 + 2 * cells.max(px * py) as usize) * 16,
                )
            },
            partials,
        }
    }
}

/// Cell kinds from their u32 codes.
pub fn kind_of(code: u32) -> CellKind {
    match code {
        1 => CellKind::Liquid,
        2 => CellKind::Solid,
        _ => CellKind::Air,
    }
}
