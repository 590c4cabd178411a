//! The command line: outputs of a run, byte-identical metrics for any thread count, and a
//! table of bad inputs, each with the exit code 2 and the message it must give.

mod common;

use assert_cmd::Command;
use predicates::str::contains;
use std::path::Path;

fn wavetank() -> Command {
    Command::cargo_bin("wavetank").unwrap()
}

/// A pressure solve that stops short of its tolerance is never silent (issue 2): two
/// Jacobi sweeps a substep cannot reach 1e-6, and every frame says so in `metrics.csv`
/// (`pressure_converged` false, the residual above the tolerance), `summary.json`
/// (`unconverged_frames`, the detector's `pressure_not_converged`) and on stderr.
#[test]
fn an_unconverged_pressure_solve_is_reported_everywhere() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let a = wavetank()
        .args([
            "run",
            "tilted",
            "--grid",
            "16",
            "--steps",
            "3",
            "--pressure",
            "jacobi:2",
        ])
        .arg("--no-frames")
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let err = String::from_utf8(a.get_output().stderr.clone()).unwrap();
    assert!(
        err.contains("warning: 3 frames had a pressure solve that hit its iteration cap"),
        "{err}"
    );
    assert!(
        err.contains("failure: pressure_not_converged first at frame 1"),
        "{err}"
    );
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|c| *c == name).unwrap();
    let (conv, res) = (col("pressure_converged"), col("pressure_residual"));
    for row in csv.lines().skip(2) {
        let v: Vec<&str> = row.split(',').collect();
        assert!(
            v[conv] == "0" || v[conv] == "false",
            "pressure_converged: {row}"
        );
        assert!(
            v[res].parse::<f64>().unwrap() > 1e-6,
            "pressure_residual: {row}"
        );
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["unconverged_frames"], 3);
    let names: Vec<&str> = summary["failures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert!(names.contains(&"pressure_not_converged"), "{names:?}");
}

/// Frames the substep cap holds back are not only a `cfl_exceeded` failure: the run says
/// which cap held them, about how many substeps the fastest frame needed, and what to
/// change. `tilted` at 1 s frames needs ~155 substeps at CFL 1, over the default 32.
#[test]
fn frames_held_back_by_the_substep_cap_get_a_hint() {
    let d = tempfile::tempdir().unwrap();
    // `tilted` at 32², 2 frames of 1 s, with extra flags; the run's stderr
    let run = |extra: &[&str]| {
        let a = wavetank()
            .args(["run", "tilted", "--grid", "32", "--dt", "1", "--steps", "2"])
            .args(["--no-frames", "--out"])
            .arg(d.path())
            .args(extra)
            .assert()
            .success();
        String::from_utf8(a.get_output().stderr.clone()).unwrap()
    };
    let err = run(&[]);
    assert!(err.contains("failure: cfl_exceeded"), "{err}");
    assert!(
        err.contains("hint: frames were held to --max-substeps 32 (time.max_substeps)")
            && err.contains("raise --max-substeps (at most 1000) or shorten the frame (--dt)"),
        "{err}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["max_substeps_taken"], 32);
    // with room to substep the same run has no failure and no hint
    let err = run(&["--max-substeps", "400"]);
    assert!(
        !err.contains("cfl_exceeded") && !err.contains("hint:"),
        "{err}"
    );
}

/// `--save-fields --no-frames` writes the fields without images (it used to write
/// nothing, silently): every K frames and the last, no `frames/`, no GIF.
#[test]
fn fields_without_images() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    wavetank()
        .args([
            "run",
            "still",
            "--grid",
            "16",
            "--steps",
            "7",
            "--save-fields",
        ])
        .args(["--no-frames", "--out"])
        .arg(&out)
        .assert()
        .success()
        .stdout(contains("fields/*.npy"));
    for k in [0, 3, 6, 7] {
        for name in ["phi", "u", "v", "p", "particles"] {
            let f = out.join(format!("fields/{name}_{k:05}.npy"));
            assert!(f.is_file(), "{} missing", f.display());
        }
    }
    assert!(!out.join("fields/phi_00001.npy").exists());
    assert!(!out.join("frames").exists() && !out.join("run.gif").exists());
}

/// A run into the directory of an earlier, longer run does not leave a mix of the two:
/// the earlier frame images, fields and GIF go first (and the run says so); files that are
/// not wavetank's stay.
#[test]
fn a_rerun_into_the_same_directory_leaves_no_stale_frames() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let run = |extra: &[&str]| {
        let a = wavetank()
            .args(["run", "still", "--grid", "16"])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .assert()
            .success();
        String::from_utf8(a.get_output().stderr.clone()).unwrap()
    };
    run(&["--steps", "30", "--save-fields"]);
    assert!(out.join("frames/frame_00030.png").is_file());
    assert!(out.join("fields/phi_00030.npy").is_file());
    std::fs::write(out.join("frames/notes.txt"), "mine").unwrap();
    // 11 images, 11 × 5 fields and the GIF
    let err = run(&["--steps", "6"]);
    assert!(
        err.contains("note: removed 67 files of an earlier run"),
        "{err}"
    );
    let mut images: Vec<String> = std::fs::read_dir(out.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    images.sort();
    assert_eq!(
        images,
        [
            "frame_00000.png",
            "frame_00003.png",
            "frame_00006.png",
            "notes.txt"
        ]
    );
    assert!(
        !out.join("fields").exists(),
        "the earlier run's fields are gone"
    );
    let err = run(&["--steps", "3", "--no-frames"]);
    assert!(
        !out.join("run.gif").exists(),
        "no GIF of an earlier run: {err}"
    );
    assert!(out.join("frames/notes.txt").is_file());
}

/// Ctrl-C (SIGINT) and a `kill` or a scheduler's time limit (SIGTERM) stop a run the same
/// clean way: the frame in progress finishes, `metrics.csv`, `summary.json` (marked
/// `interrupted`, its step count that of the CSV's last row), the frame images and the
/// GIF are all written, and the exit code is 130. A run of 10⁸ frames is asked for, so
/// this also proves such a run starts (it used to abort, reserving ~40 GB for its
/// frames' metrics) and that its memory does not grow with the frames done.
#[test]
fn a_signal_stops_a_run_with_everything_written() {
    use std::time::{Duration, Instant};
    for sig in ["INT", "TERM"] {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("out");
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_wavetank"))
            .args(["run", "still", "--grid", "16", "--steps", "100000000"])
            .args(["--frames-every", "100", "--out"])
            .arg(&out)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let csv = out.join("metrics.csv");
        let rows = || {
            std::fs::read_to_string(&csv)
                .map(|t| t.lines().count())
                .unwrap_or(0)
        };
        let t0 = Instant::now();
        while rows() < 300 {
            if t0.elapsed() > Duration::from_secs(120) || child.try_wait().unwrap().is_some() {
                let _ = child.kill();
                panic!("SIG{sig}: the run did not get to 300 frames (or ended on its own)");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let killed = std::process::Command::new("kill")
            .arg(format!("-{sig}"))
            .arg(child.id().to_string())
            .status()
            .unwrap();
        assert!(killed.success());
        let done = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&done.stderr);
        assert_eq!(
            done.status.code(),
            Some(130),
            "SIG{sig}: exit code; stderr:\n{err}"
        );
        assert!(err.contains("interrupted after frame"), "SIG{sig}: {err}");
        // a run that would write this many images says so before it starts
        assert!(
            err.contains("note: 1000001 frame images (every 100 frames) and a GIF"),
            "SIG{sig}: {err}"
        );
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["interrupted"], true, "SIG{sig}");
        let steps = summary["steps"].as_u64().unwrap();
        assert_eq!(
            rows() as u64,
            steps + 2,
            "SIG{sig}: header + frames 0..=steps"
        );
        assert!(summary["median_ms_per_step"].as_f64().unwrap() > 0.0);
        assert!(out.join("frames/frame_00000.png").is_file(), "SIG{sig}");
        assert!(
            out.join(format!("frames/frame_{steps:05}.png")).is_file(),
            "SIG{sig}: the last frame's image"
        );
        let gif = std::fs::read(out.join("run.gif")).unwrap();
        assert_eq!(gif.last(), Some(&0x3B), "SIG{sig}: the GIF has its trailer");
    }
}

/// `--steps 0` is a preview of the scene: frame 0 in metrics.csv, one image, a summary of
/// no steps (0 substeps per frame, not the −0 an empty sum gives).
#[test]
fn zero_steps_writes_the_initial_state() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    wavetank()
        .args([
            "run", "block", "--grid", "16", "--steps", "0", "-q", "--out",
        ])
        .arg(&out)
        .assert()
        .success()
        .stdout(contains("0 frames: the initial state only"));
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 2, "header and frame 0:\n{csv}");
    assert!(out.join("frames/frame_00000.png").is_file());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 0);
    let sub = summary["mean_substeps"].as_f64().unwrap();
    assert!(sub == 0.0 && sub.is_sign_positive(), "mean_substeps {sub}");
}

#[test]
fn run_writes_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    wavetank()
        .args([
            "run",
            "block",
            "--grid",
            "32",
            "--steps",
            "6",
            "--frames-every",
            "3",
            "--save-fields",
            "-q",
            "--out",
        ])
        .arg(&out)
        .assert()
        .success()
        .stdout(contains("metrics.csv"));
    for f in [
        "metrics.csv",
        "summary.json",
        "run.gif",
        "frames/frame_00000.png",
        "frames/frame_00006.png",
        "fields/phi_00003.npy",
        "fields/particles_00006.npy",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    for col in [
        "step",
        "time",
        "dt",
        "substeps",
        "volume",
        "volume_change_pct",
        "kinetic_energy",
        "potential_energy",
        "grid_energy",
        "particle_energy",
        "mean_pressure",
        "max_speed",
        "max_divergence",
        "pressure_iterations",
        "pressure_residual",
        "particles",
        "front_x",
        "surface_left",
        "surface_right",
        "step_ms",
        "ms_solve_pressure",
        "ms_build_level_set",
    ] {
        assert!(header.split(',').any(|c| c == col), "column {col} missing");
    }
    assert_eq!(csv.lines().count(), 8, "header + frames 0..=6");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 6);
    assert_eq!(summary["interrupted"], false);
    assert!(summary["scene_toml"].as_str().unwrap().contains("[domain]"));
}

fn metrics_with_threads(threads: &str, out: &Path) -> Vec<u8> {
    wavetank()
        .args([
            "run",
            "tilted",
            "--grid",
            "48",
            "--steps",
            "25",
            "--no-frames",
            "--no-timings",
            "-q",
            "--seed",
            "7",
            "--threads",
            threads,
            "--out",
        ])
        .arg(out)
        .assert()
        .success();
    std::fs::read(out.join("metrics.csv")).unwrap()
}

#[test]
fn same_seed_gives_byte_identical_metrics_with_1_and_2_threads() {
    let dir = tempfile::tempdir().unwrap();
    let a = metrics_with_threads("1", &dir.path().join("a"));
    let b = metrics_with_threads("2", &dir.path().join("b"));
    assert!(a.len() > 1000);
    assert!(a == b, "metrics.csv differs between 1 and 2 threads");
}

#[test]
fn scenes_lists_every_builtin() {
    let a = wavetank().arg("scenes").assert().success();
    let out = String::from_utf8(a.get_output().stdout.clone()).unwrap();
    for s in [
        "hat",
        "tilted",
        "block",
        "shake",
        "sideways",
        "still",
        "dam-break",
        "standing-wave",
    ] {
        assert!(out.contains(s), "{s} not listed");
    }
}

/// Writes a scene file and returns its path.
fn scene_file(dir: &Path, name: &str, body: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p.to_string_lossy().into_owned()
}

const GOOD: &str = "[domain]\nwidth = 1.0\ncells_x = 16\n[[liquid]]\nshape = \"box\"\nmin = [0.0, 0.0]\nmax = [0.5, 0.5]\n";

#[test]
fn bad_input_gets_exit_code_2_and_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["run".into(), "nosuchscene".into()],
            "not a built-in scene",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--method".into(),
                "foo".into(),
            ],
            "expected one of sl, pic, flip, apic",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--backend".into(),
                "quantum".into(),
            ],
            "possible values",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--substep-plan".into(),
                "sometimes".into(),
            ],
            "[possible values: substep, frame]",
        ),
        (
            vec!["run".into(), "tilted".into(), "--dt".into(), "-1".into()],
            "--dt must be a positive",
        ),
        (
            vec!["run".into(), "tilted".into(), "--dt".into(), "NaN".into()],
            "--dt must be a positive",
        ),
        (
            vec!["run".into(), "tilted".into(), "--cfl".into(), "0".into()],
            "--cfl must be a positive",
        ),
        (
            vec!["run".into(), "tilted".into(), "--grid".into(), "0".into()],
            "--grid must be at least 1",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--grid".into(),
                "100000".into(),
            ],
            "bytes",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--flip-ratio".into(),
                "1.5".into(),
            ],
            "--flip-ratio must be between 0 and 1",
        ),
        (
            vec!["run".into(), "tilted".into(), "--gravity".into(), "15".into()],
            "--gravity: expected GX,GY in m/s² (finite numbers, comma separated), got `15`",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--gravity".into(),
                "inf,-9.8".into(),
            ],
            "--gravity: expected GX,GY",
        ),
        (
            vec!["run".into(), "shake".into(), "--shake".into(), "2,0".into()],
            "--shake: expected AX,AY,PERIOD[,PHASE]",
        ),
        (
            vec!["run".into(), "shake".into(), "--shake".into(), "2,0,0".into()],
            "--shake: the period must be > 0 s (got 0)",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--volume-steps".into(),
                "0.5".into(),
            ],
            "--volume-steps must be a number of substeps >= 1 (got 0.5)",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--nearest-bound".into(),
                "2".into(),
            ],
            "--nearest-bound must be between 0 (off) and 1.5 cells, the level set's kernel radius (got 2)",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--nearest-bound".into(),
                "NaN".into(),
            ],
            "--nearest-bound must be between 0 (off) and 1.5 cells",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--max-substeps".into(),
                "0".into(),
            ],
            "'--max-substeps <N>': 0 is not in 1..=1000",
        ),
        (
            vec![
                "run".into(),
                "still".into(),
                "--dt".into(),
                "1e-30".into(),
            ],
            "a duration of 10 s at a frame dt of 0.000000000000000000000000000001 s is 1.000e31 frames, more than the 1e9 a duration may ask for",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--max-substeps".into(),
                "4294967296".into(),
            ],
            "'--max-substeps <N>': 4294967296 is not in 1..=1000",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--threads".into(),
                "0".into(),
            ],
            "--threads must be between 1 and ",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--threads".into(),
                "100000".into(),
            ],
            "(8 per core; this machine has",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--frames-every".into(),
                "0".into(),
            ],
            "--frames-every must be at least 1 (got 0); --no-frames writes no images",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--pressure".into(),
                "jacobi:100001".into(),
            ],
            "unknown pressure solver 'jacobi:100001' (expected miccg, mgpcg, jpcg or jacobi:N with 1 <= N <= 100000)",
        ),
        (
            vec![
                "run".into(),
                "tilted".into(),
                "--steps".into(),
                "3".into(),
                "--duration".into(),
                "1".into(),
            ],
            "cannot be used with",
        ),
        (
            vec![
                "run".into(),
                scene_file(d, "malformed.toml", "[domain\nwidth = 1"),
            ],
            "line",
        ),
        (
            vec![
                "run".into(),
                scene_file(d, "unknown.toml", &format!("{GOOD}colour = 3\n")),
            ],
            "colour",
        ),
        (
            vec![
                "run".into(),
                scene_file(d, "dt0.toml", &format!("{GOOD}[time]\ndt = 0.0\n")),
            ],
            "time.dt",
        ),
        (
            vec![
                "run".into(),
                scene_file(
                    d,
                    "outside.toml",
                    &GOOD.replace("max = [0.5, 0.5]", "max = [1.5, 0.5]"),
                ),
            ],
            "liquid[0]",
        ),
        (
            vec![
                "run".into(),
                scene_file(
                    d,
                    "dry.toml",
                    "liquid = []\n[domain]\nwidth = 1.0\ncells_x = 16\n",
                ),
            ],
            "no liquid",
        ),
        (
            vec![
                "run".into(),
                scene_file(d, "shape.toml", &GOOD.replace("\"box\"", "\"triangle\"")),
            ],
            "box",
        ),
        (
            vec![
                "bench".into(),
                "--quick".into(),
                "--backends".into(),
                "gpu".into(),
                "--pressure".into(),
                "mgpcg".into(),
                "--adapter".into(),
                "no-such-adapter".into(),
                "--out".into(),
                d.join("bench").display().to_string(),
            ],
            "no 'no-such-adapter' GPU adapter found",
        ),
        (
            vec!["run".into(), "tilted".into(), "--particles".into()],
            "'--particles' cannot be used with '--no-frames'",
        ),
        (
            vec!["scenes".into(), "--show".into(), "nope".into()],
            "unknown scene",
        ),
    ];
    for (args, msg) in cases {
        let out = d.join("out");
        let mut cmd = wavetank();
        cmd.args(&args);
        if args[0] == "run" {
            cmd.arg("--out").arg(&out).arg("--no-frames");
        }
        let a = cmd.assert().code(2);
        let err = String::from_utf8(a.get_output().stderr.clone()).unwrap();
        assert!(err.contains(msg), "{args:?}: expected `{msg}` in:\n{err}");
        assert!(!err.contains("panicked"), "{args:?} panicked:\n{err}");
    }
}

#[test]
fn unwritable_output_directory_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    let a = wavetank()
        .args(["run", "block", "--grid", "16", "--steps", "1", "--out"])
        .arg(file.join("sub"))
        .assert()
        .code(2);
    let err = String::from_utf8(a.get_output().stderr.clone()).unwrap();
    assert!(
        err.contains("cannot write")
            && err.contains(&format!("{} is a file, not a directory", file.display())),
        "{err}"
    );
}

/// A frame image that cannot be written (its path is taken by a directory) ends the run
/// with exit code 1 (a failure, not bad input) and that path, as when images were written
/// on the simulation's own thread; the frames before it are on disk.
#[test]
fn a_frame_that_cannot_be_written_ends_the_run_with_its_path() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    std::fs::create_dir_all(out.join("frames/frame_00004.png")).unwrap();
    let a = wavetank()
        .args([
            "run",
            "block",
            "--grid",
            "16",
            "--steps",
            "12",
            "--frames-every",
            "2",
            "-q",
            "--out",
        ])
        .arg(&out)
        .assert()
        .code(1);
    let err = String::from_utf8(a.get_output().stderr.clone()).unwrap();
    assert!(
        err.contains("cannot write") && err.contains("frame_00004.png"),
        "{err}"
    );
    for f in ["frames/frame_00000.png", "frames/frame_00002.png"] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    assert!(!out.join("frames/frame_00012.png").exists());
}

/// The frame redo from the command line: `block` at 48² with `--cfl 2` redoes frame 8
/// (its jets outrun the substep plan), counted in the `redos` column and in
/// `summary.json`; `--no-frame-redo` turns it off, and then the detector reports the
/// frame as `cfl_exceeded`.
#[test]
fn the_frame_redo_is_counted_and_can_be_turned_off() {
    let dir = tempfile::tempdir().unwrap();
    let mut runs = vec![];
    for redo in [true, false] {
        let out = dir.path().join(if redo { "on" } else { "off" });
        let mut cmd = wavetank();
        cmd.args([
            "run",
            "block",
            "--backend",
            "cpu",
            "--grid",
            "48",
            "--cfl",
            "2",
            "--steps",
            "10",
            "--no-frames",
            "--no-timings",
            "-q",
            "--out",
        ])
        .arg(&out);
        if !redo {
            cmd.arg("--no-frame-redo");
        }
        cmd.assert().success();
        let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let col = header
            .iter()
            .position(|&c| c == "redos")
            .expect("redos column");
        let redos: Vec<u32> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
            .collect();
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["fixes"]["redo_fast_frames"], redo);
        runs.push((redos, summary));
    }
    let (on, off) = (&runs[0], &runs[1]);
    assert_eq!(on.0[8], 1, "frame 8 redone once: {:?}", on.0);
    assert_eq!(on.0.iter().sum::<u32>(), 1, "{:?}", on.0);
    assert_eq!(on.1["redone_frames"], 1);
    assert_eq!(on.1["redos"], 1);
    assert_eq!(
        on.1["failures"].as_array().unwrap().len(),
        0,
        "{}",
        on.1["failures"]
    );
    assert!(off.0.iter().all(|&r| r == 0));
    assert_eq!(off.1["redos"], 0);
    let failures = off.1["failures"].as_array().unwrap();
    assert!(
        failures
            .iter()
            .any(|f| f["name"] == "cfl_exceeded" && f["first_frame"] == 8),
        "{failures:?}"
    );
}

/// `--substep-plan`: the CPU plans before each substep unless told otherwise, and
/// `summary.json` says which plan ran; the frame plan runs on the CPU too (the GPU's
/// oracle) and keeps each frame's substeps within the CFL bound.
#[test]
fn the_substep_plan_is_chosen_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    for plan in [None, Some("frame"), Some("substep")] {
        let out = dir.path().join(plan.unwrap_or("default"));
        let mut cmd = wavetank();
        cmd.args([
            "run",
            "tilted",
            "--backend",
            "cpu",
            "--grid",
            "32",
            "--steps",
            "12",
            "--no-frames",
            "-q",
            "--out",
        ])
        .arg(&out);
        if let Some(p) = plan {
            cmd.args(["--substep-plan", p]);
        }
        cmd.assert().success();
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["substep_plan"], plan.unwrap_or("substep"));
        let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let col = header.iter().position(|&c| c == "cfl").expect("cfl column");
        for l in csv.lines().skip(1) {
            let cfl: f64 = l.split(',').nth(col).unwrap().parse().unwrap();
            assert!(cfl <= 2.0, "{plan:?}: CFL {cfl} above the bound in {l}");
        }
    }
}

/// An output that cannot be written mid-run (here frame 6's PNG path is a folder) stops
/// the run with exit 1 and the file named, and what can still be written is: the frames'
/// rows in `metrics.csv`, `summary.json` saying why it stopped, the GIF with its trailer.
#[test]
fn an_unwritable_output_stops_the_run_with_the_rest_written() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let args = [
        "run",
        "still",
        "--grid",
        "16",
        "--steps",
        "60",
        "--frames-every",
        "3",
    ];
    let (_, err) = common::run_with_a_blocked_output(&args, &out, "frames/frame_00006.png");
    assert!(err.contains("note: the run stopped after frame"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let why = summary["stopped_by"].as_str().unwrap();
    assert!(why.starts_with("output_error: cannot write"), "{why}");
    let steps = summary["steps"].as_u64().unwrap();
    assert!((6..60).contains(&steps), "stopped at frame {steps}");
    let rows = std::fs::read_to_string(out.join("metrics.csv"))
        .unwrap()
        .lines()
        .count() as u64;
    assert_eq!(rows, steps + 2, "header + frames 0..=steps");
    assert!(out.join("frames/frame_00003.png").is_file());
    let gif = std::fs::read(out.join("run.gif")).unwrap();
    assert_eq!(gif.last(), Some(&0x3b), "the GIF has its trailer");
}

/// `--adapter` with `--backend cpu` picks nothing: `run`, `compare` and `stability` say so
/// once and run on the CPU.
#[test]
fn an_adapter_with_the_cpu_backend_is_said_to_be_ignored() {
    let d = tempfile::tempdir().unwrap();
    for args in [
        vec!["run", "still", "--grid", "8", "--steps", "2", "--no-frames"],
        vec![
            "compare",
            "still",
            "--methods",
            "pic",
            "--grid",
            "8",
            "--steps",
            "2",
        ],
        vec!["stability", "--quick", "--methods", "pic", "--grid", "8"],
    ] {
        let out = d.path().join(args[0]);
        let o = wavetank()
            .args(&args)
            .args(["--backend", "cpu", "--adapter", "lavapipe", "-q", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(
            err.matches("--adapter lavapipe is ignored with --backend cpu")
                .count(),
            1,
            "{args:?}: {err}"
        );
    }
}

/// The level set's nearest-particle bound is on for the particle methods (0.7 cells), off
/// for `sl`, set by `--nearest-bound`, and `summary.json` says which was used.
#[test]
fn the_nearest_particle_bound_is_the_methods_and_is_recorded() {
    let d = tempfile::tempdir().unwrap();
    for (extra, want) in [
        (&["--method", "pic"][..], 0.7),
        (&["--method", "apic"][..], 0.7),
        (&["--method", "sl"][..], 0.0),
        (&["--method", "flip", "--nearest-bound", "0"][..], 0.0),
        (&["--method", "sl", "--nearest-bound", "0.9"][..], 0.9),
    ] {
        let mut args = vec![
            "run",
            "tilted",
            "--grid",
            "16",
            "--steps",
            "2",
            "--no-frames",
            "-q",
        ];
        args.extend_from_slice(extra);
        let done = common::output_into(&args, d.path());
        assert!(done.status.success(), "{extra:?}: {done:?}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.path().join("summary.json")).unwrap())
                .unwrap();
        let got = summary["nearest_bound"].as_f64().unwrap();
        assert!((got - want).abs() < 1e-6, "{extra:?}: nearest_bound {got}");
    }
    // `run --help` gives the default the code uses
    let help = common::output_into(&["run", "--help"], d.path());
    let text = String::from_utf8_lossy(&help.stdout);
    let want = format!(
        "[default: {} for pic, flip and apic; 0 for sl]",
        wavetank::sim::DEFAULT_NEAREST_BOUND
    );
    assert!(text.contains(&want), "run --help lacks {want}");
}
