// redistance.wgsl — phi → signed distance with |∇phi| = 1 inside the active region,
// keeping the cells at the zero crossing (cpu/level_set.rs fast_sweep). Instead of
// Gauss–Seidel sweeps the same upwind update (Zhao 2005) is iterated Jacobi-style,
// ping-pong D0 → D1; the update is monotone, so it converges to the same fixed point.
// Sweeps run in chunks, each opened by `gate`: the sweeps are indirect dispatches whose
// workgroup counts `gate` writes — the grid's while the previous chunk changed a value
// (CTL[CTL_CHANGED]), else 0, so the chunks after the fixed point are no-ops.
// P.f0 = cap (m); gate: P.u1, P.u2 = the sweeps' workgroups along x, y.

@group(0) @binding(2) var<storage, read_write> PHI: array<f32>;
@group(0) @binding(3) var<storage, read> D0: array<f32>;
@group(0) @binding(4) var<storage, read_write> D1: array<f32>;
@group(0) @binding(5) var<storage, read_write> FLAGS: array<u32>;  // bit 0: negative, bit 1: fixed
// indirect dispatch arguments (x, y, z workgroups) of the sweeps: bound by `gate` only
// (the sweeps read them as dispatch arguments and bind a spare buffer here)
@group(0) @binding(6) var<storage, read_write> ARGS: array<u32>;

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

// Single thread, once per build: the first gate opens, no chunk counted yet.
@compute @workgroup_size(1)
fn arm() {
    atomicStore(&CTL[CTL_CHANGED], 1u);
    atomicStore(&CTL[CTL_RD_CHUNKS], 0u);
}

// Single thread, before each chunk of sweeps: opens the chunk (the sweeps' workgroup
// counts) if the previous one changed a value, else closes it (0 workgroups: the fixed
// point is reached and stays); counts the opened chunks; clears the flag.
@compute @workgroup_size(1)
fn gate() {
    if (atomicLoad(&CTL[CTL_CHANGED]) != 0u) {
        ARGS[0] = P.u1;
        ARGS[1] = P.u2;
        ARGS[2] = 1u;
        atomicAdd(&CTL[CTL_RD_CHUNKS], 1u);
    } else {
        ARGS[0] = 0u;
        ARGS[1] = 0u;
        ARGS[2] = 0u;
    }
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

// The same update iterated P.u0 times inside each 8×8 tile in workgroup memory (block
// Jacobi: the tile's halo is read from D0 once per dispatch), so one dispatch carries the
// distance up to P.u0 cells; the update is monotone, so the fixed point is the same.
var<workgroup> tile: array<f32, 100>;   // 10×10: the tile and a one-cell halo

fn tile_at(x: i32, y: i32) -> f32 { return tile[u32((y + 1) * 10 + (x + 1))]; }

@compute @workgroup_size(8, 8)
fn sweep_tiled(@builtin(global_invocation_id) id: vec3<u32>,
               @builtin(local_invocation_id) lid: vec3<u32>,
               @builtin(workgroup_id) wid: vec3<u32>) {
    let r = region(CTL_ACTIVE);
    let ox = i32(wid.x * 8u);
    let oy = i32(wid.y * 8u);
    // load the 10×10 block (cells outside the region read as FAR)
    for (var q = lid.y * 8u + lid.x; q < 100u; q += 64u) {
        let gx = ox + i32(q % 10u) - 1;
        let gy = oy + i32(q / 10u) - 1;
        var v = FAR;
        if (gx >= i32(r.x) && gx < i32(r.y) && gy >= i32(r.z) && gy < i32(r.w)) {
            v = D0[u32(gy) * P.nx + u32(gx)];
        }
        tile[q] = v;
    }
    workgroupBarrier();
    let inside = id.x < P.nx && id.y < P.ny && in_region(r, id.x, id.y);
    let lx = i32(lid.x);
    let ly = i32(lid.y);
    var fixed = true;
    var d0 = FAR;
    if (inside) {
        let k = cidx(id.x, id.y);
        fixed = (FLAGS[k] & 2u) != 0u;
        d0 = D0[k];
    }
    let dx = P.dx;
    for (var it = 0u; it < P.u0; it++) {
        var d = tile_at(lx, ly);
        if (!fixed) {
            let a = min(tile_at(lx - 1, ly), tile_at(lx + 1, ly));
            let b = min(tile_at(lx, ly - 1), tile_at(lx, ly + 1));
            var cand: f32;
            if (abs(a - b) >= dx) {
                cand = min(a, b) + dx;
            } else {
                cand = 0.5 * (a + b + sqrt(2.0 * dx * dx - (a - b) * (a - b)));
            }
            d = min(d, cand);
        }
        workgroupBarrier();
        tile[u32((ly + 1) * 10 + (lx + 1))] = d;
        workgroupBarrier();
    }
    if (inside) {
        let d = tile_at(lx, ly);
        D1[cidx(id.x, id.y)] = d;
        if (d < d0) { atomicStore(&CTL[CTL_CHANGED], 1u); }
    }
}
