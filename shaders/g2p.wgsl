// g2p.wgsl — grid → particles (cpu/transfer.rs grid_to_particles): the PIC/FLIP blend
// u_p ← (1−r)·u_pic + r·(u_p + Δu) (Zhu & Bridson 2005), or APIC's velocity and affine
// matrix C = Σ u_f ∇w_f (Jiang et al. 2015, §5.3).

@group(0) @binding(2) var<storage, read> POS: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> VEL: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read_write> AFF: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> U: array<f32>;
@group(0) @binding(6) var<storage, read> V: array<f32>;
@group(0) @binding(7) var<storage, read> UO: array<f32>;
@group(0) @binding(8) var<storage, read> VO: array<f32>;

fn su() -> vec2<u32> { return vec2<u32>(P.nx + 1u, P.ny); }
fn sv() -> vec2<u32> { return vec2<u32>(P.nx, P.ny + 1u); }

// P.f0 = FLIP fraction r, P.u0 = 1 when the old grid is used (r > 0).
@compute @workgroup_size(64)
fn blend(@builtin(global_invocation_id) gid: vec3<u32>,
         @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= P.n) { return; }
    let p = POS[k];
    let a = bilinear(P.nx + 1u, P.ny, 0.0, 0.5, p.x, p.y);
    let b = bilinear(P.nx, P.ny + 1u, 0.5, 0.0, p.x, p.y);
    let un = a.w.x * U[a.k.x] + a.w.y * U[a.k.y] + a.w.z * U[a.k.z] + a.w.w * U[a.k.w];
    let vn = b.w.x * V[b.k.x] + b.w.y * V[b.k.y] + b.w.z * V[b.k.z] + b.w.w * V[b.k.w];
    if (P.u0 != 0u) {
        let uo = a.w.x * UO[a.k.x] + a.w.y * UO[a.k.y] + a.w.z * UO[a.k.z] + a.w.w * UO[a.k.w];
        let vo = b.w.x * VO[b.k.x] + b.w.y * VO[b.k.y] + b.w.z * VO[b.k.z] + b.w.w * VO[b.k.w];
        let r = P.f0;
        let old = VEL[k];
        VEL[k] = vec2<f32>((1.0 - r) * un + r * (old.x + un - uo),
                           (1.0 - r) * vn + r * (old.y + vn - vo));
    } else {
        VEL[k] = vec2<f32>(un, vn);
    }
}

@compute @workgroup_size(64)
fn apic(@builtin(global_invocation_id) gid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= P.n) { return; }
    let p = POS[k];
    let s = bilinear(P.nx + 1u, P.ny, 0.0, 0.5, p.x, p.y);
    let a0 = U[s.k.x]; let b0 = U[s.k.y]; let c0 = U[s.k.z]; let e0 = U[s.k.w];
    let u = s.w.x * a0 + s.w.y * b0 + s.w.z * c0 + s.w.w * e0;
    let gux = ((b0 - a0) * (1.0 - s.f.y) + (e0 - c0) * s.f.y) * P.inv_dx;
    let guy = ((c0 - a0) * (1.0 - s.f.x) + (e0 - b0) * s.f.x) * P.inv_dx;
    let t = bilinear(P.nx, P.ny + 1u, 0.5, 0.0, p.x, p.y);
    let a1 = V[t.k.x]; let b1 = V[t.k.y]; let c1 = V[t.k.z]; let e1 = V[t.k.w];
    let v = t.w.x * a1 + t.w.y * b1 + t.w.z * c1 + t.w.w * e1;
    let gvx = ((b1 - a1) * (1.0 - t.f.y) + (e1 - c1) * t.f.y) * P.inv_dx;
    let gvy = ((c1 - a1) * (1.0 - t.f.x) + (e1 - b1) * t.f.x) * P.inv_dx;
    VEL[k] = vec2<f32>(u, v);
    AFF[k] = vec4<f32>(gux, guy, gvx, gvy);
}
