//! `wavetank compare`: every output on a tiny run, the seed series in the charts, bad flags.

mod common;

use assert_cmd::Command;
use predicates::str::contains;
use std::path::Path;

fn wavetank() -> Command {
    Command::cargo_bin("wavetank").unwrap()
}

fn seed_dir(dir: &Path) -> std::path::PathBuf {
    // a stand-in for ../shared/seed/data (the project does not ship the paper's series)
    let d = dir.join("seed");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(
        d.join("conservation-semilag-state1.csv"),
        "Total Volume, Total Energy, Total Energy (Particle) \n1.8, 11000, 10000\n1.9, 10900, 9900\n2.0, 10800, 9800\n",
    )
    .unwrap();
    std::fs::write(
        d.join("conservation-pic-alpha100-state1.csv"),
        "Total Volume, Total Energy, Total Energy (Particle) \n1.8, 11000, 10000\n1.79, 10500, 9500\n",
    )
    .unwrap();
    d
}

#[test]
fn compare_writes_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c");
    let seed = seed_dir(dir.path());
    wavetank()
        .args([
            "compare",
            "tilted",
            "--grid",
            "16",
            "--steps",
            "6",
            "--methods",
            "sl,pic,flip,apic",
            "-q",
            "--seed-data",
        ])
        .arg(&seed)
        .arg("--out")
        .arg(&out)
        .assert()
        .success()
        .stdout(contains("ms/frame"))
        .stdout(contains("apic"));
    for f in [
        "compare.gif",
        "contact-sheet.png",
        "volume.png",
        "volume.svg",
        "energy.png",
        "energy.svg",
        "compare.csv",
        "metrics-sl.csv",
        "metrics-apic.csv",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    let csv = std::fs::read_to_string(out.join("compare.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(csv
        .lines()
        .nth(1)
        .unwrap()
        .starts_with("tilted,sl,16,16,6,"));
    let svg = std::fs::read_to_string(out.join("volume.svg")).unwrap();
    assert!(
        svg.contains("seed SL (cells × dx²)"),
        "seed series not in the volume chart"
    );
    assert!(
        svg.contains("fluid-cell count × dx²"),
        "the seed's volume definition is not said"
    );
    let svg = std::fs::read_to_string(out.join("energy.svg")).unwrap();
    assert!(
        svg.contains("seed PIC grid"),
        "seed series not in the energy chart"
    );
    // the contact sheet has one row per instant (4) and one panel per method (4)
    let sheet = image::open(out.join("contact-sheet.png")).unwrap();
    assert!(sheet.width() > sheet.height() / 2 && sheet.height() > 3 * 16);
}

/// A dam break gets the surge-front chart and the lead against Martin & Moyce; a scene
/// that is not a 1:2 column does not (`tilted` above).
#[test]
fn compare_of_a_dam_break_charts_the_front_against_experiment() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c");
    wavetank()
        .args([
            "compare",
            "dam-break",
            "--grid",
            "40",
            "--steps",
            "24",
            "--methods",
            "pic,flip",
            "--out",
        ])
        .arg(&out)
        .assert()
        .success()
        .stdout(contains("surge front against Martin & Moyce 1952"))
        .stdout(contains("at 14 of 14 positions"));
    let svg = std::fs::read_to_string(out.join("front.svg")).unwrap();
    for label in ["Martin &amp; Moyce 1952 (measured)", "Ritter 1892", "flip"] {
        assert!(svg.contains(label), "`{label}` not in front.svg");
    }
    assert!(out.join("front.png").is_file());
    let tilted = dir.path().join("t");
    wavetank()
        .args([
            "compare", "tilted", "--grid", "16", "--steps", "2", "-q", "--out",
        ])
        .arg(&tilted)
        .assert()
        .success();
    assert!(!tilted.join("front.svg").exists(), "tilted is no dam break");
    // nor does a compare of tilted over one method into the dam break's directory keep
    // the dam break's front chart or its other method's CSV
    wavetank()
        .args([
            "compare",
            "tilted",
            "--grid",
            "16",
            "--steps",
            "2",
            "--methods",
            "pic",
            "-q",
            "--out",
        ])
        .arg(&out)
        .assert()
        .success();
    assert!(!out.join("front.svg").exists() && !out.join("front.png").exists());
    assert!(!out.join("metrics-flip.csv").exists());
    assert!(out.join("metrics-pic.csv").is_file());
}

#[test]
fn compare_bad_flags_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&[&str], &str); 7] = [
        (
            &["tilted", "--threads", "100000"],
            "--threads must be between 1 and",
        ),
        (
            &["tilted", "--methods", "sl,foo"],
            "--methods: unknown method `foo`",
        ),
        (
            &["tilted", "--backend", "cpu", "--pressure", "sor"],
            "--pressure: unknown pressure solver 'sor'",
        ),
        (&["tilted", "--grid", "2"], "--grid must be at least 4"),
        (
            &["tilted", "--duration", "-1"],
            "--duration must be a positive",
        ),
        (&["nosuchscene"], "nosuchscene"),
        (
            &["tilted", "--seed-data", "/nonexistent/seed"],
            "--seed-data /nonexistent/seed",
        ),
    ];
    for (args, msg) in cases {
        wavetank()
            .arg("compare")
            .args(args)
            .arg("--out")
            .arg(dir.path().join("x"))
            .assert()
            .code(2)
            .stderr(contains(msg));
    }
}

/// `compare --backend gpu` runs every method on the GPU backend (lavapipe here) and writes
/// the same files; skipped without lavapipe unless `WAVETANK_REQUIRE_GPU=1`.
#[test]
fn compare_on_the_gpu_backend_writes_every_output() {
    let icd = "/usr/share/vulkan/icd.d/lvp_icd.x86_64.json";
    if !std::path::Path::new(icd).exists() {
        if std::env::var("WAVETANK_REQUIRE_GPU").is_ok_and(|v| v == "1") {
            panic!("WAVETANK_REQUIRE_GPU=1 but lavapipe is not available");
        }
        eprintln!("skipped: lavapipe is not installed");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("g");
    let o = wavetank()
        .env("VK_ICD_FILENAMES", icd)
        .env("VK_DRIVER_FILES", icd)
        .args([
            "compare",
            "block",
            "--grid",
            "16",
            "--steps",
            "3",
            "--methods",
            "pic,flip",
            "--backend",
            "gpu",
            "--adapter",
            "lavapipe",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("backend: gpu"), "{err}");
    for f in [
        "compare.csv",
        "compare.gif",
        "contact-sheet.png",
        "volume.png",
        "energy.svg",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}

/// SIGTERM (a `kill`, a scheduler's time limit) stops a comparison as Ctrl-C does: exit 130
/// with every output written from the frames done, `compare.csv` counting them; a GIF of
/// more than 10 000 frames is announced before the run starts.
#[test]
fn a_signal_stops_a_comparison_with_everything_written() {
    use std::time::{Duration, Instant};
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("c");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_wavetank"))
        .args(["compare", "still", "--grid", "8", "--methods", "pic,sl"])
        .args(["--steps", "100000000", "--gif-every", "1000", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let rows = |m: &str| {
        std::fs::read_to_string(out.join(format!("metrics-{m}.csv")))
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    let t0 = Instant::now();
    while rows("sl") < 300 {
        if t0.elapsed() > Duration::from_secs(120) || child.try_wait().unwrap().is_some() {
            let _ = child.kill();
            panic!("the comparison did not get to 300 frames (or ended on its own)");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let killed = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let done = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&done.stderr);
    assert_eq!(done.status.code(), Some(130), "stderr:\n{err}");
    assert!(
        err.contains("note: the side-by-side GIF will have 100001 frames (one every 1000 frames)"),
        "{err}"
    );
    let table = std::fs::read_to_string(out.join("compare.csv")).unwrap();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 3, "{table}");
    for (line, m) in lines[1..].iter().zip(["pic", "sl"]) {
        let frames: usize = line.split(',').nth(4).unwrap().parse().unwrap();
        assert_eq!(rows(m), frames + 2, "{m}: header + frames 0..=N in its CSV");
    }
    for f in [
        "compare.gif",
        "contact-sheet.png",
        "volume.svg",
        "energy.png",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    let gif = std::fs::read(out.join("compare.gif")).unwrap();
    assert_eq!(gif.last(), Some(&0x3b), "the GIF has its trailer");
}

/// An output that cannot be written (here `volume.png` is a folder) ends a comparison with
/// exit 1 and the file named, after every other output has been written.
#[test]
fn an_unwritable_output_still_leaves_the_others_written() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("c");
    let args = [
        "compare",
        "still",
        "--grid",
        "8",
        "--steps",
        "20",
        "--methods",
        "pic,sl",
        "-q",
    ];
    let (_, err) = common::run_with_a_blocked_output(&args, &out, "volume.png");
    assert!(err.contains("ran to frame 20"), "{err}");
    let table = std::fs::read_to_string(out.join("compare.csv")).unwrap();
    assert_eq!(table.lines().count(), 3, "{table}");
    for f in [
        "metrics-pic.csv",
        "metrics-sl.csv",
        "contact-sheet.png",
        "compare.gif",
        "energy.png",
        "energy.svg",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    let gif = std::fs::read(out.join("compare.gif")).unwrap();
    assert_eq!(gif.last(), Some(&0x3b), "the GIF has its trailer");
}
