// scan.wgsl — inclusive prefix sum of DATA[0..P.n] (u32) in place, for any length: blocks
// of SCAN_BLOCK elements are scanned locally (their totals into SUMS), one workgroup scans
// the P.u0 block totals, then every block but the first adds its predecessors' total.
// Integer sums, so the result does not depend on the order the work ran in.

@group(0) @binding(2) var<storage, read_write> DATA: array<u32>;
@group(0) @binding(3) var<storage, read_write> SUMS: array<u32>;

const SCAN_PER: u32 = 16u;      // elements per thread
const SCAN_BLOCK: u32 = 4096u;  // elements per workgroup (256 threads)

var<workgroup> tot: array<u32, 256>;

// Hillis–Steele inclusive scan of tot[0..256]; every thread calls it.
fn scan_tot(t: u32) {
    for (var off = 1u; off < 256u; off = off * 2u) {
        var v = tot[t];
        if (t >= off) { v += tot[t - off]; }
        workgroupBarrier();
        tot[t] = v;
        workgroupBarrier();
    }
}

// Block-local inclusive scan; SUMS[block] = the block's total.
@compute @workgroup_size(256)
fn scan_local(@builtin(local_invocation_index) t: u32, @builtin(workgroup_id) wid: vec3<u32>,
         @builtin(num_workgroups) nwg: vec3<u32>) {
    let blk = wid.y * nwg.x + wid.x;
    let a = min(blk * SCAN_BLOCK + t * SCAN_PER, P.n);
    let b = min(a + SCAN_PER, P.n);
    var s = 0u;
    for (var k = a; k < b; k++) {
        s += DATA[k];
        DATA[k] = s;
    }
    tot[t] = s;
    workgroupBarrier();
    scan_tot(t);
    var off = 0u;
    if (t > 0u) { off = tot[t - 1u]; }
    for (var k = a; k < b; k++) { DATA[k] += off; }
    if (t == 255u && blk * SCAN_BLOCK < P.n) { SUMS[blk] = tot[255]; }
}

// One workgroup: inclusive scan of SUMS[0..P.u0], each thread a contiguous segment.
@compute @workgroup_size(256)
fn scan_sums(@builtin(local_invocation_index) t: u32) {
    let n = P.u0;
    let seg = (n + 255u) / 256u;
    let a = min(t * seg, n);
    let b = min(a + seg, n);
    var s = 0u;
    for (var k = a; k < b; k++) { s += SUMS[k]; }
    tot[t] = s;
    workgroupBarrier();
    scan_tot(t);
    var run = 0u;
    if (t > 0u) { run = tot[t - 1u]; }
    for (var k = a; k < b; k++) {
        run += SUMS[k];
        SUMS[k] = run;
    }
}

// Every block after the first adds the inclusive total of the blocks before it.
@compute @workgroup_size(256)
fn scan_add(@builtin(local_invocation_index) t: u32, @builtin(workgroup_id) wid: vec3<u32>,
       @builtin(num_workgroups) nwg: vec3<u32>) {
    let blk = wid.y * nwg.x + wid.x;
    if (blk == 0u || blk * SCAN_BLOCK >= P.n) { return; }
    let off = SUMS[blk - 1u];
    let a = min(blk * SCAN_BLOCK + t * SCAN_PER, P.n);
    let b = min(a + SCAN_PER, P.n);
    for (var k = a; k < b; k++) { DATA[k] += off; }
}
