// p2g.wgsl — particles → faces as a gather (cpu/transfer.rs gather_component): each face
// reads the particles of the cells its tent kernel touches from the cell-sorted arrays, in
// the CPU's order, so the sums are the same sums. No float atomics anywhere.
// P.mode = component, P.u0 = 1 for APIC (affine term).

@group(0) @binding(2) var<storage, read> POS: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read> VEL: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read> AFF: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> START: array<u32>;
@group(0) @binding(6) var<storage, read_write> F: array<f32>;
@group(0) @binding(7) var<storage, read_write> M: array<u32>;
@group(0) @binding(8) var<storage, read> B: array<u32>;

@compute @workgroup_size(8, 8)
fn gather(@builtin(global_invocation_id) id: vec3<u32>) {
    let c = P.mode;
    let w = face_w(c);
    if (id.x >= w || id.y >= face_h(c)) { return; }
    let win = face_window(c, region(CTL_ACTIVE));
    if (!in_region(win, id.x, id.y)) { return; }
    let k = id.y * w + id.x;
    let i = i32(id.x);
    let j = i32(id.y);
    let fx = (f32(id.x) + face_ox(c)) * P.dx;
    let fy = (f32(id.y) + face_oy(c)) * P.dx;
    var ci0 = i - 1; var ci1 = i; var cj0 = j - 1; var cj1 = j + 1;
    if (c == 1u) { ci1 = i + 1; cj1 = j; }
    ci0 = max(ci0, 0);
    ci1 = min(ci1, i32(P.nx) - 1);
    var sw = 0.0;
    var su = 0.0;
    let affine = P.u0 != 0u;
    for (var cj = cj0; cj <= cj1; cj++) {
        if (cj < 0 || cj >= i32(P.ny) || ci0 > ci1) { continue; }
        let a = START[u32(cj) * P.nx + u32(ci0)];
        let b = START[u32(cj) * P.nx + u32(ci1) + 1u];
        for (var q = a; q < b; q++) {
            let p = POS[q];
            let ddx = fx - p.x;
            let ddy = fy - p.y;
            let wx = 1.0 - abs(ddx * P.inv_dx);
            let wy = 1.0 - abs(ddy * P.inv_dx);
            if (wx > 0.0 && wy > 0.0) {
                let wgt = wx * wy;
                var val = VEL[q][c];
                if (affine) {
                    let m = AFF[q];
                    if (c == 0u) { val += m.x * ddx + m.y * ddy; }
                    else { val += m.z * ddx + m.w * ddy; }
                }
                sw += wgt;
                su += wgt * val;
            }
        }
    }
    if (B[k] == FIXED) {
        F[k] = 0.0;
        M[k] = FIXED;
    } else if (sw > 1e-6) {
        F[k] = su / sw;
        M[k] = VALID;
    } else {
        F[k] = 0.0;
        M[k] = UNKNOWN;
    }
}
