// measure_p.wgsl — Σ over particles of ½|u|² + gravity potential (per unit mass) into
// PART[3].x (cpu/mod.rs measure). Markers (no velocity: P.u0 = 0) take the grid's
// bilinear velocity. P.f0..f3 as in measure.wgsl.

@group(0) @binding(2) var<storage, read> POS: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read> VEL: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read> U: array<f32>;
@group(0) @binding(5) var<storage, read> V: array<f32>;
@group(0) @binding(6) var<storage, read_write> PART: array<vec4<f32>>;

const PART0: u32 = 4u;
var<workgroup> red: array<f32, 256>;

fn grid_vel(x: f32, y: f32) -> vec2<f32> {
    let a = bilinear(P.nx + 1u, P.ny, 0.0, 0.5, x, y);
    let b = bilinear(P.nx, P.ny + 1u, 0.5, 0.0, x, y);
    return vec2<f32>(a.w.x * U[a.k.x] + a.w.y * U[a.k.y] + a.w.z * U[a.k.z] + a.w.w * U[a.k.w],
                     b.w.x * V[b.k.x] + b.w.y * V[b.k.y] + b.w.z * V[b.k.z] + b.w.w * V[b.k.w]);
}

@compute @workgroup_size(256)
fn particles(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) t: u32,
             @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = gid.y * nwg.x * 256u + gid.x;
    var e = 0.0;
    if (k < live_n()) {
        let p = POS[k];
        var v: vec2<f32>;
        if (P.u0 != 0u) { v = VEL[k]; } else { v = grid_vel(p.x, p.y); }
        e = 0.5 * (v.x * v.x + v.y * v.y) - (P.f0 * (p.x - P.f2) + P.f1 * (p.y - P.f3));
    }
    red[t] = e;
    workgroupBarrier();
    for (var off = 128u; off > 0u; off = off >> 1u) {
        if (t < off) { red[t] += red[t + off]; }
        workgroupBarrier();
    }
    if (t == 0u) { PART[PART0 + wid.y * nwg.x + wid.x] = vec4<f32>(red[0], 0.0, 0.0, 0.0); }
}

@compute @workgroup_size(256)
fn finish(@builtin(local_invocation_index) t: u32) {
    var s = 0.0;
    for (var g = t; g < P.u1; g += 256u) { s += PART[PART0 + g].x; }
    red[t] = s;
    workgroupBarrier();
    for (var off = 128u; off > 0u; off = off >> 1u) {
        if (t < off) { red[t] += red[t + off]; }
        workgroupBarrier();
    }
    if (t == 0u) { PART[3] = vec4<f32>(red[0], 0.0, 0.0, 0.0); }
}
