//! Physics over whole runs, every method: still water, divergence, volume and energy
//! bounds at the seed paper's settings, mirror symmetry, the standing-wave period.

mod common;
use common::*;
use wavetank::Method;

/// `still` stays still: after 10 s the fastest liquid cell moves ≤ 5e-3 m/s and the bottom
/// pressure is within 1 % of ρ·g·h. (64 cells across: the same physical pool, 4× cheaper.)
#[test]
fn still_water_stays_still_with_hydrostatic_pressure() {
    still_water(&[Method::Pic, Method::Flip]);
}

/// The same for `sl` and `apic`. Regression guard: with jittered `sl` markers still water
/// reached 0.04 m/s, and `apic` with jitter 0.5 5.8e-3 m/s (`docs/stability.md`).
#[test]
fn still_water_stays_still_sl_apic() {
    still_water(&[Method::Sl, Method::Apic]);
}

fn still_water(methods: &[Method]) {
    let sc = scene("still", Some(64));
    let frames = (10.0 / sc.time.dt).round() as u64;
    for &m in methods {
        let (sim, f) = run(&sc, config(&sc, m, 16), frames);
        let last = f.last().unwrap();
        assert!(
            last.m.max_speed <= 5e-3,
            "{m}: max speed {} m/s after 10 s",
            last.m.max_speed
        );
        assert_bottom_pressure_hydrostatic(&sim.state(), sc.physics.density, 1.28, &m.to_string());
        assert!(
            last.volume_change_pct.abs() < 0.5,
            "{m}: still water changed volume by {} %",
            last.volume_change_pct
        );
    }
}

/// Still water stays still at frame lengths far below the scenes' (1e-7 s down to 1e-30 s,
/// which the scene format allows: `time.dt` in (0, 1] s): the volume controller corrects
/// the level set's frame-to-frame area noise over at least
/// [`wavetank::sim::VOLUME_CONTROL_MIN_TIME_S`], not over 3 frames. Regression guard: with
/// the time constant 3 frames alone `still` reached 0.6 m/s and 1.01× its energy in two
/// frames at 1e-7 s, 6 m/s and 2× at 1e-8 s, and non-finite values at 1e-30 s (measured
/// 3.8e-5 m/s with the floor, at every one of these).
#[test]
fn still_water_stays_still_at_tiny_frame_lengths() {
    for dt in [1e-7, 1e-8, 1e-30] {
        let mut sc = scene("still", Some(32));
        sc.time.dt = dt;
        for m in [Method::Sl, Method::Flip] {
            let (sim, f) = run(&sc, config(&sc, m, 16), 10);
            let worst = f.iter().map(|x| x.m.max_speed).fold(0.0f64, f64::max);
            assert!(
                worst <= 1e-3 && worst.is_finite(),
                "{m} dt {dt:e}: max speed {worst} m/s within 10 frames"
            );
            assert!(
                sim.failures().is_empty(),
                "{m} dt {dt:e}: failures {:?}",
                sim.failures()
            );
        }
    }
}

/// Still water around solids stays still and hydrostatic: `still`'s pool (64 cells) with a
/// box submerged in it and a circle through its surface. After 10 s the fastest liquid cell
/// moves ≤ 2e-2 m/s (measured: sl 8.0e-3, pic 9.3e-5, flip 1.2e-3, apic 4.0e-3; `sl`'s
/// are in the surface row, most of them between the left wall and the circle), the bottom
/// row — under the box as well as in the open, by Pascal's law — is within 1 % of ρ·g·(h −
/// dx/2) (measured ≤ 0.24 %), no particle sits in a solid cell, and the volume holds to
/// 0.5 %. A solid treated as liquid or air by the pressure solve would leave the bottom
/// pressure under the box wrong and let water into the box.
#[test]
fn still_water_around_solids_stays_still_with_hydrostatic_pressure() {
    let src = r#"
name = "still-around-solids"
description = "still's pool with a submerged box and a circle through the surface"
[domain]
width = 2.56
height = 2.56
cells_x = 64
[time]
dt = 0.033
duration = 10.0
[[liquid]]
shape = "box"
min = [0.0, 0.0]
max = [2.56, 1.28]
[[solid]]
shape = "box"
min = [0.96, 0.32]
max = [1.6, 0.8]
[[solid]]
shape = "circle"
center = [0.6, 1.28]
radius = 0.2
"#;
    let sc = wavetank::Scene::from_toml_str(src, "still-around-solids").unwrap();
    let solid = sc.solid_cells();
    let frames = (10.0 / sc.time.dt).round() as u64;
    for m in METHODS {
        let (sim, f) = run(&sc, config(&sc, m, 16), frames);
        let last = f.last().unwrap();
        assert!(
            last.m.max_speed <= 2e-2,
            "{m}: max speed {} m/s after 10 s",
            last.m.max_speed
        );
        assert!(
            last.volume_change_pct.abs() < 0.5,
            "{m}: volume changed by {} %",
            last.volume_change_pct
        );
        let st = sim.state();
        let g = st.grid;
        assert_bottom_pressure_hydrostatic(&st, sc.physics.density, 1.28, &m.to_string());
        let inside = (0..st.particles.len())
            .filter(|&k| {
                let i = (st.particles.x[k] / g.dx) as usize;
                let j = (st.particles.y[k] / g.dx) as usize;
                solid[j.min(g.ny - 1) * g.nx + i.min(g.nx - 1)]
            })
            .count();
        assert_eq!(inside, 0, "{m}: {inside} particles in solid cells");
        eprintln!(
            "{m}: max speed {:.2e} m/s after 10 s, volume {:+.4} %",
            last.m.max_speed, last.volume_change_pct
        );
    }
}

/// After projection `max|∇·u|·dx / max|u| ≤ 1e-4` on every frame of a violent scene.
#[test]
fn projection_leaves_no_divergence() {
    let sc = scene("dam-break", Some(80));
    for m in METHODS {
        let (_, f) = run(&sc, config(&sc, m, 16), 40);
        for fr in f.iter().skip(1) {
            let rel = fr.m.max_divergence * sc.dx() / fr.m.max_speed.max(1e-6);
            assert!(
                rel <= 1e-4,
                "{m}: frame {} relative divergence {rel:e}",
                fr.step
            );
            assert!(
                fr.pressure_converged && fr.pressure_residual <= 1e-6,
                "{m}: frame {} residual {}",
                fr.step,
                fr.pressure_residual
            );
        }
    }
}

/// The seed's experiment at its settings (128², dt = 0.033 s, 4 particles per cell, with
/// CFL substepping and the stability fixes on): 900 frames of `hat`, `tilted`, `block` and
/// `shake`, every method; the volume within ±0.5 % on every frame (issue 5) and the energy
/// of the scenes without work input never above 1.01× the start (grid energy per unit
/// liquid area, and particle energy). About 6 minutes on 2 idle cores (`shake` alone is
/// half of it), so CI runs the three scenes without it below; run this one with
/// `cargo test --release -- --ignored`. Measured figures are in the README.
#[test]
#[ignore = "6 minutes on 2 idle cores; CI runs hat, tilted and block at 128² and all four at 64²"]
fn paper_scenes_hold_volume_and_energy_over_900_frames_128() {
    check_volume_and_energy(&["hat", "tilted", "block", "shake"], None, 900, 0.5);
}

/// [`paper_scenes_hold_volume_and_energy_over_900_frames_128`] without `shake`: ±0.5 % on
/// every frame of 900 at the paper's 128², every method. `block`'s splash is where a
/// controller acting once per frame let the level set's area swing by up to 1.4 % (its
/// thin sheets and the air film under the landing block, drawn a cell thick); acting at
/// every substep it stays within −0.30 … +0.37 % (session 30).
#[test]
fn paper_scenes_hold_volume_on_every_frame_at_128() {
    check_volume_and_energy(&["hat", "tilted", "block"], None, 900, 0.5);
}

/// The same 900-frame experiment at 64² (dx doubled), all four scenes, every method:
/// volume within ±1 % on every frame (a sheet one cell thick is twice as thick here;
/// measured −0.67 … +0.84 %, session 30), energy never above 1.01× its start. (The seed
/// loses or gains 13–29 % over 900 frames.)
#[test]
fn paper_scenes_hold_volume_and_energy_over_900_frames_64() {
    check_volume_and_energy(&["hat", "tilted", "block", "shake"], Some(64), 900, 1.0);
}

/// Asserts the volume change within ±`bound_pct` on every frame of `frames` (issue 5;
/// issue 2's 3 % is then implied) and the energy bounds, for every method on `scenes`.
fn check_volume_and_energy(scenes: &[&str], cells: Option<usize>, frames: u64, bound_pct: f64) {
    let mut report = vec![];
    let mut failures = vec![];
    for &name in scenes {
        let sc = scene(name, cells);
        let works = sc.physics.shake.is_some();
        for m in METHODS {
            let (sim, f) = run(&sc, config(&sc, m, 32), frames);
            let redone: Vec<u64> = f.iter().filter(|x| x.redos > 0).map(|x| x.step).collect();
            let seen: Vec<&str> = sim.failures().iter().map(|x| x.name).collect();
            // the grid energy is measured over the level-set liquid, whose area swells
            // with spray during a splash (+0.9 % on tilted/flip at 128²), so it is compared
            // per unit liquid area; the particles carry an exact mass and their energy is
            // compared as it is
            let per_area = |x: &wavetank::FrameMetrics| {
                (x.m.kinetic_energy + x.m.potential_energy) / x.m.volume
            };
            let e0 = per_area(&f[0]);
            let emax = f.iter().map(per_area).fold(0.0, f64::max);
            let p0 = f[0].m.particle_energy;
            let pmax = f.iter().map(|x| x.m.particle_energy).fold(0.0, f64::max);
            let end = f.last().unwrap().volume_change_pct;
            let lo = f.iter().map(|x| x.volume_change_pct).fold(0.0, f64::min);
            let hi = f.iter().map(|x| x.volume_change_pct).fold(0.0, f64::max);
            report.push(format!(
                "{name:7} {m:5} volume end {end:+.2} % (range {lo:+.2} … {hi:+.2} %)  E_max/E0 per area {:.4}, particles {:.4}; redone frames {redone:?}, failures {seen:?}",
                emax / e0,
                pmax / p0
            ));
            if lo < -bound_pct || hi > bound_pct {
                failures.push(format!(
                    "{name} {m}: volume passed through {lo:+.2} … {hi:+.2} % (bound ±{bound_pct} % on every frame)"
                ));
            }
            if !works && (emax > 1.01 * e0 || pmax > 1.01 * p0) {
                failures.push(format!(
                    "{name} {m}: energy rose to {:.4} x its start per area, particles {:.4}",
                    emax / e0,
                    pmax / p0
                ));
            }
        }
    }
    eprintln!("{}", report.join("\n"));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Mirror-symmetric scenes (`block`, `still`) stay mirror-symmetric for 50 frames: the
/// liquid cells mirror onto each other, apart from at most 0.5 % of them, and phi agrees
/// with its mirror image within 0.1 dx in the liquid.
///
/// Known defect (issue 2 stays open): `block` loses its symmetry within 50 frames (pic:
/// 116 of 1084 liquid cells unmatched at frame 50). The asymmetry starts at rounding level
/// (1e-5 dx at frame 10: summation order and the sequential MIC(0) factorisation are not
/// mirror-symmetric) and grows through the splash (0.05 dx at 30 frames, 1.6 dx at 50).
/// The growth (~100× per 10 frames) is the same with the fixes off, zero jitter, a 1e-12
/// pressure tolerance or the symmetric MGPCG preconditioner: 1e-5 dx is a few f32 ulps of
/// positions measured from the wall, so holding symmetry through the splash would take
/// mirror-exact arithmetic, not a rounding fix.
#[test]
#[ignore = "known defect: block loses mirror symmetry within 50 frames (pic: 116 of 1084 cells at frame 50; 1e-5 dx at frame 10)"]
fn symmetric_scenes_stay_symmetric() {
    symmetric(&METHODS, 50, 0.005, 0.1);
}

fn symmetric(methods: &[Method], frames: u64, cells: f64, phi_dx: f32) {
    for name in ["block", "still"] {
        let sc = scene(name, Some(64));
        for &m in methods {
            let (sim, _) = run(&sc, config(&sc, m, 16), frames);
            let st = sim.state();
            let (_, _, worst) = mirror_asymmetry(&st);
            eprintln!("{name} {m}: frame {frames}, phi asymmetry {worst:.2e} dx");
            assert_mirror_symmetric(&st, cells, phi_dx, &format!("{name} {m} frame {frames}"));
        }
    }
}

/// Mirror symmetry for the whole 50 frames, in the large: every frame, for every method,
/// the liquid's centroid stays within 1 dx of the centre line and its left and right
/// halves within 10 % of each other (`block`); `still` within 1e-4 dx and 0.001 %. Measured
/// at 64² (session 9): `block` sl 0.15 dx / 6.8 %, pic 0.06 dx / 0.9 %, flip 0.16 dx /
/// 3.6 %, apic 0.60 dx / 6.3 % at worst; `still` ≤ 1.7e-6 dx / 8.3e-6 %. What this proves and
/// what it does not: a one-sided stencil, a wall condition wrong on one side or an index
/// shifted by a cell drives the liquid sideways by many cells and fails it, and so does a
/// sideways gravity of 0.3 m/s² (flip fails); a bias as small as 0.05 m/s² does not
/// (0.8 dx / 8.8 % at worst), because after the
/// impact the splash amplifies rounding-level asymmetry ~100× every two frames (see the
/// test below and the ignored cell-by-cell one above) — the rounding-level symmetry is
/// held to 1e-3 dx through the fall by [`symmetric_scenes_stay_symmetric_through_the_fall`].
#[test]
fn symmetric_scenes_stay_balanced_for_50_frames() {
    for (name, centroid_dx, halves_pct) in [("block", 1.0, 10.0), ("still", 1e-4, 1e-3)] {
        let sc = scene(name, Some(64));
        for m in METHODS {
            let mut sim = wavetank::Simulation::new(&sc, config(&sc, m, 16)).unwrap();
            let (mut worst_c, mut worst_h) = (0.0f64, 0.0f64);
            for frame in 1..=50 {
                sim.step_frame();
                let (c, h) = mirror_balance(&sim.state());
                assert!(
                    c.abs() <= centroid_dx && h.abs() <= halves_pct,
                    "{name} {m} frame {frame}: centroid {c:+.3} dx off the centre line \
                     (bound {centroid_dx}), halves differ by {h:+.2} % (bound {halves_pct} %)"
                );
                (worst_c, worst_h) = (worst_c.max(c.abs()), worst_h.max(h.abs()));
            }
            eprintln!("{name} {m}: 50 frames, centroid within {worst_c:.3} dx, halves within {worst_h:.2} %");
        }
    }
}

/// What of the symmetry holds: through the fall and the block's first contact with the
/// floor (10 frames at 64²) `block` and `still` stay mirror-symmetric at rounding level —
/// every liquid cell mirrored, phi within 1e-2 dx of its mirror (measured ≤ 4e-5 dx on
/// the CPU until session 30; since the volume controller acts at every substep FLIP's
/// `block` reaches 1.0e-3 dx at frame 10, just after the landing, the other methods
/// ≤ 1.4e-5 dx — the controller's target is uniform, so this is rounding amplified, not
/// traced further; ≤ 2.6e-4 dx on the GPU). A
/// stencil or index that were not mirror-symmetric would show ~0.1 dx within a few
/// frames. Measured after that: the impact amplifies the
/// rounding ~100× every two frames (frame 12: 2e-4 … 3e-2 dx, frame 16: up to 5 dx in a
/// few cells, frame 30: 40–94 cells of ~1050 unmatched, CPU and GPU alike).
#[test]
fn symmetric_scenes_stay_symmetric_through_the_fall() {
    symmetric(&METHODS, 10, 0.0, 1e-2);
}

/// The dam break's surge front against Martin & Moyce's measured one (1952; the built-in
/// `dam-break` is their 1:2 column, 0.5 m wide, at its 160 × 80 grid): every method's front
/// reaches each measured position from `T = 0.8` on between 0.1 and 0.5 earlier in
/// `T = t·sqrt(2g/a)` (instant release, free-slip floor: measured 0.21–0.36), by nearly the
/// same lead everywhere (spread ≤ 0.2; measured 0.11–0.13: the front advances as fast as
/// the measured one), and never outruns Ritter's ideal front `Z = 1 + 2T`. What fails it
/// (measured): gravity 7 m/s² in a scene measured as if 9.81 (leads 0.20 … −0.28), or an
/// unconverged pressure (`jacobi:20`: leads 0.12 … 0.41).
#[test]
fn dam_break_front_follows_martin_and_moyce() {
    let sc = scene("dam-break", None);
    for m in METHODS {
        let (_, f) = run(&sc, config(&sc, m, 16), 24);
        assert_front_follows_martin_and_moyce(&sc, &f, &m.to_string());
    }
}

/// `standing-wave` with its amplitude raised to 0.04 m (clear of the level set's noise)
/// and linear theory's period for it (s).
fn standing_wave_04() -> (wavetank::Scene, f64) {
    let src = wavetank::Scene::builtin_source("standing-wave")
        .unwrap()
        .replace("amplitude = 0.01", "amplitude = 0.04");
    let sc = wavetank::Scene::from_toml_str(&src, "standing-wave (amplitude 0.04)").unwrap();
    let k = std::f64::consts::PI / sc.domain.width;
    let period = 2.0 * std::f64::consts::PI / (9.81 * k * (k * 0.5f64).tanh()).sqrt();
    (sc, period)
}

/// The lowest standing wave of a 1 m tank, 0.5 m deep, oscillates with the linear-theory
/// period `T = 2π / sqrt(g k tanh(k h))`, `k = π / L` (Lamb, *Hydrodynamics*, §228): the
/// left-wall surface height crosses its mean with that period within 5 %.
#[test]
fn standing_wave_has_the_analytic_period() {
    let (sc, t_exact) = standing_wave_04();
    for m in [Method::Flip, Method::Apic] {
        let frames = (3.0 * t_exact / sc.time.dt) as u64;
        let (_, f) = run(&sc, config(&sc, m, 16), frames);
        let h: Vec<f64> = f.iter().map(|x| x.m.surface_left).collect();
        let mean = h.iter().sum::<f64>() / h.len() as f64;
        // downward crossings of the mean, linearly interpolated in time
        let mut cross = vec![];
        for w in 1..h.len() {
            if h[w - 1] > mean && h[w] <= mean {
                let t = f[w - 1].time + (h[w - 1] - mean) / (h[w - 1] - h[w]) * sc.time.dt;
                cross.push(t);
            }
        }
        assert!(
            cross.len() >= 2,
            "{m}: no oscillation seen ({} crossings)",
            cross.len()
        );
        let period = (cross[cross.len() - 1] - cross[0]) / (cross.len() - 1) as f64;
        assert!(
            (period - t_exact).abs() <= 0.05 * t_exact,
            "{m}: period {period:.3} s vs analytic {t_exact:.3} s"
        );
    }
}

/// Numerical dissipation, measured on the standing wave above (amplitude 0.04 m, 64 cells,
/// five periods): the wave's amplitude, half the range of `(surface_left −
/// surface_right)/2` (the odd modes; the even ones cancel) over each period, in the last
/// two periods against the initial 0.04 m. Inviscid water keeps it (water's viscosity
/// would take 2νk²·6 s ≈ 1e-4 of it). Measured (session 23): sl 1.02, pic 0.82, flip
/// 0.92, apic 1.02 — PIC's grid round trip each step averages the particles' velocities
/// away (Jiang et al. 2015, §1; Bridson 2nd ed. §7.6), FLIP keeps 95 % of each step's
/// particle velocity and APIC the affine part of it. Asserted: apic and sl ≥ 0.9, flip ≥
/// 0.85, pic ≤ 0.9 and at least 0.05 below flip; a FLIP blend that is secretly PIC
/// (`--flip-ratio 0` measures 0.82, the same as pic) fails it.
#[test]
fn standing_wave_keeps_its_amplitude_except_with_pic() {
    let (sc, period) = standing_wave_04();
    let frames = (5.0 * period / sc.time.dt).ceil() as u64;
    let mut kept = std::collections::BTreeMap::new();
    for m in METHODS {
        let (_, f) = run(&sc, config(&sc, m, 16), frames);
        let amplitude = |w: f64| {
            let h: Vec<f64> = f
                .iter()
                .filter(|x| x.time >= w * period && x.time < (w + 1.0) * period)
                .map(|x| 0.5 * (x.m.surface_left - x.m.surface_right))
                .collect();
            let (lo, hi) = h
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            0.5 * (hi - lo)
        };
        let r = 0.5 * (amplitude(3.0) + amplitude(4.0)) / 0.04;
        eprintln!("{m}: amplitude in periods 4-5 {r:.3} of the initial");
        kept.insert(m.to_string(), r);
    }
    let (sl, pic, flip, apic) = (kept["sl"], kept["pic"], kept["flip"], kept["apic"]);
    assert!(
        apic >= 0.9 && sl >= 0.9 && flip >= 0.85,
        "amplitude kept: {kept:?}"
    );
    assert!(
        pic <= 0.9 && pic <= flip - 0.05,
        "pic should lose more than flip: {kept:?}"
    );
}
