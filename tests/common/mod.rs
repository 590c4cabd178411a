//! Helpers shared by the integration tests.
#![allow(dead_code)]

use wavetank::grid::CellKind;
use wavetank::state::State;
use wavetank::{FrameMetrics, Method, Scene, SimConfig, Simulation};

/// A built-in scene at `cells` cells along x.
pub fn scene(name: &str, cells: Option<usize>) -> Scene {
    let s = Scene::builtin(name).expect("built-in scene");
    match cells {
        Some(n) => s.with_cells_x(n).expect("resolution"),
        None => s,
    }
}

/// The scene's settings with a method and a substep cap.
pub fn config(scene: &Scene, method: Method, max_substeps: u32) -> SimConfig {
    let mut c = SimConfig::from_scene(scene);
    c.method = method;
    c.max_substeps = max_substeps;
    c.threads = 2;
    c
}

/// Runs `frames` frames and returns every frame's metrics (frame 0 first).
pub fn run(scene: &Scene, cfg: SimConfig, frames: u64) -> (Simulation, Vec<FrameMetrics>) {
    let mut sim = Simulation::new(scene, cfg).expect("simulation");
    let mut out = vec![sim.measure_now()];
    for _ in 0..frames {
        out.push(sim.step_frame());
    }
    (sim, out)
}

/// All four methods.
pub const METHODS: [Method; 4] = [Method::Sl, Method::Pic, Method::Flip, Method::Apic];

/// How far `st` is from its mirror image about the box's vertical centre line: liquid
/// cells, liquid cells whose mirror cell is not liquid, and the largest |phi − mirrored
/// phi| over cells liquid on both sides (in units of dx).
pub fn mirror_asymmetry(st: &State) -> (usize, usize, f32) {
    let g = st.grid;
    let (mut liquid, mut mismatched) = (0usize, 0usize);
    let mut worst = 0.0f32;
    for j in 0..g.ny {
        for i in 0..g.nx {
            let a = st.kinds.at(i, j) == CellKind::Liquid;
            let b = st.kinds.at(g.nx - 1 - i, j) == CellKind::Liquid;
            liquid += a as usize;
            mismatched += (a != b) as usize;
            if a && b {
                worst = worst.max((st.phi.at(i, j) - st.phi.at(g.nx - 1 - i, j)).abs());
            }
        }
    }
    (liquid, mismatched, worst / g.dx)
}

/// The liquid's balance about the box's vertical centre line, from phi's sub-cell liquid
/// fraction `clamp(1/2 − phi/dx, 0, 1)` per cell: the centroid's offset from the centre
/// line (dx) and the left half's area minus the right half's (% of the liquid's area).
pub fn mirror_balance(st: &State) -> (f64, f64) {
    let g = st.grid;
    let (mut area, mut moment, mut left_minus_right) = (0.0f64, 0.0f64, 0.0f64);
    for j in 0..g.ny {
        for i in 0..g.nx {
            let f = (0.5 - st.phi.at(i, j) / g.dx).clamp(0.0, 1.0) as f64;
            let x = i as f64 + 0.5 - g.nx as f64 / 2.0;
            area += f;
            moment += f * x;
            left_minus_right += if x < 0.0 { f } else { -f };
        }
    }
    (moment / area, 100.0 * left_minus_right / area)
}

/// Asserts the mirror symmetry of [`mirror_asymmetry`]: at most a fraction `cells` of the
/// liquid cells without a mirror image, phi within `phi_dx` dx of its mirror.
pub fn assert_mirror_symmetric(st: &State, cells: f64, phi_dx: f32, what: &str) {
    let (liquid, mismatched, worst) = mirror_asymmetry(st);
    assert!(
        mismatched as f64 <= cells * liquid as f64,
        "{what}: {mismatched} of {liquid} liquid cells have no mirror image"
    );
    assert!(
        worst <= phi_dx,
        "{what}: phi differs from its mirror by {worst} dx"
    );
}

/// Asserts what `dam_break_front_follows_martin_and_moyce` (tests/physics.rs) states of a
/// dam break's frames: the front never outruns Ritter's `Z = 1 + 2T` (by more than a
/// cell), reaches the far wall, and reaches every measured position of Martin & Moyce from
/// `T = 0.8` on between 0.1 and 0.5 earlier in `T`, the leads within 0.2 of each other.
pub fn assert_front_follows_martin_and_moyce(sc: &Scene, f: &[FrameMetrics], what: &str) {
    use wavetank::surge_front::{lead, lead_range, ritter, series, Column};
    let column = Column::of(sc).expect("a Martin & Moyce column");
    let s = series(f, &column);
    let cell = sc.dx() / column.width; // the level set's front is good to a cell
    for &(t, z) in &s {
        assert!(
            z <= ritter(t) + cell,
            "{what}: front Z {z:.2} at T {t:.2} outruns Ritter's"
        );
    }
    assert!(
        s.last().unwrap().1 >= column.tank_widths * 0.999,
        "{what}: the front did not reach the far wall: {s:?}"
    );
    let l = lead(&s);
    let got: Vec<f64> = l.iter().filter_map(|p| p.1).collect();
    assert_eq!(got.len(), l.len(), "{what}: positions not reached: {l:?}");
    let (lo, hi) = lead_range(&l).expect("every position reached");
    eprintln!(
        "{what}: lead dT {lo:.3} … {hi:.3} over {} positions",
        got.len()
    );
    assert!(
        lo >= 0.1 && hi <= 0.5 && hi - lo <= 0.2,
        "{what}: leads {lo:.3} … {hi:.3} (allowed 0.1 … 0.5, spread ≤ 0.2): {l:?}"
    );
}

/// Asserts the hydrostatic pressure in the bottom row of `st`: every cell within 1 % of
/// ρ·g·(depth − dx/2), the pressure at the first row of cell centres under a surface at
/// `depth` (m), g = 9.81 m/s².
pub fn assert_bottom_pressure_hydrostatic(st: &State, density: f64, depth: f64, what: &str) {
    let g = st.grid;
    let expect = density * 9.81 * (depth - 0.5 * g.dx as f64);
    for i in 0..g.nx {
        let p = st.pressure.at(i, 0) as f64;
        assert!(
            (p - expect).abs() <= 0.01 * expect,
            "{what}: bottom pressure {p} Pa vs {expect} Pa at column {i}"
        );
    }
}

/// Runs `wavetank ARGS --out OUT` with `OUT/BLOCKED` made a folder first, so that writing
/// the file `BLOCKED` fails; asserts exit 1 and an error naming that file, and returns the
/// command's stdout and stderr.
pub fn run_with_a_blocked_output(
    args: &[&str],
    out: &std::path::Path,
    blocked: &str,
) -> (String, String) {
    std::fs::create_dir_all(out.join(blocked)).unwrap();
    let done = output_into(args, out);
    let err = String::from_utf8_lossy(&done.stderr).into_owned();
    assert_eq!(done.status.code(), Some(1), "{err}");
    let name = std::path::Path::new(blocked)
        .file_name()
        .unwrap()
        .to_str()
        .unwrap();
    assert!(err.contains("cannot write") && err.contains(name), "{err}");
    assert_eq!(err.matches(name).count(), 1, "the file named once: {err}");
    (String::from_utf8_lossy(&done.stdout).into_owned(), err)
}

/// What `wavetank ARGS --out OUT` printed and returned.
pub fn output_into(args: &[&str], out: &std::path::Path) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_wavetank"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// Runs `wavetank ARGS --out OUT`; returns its exit code and stderr.
pub fn run_into(args: &[&str], out: &std::path::Path) -> (Option<i32>, String) {
    let done = output_into(args, out);
    let err = String::from_utf8_lossy(&done.stderr).into_owned();
    (done.status.code(), err)
}

/// Runs `wavetank ARGS --out OUT` and asserts it is refused as bad input: exit 2, with each
/// of `want` in its message.
pub fn assert_refused(args: &[&str], out: &std::path::Path, want: &[&str]) {
    let (code, err) = run_into(args, out);
    assert_eq!(code, Some(2), "{args:?}: {err}");
    for w in want {
        assert!(err.contains(w), "{args:?}: {w:?} not in {err}");
    }
}
