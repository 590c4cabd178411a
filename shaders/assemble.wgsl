// assemble.wgsl — the ghost-fluid Poisson system per cell (cpu/pressure.rs
// Poisson::assemble; Bridson 2nd ed. §5.3–5.4): SYS[k] = (diag, coupling to +x, coupling
// to +y, rhs) over the liquid region, 0 elsewhere. A liquid–liquid face couples (−1), a
// liquid–air face adds 1/θ to the diagonal, a solid face adds nothing. rhs in Pa:
// −ρ·dx/Δt·Σ outward face velocities (+ the density-correction target).
// P.f0 = −ρ·dx/Δt, P.f1 = κ (density correction gain), P.f2 = n₀ (particles per cell),
// P.f3 = ρ·dx²/Δt, P.dt = Δt; the volume controller's divergence target (1/s) is
// CTL[CTL_VC_DIV] (measure.wgsl control_volume).

@group(0) @binding(2) var<storage, read> KIND: array<u32>;
@group(0) @binding(3) var<storage, read> PHI: array<f32>;
@group(0) @binding(4) var<storage, read> U: array<f32>;
@group(0) @binding(5) var<storage, read> V: array<f32>;
@group(0) @binding(6) var<storage, read> START: array<u32>;
@group(0) @binding(7) var<storage, read_write> SYS: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> DIVT: array<f32>;

const THETA_MIN: f32 = 0.01;
const DEADBAND: f32 = 0.5;

fn theta(l: f32, a: f32) -> f32 {
    let d = l - a;
    if (d >= 0.0) { return 1.0; }
    return clamp(l / d, THETA_MIN, 1.0);
}

fn is_liquid(i: u32, j: u32) -> bool { return KIND[cidx(i, j)] == LIQUID; }
fn is_solid(i: u32, j: u32) -> bool { return KIND[cidx(i, j)] == SOLID; }

// Density-correction target of an interior liquid cell (cpu/mod.rs density_excess).
fn density_target(i: u32, j: u32) -> f32 {
    if (P.f1 <= 0.0) { return 0.0; }
    if (i == 0u || j == 0u || i + 1u >= P.nx || j + 1u >= P.ny) { return 0.0; }
    var n = 0u;
    for (var jj = j - 1u; jj <= j + 1u; jj++) {
        for (var ii = i - 1u; ii <= i + 1u; ii++) {
            if (!is_liquid(ii, jj)) { return 0.0; }
        }
        n += START[jj * P.nx + i + 2u] - START[jj * P.nx + i - 1u];
    }
    let e = f32(n) / (9.0 * P.f2) - 1.0;
    return P.f1 * max(e - DEADBAND, 0.0) / P.dt;
}

@compute @workgroup_size(8, 8)
fn assemble(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    let i = id.x;
    let j = id.y;
    let k = cidx(i, j);
    let lr = region(CTL_LIQ);
    if (!in_region(lr, i, j)) {
        SYS[k] = vec4<f32>(0.0);
        return;
    }
    // + the volume controller's uniform target over liquid cells (CTL_VC_DIV, 1/s)
    let vc = bitcast<f32>(atomicLoad(&CTL[CTL_VC_DIV]));
    let t = select(0.0, density_target(i, j) + vc, is_liquid(i, j));
    DIVT[k] = t;
    if (!is_liquid(i, j)) {
        SYS[k] = vec4<f32>(0.0);
        return;
    }
    let pc = PHI[k];
    var diag = 0.0;
    var ax = 0.0;
    var ay = 0.0;
    var rhs = 0.0;
    // left u face (i, j): this cell is the upper side
    if (!(i == 0u || is_solid(i - 1u, j) || is_solid(i, j))) {
        rhs -= P.f0 * U[uidx(i, j)];
        if (is_liquid(i - 1u, j)) { diag += 1.0; } else { diag += 1.0 / theta(pc, PHI[k - 1u]); }
    }
    // right u face (i+1, j): lower side
    if (!(i + 1u == P.nx || is_solid(i, j) || is_solid(i + 1u, j))) {
        rhs += P.f0 * U[uidx(i + 1u, j)];
        if (is_liquid(i + 1u, j)) { diag += 1.0; ax = -1.0; } else { diag += 1.0 / theta(pc, PHI[k + 1u]); }
    }
    // bottom v face (i, j)
    if (!(j == 0u || is_solid(i, j - 1u) || is_solid(i, j))) {
        rhs -= P.f0 * V[vidx(i, j)];
        if (is_liquid(i, j - 1u)) { diag += 1.0; } else { diag += 1.0 / theta(pc, PHI[k - P.nx]); }
    }
    // top v face (i, j+1)
    if (!(j + 1u == P.ny || is_solid(i, j) || is_solid(i, j + 1u))) {
        rhs += P.f0 * V[vidx(i, j + 1u)];
        if (is_liquid(i, j + 1u)) { diag += 1.0; ay = -1.0; } else { diag += 1.0 / theta(pc, PHI[k + P.nx]); }
    }
    if (diag > 0.0) {
        rhs += P.f3 * t;
    }
    SYS[k] = vec4<f32>(diag, ax, ay, rhs);
}
