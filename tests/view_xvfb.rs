//! `wavetank view` in a real window under Xvfb: `view tilted --frames 60 --screenshot
//! out.png` opens the window, runs 60 frames and saves a screenshot; the screenshot must
//! not be blank and must show liquid where the simulation has it (the bottom-left quarter
//! of the tank's liquid fraction, against the same 60 frames run headless).
//!
//! Skips with a printed reason when `xvfb-run` is missing or no wgpu adapter can draw
//! (fails instead under `WAVETANK_REQUIRE_GPU=1`, as `.ci/run` sets, if xvfb-run exists).

use std::process::{Command, Output};
use std::sync::Mutex;
use wavetank::{Scene, SimConfig, Simulation};

/// Held around every `xvfb-run`: two `xvfb-run -a` started at once choose their display
/// numbers side by side, and a client can then find no X server — the likely cause (not
/// reproduced here) of the CI failure of 2026-12-20, where the view under input reached no
/// X server while the screenshot test ran beside it.
static XVFB: Mutex<()> = Mutex::new(());

/// The message winit gives when it reaches no X server at all.
const NO_X_SERVER: &str = "Failed to open connection to X server";

/// Runs `cmd` (an `xvfb-run` command) under the [`XVFB`] lock; when the view inside could
/// not reach the virtual X server (`no_server(&output)`), it is a failed Xvfb start, not a
/// failure of the view, and the command is tried once more, after a pause, with a note.
///
/// The commands pass `-e xvfb.log` (Xvfb's and xauth's own output, in the working
/// directory) so a failure message can show why the server was not there.
fn run_xvfb(cmd: &mut Command, no_server: impl Fn(&Output) -> bool) -> Output {
    let _held = XVFB.lock().unwrap_or_else(|e| e.into_inner());
    let out = cmd.output().expect("run xvfb-run");
    if !no_server(&out) {
        return out;
    }
    eprintln!(
        "the view reached no X server under xvfb-run; starting Xvfb once more (xvfb.log: {})",
        xvfb_log(cmd)
    );
    std::thread::sleep(std::time::Duration::from_secs(2));
    cmd.output().expect("run xvfb-run")
}

/// The `xvfb.log` of a command from [`run_xvfb`] (empty when there is none).
fn xvfb_log(cmd: &Command) -> String {
    let dir = cmd.get_current_dir().unwrap_or(std::path::Path::new("."));
    std::fs::read_to_string(dir.join("xvfb.log")).unwrap_or_default()
}

fn have(cmd: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(cmd).is_file()))
}

const AIR: [u8; 3] = wavetank::render::AIR;

fn is_air(p: &image::Rgba<u8>) -> bool {
    (0..3).all(|k| (p.0[k] as i32 - AIR[k] as i32).abs() <= 4)
}

/// Viridis-ish: the liquid's speed colours are saturated (unlike air, walls and the panel).
fn is_liquid(p: &image::Rgba<u8>) -> bool {
    let [r, g, b, _] = p.0;
    let max = r.max(g).max(b) as i32;
    let min = r.min(g).min(b) as i32;
    max - min > 40 && !is_air(p)
}

#[test]
fn view_opens_a_window_runs_60_frames_and_saves_a_screenshot() {
    if !have("xvfb-run") {
        eprintln!("skipping the Xvfb view test: xvfb-run is not installed (apt-get install xvfb)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let shot = dir.path().join("out.png");
    let mut cmd = Command::new("xvfb-run");
    cmd.args(["-a", "-e", "xvfb.log", "-s", "-screen 0 1280x800x24"])
        .arg(assert_cmd::cargo::cargo_bin("wavetank"))
        .current_dir(dir.path())
        .args(["view", "tilted", "--frames", "60", "--screenshot"])
        .arg(&shot)
        .args(["--backend", "cpu", "--threads", "2", "--size", "900x560"])
        .env_remove("WAYLAND_DISPLAY");
    let out = run_xvfb(&mut cmd, |o| {
        String::from_utf8_lossy(&o.stderr).contains(NO_X_SERVER)
    });
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() && stderr.contains("no wgpu adapter") {
        if std::env::var("WAVETANK_REQUIRE_GPU").is_ok_and(|v| v == "1") {
            panic!("WAVETANK_REQUIRE_GPU=1 but no adapter can draw under Xvfb:\n{stderr}");
        }
        eprintln!("skipping the Xvfb view test: no wgpu adapter can draw ({stderr})");
        return;
    }
    assert!(
        out.status.success(),
        "wavetank view failed ({:?}):\nstdout: {stdout}\nstderr: {stderr}\nxvfb.log: {}",
        out.status,
        xvfb_log(&cmd)
    );
    assert!(stdout.contains("60 frames"), "{stdout}");
    let img = image::open(&shot)
        .unwrap_or_else(|e| panic!("{}: {e}\n{stdout}\n{stderr}", shot.display()))
        .to_rgba8();
    let (w, h) = img.dimensions();
    assert!(w >= 400 && h >= 300, "screenshot {w}x{h}");
    let distinct: std::collections::HashSet<[u8; 4]> = img.pixels().map(|p| p.0).collect();
    assert!(
        distinct.len() > 50,
        "blank screenshot: {} colours",
        distinct.len()
    );

    // the tank: the bounding box of the air and liquid pixels (right of the panel)
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    for (x, y, p) in img.enumerate_pixels() {
        if x > w / 3 && (is_air(p) || is_liquid(p)) {
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
    }
    assert!(
        x1 > x0 + 100 && y1 > y0 + 100,
        "no tank found in the screenshot"
    );
    let frac = |fx0: f32, fx1: f32, fy0: f32, fy1: f32| {
        // fractions of the tank, y up
        let (tw, th) = ((x1 - x0) as f32, (y1 - y0) as f32);
        let mut n = 0;
        let mut l = 0;
        for y in 0..h {
            for x in 0..w {
                let u = (x as f32 - x0 as f32) / tw;
                let v = (y1 as f32 - y as f32) / th;
                if u >= fx0 && u < fx1 && v >= fy0 && v < fy1 {
                    n += 1;
                    l += is_liquid(img.get_pixel(x, y)) as usize;
                }
            }
        }
        l as f64 / n.max(1) as f64
    };
    let shown_bl = frac(0.02, 0.5, 0.02, 0.5);
    let shown_tr = frac(0.5, 0.98, 0.5, 0.98);

    // the same 60 frames headless
    let scene = Scene::builtin("tilted").unwrap();
    let mut cfg = SimConfig::from_scene(&scene);
    cfg.threads = 2;
    let mut sim = Simulation::new(&scene, cfg).unwrap();
    for _ in 0..60 {
        sim.step_frame();
    }
    let st = sim.state();
    let g = st.grid;
    let quarter = |i0: usize, i1: usize, j0: usize, j1: usize| {
        let mut l = 0;
        for j in j0..j1 {
            for i in i0..i1 {
                l += (st.phi.data[g.cell(i, j)] < 0.0) as usize;
            }
        }
        l as f64 / ((i1 - i0) * (j1 - j0)) as f64
    };
    let state_bl = quarter(0, g.nx / 2, 0, g.ny / 2);
    let state_tr = quarter(g.nx / 2, g.nx, g.ny / 2, g.ny);
    assert!(
        (shown_bl - state_bl).abs() < 0.12,
        "bottom-left liquid: screenshot {shown_bl:.3}, state {state_bl:.3}"
    );
    assert!(
        (shown_tr - state_tr).abs() < 0.12,
        "top-right liquid: screenshot {shown_tr:.3}, state {state_tr:.3}"
    );
    assert!(
        shown_bl > 0.3,
        "the liquid should sit low on the left ({shown_bl:.3})"
    );
}

#[test]
fn without_a_display_view_exits_1_and_suggests_run() {
    let out = Command::new(assert_cmd::cargo::cargo_bin("wavetank"))
        .args(["view", "tilted", "--frames", "1"])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .expect("run wavetank");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("wavetank run"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn bad_view_arguments_exit_2() {
    for args in [
        &["view", "tilted", "--frames", "0"][..],
        &["view", "tilted", "--size", "12"],
        &["view", "no-such-scene"],
        &["view", "tilted", "--backend", "cpu", "--pressure", "sor"],
    ] {
        let out = Command::new(assert_cmd::cargo::cargo_bin("wavetank"))
            .args(args)
            .env_remove("DISPLAY")
            .env_remove("WAYLAND_DISPLAY")
            .output()
            .expect("run wavetank");
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // a screenshot path that cannot be written (under a plain file) is found before any
    // window opens
    let d = tempfile::tempdir().unwrap();
    let file = d.path().join("plain");
    std::fs::write(&file, "x").unwrap();
    let out = Command::new(assert_cmd::cargo::cargo_bin("wavetank"))
        .args(["view", "tilted", "--frames", "2", "--screenshot"])
        .arg(file.join("shot.png"))
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .expect("run wavetank");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--screenshot") && err.contains("is a file, not a directory"),
        "{err}"
    );
}

/// The window under real input (needs `xvfb-run` and `xdotool`, else skips): a left drag,
/// a right-drag tilt, the keys (step, pause, method, reset, screenshot), a resize, a
/// minimise and restore, then `q`; the view must exit 0 having written its screenshots.
#[test]
fn view_survives_input_resize_and_minimise() {
    if !have("xvfb-run") || !have("xdotool") {
        eprintln!("skipping the Xvfb input test: needs xvfb-run and xdotool (apt-get install xvfb xdotool)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let script = r#"
set -u
timeout 90 "$WAVETANK" view tilted --grid 32 --backend cpu --threads 2 --size 900x560 > out.txt 2> err.txt &
P=$!
for _ in $(seq 60); do
  W=$(xdotool search --name "wavetank view" 2>/dev/null | head -1)
  [ -n "$W" ] && break
  sleep 0.5
done
if [ -z "$W" ]; then kill $P; exit 3; fi
xdotool windowactivate --sync $W 2>/dev/null; xdotool windowfocus $W
sleep 2
xdotool mousemove --window $W 500 400 mousedown 1
for x in 520 560 600 640; do xdotool mousemove --window $W $x 400; sleep 0.2; done
xdotool mouseup 1
xdotool mousemove --window $W 600 300 mousedown 3
for x in 640 680 720; do xdotool mousemove --window $W $x 320; sleep 0.2; done
xdotool key --window $W f; sleep 0.5; xdotool mouseup 3
for k in s space s 2 r space; do xdotool key --window $W $k; sleep 0.5; done
xdotool windowsize $W 640 420; sleep 1
xdotool windowminimize $W; sleep 1; xdotool windowmap $W; sleep 1
xdotool windowsize $W 900 560; sleep 1
xdotool windowfocus $W
xdotool key --window $W f; sleep 1
xdotool key --window $W q
wait $P
"#;
    let mut cmd = Command::new("xvfb-run");
    cmd.args([
        "-a",
        "-e",
        "xvfb.log",
        "-s",
        "-screen 0 1280x800x24",
        "bash",
        "-c",
        script,
    ])
    .env("WAVETANK", assert_cmd::cargo::cargo_bin("wavetank"))
    .env_remove("WAYLAND_DISPLAY")
    .current_dir(dir.path());
    let read = |f: &str| std::fs::read_to_string(dir.path().join(f)).unwrap_or_default();
    let out = run_xvfb(&mut cmd, |_| read("err.txt").contains(NO_X_SERVER));
    let (stdout, stderr) = (read("out.txt"), read("err.txt"));
    if stderr.contains("no wgpu adapter") {
        eprintln!("skipping the Xvfb input test: no wgpu adapter can draw ({stderr})");
        return;
    }
    assert!(
        out.status.success(),
        "view under input failed ({:?}):\n{stdout}\n{stderr}\n{}\nxvfb.log: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr),
        xvfb_log(&cmd)
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let shots = stdout.lines().filter(|l| l.starts_with("wrote ")).count();
    assert_eq!(shots, 2, "two screenshots expected:\n{stdout}");
}
