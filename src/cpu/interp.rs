//! Samplers on staggered fields: bilinear (as indices + weights, so particle→grid and
//! grid→particle share one stencil, the Jet way) and clamped Catmull-Rom bicubic.
//!
//! Positions are in metres; a field's sample `(i, j)` sits at `((i + ox)·dx, (j + oy)·dx)`.
//! Positions outside the samples are clamped to the outermost samples (constant
//! extrapolation), which is what a solid-walled box needs.

use crate::grid::{Field2, Stagger};
use wide::{f32x8, i32x8, CmpEq};

/// A bilinear stencil: the four sample indices and their weights (sum = 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stencil4 {
    /// Flat indices of `(i0,j0) (i0+1,j0) (i0,j0+1) (i0+1,j0+1)`.
    pub idx: [usize; 4],
    /// Bilinear weights in the same order.
    pub w: [f32; 4],
    /// Fractional offsets `(fx, fy)` in `[0, 1]` inside the stencil cell.
    pub frac: (f32, f32),
}

/// `x.floor() as isize` without a libm call (the x86-64 baseline has no `roundss`); the
/// same value for every finite, infinite or NaN `x`.
#[inline]
pub fn floor_isize(x: f32) -> isize {
    // |x| < 2³¹ (false for NaN): one truncating conversion without the saturation and NaN
    // fix-ups that `as` needs
    if x > -2_147_483_648.0 && x < 2_147_483_648.0 {
        // SAFETY: x is finite and within i32's range, where truncation is defined
        let t = unsafe { x.to_int_unchecked::<i32>() } as isize;
        return t - (x < t as f32) as isize;
    }
    let t = x as isize;
    t.saturating_sub((x < t as f32) as isize)
}

/// `floor(max(v, 0))` limited to `max` (NaN → 0), e.g. the index of the cell holding grid
/// coordinate `v`. The float is clamped before the conversion, so the conversion needs no
/// saturation or NaN handling (a single `cvttss2si`; `as usize` costs about ten times that
/// on the x86-64 baseline, measured).
#[inline(always)]
pub fn clamped_floor(v: f32, max: usize) -> usize {
    // max(NaN, 0) = 0; the bound is exact for max ≤ 2^24 (any grid that fits in memory)
    let c = v.max(0.0).min(max.min(1 << 24) as f32);
    // SAFETY: `c` is finite and in [0, 2^24] ⊂ [0, 2^31), where truncation to i32 is defined
    // (and is floor, c being non-negative)
    unsafe { c.to_int_unchecked::<i32>() as usize }
}

/// Lower stencil index and fraction along one axis of `n` samples for grid coordinate `g`.
#[inline]
fn axis(g: f32, n: usize) -> (usize, f32) {
    if n < 2 {
        return (0, 0.0);
    }
    let gc = g.clamp(0.0, (n - 1) as f32);
    // gc ≥ 0 (or NaN → 0): truncation is floor, without a libm `floorf` call on targets
    // without SSE4.1
    let i0 = clamped_floor(gc, n - 2);
    (i0, gc - i0 as f32)
}

/// Bilinear stencil of a `w × h` field with staggering `s` at `(x, y)` (m).
#[inline]
pub fn bilinear_stencil(w: usize, h: usize, s: Stagger, inv_dx: f32, x: f32, y: f32) -> Stencil4 {
    let (i0, fx) = axis(x * inv_dx - s.ox, w);
    let (j0, fy) = axis(y * inv_dx - s.oy, h);
    let i1 = (i0 + 1).min(w - 1);
    let j1 = (j0 + 1).min(h - 1);
    Stencil4 {
        idx: [j0 * w + i0, j0 * w + i1, j1 * w + i0, j1 * w + i1],
        w: [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ],
        frac: (fx, fy),
    }
}

/// Bilinear sample of `f` (staggering `s`) at `(x, y)` (m).
#[inline]
pub fn sample_bilinear(f: &Field2<f32>, s: Stagger, inv_dx: f32, x: f32, y: f32) -> f32 {
    let st = bilinear_stencil(f.w, f.h, s, inv_dx, x, y);
    let d = &f.data;
    st.w[0] * d[st.idx[0]]
        + st.w[1] * d[st.idx[1]]
        + st.w[2] * d[st.idx[2]]
        + st.w[3] * d[st.idx[3]]
}

/// The first eight values of `v` as SIMD lanes (panics if `v` is shorter).
#[inline(always)]
pub fn lanes8(v: &[f32]) -> f32x8 {
    f32x8::from(<[f32; 8]>::try_from(&v[..8]).unwrap())
}

/// Lower stencil index and fraction along one axis of `n ≥ 2` samples, eight positions at
/// a time: the lanes of [`axis`] (the same IEEE operations; a NaN coordinate lands on a
/// finite stencil here where `axis` gives a NaN fraction, and both leave the caller's NaN
/// position NaN).
#[inline(always)]
fn axis_x8(g: f32x8, n: usize) -> (i32x8, f32x8) {
    let gc = g.max(f32x8::ZERO).min(f32x8::splat((n - 1) as f32));
    let i0 = gc.trunc_int().min(i32x8::splat(n as i32 - 2));
    (i0, gc - i0.round_float())
}

/// [`bilinear_stencil`] at eight positions `(x, y)` (m), bit for bit: each lane's lower
/// corner index `(i0, j0)` flattened, and the four weights in the scalar stencil's order.
/// Needs `w, h ≥ 2` (`None` otherwise, for the scalar path).
#[derive(Clone, Copy, Debug)]
pub struct Stencil4x8 {
    /// Flat index of each lane's `(i0, j0)`; the other corners are `+1`, `+w`, `+w+1`.
    pub base: [i32; 8],
    /// Row length `w` of the field.
    pub w: usize,
    /// Weights of `(i0,j0) (i0+1,j0) (i0,j0+1) (i0+1,j0+1)`.
    pub wt: [f32x8; 4],
    /// Fractional offsets `(fx, fy)` inside the stencil cell.
    pub frac: (f32x8, f32x8),
}

impl Stencil4x8 {
    /// Each lane's four corner values of `f`.
    #[inline(always)]
    fn corners(&self, f: &[f32]) -> [f32x8; 4] {
        // one bounds test for the 32 loads: the highest corner of the highest base
        let top = self.base.iter().fold(0i32, |m, &b| m.max(b)) as usize + self.w + 1;
        assert!(top < f.len() && self.base.iter().all(|&b| b >= 0));
        let w = self.w;
        // SAFETY: every index is within `0..=top`, inside `f` (asserted above)
        let at = |l: usize, o: usize| unsafe { *f.get_unchecked(self.base[l] as usize + o) };
        let lanes = |o: usize| f32x8::from(std::array::from_fn::<f32, 8, _>(|l| at(l, o)));
        [lanes(0), lanes(1), lanes(w), lanes(w + 1)]
    }

    /// The weighted sum of `f` over each lane's stencil (the scalar `Σ w·f` order).
    #[inline(always)]
    pub fn dot(&self, f: &[f32]) -> f32x8 {
        let [a, b, c, e] = self.corners(f);
        self.wt[0] * a + self.wt[1] * b + self.wt[2] * c + self.wt[3] * e
    }

    /// [`sample_bilinear_grad`]'s value and gradient (per metre) in each lane, bit for bit.
    #[inline(always)]
    pub fn dot_grad(&self, f: &[f32], inv_dx: f32) -> (f32x8, [f32x8; 2]) {
        let [a, b, c, e] = self.corners(f);
        let (fx, fy) = self.frac;
        let (one, inv) = (f32x8::ONE, f32x8::splat(inv_dx));
        let val = self.wt[0] * a + self.wt[1] * b + self.wt[2] * c + self.wt[3] * e;
        let gx = ((b - a) * (one - fy) + (e - c) * fy) * inv;
        let gy = ((c - a) * (one - fx) + (e - b) * fx) * inv;
        (val, [gx, gy])
    }
}

/// The 8-lane [`bilinear_stencil`] of a `w × h` field with staggering `s`.
#[inline(always)]
pub fn bilinear_stencil_x8(
    w: usize,
    h: usize,
    s: Stagger,
    inv_dx: f32,
    x: f32x8,
    y: f32x8,
) -> Option<Stencil4x8> {
    if w < 2 || h < 2 {
        return None;
    }
    let (i0, fx) = axis_x8(x * inv_dx - s.ox, w);
    let (j0, fy) = axis_x8(y * inv_dx - s.oy, h);
    let one = f32x8::ONE;
    Some(Stencil4x8 {
        base: (j0 * i32x8::splat(w as i32) + i0).to_array(),
        w,
        wt: [
            (one - fx) * (one - fy),
            fx * (one - fy),
            (one - fx) * fy,
            fx * fy,
        ],
        frac: (fx, fy),
    })
}

/// [`sample_bilinear`] at eight positions `(x, y)` (m), bit for bit: the stencil and weight
/// arithmetic runs in SIMD lanes, the four loads per lane are scalar. Needs `f.w, f.h ≥ 2`
/// (`None` otherwise, for the scalar path).
#[inline(always)]
pub fn sample_bilinear_x8(
    f: &Field2<f32>,
    s: Stagger,
    inv_dx: f32,
    x: f32x8,
    y: f32x8,
) -> Option<f32x8> {
    Some(bilinear_stencil_x8(f.w, f.h, s, inv_dx, x, y)?.dot(&f.data))
}

/// Bilinear sample and its spatial gradient (per metre) at `(x, y)`: the APIC affine
/// term `C = Σ v_i ∇w_i` for multilinear weights (Jiang et al. 2015, §5.3).
#[inline]
pub fn sample_bilinear_grad(
    f: &Field2<f32>,
    s: Stagger,
    inv_dx: f32,
    x: f32,
    y: f32,
) -> (f32, [f32; 2]) {
    let st = bilinear_stencil(f.w, f.h, s, inv_dx, x, y);
    let d = &f.data;
    let (a, b, c, e) = (d[st.idx[0]], d[st.idx[1]], d[st.idx[2]], d[st.idx[3]]);
    let (fx, fy) = st.frac;
    let val = st.w[0] * a + st.w[1] * b + st.w[2] * c + st.w[3] * e;
    let gx = ((b - a) * (1.0 - fy) + (e - c) * fy) * inv_dx;
    let gy = ((c - a) * (1.0 - fx) + (e - b) * fx) * inv_dx;
    (val, [gx, gy])
}

/// Catmull-Rom weights for fraction `t` in `[0, 1]` (samples -1, 0, 1, 2).
#[inline]
fn catmull_rom_weights(t: f32) -> [f32; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

/// Value at integer sample `(i, j)` with linear extrapolation one sample past each border,
/// so the cubic stencil reproduces linear fields exactly up to the walls.
#[inline]
fn extended(f: &Field2<f32>, i: isize, j: isize) -> f32 {
    let (w, h) = (f.w as isize, f.h as isize);
    let clamp_lin = |k: isize, n: isize| -> (isize, isize, f32) {
        // returns (a, b, t): value = f(a) + t·(f(a) - f(b))
        if k < 0 {
            (0, 1.min(n - 1), (-k) as f32)
        } else if k >= n {
            (n - 1, (n - 2).max(0), (k - n + 1) as f32)
        } else {
            (k, k, 0.0)
        }
    };
    let (ia, ib, ti) = clamp_lin(i, w);
    let (ja, jb, tj) = clamp_lin(j, h);
    let g = |ii: isize, jj: isize| f.data[(jj * w + ii) as usize];
    let row = |jj: isize| g(ia, jj) + ti * (g(ia, jj) - g(ib, jj));
    row(ja) + tj * (row(ja) - row(jb))
}

/// Bicubic (Catmull-Rom) sample at `(x, y)`, clamped to the min/max of the four nearest
/// samples so it never overshoots (Bridson 2nd ed., §3.2; Fedkiw et al. 2001).
pub fn sample_cubic_clamped(f: &Field2<f32>, s: Stagger, inv_dx: f32, x: f32, y: f32) -> f32 {
    if f.w < 2 || f.h < 2 {
        return sample_bilinear(f, s, inv_dx, x, y);
    }
    let (i0, fx) = axis(x * inv_dx - s.ox, f.w);
    let (j0, fy) = axis(y * inv_dx - s.oy, f.h);
    let wx = catmull_rom_weights(fx);
    let wy = catmull_rom_weights(fy);
    let (i0, j0) = (i0 as isize, j0 as isize);
    let interior = i0 >= 1 && j0 >= 1 && i0 + 2 < f.w as isize && j0 + 2 < f.h as isize;
    let mut acc = 0.0f32;
    if interior {
        // the 4 × 4 stencil lies inside the field: one bounds test for its 16 loads
        let w = f.w;
        let k0 = (j0 as usize - 1) * w + (i0 as usize - 1);
        assert!(k0 + 3 * w + 3 < f.data.len());
        for (b, wyb) in wy.iter().enumerate() {
            let mut rowv = 0.0f32;
            for (a, wxa) in wx.iter().enumerate() {
                // SAFETY: k0 + b·w + a ≤ k0 + 3w + 3, inside `f.data` (asserted above)
                let val = unsafe { *f.data.get_unchecked(k0 + b * w + a) };
                rowv += wxa * val;
            }
            acc += wyb * rowv;
        }
    } else {
        for (b, wyb) in wy.iter().enumerate() {
            let jj = j0 - 1 + b as isize;
            let mut rowv = 0.0f32;
            for (a, wxa) in wx.iter().enumerate() {
                rowv += wxa * extended(f, i0 - 1 + a as isize, jj);
            }
            acc += wyb * rowv;
        }
    }
    let (iu, ju) = (i0 as usize, j0 as usize);
    let c = [
        f.at(iu, ju),
        f.at(iu + 1, ju),
        f.at(iu, ju + 1),
        f.at(iu + 1, ju + 1),
    ];
    clamp_to_nearest(acc, c)
}

/// `v` clamped to the min/max of the four nearest samples `c` (the cubic's overshoot limit).
#[inline(always)]
fn clamp_to_nearest(v: f32, c: [f32; 4]) -> f32 {
    let lo = c[0].min(c[1]).min(c[2]).min(c[3]);
    let hi = c[0].max(c[1]).max(c[2]).max(c[3]);
    v.clamp(lo, hi)
}

/// [`catmull_rom_weights`] in eight lanes (the same operations in the same order).
#[inline(always)]
fn catmull_rom_weights_x8(t: f32x8) -> [f32x8; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    let sp = f32x8::splat;
    let half = sp(0.5);
    [
        half * (-t3 + sp(2.0) * t2 - t),
        half * (sp(3.0) * t3 - sp(5.0) * t2 + sp(2.0)),
        half * (sp(-3.0) * t3 + sp(4.0) * t2 + t),
        half * (t3 - t2),
    ]
}

/// [`sample_cubic_clamped`] at eight positions `(x, y)` (m), bit for bit in the lanes it
/// takes: those whose 4 × 4 stencil lies inside the field and whose position is not NaN
/// (bit `l` of the returned mask). The weights and the weighted sums run in SIMD lanes in
/// the scalar sampler's order, the 16 loads per lane are scalar and the clamp is the
/// scalar one; the other lanes are left to the caller's scalar [`sample_cubic_clamped`].
#[inline(always)]
pub fn sample_cubic_clamped_x8(
    f: &Field2<f32>,
    s: Stagger,
    inv_dx: f32,
    x: f32x8,
    y: f32x8,
) -> ([f32; 8], u32) {
    if f.w < 2 || f.h < 2 {
        return ([0.0; 8], 0);
    }
    let (gx, gy) = (x * inv_dx - s.ox, y * inv_dx - s.oy);
    let (i0, fx) = axis_x8(gx, f.w);
    let (j0, fy) = axis_x8(gy, f.h);
    let (i0, j0) = (i0.to_array(), j0.to_array());
    // `axis` gives a NaN fraction for a NaN coordinate, `axis_x8` a finite one: such a
    // lane is left to the scalar sampler
    let finite = (gx.cmp_eq(gx) & gy.cmp_eq(gy)).move_mask() as u32;
    let (w, h) = (f.w as i32, f.h as i32);
    let mut mask = 0u32;
    for l in 0..8 {
        let inside = i0[l] >= 1 && j0[l] >= 1 && i0[l] + 2 < w && j0[l] + 2 < h;
        if inside && finite & (1 << l) != 0 {
            mask |= 1 << l;
        }
    }
    if mask == 0 {
        return ([0.0; 8], 0);
    }
    let wx = catmull_rom_weights_x8(fx);
    let wy = catmull_rom_weights_x8(fy);
    let wu = f.w;
    // each lane's stencil origin `(i0 − 1, j0 − 1)`; a lane outside takes the field's first
    // stencil (its values are computed and not used)
    let k0: [usize; 8] = std::array::from_fn(|l| {
        if mask & (1 << l) != 0 {
            (j0[l] as usize - 1) * wu + (i0[l] as usize - 1)
        } else {
            0
        }
    });
    let top = k0.iter().fold(0, |m, &k| m.max(k)) + 3 * wu + 3;
    assert!(top < f.data.len());
    // SAFETY: every index is at most `top`, inside `f.data` (asserted above)
    let at = |l: usize, o: usize| unsafe { *f.data.get_unchecked(k0[l] + o) };
    let mut acc = f32x8::ZERO;
    let mut corner = [[0.0f32; 8]; 4];
    for (b, &wyb) in wy.iter().enumerate() {
        let mut rowv = f32x8::ZERO;
        for (a, &wxa) in wx.iter().enumerate() {
            let o = b * wu + a;
            let val: [f32; 8] = std::array::from_fn(|l| at(l, o));
            if (b == 1 || b == 2) && (a == 1 || a == 2) {
                corner[(b - 1) * 2 + (a - 1)] = val;
            }
            rowv += wxa * f32x8::from(val);
        }
        acc += wyb * rowv;
    }
    let acc = acc.to_array();
    let out = std::array::from_fn(|l| {
        if mask & (1 << l) != 0 {
            clamp_to_nearest(
                acc[l],
                [corner[0][l], corner[1][l], corner[2][l], corner[3][l]],
            )
        } else {
            0.0
        }
    });
    (out, mask)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `w × h` field of spacing 0.1 with values that vary from sample to sample.
    fn probe_field(w: usize, h: usize) -> Field2<f32> {
        Field2 {
            w,
            h,
            data: (0..w * h)
                .map(|k| ((k * 37 % 101) as f32 - 50.0) * 0.173)
                .collect(),
        }
    }

    /// The three staggerings of a MAC grid.
    const STAGGERS: [Stagger; 3] = [
        crate::grid::CENTRE,
        crate::grid::U_FACE,
        crate::grid::V_FACE,
    ];

    /// Positions inside, on and outside a `w × h` field of spacing 0.1 (pseudo-random).
    fn probe_positions(w: usize, h: usize, n: usize) -> Vec<(f32, f32)> {
        let mut v = 0.377_f32;
        let mut next = || {
            v = (v * 7.31 + 0.77) % 1.0;
            v
        };
        let mut pts: Vec<(f32, f32)> = (0..n)
            .map(|_| {
                (
                    (next() * 1.4 - 0.2) * w as f32 * 0.1,
                    (next() * 1.4 - 0.2) * h as f32 * 0.1,
                )
            })
            .collect();
        pts.extend([
            (0.0, 0.0),
            (-0.0, 0.05),
            (w as f32 * 0.1, h as f32 * 0.1),
            (0.35, 0.45),
            (f32::INFINITY, 0.2),
            (0.2, f32::NEG_INFINITY),
            (-1e9, 1e9),
            (0.1, 0.3),
        ]);
        pts
    }

    #[test]
    fn the_eight_lane_sampler_is_the_scalar_one_bit_for_bit() {
        for (w, h) in [(9, 8), (2, 2), (17, 5)] {
            let f = probe_field(w, h);
            for s in STAGGERS {
                for c in probe_positions(w, h, 203).chunks_exact(8) {
                    let x = f32x8::from(std::array::from_fn::<f32, 8, _>(|l| c[l].0));
                    let y = f32x8::from(std::array::from_fn::<f32, 8, _>(|l| c[l].1));
                    let got = sample_bilinear_x8(&f, s, 10.0, x, y).unwrap().to_array();
                    for l in 0..8 {
                        let want = sample_bilinear(&f, s, 10.0, c[l].0, c[l].1);
                        assert_eq!(got[l].to_bits(), want.to_bits(), "{w}x{h} at {:?}", c[l]);
                    }
                }
            }
        }
        let one = Field2 {
            w: 1,
            h: 4,
            data: vec![1.0; 4],
        };
        assert!(
            sample_bilinear_x8(&one, crate::grid::CENTRE, 1.0, f32x8::ZERO, f32x8::ZERO).is_none()
        );
    }

    #[test]
    fn the_eight_lane_cubic_sampler_is_the_scalar_one_bit_for_bit() {
        let mut taken = 0;
        for (w, h) in [(9, 8), (2, 2), (17, 5), (4, 4), (33, 29)] {
            let f = probe_field(w, h);
            for s in STAGGERS {
                let mut pts = probe_positions(w, h, 203);
                pts.extend([(f32::NAN, 0.3), (0.3, f32::NAN)]);
                for c in pts.chunks(8) {
                    let c: Vec<(f32, f32)> = (0..8).map(|l| c[l % c.len()]).collect();
                    let x = f32x8::from(std::array::from_fn::<f32, 8, _>(|l| c[l].0));
                    let y = f32x8::from(std::array::from_fn::<f32, 8, _>(|l| c[l].1));
                    let (got, took) = sample_cubic_clamped_x8(&f, s, 10.0, x, y);
                    for l in 0..8 {
                        if took & (1 << l) == 0 {
                            continue;
                        }
                        taken += 1;
                        let want = sample_cubic_clamped(&f, s, 10.0, c[l].0, c[l].1);
                        assert_eq!(got[l].to_bits(), want.to_bits(), "{w}x{h} at {:?}", c[l]);
                    }
                }
            }
        }
        // the eight-lane path is exercised: the interior stencils of the larger fields (a
        // 2 × 2 field has none)
        assert!(taken > 400, "{taken} lanes taken"); // 504 when written
        let lanes_taken = |f: &Field2<f32>, x: f32x8| {
            sample_cubic_clamped_x8(f, crate::grid::CENTRE, 10.0, x, f32x8::splat(0.4)).1
        };
        // a 2 × 2 field has no interior stencil
        assert_eq!(lanes_taken(&probe_field(2, 2), f32x8::splat(0.1)), 0);
        // a NaN position is left to the scalar sampler (which gives NaN)
        let nan_first = f32x8::from([f32::NAN, 0.4, 0.4, 0.4, 0.4, 0.4, 0.4, 0.4]);
        assert_eq!(lanes_taken(&probe_field(9, 8), nan_first), 0b1111_1110);
    }

    #[test]
    fn floor_isize_is_floor() {
        for x in [
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.999_999_8,
            -2.999_999_8,
            1e7 + 1.0,
            -1e7,
            2_147_483_520.0,
            -2_147_483_648.0,
            2_147_483_648.0,
            -3e9,
            3e9,
            1e30,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
        ] {
            assert_eq!(floor_isize(x), x.floor() as isize, "{x}");
        }
        let mut v = 0.123_f32;
        for _ in 0..10_000 {
            v = (v * 7.31 + 0.77) % 513.0 - 256.0;
            assert_eq!(floor_isize(v), v.floor() as isize, "{v}");
        }
    }
    use crate::grid::{CENTRE, U_FACE, V_FACE};

    fn linear_field(w: usize, h: usize, s: Stagger, dx: f32) -> Field2<f32> {
        let mut f = Field2::new(w, h, 0.0);
        for j in 0..h {
            for i in 0..w {
                let x = (i as f32 + s.ox) * dx;
                let y = (j as f32 + s.oy) * dx;
                f.set(i, j, 0.3 + 2.0 * x - 1.5 * y);
            }
        }
        f
    }

    #[test]
    fn samplers_reproduce_linear_fields() {
        let dx = 0.1;
        for (s, w, h) in [(CENTRE, 8, 6), (U_FACE, 9, 6), (V_FACE, 8, 7)] {
            let f = linear_field(w, h, s, dx);
            // Points spanning the sample hull, including the outermost samples.
            for k in 0..57 {
                let x = s.ox * dx + (w - 1) as f32 * dx * (k as f32 / 56.0);
                let y = s.oy * dx + (h - 1) as f32 * dx * (((k * 7) % 57) as f32 / 56.0);
                let exact = 0.3 + 2.0 * x - 1.5 * y;
                let b = sample_bilinear(&f, s, 1.0 / dx, x, y);
                let c = sample_cubic_clamped(&f, s, 1.0 / dx, x, y);
                let (_, g) = sample_bilinear_grad(&f, s, 1.0 / dx, x, y);
                assert!((b - exact).abs() < 1e-5, "bilinear {b} vs {exact}");
                assert!((c - exact).abs() < 1e-5, "cubic {c} vs {exact} at {x},{y}");
                assert!((g[0] - 2.0).abs() < 1e-3 && (g[1] + 1.5).abs() < 1e-3);
            }
        }
    }

    #[test]
    fn cubic_never_overshoots_a_step() {
        let mut f = Field2::new(8, 8, 0.0f32);
        for j in 0..8 {
            for i in 4..8 {
                f.set(i, j, 1.0);
            }
        }
        for k in 0..100 {
            let x = 0.05 + 0.7 * k as f32 / 99.0;
            let c = sample_cubic_clamped(&f, CENTRE, 10.0, x, 0.35);
            assert!((0.0..=1.0).contains(&c));
        }
    }

    #[test]
    fn stencil_weights_sum_to_one() {
        let st = bilinear_stencil(5, 4, U_FACE, 2.0, 0.77, 1.3);
        assert!((st.w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    }
}
