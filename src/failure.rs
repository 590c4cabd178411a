//! The failure detector every run uses: it watches each frame's metrics for the ways the
//! seed's methods break (its §3.2: particles collapsing into a corner, water vanishing,
//! energy appearing from nowhere) and records, per failure, its name, the frame it first
//! happened and the measured value against its bound.

use serde::Serialize;

/// Bounds of the detector; [`Default`] gives the values used by `run`, `bench`,
/// `compare` and `stability`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectorParams {
    /// Largest tolerated |volume change| since frame 0 (%).
    pub volume_drift_pct: f64,
    /// Frames the volume bound must be exceeded in a row before it counts as drift: a
    /// splash's spray inflates the level set for a moment, a drift stays.
    pub volume_drift_frames: u64,
    /// Clumping: most particles in one cell above `clump_factor ×` the nominal count.
    pub clump_factor: f64,
    /// Clumping: fraction of all particles that share a position with another.
    pub coincident_fraction: f64,
    /// A substep's CFL number above `cfl_factor ×` the setting (the cap on substeps or a
    /// speed-up within the frame defeated the substepping). 2: RK3 particle steps beside
    /// a wall go unstable from about 2.5 cells per step (measured on `tilted`).
    pub cfl_factor: f64,
    /// Grid energy per unit liquid area above `(1 + energy_rise) ×` its start, in a scene
    /// without work input.
    pub energy_rise: f64,
}

impl Default for DetectorParams {
    fn default() -> Self {
        DetectorParams {
            volume_drift_pct: 5.0,
            volume_drift_frames: 30,
            clump_factor: 4.0,
            coincident_fraction: 0.01,
            cfl_factor: 2.0,
            energy_rise: 0.01,
        }
    }
}

/// Names of the failures, as written to `metrics.csv` and `summary.json`.
pub mod names {
    /// A NaN or infinity in the measured state.
    pub const NON_FINITE: &str = "non_finite";
    /// Volume drift beyond the bound.
    pub const VOLUME_DRIFT: &str = "volume_drift";
    /// Too many particles in one cell.
    pub const CLUMPING: &str = "clumping";
    /// Too many particles on one point.
    pub const COINCIDENT: &str = "coincident_particles";
    /// CFL number beyond what substepping allows.
    pub const CFL: &str = "cfl_exceeded";
    /// Energy rising with no work input.
    pub const ENERGY: &str = "energy_rise";
    /// A pressure solve stopped at its iteration cap.
    pub const PRESSURE: &str = "pressure_not_converged";
}

/// One failure: first occurrence and the worst value seen.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Failure {
    /// Which failure (see [`names`]).
    pub name: &'static str,
    /// Frame it first happened.
    pub first_frame: u64,
    /// Measured value at that frame.
    pub value: f64,
    /// The bound it crossed.
    pub bound: f64,
    /// Frames on which it was seen.
    pub frames: u64,
    /// Worst value seen (largest, or NaN for non-finite).
    pub worst: f64,
}

/// What the detector looks at in one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameCheck {
    /// Frame number.
    pub frame: u64,
    /// Every measured scalar must be finite.
    pub all_finite: bool,
    /// Volume change since frame 0 (%).
    pub volume_change_pct: f64,
    /// Most particles in one cell.
    pub max_particles_per_cell: usize,
    /// Nominal particles per cell.
    pub per_cell: usize,
    /// Particles sharing a position.
    pub coincident: usize,
    /// All particles.
    pub particles: usize,
    /// The substeps' largest actual CFL number.
    pub cfl: f64,
    /// The CFL setting.
    pub cfl_setting: f64,
    /// Grid energy per unit liquid area relative to frame 0 (1 = unchanged); `None` when
    /// the scene does work.
    pub energy_ratio: Option<f64>,
    /// Whether every pressure solve reached its tolerance.
    pub pressure_converged: bool,
    /// The worst relative residual of the frame.
    pub pressure_residual: f64,
}

/// Accumulates failures over a run.
#[derive(Clone, Debug, Default)]
pub struct Detector {
    /// Bounds.
    pub params: DetectorParams,
    failures: Vec<Failure>,
    /// Frames in a row with the volume beyond its bound.
    drift_run: u64,
}

impl Detector {
    /// A detector with the given bounds.
    pub fn new(params: DetectorParams) -> Self {
        Detector {
            params,
            failures: vec![],
            drift_run: 0,
        }
    }

    /// Every failure seen so far, in order of first occurrence.
    pub fn failures(&self) -> &[Failure] {
        &self.failures
    }

    /// Whether a failure of this name was seen.
    pub fn has(&self, name: &str) -> bool {
        self.failures.iter().any(|f| f.name == name)
    }

    fn record(&mut self, name: &'static str, frame: u64, value: f64, bound: f64) {
        match self.failures.iter_mut().find(|f| f.name == name) {
            Some(f) => {
                f.frames += 1;
                if value.is_nan() || value > f.worst {
                    f.worst = value;
                }
            }
            None => self.failures.push(Failure {
                name,
                first_frame: frame,
                value,
                bound,
                frames: 1,
                worst: value,
            }),
        }
    }

    /// Checks one frame; returns the names of the failures present in it.
    pub fn check(&mut self, c: &FrameCheck) -> Vec<&'static str> {
        let p = self.params;
        let mut now = vec![];
        let mut hit = |d: &mut Detector, name: &'static str, value: f64, bound: f64| {
            d.record(name, c.frame, value, bound);
            now.push(name);
        };
        if !c.all_finite {
            hit(self, names::NON_FINITE, f64::NAN, 0.0);
        }
        if c.volume_change_pct.abs() > p.volume_drift_pct {
            self.drift_run += 1;
        } else {
            self.drift_run = 0;
        }
        if self.drift_run >= p.volume_drift_frames.max(1) {
            hit(
                self,
                names::VOLUME_DRIFT,
                c.volume_change_pct.abs(),
                p.volume_drift_pct,
            );
        }
        let clump_bound = p.clump_factor * c.per_cell as f64;
        if c.max_particles_per_cell as f64 > clump_bound {
            hit(
                self,
                names::CLUMPING,
                c.max_particles_per_cell as f64,
                clump_bound,
            );
        }
        if c.particles > 0 {
            let frac = c.coincident as f64 / c.particles as f64;
            if frac > p.coincident_fraction {
                hit(self, names::COINCIDENT, frac, p.coincident_fraction);
            }
        }
        let cfl_bound = p.cfl_factor * c.cfl_setting;
        if c.cfl > cfl_bound {
            hit(self, names::CFL, c.cfl, cfl_bound);
        }
        if let Some(r) = c.energy_ratio {
            if r > 1.0 + p.energy_rise {
                hit(self, names::ENERGY, r, 1.0 + p.energy_rise);
            }
        }
        if !c.pressure_converged {
            hit(self, names::PRESSURE, c.pressure_residual, 0.0);
        }
        now
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calm() -> FrameCheck {
        FrameCheck {
            frame: 1,
            all_finite: true,
            volume_change_pct: 0.3,
            max_particles_per_cell: 7,
            per_cell: 4,
            coincident: 0,
            particles: 1000,
            cfl: 0.9,
            cfl_setting: 1.0,
            energy_ratio: Some(1.0),
            pressure_converged: true,
            pressure_residual: 1e-7,
        }
    }

    #[test]
    fn a_calm_frame_has_no_failure() {
        let mut d = Detector::default();
        assert!(d.check(&calm()).is_empty());
        assert!(d.failures().is_empty());
    }

    #[test]
    fn each_failure_is_named_with_its_first_frame_and_value() {
        let mut d = Detector::new(DetectorParams {
            volume_drift_frames: 1,
            ..Default::default()
        });
        let bad = FrameCheck {
            frame: 12,
            all_finite: false,
            volume_change_pct: -40.0,
            max_particles_per_cell: 900,
            coincident: 600,
            cfl: 9.0,
            energy_ratio: Some(1.2),
            pressure_converged: false,
            pressure_residual: 1e-2,
            ..calm()
        };
        let now = d.check(&bad);
        assert_eq!(now.len(), 7, "{now:?}");
        d.check(&FrameCheck {
            frame: 13,
            volume_change_pct: -60.0,
            ..calm()
        });
        let v = d.failures().iter().find(|f| f.name == names::VOLUME_DRIFT);
        let v = v.expect("volume drift recorded");
        assert_eq!(
            (v.first_frame, v.value, v.worst, v.frames),
            (12, 40.0, 60.0, 2)
        );
        assert!(d.has(names::CLUMPING) && d.has(names::NON_FINITE));
    }

    #[test]
    fn a_brief_volume_excursion_is_not_drift_but_a_lasting_one_is() {
        let mut d = Detector::default();
        let off = |frame| FrameCheck {
            frame,
            volume_change_pct: 8.0,
            ..calm()
        };
        for k in 1..=29 {
            assert!(d.check(&off(k)).is_empty());
        }
        assert!(d.check(&calm()).is_empty());
        for k in 31..=59 {
            assert!(d.check(&off(k)).is_empty());
        }
        assert_eq!(d.check(&off(60)), vec![names::VOLUME_DRIFT]);
        assert_eq!(d.failures()[0].first_frame, 60);
    }

    #[test]
    fn energy_is_not_checked_when_the_scene_does_work() {
        let mut d = Detector::default();
        let c = FrameCheck {
            energy_ratio: None,
            ..calm()
        };
        assert!(d.check(&c).is_empty());
    }
}
