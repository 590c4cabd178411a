// classify.wgsl — cell kinds from phi (cpu/mod.rs classify_cells) and the liquid region.

@group(0) @binding(2) var<storage, read> PHI: array<f32>;
@group(0) @binding(3) var<storage, read> SOLIDM: array<u32>;
@group(0) @binding(4) var<storage, read_write> KIND: array<u32>;

// Single thread: empty liquid bounding box accumulator.
@compute @workgroup_size(1)
fn liq_reset() {
    atomicStore(&CTL[CTL_LIQACC], BIG);
    atomicStore(&CTL[CTL_LIQACC + 1u], 0u);
    atomicStore(&CTL[CTL_LIQACC + 2u], BIG);
    atomicStore(&CTL[CTL_LIQACC + 3u], 0u);
}

// Solid stays solid; phi < 0 → liquid; else air; inside the active region only.
@compute @workgroup_size(8, 8)
fn classify(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    if (!in_region(region(CTL_ACTIVE), id.x, id.y)) { return; }
    let k = cidx(id.x, id.y);
    var kind = AIR;
    if (SOLIDM[k] != 0u) {
        kind = SOLID;
    } else if (PHI[k] < 0.0) {
        kind = LIQUID;
        atomicMin(&CTL[CTL_LIQACC], id.x);
        atomicMax(&CTL[CTL_LIQACC + 1u], id.x + 1u);
        atomicMin(&CTL[CTL_LIQACC + 2u], id.y);
        atomicMax(&CTL[CTL_LIQACC + 3u], id.y + 1u);
    }
    KIND[k] = kind;
}

// Single thread: the liquid region, or (0, 0, 0, 0) when there is no liquid.
@compute @workgroup_size(1)
fn liq_final() {
    let r = region(CTL_LIQACC);
    var o = r;
    if (r.y == 0u) { o = vec4<u32>(0u, 0u, 0u, 0u); }
    atomicStore(&CTL[CTL_LIQ], o.x);
    atomicStore(&CTL[CTL_LIQ + 1u], o.y);
    atomicStore(&CTL[CTL_LIQ + 2u], o.z);
    atomicStore(&CTL[CTL_LIQ + 3u], o.w);
}
