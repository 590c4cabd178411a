//! Particle motion: RK3 through the grid velocity, then push-out from the walls and solids.
//!
//! A particle that ends outside the fluid domain is moved to the nearest point inside it, a
//! small per-particle distance (1–5 % of a cell, hashed from its position) from the wall,
//! so particles pushed into a corner do not collapse onto one point (the seed's clamp kept
//! them a whole cell inside the walls and stacked them). Particles inside scene solids are
//! moved along the solid's distance gradient to just outside it (Bridson 2nd ed., §7.3).

use super::advect::{trace_forward, trace_forward_x8};
use super::interp::{lanes8, sample_bilinear_grad};
use crate::grid::{Field2, GridSize, MacVel, CENTRE};
use crate::state::Particles;
use rayon::prelude::*;

/// A reproducible number in `[0, 1)` from a particle's position bits.
#[inline]
fn hash01(x: f32, y: f32) -> f32 {
    let mut h = x.to_bits().wrapping_mul(0x9E37_79B1) ^ y.to_bits().wrapping_mul(0x85EB_CA77);
    h ^= h >> 15;
    h = h.wrapping_mul(0xC2B2_AE3D);
    h ^= h >> 13;
    (h >> 8) as f32 / (1u32 << 24) as f32
}

/// Moves a position inside the box walls, keeping a small distance from them.
#[inline]
pub fn push_inside_box(g: &GridSize, x: f32, y: f32) -> (f32, f32) {
    let (w, h) = (g.width(), g.height());
    // every margin below is under 0.05 dx, so a position this far from the walls keeps its
    // place (the same result, without the hash: nearly every particle, every step)
    let far = g.dx * 0.0625;
    if x >= far && x <= w - far && y >= far && y <= h - far {
        return (x, y);
    }
    let m = g.dx * (0.01 + 0.04 * hash01(x, y));
    (
        if x < m {
            m
        } else if x > w - m {
            w - m
        } else {
            x
        },
        if y < m {
            m
        } else if y > h - m {
            h - m
        } else {
            y
        },
    )
}

/// Moves a position out of the solid whose signed distance (m, negative inside) is
/// `solid_phi` at cell centres: up to three projection steps along the gradient.
#[inline]
pub fn push_out_of_solid(g: &GridSize, solid_phi: &Field2<f32>, x: f32, y: f32) -> (f32, f32) {
    let inv_dx = 1.0 / g.dx;
    let (mut x, mut y) = (x, y);
    for _ in 0..3 {
        let (d, n) = sample_bilinear_grad(solid_phi, CENTRE, inv_dx, x, y);
        let margin = g.dx * (0.01 + 0.04 * hash01(x, y));
        if d >= margin {
            break;
        }
        let len = (n[0] * n[0] + n[1] * n[1]).sqrt();
        if len < 1e-6 {
            break;
        }
        let step = margin - d;
        x += step * n[0] / len;
        y += step * n[1] / len;
        (x, y) = push_inside_box(g, x, y);
    }
    (x, y)
}

/// Particles per parallel work item of [`advect_particles`] (a multiple of 8).
const ADVECT_CHUNK: usize = 512;

/// Advances every particle by RK3 through `vel` over `dt` and pushes it back into the fluid.
/// Eight particles at a time through [`trace_forward_x8`] (bit for bit the scalar
/// [`trace_forward`], which takes the remainder), each particle independent of the others,
/// so the result does not depend on the thread count or the chunking.
pub fn advect_particles(
    g: &GridSize,
    vel: &MacVel,
    solid_phi: Option<&Field2<f32>>,
    dt: f32,
    p: &mut Particles,
) {
    let inv_dx = 1.0 / g.dx;
    let finish = |nx: f32, ny: f32| {
        let (mut nx, mut ny) = push_inside_box(g, nx, ny);
        if let Some(s) = solid_phi {
            (nx, ny) = push_out_of_solid(g, s, nx, ny);
        }
        (nx, ny)
    };
    p.x.par_chunks_mut(ADVECT_CHUNK)
        .zip(p.y.par_chunks_mut(ADVECT_CHUNK))
        // one chunk per job (see `cpu`'s module doc, "Threads")
        .with_max_len(1)
        .for_each(|(xs, ys)| {
            let mut xs8 = xs.chunks_exact_mut(8);
            let mut ys8 = ys.chunks_exact_mut(8);
            for (x8, y8) in (&mut xs8).zip(&mut ys8) {
                let (x, y) = (lanes8(x8), lanes8(y8));
                let Some((nx, ny)) = trace_forward_x8(vel, inv_dx, dt, x, y) else {
                    for (x, y) in x8.iter_mut().zip(y8.iter_mut()) {
                        let (nx, ny) = trace_forward(vel, inv_dx, dt, *x, *y);
                        (*x, *y) = finish(nx, ny);
                    }
                    continue;
                };
                let (nx, ny) = (nx.to_array(), ny.to_array());
                for l in 0..8 {
                    (x8[l], y8[l]) = finish(nx[l], ny[l]);
                }
            }
            for (x, y) in xs8
                .into_remainder()
                .iter_mut()
                .zip(ys8.into_remainder().iter_mut())
            {
                let (nx, ny) = trace_forward(vel, inv_dx, dt, *x, *y);
                (*x, *y) = finish(nx, ny);
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn particles_leaving_the_box_land_just_inside_and_apart() {
        let g = GridSize {
            nx: 8,
            ny: 8,
            dx: 0.1,
        };
        let mut vel = MacVel::zeros(&g);
        vel.u.fill(-10.0);
        vel.v.fill(-10.0);
        let mut p = Particles {
            x: vec![0.05, 0.06, 0.07],
            y: vec![0.05, 0.05, 0.05],
            ..Default::default()
        };
        advect_particles(&g, &vel, None, 1.0, &mut p);
        for k in 0..3 {
            assert!(p.x[k] > 0.0 && p.x[k] <= 0.005 + 1e-7, "x = {}", p.x[k]);
            assert!(p.y[k] > 0.0 && p.y[k] <= 0.005 + 1e-7);
        }
        assert!(p.x[0] != p.x[1] || p.y[0] != p.y[1]);
    }

    #[test]
    fn push_inside_box_fast_path_is_the_full_rule() {
        // the rule without the early return for positions far from the walls
        let full = |g: &GridSize, x: f32, y: f32| {
            let (w, h) = (g.width(), g.height());
            let m = g.dx * (0.01 + 0.04 * hash01(x, y));
            let c = |v: f32, hi: f32| {
                if v < m {
                    m
                } else if v > hi - m {
                    hi - m
                } else {
                    v
                }
            };
            (c(x, w), c(y, h))
        };
        let g = GridSize {
            nx: 64,
            ny: 32,
            dx: 0.05,
        };
        let mut moved = 0;
        // positions from a tenth of a cell outside each wall to a tenth inside, in steps
        // of 1/2000 of a cell, along every wall and into the corners, plus NaN
        for s in -200..=200 {
            let d = s as f32 * g.dx / 2000.0;
            for (x, y) in [
                (d, 0.7),
                (g.width() - d, 0.7),
                (1.1, d),
                (1.1, g.height() - d),
                (d, d),
                (g.width() - d, g.height() - d),
                (f32::NAN, d),
            ] {
                let (a, b) = (push_inside_box(&g, x, y), full(&g, x, y));
                assert!(
                    a.0.to_bits() == b.0.to_bits() && a.1.to_bits() == b.1.to_bits(),
                    "({x}, {y}): {a:?} against {b:?}"
                );
                moved += (b != (x, y)) as usize;
            }
        }
        assert!(moved > 1000, "{moved}");
    }
}
