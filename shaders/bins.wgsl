// bins.wgsl — particles binned by cell, deterministically: a counting sort whose
// per-cell segments are then ordered by particle index, which makes it the stable sort of
// src/cpu/bins.rs (same order, same bins) whatever order the atomics ran in.

@group(0) @binding(2) var<storage, read> POS: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> PCELL: array<u32>;
@group(0) @binding(4) var<storage, read_write> COUNT: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> START: array<u32>;   // ncells + 1
@group(0) @binding(6) var<storage, read_write> ORDER: array<u32>;

@compute @workgroup_size(1)
fn bbox_reset() {
    atomicStore(&CTL[CTL_BBOX], BIG);
    atomicStore(&CTL[CTL_BBOX + 1u], 0u);
    atomicStore(&CTL[CTL_BBOX + 2u], BIG);
    atomicStore(&CTL[CTL_BBOX + 3u], 0u);
}

// Cell of each particle, per-cell counts and the particles' cell bounding box.
@compute @workgroup_size(64)
fn count(@builtin(global_invocation_id) gid: vec3<u32>,
         @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= live_n()) { return; }
    let p = POS[k];
    let c = cell_of(p.x, p.y);
    let ci = cidx(c.x, c.y);
    PCELL[k] = ci;
    atomicAdd(&COUNT[ci], 1u);
    atomicMin(&CTL[CTL_BBOX], c.x);
    atomicMax(&CTL[CTL_BBOX + 1u], c.x + 1u);
    atomicMin(&CTL[CTL_BBOX + 2u], c.y);
    atomicMax(&CTL[CTL_BBOX + 3u], c.y + 1u);
}

var<workgroup> totals: array<u32, 256>;

// One workgroup: START = exclusive prefix sum of COUNT (START[ncells] = particles), and
// COUNT becomes the scatter cursor (= START). Each thread scans a contiguous segment.
@compute @workgroup_size(256)
fn scan(@builtin(local_invocation_id) lid: vec3<u32>) {
    let n = P.nx * P.ny;
    let t = lid.x;
    let seg = (n + 255u) / 256u;
    let a = min(t * seg, n);
    let b = min(a + seg, n);
    var s = 0u;
    for (var k = a; k < b; k++) { s += atomicLoad(&COUNT[k]); }
    totals[t] = s;
    workgroupBarrier();
    // Hillis–Steele inclusive scan of the 256 totals
    for (var off = 1u; off < 256u; off = off * 2u) {
        var v = totals[t];
        if (t >= off) { v += totals[t - off]; }
        workgroupBarrier();
        totals[t] = v;
        workgroupBarrier();
    }
    var run = 0u;
    if (t > 0u) { run = totals[t - 1u]; }
    for (var k = a; k < b; k++) {
        let c = atomicLoad(&COUNT[k]);
        START[k] = run;
        atomicStore(&COUNT[k], run);
        run += c;
    }
    if (t == 255u) { START[n] = totals[255]; }
}

// Each particle takes a slot in its cell's segment (order within the segment arbitrary).
@compute @workgroup_size(64)
fn scatter(@builtin(global_invocation_id) gid: vec3<u32>,
           @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= live_n()) { return; }
    let slot = atomicAdd(&COUNT[PCELL[k]], 1u);
    ORDER[slot] = k;
}

// Insertion sort of each cell's segment by particle index: the stable order.
@compute @workgroup_size(8, 8)
fn sort_cells(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    let c = cidx(id.x, id.y);
    let a = START[c];
    let b = START[c + 1u];
    for (var k = a + 1u; k < b; k++) {
        let v = ORDER[k];
        var m = k;
        while (m > a && ORDER[m - 1u] > v) {
            ORDER[m] = ORDER[m - 1u];
            m -= 1u;
        }
        ORDER[m] = v;
    }
}

// Single thread: previous active region := active; active := particle bbox grown by
// P.u0 cells (empty without particles).
@compute @workgroup_size(1)
fn region_final() {
    for (var q = 0u; q < 4u; q++) {
        atomicStore(&CTL[CTL_PREV + q], atomicLoad(&CTL[CTL_ACTIVE + q]));
    }
    let r = region(CTL_BBOX);
    let m = P.u0;
    var o = vec4<u32>(0u, 0u, 0u, 0u);
    if (live_n() > 0u) {
        o = vec4<u32>(select(0u, r.x - m, r.x >= m), min(r.y + m, P.nx),
                      select(0u, r.z - m, r.z >= m), min(r.w + m, P.ny));
    }
    for (var q = 0u; q < 4u; q++) {
        atomicStore(&CTL[CTL_ACTIVE + q], o[q]);
    }
}
