// reseed.wgsl — reseeding's per-cell pass (cpu/maintain.rs reseed_particles), one thread
// per cell over the bins (POS sorted by cell, START the cells' segment starts): a cell
// holding more than P.u1 particles is thinned to P.u1 (thin_cell: repeatedly the particle
// of the closest pair with the higher index, O(n²) per removal); a deep liquid cell
// (phi ≤ −dx) inside the particles' bounding box holding fewer than P.u2 is sparse.
// Outputs: KEEP[k] = 1 for every particle kept, 0 for the thinned ones (scanned next into
// the kept particles' destinations); CELLN[c] = the sparse cell's count, else BIG; WANT,
// P.u2 planes of nx·ny (plane v = cells holding v particles, column-major i·ny + j so the
// planes in order are the CPU's (count, i, j) order), the particles a sparse cell asks for
// (n₀ − n) and 0 elsewhere (scanned next into the additions' offsets); CTL_RS_REMOVED +=
// the particles thinned.

@group(0) @binding(2) var<storage, read> POS: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read> START: array<u32>;
@group(0) @binding(4) var<storage, read> PHI: array<f32>;
@group(0) @binding(5) var<storage, read> KINDS: array<u32>;
@group(0) @binding(6) var<storage, read_write> KEEP: array<u32>;
@group(0) @binding(7) var<storage, read_write> CELLN: array<u32>;
@group(0) @binding(8) var<storage, read_write> WANT: array<u32>;

// P.u0 = n₀, P.u1 = high, P.u2 = low.
@compute @workgroup_size(8, 8)
fn mark(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    let i = id.x;
    let j = id.y;
    let c = cidx(i, j);
    let a = START[c];
    let b = START[c + 1u];
    let n = b - a;
    for (var k = a; k < b; k++) { KEEP[k] = 1u; }
    var sparse_n = BIG;
    if (n > P.u1) {
        // thin_cell: the alive set is the KEEP flags of the segment, in index order
        var alive = n;
        while (alive > P.u1) {
            var best = bitcast<f32>(0x7f800000u);
            var victim = BIG;
            for (var p = a; p < b; p++) {
                if (KEEP[p] == 0u) { continue; }
                if (victim == BIG) { victim = p; }  // the CPU's default: the first alive one
                let pp = POS[p];
                for (var q = p + 1u; q < b; q++) {
                    if (KEEP[q] == 0u) { continue; }
                    let e = pp - POS[q];
                    let d = e.x * e.x + e.y * e.y;
                    if (d < best) {
                        best = d;
                        victim = q;
                    }
                }
            }
            KEEP[victim] = 0u;
            alive -= 1u;
        }
        atomicAdd(&CTL[CTL_RS_REMOVED], n - P.u1);
    } else if (in_region(region(CTL_BBOX), i, j) && n < P.u2 && KINDS[c] == LIQUID
               && PHI[c] <= -P.dx) {
        sparse_n = n;
    }
    CELLN[c] = sparse_n;
    let cells = P.nx * P.ny;
    let cm = i * P.ny + j;
    for (var v = 0u; v < P.u2; v++) {
        WANT[v * cells + cm] = select(0u, P.u0 - n, v == sparse_n);
    }
}
