//! `wavetank bench`: the quick sweep writes every file with finite figures; bad flags exit 2
//! naming the flag and value.

mod common;

use assert_cmd::Command;
use predicates::str::contains;

fn wavetank() -> Command {
    Command::cargo_bin("wavetank").unwrap()
}

const FIGURES: [&str; 11] = [
    "bench.csv",
    "speed_vs_volume_drift.png",
    "speed_vs_volume_drift.svg",
    "speed_vs_self_convergence.png",
    "speed_vs_self_convergence.svg",
    "speed_vs_still_water.png",
    "speed_vs_still_water.svg",
    "stage_breakdown.png",
    "stage_breakdown.svg",
    "scaling.png",
    "scaling.svg",
];

#[test]
fn quick_bench_writes_every_file_and_only_finite_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("b");
    wavetank()
        .args(["bench", "--quick", "-q", "--out"])
        .arg(&out)
        .assert()
        .success()
        .stdout(contains("bench.csv"));
    for f in FIGURES {
        let p = out.join(f);
        assert!(p.is_file(), "missing {f}");
        assert!(
            std::fs::metadata(&p).unwrap().len() > 300,
            "{f} is nearly empty"
        );
    }
    let csv = std::fs::read_to_string(out.join("bench.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<&str> = lines.collect();
    // 4 methods x 3 grids x 1 solver x 1 backend
    assert_eq!(rows.len(), 12, "{csv}");
    let text_cols = [
        "cpu_model",
        "backend",
        "adapter",
        "solver",
        "method",
        "speed_scene",
        "failures",
    ];
    for row in rows {
        // the quoted text fields hold no commas in these columns except the cpu model
        let cells: Vec<&str> = split_csv(row);
        assert_eq!(cells.len(), header.len(), "{row}");
        for (h, c) in header.iter().zip(&cells) {
            if text_cols.contains(h) {
                continue;
            }
            let v: f64 = c
                .parse()
                .unwrap_or_else(|_| panic!("column {h}: `{c}` is not a number"));
            assert!(v.is_finite(), "column {h} is {v}");
        }
        let col = |name: &str| {
            let k = header.iter().position(|h| *h == name).unwrap();
            cells[k].parse::<f64>().unwrap()
        };
        assert!(col("ms_per_frame_median") > 0.0);
        assert!(col("pressure_residual_max") < 1e-3);
        assert!(col("still_bottom_pressure_rel_err") < 0.2);
        if col("grid_x") < col("selfconv_reference_grid") {
            assert!(
                col("selfconv_block") > 0.0,
                "coarse grid has no error: {row}"
            );
        }
    }
}

/// Splits a CSV line on commas outside double quotes.
fn split_csv(line: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let (mut start, mut quoted) = (0, false);
    for (k, ch) in line.char_indices() {
        match ch {
            '"' => quoted = !quoted,
            ',' if !quoted => {
                out.push(&line[start..k]);
                start = k + 1;
            }
            _ => {}
        }
    }
    out.push(&line[start..]);
    out
}

#[test]
fn bench_bad_flags_exit_2_naming_flag_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&[&str], &str); 9] = [
        (&["--threads", "100000"], "--threads must be between 1 and"),
        (
            &["--backends", "tpu"],
            "--backends: unknown backend `tpu`; allowed: cpu, gpu",
        ),
        (
            &["--backends", "gpu", "--pressure", "miccg"],
            "no configuration left (gpu × miccg does not exist)",
        ),
        (
            &["--pressure", "sor"],
            "--pressure: unknown pressure solver 'sor' (expected miccg, mgpcg, jpcg or jacobi:N",
        ),
        (&["--pressure", "miccg,jacobi:0"], "'jacobi:0'"),
        (
            &["--methods", "pic,warp"],
            "--methods: unknown method `warp`",
        ),
        (&["--grids", "16,abc"], "--grids: `abc` is not a grid size"),
        (&["--scenes", "nowhere"], "nowhere"),
        (
            &["--frames", "2", "--warmup", "2"],
            "--frames (2) must be larger than --warmup (2)",
        ),
    ];
    for (args, msg) in cases {
        wavetank()
            .arg("bench")
            .args(args)
            .arg("--out")
            .arg(dir.path().join("x"))
            .assert()
            .code(2)
            .stderr(contains(msg));
    }
}

/// A chart that cannot be written (here `scaling.png` is a folder) ends the bench with exit
/// 1 and the file named, after bench.csv, the table and the other charts are written.
#[test]
fn an_unwritable_chart_still_leaves_the_others_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("b");
    let args = ["bench", "--quick", "-q", "--methods", "pic"];
    common::run_with_a_blocked_output(&args, &out, "scaling.png");
    let csv = std::fs::read_to_string(out.join("bench.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "header + 3 grids:\n{csv}");
    for f in FIGURES.iter().filter(|f| !f.starts_with("scaling")) {
        assert!(out.join(f).is_file(), "missing {f}");
    }
}

/// `wavetank bench --resume` continues a sweep: one cut short after its first
/// configuration (the second row half-written) runs only the missing one, running the
/// finest grid's self-convergence scene again as its reference, and ends with the rows of
/// an uninterrupted sweep (timings aside); a resume with another method adds its rows and
/// keeps the earlier ones byte for byte.
#[test]
fn a_resumed_bench_runs_only_the_missing_configurations() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, part) = (dir.path().join("whole"), dir.path().join("part"));
    let sweep = [
        "--methods",
        "pic",
        "--grids",
        "16,24",
        "--frames",
        "6",
        "--warmup",
        "1",
    ];
    let sweep = [&sweep[..], &["--scenes", "tilted,block"]].concat();
    let bench = |out: &std::path::Path, args: &[&str]| {
        wavetank()
            .arg("bench")
            .args(args)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    for out in [&whole, &part] {
        let o = bench(out, &[&sweep[..], &["-q"]].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let read = |p: &std::path::Path| std::fs::read_to_string(p.join("bench.csv")).unwrap();
    // every column but the timings
    let untimed = |csv: &str| -> Vec<String> {
        let mut lines = csv.lines();
        let header = split_csv(lines.next().unwrap());
        let keep: Vec<bool> = header.iter().map(|h| !h.starts_with("ms_")).collect();
        lines
            .map(|l| {
                let f = split_csv(l);
                f.iter()
                    .zip(&keep)
                    .filter(|(_, &k)| k)
                    .map(|(v, _)| *v)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect()
    };
    let full = read(&whole);
    let lines: Vec<&str> = full.lines().collect();
    assert_eq!(lines.len(), 3, "header + 2 grids:\n{full}");
    // the 16² row measured its self-convergence against the 24² run
    let header = split_csv(lines[0]);
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let coarse = split_csv(lines[2]);
    assert_eq!(coarse[col("grid_x")], "16");
    assert_eq!(coarse[col("selfconv_reference_grid")], "24");
    assert!(coarse[col("selfconv_block")].parse::<f64>().unwrap() > 0.0);
    std::fs::write(
        part.join("bench.csv"),
        format!("{}\n{}\n{}", lines[0], lines[1], &lines[2][..40]),
    )
    .unwrap();
    let o = bench(&part, &["--resume"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("1 of this sweep's 2 configurations done, 1 to run")
            && err.contains("cut short was left out")
            && err.contains("reference runs: pic cpu/miccg 24²"),
        "{err}"
    );
    assert_eq!(untimed(&read(&part)), untimed(&full));
    // another method joins the sweep
    let before = read(&part);
    let o = bench(&part, &["--resume", "--methods", "flip", "-q"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let after = read(&part);
    assert!(after.starts_with(&before), "{before}\n---\n{after}");
    assert_eq!(after.lines().filter(|l| l.contains(",flip,")).count(), 2);
    let rec = std::fs::read_to_string(part.join("bench.json")).unwrap();
    assert!(rec.contains("\"pic\"") && rec.contains("\"flip\""), "{rec}");
    for f in FIGURES {
        assert!(part.join(f).is_file(), "missing {f}");
    }
}

/// A bench sweep that cannot be resumed exits 2 and says why: no earlier sweep, a shared
/// setting that differs (named, with both values), a grid finer than the earlier sweep's
/// finest, `--quick` (the earlier sweep's settings stand), a broken row (its line).
#[test]
fn a_bench_that_cannot_be_resumed_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("b");
    let refused = |args: &[&str], want: &[&str]| {
        common::assert_refused(&[&["bench"], args].concat(), &out, want)
    };
    refused(&["--resume"], &["bench.json", "no such file"]);
    let first = [
        "-q",
        "--methods",
        "pic",
        "--grids",
        "16",
        "--frames",
        "4",
        "--warmup",
        "1",
    ];
    let (code, err) = common::run_into(&[&["bench"], &first[..]].concat(), &out);
    assert_eq!(code, Some(0), "{err}");
    refused(
        &["--resume", "--frames", "8"],
        &["--frames is 8", "ran with 4"],
    );
    refused(&["--resume", "--scenes", "tilted"], &["--scenes is tilted"]);
    refused(
        &["--resume", "--grids", "32"],
        &["--grids: 32 is finer", "(16)"],
    );
    refused(&["--resume", "--quick"], &["--quick", "--resume"]);
    let csv = out.join("bench.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, text.replacen(",pic,", ",wave,", 1)).unwrap();
    refused(&["--resume"], &["bench.csv, line 2", "column method"]);
}
