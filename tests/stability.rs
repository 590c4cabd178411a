//! Issue 5's targets: where the seed's methods fail, wavetank with its fixes does not, and
//! the failure detector sees the failure when the fixes are off.

mod common;

use common::{config, run, scene, METHODS};
use wavetank::failure::names;
use wavetank::sim::Fixes;

/// The seed's failure case (`sideways`: gravity (15, −9.8) at dt 0.033 s, 300 frames,
/// 128²) with the fixes on, every method: no non-finite values, no clumping, volume
/// within ±2 % at the end (the target) and within ±1 % on every frame (measured,
/// session 30, with the volume controller at every substep: −0.19 … +0.40 %; once per
/// frame it had passed through up to 1.39 %). (The seed's own code loses 50–97 % here.)
#[test]
fn sideways_with_the_fixes_on_holds_volume_for_every_method() {
    let sc = scene("sideways", None);
    let mut report = vec![];
    let mut bad = vec![];
    for m in METHODS {
        let (sim, f) = run(&sc, config(&sc, m, 32), 300);
        let end = f.last().unwrap().volume_change_pct;
        let exc = f
            .iter()
            .map(|x| x.volume_change_pct.abs())
            .fold(0.0, f64::max);
        let names_seen: Vec<_> = sim.failures().iter().map(|x| x.name).collect();
        report.push(format!(
            "{m:5} volume end {end:+.2} %  max |change| {exc:.2} %  failures {names_seen:?}"
        ));
        for n in [names::NON_FINITE, names::CLUMPING, names::COINCIDENT] {
            if names_seen.contains(&n) {
                bad.push(format!("{m}: {n}"));
            }
        }
        if end.abs() > 2.0 {
            bad.push(format!("{m}: volume changed by {end:+.2} %"));
        }
        if exc > 1.0 {
            bad.push(format!(
                "{m}: volume passed {exc:.2} % on the way (bound 1 %)"
            ));
        }
    }
    eprintln!("{}", report.join("\n"));
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// With the fixes off and one step per frame (the seed's configuration), the detector
/// reports the collapse on `sideways`: clumping, particles on one point and volume drift.
#[test]
fn sideways_without_the_fixes_is_reported_as_a_failure() {
    let sc = scene("sideways", Some(64));
    for m in [wavetank::Method::Pic, wavetank::Method::Flip] {
        let mut cfg = config(&sc, m, 1);
        cfg.fixes = Fixes::off();
        cfg.pressure.density_correction = 0.0;
        let (sim, f) = run(&sc, cfg, 300);
        let seen: Vec<_> = sim.failures().iter().map(|x| x.name).collect();
        let end = f.last().unwrap().volume_change_pct;
        eprintln!("{m}: volume end {end:+.1} %, failures {seen:?}");
        for n in [names::CLUMPING, names::VOLUME_DRIFT, names::CFL] {
            assert!(seen.contains(&n), "{m}: {n} not reported (saw {seen:?})");
        }
        let clump = sim
            .failures()
            .iter()
            .find(|x| x.name == names::CLUMPING)
            .unwrap();
        assert!(clump.worst > 100.0, "{m}: worst clump only {}", clump.worst);
    }
}

/// `wavetank stability --quick` writes stability.csv and a map per method (PNG and SVG),
/// and the paper's failure point fails with the fixes off and passes with them on.
#[test]
fn stability_quick_writes_every_output_and_finds_the_known_failure() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("st");
    assert_cmd::Command::cargo_bin("wavetank")
        .unwrap()
        .args(["stability", "--quick", "-q", "--out"])
        .arg(&out)
        .assert()
        .success();
    let csv = std::fs::read_to_string(out.join("stability.csv")).unwrap();
    for m in ["sl", "pic", "flip", "apic"] {
        for ext in ["png", "svg"] {
            let f = out.join(format!("stability-{m}.{ext}"));
            assert!(
                std::fs::metadata(&f)
                    .map(|x| x.len() > 1000)
                    .unwrap_or(false),
                "{} missing or empty",
                f.display()
            );
        }
        let row = |fixes: &str| {
            csv.lines()
                .find(|l| l.starts_with(&format!("tilted,{m},{fixes},15,0.033,")))
                .unwrap_or_else(|| panic!("no paper point for {m} fixes {fixes}"))
                .to_string()
        };
        assert!(row("off").contains(",fail,"), "{m}: {}", row("off"));
        assert!(row("on").contains(",pass,"), "{m}: {}", row("on"));
    }
    // a sweep over one method into the same directory leaves no map of the others
    assert_cmd::Command::cargo_bin("wavetank")
        .unwrap()
        .args(["stability", "--quick", "-q", "--methods", "pic", "--out"])
        .arg(&out)
        .assert()
        .success();
    for m in ["sl", "flip", "apic"] {
        assert!(
            !out.join(format!("stability-{m}.png")).exists(),
            "stale {m} map"
        );
    }
    assert!(out.join("stability-pic.png").is_file());
}

/// Bad flags of `wavetank stability` exit with code 2 and name the flag.
#[test]
fn stability_rejects_bad_flags() {
    for (args, want) in [
        (vec!["--methods", "wave"], "--methods"),
        (vec!["--grid", "2"], "--grid"),
        (vec!["--duration", "-1"], "--duration"),
        (vec!["--backend", "tpu"], "--backend"),
        (vec!["--pressure", "sor"], "--pressure"),
        (
            vec!["--backend", "gpu", "--adapter", "no-such-card"],
            "--backend gpu",
        ),
        (vec!["--threads", "0"], "--threads"),
        (
            vec!["--threads", "100000"],
            "--threads must be between 1 and",
        ),
    ] {
        let o = assert_cmd::Command::cargo_bin("wavetank")
            .unwrap()
            .arg("stability")
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{args:?}: {err}");
    }
}

/// A blown-up state (a NaN velocity) does not hang the substep planner: the frame ends and
/// the detector reports `non_finite` (regression test: a NaN speed once made the
/// substep length NaN and the frame loop endless).
#[test]
fn a_nan_velocity_ends_the_frame_and_is_reported() {
    let sc = scene("block", Some(16));
    let cfg = config(&sc, wavetank::Method::Flip, 32);
    let mut st = wavetank::sim::initial_state(&sc, cfg.method, cfg.seed);
    st.particles.vx[0] = f32::NAN;
    let mut sim = wavetank::Simulation::from_state(&sc, cfg, st).unwrap();
    sim.measure_now();
    let f = sim.step_frame();
    assert!(
        f.substeps >= 1 && f.substeps <= 32,
        "{} substeps",
        f.substeps
    );
    assert!(
        sim.failures().iter().any(|x| x.name == names::NON_FINITE),
        "{:?}",
        sim.failures()
    );
}

/// A frame whose flow outruns its substep plan is redone (`Fixes::redo_fast_frames`):
/// `block` at 48² with CFL 2 — the impact's jets reach CFL 4.17 in frame 8 against the
/// detector's bound of 4 (2 × the setting) when the redo is off, which the detector
/// reports. With the redo on, that frame is run again with more substeps, no frame
/// exceeds the bound, every frame before it is the same as without the redo, and the run
/// is the same with 1 and 2 threads.
#[test]
fn a_frame_that_outruns_its_substeps_is_redone() {
    let sc = scene("block", Some(48));
    for m in [
        wavetank::Method::Pic,
        wavetank::Method::Flip,
        wavetank::Method::Apic,
    ] {
        let mut cfg = config(&sc, m, 32);
        cfg.cfl = 2.0;
        let bound = cfg.detector.cfl_factor * cfg.cfl;
        let mut off = cfg.clone();
        off.fixes.redo_fast_frames = false;
        let (s_off, f_off) = run(&sc, off, 12);
        let fast = s_off
            .failures()
            .iter()
            .find(|x| x.name == names::CFL)
            .unwrap_or_else(|| panic!("{m}: no cfl_exceeded without the redo"));
        let k = fast.first_frame as usize;
        let (s_on, f_on) = run(&sc, cfg.clone(), 12);
        eprintln!(
            "{m}: frame {k} without the redo: {} substeps, CFL {:.3}; with it: {} redo(s), {} substeps, CFL {:.3}",
            f_off[k].substeps, f_off[k].cfl, f_on[k].redos, f_on[k].substeps, f_on[k].cfl
        );
        assert!(f_on[k].redos >= 1, "{m}: frame {k} was not redone");
        assert!(
            f_on[k].substeps > f_off[k].substeps,
            "{m}: no more substeps"
        );
        for f in &f_on {
            assert!(
                f.cfl <= bound,
                "{m}: frame {} CFL {} > {bound}",
                f.step,
                f.cfl
            );
        }
        assert!(
            s_on.failures().iter().all(|x| x.name != names::CFL),
            "{m}: {:?}",
            s_on.failures()
        );
        for (a, b) in f_off[..k].iter().zip(&f_on[..k]) {
            assert_eq!(a.m, b.m, "{m}: frame {} differs before the redo", a.step);
            assert_eq!((a.substeps, a.cfl, b.redos), (b.substeps, b.cfl, 0));
        }
        let mut one = cfg.clone();
        one.threads = 1;
        let (_, f_one) = run(&sc, one, 12);
        for (a, b) in f_on.iter().zip(&f_one) {
            assert_eq!(a.m, b.m, "{m}: frame {} differs with 1 thread", a.step);
            assert_eq!((a.substeps, a.redos), (b.substeps, b.redos));
        }
    }
}

/// A map that cannot be written (here `stability-pic.png` is a folder) ends the sweep with
/// exit 1 and the file named, after the CSV, the table and the other maps are written.
#[test]
fn an_unwritable_map_still_leaves_the_others_written() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("s");
    let args = ["stability", "--quick", "-q", "--methods", "pic,sl"];
    let (stdout, _) = common::run_with_a_blocked_output(&args, &out, "stability-pic.png");
    assert!(stdout.contains("passed"), "{stdout}");
    let rows = std::fs::read_to_string(out.join("stability.csv")).unwrap();
    assert_eq!(rows.lines().count(), 13, "header + 12 points:\n{rows}");
    assert!(out.join("stability-sl.png").is_file() && out.join("stability-sl.svg").is_file());
}

/// `wavetank stability --resume` continues a sweep: one cut short after three points (the
/// fourth row half-written, as a kill mid-write leaves it) runs only the three missing
/// points and ends with the rows of an uninterrupted sweep; a resume with another method
/// adds its points and map and keeps the first method's rows byte for byte.
#[test]
fn a_resumed_sweep_runs_only_the_missing_points() {
    let d = tempfile::tempdir().unwrap();
    let (whole, part) = (d.path().join("whole"), d.path().join("part"));
    let stability = |out: &std::path::Path, args: &[&str]| {
        assert_cmd::Command::cargo_bin("wavetank")
            .unwrap()
            .arg("stability")
            .args(args)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    for out in [&whole, &part] {
        let o = stability(out, &["--quick", "-q", "--methods", "pic"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let read = |p: &std::path::Path| std::fs::read_to_string(p.join("stability.csv")).unwrap();
    // every column but the timing
    let untimed = |csv: &str| -> Vec<String> {
        csv.lines()
            .map(|l| {
                let mut f: Vec<&str> = l.split(',').collect();
                f.remove(14);
                f.join(",")
            })
            .collect()
    };
    let full = read(&whole);
    let lines: Vec<&str> = full.lines().collect();
    assert_eq!(lines.len(), 7, "header + 6 points:\n{full}");
    std::fs::write(
        part.join("stability.csv"),
        format!("{}\n{}", lines[..4].join("\n"), &lines[4][..12]),
    )
    .unwrap();
    // the plan, grid and methods come from sweep.json
    let o = stability(&part, &["--resume"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("3 of this sweep's 6 points done, 3 to run")
            && err.contains("cut short was left out"),
        "{err}"
    );
    assert_eq!(untimed(&read(&part)), untimed(&full));
    // nothing left to run
    let o = stability(&part, &["--resume"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && err.contains("6 points done, 0 to run"),
        "{err}"
    );
    // another method joins the sweep
    let before = read(&part);
    let o = stability(&part, &["--resume", "--methods", "flip"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let after = read(&part);
    assert!(after.starts_with(&before), "{before}\n---\n{after}");
    assert_eq!(after.lines().filter(|l| l.contains(",flip,")).count(), 6);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("pic") && stdout.contains("flip"),
        "{stdout}"
    );
    for m in ["pic", "flip"] {
        assert!(part.join(format!("stability-{m}.png")).is_file(), "{m} map");
    }
    let rec = std::fs::read_to_string(part.join("sweep.json")).unwrap();
    assert!(rec.contains("\"pic\"") && rec.contains("\"flip\""), "{rec}");
}

/// A sweep that cannot be resumed exits 2 and says why: no earlier sweep, a setting that
/// differs from the earlier sweep's (named, with both values), a broken row (its line).
#[test]
fn a_sweep_that_cannot_be_resumed_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("s");
    let refused = |args: &[&str], want: &[&str]| {
        common::assert_refused(&[&["stability"], args].concat(), &out, want)
    };
    refused(&["--resume"], &["sweep.json", "no such file"]);
    let (code, err) = common::run_into(&["stability", "--quick", "-q", "--methods", "pic"], &out);
    assert_eq!(code, Some(0), "{err}");
    refused(
        &["--resume", "--grid", "40"],
        &["--grid is 40", "ran with 32"],
    );
    refused(
        &["--resume", "--duration", "2"],
        &["--duration is 2", "ran with 3"],
    );
    refused(
        &["--resume", "--pressure", "jpcg"],
        &["--pressure is jpcg", "ran with the default"],
    );
    // records written before a setting existed lack its field: each must be refused
    let rec = out.join("sweep.json");
    let json = std::fs::read_to_string(&rec).unwrap();
    assert!(json.contains("\"nearest_bound\": 0.7"), "{json}");
    let refused_without = |field: &str, messages: &[&str]| {
        let mut old: serde_json::Value = serde_json::from_str(&json).unwrap();
        old.as_object_mut().unwrap().remove(field).unwrap();
        std::fs::write(&rec, serde_json::to_string_pretty(&old).unwrap()).unwrap();
        refused(&["--resume"], messages);
    };
    // a sweep from before the level set's nearest-particle bound
    refused_without(
        "nearest_bound",
        &[
            "this sweep's level-set nearest-particle bound is 0.7 cells",
            "ran with none (a sweep from before session 29); one sweep cannot mix the two",
        ],
    );
    // a sweep from before the controller acted at every substep
    refused_without(
        "volume_control",
        &[
            "this sweep's volume controller is every substep",
            "ran with once per frame (a sweep from before session 30); one sweep cannot mix the two",
        ],
    );
    std::fs::write(&rec, &json).unwrap();
    let csv = out.join("stability.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, text.replacen(",pic,", ",wave,", 2)).unwrap();
    refused(&["--resume"], &["stability.csv, line 2", "column method"]);
    std::fs::write(&csv, "sweep,method\n").unwrap();
    refused(&["--resume"], &["line 1", "header"]);
}

/// A point of the stability map is `wavetank run` with `--gravity` / `--shake` (how the
/// README and docs/stability.md say to look at one): the same volume change, first failure
/// and frame as the sweep's row, fixes on and off, `tilted` and `shake`.
#[test]
fn a_stability_point_is_reproduced_by_run() {
    let d = tempfile::tempdir().unwrap();
    let sweep = d.path().join("s");
    let (code, err) = common::run_into(&["stability", "--quick", "-q", "--methods", "pic"], &sweep);
    assert_eq!(code, Some(0), "{err}");
    let csv = std::fs::read_to_string(sweep.join("stability.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|&h| h == name).unwrap();
    let base = [
        "--grid",
        "32",
        "--duration",
        "3",
        "--method",
        "pic",
        "--no-frames",
        "-q",
    ];
    for (row, args) in [
        (
            "tilted,pic,on,15,0.033,",
            vec!["run", "tilted", "--gravity", "15,-9.8", "--dt", "0.033"],
        ),
        (
            "tilted,pic,off,15,0.033,",
            vec!["run", "tilted", "--gravity", "15,-9.8", "--dt", "0.033"]
                .into_iter()
                .chain(["--fixes", "off", "--max-substeps", "1"])
                .collect(),
        ),
        (
            "shake,pic,on,,,5,1,",
            vec!["run", "shake", "--shake", "5,0,1"],
        ),
    ] {
        let line = csv.lines().find(|l| l.starts_with(row)).unwrap();
        let f: Vec<&str> = line.split(',').collect();
        let out = d.path().join(format!("r{}", row.len()));
        let (code, err) = common::run_into(&[&args[..], &base[..]].concat(), &out);
        assert!(code == Some(0), "{args:?}: {err}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        let drift = summary["volume_change_pct"].as_f64().unwrap();
        assert_eq!(format!("{drift:.4}"), f[col("volume_drift_pct")], "{line}");
        if f[col("pass")] == "fail" {
            let first = &f[col("first_failure")];
            let seen = summary["failures"]
                .as_array()
                .unwrap()
                .iter()
                .find(|x| x["name"] == *first)
                .unwrap_or_else(|| panic!("{first} not in {summary}"));
            assert_eq!(
                seen["first_frame"].to_string(),
                f[col("first_failure_frame")]
            );
        }
    }
    // `--shake none` takes the shaking out of the resolved scene
    let out = d.path().join("still-tank");
    let (code, err) = common::run_into(&["run", "shake", "--shake", "none", "--steps", "1"], &out);
    assert_eq!(code, Some(0), "{err}");
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(
        summary.contains("gravity") && !summary.contains("physics.shake"),
        "{summary}"
    );
}
