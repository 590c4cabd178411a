// permute.wgsl — DST[k] = SRC[ORDER[k]] for one particle array of P.mode floats per
// particle (2: positions or velocities, 4: APIC matrices).

@group(0) @binding(2) var<storage, read> ORDER: array<u32>;
@group(0) @binding(3) var<storage, read> SRC: array<f32>;
@group(0) @binding(4) var<storage, read_write> DST: array<f32>;

@compute @workgroup_size(64)
fn permute(@builtin(global_invocation_id) gid: vec3<u32>,
           @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= live_n()) { return; }
    let m = P.mode;
    let s = ORDER[k];
    for (var c = 0u; c < m; c++) {
        DST[k * m + c] = SRC[s * m + c];
    }
}
