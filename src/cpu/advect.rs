//! Semi-Lagrangian advection of the face velocities (Stam 1999; Bridson 2nd ed., ch. 3).
//!
//! Each face is traced back with the seed's third-order Runge–Kutta scheme (its §2.2:
//! `k1 = u(x)`, `k2 = u(x − ½Δt k1)`, `k3 = u(x − ¾Δt k2)`, `x' = x − Δt(2k1 + 3k2 + 4k3)/9`,
//! Ralston's RK3) through the bilinear velocity, and the old field is sampled there with the
//! clamped Catmull-Rom cubic. **Out of place**: reads `src`, writes `dst` — the seed's
//! defect of overwriting the field it samples from cannot happen.

use super::interp::{sample_bilinear_x8, sample_cubic_clamped, sample_cubic_clamped_x8};
use super::transfer::{grid_velocity, FIXED};
use crate::grid::{Field2, MacVel, U_FACE, V_FACE};
use rayon::prelude::*;
use wide::f32x8;

/// Grid rows per rayon job in the velocity advection (see `cpu`'s module doc, "Threads").
const ROWS_PER_JOB: usize = 4;

/// Backtraced departure point of `(x, y)` over `dt` (s) through `vel` (RK3, Ralston).
#[inline]
pub fn backtrace(vel: &MacVel, inv_dx: f32, dt: f32, x: f32, y: f32) -> (f32, f32) {
    let k1 = grid_velocity(vel, inv_dx, x, y);
    let k2 = grid_velocity(vel, inv_dx, x - 0.5 * dt * k1.0, y - 0.5 * dt * k1.1);
    let k3 = grid_velocity(vel, inv_dx, x - 0.75 * dt * k2.0, y - 0.75 * dt * k2.1);
    (
        x - dt * (2.0 * k1.0 + 3.0 * k2.0 + 4.0 * k3.0) / 9.0,
        y - dt * (2.0 * k1.1 + 3.0 * k2.1 + 4.0 * k3.1) / 9.0,
    )
}

/// Forward RK3 (Ralston) displacement target of `(x, y)` over `dt` through `vel`.
#[inline]
pub fn trace_forward(vel: &MacVel, inv_dx: f32, dt: f32, x: f32, y: f32) -> (f32, f32) {
    backtrace(vel, inv_dx, -dt, x, y)
}

/// [`trace_forward`] for eight positions at once, bit for bit (the same RK3 operations in
/// SIMD lanes; `None` where the grid is too small for the 8-lane sampler).
#[inline]
pub fn trace_forward_x8(
    vel: &MacVel,
    inv_dx: f32,
    dt: f32,
    x: f32x8,
    y: f32x8,
) -> Option<(f32x8, f32x8)> {
    backtrace_x8(vel, inv_dx, -dt, x, y)
}

/// [`backtrace`] for eight positions at once, bit for bit.
#[inline]
pub fn backtrace_x8(
    vel: &MacVel,
    inv_dx: f32,
    dt: f32,
    x: f32x8,
    y: f32x8,
) -> Option<(f32x8, f32x8)> {
    let k = |x: f32x8, y: f32x8| {
        Some((
            sample_bilinear_x8(&vel.u, U_FACE, inv_dx, x, y)?,
            sample_bilinear_x8(&vel.v, V_FACE, inv_dx, x, y)?,
        ))
    };
    let (half, three_q) = (f32x8::splat(0.5 * dt), f32x8::splat(0.75 * dt));
    let k1 = k(x, y)?;
    let k2 = k(x - half * k1.0, y - half * k1.1)?;
    let k3 = k(x - three_q * k2.0, y - three_q * k2.1)?;
    let (two, three, four, nine) = (
        f32x8::splat(2.0),
        f32x8::splat(3.0),
        f32x8::splat(4.0),
        f32x8::splat(9.0),
    );
    let dt = f32x8::splat(dt);
    Some((
        x - dt * (two * k1.0 + three * k2.0 + four * k3.0) / nine,
        y - dt * (two * k1.1 + three * k2.1 + four * k3.1) / nine,
    ))
}

/// Advects one component over the face window `[ia, ib) × [ja, jb)`.
#[allow(clippy::too_many_arguments)]
fn advect_component(
    src_vel: &MacVel,
    src: &Field2<f32>,
    dst: &mut Field2<f32>,
    fixed: &[u8],
    s: crate::grid::Stagger,
    dx: f32,
    dt: f32,
    (ia, ib, ja, jb): (usize, usize, usize, usize),
) {
    let inv_dx = 1.0 / dx;
    let w = src.w;
    dst.data[ja * w..jb * w]
        .par_chunks_mut(w)
        .with_max_len(ROWS_PER_JOB)
        .enumerate()
        .for_each(|(jr, row)| {
            let j = ja + jr;
            let y = (j as f32 + s.oy) * dx;
            // departure points and the cubic samples there eight faces at a time (bit for
            // bit `backtrace` and `sample_cubic_clamped`); a face whose stencil reaches past
            // the field, and the last few of a row, take the scalar ones
            let mut i = ia;
            while i < ib {
                let n = (ib - i).min(8);
                let xs: [f32; 8] = std::array::from_fn(|l| ((i + l) as f32 + s.ox) * dx);
                let back = if n == 8 {
                    backtrace_x8(src_vel, inv_dx, dt, f32x8::from(xs), f32x8::splat(y)).map(
                        |(xb, yb)| {
                            let (vals, took) = sample_cubic_clamped_x8(src, s, inv_dx, xb, yb);
                            (xb.to_array(), yb.to_array(), vals, took)
                        },
                    )
                } else {
                    None
                };
                for l in 0..n {
                    let out = &mut row[i + l];
                    if fixed[j * w + i + l] == FIXED {
                        *out = 0.0;
                        continue;
                    }
                    *out = match back {
                        Some((_, _, vals, took)) if took & (1 << l) != 0 => vals[l],
                        Some((bx, by, _, _)) => sample_cubic_clamped(src, s, inv_dx, bx[l], by[l]),
                        None => {
                            let (xb, yb) = backtrace(src_vel, inv_dx, dt, xs[l], y);
                            sample_cubic_clamped(src, s, inv_dx, xb, yb)
                        }
                    };
                }
                i += n;
            }
        });
}

/// Semi-Lagrangian step of both components inside the face windows: `dst = advect(src)`.
#[allow(clippy::too_many_arguments)]
pub fn advect_velocity(
    src: &MacVel,
    dst: &mut MacVel,
    mask_u: &[u8],
    mask_v: &[u8],
    dx: f32,
    dt: f32,
    win_u: (usize, usize, usize, usize),
    win_v: (usize, usize, usize, usize),
) {
    advect_component(src, &src.u, &mut dst.u, mask_u, U_FACE, dx, dt, win_u);
    advect_component(src, &src.v, &mut dst.v, mask_v, V_FACE, dx, dt, win_v);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::GridSize;

    #[test]
    fn the_eight_lane_rk3_is_the_scalar_one_bit_for_bit() {
        let g = GridSize {
            nx: 12,
            ny: 9,
            dx: 0.1,
        };
        let mut vel = MacVel::zeros(&g);
        for (k, u) in vel.u.data.iter_mut().enumerate() {
            *u = ((k * 29 % 53) as f32 - 26.0) * 0.11;
        }
        for (k, v) in vel.v.data.iter_mut().enumerate() {
            *v = ((k * 31 % 47) as f32 - 23.0) * 0.13;
        }
        let mut t = 0.4_f32;
        let mut next = || {
            t = (t * 5.73 + 0.31) % 1.0;
            t * 1.6 - 0.3
        };
        for _ in 0..40 {
            let x: [f32; 8] = std::array::from_fn(|_| next() * 1.2);
            let y: [f32; 8] = std::array::from_fn(|_| next() * 0.9);
            let (nx, ny) =
                trace_forward_x8(&vel, 10.0, 0.05, f32x8::from(x), f32x8::from(y)).unwrap();
            let (nx, ny) = (nx.to_array(), ny.to_array());
            for l in 0..8 {
                let (sx, sy) = trace_forward(&vel, 10.0, 0.05, x[l], y[l]);
                assert_eq!(
                    (nx[l].to_bits(), ny[l].to_bits()),
                    (sx.to_bits(), sy.to_bits())
                );
            }
        }
    }

    fn uniform(g: &GridSize, u: f32, v: f32) -> MacVel {
        let mut m = MacVel::zeros(g);
        m.u.fill(u);
        m.v.fill(v);
        m
    }

    #[test]
    fn rk3_under_uniform_flow_moves_exactly_u_dt() {
        let g = GridSize {
            nx: 16,
            ny: 16,
            dx: 0.1,
        };
        let vel = uniform(&g, 0.3, -0.2);
        let (x, y) = trace_forward(&vel, 10.0, 0.5, 0.8, 0.9);
        assert!((x - (0.8 + 0.15)).abs() < 1e-6 && (y - (0.9 - 0.1)).abs() < 1e-6);
        let (x, y) = backtrace(&vel, 10.0, 0.5, 0.8, 0.9);
        assert!((x - 0.65).abs() < 1e-6 && (y - 1.0).abs() < 1e-6);
    }

    /// Advects a shear flow and checks that the result does not depend on the loop order or
    /// the thread count: the out-of-place update makes every face independent.
    #[test]
    fn sl_advection_is_independent_of_order_and_threads() {
        let g = GridSize {
            nx: 24,
            ny: 20,
            dx: 0.05,
        };
        let mut src = MacVel::zeros(&g);
        for j in 0..g.ny {
            for i in 0..=g.nx {
                src.u.set(i, j, (0.3 * j as f32).sin() + 0.01 * i as f32);
            }
        }
        for j in 0..=g.ny {
            for i in 0..g.nx {
                src.v.set(i, j, (0.2 * i as f32).cos() * 0.5);
            }
        }
        let mu = vec![0u8; src.u.data.len()];
        let mv = vec![0u8; src.v.data.len()];
        let wu = (0, g.nx + 1, 0, g.ny);
        let wv = (0, g.nx, 0, g.ny + 1);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut dst = MacVel::zeros(&g);
            pool.install(|| advect_velocity(&src, &mut dst, &mu, &mv, g.dx, 0.04, wu, wv));
            dst
        };
        let a = run(1);
        let b = run(2);
        assert_eq!(a, b);
        // a reversed-order scalar loop gives the same values bit for bit
        let inv = 1.0 / g.dx;
        for j in (0..g.ny).rev() {
            for i in (0..=g.nx).rev() {
                let (x, y) = ((i as f32) * g.dx, (j as f32 + 0.5) * g.dx);
                let (xb, yb) = backtrace(&src, inv, 0.04, x, y);
                let val = sample_cubic_clamped(&src.u, U_FACE, inv, xb, yb);
                assert_eq!(val.to_bits(), a.u.at(i, j).to_bits());
            }
        }
    }
}
