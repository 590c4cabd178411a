// mg.wgsl — the multigrid V-cycle used as the CG preconditioner (MGPCG; McAdams, Sifakis
// & Teran 2010, "A parallel multigrid Poisson solver for fluids simulation on large
// grids"). Level 0 is the ghost-fluid system itself; level l+1 halves each axis: a coarse
// cell is liquid if any child is, else air if any child is, else solid, and its operator
// is the rediscretised dimensionless 5-point stencil (diag = non-solid neighbours, −1 to
// liquid neighbours; air neighbours are Dirichlet 0). Prolongation P is piecewise
// constant and restriction R = Pᵀ (the sum over the children), which is also the right
// scaling: the dimensionless stencil at spacing 2h is 4× the one at h. With the same damped
// Jacobi sweeps before and after (ω = 2/3, zero initial guess), the V-cycle is symmetric.
//
// P.nx, P.ny: this level (for restrict/coarsen: the coarse level); P.u0, P.u1: the fine
// level's dims (restrict, coarsen, prolong); P.f0 = ω.

@group(0) @binding(2) var<storage, read> SYSF: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> BF: array<f32>;
@group(0) @binding(4) var<storage, read> XIN: array<f32>;
@group(0) @binding(5) var<storage, read_write> XOUT: array<f32>;
@group(0) @binding(6) var<storage, read> KF: array<u32>;
@group(0) @binding(7) var<storage, read_write> KC: array<u32>;
@group(0) @binding(8) var<storage, read_write> SYSC: array<vec4<f32>>;

fn ax_f(k: u32, nx: u32, n: u32) -> f32 {
    // (A x)_k on a level of width nx and n cells, x = XIN, A = SYSF
    let i = k % nx;
    let s = SYSF[k];
    var out = s.x * XIN[k];
    if (i + 1u < nx) { out += s.y * XIN[k + 1u]; }
    if (i > 0u) { out += SYSF[k - 1u].y * XIN[k - 1u]; }
    if (k + nx < n) { out += s.z * XIN[k + nx]; }
    if (k >= nx) { out += SYSF[k - nx].z * XIN[k - nx]; }
    return out;
}

// Coarse kinds from the fine kinds (children clipped to the fine grid).
@compute @workgroup_size(8, 8)
fn coarsen(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    var liquid = false;
    var air = false;
    for (var b = 0u; b < 2u; b++) {
        for (var a = 0u; a < 2u; a++) {
            let fi = 2u * id.x + a;
            let fj = 2u * id.y + b;
            if (fi < P.u0 && fj < P.u1) {
                let k = KF[fj * P.u0 + fi];
                if (k == LIQUID) { liquid = true; }
                if (k == AIR) { air = true; }
            }
        }
    }
    var kind = SOLID;
    if (liquid) { kind = LIQUID; } else if (air) { kind = AIR; }
    KC[id.y * P.nx + id.x] = kind;
}

fn kc(i: i32, j: i32) -> u32 {
    if (i < 0 || j < 0 || i >= i32(P.nx) || j >= i32(P.ny)) { return SOLID; }
    return KC[u32(j) * P.nx + u32(i)];
}

// The coarse operator from the coarse kinds (run after `coarsen`).
@compute @workgroup_size(8, 8)
fn coarse_operator(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    let i = i32(id.x);
    let j = i32(id.y);
    let k = id.y * P.nx + id.x;
    if (kc(i, j) != LIQUID) { SYSC[k] = vec4<f32>(0.0); return; }
    var d = 0.0;
    let nb = array<vec2<i32>, 4>(vec2<i32>(-1, 0), vec2<i32>(1, 0), vec2<i32>(0, -1), vec2<i32>(0, 1));
    for (var q = 0; q < 4; q++) {
        if (kc(i + nb[q].x, j + nb[q].y) != SOLID) { d += 1.0; }
    }
    let ax = select(0.0, -1.0, kc(i + 1, j) == LIQUID);
    let ay = select(0.0, -1.0, kc(i, j + 1) == LIQUID);
    SYSC[k] = vec4<f32>(d, ax, ay, 0.0);
}

// First sweep from a zero guess: XOUT = ω b / diag.
@compute @workgroup_size(8, 8)
fn jacobi_first(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    let k = id.y * P.nx + id.x;
    let d = SYSF[k].x;
    XOUT[k] = select(0.0, P.f0 * BF[k] / d, d > 0.0);
}

// Damped Jacobi: XOUT = XIN + ω (b − A XIN) / diag.
@compute @workgroup_size(8, 8)
fn jacobi_sweep(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    let k = id.y * P.nx + id.x;
    let d = SYSF[k].x;
    if (d > 0.0) {
        XOUT[k] = XIN[k] + P.f0 * (BF[k] - ax_f(k, P.nx, P.nx * P.ny)) / d;
    } else {
        XOUT[k] = 0.0;
    }
}

// The input x of a fused sweep at `m`, recomputed where a stencil needs it instead of
// stored by a dispatch of its own:
// - P.mode 0: the first sweep from a zero guess (jacobi_first's ω b / diag), so the fused
//   sweep is the second pre-smoothing sweep;
// - P.mode 1: the fine x after the prolongation `x += P x_coarse` (piecewise constant):
//   XIN plus the parent's coarse x (width P.u0) on active cells, so the fused sweep is the
//   first post-smoothing sweep. No kinds are needed then, so the coarse x is bound in KF's
//   slot and read as f32 bits: the family already uses the 8 storage bindings per stage
//   of wgpu's default limits.
fn x_fused(m: u32) -> f32 {
    let d = SYSF[m].x;
    if (P.mode == 0u) {
        return select(0.0, P.f0 * BF[m] / d, d > 0.0);
    }
    if (d > 0.0) {
        let i = m % P.nx;
        let j = m / P.nx;
        return XIN[m] + bitcast<f32>(KF[(j / 2u) * P.u0 + i / 2u]);
    }
    return XIN[m];
}

// (A x)_k with x = x_fused, in ax_f's order.
fn ax_fused(k: u32, nx: u32, n: u32) -> f32 {
    let i = k % nx;
    let s = SYSF[k];
    var out = s.x * x_fused(k);
    if (i + 1u < nx) { out += s.y * x_fused(k + 1u); }
    if (i > 0u) { out += SYSF[k - 1u].y * x_fused(k - 1u); }
    if (k + nx < n) { out += s.z * x_fused(k + nx); }
    if (k >= nx) { out += SYSF[k - nx].z * x_fused(k - nx); }
    return out;
}

// A damped Jacobi sweep whose input is x_fused: the two pre-smoothing sweeps from zero
// (P.mode 0) or the prolongation and the first post-smoothing sweep (P.mode 1) in one
// dispatch, the same operations in the same order as the separate kernels. XOUT = the
// sweep (in mode 1 the fine x itself is left as it was; the next sweep overwrites it).
@compute @workgroup_size(8, 8)
fn jacobi_fused(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    let k = id.y * P.nx + id.x;
    let d = SYSF[k].x;
    if (d > 0.0) {
        XOUT[k] = x_fused(k) + P.f0 * (BF[k] - ax_fused(k, P.nx, P.nx * P.ny)) / d;
    } else {
        XOUT[k] = 0.0;
    }
}

// Coarse rhs = Σ over the children of the fine residual b − A x (XOUT = coarse b).
// P.nx, P.ny = coarse dims; P.u0, P.u1 = fine dims; SYSF, BF, XIN on the fine level.
@compute @workgroup_size(8, 8)
fn restrict_residual(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    var s = 0.0;
    let n = P.u0 * P.u1;
    for (var b = 0u; b < 2u; b++) {
        for (var a = 0u; a < 2u; a++) {
            let fi = 2u * id.x + a;
            let fj = 2u * id.y + b;
            if (fi < P.u0 && fj < P.u1) {
                let k = fj * P.u0 + fi;
                if (SYSF[k].x > 0.0) {
                    s += BF[k] - ax_f(k, P.u0, n);
                }
            }
        }
    }
    XOUT[id.y * P.nx + id.x] = s;
}

// The coarsest level in one dispatch of one workgroup: P.u2 damped Jacobi sweeps from a
// zero guess in workgroup memory (≤ COARSE_MAX cells), the result into XOUT. The same
// arithmetic as the jacobi_first / jacobi_sweep sequence.
const COARSE_MAX: u32 = 1024u;
var<workgroup> xa: array<f32, 1024>;
var<workgroup> xb: array<f32, 1024>;

@compute @workgroup_size(256)
fn coarse_solve(@builtin(local_invocation_index) t: u32) {
    let n = P.nx * P.ny;
    for (var k = t; k < n; k += 256u) {
        let d = SYSF[k].x;
        xa[k] = select(0.0, P.f0 * BF[k] / d, d > 0.0);
    }
    workgroupBarrier();
    for (var s = 1u; s < P.u2; s++) {
        for (var k = t; k < n; k += 256u) {
            let sy = SYSF[k];
            if (sy.x > 0.0) {
                let i = k % P.nx;
                var ax = sy.x * xa[k];
                if (i + 1u < P.nx) { ax += sy.y * xa[k + 1u]; }
                if (i > 0u) { ax += SYSF[k - 1u].y * xa[k - 1u]; }
                if (k + P.nx < n) { ax += sy.z * xa[k + P.nx]; }
                if (k >= P.nx) { ax += SYSF[k - P.nx].z * xa[k - P.nx]; }
                xb[k] = xa[k] + P.f0 * (BF[k] - ax) / sy.x;
            } else {
                xb[k] = 0.0;
            }
        }
        workgroupBarrier();
        for (var k = t; k < n; k += 256u) { xa[k] = xb[k]; }
        workgroupBarrier();
    }
    for (var k = t; k < n; k += 256u) { XOUT[k] = xa[k]; }
}
