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
