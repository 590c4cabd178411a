//! The per-frame reductions: volume from the level set with sub-cell accuracy, energies,
//! divergence, surface probes. Sums accumulate in `f64`.

use super::bins::Bins;
use super::interp::{lanes8, sample_bilinear_x8};
use super::{maintain, transfer, u_window, v_window};
use crate::backend::{MeasureParams, Measures};
use crate::grid::{CellKind, Field2, GridSize, MacVel, Region, U_FACE, V_FACE};
use crate::state::State;

/// Fraction of a triangle where a linear function with corner values `a, b, c` is negative.
#[inline]
pub fn triangle_negative_fraction(a: f32, b: f32, c: f32) -> f64 {
    let mut v = [a as f64, b as f64, c as f64];
    v.sort_by(|x, y| x.total_cmp(y));
    let [a, b, c] = v;
    if c <= 0.0 {
        1.0
    } else if a >= 0.0 {
        0.0
    } else if b >= 0.0 {
        // one corner inside
        a * a / ((a - b) * (a - c))
    } else {
        // two corners inside
        1.0 - c * c / ((c - a) * (c - b))
    }
}

/// Liquid fraction of every cell of `region` (row-major over the region), exact for a planar
/// interface: cell corners take the mean of their neighbouring centres, and the cell is cut
/// into four triangles around its centre, each integrated exactly for linear `phi`.
pub fn liquid_fractions(g: &GridSize, phi: &Field2<f32>, region: Region) -> Vec<f64> {
    fractions_from_corners(phi, region, &corner_means(g, phi, region))
}

/// Liquid area of `region` (m²): [`liquid_fractions`] summed in row order, times the
/// cell area — the value [`frame_measures`] reports as `volume`, bit for bit (the measure
/// skips the empty cells, whose +0 leaves the sum as it is).
pub fn liquid_area(g: &GridSize, phi: &Field2<f32>, region: Region) -> f64 {
    let cells: f64 = liquid_fractions(g, phi, region).iter().sum();
    cells * (g.dx as f64 * g.dx as f64)
}

/// `phi` at the corners `(i, j)`, `i` in `i0..=i1`, `j` in `j0..=j1` of `region` (row-major):
/// the mean of the (up to four) cell centres around each.
fn corner_means(g: &GridSize, phi: &Field2<f32>, region: Region) -> Vec<f32> {
    let (w, h) = (region.i1 - region.i0, region.j1 - region.j0);
    let cw = w + 1;
    let mut corner = vec![0.0f32; cw * (h + 1)];
    // the mean of the (up to four) cells around corner (gi, gj), in a fixed order
    let mean_around = |gi: usize, gj: usize| {
        let (gi, gj) = (gi as isize, gj as isize);
        let (mut s, mut n) = (0.0f32, 0);
        for (di, dj) in [(-1, -1), (0, -1), (-1, 0), (0, 0)] {
            let (ii, jj) = (gi + di, gj + dj);
            if ii >= 0 && jj >= 0 && (ii as usize) < g.nx && (jj as usize) < g.ny {
                s += phi.at(ii as usize, jj as usize);
                n += 1;
            }
        }
        s / n as f32
    };
    for cj in 0..=h {
        let gj = region.j0 + cj;
        let row = &mut corner[cj * cw..(cj + 1) * cw];
        if gj == 0 || gj >= g.ny {
            for (ci, c) in row.iter_mut().enumerate() {
                *c = mean_around(region.i0 + ci, gj);
            }
            continue;
        }
        // a row of corners with cells above and below: the same sum without the checks,
        // except at the first and last corner columns when they lie on the walls
        let (below, above) = (
            &phi.data[(gj - 1) * phi.w..gj * phi.w],
            &phi.data[gj * phi.w..(gj + 1) * phi.w],
        );
        for (ci, c) in row.iter_mut().enumerate() {
            let gi = region.i0 + ci;
            *c = if gi == 0 || gi >= g.nx {
                mean_around(gi, gj)
            } else {
                ((((0.0 + below[gi - 1]) + below[gi]) + above[gi - 1]) + above[gi]) / 4.0
            };
        }
    }
    corner
}

/// [`liquid_fractions`] from `phi` and its [`corner_means`].
fn fractions_from_corners(phi: &Field2<f32>, region: Region, corner: &[f32]) -> Vec<f64> {
    let (w, h) = (region.i1 - region.i0, region.j1 - region.j0);
    let cw = w + 1;
    let mut frac = vec![0.0; w * h];
    for j in 0..h {
        for i in 0..w {
            let c = phi.at(region.i0 + i, region.j0 + j);
            let (c00, c10) = (corner[j * cw + i], corner[j * cw + i + 1]);
            let (c01, c11) = (corner[(j + 1) * cw + i], corner[(j + 1) * cw + i + 1]);
            frac[j * w + i] = if c00.max(c10).max(c01).max(c11).max(c) <= 0.0 {
                1.0
            } else if c00.min(c10).min(c01).min(c11).min(c) >= 0.0 {
                0.0
            } else {
                0.25 * (triangle_negative_fraction(c, c00, c10)
                    + triangle_negative_fraction(c, c10, c11)
                    + triangle_negative_fraction(c, c11, c01)
                    + triangle_negative_fraction(c, c01, c00))
            };
        }
    }
    frac
}

/// Where `phi` crosses zero between samples `a` (negative) and `b`, as a fraction of the
/// spacing from `a`.
#[inline]
fn crossing(a: f32, b: f32) -> f64 {
    if b <= a {
        return 0.5;
    }
    (a as f64 / (a as f64 - b as f64)).clamp(0.0, 1.0)
}

/// Largest x of liquid in the bottom cell row (m); 0 when the row is dry.
pub fn front_x(g: &GridSize, phi: &Field2<f32>) -> f64 {
    let dx = g.dx as f64;
    match (0..g.nx).rev().find(|&i| phi.at(i, 0) < 0.0) {
        None => 0.0,
        Some(i) if i + 1 == g.nx => g.nx as f64 * dx,
        Some(i) => (i as f64 + 0.5 + crossing(phi.at(i, 0), phi.at(i + 1, 0))) * dx,
    }
}

/// Height (m) of the first surface met going up column `i` from the floor; 0 when dry.
pub fn surface_height(g: &GridSize, phi: &Field2<f32>, i: usize) -> f64 {
    let dx = g.dx as f64;
    if phi.at(i, 0) >= 0.0 {
        return 0.0;
    }
    let mut j = 0;
    while j + 1 < g.ny && phi.at(i, j + 1) < 0.0 {
        j += 1;
    }
    if j + 1 == g.ny {
        return g.ny as f64 * dx;
    }
    (j as f64 + 0.5 + crossing(phi.at(i, j), phi.at(i, j + 1))) * dx
}

/// Cell-centred speed (m/s) from the face average.
#[inline]
pub fn centre_speed(vel: &MacVel, i: usize, j: usize) -> f32 {
    let uc = 0.5 * (vel.u.at(i, j) + vel.u.at(i + 1, j));
    let vc = 0.5 * (vel.v.at(i, j) + vel.v.at(i, j + 1));
    (uc * uc + vc * vc).sqrt()
}

/// Grid quantities over liquid cells: (mean speed, max speed, max |∇·u − target|, mean
/// pressure, liquid cell count). `target` is the divergence the projection aimed for.
pub fn liquid_stats(
    g: &GridSize,
    kinds: &Field2<CellKind>,
    vel: &MacVel,
    pressure: &Field2<f32>,
    target: &Field2<f32>,
    region: Region,
) -> (f64, f64, f64, f64, usize) {
    let (mut sum_s, mut max_s, mut max_d, mut sum_p, mut n) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0usize);
    let inv_dx = 1.0 / g.dx as f64;
    for j in region.j0..region.j1 {
        for i in region.i0..region.i1 {
            if kinds.at(i, j) != CellKind::Liquid {
                continue;
            }
            let s = centre_speed(vel, i, j) as f64;
            let div = (vel.u.at(i + 1, j) as f64 - vel.u.at(i, j) as f64
                + vel.v.at(i, j + 1) as f64
                - vel.v.at(i, j) as f64)
                * inv_dx
                - target.at(i, j) as f64;
            sum_s += s;
            max_s = max_s.max(s);
            max_d = max_d.max(div.abs());
            sum_p += pressure.at(i, j) as f64;
            n += 1;
        }
    }
    let nn = n.max(1) as f64;
    (sum_s / nn, max_s, max_d, sum_p / nn, n)
}

/// [`transfer::grid_velocity`] at the first eight (or fewer) positions of `xs`, `ys`.
fn grid_velocities_x8(vel: &MacVel, inv_dx: f32, xs: &[f32], ys: &[f32]) -> [(f32, f32); 8] {
    let n = xs.len().min(8);
    let mut out = [(0.0f32, 0.0f32); 8];
    if n == 8 {
        let (x, y) = (lanes8(xs), lanes8(ys));
        if let (Some(u), Some(v)) = (
            sample_bilinear_x8(&vel.u, U_FACE, inv_dx, x, y),
            sample_bilinear_x8(&vel.v, V_FACE, inv_dx, x, y),
        ) {
            let (u, v) = (u.to_array(), v.to_array());
            for l in 0..8 {
                out[l] = (u[l], v[l]);
            }
            return out;
        }
    }
    for l in 0..n {
        out[l] = transfer::grid_velocity(vel, inv_dx, xs[l], ys[l]);
    }
    out
}

/// The frame's measures with the reference formulas (f64 sums in a fixed order) over a
/// host copy of the state: the CPU backend's `measure`, and the GPU backend's host check of
/// its device reduction. Volume and energies sum over the cells (and faces) of `active`,
/// the liquid statistics over `liquid_region`; `div_target` is the divergence the
/// projection aimed for. The projected divergence and the fullest bin's particle count are
/// the caller's (each backend keeps them its own way). `bins`, when the particles are
/// sorted by cell with them, lets the coincidence count look within cells only
/// ([`maintain::coincident_particles_binned`]; the same count).
#[allow(clippy::too_many_arguments)]
pub fn frame_measures(
    st: &State,
    active: Region,
    liquid_region: Region,
    div_target: &Field2<f32>,
    projected_divergence: f64,
    max_particles_per_cell: usize,
    bins: Option<&Bins>,
    mp: &MeasureParams,
) -> Measures {
    let g = st.grid;
    let dx = g.dx as f64;
    // potential measured from the box corner lowest along gravity
    let (w, h) = (g.width() as f64, g.height() as f64);
    let gv = mp.gravity;
    let x_low = [
        if gv[0] > 0.0 { w } else { 0.0 },
        if gv[1] > 0.0 { h } else { 0.0 },
    ];
    let pot = |x: f64, y: f64| -(gv[0] * (x - x_low[0]) + gv[1] * (y - x_low[1]));
    // Four independent measures, run side by side below (each sum in its own fixed order,
    // so the numbers do not depend on the threads). The grid's volume and energies:
    let grid_sums = || {
        let a = active;
        let frac = liquid_fractions(&g, &st.phi, a);
        let aw = a.i1 - a.i0;
        let fr = |i: usize, j: usize| -> f64 {
            if a.contains(i, j) {
                frac[(j - a.j0) * aw + (i - a.i0)]
            } else {
                0.0
            }
        };
        let (mut vol, mut pe) = (0.0f64, 0.0f64);
        for j in a.j0..a.j1 {
            for i in a.i0..a.i1 {
                let f = fr(i, j);
                if f > 0.0 {
                    vol += f;
                    pe += f * pot((i as f64 + 0.5) * dx, (j as f64 + 0.5) * dx);
                }
            }
        }
        // kinetic energy on faces, weighted by the liquid fraction beside each face
        let mut ke = 0.0f64;
        let (wu, wv) = (u_window(&g, a), v_window(&g, a));
        for j in wu.2..wu.3 {
            for i in wu.0..wu.1 {
                let f = 0.5
                    * (if i > 0 { fr(i - 1, j) } else { 0.0 }
                        + if i < g.nx { fr(i, j) } else { 0.0 });
                let u = st.vel.u.at(i, j) as f64;
                ke += f * u * u;
            }
        }
        for j in wv.2..wv.3 {
            for i in wv.0..wv.1 {
                let f = 0.5
                    * (if j > 0 { fr(i, j - 1) } else { 0.0 }
                        + if j < g.ny { fr(i, j) } else { 0.0 });
                let v = st.vel.v.at(i, j) as f64;
                ke += f * v * v;
            }
        }
        (vol, pe, ke)
    };
    // the particles' energy
    let particle_energy = || {
        let p = &st.particles;
        let inv_dx = 1.0 / g.dx;
        let mut pe_p = 0.0f64;
        // marker particles (no velocity of their own) take the grid's, eight at a time
        // (bit for bit `grid_velocity`); the sum runs in particle order either way
        let mut grid_uv = [(0.0f32, 0.0f32); 8];
        for k in 0..p.len() {
            let (u, v) = if p.has_velocity() {
                (p.vx[k], p.vy[k])
            } else {
                if k % 8 == 0 {
                    grid_uv = grid_velocities_x8(&st.vel, inv_dx, &p.x[k..], &p.y[k..]);
                }
                grid_uv[k % 8]
            };
            pe_p += 0.5 * (u as f64 * u as f64 + v as f64 * v as f64)
                + pot(p.x[k] as f64, p.y[k] as f64);
        }
        pe_p
    };
    // the liquid cells' statistics
    let stats = || {
        let (mean_s, max_s, _, mean_p, n_liq) = liquid_stats(
            &g,
            &st.kinds,
            &st.vel,
            &st.pressure,
            div_target,
            liquid_region,
        );
        (mean_s, max_s, mean_p, n_liq)
    };
    // particles sharing a position (within each cell when the particles are binned, else a
    // hash of every particle)
    let eps = 1e-3 * g.dx;
    let coincident = || match bins {
        Some(b) => maintain::coincident_particles_binned(&g, &st.particles, b, eps),
        None => maintain::coincident_particles(&st.particles, eps),
    };
    let ((vol, pe, ke), ((pe_p, (mean_s, max_s, mean_p, n_liq)), coincident_particles)) =
        rayon::join(grid_sums, || {
            rayon::join(|| rayon::join(particle_energy, stats), coincident)
        });
    let cell_area = dx * dx;
    Measures {
        volume: vol * cell_area,
        kinetic_energy: 0.5 * mp.rho * ke * cell_area,
        potential_energy: mp.rho * pe * cell_area,
        particle_energy: mp.particle_mass * pe_p,
        mean_pressure: mean_p,
        mean_speed: mean_s,
        max_speed: max_s,
        max_divergence: projected_divergence,
        front_x: front_x(&g, &st.phi),
        surface_left: surface_height(&g, &st.phi, 0),
        surface_right: surface_height(&g, &st.phi, g.nx - 1),
        max_particles_per_cell,
        coincident_particles,
        liquid_cells: n_liq,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_interfaces_give_exact_areas() {
        let g = GridSize {
            nx: 20,
            ny: 20,
            dx: 0.1,
        };
        let mut phi = Field2::new(g.nx, g.ny, 0.0);
        // a 30° line: liquid below y = 0.7 + 0.3·x·tan(30°)... as a signed distance
        let (nxv, nyv) = (-(30f32.to_radians().sin()), 30f32.to_radians().cos());
        for j in 0..g.ny {
            for i in 0..g.nx {
                let (x, y) = ((i as f32 + 0.5) * g.dx, (j as f32 + 0.5) * g.dx);
                phi.set(i, j, nxv * x + nyv * (y - 0.7));
            }
        }
        // interior cells (away from the border corners) integrate exactly
        let region = Region {
            i0: 1,
            i1: 19,
            j0: 1,
            j1: 19,
        };
        let f = liquid_fractions(&g, &phi, region);
        let area: f64 = f.iter().sum::<f64>() * 0.01;
        // exact area below the line over x in [0.1, 1.9], y in [0.1, 1.9]
        let t = 30f64.to_radians().tan();
        let exact: f64 = {
            let n = 200000;
            (0..n)
                .map(|k| {
                    let x = 0.1 + 1.8 * (k as f64 + 0.5) / n as f64;
                    ((0.7 + x * t).clamp(0.1, 1.9) - 0.1) * 1.8 / n as f64
                })
                .sum()
        };
        assert!((area - exact).abs() < 1e-4, "{area} vs {exact}");
    }

    #[test]
    fn corner_means_are_the_checked_four_cell_means_bit_for_bit() {
        // reference: every corner averages the cells around it that exist, with the
        // bounds checked, in the same order
        let g = GridSize {
            nx: 9,
            ny: 7,
            dx: 0.1,
        };
        let mut phi = Field2::new(g.nx, g.ny, 0.0f32);
        let mut t = 0.29_f32;
        for j in 0..g.ny {
            for i in 0..g.nx {
                t = (t * 5.77 + 0.31) % 1.0;
                phi.set(i, j, (t - 0.5) * 0.3);
            }
        }
        phi.set(3, 3, -0.0);
        let reference = |region: Region| {
            let (w, h) = (region.i1 - region.i0, region.j1 - region.j0);
            let mut corners = Vec::with_capacity((w + 1) * (h + 1));
            for cj in 0..=h {
                for ci in 0..=w {
                    let (gi, gj) = ((region.i0 + ci) as isize, (region.j0 + cj) as isize);
                    let (mut s, mut n) = (0.0f32, 0);
                    for (di, dj) in [(-1, -1), (0, -1), (-1, 0), (0, 0)] {
                        let (ii, jj) = (gi + di, gj + dj);
                        if ii >= 0 && jj >= 0 && (ii as usize) < g.nx && (jj as usize) < g.ny {
                            s += phi.at(ii as usize, jj as usize);
                            n += 1;
                        }
                    }
                    corners.push(s / n as f32);
                }
            }
            fractions_from_corners(&phi, region, &corners)
        };
        for region in [
            Region::full(&g),
            Region {
                i0: 2,
                i1: 6,
                j0: 1,
                j1: 4,
            },
            Region {
                i0: 0,
                i1: 3,
                j0: 5,
                j1: 7,
            },
        ] {
            let got = liquid_fractions(&g, &phi, region);
            let want = reference(region);
            assert_eq!(
                got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{region:?}"
            );
        }
    }

    #[test]
    fn probes_find_the_surface() {
        let g = GridSize {
            nx: 10,
            ny: 10,
            dx: 0.1,
        };
        let mut phi = Field2::new(g.nx, g.ny, 0.0);
        for j in 0..g.ny {
            for i in 0..g.nx {
                let (x, y) = ((i as f32 + 0.5) * g.dx, (j as f32 + 0.5) * g.dx);
                phi.set(i, j, (y - 0.43).max(x - 0.62));
            }
        }
        assert!((surface_height(&g, &phi, 0) - 0.43).abs() < 1e-6);
        assert_eq!(surface_height(&g, &phi, 9), 0.0);
        assert!((front_x(&g, &phi) - 0.62).abs() < 1e-6);
    }
}
