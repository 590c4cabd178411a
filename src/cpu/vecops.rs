//! SIMD vector kernels for the pressure solver (`wide::f64x4`), with fixed chunking so
//! every reduction sums in the same order whatever the thread count.

use rayon::prelude::*;
use wide::f64x4;

/// Elements per reduction chunk; chunk partials are summed in order.
pub const CHUNK: usize = 4096;
/// Below this length the kernels run on the calling thread (same chunking, same result).
const PAR_MIN: usize = 4 * CHUNK;

#[inline]
fn load(s: &[f64]) -> f64x4 {
    f64x4::from([s[0], s[1], s[2], s[3]])
}

/// Dot product of one chunk: 4 SIMD lanes, then the tail, then the lanes in order.
#[inline]
fn dot_chunk(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = f64x4::ZERO;
    let n4 = a.len() / 4 * 4;
    for (x, y) in a[..n4].chunks_exact(4).zip(b[..n4].chunks_exact(4)) {
        acc = load(x).mul_add(load(y), acc);
    }
    let l = acc.to_array();
    let mut s = (l[0] + l[1]) + (l[2] + l[3]);
    for k in n4..a.len() {
        s += a[k] * b[k];
    }
    s
}

/// `a · b`, deterministic for any thread count.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    if a.len() < PAR_MIN {
        a.chunks(CHUNK)
            .zip(b.chunks(CHUNK))
            .map(|(x, y)| dot_chunk(x, y))
            .sum()
    } else {
        let parts: Vec<f64> = a
            .par_chunks(CHUNK)
            .zip(b.par_chunks(CHUNK))
            .map(|(x, y)| dot_chunk(x, y))
            .collect();
        parts.iter().sum()
    }
}

/// `max |a|`.
pub fn max_abs(a: &[f64]) -> f64 {
    let f = |c: &[f64]| c.iter().fold(0.0f64, |m, &x| m.max(x.abs()));
    if a.len() < PAR_MIN {
        f(a)
    } else {
        a.par_chunks(CHUNK).map(f).reduce(|| 0.0, f64::max)
    }
}

/// `y += alpha·x`.
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    let al = f64x4::splat(alpha);
    let k = |(yc, xc): (&mut [f64], &[f64])| {
        let n4 = yc.len() / 4 * 4;
        for (yy, xx) in yc[..n4].chunks_exact_mut(4).zip(xc[..n4].chunks_exact(4)) {
            let r = load(xx).mul_add(al, load(yy));
            yy.copy_from_slice(&r.to_array());
        }
        for i in n4..yc.len() {
            yc[i] += alpha * xc[i];
        }
    };
    if y.len() < PAR_MIN {
        y.chunks_mut(CHUNK).zip(x.chunks(CHUNK)).for_each(k);
    } else {
        y.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(k);
    }
}

/// `y = x + beta·y`.
pub fn xpby(x: &[f64], beta: f64, y: &mut [f64]) {
    let be = f64x4::splat(beta);
    let k = |(yc, xc): (&mut [f64], &[f64])| {
        let n4 = yc.len() / 4 * 4;
        for (yy, xx) in yc[..n4].chunks_exact_mut(4).zip(xc[..n4].chunks_exact(4)) {
            let r = load(yy).mul_add(be, load(xx));
            yy.copy_from_slice(&r.to_array());
        }
        for i in n4..yc.len() {
            yc[i] = xc[i] + beta * yc[i];
        }
    };
    if y.len() < PAR_MIN {
        y.chunks_mut(CHUNK).zip(x.chunks(CHUNK)).for_each(k);
    } else {
        y.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(k);
    }
}

/// The entries of a padded vector a solve can touch (its unknowns), as the kernels above
/// visit them: within each [`CHUNK`] the 4-aligned quads that hold an unknown, merged, and
/// the chunk's scalar tail (its last `len % 4` entries, kept whole). The `*_on` kernels
/// below visit only these, and give the results of their dense forms **bit for bit** when
/// every entry outside the support is 0 in the vectors they read and write (the Poisson
/// system's layout: non-unknowns are 0 in `p`, `r`, `z`, `s`, `t`): a skipped quad adds
/// exactly `+0` to a lane (`fma(0, y, acc) = acc`, and a lane is never `−0`), leaves `y`
/// of `axpy`/`xpby` at 0 and does not raise a max.
#[derive(Clone, Debug, Default)]
pub struct Support {
    /// Vector length.
    n: usize,
    /// Half-open quad-aligned ranges, ascending, each inside one chunk's quad part.
    ranges: Vec<(usize, usize)>,
    /// `ranges[first[c]..first[c + 1]]` are chunk `c`'s.
    first: Vec<usize>,
}

impl Support {
    /// The support of the half-open index ranges `spans` (ascending, disjoint) in a vector
    /// of length `n`.
    pub fn new(n: usize, spans: impl IntoIterator<Item = (usize, usize)>) -> Support {
        let chunks = n.div_ceil(CHUNK);
        let mut per: Vec<Vec<(usize, usize)>> = vec![vec![]; chunks];
        for (a, b) in spans {
            if a >= b {
                continue;
            }
            let mut a = a / 4 * 4;
            let b = b.min(n);
            while a < b {
                let c = a / CHUNK;
                let quads_end = c * CHUNK + (n.min((c + 1) * CHUNK) - c * CHUNK) / 4 * 4;
                let e = b.div_ceil(4).saturating_mul(4).min(quads_end);
                if a < e {
                    match per[c].last_mut() {
                        Some(last) if last.1 >= a => last.1 = last.1.max(e),
                        _ => per[c].push((a, e)),
                    }
                }
                // past this chunk (or into its tail, which is always visited)
                a = (c + 1) * CHUNK;
            }
        }
        let mut first = Vec::with_capacity(chunks + 1);
        let mut ranges = vec![];
        for r in per {
            first.push(ranges.len());
            ranges.extend(r);
        }
        first.push(ranges.len());
        Support { n, ranges, first }
    }

    /// Chunk `c`'s quad ranges and its scalar tail.
    #[inline]
    fn chunk(&self, c: usize) -> (&[(usize, usize)], std::ops::Range<usize>) {
        let (lo, hi) = (c * CHUNK, self.n.min((c + 1) * CHUNK));
        let tail = lo + (hi - lo) / 4 * 4..hi;
        (&self.ranges[self.first[c]..self.first[c + 1]], tail)
    }

    /// Number of chunks.
    fn chunks(&self) -> usize {
        self.first.len() - 1
    }
}

/// [`dot`] over a [`Support`], bit for bit.
pub fn dot_on(a: &[f64], b: &[f64], sup: &Support) -> f64 {
    debug_assert!(a.len() == sup.n && b.len() == sup.n);
    (0..sup.chunks())
        .map(|c| {
            let (ranges, tail) = sup.chunk(c);
            let mut acc = f64x4::ZERO;
            for &(s, e) in ranges {
                for (x, y) in a[s..e].chunks_exact(4).zip(b[s..e].chunks_exact(4)) {
                    acc = load(x).mul_add(load(y), acc);
                }
            }
            let l = acc.to_array();
            let mut s = (l[0] + l[1]) + (l[2] + l[3]);
            for k in tail {
                s += a[k] * b[k];
            }
            s
        })
        .sum()
}

/// `m ← max(m, |x|)` for the lane maxima of [`max_abs_on`] and [`cg_update_on`]: `|x| > m`
/// is false for NaN, which is skipped as `f64::max` skips it, and compiles to a plain
/// `maxpd`.
#[inline(always)]
fn raise_abs_max(m: &mut f64, x: f64) {
    let x = x.abs();
    if x > *m {
        *m = x;
    }
}

/// [`max_abs`] over a [`Support`].
pub fn max_abs_on(a: &[f64], sup: &Support) -> f64 {
    // four running maxima, one per lane of the quads (a max is exact, so any grouping
    // gives the same value): four independent chains instead of one
    let mut m = [0.0f64; 4];
    for c in 0..sup.chunks() {
        let (ranges, tail) = sup.chunk(c);
        for &(s, e) in ranges {
            for q in a[s..e].chunks_exact(4) {
                for l in 0..4 {
                    raise_abs_max(&mut m[l], q[l]);
                }
            }
        }
        for &x in &a[tail] {
            raise_abs_max(&mut m[0], x);
        }
    }
    (m[0].max(m[1])).max(m[2].max(m[3]))
}

/// `y ← f(x, y)` entry by entry over a [`Support`]: `quad` on its quads (four lanes),
/// `scalar` on the chunks' tails — where the dense kernels use them.
#[inline(always)]
fn update_on(
    x: &[f64],
    y: &mut [f64],
    sup: &Support,
    quad: impl Fn(f64x4, f64x4) -> f64x4,
    scalar: impl Fn(f64, f64) -> f64,
) {
    for c in 0..sup.chunks() {
        let (ranges, tail) = sup.chunk(c);
        for &(s, e) in ranges {
            for (xq, yq) in x[s..e].chunks_exact(4).zip(y[s..e].chunks_exact_mut(4)) {
                let r = quad(load(xq), load(yq));
                yq.copy_from_slice(&r.to_array());
            }
        }
        for i in tail {
            y[i] = scalar(x[i], y[i]);
        }
    }
}

/// [`axpy`] over a [`Support`], bit for bit.
pub fn axpy_on(alpha: f64, x: &[f64], y: &mut [f64], sup: &Support) {
    let al = f64x4::splat(alpha);
    update_on(
        x,
        y,
        sup,
        |xv, yv| xv.mul_add(al, yv),
        |xi, yi| yi + alpha * xi,
    );
}

/// CG's update `p += α s`, `r −= α t` and then `max |r|` in one pass over a [`Support`]:
/// bit for bit [`axpy_on`]`(α, s, p)`, [`axpy_on`]`(−α, t, r)` and [`max_abs_on`]`(r)`
/// (the same expression per entry, and a max is exact in any grouping).
pub fn cg_update_on(
    alpha: f64,
    s: &[f64],
    t: &[f64],
    p: &mut [f64],
    r: &mut [f64],
    sup: &Support,
) -> f64 {
    let (al, nal) = (f64x4::splat(alpha), f64x4::splat(-alpha));
    let mut m = [0.0f64; 4];
    for c in 0..sup.chunks() {
        let (ranges, tail) = sup.chunk(c);
        for &(a, e) in ranges {
            let quads = s[a..e]
                .chunks_exact(4)
                .zip(t[a..e].chunks_exact(4))
                .zip(p[a..e].chunks_exact_mut(4).zip(r[a..e].chunks_exact_mut(4)));
            for ((sq, tq), (pq, rq)) in quads {
                let pv = load(sq).mul_add(al, load(pq));
                let rv = load(tq).mul_add(nal, load(rq)).to_array();
                pq.copy_from_slice(&pv.to_array());
                rq.copy_from_slice(&rv);
                for l in 0..4 {
                    raise_abs_max(&mut m[l], rv[l]);
                }
            }
        }
        for i in tail {
            p[i] += alpha * s[i];
            r[i] += -alpha * t[i];
            raise_abs_max(&mut m[0], r[i]);
        }
    }
    (m[0].max(m[1])).max(m[2].max(m[3]))
}

/// [`xpby`] over a [`Support`], bit for bit.
pub fn xpby_on(x: &[f64], beta: f64, y: &mut [f64], sup: &Support) {
    let be = f64x4::splat(beta);
    update_on(
        x,
        y,
        sup,
        |xv, yv| yv.mul_add(be, xv),
        |xi, yi| xi + beta * yi,
    );
}

/// Calls `f(range)` for every quad range and tail of a [`Support`], in order.
pub fn for_each_range(sup: &Support, mut f: impl FnMut(std::ops::Range<usize>)) {
    for c in 0..sup.chunks() {
        let (ranges, tail) = sup.chunk(c);
        for &(s, e) in ranges {
            f(s..e);
        }
        if !tail.is_empty() {
            f(tail);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels_match_scalar_loops() {
        let a: Vec<f64> = (0..20011).map(|k| (k as f64 * 0.37).sin()).collect();
        let b: Vec<f64> = (0..20011).map(|k| (k as f64 * 0.11).cos()).collect();
        let d: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert!((dot(&a, &b) - d).abs() < 1e-9);
        let mut y = b.clone();
        axpy(0.5, &a, &mut y);
        assert!((y[777] - (b[777] + 0.5 * a[777])).abs() < 1e-15);
        let mut y = b.clone();
        xpby(&a, 2.0, &mut y);
        assert!((y[20010] - (a[20010] + 2.0 * b[20010])).abs() < 1e-15);
        assert_eq!(max_abs(&[1.0, -3.0, 2.0]), 3.0);
    }

    /// The support kernels are the dense ones bit for bit on vectors that are 0 off the
    /// support, for lengths with and without a scalar tail, spans that share a quad or
    /// cross a chunk's edge, on one thread and on the dense kernels' parallel path.
    #[test]
    fn support_kernels_are_the_dense_ones_bit_for_bit() {
        for n in [37usize, 4096, 9000, 20011, 70003] {
            // row-like spans with gaps of 2..9 zeros, one crossing each chunk edge
            let mut spans = vec![];
            let mut k = 1;
            while k < n {
                let e = (k + 11 + k % 23).min(n);
                spans.push((k, e));
                k = e + 2 + k % 8;
            }
            spans.push((CHUNK - 3, CHUNK + 5));
            spans.sort();
            let mut merged: Vec<(usize, usize)> = vec![];
            for (a, b) in spans {
                let b = b.min(n);
                match merged.last_mut() {
                    Some(l) if l.1 >= a => l.1 = l.1.max(b),
                    _ if a < b => merged.push((a, b)),
                    _ => {}
                }
            }
            let on = |k: usize| merged.iter().any(|&(a, b)| a <= k && k < b);
            let vec = |f: fn(f64) -> f64| -> Vec<f64> {
                (0..n)
                    .map(|k| if on(k) { f(k as f64 * 0.731) } else { 0.0 })
                    .collect()
            };
            let (a, b) = (vec(f64::sin), vec(f64::cos));
            let sup = Support::new(n, merged.iter().copied());
            assert_eq!(
                dot_on(&a, &b, &sup).to_bits(),
                dot(&a, &b).to_bits(),
                "n {n}"
            );
            assert_eq!(max_abs_on(&a, &sup), max_abs(&a), "n {n}");
            let (mut y1, mut y2) = (b.clone(), b.clone());
            axpy(-0.37, &a, &mut y1);
            axpy_on(-0.37, &a, &mut y2, &sup);
            assert!(y1.iter().zip(&y2).all(|(p, q)| p.to_bits() == q.to_bits()));
            let (mut y1, mut y2) = (b.clone(), b.clone());
            xpby(&a, 1.93, &mut y1);
            xpby_on(&a, 1.93, &mut y2, &sup);
            assert!(y1.iter().zip(&y2).all(|(p, q)| p.to_bits() == q.to_bits()));
            // CG's fused update: the two axpys and the max-norm, bit for bit
            let (s, t) = (vec(f64::sin), vec(|x| (1.7 * x).cos()));
            let (mut p1, mut r1, mut p2, mut r2) = (a.clone(), b.clone(), a.clone(), b.clone());
            axpy_on(0.61, &s, &mut p1, &sup);
            axpy_on(-0.61, &t, &mut r1, &sup);
            let m1 = max_abs_on(&r1, &sup);
            let m2 = cg_update_on(0.61, &s, &t, &mut p2, &mut r2, &sup);
            assert_eq!(m1.to_bits(), m2.to_bits(), "n {n}");
            assert!(p1.iter().zip(&p2).all(|(x, y)| x.to_bits() == y.to_bits()));
            assert!(r1.iter().zip(&r2).all(|(x, y)| x.to_bits() == y.to_bits()));
            let dense = Support::new(n, [(0, n)]);
            assert_eq!(dot_on(&a, &b, &dense).to_bits(), dot(&a, &b).to_bits());
        }
    }
}
