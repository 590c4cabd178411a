//! The interactive view's renderer (`src/view/render.rs`) drawn headless into an offscreen
//! texture: a disc of liquid turning as a solid body, compared with a stored reference PNG
//! (`tests/data/view_disc.png`) within a tolerance, plus analytic checks (liquid colour
//! inside the disc, air outside, the speed colour map along a radius).
//!
//! Needs a wgpu adapter (hardware, else lavapipe). Without one the tests print one line and
//! pass, unless `WAVETANK_REQUIRE_GPU=1` (set by `.ci/run`). `WAVETANK_BLESS=1` rewrites
//! the reference.

use wavetank::gpu::{AdapterChoice, GpuContext};
use wavetank::grid::{CellKind, GridSize};
use wavetank::state::State;
use wavetank::view::render::{render_to_image, speed_colour, Layers, ViewStyle};

const NX: usize = 64;
const NY: usize = 48;
const SCALE: u32 = 8;
const CENTRE: [f32; 2] = [0.45, 0.34];
const RADIUS: f32 = 0.22;
const OMEGA: f32 = 5.0;
const VMAX: f32 = 1.5;

fn device() -> Option<(wgpu::Device, wgpu::Queue)> {
    for choice in [AdapterChoice::Hardware, AdapterChoice::Software] {
        if let Ok(c) = GpuContext::new(&choice) {
            return Some((c.device, c.queue));
        }
    }
    if std::env::var("WAVETANK_REQUIRE_GPU").is_ok_and(|v| v == "1") {
        panic!("WAVETANK_REQUIRE_GPU=1 but no GPU adapter (hardware or lavapipe) was found");
    }
    eprintln!(
        "skipping view render tests: no wgpu adapter (install mesa-vulkan-drivers for lavapipe)"
    );
    None
}

/// A disc of liquid (exact signed distance), rotating at `OMEGA` rad/s, a 4x4 solid block
/// in the top-right corner and a ring of particles.
fn disc_state() -> State {
    let dx = 1.0 / NX as f32;
    let g = GridSize { nx: NX, ny: NY, dx };
    let mut st = State::empty(g);
    for j in 0..NY {
        for i in 0..NX {
            let x = (i as f32 + 0.5) * dx - CENTRE[0];
            let y = (j as f32 + 0.5) * dx - CENTRE[1];
            let d = (x * x + y * y).sqrt() - RADIUS;
            st.phi.data[g.cell(i, j)] = d;
            st.kinds.data[g.cell(i, j)] = if d < 0.0 {
                CellKind::Liquid
            } else {
                CellKind::Air
            };
            if i >= NX - 4 && j >= NY - 4 {
                st.solid.data[g.cell(i, j)] = true;
                st.kinds.data[g.cell(i, j)] = CellKind::Solid;
            }
        }
    }
    for j in 0..NY {
        for i in 0..=NX {
            let y = (j as f32 + 0.5) * dx - CENTRE[1];
            st.vel.u.data[g.uidx(i, j)] = -OMEGA * y;
        }
    }
    for j in 0..=NY {
        for i in 0..NX {
            let x = (i as f32 + 0.5) * dx - CENTRE[0];
            st.vel.v.data[g.vidx(i, j)] = OMEGA * x;
        }
    }
    for k in 0..48 {
        let a = k as f32 / 48.0 * std::f32::consts::TAU;
        st.particles.x.push(CENTRE[0] + 0.6 * RADIUS * a.cos());
        st.particles.y.push(CENTRE[1] + 0.6 * RADIUS * a.sin());
    }
    st
}

fn style() -> ViewStyle {
    ViewStyle {
        layers: Layers {
            particles: true,
            ..Layers::default()
        },
        speed_max: VMAX,
        point_px: 3.0,
        ..ViewStyle::default()
    }
}

/// Pixel (column, row from the top) of a point in metres.
fn pixel(x: f32, y: f32) -> (u32, u32) {
    let s = (NX as u32 * SCALE) as f32; // pixels per metre (width 1 m)
    let h = NY as u32 * SCALE;
    ((x * s) as u32, h - 1 - (y * s) as u32)
}

fn close(a: [u8; 4], b: [u8; 3], tol: i32) -> bool {
    (0..3).all(|k| (a[k] as i32 - b[k] as i32).abs() <= tol)
}

#[test]
fn disc_matches_the_reference_and_the_colour_maps() {
    let Some((device, queue)) = device() else {
        return;
    };
    let st = disc_state();
    let (w, h) = (NX as u32 * SCALE, NY as u32 * SCALE);
    let img = render_to_image(&device, &queue, &st, &style(), w, h).expect("render");
    assert_eq!(img.dimensions(), (w, h));

    // analytic: air far outside, liquid coloured by speed inside, solids in their corner
    let air = wavetank::render::AIR;
    for (x, y) in [(0.05, 0.7), (0.9, 0.1), (0.05, 0.05), (0.8, 0.5)] {
        let (px, py) = pixel(x, y);
        let got = img.get_pixel(px, py).0;
        assert!(close(got, air, 3), "air at ({x}, {y}) drew {got:?}");
    }
    for r in [0.05f32, 0.1, 0.18] {
        // a point off the particle ring
        let (px, py) = pixel(CENTRE[0] + r * 0.8, CENTRE[1] - r * 0.6);
        let want = speed_colour(OMEGA * r / VMAX);
        let got = img.get_pixel(px, py).0;
        assert!(
            close(got, want, 10),
            "liquid at radius {r} drew {got:?}, want {want:?}"
        );
    }
    let (px, py) = pixel(1.0 - 2.0 / NX as f32, 0.75 - 2.0 / NX as f32);
    let solid = wavetank::render::SOLID;
    assert!(close(img.get_pixel(px, py).0, solid, 3), "solid block");
    // the edge is anti-aliased: some pixels of the boundary are between air and liquid
    let row = pixel(0.0, CENTRE[1]).1;
    let edge_x = ((CENTRE[0] + RADIUS) * (NX as u32 * SCALE) as f32) as u32;
    let mixed = (edge_x - 3..edge_x + 3)
        .filter(|&x| {
            let p = img.get_pixel(x, row).0;
            !close(p, air, 6) && !close(p, speed_colour(OMEGA * RADIUS / VMAX), 6)
        })
        .count();
    assert!(mixed >= 1, "no anti-aliased pixels at the disc's edge");
    // liquid fraction ≈ the disc's area fraction
    // (the 2-pixel wall frame left out)
    let liquid = img
        .enumerate_pixels()
        .filter(|(x, y, _)| *x >= 4 && *y >= 4 && *x < w - 4 && *y < h - 4)
        .filter(|(_, _, p)| !close(p.0, air, 6) && !close(p.0, solid, 6))
        .count() as f64
        / (w * h) as f64;
    let area = std::f64::consts::PI * (RADIUS as f64).powi(2) / (NY as f64 / NX as f64);
    assert!(
        (liquid - area).abs() < 0.03,
        "liquid fraction {liquid:.3}, disc {area:.3}"
    );

    // against the stored reference
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/view_disc.png");
    if std::env::var("WAVETANK_BLESS").is_ok_and(|v| v == "1") {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        img.save(&path).unwrap();
        eprintln!("wrote {}", path.display());
    }
    let reference = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (WAVETANK_BLESS=1 writes it)", path.display()))
        .to_rgba8();
    assert_eq!(reference.dimensions(), img.dimensions());
    let mut sum = 0u64;
    let mut far = 0usize;
    for (a, b) in img.pixels().zip(reference.pixels()) {
        let d = (0..3)
            .map(|k| (a.0[k] as i32 - b.0[k] as i32).unsigned_abs())
            .max()
            .unwrap();
        sum += d as u64;
        if d > 24 {
            far += 1;
        }
    }
    let mean = sum as f64 / (w * h) as f64;
    let far_frac = far as f64 / (w * h) as f64;
    assert!(
        mean < 1.0 && far_frac < 0.002,
        "differs from the reference: mean {mean:.3} levels, {far_frac:.4} of pixels by > 24"
    );
}

#[test]
fn every_layer_draws_without_errors() {
    let Some((device, queue)) = device() else {
        return;
    };
    let st = disc_state();
    let all = Layers {
        surface: true,
        cells: true,
        particles: true,
        arrows: true,
        pressure: false,
        contours: true,
        solids: true,
        phi: true,
    };
    for layers in [
        all,
        Layers {
            surface: false,
            pressure: true,
            ..all
        },
        Layers {
            surface: false,
            cells: false,
            particles: false,
            arrows: false,
            pressure: false,
            contours: false,
            solids: false,
            phi: false,
        },
    ] {
        let s = ViewStyle { layers, ..style() };
        let img = render_to_image(&device, &queue, &st, &s, 256, 192).expect("render");
        let distinct: std::collections::HashSet<[u8; 4]> = img.pixels().map(|p| p.0).collect();
        if layers.surface || layers.pressure {
            assert!(
                distinct.len() > 8,
                "{layers:?} drew {} colours",
                distinct.len()
            );
        }
    }
}

/// The simulator's phi is a distance only within its narrow band (4 cells) and flat at
/// ±4 dx beyond: the contour layer draws no lines there (a flat ±4 dx is a whole number of
/// the default 2-cell spacing, which once painted the whole far field as one contour).
#[test]
fn contours_stop_at_the_level_sets_narrow_band() {
    let Some((device, queue)) = device() else {
        return;
    };
    let mut st = disc_state();
    let band = wavetank::cpu::level_set::LevelSetParams::default().distance_cap * st.grid.dx;
    for v in st.phi.data.iter_mut() {
        *v = v.clamp(-band, band);
    }
    let (w, h) = (NX as u32 * SCALE, NY as u32 * SCALE);
    let render = |contours: bool| {
        let layers = Layers {
            contours,
            particles: false,
            ..Layers::default()
        };
        let s = ViewStyle { layers, ..style() };
        render_to_image(&device, &queue, &st, &s, w, h).expect("render")
    };
    let (with, without) = (render(true), render(false));
    // far from the disc (more than 4 cells from its edge) and from the solid block
    let far = [(0.93, 0.08), (0.05, 0.7), (0.9, 0.45)];
    for (x, y) in far {
        let d = ((x - CENTRE[0]).powi(2) + (y - CENTRE[1]).powi(2)).sqrt() - RADIUS;
        assert!(d > 1.5 * band, "({x}, {y}) is not far: {d}");
        let (px, py) = pixel(x, y);
        assert_eq!(
            with.get_pixel(px, py).0,
            without.get_pixel(px, py).0,
            "a contour line at ({x}, {y}), beyond the band"
        );
    }
    // inside the band the contours are drawn: some pixel near the disc differs
    let differs = (0..w)
        .flat_map(|px| (0..h).map(move |py| (px, py)))
        .any(|(px, py)| with.get_pixel(px, py) != without.get_pixel(px, py));
    assert!(differs, "no contour drawn at all");
}

/// `shaders/view.wgsl` parses and validates with naga (no device needed).
#[test]
fn view_shader_validates_with_naga() {
    let src = include_str!("../shaders/view.wgsl");
    let module =
        naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(src)));
    let mut v = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    );
    v.validate(&module)
        .unwrap_or_else(|e| panic!("{}", e.emit_to_string(src)));
    let names: Vec<&str> = module
        .entry_points
        .iter()
        .map(|e| e.name.as_str())
        .collect();
    for want in [
        "vs_field",
        "fs_field",
        "vs_particle",
        "fs_particle",
        "vs_arrow",
        "fs_arrow",
    ] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
}
