//! The GPU paths of the command line: `info`, a run on lavapipe, and the error for an
//! adapter that is not there.

use assert_cmd::Command;
use predicates::prelude::*;

fn lavapipe_present() -> bool {
    let present = wavetank::gpu::GpuContext::new(&wavetank::gpu::AdapterChoice::Software).is_ok();
    if !present {
        if std::env::var("WAVETANK_REQUIRE_GPU").is_ok_and(|v| v == "1") {
            panic!("WAVETANK_REQUIRE_GPU=1 but lavapipe is not available");
        }
        eprintln!("skipping: no lavapipe adapter (apt-get install mesa-vulkan-drivers)");
    }
    present
}

#[test]
fn info_lists_the_grid_limits() {
    Command::cargo_bin("wavetank")
        .unwrap()
        .arg("info")
        .assert()
        .success()
        .stdout(predicate::str::contains("largest square grid"));
}

#[test]
fn run_on_lavapipe_writes_metrics() {
    if !lavapipe_present() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    Command::cargo_bin("wavetank")
        .unwrap()
        .args(["run", "tilted", "--backend", "gpu", "--adapter", "lavapipe"])
        .args(["--grid", "16", "--steps", "3", "--no-frames", "-q", "--out"])
        .arg(dir.path())
        .assert()
        .success();
    let summary = std::fs::read_to_string(dir.path().join("summary.json")).unwrap();
    assert!(summary.contains("gpu ("), "{summary}");
}

/// An `--adapter` that matches no adapter is bad input (exit 2), with the adapters there.
#[test]
fn a_missing_adapter_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    Command::cargo_bin("wavetank")
        .unwrap()
        .args([
            "run",
            "tilted",
            "--backend",
            "gpu",
            "--adapter",
            "no-such-card",
        ])
        .args(["--grid", "16", "--steps", "1", "--no-frames", "-q", "--out"])
        .arg(dir.path())
        .assert()
        .code(2)
        .stderr(predicate::str::contains(
            "no 'no-such-card' GPU adapter found; adapters present:",
        ));
}

#[test]
fn the_cpu_runs_every_solver_and_names_a_bad_one() {
    for solver in ["mgpcg", "jpcg", "jacobi:10"] {
        let dir = tempfile::tempdir().unwrap();
        Command::cargo_bin("wavetank")
            .unwrap()
            .args(["run", "tilted", "--backend", "cpu", "--pressure", solver])
            .args(["--grid", "16", "--steps", "2", "--no-frames", "-q", "--out"])
            .arg(dir.path())
            .assert()
            .success();
        let summary = std::fs::read_to_string(dir.path().join("summary.json")).unwrap();
        assert!(
            summary.contains(&format!("\"pressure_solver\": \"{solver}\"")),
            "{summary}"
        );
    }
    Command::cargo_bin("wavetank")
        .unwrap()
        .args(["run", "tilted", "--backend", "cpu", "--pressure", "sor"])
        .args(["--grid", "16", "--steps", "1", "--no-frames", "-q"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains(
            "--pressure: unknown pressure solver 'sor' (expected miccg, mgpcg, jpcg or jacobi:N",
        ));
}

#[test]
fn jacobi_sweeps_run_on_lavapipe() {
    if !lavapipe_present() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    Command::cargo_bin("wavetank")
        .unwrap()
        .args([
            "run",
            "dam-break",
            "--backend",
            "gpu",
            "--adapter",
            "lavapipe",
        ])
        .args(["--pressure", "jacobi:30", "--grid", "16", "--steps", "2"])
        .args(["--no-frames", "-q", "--out"])
        .arg(dir.path())
        .assert()
        .success();
    let summary = std::fs::read_to_string(dir.path().join("summary.json")).unwrap();
    assert!(summary.contains("pressure jacobi:30"), "{summary}");
}

#[test]
fn check_passes_on_lavapipe() {
    if !lavapipe_present() {
        return;
    }
    Command::cargo_bin("wavetank")
        .unwrap()
        .args(["check", "hat", "--method", "apic", "--adapter", "lavapipe"])
        .args(["--grid", "24", "--steps", "3"])
        .assert()
        .success()
        .stdout(predicate::str::contains("solve_pressure"))
        .stdout(predicate::str::contains("FAIL").not());
}

/// `wavetank stability --backend gpu` runs every point on one lavapipe device: every output
/// is written, every row says `gpu`, and each point passes or fails as on the CPU with the
/// same first failure (the quick sweep's fixes-off points fail by a wide margin, its
/// fixes-on points pass by one: within 1.6 % of their volume against the 5 % bound).
#[test]
fn stability_quick_on_lavapipe_agrees_with_the_cpu() {
    if !lavapipe_present() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let sweep = |backend: &str| {
        let out = dir.path().join(backend);
        Command::cargo_bin("wavetank")
            .unwrap()
            .args(["stability", "--quick", "-q", "--methods", "pic"])
            .args(["--backend", backend, "--adapter", "lavapipe", "--out"])
            .arg(&out)
            .assert()
            .success();
        for ext in ["png", "svg"] {
            assert!(out.join(format!("stability-pic.{ext}")).is_file());
        }
        let csv = std::fs::read_to_string(out.join("stability.csv")).unwrap();
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |name: &str| header.iter().position(|&h| h == name).unwrap();
        let (pass, first, be) = (col("pass"), col("first_failure"), col("backend"));
        lines
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                assert_eq!(f[be], backend, "{l}");
                // the point (sweep, method, fixes, a, dt, amplitude, period), its result
                (f[..7].join(","), f[pass].to_string(), f[first].to_string())
            })
            .collect::<Vec<_>>()
    };
    let (cpu, gpu) = (sweep("cpu"), sweep("gpu"));
    assert_eq!(cpu.len(), 6);
    assert_eq!(gpu, cpu);
    // the paper's failure point fails with the fixes off and passes with them on
    let at = |fixes: &str| {
        gpu.iter()
            .find(|(p, _, _)| p.starts_with(&format!("tilted,pic,{fixes},15,0.033")))
            .unwrap()
            .1
            .clone()
    };
    assert_eq!((at("off").as_str(), at("on").as_str()), ("fail", "pass"));
    // the GPU sweep resumes on the adapter it ran on (sweep.json names it), with nothing left
    // to run, and is refused on the CPU
    let out = dir.path().join("gpu");
    let o = Command::cargo_bin("wavetank")
        .unwrap()
        .args([
            "stability",
            "--resume",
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
    assert!(
        o.status.success() && err.contains("6 points done, 0 to run"),
        "{err}"
    );
    let o = Command::cargo_bin("wavetank")
        .unwrap()
        .args(["stability", "--resume", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--backend is cpu") && err.contains("ran with gpu"),
        "{err}"
    );
}
