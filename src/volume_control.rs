//! The volume controller (issue 5's volume correction): a uniform divergence target over
//! the liquid from a PI controller on the relative error of the level set's liquid area,
//! in the form of Kim, Liu, Llamas, Jiao & Rossignac 2007, "Practical fluid simulation
//! with volume control", §4: `c = −(k_p x + k_i ∫x dt)/(x + 1)`.
//!
//! It runs as the `control_volume` stage at the start of **every substep**, once the
//! substep's level set is built, on both backends: the CPU in [`VolumeControl::update`],
//! the GPU in `shaders/measure.wgsl` (`control_volume`), which keeps the controller's state
//! in two control words so a frame of many substeps stays one submit. Sessions 1–29 ran it
//! once per frame, from the frame's closing measure; at one substep per frame the two are
//! the same bit for bit (the substep's level set is the one the frame's measure read), and
//! with CFL substeps the controller now sees a splash's thin sheet or a closing air pocket
//! within a substep instead of at the frame's end. Measured (session 30, CPU, 128², 900
//! frames, fixes on): every method's largest volume excursion on `hat`, `tilted`, `block`
//! and `shake` went from −1.08 … +1.42 % to within ±0.5 % (README, "Volume on the way").

/// The controller's settings for one substep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VolumeControl {
    /// The target liquid area (m²): the level set's at frame 0.
    pub volume0: f64,
    /// Proportional gain `k_p = 2.3/T` (1/s): an error decays tenfold over `T`.
    pub kp: f64,
    /// Integral gain `k_i = k_p²/16` (1/s²), Kim et al.'s choice (critically damped with
    /// a quarter of `k_p`'s bandwidth).
    pub ki: f64,
    /// The largest |target| (1/s): ±5 % of the volume per frame.
    pub cap: f64,
}

/// What the controller carries from one substep to the next.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VolumeControlState {
    /// The uniform divergence target of the next pressure solves (1/s; positive expands).
    pub divergence: f64,
    /// `∫x dt` of the relative area error `x` (s).
    pub integral: f64,
}

/// The shortest time constant `T` (s) of the controller ([`VolumeControl::for_substep`]).
///
/// The level set's area moves by ~1e-6 … 1e-3 of itself from step to step whatever the
/// step's length (the separation pushes particles by a fixed fraction of a cell; thin
/// sheets appear and vanish), and the controller turns an error `x` into a divergence
/// target `~x/T`, a velocity `~x h/T` over a depth `h` that stays in the particles. With
/// `T = N Δt` alone that velocity grows as `1/Δt`: `still` at `dt = 1e-7` s picked up
/// 0.6 m/s and 1.01× its energy in one frame, at `1e-8` s 6 m/s and 2×, and at `1e-30` s
/// the pressure overflowed (measured, session 23). 10 ms bounds the velocity by
/// `x h / 0.01 s`.
pub const VOLUME_CONTROL_MIN_TIME_S: f64 = 0.01;

/// The largest volume change the controller may ask for per frame (fraction).
pub const VOLUME_CONTROL_CAP_PER_FRAME: f64 = 0.05;

impl VolumeControl {
    /// The settings for a substep of `dt` (s) in frames of `frame_dt` (s): time constant
    /// `T = max(N dt, T_min)` with `N` = `steps` ([`crate::sim::Fixes::volume_steps`]) and
    /// `T_min` = [`VOLUME_CONTROL_MIN_TIME_S`], the target capped at
    /// [`VOLUME_CONTROL_CAP_PER_FRAME`] of the volume per frame.
    pub fn for_substep(volume0: f64, steps: f64, dt: f64, frame_dt: f64) -> VolumeControl {
        let t = (steps.max(1.0) * dt).max(VOLUME_CONTROL_MIN_TIME_S);
        let kp = 2.3 / t;
        VolumeControl {
            volume0,
            kp,
            ki: kp * kp / 16.0,
            cap: VOLUME_CONTROL_CAP_PER_FRAME / frame_dt,
        }
    }

    /// One update from the level set's liquid area `volume` (m²) at the start of a substep
    /// of `dt` (s). A non-finite error (a blown-up level set) asks for nothing and leaves
    /// the integral as it was.
    pub fn update(&self, volume: f64, dt: f64, s: VolumeControlState) -> VolumeControlState {
        let x = (volume - self.volume0) / self.volume0;
        if !x.is_finite() || self.volume0 <= 0.0 {
            return VolumeControlState {
                divergence: 0.0,
                integral: s.integral,
            };
        }
        let integral = s.integral + x * dt;
        let c = -(self.kp * x + self.ki * integral) / (x + 1.0).max(0.1);
        VolumeControlState {
            divergence: c.clamp(-self.cap, self.cap),
            integral,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn too_much_liquid_is_compressed_and_too_little_expanded() {
        let vc = VolumeControl::for_substep(2.0, 3.0, 0.01, 0.033);
        let s = vc.update(2.02, 0.01, VolumeControlState::default());
        // x = 0.01, T = 0.03 s: k_p x = 0.767, k_i ∫ = 367.4 · 1e-4
        let kp = 2.3 / 0.03;
        let expect = -(kp * 0.01 + kp * kp / 16.0 * 1e-4) / 1.01;
        assert!((s.divergence - expect).abs() < 1e-12, "{}", s.divergence);
        assert!((s.integral - 1e-4).abs() < 1e-15);
        let s = vc.update(1.98, 0.01, VolumeControlState::default());
        assert!(s.divergence > 0.0);
    }

    #[test]
    fn the_time_constant_has_a_floor_and_the_target_a_cap() {
        let vc = VolumeControl::for_substep(1.0, 3.0, 1e-7, 1e-7);
        assert!((vc.kp - 2.3 / VOLUME_CONTROL_MIN_TIME_S).abs() < 1e-9);
        let vc = VolumeControl::for_substep(1.0, 3.0, 0.01, 0.033);
        let s = vc.update(2.0, 0.01, VolumeControlState::default());
        assert_eq!(s.divergence, -VOLUME_CONTROL_CAP_PER_FRAME / 0.033);
    }

    #[test]
    fn a_non_finite_area_asks_for_nothing() {
        let vc = VolumeControl::for_substep(1.0, 3.0, 0.01, 0.033);
        let before = VolumeControlState {
            divergence: 0.5,
            integral: 0.25,
        };
        let s = vc.update(f64::NAN, 0.01, before);
        assert_eq!(s.divergence, 0.0);
        assert_eq!(s.integral, 0.25);
    }

    /// A model water body whose area follows the target exactly (`V' = c V`) settles on
    /// the target from a 1 % error without overshooting by more than a tenth of it.
    #[test]
    fn a_model_volume_settles_without_ringing() {
        let dt = 0.003;
        let vc = VolumeControl::for_substep(1.0, 3.0, dt, 0.033);
        let (mut v, mut s) = (1.01f64, VolumeControlState::default());
        let mut lowest = v;
        for _ in 0..200 {
            s = vc.update(v, dt, s);
            v *= 1.0 + s.divergence * dt;
            lowest = lowest.min(v);
        }
        assert!((v - 1.0).abs() < 1e-4, "{v}");
        assert!(lowest > 1.0 - 1e-3, "{lowest}");
    }
}
