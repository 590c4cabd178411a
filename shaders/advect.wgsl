// advect.wgsl — semi-Lagrangian advection of one face component (cpu/advect.rs):
// Ralston RK3 backtrace through the bilinear velocity, clamped Catmull-Rom sample of the
// old field. Out of place: reads U/V, writes D. P.mode = component, P.dt = Δt (s).

@group(0) @binding(2) var<storage, read> U: array<f32>;
@group(0) @binding(3) var<storage, read> V: array<f32>;
@group(0) @binding(4) var<storage, read_write> D: array<f32>;
@group(0) @binding(5) var<storage, read> B: array<u32>;   // base mask of the component

fn sample_u(x: f32, y: f32) -> f32 {
    let s = bilinear(P.nx + 1u, P.ny, 0.0, 0.5, x, y);
    return s.w.x * U[s.k.x] + s.w.y * U[s.k.y] + s.w.z * U[s.k.z] + s.w.w * U[s.k.w];
}
fn sample_v(x: f32, y: f32) -> f32 {
    let s = bilinear(P.nx, P.ny + 1u, 0.5, 0.0, x, y);
    return s.w.x * V[s.k.x] + s.w.y * V[s.k.y] + s.w.z * V[s.k.z] + s.w.w * V[s.k.w];
}
fn vel(p: vec2<f32>) -> vec2<f32> { return vec2<f32>(sample_u(p.x, p.y), sample_v(p.x, p.y)); }

// Backtraced departure point over dt (advect.rs `backtrace`).
fn backtrace(x: f32, y: f32, dt: f32) -> vec2<f32> {
    let k1 = vel(vec2<f32>(x, y));
    let k2 = vel(vec2<f32>(x - 0.5 * dt * k1.x, y - 0.5 * dt * k1.y));
    let k3 = vel(vec2<f32>(x - 0.75 * dt * k2.x, y - 0.75 * dt * k2.y));
    return vec2<f32>(x - dt * (2.0 * k1.x + 3.0 * k2.x + 4.0 * k3.x) / 9.0,
                     y - dt * (2.0 * k1.y + 3.0 * k2.y + 4.0 * k3.y) / 9.0);
}

fn fetch(c: u32, k: u32) -> f32 {
    if (c == 0u) { return U[k]; }
    return V[k];
}

// Value at integer sample (i, j) with linear extrapolation past the borders (interp.rs
// `extended`).
fn extended(c: u32, w: i32, h: i32, i: i32, j: i32) -> f32 {
    var ia = i; var ib = i; var ti = 0.0;
    if (i < 0) { ia = 0; ib = min(1, w - 1); ti = f32(-i); }
    else if (i >= w) { ia = w - 1; ib = max(w - 2, 0); ti = f32(i - w + 1); }
    var ja = j; var jb = j; var tj = 0.0;
    if (j < 0) { ja = 0; jb = min(1, h - 1); tj = f32(-j); }
    else if (j >= h) { ja = h - 1; jb = max(h - 2, 0); tj = f32(j - h + 1); }
    let raa = fetch(c, u32(ja * w + ia));
    let rab = fetch(c, u32(ja * w + ib));
    let rba = fetch(c, u32(jb * w + ia));
    let rbb = fetch(c, u32(jb * w + ib));
    let row_a = raa + ti * (raa - rab);
    let row_b = rba + ti * (rba - rbb);
    return row_a + tj * (row_a - row_b);
}

// Clamped Catmull-Rom (interp.rs `sample_cubic_clamped`).
fn cubic(c: u32, x: f32, y: f32) -> f32 {
    let w = face_w(c);
    let h = face_h(c);
    let ax = axis(x * P.inv_dx - face_ox(c), w);
    let ay = axis(y * P.inv_dx - face_oy(c), h);
    let wx = catmull_rom(ax.f);
    let wy = catmull_rom(ay.f);
    let i0 = i32(ax.i0);
    let j0 = i32(ay.i0);
    let wi = i32(w);
    let hi = i32(h);
    let interior = i0 >= 1 && j0 >= 1 && i0 + 2 < wi && j0 + 2 < hi;
    var acc = 0.0;
    for (var b = 0; b < 4; b++) {
        let jj = j0 - 1 + b;
        var rowv = 0.0;
        for (var a = 0; a < 4; a++) {
            let ii = i0 - 1 + a;
            var val: f32;
            if (interior) { val = fetch(c, u32(jj * wi + ii)); }
            else { val = extended(c, wi, hi, ii, jj); }
            rowv += wx[a] * val;
        }
        acc += wy[b] * rowv;
    }
    let iu = ax.i0;
    let ju = ay.i0;
    let c0 = fetch(c, ju * w + iu);
    let c1 = fetch(c, ju * w + iu + 1u);
    let c2 = fetch(c, (ju + 1u) * w + iu);
    let c3 = fetch(c, (ju + 1u) * w + iu + 1u);
    let lo = min(min(c0, c1), min(c2, c3));
    let hi2 = max(max(c0, c1), max(c2, c3));
    return clamp(acc, lo, hi2);
}

@compute @workgroup_size(8, 8)
fn advect(@builtin(global_invocation_id) id: vec3<u32>) {
    let c = P.mode;
    let w = face_w(c);
    if (id.x >= w || id.y >= face_h(c)) { return; }
    let k = id.y * w + id.x;
    let win = face_window(c, region(CTL_ACTIVE));
    if (!in_region(win, id.x, id.y)) {
        D[k] = fetch(c, k);
        return;
    }
    if (B[k] == FIXED) {
        D[k] = 0.0;
        return;
    }
    let x = (f32(id.x) + face_ox(c)) * P.dx;
    let y = (f32(id.y) + face_oy(c)) * P.dx;
    let p = backtrace(x, y, P.dt);
    D[k] = cubic(c, p.x, p.y);
}
