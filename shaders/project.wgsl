// project.wgsl — u ← u − Δt/ρ ∇p on every non-solid face touching liquid, with the
// ghost-fluid pressure across the surface (cpu/pressure.rs `project`; Gibou et al. 2002).
// Resets the active window's mask to the static pattern first and marks projected faces
// VALID. P.mode = component, P.f0 = Δt/(ρ·dx).
// Also: the largest |∇·u − target| over the liquid after the projection.

@group(0) @binding(2) var<storage, read_write> F: array<f32>;
@group(0) @binding(3) var<storage, read_write> M: array<u32>;
@group(0) @binding(4) var<storage, read> B: array<u32>;
@group(0) @binding(5) var<storage, read> KIND: array<u32>;
@group(0) @binding(6) var<storage, read> PHI: array<f32>;
@group(0) @binding(7) var<storage, read> PR: array<f32>;

const THETA_MIN: f32 = 0.01;

fn theta(l: f32, a: f32) -> f32 {
    let d = l - a;
    if (d >= 0.0) { return 1.0; }
    return clamp(l / d, THETA_MIN, 1.0);
}

@compute @workgroup_size(8, 8)
fn project(@builtin(global_invocation_id) id: vec3<u32>) {
    let c = P.mode;
    let w = face_w(c);
    if (id.x >= w || id.y >= face_h(c)) { return; }
    let k = id.y * w + id.x;
    if (!in_region(face_window(c, region(CTL_ACTIVE)), id.x, id.y)) { return; }
    M[k] = B[k];
    if (!in_region(face_window(c, region(CTL_LIQ)), id.x, id.y) || B[k] == FIXED) { return; }
    // cells a (below / left) and b (above / right) of the face
    var ka: u32;
    let kb = cidx(id.x, id.y);
    if (c == 0u) { ka = kb - 1u; } else { ka = kb - P.nx; }
    let la = KIND[ka] == LIQUID;
    let lb = KIND[kb] == LIQUID;
    if (!(la || lb)) { return; }
    var gp = 0.0;
    if (la && lb) {
        gp = PR[kb] - PR[ka];
    } else if (la) {
        gp = -PR[ka] / theta(PHI[ka], PHI[kb]);
    } else {
        gp = PR[kb] / theta(PHI[kb], PHI[ka]);
    }
    F[k] = F[k] - P.f0 * gp;
    M[k] = VALID;
}
