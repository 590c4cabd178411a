// particles.wgsl — particle RK3 through the grid and push-out from the walls and solids
// (cpu/particles.rs; Bridson 2nd ed. §7.3). P.dt = Δt (s), P.u0 = 1 when the scene has
// solid cells (SPHI = their signed distance at cell centres, m).

@group(0) @binding(2) var<storage, read_write> POS: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read> U: array<f32>;
@group(0) @binding(4) var<storage, read> V: array<f32>;
@group(0) @binding(5) var<storage, read> SPHI: array<f32>;

fn sample_u(x: f32, y: f32) -> f32 {
    let s = bilinear(P.nx + 1u, P.ny, 0.0, 0.5, x, y);
    return s.w.x * U[s.k.x] + s.w.y * U[s.k.y] + s.w.z * U[s.k.z] + s.w.w * U[s.k.w];
}
fn sample_v(x: f32, y: f32) -> f32 {
    let s = bilinear(P.nx, P.ny + 1u, 0.5, 0.0, x, y);
    return s.w.x * V[s.k.x] + s.w.y * V[s.k.y] + s.w.z * V[s.k.z] + s.w.w * V[s.k.w];
}
fn vel(p: vec2<f32>) -> vec2<f32> { return vec2<f32>(sample_u(p.x, p.y), sample_v(p.x, p.y)); }

fn trace_forward(x: f32, y: f32, dt0: f32) -> vec2<f32> {
    let dt = -dt0;
    let k1 = vel(vec2<f32>(x, y));
    let k2 = vel(vec2<f32>(x - 0.5 * dt * k1.x, y - 0.5 * dt * k1.y));
    let k3 = vel(vec2<f32>(x - 0.75 * dt * k2.x, y - 0.75 * dt * k2.y));
    return vec2<f32>(x - dt * (2.0 * k1.x + 3.0 * k2.x + 4.0 * k3.x) / 9.0,
                     y - dt * (2.0 * k1.y + 3.0 * k2.y + 4.0 * k3.y) / 9.0);
}

fn push_inside_box(x: f32, y: f32) -> vec2<f32> {
    let w = f32(P.nx) * P.dx;
    let h = f32(P.ny) * P.dx;
    let m = P.dx * (0.01 + 0.04 * hash01(x, y));
    var ox = x;
    if (x < m) { ox = m; } else if (x > w - m) { ox = w - m; }
    var oy = y;
    if (y < m) { oy = m; } else if (y > h - m) { oy = h - m; }
    return vec2<f32>(ox, oy);
}

fn push_out_of_solid(x0: f32, y0: f32) -> vec2<f32> {
    var x = x0;
    var y = y0;
    for (var it = 0; it < 3; it++) {
        let s = bilinear(P.nx, P.ny, 0.5, 0.5, x, y);
        let a = SPHI[s.k.x]; let b = SPHI[s.k.y]; let c = SPHI[s.k.z]; let e = SPHI[s.k.w];
        let d = s.w.x * a + s.w.y * b + s.w.z * c + s.w.w * e;
        let gx = ((b - a) * (1.0 - s.f.y) + (e - c) * s.f.y) * P.inv_dx;
        let gy = ((c - a) * (1.0 - s.f.x) + (e - b) * s.f.x) * P.inv_dx;
        let margin = P.dx * (0.01 + 0.04 * hash01(x, y));
        if (d >= margin) { break; }
        let len = sqrt(gx * gx + gy * gy);
        if (len < 1e-6) { break; }
        let step = margin - d;
        x += step * gx / len;
        y += step * gy / len;
        let q = push_inside_box(x, y);
        x = q.x;
        y = q.y;
    }
    return vec2<f32>(x, y);
}

@compute @workgroup_size(64)
fn advect(@builtin(global_invocation_id) gid: vec3<u32>,
          @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= P.n) { return; }
    let p = POS[k];
    let t = trace_forward(p.x, p.y, P.dt);
    var q = push_inside_box(t.x, t.y);
    if (P.u0 != 0u) {
        q = push_out_of_solid(q.x, q.y);
    }
    POS[k] = q;
}
