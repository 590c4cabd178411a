// cg_gate.wgsl — opens or closes one CG iteration's dispatches on the device. A single
// thread at the start of each recorded iteration copies the nominal workgroup counts of
// the iteration's dispatches (NOMINAL, 3 words per slot) into their indirect arguments
// (ARGS) while the solve is running (SCAL[6] == 0, cg.wgsl), else writes zeros, so the
// iterations recorded past convergence dispatch no workgroups (the V-cycle included,
// whose kernels do not read the CG's state). P.u0 = slots.

@group(0) @binding(2) var<storage, read> SCAL: array<f32>;
@group(0) @binding(3) var<storage, read_write> ARGS: array<u32>;
@group(0) @binding(4) var<storage, read> NOMINAL: array<u32>;

@compute @workgroup_size(1)
fn gate() {
    let open = SCAL[6] == 0.0;
    for (var k = 0u; k < 3u * P.u0; k++) {
        ARGS[k] = select(0u, NOMINAL[k], open);
    }
}
