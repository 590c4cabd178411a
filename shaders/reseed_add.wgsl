// reseed_add.wgsl — reseeding's additions (cpu/maintain.rs reseed_particles): every sparse
// cell (CELLN[c] = its count n, else BIG) gets min(n₀ − n, what the budget has left after
// the sparse cells before it in (count, i, j) order) stratified, seeded-jittered particles,
// appended after the kept ones in that order, with the grid's bilinear velocity (and, for
// APIC, its gradient), as the CPU computes them. WANT is the inclusive prefix sum of the
// cells' wants in that order (reseed.wgsl, scan.wgsl), so the wants before a cell are
// WANT[its slot] − its want and its first addition goes to kept + min(that, budget).
//
// The jitter is the CPU's 64-bit splitmix `hash01`, emulated on (lo, hi) u32 pairs, and the
// stratum division (a + jitter)/s is done in integers, correctly rounded as the CPU's f32
// division: the positions are bit-identical to the CPU's.

@group(0) @binding(2) var<storage, read> CELLN: array<u32>;
@group(0) @binding(3) var<storage, read> WANT: array<u32>;
@group(0) @binding(4) var<storage, read> U: array<f32>;
@group(0) @binding(5) var<storage, read> V: array<f32>;
@group(0) @binding(6) var<storage, read_write> DPOS: array<vec2<f32>>;
@group(0) @binding(7) var<storage, read_write> DVEL: array<vec2<f32>>;
@group(0) @binding(8) var<storage, read_write> DAFF: array<vec4<f32>>;

// ---- 64-bit integers as vec2<u32>(lo, hi), wrapping ----

// Full 64-bit product of two u32 (16-bit limbs).
fn mul32(x: u32, y: u32) -> vec2<u32> {
    let x0 = x & 0xffffu;
    let x1 = x >> 16u;
    let y0 = y & 0xffffu;
    let y1 = y >> 16u;
    let p00 = x0 * y0;
    let p01 = x0 * y1;
    let p10 = x1 * y0;
    let p11 = x1 * y1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    let lo = (p00 & 0xffffu) | (mid << 16u);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(lo, hi);
}

// a·b mod 2⁶⁴.
fn mul64(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let p = mul32(a.x, b.x);
    return vec2<u32>(p.x, p.y + a.x * b.y + a.y * b.x);
}

// z >> n and z << n for 0 < n < 32.
fn shr64(z: vec2<u32>, n: u32) -> vec2<u32> {
    return vec2<u32>((z.x >> n) | (z.y << (32u - n)), z.y >> n);
}
fn shl64(z: vec2<u32>, n: u32) -> vec2<u32> {
    return vec2<u32>(z.x << n, (z.y << n) | (z.x >> (32u - n)));
}

// cpu/maintain.rs hash01: a reproducible number in [0, 1) from a 64-bit key.
fn hash01_64(seed: vec2<u32>, key: vec2<u32>) -> f32 {
    var z = seed ^ mul64(key, vec2<u32>(0x7F4A7C15u, 0x9E3779B9u));
    z = mul64(z ^ shr64(z, 30u), vec2<u32>(0x1CE4E5B9u, 0xBF58476Du));
    z = mul64(z ^ shr64(z, 27u), vec2<u32>(0x133111EBu, 0x94D049BBu));
    z = z ^ shr64(z, 31u);
    // (z >> 40) / 2^24, built from its bits (exact)
    return f32(z.y >> 8u) * (1.0 / 16777216.0);
}

// t / s correctly rounded (round to nearest, ties to even) as IEEE f32 division, for a
// finite t ≥ 0 and an integer 1 ≤ s ≤ 256, in integer arithmetic (WGSL's f32 division may
// be off by ulps on a device).
fn div_small(t: f32, s: u32) -> f32 {
    let bits = bitcast<u32>(t);
    let e = bits >> 23u;
    if (s == 1u || e == 0u) {
        // t itself, or 0 / a subnormal (not produced here): the plain division
        return t / f32(s);
    }
    let m = (bits & 0x7fffffu) | 0x800000u;  // t = m · 2^(e − 150), 2²³ ≤ m < 2²⁴
    var k = 32u - countLeadingZeros(s - 1u);  // 2^(k−1) < s ≤ 2^k
    var q = (m << k) / s;
    if (q >= 0x1000000u) {
        k -= 1u;
        q = (m << k) / s;
    }
    // 2²³ ≤ q < 2²⁴: the quotient m·2^k/s truncated to 24 bits; round on the remainder
    let r = (m << k) - q * s;
    if (2u * r > s || (2u * r == s && (q & 1u) == 1u)) { q += 1u; }
    var be = e - k;  // biased exponent of q·2^(e − 150 − k) with q in [2²³, 2²⁴)
    if (q == 0x1000000u) {
        q = 0x800000u;
        be += 1u;
    }
    return bitcast<f32>((be << 23u) | (q & 0x7fffffu));
}

// P.n = particles before reseeding (len), P.u0 = n₀, P.u1 = s (strata per axis),
// P.u2: bit 0 = velocities, bit 1 = APIC matrices; P.u3 = target count; P.u4, P.u5 = the
// seed (lo, hi); P.u6, P.u7 = frame << 48 (lo, hi).
@compute @workgroup_size(8, 8)
fn add(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) { return; }
    let i = id.x;
    let j = id.y;
    let c = cidx(i, j);
    let nn = CELLN[c];
    if (nn == BIG) { return; }
    let want = P.u0 - nn;
    let before = WANT[nn * P.nx * P.ny + i * P.ny + j] - want;
    let removed = atomicLoad(&CTL[CTL_RS_REMOVED]);
    let len = P.n;
    var budget = 0u;
    if (P.u3 + removed > len) { budget = P.u3 + removed - len; }
    if (before >= budget) { return; }
    let grant = min(want, budget - before);
    atomicAdd(&CTL[CTL_RS_ADDED], grant);
    let base = len - removed + before;
    let s = P.u1;
    let seed = vec2<u32>(P.u4, P.u5);
    // ((((frame << 20) ^ j) << 20 ^ i) << 8) ^ q = frame << 48 ^ j << 28 ^ i << 8 ^ q
    let kc = vec2<u32>(P.u6, P.u7) ^ shl64(vec2<u32>(j, 0u), 28u) ^ shl64(vec2<u32>(i, 0u), 8u);
    for (var q = 0u; q < grant; q++) {
        let key2 = shl64(kc ^ vec2<u32>(q, 0u), 1u);
        let sub = q % (s * s);
        let ax = sub % s;
        let bx = sub / s;
        let jx = hash01_64(seed, key2);
        let jy = hash01_64(seed, key2 | vec2<u32>(1u, 0u));
        let x = (f32(i) + div_small(f32(ax) + jx, s)) * P.dx;
        let y = (f32(j) + div_small(f32(bx) + jy, s)) * P.dx;
        let d = base + q;
        DPOS[d] = vec2<f32>(x, y);
        if ((P.u2 & 1u) != 0u) {
            let su = bilinear(P.nx + 1u, P.ny, 0.0, 0.5, x, y);
            let a0 = U[su.k.x]; let b0 = U[su.k.y]; let c0 = U[su.k.z]; let e0 = U[su.k.w];
            let uu = su.w.x * a0 + su.w.y * b0 + su.w.z * c0 + su.w.w * e0;
            let sv = bilinear(P.nx, P.ny + 1u, 0.5, 0.0, x, y);
            let a1 = V[sv.k.x]; let b1 = V[sv.k.y]; let c1 = V[sv.k.z]; let e1 = V[sv.k.w];
            let vv = sv.w.x * a1 + sv.w.y * b1 + sv.w.z * c1 + sv.w.w * e1;
            DVEL[d] = vec2<f32>(uu, vv);
            if ((P.u2 & 2u) != 0u) {
                let gux = ((b0 - a0) * (1.0 - su.f.y) + (e0 - c0) * su.f.y) * P.inv_dx;
                let guy = ((c0 - a0) * (1.0 - su.f.x) + (e0 - b0) * su.f.x) * P.inv_dx;
                let gvx = ((b1 - a1) * (1.0 - sv.f.y) + (e1 - c1) * sv.f.y) * P.inv_dx;
                let gvy = ((c1 - a1) * (1.0 - sv.f.x) + (e1 - b1) * sv.f.x) * P.inv_dx;
                DAFF[d] = vec4<f32>(gux, guy, gvx, gvy);
            }
        }
    }
}

// Test entry (tests/gpu_vs_cpu.rs): for k < P.n, DPOS[k].x = hash01_64(seed (P.u4, P.u5),
// key (CELLN[2k], CELLN[2k+1])) and DVEL[k].x = div_small(U[k], P.u1).
@compute @workgroup_size(64)
fn selftest(@builtin(global_invocation_id) gid: vec3<u32>,
            @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg);
    if (k >= P.n) { return; }
    let key = vec2<u32>(CELLN[2u * k], CELLN[2u * k + 1u]);
    DPOS[k] = vec2<f32>(hash01_64(vec2<u32>(P.u4, P.u5), key), 0.0);
    DVEL[k] = vec2<f32>(div_small(U[k], P.u1), 0.0);
}
