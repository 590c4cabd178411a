// common.wgsl — shared by concatenation in front of every stage file.
//
// Indexing follows src/grid.rs: cell (i, j) at ((i+½)dx, (j+½)dx), u face (i, j) at
// (i·dx, (j+½)dx) in a (nx+1)×ny array, v face (i, j) at ((i+½)dx, j·dx) in nx×(ny+1);
// flat index j·w + i. Samplers mirror src/cpu/interp.rs operation for operation, in f32.

struct Params {
    nx: u32, ny: u32, n: u32, mode: u32,
    dx: f32, inv_dx: f32, dt: f32, f0: f32,
    f1: f32, f2: f32, f3: f32, f4: f32,
    u0: u32, u1: u32, u2: u32, u3: u32,
    u4: u32, u5: u32, u6: u32, u7: u32,
}

// The stage files read the params as `P.field`. `kernels::source` rewrites every `P.` to
// `PB.p[PB.sel.x].`: element 0 of a two-element array, chosen by an index that is itself in
// the uniform (always 0). The values are then loaded at a run-time offset, which lavapipe
// cannot inline: it compiles and keeps one shader variant per distinct set of the uniform
// values a kernel branches on, so a direct `var<uniform> P` grew the process by megabytes
// per frame (docs/gpu.md, "Memory on lavapipe"). Hardware drivers pay one more load.
struct ParamsBlock {
    p: array<Params, 2>,
    sel: vec4<u32>,
}
@group(0) @binding(0) var<uniform> PB: ParamsBlock;
// control words: regions and small reductions (see CTL_* below)
@group(0) @binding(1) var<storage, read_write> CTL: array<atomic<u32>>;

const AIR: u32 = 0u;
const LIQUID: u32 = 1u;
const SOLID: u32 = 2u;

const UNKNOWN: u32 = 0u;
const VALID: u32 = 1u;
const FIXED: u32 = 2u;

// ctl buffer (u32 words): regions as (i0, i1, j0, j1), cells [i0, i1) x [j0, j1)
const CTL_BBOX: u32 = 0u;     // particle-cell bounding box accumulator (atomics)
const CTL_ACTIVE: u32 = 4u;   // active region of this step
const CTL_PREV: u32 = 8u;     // previous active region (reset by build_level_set)
const CTL_LIQACC: u32 = 12u;  // liquid bounding box accumulator (atomics)
const CTL_LIQ: u32 = 16u;     // liquid region (empty = 0,0,0,0)
const CTL_PRES: u32 = 20u;    // region the last pressure solve wrote
const CTL_MAXBITS: u32 = 24u; // f32 bits of a max-abs reduction (atomicMax on u32)
// 25: post-projection max divergence bits; 26: redistancing 'a value changed' flag
const CTL_CHANGED: u32 = 26u;
// 27: coincident-particle count; 28: redistancing chunks opened in this build
const CTL_RD_CHUNKS: u32 = 28u;
// 29, 30: particles reseeding removed / added (reseed.wgsl, reseed_add.wgsl)
const CTL_RS_REMOVED: u32 = 29u;
const CTL_RS_ADDED: u32 = 30u;
// 31: the particle count (the host's, or the one a reseeding left on the device before the
// host has read it: kernels that may run then take min(P.n, it), P.n an upper bound)
const CTL_NP: u32 = 31u;
// 32–37: a frame's deferred checks (the frame plan, `Backend::set_deferred_checks`): the
// largest max speed its substeps started with (f32 bits), 'a level set stopped short of
// its fixed point', the most CG iterations, the largest relative residual (f32 bits), the
// CG flags (1: a solve did not converge, 2: one ran out of its recorded budget), the most
// redistancing chunks one build opened
const CTL_FRAME_SPEED: u32 = 32u;
const CTL_LS_OPEN: u32 = 33u;
const CTL_CG_ITER: u32 = 34u;
const CTL_CG_RES: u32 = 35u;
const CTL_CG_FLAGS: u32 = 36u;
const CTL_RD_MAX: u32 = 37u;
// 38, 39: the volume controller's state (f32 bits; src/volume_control.rs): the uniform
// divergence target of the next pressure solves (1/s) and the error's integral (s),
// written by measure.wgsl's control_volume, read by assemble.wgsl
const CTL_VC_DIV: u32 = 38u;
const CTL_VC_INT: u32 = 39u;
const CTL_WORDS: u32 = 40u;

const BIG: u32 = 0xffffffffu;

fn cidx(i: u32, j: u32) -> u32 { return j * P.nx + i; }
fn uidx(i: u32, j: u32) -> u32 { return j * (P.nx + 1u) + i; }
fn vidx(i: u32, j: u32) -> u32 { return j * P.nx + i; }

fn in_region(r: vec4<u32>, i: u32, j: u32) -> bool {
    return i >= r.x && i < r.y && j >= r.z && j < r.w;
}

// Face window (ia, ib, ja, jb) of a cell region for component c (0 = u, 1 = v),
// as src/cpu/mod.rs u_window / v_window.
fn face_window(c: u32, r: vec4<u32>) -> vec4<u32> {
    if (c == 0u) {
        return vec4<u32>(r.x, min(r.y + 1u, P.nx + 1u), r.z, r.w);
    }
    return vec4<u32>(r.x, r.y, r.z, min(r.w + 1u, P.ny + 1u));
}

fn face_w(c: u32) -> u32 { return select(P.nx, P.nx + 1u, c == 0u); }
fn face_h(c: u32) -> u32 { return select(P.ny + 1u, P.ny, c == 0u); }
// staggering offsets (cells) of component c
fn face_ox(c: u32) -> f32 { return select(0.5, 0.0, c == 0u); }
fn face_oy(c: u32) -> f32 { return select(0.0, 0.5, c == 0u); }

// Linear thread index of a 1D kernel dispatched as a 2D grid of 64-wide workgroups.
fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.y * nwg.x * 64u + gid.x;
}

// Lower stencil index and fraction along one axis of n samples (interp.rs `axis`).
struct Axis { i0: u32, f: f32 }
fn axis(g: f32, n: u32) -> Axis {
    if (n < 2u) { return Axis(0u, 0.0); }
    let gc = clamp(g, 0.0, f32(n - 1u));
    let i0 = min(u32(floor(gc)), n - 2u);
    return Axis(i0, gc - f32(i0));
}

// Bilinear stencil of a w×h field with offsets (ox, oy) at (x, y) metres.
struct St4 { k: vec4<u32>, w: vec4<f32>, f: vec2<f32> }
fn bilinear(w: u32, h: u32, ox: f32, oy: f32, x: f32, y: f32) -> St4 {
    let ax = axis(x * P.inv_dx - ox, w);
    let ay = axis(y * P.inv_dx - oy, h);
    let i1 = min(ax.i0 + 1u, w - 1u);
    let j1 = min(ay.i0 + 1u, h - 1u);
    let fx = ax.f;
    let fy = ay.f;
    var s: St4;
    s.k = vec4<u32>(ay.i0 * w + ax.i0, ay.i0 * w + i1, j1 * w + ax.i0, j1 * w + i1);
    s.w = vec4<f32>((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
    s.f = vec2<f32>(fx, fy);
    return s;
}

// Catmull-Rom weights for fraction t (samples -1, 0, 1, 2).
fn catmull_rom(t: f32) -> vec4<f32> {
    let t2 = t * t;
    let t3 = t2 * t;
    return vec4<f32>(
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2));
}

// The cell holding (x, y), clamped to the grid (bins.rs `cell_of`).
fn cell_of(x: f32, y: f32) -> vec2<u32> {
    let i = min(u32(max(x * P.inv_dx, 0.0)), P.nx - 1u);
    let j = min(u32(max(y * P.inv_dx, 0.0)), P.ny - 1u);
    return vec2<u32>(i, j);
}

// A reproducible number in [0, 1) from a position's bits (particles.rs `hash01`).
fn hash01(x: f32, y: f32) -> f32 {
    var h = (bitcast<u32>(x) * 0x9E3779B1u) ^ (bitcast<u32>(y) * 0x85EBCA77u);
    h = h ^ (h >> 15u);
    h = h * 0xC2B2AE3Du;
    h = h ^ (h >> 13u);
    return f32(h >> 8u) / 16777216.0;
}

// The live particle count: P.n, or less when P.n is an upper bound (CTL_NP).
fn live_n() -> u32 {
    return min(P.n, atomicLoad(&CTL[CTL_NP]));
}

fn region(o: u32) -> vec4<u32> {
    return vec4<u32>(atomicLoad(&CTL[o]), atomicLoad(&CTL[o + 1u]),
                     atomicLoad(&CTL[o + 2u]), atomicLoad(&CTL[o + 3u]));
}

// atomicMax on the bits of a non-negative f32 (the order of non-negative floats is the
// order of their bit patterns), so max reductions are exact and order independent.
fn max_bits(o: u32, v: f32) {
    atomicMax(&CTL[o], bitcast<u32>(abs(v)));
}
