//! Velocity extrapolation into the air band by valid-weight masks (Bridson 2nd ed., §4.4
//! sweeping replaced by Jacobi-style layers, as Jet and most GPU codes do): each layer, every
//! unknown face that touches known faces takes their mean and becomes known. Double
//! buffered: a layer reads only the previous layer's values.

use super::transfer::{UNKNOWN, VALID};
use crate::grid::Field2;
use rayon::prelude::*;

/// Extrapolates `f` over `layers` layers inside the face window `[ia, ib) × [ja, jb)`.
/// Faces marked `FIXED` are neither read nor written. `scratch_*` are reused buffers.
#[allow(clippy::too_many_arguments)]
pub fn extrapolate(
    f: &mut Field2<f32>,
    valid: &mut Vec<u8>,
    (ia, ib, ja, jb): (usize, usize, usize, usize),
    layers: usize,
    scratch_f: &mut Field2<f32>,
    scratch_v: &mut Vec<u8>,
) {
    let w = f.w;
    if ia >= ib || ja >= jb {
        return;
    }
    if scratch_f.data.len() != f.data.len() {
        *scratch_f = f.clone();
        *scratch_v = valid.clone();
    }
    for _ in 0..layers {
        // copy the window into the destination, then update unknown faces there
        for j in ja..jb {
            let r = j * w + ia..j * w + ib;
            scratch_f.data[r.clone()].copy_from_slice(&f.data[r.clone()]);
            scratch_v[r.clone()].copy_from_slice(&valid[r]);
        }
        // rows in parallel: a row writes only its own destination faces and reads only the
        // source layer, so the result does not depend on the thread count
        let (fd, vd, h) = (&f.data, &*valid, f.h);
        let changed = scratch_f
            .data
            .par_chunks_mut(w)
            .zip(scratch_v.par_chunks_mut(w))
            .enumerate()
            .skip(ja)
            .take(jb - ja)
            .map(|(j, (frow, vrow))| {
                let mut changed = false;
                for i in ia..ib {
                    let k = j * w + i;
                    if vd[k] != UNKNOWN {
                        continue;
                    }
                    let mut sum = 0.0f32;
                    let mut n = 0u32;
                    let mut take = |kk: usize| {
                        if vd[kk] == VALID {
                            sum += fd[kk];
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
                    if n > 0 {
                        frow[i] = sum / n as f32;
                        vrow[i] = VALID;
                        changed = true;
                    }
                }
                changed
            })
            .reduce(|| false, |a, b| a || b);
        std::mem::swap(f, scratch_f);
        std::mem::swap(valid, scratch_v);
        if !changed {
            break;
        }
    }
}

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
        let (mut sf, mut sv) = (Field2::new(1, 1, 0.0), vec![]);
        extrapolate(&mut f, &mut v, (0, 6, 0, 1), 3, &mut sf, &mut sv);
        assert_eq!(&f.data[..], &[2.0, 2.0, 2.0, 2.0, 0.0, 0.0]);
        assert_eq!(&v[..], &[VALID, VALID, VALID, VALID, UNKNOWN, FIXED]);
    }
}
