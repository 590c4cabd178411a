// measure.wgsl — the frame's grid reductions on the device (cpu/mod.rs measure,
// cpu/measure.rs): liquid area from the level set with sub-cell fractions, potential and
// kinetic energy, liquid-cell speed/pressure statistics, the largest bin, surface probes.
// Sums are fixed tree reductions (f32), maxima exact.
//
// PART[0] = (area in cells, Σ f·pot, Σ f·|u|² over faces, Σ liquid speed),
// PART[1] = (max liquid speed, Σ liquid p, liquid cells, max particles per cell),
// PART[2] = (front x, surface left, surface right, 0), PART[4..] = partials (2 per group).
// P.f0, P.f1 = gravity (m/s²); P.f2, P.f3 = the lowest box corner along it (m).

@group(0) @binding(2) var<storage, read> PHI: array<f32>;
@group(0) @binding(3) var<storage, read> U: array<f32>;
@group(0) @binding(4) var<storage, read> V: array<f32>;
@group(0) @binding(5) var<storage, read> KIND: array<u32>;
@group(0) @binding(6) var<storage, read> PR: array<f32>;
@group(0) @binding(7) var<storage, read> START: array<u32>;
@group(0) @binding(8) var<storage, read_write> PART: array<vec4<f32>>;

const PART0: u32 = 4u;

fn phi_at(i: i32, j: i32) -> f32 { return PHI[u32(j) * P.nx + u32(i)]; }

// Mean of the (up to four) cell centres around corner (ci, cj).
fn corner(ci: i32, cj: i32) -> f32 {
    var s = 0.0;
    var n = 0;
    let nx = i32(P.nx);
    let ny = i32(P.ny);
    let d = array<vec2<i32>, 4>(vec2<i32>(-1, -1), vec2<i32>(0, -1), vec2<i32>(-1, 0), vec2<i32>(0, 0));
    for (var q = 0; q < 4; q++) {
        let ii = ci + d[q].x;
        let jj = cj + d[q].y;
        if (ii >= 0 && jj >= 0 && ii < nx && jj < ny) {
            s += phi_at(ii, jj);
            n += 1;
        }
    }
    return s / f32(n);
}

// Fraction of a triangle where a linear function with corner values a, b, c is negative.
fn tri(a0: f32, b0: f32, c0: f32) -> f32 {
    let a = min(a0, min(b0, c0));
    let c = max(a0, max(b0, c0));
    let b = max(min(a0, b0), min(max(a0, b0), c0));
    if (c <= 0.0) { return 1.0; }
    if (a >= 0.0) { return 0.0; }
    if (b >= 0.0) { return a * a / ((a - b) * (a - c)); }
    return 1.0 - c * c / ((c - a) * (c - b));
}

// Liquid fraction of cell (i, j); 0 outside the active region (cpu/measure.rs).
fn frac(i: i32, j: i32) -> f32 {
    if (i < 0 || j < 0 || i >= i32(P.nx) || j >= i32(P.ny)) { return 0.0; }
    if (!in_region(region(CTL_ACTIVE), u32(i), u32(j))) { return 0.0; }
    let c = phi_at(i, j);
    let c00 = corner(i, j);
    let c10 = corner(i + 1, j);
    let c01 = corner(i, j + 1);
    let c11 = corner(i + 1, j + 1);
    if (max(max(max(c00, c10), max(c01, c11)), c) <= 0.0) { return 1.0; }
    if (min(min(min(c00, c10), min(c01, c11)), c) >= 0.0) { return 0.0; }
    return 0.25 * (tri(c, c00, c10) + tri(c, c10, c11) + tri(c, c11, c01) + tri(c, c01, c00));
}

fn pot(x: f32, y: f32) -> f32 {
    return -(P.f0 * (x - P.f2) + P.f1 * (y - P.f3));
}

var<workgroup> ra: array<vec4<f32>, 64>;
var<workgroup> rb: array<vec4<f32>, 64>;

fn combine_a(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> { return a + b; }
fn combine_b(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(max(a.x, b.x), a.y + b.y, a.z + b.z, max(a.w, b.w));
}

// Thread (i, j) of an (nx+1)×(ny+1) grid: cell (i, j), u face (i, j), v face (i, j).
@compute @workgroup_size(8, 8)
fn cells(@builtin(global_invocation_id) id: vec3<u32>, @builtin(local_invocation_index) t: u32,
         @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    var a = vec4<f32>(0.0);
    var b = vec4<f32>(0.0);
    let i = i32(id.x);
    let j = i32(id.y);
    let act = region(CTL_ACTIVE);
    let dx = P.dx;
    if (id.x < P.nx && id.y < P.ny) {
        let k = cidx(id.x, id.y);
        if (in_region(act, id.x, id.y)) {
            let f = frac(i, j);
            if (f > 0.0) {
                a.x = f;
                a.y = f * pot((f32(i) + 0.5) * dx, (f32(j) + 0.5) * dx);
            }
        }
        if (in_region(region(CTL_LIQ), id.x, id.y) && KIND[k] == LIQUID) {
            let uc = 0.5 * (U[uidx(id.x, id.y)] + U[uidx(id.x + 1u, id.y)]);
            let vc = 0.5 * (V[vidx(id.x, id.y)] + V[vidx(id.x, id.y + 1u)]);
            let s = sqrt(uc * uc + vc * vc);
            a.w = s;
            b.x = s;
            b.y = PR[k];
            b.z = 1.0;
        }
        b.w = f32(START[k + 1u] - START[k]);
    }
    if (id.y < P.ny && in_region(face_window(0u, act), id.x, id.y)) {
        let f = 0.5 * (frac(i - 1, j) + frac(i, j));
        let u = U[uidx(id.x, id.y)];
        a.z += f * u * u;
    }
    if (id.x < P.nx && in_region(face_window(1u, act), id.x, id.y)) {
        let f = 0.5 * (frac(i, j - 1) + frac(i, j));
        let v = V[vidx(id.x, id.y)];
        a.z += f * v * v;
    }
    ra[t] = a;
    rb[t] = b;
    workgroupBarrier();
    for (var off = 32u; off > 0u; off = off >> 1u) {
        if (t < off) {
            ra[t] = combine_a(ra[t], ra[t + off]);
            rb[t] = combine_b(rb[t], rb[t + off]);
        }
        workgroupBarrier();
    }
    if (t == 0u) {
        let g = wid.y * nwg.x + wid.x;
        PART[PART0 + 2u * g] = ra[0];
        PART[PART0 + 2u * g + 1u] = rb[0];
    }
}

var<workgroup> fa: array<vec4<f32>, 256>;
var<workgroup> fb: array<vec4<f32>, 256>;

// One workgroup: PART[0], PART[1] from the P.u1 groups' partials; PART[2] the probes.
@compute @workgroup_size(256)
fn finish(@builtin(local_invocation_index) t: u32) {
    var a = vec4<f32>(0.0);
    var b = vec4<f32>(0.0);
    for (var g = t; g < P.u1; g += 256u) {
        a = combine_a(a, PART[PART0 + 2u * g]);
        b = combine_b(b, PART[PART0 + 2u * g + 1u]);
    }
    fa[t] = a;
    fb[t] = b;
    workgroupBarrier();
    for (var off = 128u; off > 0u; off = off >> 1u) {
        if (t < off) {
            fa[t] = combine_a(fa[t], fa[t + off]);
            fb[t] = combine_b(fb[t], fb[t + off]);
        }
        workgroupBarrier();
    }
    if (t == 0u) {
        PART[0] = fa[0];
        PART[1] = fb[0];
        PART[2] = vec4<f32>(front_x(), surface_height(0), surface_height(i32(P.nx) - 1), 0.0);
    }
}

// The volume controller's update (src/volume_control.rs, VolumeControl::update), one
// invocation after `cells` and `finish` at a substep's start: PART[0].x is the level set's
// liquid area (cells). P.f0 = the target area (cells), P.f1 = k_p (1/s), P.f2 = k_i
// (1/s²), P.f3 = the cap on |target| (1/s), P.dt = the substep (s). Writes the target and
// the integral to CTL_VC_DIV, CTL_VC_INT; a non-finite error asks for nothing.
@compute @workgroup_size(1)
fn control_volume() {
    let x = (PART[0].x - P.f0) / P.f0;
    if (!(abs(x) < 3.0e38) || !(P.f0 > 0.0)) {
        atomicStore(&CTL[CTL_VC_DIV], 0u);
        return;
    }
    let s = bitcast<f32>(atomicLoad(&CTL[CTL_VC_INT])) + x * P.dt;
    let c = -(P.f1 * x + P.f2 * s) / max(x + 1.0, 0.1);
    atomicStore(&CTL[CTL_VC_DIV], bitcast<u32>(clamp(c, -P.f3, P.f3)));
    atomicStore(&CTL[CTL_VC_INT], bitcast<u32>(s));
}

fn crossing(a: f32, b: f32) -> f32 {
    if (b <= a) { return 0.5; }
    return clamp(a / (a - b), 0.0, 1.0);
}

// Largest x of liquid in the bottom row (m); 0 when dry.
fn front_x() -> f32 {
    let nx = i32(P.nx);
    for (var i = nx - 1; i >= 0; i--) {
        if (phi_at(i, 0) < 0.0) {
            if (i + 1 == nx) { return f32(nx) * P.dx; }
            return (f32(i) + 0.5 + crossing(phi_at(i, 0), phi_at(i + 1, 0))) * P.dx;
        }
    }
    return 0.0;
}

// Height of the first surface going up column i from the floor (m); 0 when dry.
fn surface_height(i: i32) -> f32 {
    let ny = i32(P.ny);
    if (phi_at(i, 0) >= 0.0) { return 0.0; }
    var j = 0;
    while (j + 1 < ny && phi_at(i, j + 1) < 0.0) { j++; }
    if (j + 1 == ny) { return f32(ny) * P.dx; }
    return (f32(j) + 0.5 + crossing(phi_at(i, j), phi_at(i, j + 1))) * P.dx;
}
