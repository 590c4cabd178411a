// push.wgsl — keeping particles inside the box and out of the solids (cpu/particles.rs
// push_inside_box / push_out_of_solid; Bridson 2nd ed. §7.3). Shared by particles.wgsl and
// maintain.wgsl: kernels.rs compiles each as common.wgsl + this file + the stage file. The
// stage file declares SPHI, the solids' signed distance at cell centres (m).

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
