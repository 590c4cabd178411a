//! Velocity extrapolation into the air band by valid-weight masks (Bridson 2nd ed., §4.4
//! sweeping replaced by Jacobi-style layers, as Jet and most GPU codes do): each layer, every
//! unknown face that touches known faces takes their mean and becomes known. Double
//! buffered: a layer computes all its new values from the previous layer before any is
//! stored.
//!
//! The first layer scans the window; each later one visits only the unknown neighbours of
//! the faces the layer before it filled (its frontier), so the cost follows the faces
//! extrapolated, not the window times the layers. A face's new value is the same
//! expression either way (neighbours in the order left, right, below, above).

use super::transfer::{UNKNOWN, VALID};
use crate::grid::Field2;
use rayon::prelude::*;

/// The mean of the known neighbours of face `k` (left, right, below, above), if any.
#[inline]
fn layer_value(f: &Field2<f32>, valid: &[u8], k: usize) -> Option<f32> {
    let (w, h) = (f.w, f.h);
    let (i, j) = (k % w, k / w);
    let mut sum = 0.0f32;
    let mut n = 0u32;
    let mut take = |kk: usize| {
        if valid[kk] == VALID {
            sum += f.data[kk];
            n += 1;
        }
    };
    if i > 0 {
        take(k - 1);
    }
    if i + 1 < w {
        take(k + 1);
    }
    if j > 0 {
        take(k - w);
    }
    if j + 1 < h {
        take(k + w);
    }
    (n > 0).then(|| sum / n as f32)
}

/// Extrapolates `f` over `layers` layers inside the face window `[ia, ib) × [ja, jb)`.
/// Faces marked `FIXED` are neither read nor written; faces outside the window are read
/// (as sources) but never written.
pub fn extrapolate(
    f: &mut Field2<f32>,
    valid: &mut [u8],
    (ia, ib, ja, jb): (usize, usize, usize, usize),
    layers: usize,
) {
    let w = f.w;
    if ia >= ib || ja >= jb || layers == 0 {
        return;
    }
    // layer 1: every unknown face of the window (rows in parallel, concatenated in order)
    let (fr, vr) = (&*f, &*valid);
    let mut updates: Vec<(usize, f32)> = (ja..jb)
        .into_par_iter()
        .flat_map_iter(|j| {
            (ia..ib).filter_map(move |i| {
                let k = j * w + i;
                if vr[k] != UNKNOWN {
                    return None;
                }
                layer_value(fr, vr, k).map(|v| (k, v))
            })
        })
        .collect();
    let mut frontier: Vec<usize> = Vec::new();
    for layer in 0..layers {
        if updates.is_empty() {
            break;
        }
        for &(k, v) in &updates {
            f.data[k] = v;
            valid[k] = VALID;
        }
        if layer + 1 == layers {
            break;
        }
        // the next layer's candidates: unknown window faces beside the faces just filled,
        // each once (marked `CANDIDATE` while listed; `layer_value` reads only `VALID`
        // faces, so the mark changes no value, and a layer's values do not depend on the
        // order they are computed in)
        frontier.clear();
        let mut push = |k: usize, frontier: &mut Vec<usize>| {
            if valid[k] == UNKNOWN {
                valid[k] = CANDIDATE;
                frontier.push(k);
            }
        };
        for &(k, _) in &updates {
            let (i, j) = (k % w, k / w);
            if i > ia {
                push(k - 1, &mut frontier);
            }
            if i + 1 < ib {
                push(k + 1, &mut frontier);
            }
            if j > ja {
                push(k - w, &mut frontier);
            }
            if j + 1 < jb {
                push(k + w, &mut frontier);
            }
        }
        updates.clear();
        for &k in &frontier {
            valid[k] = UNKNOWN;
            if let Some(v) = layer_value(f, valid, k) {
                updates.push((k, v));
            }
        }
    }
}

/// A face listed in the next layer's frontier (only while it is being listed).
const CANDIDATE: u8 = 3;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::transfer::FIXED;

    #[test]
    fn constant_spreads_layer_by_layer_and_fixed_faces_stay() {
        let mut f = Field2::new(6, 1, 0.0f32);
        let mut v = vec![UNKNOWN; 6];
        f.data[0] = 2.0;
        v[0] = VALID;
        v[5] = FIXED;
        extrapolate(&mut f, &mut v, (0, 6, 0, 1), 3);
        assert_eq!(&f.data[..], &[2.0, 2.0, 2.0, 2.0, 0.0, 0.0]);
        assert_eq!(&v[..], &[VALID, VALID, VALID, VALID, UNKNOWN, FIXED]);
    }

    /// The frontier layers give what full-window Jacobi layers give, face for face.
    #[test]
    fn frontier_layers_equal_full_window_layers() {
        let (w, h) = (23, 17);
        let mut seed = 3u64;
        let mut f = Field2::new(w, h, 0.0f32);
        let mut v = vec![UNKNOWN; w * h];
        for (fk, vk) in f.data.iter_mut().zip(v.iter_mut()) {
            let r = crate::cpu::pressure::tests::lcg(&mut seed) + 0.5;
            *fk = (crate::cpu::pressure::tests::lcg(&mut seed)) as f32;
            *vk = if r < 0.08 {
                VALID
            } else if r < 0.12 {
                FIXED
            } else {
                UNKNOWN
            };
        }
        let window = (2, w - 3, 1, h - 2);
        for layers in [1, 2, 5, 40] {
            // reference: every layer scans the whole window, from a copy of the last one
            let (mut rf, mut rv) = (f.clone(), v.clone());
            for _ in 0..layers {
                let (pf, pv) = (rf.clone(), rv.clone());
                for j in window.2..window.3 {
                    for i in window.0..window.1 {
                        let k = j * w + i;
                        if pv[k] == UNKNOWN {
                            if let Some(x) = layer_value(&pf, &pv, k) {
                                rf.data[k] = x;
                                rv[k] = VALID;
                            }
                        }
                    }
                }
            }
            let (mut ff, mut fv) = (f.clone(), v.clone());
            extrapolate(&mut ff, &mut fv, window, layers);
            assert_eq!(fv, rv, "masks after {layers} layers");
            for (a, b) in ff.data.iter().zip(&rf.data) {
                assert_eq!(a.to_bits(), b.to_bits(), "values after {layers} layers");
            }
        }
    }
}
