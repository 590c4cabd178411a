// level_set.wgsl — particles → phi at cell centres (cpu/level_set.rs phi_from_particles):
// Zhu & Bridson 2005 §4, phi = |x − x̄| − r with x̄ the kernel-weighted mean of the
// particles within R, kernel (1 − s²)³, wall images counted; gathered from the cell bins
// in the CPU's order.

@group(0) @binding(2) var<storage, read> POS: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read> START: array<u32>;
@group(0) @binding(4) var<storage, read_write> PHI: array<f32>;
@group(0) @binding(5) var<storage, read_write> KIND: array<u32>;
@group(0) @binding(6) var<storage, read> SOLIDM: array<u32>;

// Cells of the previous active region forget it: phi = far (P.f0, m), kind = empty kind.
@compute @workgroup_size(8, 8)
fn reset_prev(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    if (!in_region(region(CTL_PREV), id.x, id.y)) { return; }
    let k = cidx(id.x, id.y);
    PHI[k] = P.f0;
    KIND[k] = select(AIR, SOLID, SOLIDM[k] != 0u);
}

// Mirror plane of coordinate c along an axis of length `extent` (< 0: none).
fn mirror_plane(c: f32, rk: f32, extent: f32) -> f32 {
    if (c < rk) { return 0.0; }
    if (c > extent - rk) { return extent; }
    return -1.0;
}

// P.f0 = R (m), P.f1 = 1/R², P.f2 = r (m), P.f3 = width, P.f4 = height (m), P.u0 = reach,
// P.u1 = the bits of the nearest-particle bound r_u (m; 0 = off): phi ≥ min_p |x − x_p| − r_u
// (LevelSetParams::nearest_bound), from the smallest s² of the same loop.
@compute @workgroup_size(8, 8)
fn phi_particles(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    if (!in_region(region(CTL_ACTIVE), id.x, id.y)) { return; }
    let i = i32(id.x);
    let j = i32(id.y);
    let dx = P.dx;
    let rk = P.f0;
    let cx = (f32(i) + 0.5) * dx;
    let cy = (f32(j) + 0.5) * dx;
    let mx = mirror_plane(cx, rk, P.f3);
    let my = mirror_plane(cy, rk, P.f4);
    let nxi = select(1, 2, mx >= 0.0);
    let nyi = select(1, 2, my >= 0.0);
    let reach = i32(P.u0);
    var sw = 0.0;
    var sx = 0.0;
    var sy = 0.0;
    var smin = 1.0;
    let ia = max(i - reach, 0);
    let ib = min(i + reach, i32(P.nx) - 1);
    for (var jj = j - reach; jj <= j + reach; jj++) {
        if (jj < 0 || jj >= i32(P.ny)) { continue; }
        let a = START[u32(jj) * P.nx + u32(ia)];
        let b = START[u32(jj) * P.nx + u32(ib) + 1u];
        for (var k = a; k < b; k++) {
            let q = POS[k];
            for (var ox = 0; ox < nxi; ox++) {
                for (var oy = 0; oy < nyi; oy++) {
                    var px = q.x;
                    var py = q.y;
                    if (ox == 1) { px = 2.0 * mx - q.x; }
                    if (oy == 1) { py = 2.0 * my - q.y; }
                    let ddx = px - cx;
                    let ddy = py - cy;
                    let s2 = (ddx * ddx + ddy * ddy) * P.f1;
                    smin = min(smin, s2);
                    if (s2 < 1.0) {
                        let t = 1.0 - s2;
                        let w = t * t * t;
                        sw += w;
                        sx += w * px;
                        sy += w * py;
                    }
                }
            }
        }
    }
    var out = rk - P.f2;
    if (sw > 0.0) {
        let ex = sx / sw - cx;
        let ey = sy / sw - cy;
        out = sqrt(ex * ex + ey * ey) - P.f2;
        let ru = bitcast<f32>(P.u1);
        if (ru > 0.0) {
            // sw > 0: the nearest particle is within R, so smin < 1
            out = max(out, sqrt(smin) * rk - ru);
        }
    }
    PHI[cidx(id.x, id.y)] = out;
}
