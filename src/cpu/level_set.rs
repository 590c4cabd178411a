//! Particles → signed distance at cell centres, then fast sweeping for the far field.
//!
//! * Near the particles: Zhu & Bridson 2005, "Animating sand as a fluid", §4 (also
//!   Bridson 2nd ed., §7.5.2): `phi(x) = |x − x̄| − r` with `x̄` the kernel-weighted mean of
//!   the particles within `R` and kernel `k(s) = max(0, 1 − s²)³`.
//! * Everywhere else: the cells next to the zero crossing keep their values (so the surface
//!   does not move) and the rest are recomputed by fast sweeping (Zhao 2005, "A fast sweeping
//!   method for eikonal equations"), four Gauss–Seidel orderings of the upwind update, giving
//!   `|∇phi| = 1`.

use super::bins::Bins;
use crate::grid::{Field2, GridSize, Region};
use crate::state::Particles;
use rayon::prelude::*;

/// Parameters of the particle level set, in cells.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelSetParams {
    /// Kernel radius `R` (cells). 1.0 gathers the 3×3 neighbouring cells.
    pub kernel_radius: f32,
    /// Particle radius `r` (cells). With `R = 1`, 0.3 puts a flat layer seeded 2×2 per cell
    /// 0.12 cells below the seeded cells' top edge and a particle disk's surface within
    /// 0.5 cells of the circle (calibrated by the tests below; 0.4 is flatter but rounder
    /// shapes come out 0.57 cells off).
    pub particle_radius: f32,
}

impl Default for LevelSetParams {
    fn default() -> Self {
        LevelSetParams {
            kernel_radius: 1.5,
            particle_radius: 0.5,
        }
    }
}

/// Zhu–Bridson estimate at every cell centre of `region`; cells with no particle within
/// `R` get `R − r` (a lower bound on their distance). Cells outside `region` are not written.
///
/// Particles within `R` of a box wall also count with their mirror image across it, so the
/// weighted mean `x̄` of a cell beside a wall is not pulled away from the wall. Without the
/// ghosts, wall and corner cells full of particles read as air (p = 0), become pressure
/// sinks, and particles pile up there (the seed's corner collapse, its §3.2).
pub fn phi_from_particles(
    g: &GridSize,
    p: &Particles,
    bins: &Bins,
    params: &LevelSetParams,
    region: Region,
    phi: &mut Field2<f32>,
) {
    let dx = g.dx;
    let rk = params.kernel_radius * dx;
    let inv_r2 = 1.0 / (rk * rk);
    let r = params.particle_radius * dx;
    let reach = params.kernel_radius.ceil() as isize;
    let nx = g.nx;
    let (width, height) = (g.width(), g.height());
    let (i0, i1) = (region.i0, region.i1);
    phi.data[region.j0 * nx..region.j1 * nx]
        .par_chunks_mut(nx)
        .enumerate()
        .for_each(|(jr, row)| {
            let j = (region.j0 + jr) as isize;
            let cy = (j as f32 + 0.5) * dx;
            // mirror planes of the box walls within the kernel (ghost particles)
            let (my, ny_img) = mirror_planes(cy, rk, height);
            for (i, out) in row.iter_mut().enumerate().take(i1).skip(i0) {
                let cx = (i as f32 + 0.5) * dx;
                let (mx, nx_img) = mirror_planes(cx, rk, width);
                // Σw, Σw·x, Σw·y over the particles (and wall images) within R
                let mut acc = [0.0f32; 3];
                let mut add = |px: f32, py: f32| {
                    let (ddx, ddy) = (px - cx, py - cy);
                    let s2 = (ddx * ddx + ddy * ddy) * inv_r2;
                    if s2 < 1.0 {
                        let t = 1.0 - s2;
                        let w = t * t * t;
                        acc[0] += w;
                        acc[1] += w * px;
                        acc[2] += w * py;
                    }
                };
                for jj in (j - reach)..=(j + reach) {
                    let range = bins.row_range(i as isize - reach, i as isize + reach, jj);
                    if nx_img == 1 && ny_img == 1 {
                        // away from the walls: no images, no image loop
                        for (&px, &py) in p.x[range.clone()].iter().zip(&p.y[range]) {
                            add(px, py);
                        }
                        continue;
                    }
                    for k in range {
                        for ox in &mx[..nx_img] {
                            for oy in &my[..ny_img] {
                                add(
                                    ox.map_or(p.x[k], |w| 2.0 * w - p.x[k]),
                                    oy.map_or(p.y[k], |h| 2.0 * h - p.y[k]),
                                );
                            }
                        }
                    }
                }
                let [sw, sx, sy] = acc;
                *out = if sw > 0.0 {
                    let (mx, my) = (sx / sw - cx, sy / sw - cy);
                    (mx * mx + my * my).sqrt() - r
                } else {
                    rk - r
                };
            }
        });
}

/// The images a kernel centred at coordinate `c` must count along one axis: the particle
/// itself (`None`) and, within `rk` of a box wall at 0 or `extent`, its mirror across that
/// wall (`Some(plane)`). Returns the images and how many of them are used.
#[inline]
fn mirror_planes(c: f32, rk: f32, extent: f32) -> ([Option<f32>; 2], usize) {
    if c < rk {
        ([None, Some(0.0)], 2)
    } else if c > extent - rk {
        ([None, Some(extent)], 2)
    } else {
        ([None, None], 1)
    }
}

/// Redistances `phi` inside `region` to a signed distance with `|∇phi| = 1`, keeping the
/// values of cells that have a 4-neighbour of the opposite sign (the zero crossing).
/// Values are capped at `cap` (m) in magnitude. Outside `region`, `phi` is left alone.
pub fn fast_sweep(g: &GridSize, region: Region, cap: f32, phi: &mut Field2<f32>) {
    let (w, h) = (region.i1 - region.i0, region.j1 - region.j0);
    if w == 0 || h == 0 {
        return;
    }
    let dx = g.dx;
    // Work on a region-local copy of |phi| with a fixed flag per cell.
    let mut d = vec![cap; w * h];
    let mut fixed = vec![false; w * h];
    let mut sign = vec![1.0f32; w * h];
    let at = |i: usize, j: usize| phi.data[(region.j0 + j) * g.nx + region.i0 + i];
    for j in 0..h {
        for i in 0..w {
            let v = at(i, j);
            let k = j * w + i;
            sign[k] = if v < 0.0 { -1.0 } else { 1.0 };
            let neg = v < 0.0;
            let opposite = |ii: usize, jj: usize| (at(ii, jj) < 0.0) != neg;
            let crossing = (i > 0 && opposite(i - 1, j))
                || (i + 1 < w && opposite(i + 1, j))
                || (j > 0 && opposite(i, j - 1))
                || (j + 1 < h && opposite(i, j + 1));
            if crossing {
                fixed[k] = true;
                d[k] = v.abs().min(cap);
            }
        }
    }
    let update = |d: &mut [f32], i: usize, j: usize| {
        let k = j * w + i;
        if fixed[k] {
            return;
        }
        let a = if i > 0 { d[k - 1] } else { f32::INFINITY }.min(if i + 1 < w {
            d[k + 1]
        } else {
            f32::INFINITY
        });
        let b = if j > 0 { d[k - w] } else { f32::INFINITY }.min(if j + 1 < h {
            d[k + w]
        } else {
            f32::INFINITY
        });
        let cand = if (a - b).abs() >= dx {
            a.min(b) + dx
        } else {
            0.5 * (a + b + (2.0 * dx * dx - (a - b) * (a - b)).sqrt())
        };
        if cand < d[k] {
            d[k] = cand;
        }
    };
    for _round in 0..2 {
        for j in 0..h {
            for i in 0..w {
                update(&mut d, i, j);
            }
        }
        for j in 0..h {
            for i in (0..w).rev() {
                update(&mut d, i, j);
            }
        }
        for j in (0..h).rev() {
            for i in (0..w).rev() {
                update(&mut d, i, j);
            }
        }
        for j in (0..h).rev() {
            for i in 0..w {
                update(&mut d, i, j);
            }
        }
    }
    for j in 0..h {
        let row = (region.j0 + j) * g.nx + region.i0;
        for i in 0..w {
            let k = j * w + i;
            phi.data[row + i] = sign[k] * d[k].min(cap);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::bins::sort_by_cell;

    fn disk_particles(g: &GridSize, c: (f32, f32), rad: f32) -> Particles {
        let mut p = Particles::default();
        for j in 0..g.ny {
            for i in 0..g.nx {
                for (sx, sy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                    let x = (i as f32 + sx) * g.dx;
                    let y = (j as f32 + sy) * g.dx;
                    if ((x - c.0).powi(2) + (y - c.1).powi(2)).sqrt() < rad {
                        p.x.push(x);
                        p.y.push(y);
                    }
                }
            }
        }
        p
    }

    #[test]
    fn disk_of_particles_gives_a_circle_signed_distance() {
        let g = GridSize {
            nx: 48,
            ny: 48,
            dx: 1.0 / 48.0,
        };
        let (c, rad) = ((0.5, 0.5), 0.3);
        let mut p = disk_particles(&g, c, rad);
        let mut bins = Bins::default();
        sort_by_cell(&g, &mut p, &mut Particles::default(), &mut bins);
        let mut phi = Field2::new(g.nx, g.ny, 1.0);
        let all = Region::full(&g);
        phi_from_particles(&g, &p, &bins, &LevelSetParams::default(), all, &mut phi);
        fast_sweep(&g, all, 10.0, &mut phi);
        let (mut near, mut far) = (0.0f32, 0.0f32);
        for j in 0..g.ny {
            for i in 0..g.nx {
                let x = (i as f32 + 0.5) * g.dx;
                let y = (j as f32 + 0.5) * g.dx;
                let exact = ((x - c.0).powi(2) + (y - c.1).powi(2)).sqrt() - rad;
                let e = (phi.at(i, j) - exact).abs();
                if exact.abs() <= 1.5 * g.dx {
                    near = near.max(e);
                } else {
                    far = far.max(e);
                }
            }
        }
        // the band the ghost-fluid solve, the volume and the drawing read
        assert!(near <= 0.5 * g.dx, "near-surface error {} dx", near / g.dx);
        // first-order sweeping accumulates up to about a cell towards the disk centre
        assert!(far <= 1.0 * g.dx, "far-field error {} dx", far / g.dx);
    }

    #[test]
    fn sweeping_gives_unit_gradient_away_from_the_surface() {
        let g = GridSize {
            nx: 32,
            ny: 32,
            dx: 0.1,
        };
        let mut phi = Field2::new(g.nx, g.ny, 0.0);
        for j in 0..g.ny {
            for i in 0..g.nx {
                // correct sign, wrong magnitude
                let y = (j as f32 + 0.5) * g.dx;
                phi.set(i, j, if y < 1.62 { -0.01 } else { 0.01 });
            }
        }
        // keep the crossing exact
        for i in 0..g.nx {
            phi.set(i, 15, 1.55 - 1.62);
            phi.set(i, 16, 1.65 - 1.62);
        }
        fast_sweep(&g, Region::full(&g), 100.0, &mut phi);
        for j in 0..g.ny {
            let y = (j as f32 + 0.5) * g.dx;
            assert!((phi.at(7, j) - (y - 1.62)).abs() < 1e-4, "row {j}");
        }
    }
}
