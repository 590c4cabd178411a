// reseed_keep.wgsl — reseeding's stream compaction: the particles reseed.wgsl kept, in
// their order, to the front of the destination arrays. KEEP holds the inclusive prefix
// sum of the keep flags (scan.wgsl), so particle k is kept when KEEP[k] exceeds its
// predecessor's and goes to KEEP[k] − 1.

@group(0) @binding(2) var<storage, read> POS: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read> VEL: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read> AFF: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> KEEP: array<u32>;
@group(0) @binding(6) var<storage, read_write> DPOS: array<vec2<f32>>;
@group(0) @binding(7) var<storage, read_write> DVEL: array<vec2<f32>>;
@group(0) @binding(8) var<storage, read_write> DAFF: array<vec4<f32>>;

// P.n = particles, P.u0: bit 0 = velocities, bit 1 = APIC matrices.
@compute @workgroup_size(64)
fn keep(@builtin(global_invocation_id) gid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= P.n) { return; }
    let incl = KEEP[k];
    var prev = 0u;
    if (k > 0u) { prev = KEEP[k - 1u]; }
    if (incl == prev) { return; }
    let d = incl - 1u;
    DPOS[d] = POS[k];
    if ((P.u0 & 1u) != 0u) { DVEL[d] = VEL[k]; }
    if ((P.u0 & 2u) != 0u) { DAFF[d] = AFF[k]; }
}
