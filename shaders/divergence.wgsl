// divergence.wgsl — max |∇·u − target| (1/s) over the liquid cells of the liquid region
// into CTL[CTL_MAXBITS + 1] (cpu/measure.rs liquid_stats, the divergence column).

@group(0) @binding(2) var<storage, read> U: array<f32>;
@group(0) @binding(3) var<storage, read> V: array<f32>;
@group(0) @binding(4) var<storage, read> KIND: array<u32>;
@group(0) @binding(5) var<storage, read> DIVT: array<f32>;

@compute @workgroup_size(1)
fn reset() {
    atomicStore(&CTL[CTL_MAXBITS + 1u], 0u);
}

@compute @workgroup_size(8, 8)
fn divmax(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    if (!in_region(region(CTL_LIQ), id.x, id.y)) { return; }
    let k = cidx(id.x, id.y);
    if (KIND[k] != LIQUID) { return; }
    let d = (U[uidx(id.x + 1u, id.y)] - U[uidx(id.x, id.y)]
           + V[vidx(id.x, id.y + 1u)] - V[vidx(id.x, id.y)]) * P.inv_dx - DIVT[k];
    max_bits(CTL_MAXBITS + 1u, d);
}
