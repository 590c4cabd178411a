// cg.wgsl — Jacobi-preconditioned conjugate gradients on the device (Saad, *Iterative
// Methods for Sparse Linear Systems* §9.2, Algorithm 9.1 with M = diag A). Dot products
// and max norms are workgroup tree reductions into PART, finished by a one-workgroup
// kernel that also computes α and β on the device, so an iteration needs no CPU round
// trip. The stopping test is the CPU's: max|r| ≤ tol·max|b| (cpu/pressure.rs).
//
// SCAL (f32): 0 ρ=r·z, 1 s·t, 2 α, 3 β, 4 max|b|, 5 max|r|, 6 state (0 running,
// 1 converged, 2 stopped: breakdown or iteration cap), 7 iterations, 8 unknowns,
// 9 zero-solution flag. P.f0 = tolerance, P.u1 = partial groups, P.u2 = max iterations.

@group(0) @binding(2) var<storage, read> SYS: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> X: array<f32>;
@group(0) @binding(4) var<storage, read_write> R: array<f32>;
@group(0) @binding(5) var<storage, read_write> S: array<f32>;
@group(0) @binding(6) var<storage, read_write> T: array<f32>;
@group(0) @binding(7) var<storage, read_write> PART: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> SCAL: array<f32>;

var<workgroup> red: array<vec4<f32>, 256>;

fn cell_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 { return gid.y * nwg.x * 256u + gid.x; }
fn group_id(wid: vec3<u32>, nwg: vec3<u32>) -> u32 { return wid.y * nwg.x + wid.x; }

// Tree reduction of red[]: .x, .w summed, .y, .z maxed; thread 0 writes PART[g].
fn reduce_to_part(t: u32, g: u32) {
    workgroupBarrier();
    for (var off = 128u; off > 0u; off = off >> 1u) {
        if (t < off) {
            let a = red[t];
            let b = red[t + off];
            red[t] = vec4<f32>(a.x + b.x, max(a.y, b.y), max(a.z, b.z), a.w + b.w);
        }
        workgroupBarrier();
    }
    if (t == 0u) { PART[g] = red[0]; }
}

// One workgroup: reduce PART[0..P.u1] into red[0].
fn reduce_parts(t: u32) {
    var acc = vec4<f32>(0.0);
    for (var g = t; g < P.u1; g += 256u) {
        let b = PART[g];
        acc = vec4<f32>(acc.x + b.x, max(acc.y, b.y), max(acc.z, b.z), acc.w + b.w);
    }
    red[t] = acc;
    workgroupBarrier();
    for (var off = 128u; off > 0u; off = off >> 1u) {
        if (t < off) {
            let a = red[t];
            let b = red[t + off];
            red[t] = vec4<f32>(a.x + b.x, max(a.y, b.y), max(a.z, b.z), a.w + b.w);
        }
        workgroupBarrier();
    }
}

fn apply_a(k: u32) -> f32 {
    let n = P.nx * P.ny;
    let i = k % P.nx;
    let s = SYS[k];
    var out = s.x * S[k];
    if (i + 1u < P.nx) { out += s.y * S[k + 1u]; }
    if (i > 0u) { out += SYS[k - 1u].y * S[k - 1u]; }
    if (k + P.nx < n) { out += s.z * S[k + P.nx]; }
    if (k >= P.nx) { out += SYS[k - P.nx].z * S[k - P.nx]; }
    return out;
}

fn inv_diag(k: u32) -> f32 {
    let d = SYS[k].x;
    return select(0.0, 1.0 / d, d > 0.0);
}

// X = warm start (T = the stored pressure) on liquid entries, 0 elsewhere.
@compute @workgroup_size(256)
fn warm(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = cell_id(gid, nwg);
    if (k >= P.nx * P.ny) { return; }
    X[k] = select(0.0, T[k], SYS[k].x > 0.0);
}

// R = b − A X, S = M⁻¹R; partials (r·z, max|r|, max|b|, unknowns). Uses S as scratch for X.
@compute @workgroup_size(256)
fn residual(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
            @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = cell_id(gid, nwg);
    var v = vec4<f32>(0.0);
    if (k < P.nx * P.ny) {
        let sy = SYS[k];
        var r = 0.0;
        if (sy.x > 0.0) {
            r = sy.w - apply_a_x(k);
        }
        R[k] = r;
        let z = r * inv_diag(k);
        v = vec4<f32>(r * z, abs(r), abs(sy.w), select(0.0, 1.0, sy.x > 0.0));
    }
    red[lid.x] = v;
    reduce_to_part(lid.x, group_id(wid, nwg));
}

fn apply_a_x(k: u32) -> f32 {
    let n = P.nx * P.ny;
    let i = k % P.nx;
    let s = SYS[k];
    var out = s.x * X[k];
    if (i + 1u < P.nx) { out += s.y * X[k + 1u]; }
    if (i > 0u) { out += SYS[k - 1u].y * X[k - 1u]; }
    if (k + P.nx < n) { out += s.z * X[k + P.nx]; }
    if (k >= P.nx) { out += SYS[k - P.nx].z * X[k - P.nx]; }
    return out;
}

// S = M⁻¹ R (first search direction).
@compute @workgroup_size(256)
fn first_dir(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = cell_id(gid, nwg);
    if (k >= P.nx * P.ny) { return; }
    S[k] = R[k] * inv_diag(k);
}

@compute @workgroup_size(256)
fn finish0(@builtin(local_invocation_id) lid: vec3<u32>) {
    reduce_parts(lid.x);
    if (lid.x == 0u) {
        let a = red[0];
        SCAL[0] = a.x;
        SCAL[4] = a.z;
        SCAL[5] = a.y;
        SCAL[7] = 0.0;
        SCAL[8] = a.w;
        SCAL[9] = 0.0;
        SCAL[6] = 0.0;
        if (a.w == 0.0 || a.z == 0.0) {
            SCAL[6] = 1.0;
            SCAL[9] = 1.0;
            SCAL[5] = 0.0;
        } else if (a.y <= P.f0 * a.z) {
            SCAL[6] = 1.0;
        }
    }
}

// T = A S; partials of s·t.
@compute @workgroup_size(256)
fn matvec(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
          @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    if (SCAL[6] != 0.0) { return; }
    let k = cell_id(gid, nwg);
    var v = vec4<f32>(0.0);
    if (k < P.nx * P.ny) {
        let t = apply_a(k);
        T[k] = t;
        v.x = S[k] * t;
    }
    red[lid.x] = v;
    reduce_to_part(lid.x, group_id(wid, nwg));
}

@compute @workgroup_size(256)
fn finish_alpha(@builtin(local_invocation_id) lid: vec3<u32>) {
    if (SCAL[6] != 0.0) { return; }
    reduce_parts(lid.x);
    if (lid.x == 0u) {
        let st = red[0].x;
        SCAL[1] = st;
        SCAL[7] = SCAL[7] + 1.0;
        if (st <= 0.0) {
            SCAL[6] = 2.0;
            SCAL[2] = 0.0;
        } else {
            SCAL[2] = SCAL[0] / st;
        }
    }
}

// X += αS, R −= αT; partials of (r·z, max|r|).
@compute @workgroup_size(256)
fn update(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
          @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    if (SCAL[6] != 0.0) { return; }
    let k = cell_id(gid, nwg);
    var v = vec4<f32>(0.0);
    if (k < P.nx * P.ny) {
        let alpha = SCAL[2];
        X[k] = X[k] + alpha * S[k];
        let r = R[k] - alpha * T[k];
        R[k] = r;
        v = vec4<f32>(r * r * inv_diag(k), abs(r), 0.0, 0.0);
    }
    red[lid.x] = v;
    reduce_to_part(lid.x, group_id(wid, nwg));
}

@compute @workgroup_size(256)
fn finish_beta(@builtin(local_invocation_id) lid: vec3<u32>) {
    if (SCAL[6] != 0.0) { return; }
    reduce_parts(lid.x);
    if (lid.x == 0u) {
        let a = red[0];
        SCAL[5] = a.y;
        if (a.y <= P.f0 * SCAL[4]) {
            SCAL[6] = 1.0;
        } else if (SCAL[7] >= f32(P.u2)) {
            SCAL[6] = 2.0;
        } else {
            SCAL[3] = a.x / SCAL[0];
            SCAL[0] = a.x;
        }
    }
}

// S = M⁻¹R + βS.
@compute @workgroup_size(256)
fn update_dir(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    if (SCAL[6] != 0.0) { return; }
    let k = cell_id(gid, nwg);
    if (k >= P.nx * P.ny) { return; }
    S[k] = R[k] * inv_diag(k) + SCAL[3] * S[k];
}

// The stored pressure (T): liquid-region cells get the solution (0 off the unknowns, or
// everywhere for a zero system); cells of the previous solve's region outside it get 0.
@compute @workgroup_size(256)
fn write_p(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = cell_id(gid, nwg);
    if (k >= P.nx * P.ny) { return; }
    let i = k % P.nx;
    let j = k / P.nx;
    if (in_region(region(CTL_LIQ), i, j)) {
        T[k] = select(0.0, X[k], SYS[k].x > 0.0 && SCAL[9] == 0.0);
    } else if (in_region(region(CTL_PRES), i, j)) {
        T[k] = 0.0;
    }
}

// Single thread, after a solve recorded without a host check (the frame plan): its
// iterations, relative residual and state into the frame's deferred-check words. P.u3 > 0:
// P.u3 plain Jacobi sweeps, converged when the residual reaches P.f0; else CG, whose state
// word says it (0 = still running when its recorded budget ended).
@compute @workgroup_size(1)
fn log_solve() {
    let zero = SCAL[9] != 0.0 || SCAL[4] == 0.0;
    let res = select(SCAL[5] / SCAL[4], 0.0, zero);
    var iters = u32(SCAL[7]);
    var flags = 0u;
    if (P.u3 > 0u) {
        iters = P.u3;
        if (!(zero || res <= P.f0)) { flags = 1u; }
    } else if (SCAL[6] == 0.0) {
        flags = 3u;
    } else if (SCAL[6] != 1.0) {
        flags = 1u;
    }
    atomicMax(&CTL[CTL_CG_ITER], iters);
    atomicMax(&CTL[CTL_CG_RES], bitcast<u32>(max(res, 0.0)));
    atomicOr(&CTL[CTL_CG_FLAGS], flags);
}

// Single thread: the region the solve wrote.
@compute @workgroup_size(1)
fn pres_region() {
    for (var q = 0u; q < 4u; q++) {
        atomicStore(&CTL[CTL_PRES + q], atomicLoad(&CTL[CTL_LIQ + q]));
    }
}

// MGPCG: after the V-cycle has written z = M⁻¹r into T: partials (r·z, max|r|).
@compute @workgroup_size(256)
fn dot_rz(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
          @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    if (SCAL[6] != 0.0) { return; }
    let k = cell_id(gid, nwg);
    var v = vec4<f32>(0.0);
    if (k < P.nx * P.ny) {
        let r = R[k];
        v = vec4<f32>(r * T[k], abs(r), 0.0, 0.0);
    }
    red[lid.x] = v;
    reduce_to_part(lid.x, group_id(wid, nwg));
}

// MGPCG, initial: ρ = r·z from the dot_rz partials, S = z.
@compute @workgroup_size(256)
fn finish_rz0(@builtin(local_invocation_id) lid: vec3<u32>) {
    if (SCAL[6] != 0.0) { return; }
    reduce_parts(lid.x);
    if (lid.x == 0u) { SCAL[0] = red[0].x; }
}

@compute @workgroup_size(256)
fn first_dir_z(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    if (SCAL[6] != 0.0) { return; }
    let k = cell_id(gid, nwg);
    if (k >= P.nx * P.ny) { return; }
    S[k] = T[k];
}

// MGPCG: S = z + βS (z in T).
@compute @workgroup_size(256)
fn update_dir_z(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    if (SCAL[6] != 0.0) { return; }
    let k = cell_id(gid, nwg);
    if (k >= P.nx * P.ny) { return; }
    S[k] = T[k] + SCAL[3] * S[k];
}

// Plain Jacobi sweep (`--pressure jacobi:N`): S = X + (b − A X)/diag.
@compute @workgroup_size(256)
fn jacobi(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = cell_id(gid, nwg);
    if (k >= P.nx * P.ny) { return; }
    let sy = SYS[k];
    if (sy.x > 0.0) {
        S[k] = X[k] + (sy.w - apply_a_x(k)) / sy.x;
    } else {
        S[k] = 0.0;
    }
}

@compute @workgroup_size(256)
fn copy_sx(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = cell_id(gid, nwg);
    if (k >= P.nx * P.ny) { return; }
    X[k] = S[k];
}
