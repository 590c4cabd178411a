//! The dam break's surge front against experiment: Martin & Moyce (1952), "An
//! experimental study of the collapse of liquid columns on a rigid horizontal plane",
//! *Phil. Trans. R. Soc. A* 244, 312–324.
//!
//! A column `a` wide and `n² a` high stands against the left wall of a long tank and is
//! released at `t = 0`; the front (the furthest liquid on the floor) is at `z(t)`. In the
//! paper's units `Z = z/a` and `T = t·sqrt(2g/a)` (its `n √(g/a)` with `n² = 2`) the
//! curve does not depend on `a` or `g`, so any column of height 2 × width can be compared
//! with the measured one. The built-in `dam-break` scene is such a column (0.5 m × 1.0 m).
//!
//! What to expect: the simulation releases the column instantly and its walls and floor
//! are free-slip, so its front runs ahead of the measured one. Measured (session 23,
//! `dam-break` at 160 × 80, every method): from `T ≈ 0.8` on, the simulated front reaches
//! each measured position `ΔT` = 0.21–0.36 earlier, nearly the same lead at every point
//! (a spread of 0.11–0.13 across the points), and the 80- and 320-cell grids give the same
//! leads within 0.07. A lead that stays constant is a shift in the start, not a different
//! speed: the simulated front advances as fast as the measured one.

use crate::scene::{Scene, Shape};
use crate::series::M4Series;
use crate::sim::FrameMetrics;

/// Martin & Moyce's surge front for `n² = 2` (their 2.25 in column): `(T, Z)` with
/// `T = t·sqrt(2g/a)`, `Z = z/a`, the positions at the half-inch marks of the tank
/// (steps of `Z = 2/9`), as the particle-method literature reproduces them for validation
/// (e.g. Koshizuka & Oka 1996, *Nucl. Sci. Eng.* 123). Transcribed, not re-measured; an
/// independent digitisation of the same experiment agrees within 0.05 in `T` at equal
/// `Z` (checked at `Z` = 1.22, 1.47, 2.29 and 3.00).
pub const MARTIN_MOYCE: [(f64, f64); 15] = [
    (0.41, 1.11),
    (0.84, 1.22),
    (1.19, 1.44),
    (1.43, 1.67),
    (1.63, 1.89),
    (1.83, 2.11),
    (1.98, 2.33),
    (2.20, 2.56),
    (2.32, 2.78),
    (2.51, 3.00),
    (2.65, 3.22),
    (2.83, 3.44),
    (2.98, 3.67),
    (3.11, 3.89),
    (3.33, 4.11),
];

/// The first measured instant compared in [`lead`]: before it the experiment's column is
/// still being released (its front has moved 0.11 a by `T = 0.41` and 0.22 a by 0.84,
/// where the instantly released simulation has moved 0.14 a and 0.42 a).
pub const RELEASE_T: f64 = 0.8;

/// A column that Martin & Moyce's curve applies to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Column {
    /// Width `a` (m).
    pub width: f64,
    /// Gravity's magnitude (m/s²).
    pub gravity: f64,
    /// The tank's length in column widths (the front stops there).
    pub tank_widths: f64,
}

impl Column {
    /// The column of `scene` when the scene is a Martin & Moyce dam break: its liquid one
    /// box from the floor at the left wall, twice as high as wide (within 0.1 %), below the
    /// lid, no solids, and gravity straight down with no shaking.
    pub fn of(scene: &Scene) -> Option<Column> {
        let [Shape::Box { min, max }] = scene.liquid.as_slice() else {
            return None;
        };
        let [gx, gy] = scene.physics.gravity;
        let (a, h) = (max[0] - min[0], max[1] - min[1]);
        let column = min == &[0.0, 0.0]
            && scene.solid.is_empty()
            && scene.physics.shake.is_none()
            && gx == 0.0
            && gy < 0.0
            && (h / a - 2.0).abs() <= 2e-3
            && max[1] < scene.domain.height;
        column.then(|| Column {
            width: a,
            gravity: -gy,
            tank_widths: scene.domain.width / a,
        })
    }

    /// `T = t·sqrt(2g/a)` of a time `t` (s).
    pub fn t_of(&self, t: f64) -> f64 {
        t * (2.0 * self.gravity / self.width).sqrt()
    }
}

/// The front over time in Martin & Moyce's units, `(T, Z)` per frame, up to the frame it
/// reaches the far wall (after which `front_x` measures the wall, not the surge).
pub fn series(frames: &[FrameMetrics], column: &Column) -> Vec<(f64, f64)> {
    let mut track = FrontTrack::new(*column);
    frames.iter().for_each(|f| track.add(f));
    track.points()
}

/// [`series`] built one frame at a time in bounded memory: every frame of a run of up to
/// [`crate::series::DEFAULT_CAPACITY`] frames, an M4 reduction ([`M4Series`]) of a longer
/// one, in which the instant a position is first reached is known to within a bucket.
#[derive(Clone, Debug)]
pub struct FrontTrack {
    /// The column.
    pub column: Column,
    points: M4Series,
    reached_wall: bool,
}

impl FrontTrack {
    /// An empty track of `column`'s front.
    pub fn new(column: Column) -> FrontTrack {
        FrontTrack {
            column,
            points: M4Series::default(),
            reached_wall: false,
        }
    }

    /// Adds a frame's front; frames after the one that reached the far wall are ignored.
    pub fn add(&mut self, f: &FrameMetrics) {
        if self.reached_wall {
            return;
        }
        let z = f.m.front_x / self.column.width;
        self.points.push(self.column.t_of(f.time), z);
        self.reached_wall = z >= self.column.tank_widths * (1.0 - 1e-6);
    }

    /// The `(T, Z)` points so far.
    pub fn points(&self) -> Vec<(f64, f64)> {
        self.points.points()
    }
}

/// Ritter's (1892) front for the ideal shallow-water dam break, `Z = 1 + 2T` for
/// `n² = 2` (front speed `2 sqrt(g n² a)`): a front released instantly with no friction
/// and no vertical acceleration, which a real column cannot outrun.
pub fn ritter(t: f64) -> f64 {
    1.0 + 2.0 * t
}

/// How much earlier the simulated front reaches each measured position: for every
/// point `(T_m, Z_m)` of [`MARTIN_MOYCE`] from [`RELEASE_T`] on, `T_m − T_s` with `T_s`
/// the (linearly interpolated) instant the series first reaches `Z_m`; `None` for a point
/// the series never reaches.
pub fn lead(series: &[(f64, f64)]) -> Vec<(f64, Option<f64>)> {
    MARTIN_MOYCE
        .iter()
        .filter(|p| p.0 >= RELEASE_T)
        .map(|&(tm, zm)| {
            let reached = series.windows(2).find(|w| w[1].1 >= zm).map(|w| {
                let ((t0, z0), (t1, z1)) = (w[0], w[1]);
                if z1 > z0 {
                    t0 + (zm - z0).max(0.0) / (z1 - z0) * (t1 - t0)
                } else {
                    t1
                }
            });
            (tm, reached.map(|ts| tm - ts))
        })
        .collect()
}

/// The least and the largest lead of [`lead`]'s result over the positions reached;
/// `None` when none was reached.
pub fn lead_range(lead: &[(f64, Option<f64>)]) -> Option<(f64, f64)> {
    lead.iter().filter_map(|p| p.1).fold(None, |r, d| match r {
        None => Some((d, d)),
        Some((lo, hi)) => Some((lo.min(d), hi.max(d))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builtin_dam_break_is_a_martin_moyce_column() {
        let sc = Scene::builtin("dam-break").unwrap();
        let c = Column::of(&sc).expect("dam-break is a 1:2 column");
        assert_eq!(c.width, 0.5);
        assert_eq!(c.tank_widths, 6.4);
        assert!((c.t_of(1.0) - (2.0f64 * 9.81 / 0.5).sqrt()).abs() < 1e-12);
        for name in ["tilted", "block", "still", "hat"] {
            assert_eq!(Column::of(&Scene::builtin(name).unwrap()), None, "{name}");
        }
    }

    #[test]
    fn a_front_shifted_in_time_has_that_lead_everywhere() {
        // the measured curve itself, 0.3 earlier and finely resampled
        let mut s = vec![(0.0, 1.0)];
        for w in MARTIN_MOYCE.windows(2) {
            for k in 0..10 {
                let f = k as f64 / 10.0;
                let t = w[0].0 + f * (w[1].0 - w[0].0);
                s.push((t - 0.3, w[0].1 + f * (w[1].1 - w[0].1)));
            }
        }
        s.push((MARTIN_MOYCE[14].0 - 0.3, MARTIN_MOYCE[14].1));
        let l = lead(&s);
        assert_eq!(l.len(), 14);
        for &(t, d) in &l {
            assert!((d.unwrap() - 0.3).abs() < 1e-9, "T {t}: lead {d:?}");
        }
        let (lo, hi) = lead_range(&l).unwrap();
        assert!((lo - 0.3).abs() < 1e-9 && (hi - 0.3).abs() < 1e-9);
        assert_eq!(lead_range(&[(1.0, None)]), None);
        // a front that stops short reaches none of the later points
        let short: Vec<_> = s.iter().copied().filter(|p| p.1 < 2.0).collect();
        assert!(lead(&short).iter().any(|p| p.1.is_none()));
    }
}
