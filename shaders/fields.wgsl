// fields.wgsl — face-field stencils: forces, extrapolation layers, mask resets, max |u|.
// One dispatch per component: P.mode = 0 (u faces) or 1 (v faces); thread (i, j) = face.

@group(0) @binding(2) var<storage, read_write> F: array<f32>;   // field (dst)
@group(0) @binding(3) var<storage, read_write> M: array<u32>;   // mask (dst)
@group(0) @binding(4) var<storage, read> G: array<f32>;         // field (src)
@group(0) @binding(5) var<storage, read> N: array<u32>;         // mask (src / base)

// u += a·dt on every non-solid face of the active window (cpu/mod.rs apply_forces).
// P.f0 = a·dt (m/s), N = the static base mask.
@compute @workgroup_size(8, 8)
fn forces(@builtin(global_invocation_id) id: vec3<u32>) {
    let c = P.mode;
    let w = face_w(c);
    if (id.x >= w || id.y >= face_h(c)) { return; }
    let win = face_window(c, region(CTL_ACTIVE));
    if (!in_region(win, id.x, id.y)) { return; }
    let k = id.y * w + id.x;
    if (N[k] != FIXED) {
        F[k] = F[k] + P.f0;
    }
}

// One Jacobi layer of the extrapolation (cpu/extrapolate.rs): every UNKNOWN face of the
// window with VALID 4-neighbours takes their mean and becomes VALID. Reads G/N, writes
// F/M; outside the window the field is copied.
@compute @workgroup_size(8, 8)
fn extrap_layer(@builtin(global_invocation_id) id: vec3<u32>) {
    let c = P.mode;
    let w = face_w(c);
    let h = face_h(c);
    if (id.x >= w || id.y >= h) { return; }
    let k = id.y * w + id.x;
    let win = face_window(c, region(CTL_ACTIVE));
    F[k] = G[k];
    M[k] = N[k];
    if (!in_region(win, id.x, id.y) || N[k] != UNKNOWN) { return; }
    var sum = 0.0;
    var n = 0u;
    if (id.x > 0u && N[k - 1u] == VALID) { sum += G[k - 1u]; n += 1u; }
    if (id.x + 1u < w && N[k + 1u] == VALID) { sum += G[k + 1u]; n += 1u; }
    if (id.y > 0u && N[k - w] == VALID) { sum += G[k - w]; n += 1u; }
    if (id.y + 1u < h && N[k + w] == VALID) { sum += G[k + w]; n += 1u; }
    if (n > 0u) {
        F[k] = sum / f32(n);
        M[k] = VALID;
    }
}

// Faces the layers did not reach carry no stale velocity (inside the active window).
@compute @workgroup_size(8, 8)
fn zero_unknown(@builtin(global_invocation_id) id: vec3<u32>) {
    let c = P.mode;
    let w = face_w(c);
    if (id.x >= w || id.y >= face_h(c)) { return; }
    let win = face_window(c, region(CTL_ACTIVE));
    let k = id.y * w + id.x;
    if (in_region(win, id.x, id.y) && M[k] == UNKNOWN) {
        F[k] = 0.0;
    }
}

// max |F| over the active window into CTL[CTL_MAXBITS] (cpu/mod.rs max_speed).
@compute @workgroup_size(8, 8)
fn max_abs(@builtin(global_invocation_id) id: vec3<u32>) {
    let c = P.mode;
    let w = face_w(c);
    if (id.x >= w || id.y >= face_h(c)) { return; }
    let win = face_window(c, region(CTL_ACTIVE));
    if (in_region(win, id.x, id.y)) {
        max_bits(CTL_MAXBITS, G[id.y * w + id.x]);
    }
}

// max |G[k]| over the first P.n values (particle velocities, two per particle) into
// CTL[CTL_MAXBITS]; P.n may be an upper bound while a reseeding's count is pending, the
// live count is CTL[CTL_NP].
@compute @workgroup_size(64)
fn max_abs_values(@builtin(global_invocation_id) gid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= min(P.n, 2u * atomicLoad(&CTL[CTL_NP]))) { return; }
    max_bits(CTL_MAXBITS, G[k]);
}

// Single thread: clears a frame's deferred-check words (CTL_FRAME_SPEED .. CTL_RD_MAX).
@compute @workgroup_size(1)
fn checks_reset() {
    for (var w = CTL_FRAME_SPEED; w <= CTL_RD_MAX; w++) {
        atomicStore(&CTL[w], 0u);
    }
}

// Single thread: folds the max reduction just done (a substep's starting speed) into the
// frame's largest (both f32 bits of values >= 0, so the u32 order is the f32 order).
@compute @workgroup_size(1)
fn speed_fold() {
    atomicMax(&CTL[CTL_FRAME_SPEED], atomicLoad(&CTL[CTL_MAXBITS]));
}

// Single thread, after a level set's recorded redistancing chunks: the last one changed a
// value (no confirmed fixed point) -> flag it; the chunks this build opened -> the frame's
// most.
@compute @workgroup_size(1)
fn ls_note() {
    if (atomicLoad(&CTL[CTL_CHANGED]) != 0u) {
        atomicStore(&CTL[CTL_LS_OPEN], 1u);
    }
    atomicMax(&CTL[CTL_RD_MAX], atomicLoad(&CTL[CTL_RD_CHUNKS]));
}

// Single thread: CTL[CTL_MAXBITS] = 0 before a max reduction.
@compute @workgroup_size(1)
fn max_reset() {
    atomicStore(&CTL[CTL_MAXBITS], 0u);
}
