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
}
