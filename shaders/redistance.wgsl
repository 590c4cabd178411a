// redistance.wgsl — phi → signed distance with |∇phi| = 1 inside the active region,
// keeping the cells at the zero crossing (cpu/level_set.rs fast_sweep). Instead of
// Gauss–Seidel sweeps the same upwind update (Zhao 2005) is iterated Jacobi-style,
// ping-pong D0 → D1; the update is monotone, so it converges to the same fixed point.
// Sweeps run in chunks until a chunk changes nothing (CTL[CTL_CHANGED]).
// P.f0 = cap (m).

@group(0) @binding(2) var<storage, read_write> PHI: array<f32>;
@group(0) @binding(3) var<storage, read> D0: array<f32>;
@group(0) @binding(4) var<storage, read_write> D1: array<f32>;
@group(0) @binding(5) var<storage, read_write> FLAGS: array<u32>;  // bit 0: negative, bit 1: fixed

const FAR: f32 = 1e30;

@compute @workgroup_size(8, 8)
fn init(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    let r = region(CTL_ACTIVE);
    if (!in_region(r, id.x, id.y)) { return; }
    let k = cidx(id.x, id.y);
    let v = PHI[k];
    let neg = v < 0.0;
    var crossing = false;
    if (id.x > r.x && ((PHI[k - 1u] < 0.0) != neg)) { crossing = true; }
    if (id.x + 1u < r.y && ((PHI[k + 1u] < 0.0) != neg)) { crossing = true; }
    if (id.y > r.z && ((PHI[k - P.nx] < 0.0) != neg)) { crossing = true; }
    if (id.y + 1u < r.w && ((PHI[k + P.nx] < 0.0) != neg)) { crossing = true; }
    var f = select(0u, 1u, neg);
    var d = P.f0;
    if (crossing) {
        f = f | 2u;
        d = min(abs(v), P.f0);
    }
    FLAGS[k] = f;
    D1[k] = d;
}

@compute @workgroup_size(8, 8)
fn sweep(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    let r = region(CTL_ACTIVE);
    if (!in_region(r, id.x, id.y)) { return; }
    let k = cidx(id.x, id.y);
    let d = D0[k];
    if ((FLAGS[k] & 2u) != 0u) { D1[k] = d; return; }
    var l = FAR; var rr = FAR; var dn = FAR; var up = FAR;
    if (id.x > r.x) { l = D0[k - 1u]; }
    if (id.x + 1u < r.y) { rr = D0[k + 1u]; }
    if (id.y > r.z) { dn = D0[k - P.nx]; }
    if (id.y + 1u < r.w) { up = D0[k + P.nx]; }
    let a = min(l, rr);
    let b = min(dn, up);
    let dx = P.dx;
    var cand: f32;
    if (abs(a - b) >= dx) {
        cand = min(a, b) + dx;
    } else {
        cand = 0.5 * (a + b + sqrt(2.0 * dx * dx - (a - b) * (a - b)));
    }
    if (cand < d) {
        D1[k] = cand;
        atomicStore(&CTL[CTL_CHANGED], 1u);
    } else {
        D1[k] = d;
    }
}

// Single thread: clear the 'changed' flag before a chunk of sweeps.
@compute @workgroup_size(1)
fn clear_changed() {
    atomicStore(&CTL[CTL_CHANGED], 0u);
}

@compute @workgroup_size(8, 8)
fn finish(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    if (!in_region(region(CTL_ACTIVE), id.x, id.y)) { return; }
    let k = cidx(id.x, id.y);
    let s = select(1.0, -1.0, (FLAGS[k] & 1u) != 0u);
    PHI[k] = s * min(D0[k], P.f0);
}
