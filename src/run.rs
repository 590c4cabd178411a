//! A headless run: steps a [`Simulation`] and writes everything a user looks at afterwards —
//! `metrics.csv` (flushed per frame), `summary.json`, PNG frames, an animated GIF and,
//! optionally, the raw fields as `.npy`.

use crate::metrics::{CsvWriter, Summary, TimingLog};
use crate::render::{self, FrameView, GifWriter, RenderOptions};
use crate::sim::{FrameMetrics, Simulation};
use crate::state::State;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender};
use std::time::Instant;

/// What to write and how long to run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Output directory (created if missing).
    pub out_dir: PathBuf,
    /// Frames to simulate after frame 0.
    pub frames: u64,
    /// Write frame `k`'s outputs (its PNG and GIF frame if `images`, its fields if
    /// `save_fields`) every `frames_every` frames, and the last frame's; 0 writes none.
    pub frames_every: u64,
    /// Write PNG frames and the GIF.
    pub images: bool,
    /// Write `phi`, `u`, `v`, `p` and particles as `.npy` on the same frames.
    pub save_fields: bool,
    /// Draw particles in the PNG frames.
    pub draw_particles: bool,
    /// Show a progress bar / progress lines on stderr.
    pub progress: bool,
    /// Write wall-clock timings into `metrics.csv` (off: zeros, for byte comparisons).
    pub timings: bool,
}

/// Why a run could not write its output.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The backend failed mid-run (e.g. a lost GPU device); the frames before it are
    /// written.
    #[error("the {backend} backend failed after frame {frame}: {msg} (the output up to that frame is written)")]
    Backend {
        /// Backend name.
        backend: String,
        /// Last frame written.
        frame: u64,
        /// The failure.
        msg: String,
    },
    /// A file or directory could not be written.
    #[error("cannot write {path}: {msg}")]
    Output {
        /// The path.
        path: PathBuf,
        /// The error.
        msg: String,
    },
}

fn out_err(path: &Path, e: impl std::fmt::Display) -> RunError {
    RunError::Output {
        path: path.to_path_buf(),
        msg: e.to_string(),
    }
}

/// Creates `dir` and checks that a file can be written in it.
pub fn prepare_out_dir(dir: &Path) -> Result<(), RunError> {
    if let Some(f) = dir
        .ancestors()
        .find(|a| !a.as_os_str().is_empty() && a.exists() && !a.is_dir())
    {
        return Err(out_err(
            dir,
            format!(
                "{} is a file, not a directory (the output directory goes there)",
                f.display()
            ),
        ));
    }
    std::fs::create_dir_all(dir).map_err(|e| out_err(dir, e))?;
    let probe = dir.join(".wavetank-write-test");
    std::fs::write(&probe, b"ok").map_err(|e| out_err(dir, e))?;
    let _ = std::fs::remove_file(probe);
    Ok(())
}

/// Removes the files named `names` from `dir` where they exist (a command's own outputs,
/// before it writes the ones it writes this time, so that a sweep over fewer methods does
/// not leave the maps or CSVs of an earlier one beside its own). Returns how many went.
pub fn clear_outputs<S: AsRef<str>>(
    dir: &Path,
    names: impl IntoIterator<Item = S>,
) -> Result<usize, RunError> {
    let mut removed = 0;
    for name in names {
        let path = dir.join(name.as_ref());
        if path.is_file() {
            std::fs::remove_file(&path).map_err(|e| out_err(&path, e))?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// The names of every method (`sl`, `pic`, `flip`, `apic`), for output file names.
pub fn method_names() -> impl Iterator<Item = &'static str> {
    crate::scene::MethodName::ALL
        .into_iter()
        .map(|m| m.as_str())
}

/// Removes what an earlier run left in `dir` that this one might not overwrite: `run.gif`,
/// the numbered frame images `frames/frame_NNNNN.png` and fields `fields/{phi,u,v,p,
/// particles}_NNNNN.npy` (then `frames/` and `fields/` themselves if that empties them), so
/// a shorter run, or one with other `--frames-every` or without `--save-fields`, does not
/// leave its directory holding a mix of two runs. Nothing else is touched (`metrics.csv`
/// and `summary.json` are rewritten anyway). Returns how many files went.
pub fn clear_earlier_run(dir: &Path) -> Result<usize, RunError> {
    let numbered = |name: &str, prefixes: &[&str], ext: &str| {
        name.strip_suffix(ext).is_some_and(|stem| {
            prefixes.iter().any(|p| {
                stem.strip_prefix(p)
                    .is_some_and(|n| n.len() >= 5 && n.bytes().all(|b| b.is_ascii_digit()))
            })
        })
    };
    let mut removed = clear_outputs(dir, ["run.gif"])?;
    for (sub, prefixes, ext) in [
        ("frames", &["frame_"][..], ".png"),
        (
            "fields",
            &["phi_", "u_", "v_", "p_", "particles_"][..],
            ".npy",
        ),
    ] {
        let d = dir.join(sub);
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name();
            let is_file = e.file_type().is_ok_and(|t| t.is_file());
            if is_file && name.to_str().is_some_and(|n| numbered(n, prefixes, ext)) {
                let path = e.path();
                std::fs::remove_file(&path).map_err(|e| out_err(&path, e))?;
                removed += 1;
            }
        }
        // only if nothing else is in it
        let _ = std::fs::remove_dir(&d);
    }
    Ok(removed)
}

/// What a finished (or interrupted) run produced. Its frames are in `metrics.csv`; the
/// run holds no list of them, so its memory does not grow with its length.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// The summary also written to `summary.json`.
    pub summary: Summary,
    /// Files of an earlier run in the output directory that were removed first
    /// ([`clear_earlier_run`]).
    pub removed_earlier: usize,
}

/// Frame images and fields.
struct FrameOutput {
    /// Where the PNGs go (`None`: no images, fields only).
    frames_dir: Option<PathBuf>,
    fields_dir: Option<PathBuf>,
    gif: Option<GifWriter>,
    gif_path: PathBuf,
    colour_max: f32,
}

impl FrameOutput {
    /// Writes frame `frame` (state `st`): its PNG and GIF frame and its fields, as asked.
    fn write(
        &mut self,
        st: &State,
        frame: u64,
        label: &str,
        draw_particles: bool,
    ) -> Result<(), RunError> {
        if let Some(dir) = self.frames_dir.clone() {
            self.write_image(st, &dir, frame, label, draw_particles)?;
        }
        if let Some(dir) = &self.fields_dir {
            write_fields(st, dir, frame)?;
        }
        Ok(())
    }

    /// Frame `frame`'s PNG in `dir` and its GIF frame.
    fn write_image(
        &mut self,
        st: &State,
        dir: &Path,
        frame: u64,
        label: &str,
        draw_particles: bool,
    ) -> Result<(), RunError> {
        let g = st.grid;
        let speed = Simulation::speed_field(st);
        let particles =
            draw_particles.then_some((st.particles.x.as_slice(), st.particles.y.as_slice()));
        let view = FrameView {
            nx: g.nx,
            ny: g.ny,
            dx: g.dx,
            phi: &st.phi.data,
            speed: &speed.data,
            solid: &st.solid.data,
            particles,
            max_speed_for_colour: self.colour_max,
            label: Some(label),
        };
        let img = render::try_render_frame(&view, &RenderOptions::default())
            .map_err(|e| out_err(dir, e))?;
        let path = dir.join(format!("frame_{frame:05}.png"));
        render::save_png(&img, &path).map_err(|e| out_err(&path, e.cause()))?;
        if let Some(gif) = &mut self.gif {
            gif.add_frame(&img)
                .map_err(|e| out_err(&self.gif_path, e.cause()))?;
        }
        Ok(())
    }
}

/// Frame `frame`'s `phi`, `u`, `v`, `p` and particles as `.npy` in `dir`.
fn write_fields(st: &State, dir: &Path, frame: u64) -> Result<(), RunError> {
    let g = st.grid;
    let npy = |name: &str, data: &[f32], rows: usize, cols: usize| -> Result<(), RunError> {
        let p = dir.join(format!("{name}_{frame:05}.npy"));
        render::write_npy_f32_2d(&p, data, rows, cols).map_err(|e| out_err(&p, e.cause()))
    };
    npy("phi", &st.phi.data, g.ny, g.nx)?;
    npy("u", &st.vel.u.data, g.ny, g.nx + 1)?;
    npy("v", &st.vel.v.data, g.ny + 1, g.nx)?;
    npy("p", &st.pressure.data, g.ny, g.nx)?;
    let pa = &st.particles;
    let cols = if pa.has_velocity() { 4 } else { 2 };
    let mut rows = Vec::with_capacity(pa.len() * cols);
    for k in 0..pa.len() {
        rows.push(pa.x[k]);
        rows.push(pa.y[k]);
        if cols == 4 {
            rows.push(pa.vx[k]);
            rows.push(pa.vy[k]);
        }
    }
    npy("particles", &rows, pa.len(), cols)
}

/// One frame for the [`FrameWriter`]: the state (a host copy) and what to call it.
struct FrameJob {
    state: State,
    frame: u64,
    label: String,
}

/// [`FrameOutput`] on a thread of its own, so that drawing, PNG and GIF encoding (about 40 %
/// of the default run's wall time when they shared the simulation's thread) overlap the
/// next frames' steps. Frames queue in a channel of [`FRAME_QUEUE`] slots (the simulation
/// waits when the writer is that far behind). A write error stops the writer; the run
/// learns of it at its next frame and ends with that error.
struct FrameWriter {
    tx: Option<SyncSender<FrameJob>>,
    handle: Option<std::thread::JoinHandle<Result<(), RunError>>>,
    /// The run's output directory (named by the writer's own errors).
    out_dir: PathBuf,
}

/// Frames that may wait for the [`FrameWriter`].
const FRAME_QUEUE: usize = 2;

impl FrameWriter {
    fn start(mut out: FrameOutput, out_dir: &Path, draw_particles: bool) -> Result<Self, RunError> {
        let out_dir = out_dir.to_path_buf();
        let (tx, rx) = sync_channel::<FrameJob>(FRAME_QUEUE);
        let handle = std::thread::Builder::new()
            .name("wavetank-frames".into())
            .spawn(move || {
                for job in rx {
                    out.write(&job.state, job.frame, &job.label, draw_particles)?;
                }
                if let Some(gif) = out.gif.take() {
                    gif.finish()
                        .map_err(|e| out_err(&out.gif_path, e.cause()))?;
                }
                Ok(())
            })
            .map_err(|e| out_err(&out_dir, format!("cannot start the frame writer: {e}")))?;
        Ok(Self {
            tx: Some(tx),
            handle: Some(handle),
            out_dir,
        })
    }

    /// Queues a frame; `Err` when the writer has stopped on an error (that error).
    fn send(&mut self, job: FrameJob) -> Result<(), RunError> {
        let sent = match &self.tx {
            Some(tx) => tx.send(job).is_ok(),
            None => false,
        };
        if sent {
            Ok(())
        } else {
            self.finish()
        }
    }

    /// Waits for every queued frame and the GIF's trailer; the writer's error, if any.
    fn finish(&mut self) -> Result<(), RunError> {
        drop(self.tx.take());
        match self.handle.take().map(|h| h.join()) {
            None | Some(Ok(Ok(()))) => Ok(()),
            Some(Ok(Err(e))) => Err(e),
            Some(Err(_)) => Err(out_err(&self.out_dir, "the frame writer panicked")),
        }
    }
}

impl Drop for FrameWriter {
    /// A run that ends early on an error still gets the frames it queued and a GIF trailer.
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// Runs `opts.frames` frames of `sim`, writing into `opts.out_dir`. Stops early (and still
/// writes everything, with `interrupted = true`) when `interrupt` becomes true.
pub fn run(
    sim: &mut Simulation,
    opts: &RunOptions,
    interrupt: &AtomicBool,
) -> Result<RunReport, RunError> {
    let start = Instant::now();
    prepare_out_dir(&opts.out_dir)?;
    let removed_earlier = clear_earlier_run(&opts.out_dir)?;
    let csv_path = opts.out_dir.join("metrics.csv");
    let mut csv = CsvWriter::create(&csv_path).map_err(|e| out_err(&csv_path, e))?;
    let mut files = vec!["metrics.csv".to_string(), "summary.json".to_string()];
    let frame_output = if opts.frames_every > 0 && (opts.images || opts.save_fields) {
        // the folder `name` if `wanted` (created, and listed in the summary's files)
        let mut subdir = |wanted: bool, name: &str| -> Result<Option<PathBuf>, RunError> {
            if !wanted {
                return Ok(None);
            }
            let d = opts.out_dir.join(name);
            std::fs::create_dir_all(&d).map_err(|e| out_err(&d, e))?;
            files.push(format!("{name}/"));
            Ok(Some(d))
        };
        let frames_dir = subdir(opts.images, "frames")?;
        let fields_dir = subdir(opts.save_fields, "fields")?;
        let gif_path = opts.out_dir.join("run.gif");
        let delay = (sim.config().frame_dt * opts.frames_every as f64 * 1000.0)
            .round()
            .max(20.0) as u32;
        let gif = if opts.images {
            files.push("run.gif".into());
            Some(
                GifWriter::create(&gif_path, delay, 512)
                    .map_err(|e| out_err(&gif_path, e.cause()))?,
            )
        } else {
            None
        };
        // colour scale: the speed a fall through the box would reach
        let a = sim.scene().physics.gravity;
        let h = sim.grid().height() as f64;
        let colour_max = (2.0 * (a[0].hypot(a[1])) * h).sqrt().max(0.5) as f32;
        Some(FrameOutput {
            frames_dir,
            fields_dir,
            gif,
            gif_path,
            colour_max,
        })
    } else {
        None
    };
    let label = |sim: &Simulation| format!("t = {:.2} s  {}", sim.time(), sim.config().method);
    let cfg = sim.config().clone();
    let mut summary = Summary {
        scene: sim.scene().name.clone(),
        scene_toml: sim.scene().to_toml_string(),
        method: cfg.method.to_string(),
        flip_ratio: cfg.flip_ratio as f64,
        backend: sim.backend_name(),
        threads: cfg.threads,
        grid: [sim.grid().nx, sim.grid().ny],
        dx: sim.grid().dx as f64,
        dt: cfg.frame_dt,
        cfl: cfg.cfl,
        max_substeps: cfg.max_substeps,
        substep_plan: sim.substep_plan().to_string(),
        pressure_tolerance: cfg.pressure.tolerance,
        pressure_solver: cfg.pressure.solver.to_string(),
        seed: cfg.seed,
        nearest_bound: cfg.level_set_params().nearest_bound,
        fixes: crate::metrics::FixesSummary {
            separation: cfg.fixes.separation,
            reseed: cfg.fixes.reseed,
            volume_control: cfg.fixes.volume_control,
            volume_steps: cfg.fixes.volume_steps,
            density_correction: cfg.pressure.density_correction,
            redo_fast_frames: cfg.fixes.redo_fast_frames,
        },
        ..Default::default()
    };
    let mut timings = TimingLog::new();
    let mut f0 = sim.measure_now();
    if !opts.timings {
        f0.stages = Default::default();
    }
    csv.write(&f0, 0.0).map_err(|e| out_err(&csv_path, e))?;
    summary.add(&f0);
    let frame_job = |sim: &Simulation| FrameJob {
        state: sim.state(),
        frame: sim.frame(),
        label: label(sim),
    };
    let mut images = frame_output
        .map(|out| FrameWriter::start(out, &opts.out_dir, opts.draw_particles))
        .transpose()?;
    if let Some(w) = &mut images {
        w.send(frame_job(sim))?;
    }
    let bar = progress_bar(opts);
    let mut interrupted = false;
    let mut fault = None;
    // an output that cannot be written stops the run; what can still be written (the
    // queued images, the GIF's trailer, summary.json) is, and the error is returned last
    let mut output_error: Option<RunError> = None;
    for k in 1..=opts.frames {
        if interrupt.load(Ordering::SeqCst) {
            interrupted = true;
            // the state the run stops at gets its image (and fields) too, if the frame
            // schedule skipped it, so the images and the GIF end where the run did
            let done = k - 1;
            if let Some(w) = &mut images {
                if done > 0 && done % opts.frames_every != 0 {
                    output_error = w.send(frame_job(sim)).err();
                }
            }
            break;
        }
        let f = sim.step_frame();
        if let Some(msg) = sim.fault() {
            summary.stopped_by = Some(format!("device_fault: {msg}"));
            fault = Some(RunError::Backend {
                backend: sim.backend_name(),
                frame: k - 1,
                msg,
            });
            break;
        }
        let row = if opts.timings {
            csv.write(&f, start.elapsed().as_secs_f64() * 1e3)
        } else {
            let mut z = f.clone();
            z.step_ms = 0.0;
            z.stages = Default::default();
            csv.write(&z, 0.0)
        };
        if let Err(e) = row {
            output_error = Some(out_err(&csv_path, e));
            break;
        }
        summary.add(&f);
        timings.add(&f);
        if let Some(w) = &mut images {
            if k % opts.frames_every == 0 || k == opts.frames {
                if let Err(e) = w.send(frame_job(sim)) {
                    output_error = Some(e);
                    break;
                }
            }
        }
        report_progress(&bar, opts, k, &f);
        let broken = f.failures.contains(&crate::failure::names::NON_FINITE);
        if broken {
            // nothing after a NaN means anything: stop, keep everything written so far
            summary.stopped_by = Some(crate::failure::names::NON_FINITE.to_string());
            if let Some(b) = &bar {
                b.suspend(|| {
                    eprintln!("error: frame {k}: non-finite values in the state; the run stops here (all output so far is kept)")
                });
            } else {
                eprintln!("error: frame {k}: non-finite values in the state; the run stops here (all output so far is kept)");
            }
            break;
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    if let Some(mut w) = images.take() {
        let finished = w.finish();
        if output_error.is_none() {
            output_error = finished.err();
        }
    }
    if let Some(e) = &output_error {
        summary.stopped_by = Some(format!("output_error: {e}"));
    }
    summary.interrupted = interrupted;
    summary.wall_time_s = start.elapsed().as_secs_f64();
    summary.set_timings(&timings);
    summary.failures = sim.failures().to_vec();
    summary.files = files;
    let sum_path = opts.out_dir.join("summary.json");
    let written = summary.write(&sum_path).map_err(|e| out_err(&sum_path, e));
    if let Some(e) = output_error {
        let mut kept = vec!["metrics.csv"];
        if written.is_ok() {
            kept.push("summary.json (stopped_by)");
        }
        if opts.frames_every > 0 && opts.images {
            kept.push("the frame images and run.gif");
        }
        if opts.frames_every > 0 && opts.save_fields {
            kept.push("the fields");
        }
        eprintln!(
            "note: the run stopped after frame {} on the error below; {} hold the frames done",
            summary.steps,
            kept.join(", ")
        );
        return Err(e);
    }
    written?;
    if let Some(e) = fault {
        return Err(e);
    }
    Ok(RunReport {
        summary,
        removed_earlier,
    })
}

fn progress_bar(opts: &RunOptions) -> Option<indicatif::ProgressBar> {
    terminal_bar(opts.progress, opts.frames, "{pos}/{len} frames")
}

/// A progress bar on stderr of `len` steps, counted as `count` (an indicatif template
/// piece such as `{pos}/{len} frames` or `{percent:>3}%`), followed by a message and the
/// ETA; `None` when `wanted` is false or stderr is not a terminal (the commands then
/// print plain progress lines).
pub fn terminal_bar(wanted: bool, len: u64, count: &str) -> Option<indicatif::ProgressBar> {
    if !wanted || !std::io::stderr().is_terminal() {
        return None;
    }
    let b = indicatif::ProgressBar::new(len);
    b.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{bar:40}} {count}  {{msg}}  eta {{eta}}"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    Some(b)
}

fn report_progress(
    bar: &Option<indicatif::ProgressBar>,
    opts: &RunOptions,
    k: u64,
    f: &FrameMetrics,
) {
    let msg = format!(
        "t = {:.2} s  volume {:+.2} %  {:.1} ms/frame  {}",
        f.time,
        f.volume_change_pct,
        f.step_ms,
        count(f.substeps as u64, "substep")
    );
    match bar {
        Some(b) => {
            b.set_position(k);
            b.set_message(msg);
        }
        None if opts.progress => {
            let every = (opts.frames / 10).max(1);
            if k.is_multiple_of(every) || k == opts.frames {
                eprintln!("frame {k}/{}: {msg}", opts.frames);
            }
        }
        None => {}
    }
}

/// `n` and the noun, plural unless `n` is 1 ("1 frame", "3 frames"), for the lines the
/// commands print.
pub fn count(n: u64, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}
