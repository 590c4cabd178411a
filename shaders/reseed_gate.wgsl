// reseed_gate.wgsl — after a reseeding's additions (one thread): the new particle count
// into CTL_NP (P.n = the count before), so the re-sort and the measures that follow run
// before the host reads the counts; and the re-sort's indirect arguments — (1, 1, 1),
// (P.u0, P.u1, 1) for the particles, (P.u2, P.u3, 1) for the grid — or all zero
// workgroups when nothing was added or removed (the particles are still sorted).

@group(0) @binding(2) var<storage, read_write> ARGS: array<u32>;

@compute @workgroup_size(1)
fn gate() {
    let removed = atomicLoad(&CTL[CTL_RS_REMOVED]);
    let added = atomicLoad(&CTL[CTL_RS_ADDED]);
    atomicStore(&CTL[CTL_NP], P.n - removed + added);
    let on = select(0u, 1u, removed != 0u || added != 0u);
    let g = array<vec3<u32>, 3>(vec3<u32>(1u, 1u, 1u), vec3<u32>(P.u0, P.u1, 1u),
                                vec3<u32>(P.u2, P.u3, 1u));
    for (var s = 0u; s < 3u; s++) {
        ARGS[4u * s] = g[s].x * on;
        ARGS[4u * s + 1u] = g[s].y * on;
        ARGS[4u * s + 2u] = 1u;
        ARGS[4u * s + 3u] = 0u;
    }
}
