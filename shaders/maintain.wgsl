// maintain.wgsl — particle maintenance between frames (cpu/maintain.rs): separation
// (Bridson 2nd ed. §7.3; Ando & Tsuruno 2011) and the coincident-particle count of the
// failure detector. Both gather over the cell bins (POS sorted by cell, START = the
// cells' segment starts) in the CPU's order: rows j−1..j+1, cells i−1..i+1, particles in
// bin order.

@group(0) @binding(2) var<storage, read> POS: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read> START: array<u32>;
@group(0) @binding(4) var<storage, read> SPHI: array<f32>;
@group(0) @binding(5) var<storage, read_write> DST: array<vec2<f32>>;

// Particles of cells ia..=ib in row j (clipped to the grid), as Bins::row_range.
fn row_range(ia: i32, ib: i32, j: i32) -> vec2<u32> {
    if (j < 0 || j >= i32(P.ny)) { return vec2<u32>(0u, 0u); }
    let a = max(ia, 0);
    let b = min(ib, i32(P.nx) - 1);
    if (a > b) { return vec2<u32>(0u, 0u); }
    return vec2<u32>(START[cidx(u32(a), u32(j))], START[cidx(u32(b), u32(j)) + 1u]);
}

// splitmix-style 32-bit mix of a pair of particle indices -> [0, 1).
fn pair_hash(a: u32, b: u32) -> f32 {
    var h = a * 0x9E3779B1u ^ (b * 0x85EBCA77u + 0x27D4EB2Fu);
    h = h ^ (h >> 15u);
    h = h * 0xC2B2AE3Du;
    h = h ^ (h >> 13u);
    h = h * 0x27D4EB2Fu;
    h = h ^ (h >> 16u);
    return f32(h >> 8u) / 16777216.0;
}

// P.f0 = separation radius r (m), P.u0 = 1 when the scene has solid cells.
@compute @workgroup_size(64)
fn separate(@builtin(global_invocation_id) gid: vec3<u32>,
            @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= live_n()) { return; }
    let p = POS[k];
    let r = P.f0;
    let r2 = r * r;
    // only the cells within r (widened by 1 %) can hold a neighbour closer than r: the
    // same pushes in the same order as a 3 x 3 search (cpu/maintain.rs)
    let g = p * P.inv_dx;
    let reach = 1.01 * r * P.inv_dx;
    let ia = i32(floor(g.x - reach));
    let ib = i32(floor(g.x + reach));
    var d = vec2<f32>(0.0, 0.0);
    for (var jj = i32(floor(g.y - reach)); jj <= i32(floor(g.y + reach)); jj++) {
        let rr = row_range(ia, ib, jj);
        for (var l = rr.x; l < rr.y; l++) {
            if (l == k) { continue; }
            let e = p - POS[l];
            let d2 = e.x * e.x + e.y * e.y;
            if (d2 >= r2) { continue; }
            let dist = sqrt(d2);
            var n: vec2<f32>;
            if (dist > 1e-6 * P.dx) {
                n = e / dist;
            } else {
                let a = min(k, l);
                let b = max(k, l);
                let ang = 6.2831855 * pair_hash(a, b);
                let s = select(-1.0, 1.0, k < l);
                n = vec2<f32>(s * cos(ang), s * sin(ang));
            }
            d += 0.25 * (r - dist) * n;
        }
    }
    var q = push_inside_box(p.x + d.x, p.y + d.y);
    if (P.u0 != 0u) {
        q = push_out_of_solid(q.x, q.y);
    }
    DST[k] = q;
}

// Counts particles whose position snapped to a lattice of spacing P.f0 (m) is shared with
// another particle (cpu/maintain.rs coincident_particles); the count goes to CTL[27].
@compute @workgroup_size(64)
fn coincident(@builtin(global_invocation_id) gid: vec3<u32>,
              @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= live_n()) { return; }
    let inv = 1.0 / P.f0;
    let p = POS[k];
    let key = vec2<i32>(i32(floor(p.x * inv + 0.5)), i32(floor(p.y * inv + 0.5)));
    let c = cell_of(p.x, p.y);
    let ci = i32(c.x);
    let cj = i32(c.y);
    for (var jj = cj - 1; jj <= cj + 1; jj++) {
        let rr = row_range(ci - 1, ci + 1, jj);
        for (var l = rr.x; l < rr.y; l++) {
            if (l == k) { continue; }
            let q = POS[l];
            let kl = vec2<i32>(i32(floor(q.x * inv + 0.5)), i32(floor(q.y * inv + 0.5)));
            if (kl.x == key.x && kl.y == key.y) {
                atomicAdd(&CTL[27u], 1u);
                return;
            }
        }
    }
}
