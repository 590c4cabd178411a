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
