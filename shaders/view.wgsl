// The interactive view's drawing (src/view/render.rs): the liquid from the level set as a
// smooth anti-aliased surface coloured by speed (or pressure), plus optional layers.
//
// Inputs are read-only storage buffers in the GPU backend's layout (src/gpu/buffers.rs):
// cell fields nx*ny (f32; kinds as u32 codes 0 air, 1 liquid, 2 solid), u (nx+1)*ny,
// v nx*(ny+1), particle positions as vec2<f32>. The pass's viewport is the domain's
// rectangle on the target, so NDC [-1, 1]^2 is the box [0, W] x [0, H] (y up).

struct Params {
    nx: u32,
    ny: u32,
    np: u32,
    layers: u32,
    dx: f32,
    speed_max: f32,
    pressure_max: f32,
    contour: f32,
    arrow_stride: u32,
    arrows_x: u32,
    arrow_scale: f32,
    point_px: f32,
    view_px: vec2<f32>,
    srgb: u32,
    // the level set's narrow band (m): phi is a distance within it and ±band beyond
    band: f32,
}

const L_SURFACE: u32 = 1u;
const L_CELLS: u32 = 2u;
const L_PARTICLES: u32 = 4u;
const L_ARROWS: u32 = 8u;
const L_PRESSURE: u32 = 16u;
const L_CONTOURS: u32 = 32u;
const L_SOLIDS: u32 = 64u;
const L_PHI: u32 = 128u;

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> phi: array<f32>;
@group(0) @binding(2) var<storage, read> kinds: array<u32>;
@group(0) @binding(3) var<storage, read> pressure: array<f32>;
@group(0) @binding(4) var<storage, read> u: array<f32>;
@group(0) @binding(5) var<storage, read> v: array<f32>;
@group(0) @binding(6) var<storage, read> pos: array<vec2<f32>>;

const AIR: vec3<f32> = vec3<f32>(0.878, 0.890, 0.910);
const WALL: vec3<f32> = vec3<f32>(0.149, 0.173, 0.220);
const SOLID: vec3<f32> = vec3<f32>(0.376, 0.314, 0.259);
const OUTLINE: vec3<f32> = vec3<f32>(0.063, 0.086, 0.141);
const CELL: vec3<f32> = vec3<f32>(0.247, 0.475, 0.851);

fn has(bit: u32) -> bool {
    return (P.layers & bit) != 0u;
}

fn width_m() -> f32 {
    return f32(P.nx) * P.dx;
}

fn height_m() -> f32 {
    return f32(P.ny) * P.dx;
}

// Viridis at 8 points (as src/render.rs), linear interpolation between them.
fn viridis(t_in: f32) -> vec3<f32> {
    var c = array<vec3<f32>, 8>(
        vec3<f32>(68.0, 1.0, 84.0),
        vec3<f32>(70.0, 50.0, 126.0),
        vec3<f32>(54.0, 92.0, 141.0),
        vec3<f32>(39.0, 127.0, 142.0),
        vec3<f32>(31.0, 161.0, 135.0),
        vec3<f32>(74.0, 193.0, 109.0),
        vec3<f32>(160.0, 218.0, 57.0),
        vec3<f32>(253.0, 231.0, 37.0),
    );
    let t = clamp(t_in, 0.0, 1.0) * 7.0;
    let k = min(u32(floor(t)), 6u);
    return mix(c[k], c[k + 1u], t - f32(k)) / 255.0;
}

// Diverging blue - white - red; t in [-1, 1].
fn diverging(t_in: f32) -> vec3<f32> {
    let t = clamp(t_in, -1.0, 1.0);
    let blue = vec3<f32>(0.230, 0.299, 0.754);
    let white = vec3<f32>(0.865, 0.865, 0.865);
    let red = vec3<f32>(0.706, 0.016, 0.150);
    if t < 0.0 {
        return mix(white, blue, -t);
    }
    return mix(white, red, t);
}

// Bilinear sample of a w x h field whose sample (0, 0) sits at (ox, oy) cells; (gx, gy) in
// cells; clamped at the edges. `which`: 0 phi, 1 pressure, 2 u, 3 v.
fn fetch(which: u32, k: u32) -> f32 {
    switch which {
        case 0u: { return phi[k]; }
        case 1u: { return pressure[k]; }
        case 2u: { return u[k]; }
        default: { return v[k]; }
    }
}

fn bilinear(which: u32, w: u32, h: u32, ox: f32, oy: f32, gx: f32, gy: f32) -> f32 {
    let fx = clamp(gx - ox, 0.0, f32(w - 1u));
    let fy = clamp(gy - oy, 0.0, f32(h - 1u));
    let i0 = min(u32(floor(fx)), w - 1u);
    let j0 = min(u32(floor(fy)), h - 1u);
    let i1 = min(i0 + 1u, w - 1u);
    let j1 = min(j0 + 1u, h - 1u);
    let sx = fx - f32(i0);
    let sy = fy - f32(j0);
    let a = mix(fetch(which, j0 * w + i0), fetch(which, j0 * w + i1), sx);
    let b = mix(fetch(which, j1 * w + i0), fetch(which, j1 * w + i1), sx);
    return mix(a, b, sy);
}

fn phi_at(p: vec2<f32>) -> f32 {
    let g = p / P.dx;
    return bilinear(0u, P.nx, P.ny, 0.5, 0.5, g.x, g.y);
}

fn vel_at(p: vec2<f32>) -> vec2<f32> {
    let g = p / P.dx;
    return vec2<f32>(
        bilinear(2u, P.nx + 1u, P.ny, 0.0, 0.5, g.x, g.y),
        bilinear(3u, P.nx, P.ny + 1u, 0.5, 0.0, g.x, g.y),
    );
}

fn kind_at(p: vec2<f32>) -> u32 {
    let i = min(u32(max(floor(p.x / P.dx), 0.0)), P.nx - 1u);
    let j = min(u32(max(floor(p.y / P.dx), 0.0)), P.ny - 1u);
    return kinds[j * P.nx + i];
}

fn encode(c: vec3<f32>) -> vec3<f32> {
    if P.srgb == 0u {
        return c;
    }
    // the target converts linear -> sRGB: hand it linear values
    let lo = c / 12.92;
    let hi = pow((c + 0.055) / 1.055, vec3<f32>(2.4));
    return select(hi, lo, c <= vec3<f32>(0.04045));
}

struct FieldOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
}

// One triangle covering the viewport.
@vertex
fn vs_field(@builtin(vertex_index) vi: u32) -> FieldOut {
    let x = f32((vi << 1u) & 2u) * 2.0 - 1.0;
    let y = f32(vi & 2u) * 2.0 - 1.0;
    var o: FieldOut;
    o.clip = vec4<f32>(x, y, 0.0, 1.0);
    o.uv = vec2<f32>(x, y) * 0.5 + 0.5;
    return o;
}

@fragment
fn fs_field(in: FieldOut) -> @location(0) vec4<f32> {
    let p = in.uv * vec2<f32>(width_m(), height_m());
    let d = phi_at(p);
    // one pixel in metres and in uv: from the viewport, not from derivatives (phi is a
    // signed distance, |grad phi| ~ 1, so a pixel of distance is a pixel of phi)
    let px_m = width_m() / P.view_px.x;
    let aa = max(px_m, 1e-7);
    let cspace = max(P.contour, 1e-6);
    let fc = d / cspace;
    let afc = aa / cspace;
    let duv = 1.0 / P.view_px;

    let kind = kind_at(p);
    let speed = length(vel_at(p));
    var liquid = viridis(speed / max(P.speed_max, 1e-6));
    if has(L_PRESSURE) {
        let pr = bilinear(1u, P.nx, P.ny, 0.5, 0.5, p.x / P.dx, p.y / P.dx);
        liquid = diverging(pr / max(P.pressure_max, 1e-6));
    }

    var col = AIR;
    if has(L_PHI) {
        // the band spans the colour map; beyond it phi is ±band (or the far value)
        col = mix(col, diverging(d / P.band), 0.55);
    }
    if has(L_CELLS) && kind == 1u {
        // blocky cells, with a faint edge so single cells read as cells
        let g = fract(p / P.dx);
        let e = min(min(g.x, 1.0 - g.x), min(g.y, 1.0 - g.y));
        let edge = 1.0 - smoothstep(0.0, 0.06, e);
        col = mix(col, mix(CELL, OUTLINE, 0.35 * edge), 0.55);
    }
    if has(L_SURFACE) {
        // coverage over ~1 pixel of the interpolated signed distance
        let cov = 1.0 - smoothstep(-0.5 * aa, 0.5 * aa, d);
        col = mix(col, liquid, cov);
        let line = 1.0 - smoothstep(0.5 * aa, 1.5 * aa, abs(d));
        col = mix(col, OUTLINE, 0.45 * line);
    } else if has(L_PRESSURE) && kind == 1u {
        col = liquid;
    }
    // contours only inside the band: beyond it phi is flat at ±band, not a distance
    if has(L_CONTOURS) && abs(d) < P.band {
        let dist_px = abs(fract(fc + 0.5) - 0.5) / afc;
        let line = 1.0 - smoothstep(0.5, 1.5, dist_px);
        let zero = abs(fc) < 0.5;
        col = mix(col, OUTLINE, select(0.5 * line, 0.0, zero));
    }
    if has(L_SOLIDS) {
        if kind == 2u {
            col = SOLID;
        }
        // the box walls: a 2-pixel frame
        let bx = min(in.uv.x, 1.0 - in.uv.x) / duv.x;
        let by = min(in.uv.y, 1.0 - in.uv.y) / duv.y;
        let frame = 1.0 - smoothstep(1.5, 2.5, min(bx, by));
        col = mix(col, WALL, frame);
    }
    return vec4<f32>(encode(col), 1.0);
}

struct PointOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) local: vec2<f32>,
}

fn corner(vi: u32) -> vec2<f32> {
    var c = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    return c[vi];
}

fn to_ndc(p: vec2<f32>) -> vec2<f32> {
    return p / vec2<f32>(width_m(), height_m()) * 2.0 - 1.0;
}

// One quad per particle (instanced), a disc of point_px pixels radius.
@vertex
fn vs_particle(@builtin(vertex_index) vi: u32, @builtin(instance_index) ii: u32) -> PointOut {
    let c = corner(vi);
    let ndc = to_ndc(pos[ii]) + c * P.point_px / P.view_px * 2.0;
    var o: PointOut;
    o.clip = vec4<f32>(ndc, 0.0, 1.0);
    o.local = c;
    return o;
}

@fragment
fn fs_particle(in: PointOut) -> @location(0) vec4<f32> {
    let r = length(in.local);
    let a = 1.0 - smoothstep(0.7, 1.0, r);
    let c = mix(vec3<f32>(0.97, 0.98, 1.0), OUTLINE, smoothstep(0.35, 0.8, r));
    return vec4<f32>(encode(c), 0.8 * a);
}

struct ArrowOut {
    @builtin(position) clip: vec4<f32>,
}

// One arrow per arrow_stride x arrow_stride block (instanced): a shaft quad and a head
// triangle (9 vertices), from the block centre along the interpolated velocity; blocks
// outside the liquid collapse to nothing.
@vertex
fn vs_arrow(@builtin(vertex_index) vi: u32, @builtin(instance_index) ii: u32) -> ArrowOut {
    let s = f32(P.arrow_stride);
    let bx = f32(ii % P.arrows_x);
    let by = f32(ii / P.arrows_x);
    let base = (vec2<f32>(bx, by) + 0.5) * s * P.dx;
    let vel = vel_at(base);
    let len_m = min(length(vel) * P.arrow_scale, 1.5 * s * P.dx);
    var o: ArrowOut;
    o.clip = vec4<f32>(0.0, 0.0, 0.0, 1.0);
    if base.y > height_m() || phi_at(base) > 0.0 || len_m < 1e-6 {
        return o;
    }
    let t = normalize(vel);
    let n = vec2<f32>(-t.y, t.x);
    let m_per_px = width_m() / P.view_px.x;
    let hw = 0.75 * m_per_px;
    let head = min(0.35 * len_m, 6.0 * m_per_px);
    let hh = max(2.5 * hw, 0.35 * head);
    var q = array<vec2<f32>, 9>(
        vec2<f32>(0.0, -hw), vec2<f32>(len_m - head, -hw), vec2<f32>(len_m - head, hw),
        vec2<f32>(0.0, -hw), vec2<f32>(len_m - head, hw), vec2<f32>(0.0, hw),
        vec2<f32>(len_m - head, -hh), vec2<f32>(len_m, 0.0), vec2<f32>(len_m - head, hh),
    );
    let l = q[vi];
    o.clip = vec4<f32>(to_ndc(base + t * l.x + n * l.y), 0.0, 1.0);
    return o;
}

@fragment
fn fs_arrow(in: ArrowOut) -> @location(0) vec4<f32> {
    return vec4<f32>(encode(vec3<f32>(0.05, 0.05, 0.08)), 0.85);
}
