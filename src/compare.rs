//! `wavetank compare`: one scene, several methods, the same settings; side-by-side
//! animation, a contact sheet, volume and energy charts (the seed paper's Figures 3–5, 9
//! and 10), `compare.csv` and a table.
//!
//! The methods are stepped in lockstep, frame by frame, so the side-by-side GIF is
//! streamed and never held in memory. Timings therefore interleave the methods; each
//! frame's wall time still belongs to one method alone.

use crate::charts::{self, Line, LineChart};
use crate::failure::Failure;
use crate::metrics::{CsvWriter, Summary, TimingLog};
use crate::render::{self, FrameView, GifWriter, RenderOptions};
use crate::scene::{MethodName as Method, Scene};
use crate::series::M4Series;
use crate::sim::{FrameMetrics, SimConfig, Simulation};
use crate::surge_front;
use image::RgbImage;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use crate::sweep::out_err;
/// Why a comparison could not finish (the sweeps' shared error).
pub use crate::sweep::SweepError as CompareError;

/// What to run and write.
#[derive(Clone, Debug)]
pub struct CompareOptions {
    /// Output directory (created if missing).
    pub out_dir: PathBuf,
    /// Frames to simulate after frame 0.
    pub frames: u64,
    /// Add a GIF frame every `gif_every` frames (≥ 1).
    pub gif_every: u64,
    /// Rows (instants) of the contact sheet, evenly spaced from frame 0 to the last (≥ 2).
    pub sheet_instants: usize,
    /// A folder with the seed paper's `conservation-*.csv` series, drawn for `tilted`.
    pub seed_data: Option<PathBuf>,
    /// Progress lines on stderr.
    pub progress: bool,
}

/// One method's run, held in memory that does not grow with its length: the first and
/// last frames, running statistics and [`M4Series`] of what the charts draw (every frame
/// of a run of up to [`crate::series::DEFAULT_CAPACITY`] frames).
#[derive(Clone, Debug)]
pub struct MethodRun {
    /// The method.
    pub method: Method,
    /// Frame 0's metrics.
    pub first: FrameMetrics,
    /// The last frame's metrics.
    pub last: FrameMetrics,
    /// Largest |volume change| of any frame (%).
    pub max_volume_excursion_pct: f64,
    /// Most particles in one cell in any frame.
    pub max_particles_per_cell: usize,
    /// What the failure detector saw, in order of first occurrence (filled in when the
    /// comparison ends).
    pub failures: Vec<Failure>,
    /// Wall time per frame and stage.
    pub timings: TimingLog,
    /// `(time in s, volume change in %)`.
    pub volume: M4Series,
    /// `(time in s, kinetic + potential grid energy in J/m)`.
    pub grid_energy: M4Series,
    /// `(time in s, particle energy in J/m)`.
    pub particle_energy: M4Series,
    /// The surge front of a Martin & Moyce column ([`surge_front::Column::of`]).
    pub front: Option<surge_front::FrontTrack>,
    /// The running statistics (as in `summary.json` of `wavetank run`).
    pub summary: Summary,
}

impl MethodRun {
    /// An empty run of `method` on `scene`.
    pub fn new(method: Method, scene: &Scene) -> MethodRun {
        MethodRun {
            method,
            first: FrameMetrics::default(),
            last: FrameMetrics::default(),
            max_volume_excursion_pct: 0.0,
            max_particles_per_cell: 0,
            failures: vec![],
            timings: TimingLog::new(),
            volume: M4Series::default(),
            grid_energy: M4Series::default(),
            particle_energy: M4Series::default(),
            front: surge_front::Column::of(scene).map(surge_front::FrontTrack::new),
            summary: Summary::default(),
        }
    }

    /// Folds in the next frame (frame 0 first).
    pub fn add(&mut self, f: FrameMetrics) {
        let t = f.time;
        self.volume.push(t, f.volume_change_pct);
        self.grid_energy
            .push(t, f.m.kinetic_energy + f.m.potential_energy);
        self.particle_energy.push(t, f.m.particle_energy);
        if let Some(front) = &mut self.front {
            front.add(&f);
        }
        self.max_volume_excursion_pct =
            self.max_volume_excursion_pct.max(f.volume_change_pct.abs());
        self.max_particles_per_cell = self.max_particles_per_cell.max(f.m.max_particles_per_cell);
        self.timings.add(&f);
        self.summary.add(&f);
        if f.step == 0 {
            self.first = f.clone();
        }
        self.last = f;
    }
}

/// The figures of one row of `compare.csv` / the terminal table.
#[derive(Clone, Debug, PartialEq)]
pub struct CompareRow {
    /// Method name.
    pub method: String,
    /// Median wall time per frame (ms), frame 0 excluded.
    pub ms_per_frame: f64,
    /// Volume change at the last frame (%).
    pub volume_end_pct: f64,
    /// Largest |volume change| over the run (%).
    pub volume_max_excursion_pct: f64,
    /// Grid energy (kinetic + potential) at the end over the start.
    pub energy_end_over_start: f64,
    /// Particle energy at the end over the start (NaN for `sl`: markers carry no velocity).
    pub particle_energy_end_over_start: f64,
    /// Most particles in one cell over the run.
    pub max_particles_per_cell: usize,
    /// Failures seen (see [`failures_seen`]); empty when none.
    pub failures: Vec<String>,
}

/// What the failure detector ([`crate::failure`]) saw, one short phrase per failure: its
/// name, the frames it was seen on, and the first one.
pub fn failures_seen(failures: &[Failure]) -> Vec<String> {
    failures
        .iter()
        .map(|f| {
            format!(
                "{} in {} (first: frame {})",
                f.name,
                crate::run::count(f.frames, "frame"),
                f.first_frame
            )
        })
        .collect()
}

impl CompareRow {
    /// The row of one run.
    pub fn of(run: &MethodRun) -> CompareRow {
        let (first, last) = (&run.first, &run.last);
        let e = |f: &FrameMetrics| f.m.kinetic_energy + f.m.potential_energy;
        let ratio = |a: f64, b: f64| if b != 0.0 { a / b } else { f64::NAN };
        CompareRow {
            method: run.method.to_string(),
            ms_per_frame: run.timings.median_ms_per_step(),
            volume_end_pct: last.volume_change_pct,
            volume_max_excursion_pct: run.max_volume_excursion_pct,
            energy_end_over_start: ratio(e(last), e(first)),
            particle_energy_end_over_start: if run.method == Method::Sl {
                f64::NAN
            } else {
                ratio(last.m.particle_energy, first.m.particle_energy)
            },
            max_particles_per_cell: run.max_particles_per_cell,
            failures: failures_seen(&run.failures),
        }
    }
}

/// Header of `compare.csv`.
pub const CSV_HEADER: &str = "scene,method,grid_x,grid_y,frames,ms_per_frame_median,volume_change_end_pct,volume_max_excursion_pct,energy_end_over_start,particle_energy_end_over_start,max_particles_per_cell,failures";

/// The terminal table of a comparison.
pub fn table(rows: &[CompareRow]) -> String {
    let mut s = format!(
        "{:<6} {:>10} {:>10} {:>11} {:>10} {:>10} {:>8}  {}\n",
        "method",
        "ms/frame",
        "volume %",
        "max |dV| %",
        "E end/E0",
        "Ep end/E0",
        "max ppc",
        "failures"
    );
    for r in rows {
        s.push_str(&format!(
            "{:<6} {:>10.2} {:>+10.2} {:>11.2} {:>10.3} {:>10} {:>8}  {}\n",
            r.method,
            r.ms_per_frame,
            r.volume_end_pct,
            r.volume_max_excursion_pct,
            r.energy_end_over_start,
            if r.particle_energy_end_over_start.is_finite() {
                format!("{:.3}", r.particle_energy_end_over_start)
            } else {
                "-".into()
            },
            r.max_particles_per_cell,
            if r.failures.is_empty() {
                "none".to_string()
            } else {
                r.failures.join("; ")
            }
        ));
    }
    s
}

/// One series of the seed paper's `conservation-*.csv`: one row per frame of 0.033 s.
#[derive(Clone, Debug, PartialEq)]
pub struct SeedSeries {
    /// Legend name, e.g. `seed SL` or `seed PIC/FLIP α=0.9`.
    pub label: String,
    /// Total volume per frame (m²): fluid-cell count × dx².
    pub volume: Vec<f64>,
    /// Total grid energy per frame (J/m).
    pub energy: Vec<f64>,
    /// Total particle energy per frame (J/m).
    pub particle_energy: Vec<f64>,
}

/// Frame length of the seed paper's runs (s).
pub const SEED_DT: f64 = 0.033;

/// Reads every `conservation-*.csv` in `dir` (header line, then `volume, energy, particle
/// energy` per frame), sorted by name.
pub fn load_seed_series(dir: &Path) -> Result<Vec<SeedSeries>, CompareError> {
    let bad = |msg: String| CompareError::Input(format!("--seed-data {}: {msg}", dir.display()));
    let entries = std::fs::read_dir(dir).map_err(|e| bad(e.to_string()))?;
    let mut names: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("conservation-") && n.ends_with(".csv"))
        })
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(bad("holds no conservation-*.csv file".into()));
    }
    let mut out = Vec::new();
    for p in names {
        let text = std::fs::read_to_string(&p).map_err(|e| bad(format!("{}: {e}", p.display())))?;
        let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        let label = if stem.contains("semilag") {
            "seed SL".to_string()
        } else if let Some(a) = stem.split("alpha").nth(1) {
            let digits: String = a.chars().take_while(|c| c.is_ascii_digit()).collect();
            match digits.parse::<u32>() {
                Ok(100) => "seed PIC".to_string(),
                Ok(n) => format!("seed PIC/FLIP α={:.1}", n as f64 / 100.0),
                Err(_) => format!("seed {stem}"),
            }
        } else {
            format!("seed {stem}")
        };
        let mut s = SeedSeries {
            label,
            volume: vec![],
            energy: vec![],
            particle_energy: vec![],
        };
        for (k, line) in text.lines().enumerate().skip(1) {
            if line.trim().is_empty() {
                continue;
            }
            let v: Result<Vec<f64>, _> = line.split(',').map(|c| c.trim().parse::<f64>()).collect();
            match v {
                Ok(v) if v.len() >= 3 => {
                    s.volume.push(v[0]);
                    s.energy.push(v[1]);
                    s.particle_energy.push(v[2]);
                }
                _ => {
                    return Err(bad(format!(
                        "{} line {}: expected three numbers, got `{line}`",
                        p.display(),
                        k + 1
                    )))
                }
            }
        }
        out.push(s);
    }
    Ok(out)
}

/// What a comparison produced.
#[derive(Clone, Debug)]
pub struct CompareReport {
    /// One run per method, in the order asked.
    pub runs: Vec<MethodRun>,
    /// Their rows.
    pub rows: Vec<CompareRow>,
    /// Files written, relative to the output directory.
    pub files: Vec<String>,
    /// Whether Ctrl-C stopped it early.
    pub interrupted: bool,
}

/// Renders one labelled panel of `sim`'s current state.
fn panel(sim: &Simulation, colour_max: f32) -> Result<RgbImage, CompareError> {
    let st = sim.state();
    let g = st.grid;
    let speed = Simulation::speed_field(&st);
    let label = format!("{}  t = {:.2} s", sim.config().method, sim.time());
    let view = FrameView {
        nx: g.nx,
        ny: g.ny,
        dx: g.dx,
        phi: &st.phi.data,
        speed: &speed.data,
        solid: &st.solid.data,
        particles: None,
        max_speed_for_colour: colour_max,
        label: Some(&label),
    };
    let ppc = (256 / g.nx.max(g.ny).max(1)).clamp(1, 4) as u32;
    render::try_render_frame(
        &view,
        &RenderOptions {
            pixels_per_cell: ppc,
        },
    )
    .map_err(|e| CompareError::Sim(format!("cannot draw a frame: {e}")))
}

/// Panels side by side (`gap` px of the background colour between them), or stacked rows.
fn tile(images: &[RgbImage], horizontal: bool, gap: u32) -> RgbImage {
    let (w, h) = images.iter().fold((0u32, 0u32), |(w, h), im| {
        if horizontal {
            (w + im.width() + gap, h.max(im.height()))
        } else {
            (w.max(im.width()), h + im.height() + gap)
        }
    });
    let (w, h) = if horizontal {
        (w.saturating_sub(gap).max(1), h.max(1))
    } else {
        (w.max(1), h.saturating_sub(gap).max(1))
    };
    let mut out = RgbImage::from_pixel(w, h, image::Rgb(render::BACKGROUND));
    let mut at = 0i64;
    for im in images {
        if horizontal {
            image::imageops::replace(&mut out, im, at, 0);
            at += (im.width() + gap) as i64;
        } else {
            image::imageops::replace(&mut out, im, 0, at);
            at += (im.height() + gap) as i64;
        }
    }
    out
}

/// Runs `scene` once per method with `base`'s settings (its `method` is replaced) and
/// writes everything into `opts.out_dir`. Stops after the current frame when `interrupt`
/// becomes true and still writes every file from the frames done.
pub fn compare(
    scene: &Scene,
    base: &SimConfig,
    methods: &[Method],
    opts: &CompareOptions,
    interrupt: &AtomicBool,
) -> Result<CompareReport, CompareError> {
    compare_on(scene, base, methods, opts, interrupt, &|sc, cfg| {
        Simulation::new(sc, cfg).map_err(|e| e.to_string())
    })
}

/// Builds one method's simulation (the backend choice of [`compare_on`]).
pub type MakeSim<'a> = dyn Fn(&Scene, SimConfig) -> Result<Simulation, String> + 'a;

/// [`compare`] with the simulations built by `make` (e.g. on the GPU backend).
pub fn compare_on(
    scene: &Scene,
    base: &SimConfig,
    methods: &[Method],
    opts: &CompareOptions,
    interrupt: &AtomicBool,
    make: &MakeSim,
) -> Result<CompareReport, CompareError> {
    if methods.is_empty() {
        return Err(CompareError::Input("--methods: no method given".into()));
    }
    let seed = match &opts.seed_data {
        Some(d) => load_seed_series(d)?,
        None => vec![],
    };
    let dir = &opts.out_dir;
    crate::run::prepare_out_dir(dir).map_err(|e| CompareError::Input(e.to_string()))?;
    // an earlier compare's outputs go first (one over more methods left their CSVs, a dam
    // break its front chart)
    let earlier = crate::run::method_names()
        .map(|m| format!("metrics-{m}.csv"))
        .chain(
            [
                "compare.gif",
                "contact-sheet.png",
                "compare.csv",
                "volume.png",
                "volume.svg",
                "energy.png",
                "energy.svg",
                "front.png",
                "front.svg",
            ]
            .map(String::from),
        );
    crate::run::clear_outputs(dir, earlier).map_err(|e| CompareError::Input(e.to_string()))?;
    let mut sims = Vec::new();
    let mut csvs = Vec::new();
    let mut files = Vec::new();
    for &m in methods {
        let mut cfg = base.clone();
        cfg.method = m;
        sims.push(make(scene, cfg).map_err(CompareError::Sim)?);
        let name = format!("metrics-{m}.csv");
        let p = dir.join(&name);
        csvs.push(CsvWriter::create(&p).map_err(|e| out_err(&p, e))?);
        files.push(name);
    }
    let a = scene.physics.gravity;
    let colour_max = (2.0 * a[0].hypot(a[1]) * sims[0].grid().height() as f64)
        .sqrt()
        .max(0.5) as f32;
    let gif_path = dir.join("compare.gif");
    let delay = (base.frame_dt * opts.gif_every.max(1) as f64 * 1000.0)
        .round()
        .max(20.0) as u32;
    let mut gif =
        GifWriter::create(&gif_path, delay, 1024).map_err(|e| out_err(&gif_path, e.cause()))?;
    files.push("compare.gif".into());
    let instants = opts.sheet_instants.max(2);
    let sheet_frames: Vec<u64> = (0..instants)
        .map(|k| (k as f64 * opts.frames as f64 / (instants - 1) as f64).round() as u64)
        .collect();
    let mut sheet_rows: Vec<RgbImage> = Vec::new();
    let mut runs: Vec<MethodRun> = methods.iter().map(|&m| MethodRun::new(m, scene)).collect();
    let start = Instant::now();
    let mut interrupted = false;
    // an output that cannot be written stops the comparison; every other output is still
    // written from the frames done, and the first such error is returned at the end
    let mut output_error: Option<CompareError> = None;
    let bar = crate::run::terminal_bar(opts.progress, opts.frames, "{pos}/{len} frames");
    for k in 0..=opts.frames {
        if k > 0 && interrupt.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        for ((sim, run), csv) in sims.iter_mut().zip(runs.iter_mut()).zip(csvs.iter_mut()) {
            let f = if k == 0 {
                sim.measure_now()
            } else {
                sim.step_frame()
            };
            if let Err(e) = csv.write(&f, start.elapsed().as_secs_f64() * 1e3) {
                output_error.get_or_insert(out_err(csv.path(), e));
            }
            run.add(f);
        }
        if output_error.is_some() {
            break;
        }
        let want_gif = k % opts.gif_every.max(1) == 0 || k == opts.frames;
        let want_sheet = sheet_frames.contains(&k) && sheet_rows.len() < instants;
        if want_gif || want_sheet {
            let panels: Result<Vec<RgbImage>, _> =
                sims.iter().map(|s| panel(s, colour_max)).collect();
            let row = tile(&panels?, true, 4);
            if want_gif {
                if let Err(e) = gif.add_frame(&row) {
                    output_error = Some(out_err(&gif_path, e.cause()));
                    break;
                }
            }
            if want_sheet {
                sheet_rows.push(row);
            }
        }
        if k > 0 {
            report_progress(&bar, opts, k, &runs);
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let stopped = output_error.is_some();
    keep_first(
        &mut output_error,
        gif.finish().map_err(|e| out_err(&gif_path, e.cause())),
    );
    // an interrupted (or stopped) run ends its sheet at the last frame done
    if interrupted || stopped || sheet_rows.is_empty() {
        let panels: Result<Vec<RgbImage>, _> = sims.iter().map(|s| panel(s, colour_max)).collect();
        sheet_rows.push(tile(&panels?, true, 4));
    }
    let sheet_path = dir.join("contact-sheet.png");
    if keep_first(
        &mut output_error,
        render::save_png(&tile(&sheet_rows, false, 4), &sheet_path)
            .map_err(|e| out_err(&sheet_path, e.cause())),
    )
    .is_some()
    {
        files.push("contact-sheet.png".into());
    }
    for (run, sim) in runs.iter_mut().zip(&sims) {
        run.summary.set_timings(&run.timings);
        run.failures = sim.failures().to_vec();
        run.summary.scene = scene.name.clone();
        run.summary.method = run.method.to_string();
        run.summary.grid = [sim.grid().nx, sim.grid().ny];
        run.summary.interrupted = interrupted;
    }
    let seed_for_scene = if scene.name == "tilted" {
        &seed[..]
    } else {
        &[]
    };
    if !seed.is_empty() && seed_for_scene.is_empty() && opts.progress {
        eprintln!(
            "note: the seed series are of scene `tilted`; not drawn for `{}`",
            scene.name
        );
    }
    files.extend(write_charts(
        scene,
        &runs,
        seed_for_scene,
        dir,
        &mut output_error,
    ));
    let rows: Vec<CompareRow> = runs.iter().map(CompareRow::of).collect();
    let csv_path = dir.join("compare.csv");
    let mut text = String::from(CSV_HEADER);
    text.push('\n');
    for (r, run) in rows.iter().zip(&runs) {
        text.push_str(&format!(
            "{},{},{},{},{},{:.4},{:.6},{:.6},{:.6},{:.6},{},\"{}\"\n",
            scene.name,
            r.method,
            run.summary.grid[0],
            run.summary.grid[1],
            run.last.step,
            r.ms_per_frame,
            r.volume_end_pct,
            r.volume_max_excursion_pct,
            r.energy_end_over_start,
            r.particle_energy_end_over_start,
            r.max_particles_per_cell,
            r.failures.join("; ").replace('"', "'"),
        ));
    }
    if keep_first(
        &mut output_error,
        std::fs::write(&csv_path, text).map_err(|e| out_err(&csv_path, e)),
    )
    .is_some()
    {
        files.push("compare.csv".into());
    }
    if let Some(e) = output_error {
        let last = runs.first().map_or(0, |r| r.last.step);
        if stopped {
            eprintln!("note: the comparison stopped after frame {last} on the error below; the other outputs hold the frames done");
        } else {
            eprintln!("note: the comparison ran to frame {last}; the outputs other than the one below were written");
        }
        return Err(e);
    }
    Ok(CompareReport {
        runs,
        rows,
        files,
        interrupted,
    })
}

/// `r`'s value, or `None` with its error kept in `first` unless an earlier one is there.
fn keep_first<T>(first: &mut Option<CompareError>, r: Result<T, CompareError>) -> Option<T> {
    match r {
        Ok(v) => Some(v),
        Err(e) => {
            first.get_or_insert(e);
            None
        }
    }
}

/// Frame `k`'s progress: the bar's position and each method's volume change, or on a
/// stream that is not a terminal a plain line every tenth of the run.
fn report_progress(
    bar: &Option<indicatif::ProgressBar>,
    opts: &CompareOptions,
    k: u64,
    runs: &[MethodRun],
) {
    let msg = || {
        runs.iter()
            .map(|r| format!("{} {:+.2} %", r.method, r.last.volume_change_pct))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match bar {
        Some(b) => {
            b.set_position(k);
            b.set_message(msg());
        }
        None if opts.progress
            && (k.is_multiple_of((opts.frames / 10).max(1)) || k == opts.frames) =>
        {
            eprintln!("frame {k}/{}: {}", opts.frames, msg());
        }
        None => {}
    }
}

/// `volume.{png,svg}`, `energy.{png,svg}` and for a dam break `front.{png,svg}`; the
/// files written. A chart that cannot be written leaves its error in `error` (unless an
/// earlier one is there) and the others are still written.
fn write_charts(
    scene: &Scene,
    runs: &[MethodRun],
    seed: &[SeedSeries],
    dir: &Path,
    error: &mut Option<CompareError>,
) -> Vec<String> {
    let n = runs.len();
    let mut vol = Vec::new();
    let mut en = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        vol.push(Line {
            label: format!("{} (level-set area)", r.method),
            points: r.volume.points(),
            colour: i,
            dashed: false,
        });
        en.push(Line {
            label: format!("{} grid", r.method),
            points: r.grid_energy.points(),
            colour: i,
            dashed: false,
        });
        if r.method != Method::Sl {
            en.push(Line {
                label: format!("{} particles", r.method),
                points: r.particle_energy.points(),
                colour: i,
                dashed: true,
            });
        }
    }
    let t_end = runs.iter().map(|r| r.last.time).fold(0.0, f64::max);
    for (k, s) in seed.iter().enumerate() {
        let c = n + k;
        let v0 = s.volume.first().copied().unwrap_or(0.0);
        // only the part of the seed's run that overlaps ours, so our lines stay readable
        let upto = |len: usize| {
            ((t_end / SEED_DT).floor() as usize + 1)
                .min(len)
                .max(len.min(2))
        };
        vol.push(Line {
            label: format!("{} (cells × dx²)", s.label),
            points: s.volume[..upto(s.volume.len())]
                .iter()
                .enumerate()
                .map(|(j, &v)| (j as f64 * SEED_DT, 100.0 * (v - v0) / v0))
                .collect(),
            colour: c,
            dashed: true,
        });
        // energy: the seed's pure SL and pure PIC only (seven blends would hide ours)
        if s.label == "seed SL" || s.label == "seed PIC" {
            en.push(Line {
                label: format!("{} grid", s.label),
                points: s.energy[..upto(s.energy.len())]
                    .iter()
                    .enumerate()
                    .map(|(j, &v)| (j as f64 * SEED_DT, v))
                    .collect(),
                colour: c,
                dashed: false,
            });
            en.push(Line {
                label: format!("{} particles", s.label),
                points: s.particle_energy[..upto(s.particle_energy.len())]
                    .iter()
                    .enumerate()
                    .map(|(j, &v)| (j as f64 * SEED_DT, v))
                    .collect(),
                colour: c,
                dashed: true,
            });
        }
    }
    let grid = runs
        .first()
        .map(|r| format!("{}x{}", r.summary.grid[0], r.summary.grid[1]))
        .unwrap_or_default();
    let mut files = Vec::new();
    let volume = charts::write_chart(
        &LineChart {
            title: if seed.is_empty() {
                format!("{}: volume change, {grid}", scene.name)
            } else {
                format!(
                    "{}: volume change, {grid}; seed paper (dashed): fluid-cell count × dx²",
                    scene.name
                )
            },
            x_label: "time (s)".into(),
            y_label: "volume change (%)".into(),
            lines: vol,
        },
        &dir.join("volume"),
    );
    if keep_first(error, volume.map_err(CompareError::from)).is_some() {
        files.extend(["volume.png".to_string(), "volume.svg".to_string()]);
    }
    let energy = charts::write_chart(
        &LineChart {
            title: format!(
                "{}: total energy (kinetic + potential), {grid}; dashed: particles",
                scene.name
            ),
            x_label: "time (s)".into(),
            y_label: "energy (J/m)".into(),
            lines: en,
        },
        &dir.join("energy"),
    );
    if keep_first(error, energy.map_err(CompareError::from)).is_some() {
        files.extend(["energy.png".to_string(), "energy.svg".to_string()]);
    }
    if let Some(column) = surge_front::Column::of(scene) {
        files.extend(
            keep_first(error, write_front_chart(&column, runs, &grid, dir)).unwrap_or_default(),
        );
    }
    files
}

/// `front.{png,svg}` for a Martin & Moyce column ([`surge_front::Column::of`]): each
/// method's surge front against the measured one and Ritter's ideal front, in the
/// experiment's units.
fn write_front_chart(
    column: &surge_front::Column,
    runs: &[MethodRun],
    grid: &str,
    dir: &Path,
) -> Result<Vec<String>, CompareError> {
    let series: Vec<Vec<(f64, f64)>> = runs
        .iter()
        .map(|r| r.front.as_ref().map(|f| f.points()).unwrap_or_default())
        .collect();
    let mut lines: Vec<Line> = runs
        .iter()
        .zip(&series)
        .enumerate()
        .map(|(i, (r, s))| Line {
            label: r.method.to_string(),
            points: s.clone(),
            colour: i,
            dashed: false,
        })
        .collect();
    let t_max = lines
        .iter()
        .filter_map(|l| l.points.last().map(|p| p.0))
        .fold(surge_front::MARTIN_MOYCE[14].0, f64::max);
    lines.push(Line {
        label: "Martin & Moyce 1952 (measured)".into(),
        points: surge_front::MARTIN_MOYCE.to_vec(),
        colour: runs.len(),
        dashed: true,
    });
    // the measured curve moved by the median lead: where it lies on the simulated fronts,
    // those advance as fast as the measured one and differ by a start-up delay only
    let leads: Vec<f64> = series
        .iter()
        .flat_map(|s| surge_front::lead(s))
        .filter_map(|p| p.1)
        .collect();
    if !leads.is_empty() {
        let shift = crate::metrics::median(&leads);
        lines.push(Line {
            label: format!("the same, T - {shift:.2}"),
            points: surge_front::MARTIN_MOYCE
                .iter()
                .map(|&(t, z)| (t - shift, z))
                .collect(),
            colour: runs.len() + 2,
            dashed: true,
        });
    }
    let t_ritter = ((column.tank_widths - 1.0) / 2.0).min(t_max);
    lines.push(Line {
        label: "Ritter 1892 (ideal, instant)".into(),
        points: vec![(0.0, 1.0), (t_ritter, surge_front::ritter(t_ritter))],
        colour: runs.len() + 1,
        dashed: true,
    });
    charts::write_chart(
        &LineChart {
            title: format!("dam break: surge front, {grid}"),
            x_label: "T = t sqrt(2g/a)".into(),
            y_label: "Z = front / a".into(),
            lines,
        },
        &dir.join("front"),
    )?;
    Ok(vec!["front.png".to_string(), "front.svg".to_string()])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failures_list_the_detector_findings_with_first_frame_and_count() {
        use crate::failure::{names, Detector, DetectorParams, FrameCheck};
        let mut d = Detector::new(DetectorParams::default());
        let calm = |frame| FrameCheck {
            frame,
            all_finite: true,
            pressure_converged: true,
            cfl_setting: 1.0,
            ..Default::default()
        };
        for k in 0..5 {
            let mut c = calm(k);
            c.pressure_converged = !(k == 2 || k == 3);
            c.all_finite = k != 3;
            d.check(&c);
        }
        assert!(failures_seen(&[]).is_empty());
        let s = failures_seen(d.failures());
        assert_eq!(s.len(), 2, "{s:?}");
        assert_eq!(
            s[0],
            format!("{} in 2 frames (first: frame 2)", names::PRESSURE)
        );
        assert_eq!(
            s[1],
            format!("{} in 1 frame (first: frame 3)", names::NON_FINITE)
        );
    }

    #[test]
    fn an_interrupted_comparison_still_writes_every_file() {
        let scene = Scene::builtin("block").unwrap().with_cells_x(16).unwrap();
        let mut cfg = SimConfig::from_scene(&scene);
        cfg.threads = 1;
        let d = tempfile::tempdir().unwrap();
        let opts = CompareOptions {
            out_dir: d.path().to_path_buf(),
            frames: 50,
            gif_every: 1,
            sheet_instants: 3,
            seed_data: None,
            progress: false,
        };
        let stop = AtomicBool::new(true);
        let rep = compare(&scene, &cfg, &[Method::Pic, Method::Sl], &opts, &stop).unwrap();
        assert!(rep.interrupted);
        assert_eq!(rep.runs[0].volume.seen(), 1, "only frame 0 was done");
        assert_eq!(rep.runs[0].last.step, 0);
        for f in &rep.files {
            assert!(d.path().join(f).is_file(), "missing {f}");
        }
        assert!(rep.files.iter().any(|f| f == "compare.csv"));
        assert!(rep.files.iter().any(|f| f == "energy.svg"));
    }

    #[test]
    fn seed_series_parse_and_label() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(
            d.path().join("conservation-pic-alpha90-state1.csv"),
            "Total Volume, Total Energy, Total Energy (Particle) \n1.5,10,9\n1.6, 11, 8\n",
        )
        .unwrap();
        std::fs::write(
            d.path().join("conservation-semilag-state1.csv"),
            "h\n1,2,3\n",
        )
        .unwrap();
        let s = load_seed_series(d.path()).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].label, "seed PIC/FLIP α=0.9");
        assert_eq!(s[0].volume, vec![1.5, 1.6]);
        assert_eq!(s[0].particle_energy, vec![9.0, 8.0]);
        assert_eq!(s[1].label, "seed SL");
        std::fs::write(d.path().join("conservation-x.csv"), "h\n1,zz,3\n").unwrap();
        let e = load_seed_series(d.path()).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        let empty = tempfile::tempdir().unwrap();
        assert!(load_seed_series(empty.path()).is_err());
    }
}
