//! The interactive window: a winit 0.30 [`ApplicationHandler`] with a wgpu surface, the
//! simulation stepped live and drawn by [`super::render::ViewRenderer`], and an egui side
//! panel (settings, layers, legend, readouts, a live plot of volume and energy).
//!
//! * One wgpu device draws and, on the GPU backend, also simulates: the renderer then
//!   binds the backend's own buffers ([`Simulation::view_buffers`]), with no host copy.
//!   On the CPU backend the state is uploaded once per drawn frame.
//! * Left-drag pushes the liquid under the cursor along the drag ([`Simulation::push`]);
//!   right-drag tilts gravity towards the drag ([`Simulation::set_gravity`]).
//! * Keys: space pause, `s` step, `r` reset, `1`–`4` method, `f` screenshot, `q`/Esc quit.
//! * The simulation steps on the event-loop thread between redraws, so closing the window
//!   mid-step finishes that step and then exits cleanly.

use super::render::{pressure_colour, read_texture, speed_colour, Source, ViewRenderer, ViewStyle};
use crate::cpu::pressure::PressureSolver;
use crate::gpu::{context, AdapterChoice, GpuBackend, GpuContext, GpuSolver};
use crate::sim::{FrameMetrics, SimConfig, Simulation, STAGES};
use crate::{Method, Scene};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;
use winit::application::ApplicationHandler;
use winit::event::{ElementState, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

/// Where the simulation runs in the view.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewBackend {
    /// On the drawing adapter when it is a hardware GPU, else on the CPU.
    Auto,
    /// The CPU reference backend (the state is uploaded for drawing each frame).
    Cpu,
    /// The GPU backend on the drawing device (drawn from its buffers directly).
    Gpu,
}

/// What `wavetank view` was asked for.
#[derive(Clone, Debug)]
pub struct ViewOptions {
    /// The scene argument as given (a built-in name or a file), for the scene picker.
    pub scene_arg: String,
    /// The resolved scene (with command-line overrides).
    pub scene: Scene,
    /// The resolved settings.
    pub cfg: SimConfig,
    /// Backend choice.
    pub backend: ViewBackend,
    /// Adapter for drawing (and the GPU backend): `hardware`, `lavapipe` or a name filter;
    /// `None`: a hardware adapter if there is one, else any.
    pub adapter: Option<String>,
    /// Pressure solver (`miccg` on the CPU only; `mgpcg`, `jpcg`, `jacobi:N` on both).
    pub pressure: Option<String>,
    /// Quit after this many drawn frames.
    pub frames: Option<u64>,
    /// Save the window's contents here at the end.
    pub screenshot: Option<PathBuf>,
    /// Wait for vertical sync when presenting (off: draw as fast as possible).
    pub vsync: bool,
    /// Initial window size (logical pixels).
    pub window: [u32; 2],
}

/// What a view session did, for the command's summary line.
#[derive(Clone, Debug, Default)]
pub struct ViewReport {
    /// Frames drawn.
    pub frames: u64,
    /// Wall time from the first to the last drawn frame (s).
    pub seconds: f64,
    /// Drawn frames per second.
    pub fps: f64,
    /// Mean simulation time per drawn frame (ms).
    pub sim_ms: f64,
    /// Mean drawing time per drawn frame (ms), including the CPU backend's upload.
    pub draw_ms: f64,
    /// Backend name of the last simulation.
    pub backend: String,
    /// The drawing adapter.
    pub adapter: String,
    /// Grid of the last simulation.
    pub grid: [usize; 2],
    /// Where screenshots were written.
    pub screenshots: Vec<PathBuf>,
}

/// Why the view could not run.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// No window system to open a window on.
    #[error("cannot open a window: {0}. `wavetank view` needs a display (X11 or Wayland); use `wavetank run` to simulate headless, or run under `xvfb-run`")]
    NoDisplay(String),
    /// No usable adapter / surface / device.
    #[error("{0}")]
    Gpu(String),
    /// The simulation could not start or failed.
    #[error("{0}")]
    Sim(String),
    /// Writing a screenshot failed.
    #[error("{0}")]
    Io(String),
}

/// Opens the window and runs until it is closed (or `--frames` are drawn).
pub fn run(opts: ViewOptions) -> Result<ViewReport, AppError> {
    #[cfg(all(unix, not(target_os = "macos"), not(target_os = "android")))]
    {
        let set = |k: &str| std::env::var_os(k).is_some_and(|v| !v.is_empty());
        if !set("DISPLAY") && !set("WAYLAND_DISPLAY") {
            return Err(AppError::NoDisplay(
                "neither DISPLAY nor WAYLAND_DISPLAY is set".into(),
            ));
        }
    }
    let event_loop = std::panic::catch_unwind(EventLoop::new)
        .map_err(|_| AppError::NoDisplay("the window system could not be initialised".into()))?
        .map_err(|e| AppError::NoDisplay(e.to_string()))?;
    event_loop.set_control_flow(ControlFlow::Poll);
    let mut app = App::new(opts);
    event_loop
        .run_app(&mut app)
        .map_err(|e| AppError::NoDisplay(e.to_string()))?;
    if let Some(e) = app.error.take() {
        return Err(e);
    }
    Ok(app.report())
}

/// The panel's settings; method, solver, grid and scene take effect at the next reset.
#[derive(Clone, Debug)]
struct Settings {
    scene: String,
    method: Method,
    pressure: String,
    grid: usize,
    flip_ratio: f32,
    cfl: f64,
    max_substeps: u32,
    gravity: [f64; 2],
    /// Simulation frames per drawn frame.
    speed: u32,
    paused: bool,
    style: ViewStyle,
    auto_range: bool,
}

/// Everything on the device.
struct Gfx {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    adapter: wgpu::Adapter,
    adapter_name: String,
    software: bool,
    timestamps: bool,
    device: wgpu::Device,
    queue: wgpu::Queue,
    view: ViewRenderer,
    egui_state: egui_winit::State,
    egui: egui_wgpu::Renderer,
}

/// Requests from the panel or the keyboard, applied between frames.
#[derive(Clone, Debug, PartialEq)]
enum Action {
    Reset,
    Step,
    Screenshot(Option<PathBuf>),
    Quit,
}

struct App {
    opts: ViewOptions,
    settings: Settings,
    gfx: Option<Gfx>,
    sim: Option<Simulation>,
    /// Whether the simulation runs on the drawing device.
    sim_on_gpu: bool,
    adapter_name: String,
    last: FrameMetrics,
    history: Vec<[f64; 3]>,
    actions: Vec<Action>,
    error: Option<AppError>,
    note: Option<String>,
    minimised: bool,
    // drag state
    tilt_from: Option<egui::Pos2>,
    tilt_to: Option<egui::Pos2>,
    // timing
    frames: u64,
    first_frame: Option<Instant>,
    last_frame: Option<Instant>,
    sim_ms_total: f64,
    draw_ms_total: f64,
    fps: f64,
    screenshots: Vec<PathBuf>,
}

fn gravity_magnitude(g: [f64; 2]) -> f64 {
    (g[0] * g[0] + g[1] * g[1]).sqrt()
}

impl App {
    fn new(opts: ViewOptions) -> App {
        let s = &opts.scene;
        let settings = Settings {
            scene: opts.scene_arg.clone(),
            method: opts.cfg.method,
            pressure: opts.pressure.clone().unwrap_or_default(),
            grid: s.domain.cells_x,
            flip_ratio: opts.cfg.flip_ratio,
            cfl: opts.cfg.cfl,
            max_substeps: opts.cfg.max_substeps,
            gravity: s.physics.gravity,
            speed: 1,
            paused: false,
            style: ViewStyle::default(),
            auto_range: true,
        };
        App {
            opts,
            settings,
            gfx: None,
            sim: None,
            sim_on_gpu: false,
            adapter_name: String::new(),
            last: FrameMetrics::default(),
            history: vec![],
            actions: vec![],
            error: None,
            note: None,
            minimised: false,
            tilt_from: None,
            tilt_to: None,
            frames: 0,
            first_frame: None,
            last_frame: None,
            sim_ms_total: 0.0,
            draw_ms_total: 0.0,
            fps: 0.0,
            screenshots: vec![],
        }
    }

    fn report(&self) -> ViewReport {
        let seconds = match (self.first_frame, self.last_frame) {
            (Some(a), Some(b)) => (b - a).as_secs_f64(),
            _ => 0.0,
        };
        let n = self.frames.max(1) as f64;
        ViewReport {
            frames: self.frames,
            seconds,
            fps: if seconds > 0.0 && self.frames > 1 {
                (self.frames - 1) as f64 / seconds
            } else {
                0.0
            },
            sim_ms: self.sim_ms_total / n,
            draw_ms: self.draw_ms_total / n,
            backend: self
                .sim
                .as_ref()
                .map(|s| s.backend_name())
                .unwrap_or_default(),
            adapter: self.adapter_name.clone(),
            grid: self
                .sim
                .as_ref()
                .map(|s| [s.grid().nx, s.grid().ny])
                .unwrap_or_default(),
            screenshots: self.screenshots.clone(),
        }
    }

    /// Window, surface, adapter, device, egui.
    fn init_gfx(&mut self, event_loop: &ActiveEventLoop) -> Result<Gfx, AppError> {
        let title = format!("wavetank view: {}", self.opts.scene.name);
        let attrs = Window::default_attributes()
            .with_title(title)
            .with_inner_size(winit::dpi::LogicalSize::new(
                self.opts.window[0].max(200),
                self.opts.window[1].max(150),
            ));
        let window = Arc::new(
            event_loop
                .create_window(attrs)
                .map_err(|e| AppError::NoDisplay(e.to_string()))?,
        );
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let surface = instance
            .create_surface(window.clone())
            .map_err(|e| AppError::Gpu(format!("cannot create a wgpu surface: {e}")))?;
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        let choice = self
            .opts
            .adapter
            .as_deref()
            .map(AdapterChoice::parse)
            .or_else(|| {
                std::env::var(context::ADAPTER_ENV)
                    .ok()
                    .map(|s| AdapterChoice::parse(&s))
            });
        let fits = |a: &wgpu::Adapter| {
            let info = a.get_info();
            a.is_surface_supported(&surface)
                && match &choice {
                    None => true,
                    Some(AdapterChoice::Hardware) => {
                        !context::is_software(&info) && info.device_type != wgpu::DeviceType::Other
                    }
                    Some(AdapterChoice::Software) => context::is_software(&info),
                    Some(AdapterChoice::Named(n)) => info.name.to_ascii_lowercase().contains(n),
                }
        };
        let rank = |a: &wgpu::Adapter| {
            let i = a.get_info();
            let t = match i.device_type {
                wgpu::DeviceType::DiscreteGpu => 0,
                wgpu::DeviceType::IntegratedGpu => 1,
                wgpu::DeviceType::VirtualGpu => 2,
                _ => 3,
            };
            (t, i.backend == wgpu::Backend::Gl)
        };
        let mut candidates: Vec<&wgpu::Adapter> = adapters.iter().filter(|a| fits(a)).collect();
        candidates.sort_by_key(|a| rank(a));
        let Some(adapter) = candidates.first().map(|a| (*a).clone()) else {
            let found: Vec<String> = adapters
                .iter()
                .map(|a| {
                    let i = a.get_info();
                    format!("{} ({:?})", i.name, i.backend)
                })
                .collect();
            return Err(AppError::Gpu(format!(
                "no wgpu adapter{} can draw to this window (found: {}); for software drawing install mesa-vulkan-drivers (lavapipe)",
                match &choice {
                    Some(c) => format!(" matching {c:?}"),
                    None => String::new(),
                },
                if found.is_empty() { "none".into() } else { found.join("; ") }
            )));
        };
        let info = adapter.get_info();
        let software = context::is_software(&info);
        let timestamps = adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("wavetank view"),
            required_features: if timestamps {
                wgpu::Features::TIMESTAMP_QUERY
            } else {
                wgpu::Features::empty()
            },
            required_limits: wgpu::Limits::default(),
            ..Default::default()
        }))
        .map_err(|e| AppError::Gpu(format!("cannot open {}: {e}", info.name)))?;
        // report, do not panic (the GPU backend installs its own recorder over this one)
        device.on_uncaptured_error(Arc::new(|e: wgpu::Error| {
            eprintln!("wavetank view: wgpu error: {e}");
        }));
        let caps = surface.get_capabilities(&adapter);
        use wgpu::TextureFormat as F;
        let format = [
            F::Bgra8Unorm,
            F::Rgba8Unorm,
            F::Bgra8UnormSrgb,
            F::Rgba8UnormSrgb,
        ]
        .into_iter()
        .find(|f| caps.formats.contains(f))
        .ok_or_else(|| {
            AppError::Gpu(format!(
                "the window offers no 8-bit RGBA/BGRA format (offers {:?})",
                caps.formats
            ))
        })?;
        let size = window.inner_size();
        let config = wgpu::SurfaceConfiguration {
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            format,
            color_space: wgpu::SurfaceColorSpace::Auto,
            width: size.width.max(1),
            height: size.height.max(1),
            present_mode: if self.opts.vsync {
                wgpu::PresentMode::AutoVsync
            } else {
                wgpu::PresentMode::AutoNoVsync
            },
            desired_maximum_frame_latency: 2,
            alpha_mode: caps
                .alpha_modes
                .first()
                .copied()
                .unwrap_or(wgpu::CompositeAlphaMode::Auto),
            view_formats: vec![],
        };
        surface.configure(&device, &config);
        let ctx = egui::Context::default();
        load_fonts(&ctx);
        let egui_state = egui_winit::State::new(
            ctx,
            egui::ViewportId::ROOT,
            &*window,
            Some(window.scale_factor() as f32),
            None,
            Some(device.limits().max_texture_dimension_2d as usize),
        );
        let egui = egui_wgpu::Renderer::new(&device, format, egui_wgpu::RendererOptions::default());
        let view = ViewRenderer::new(&device, format);
        Ok(Gfx {
            window,
            surface,
            config,
            adapter,
            adapter_name: format!("{} ({:?})", info.name, info.backend),
            software,
            timestamps,
            device,
            queue,
            view,
            egui_state,
            egui,
        })
    }

    /// The scene and settings the panel asks for.
    fn build_scene(&self) -> Result<(Scene, SimConfig), String> {
        let s = &self.settings;
        let mut scene = if s.scene == self.opts.scene_arg {
            self.opts.scene.clone()
        } else {
            Scene::load(&s.scene).map_err(|e| e.to_string())?
        };
        if scene.domain.cells_x != s.grid {
            scene = scene.with_cells_x(s.grid).map_err(|e| e.to_string())?;
        }
        scene.method.name = s.method;
        scene.method.flip_ratio = s.flip_ratio as f64;
        scene.time.cfl = s.cfl;
        scene.time.max_substeps = s.max_substeps;
        let mut cfg = SimConfig::from_scene(&scene);
        cfg.threads = self.opts.cfg.threads;
        cfg.seed = self.opts.cfg.seed;
        cfg.pressure.tolerance = self.opts.cfg.pressure.tolerance;
        cfg.pressure.density_correction = self.opts.cfg.pressure.density_correction;
        Ok((scene, cfg))
    }

    /// (Re)starts the simulation from the settings; on failure keeps the old one and shows
    /// the reason in the panel (or, for the first start, ends the view with it).
    fn reset(&mut self) {
        let Some(gfx) = self.gfx.as_ref() else {
            return;
        };
        let built = self.build_scene().and_then(|(scene, cfg)| {
            let on_gpu = match self.opts.backend {
                ViewBackend::Cpu => false,
                ViewBackend::Gpu => true,
                ViewBackend::Auto => !gfx.software,
            };
            let solver = self.settings.pressure.as_str();
            let sim = if on_gpu {
                let solver = match solver {
                    "" => GpuSolver::Mgpcg,
                    "miccg" => {
                        return Err(
                            "miccg is CPU-only; the GPU backend offers mgpcg, jpcg, jacobi:N"
                                .to_string(),
                        )
                    }
                    p => p.parse::<GpuSolver>()?,
                };
                let st = crate::sim::initial_state(&scene, cfg.method, cfg.seed);
                let ctx = GpuContext::from_device(
                    &gfx.adapter,
                    gfx.device.clone(),
                    gfx.queue.clone(),
                    gfx.timestamps,
                );
                let mut be = GpuBackend::with_context(ctx, &st).map_err(|e| e.to_string())?;
                be.set_solver(solver);
                Simulation::from_state_on(&scene, cfg, st, Some(Box::new(be)))
                    .map_err(|e| e.to_string())?
            } else {
                let mut cfg = cfg;
                if !solver.is_empty() {
                    cfg.pressure.solver = solver.parse::<PressureSolver>()?;
                }
                Simulation::new(&scene, cfg).map_err(|e| e.to_string())?
            };
            Ok((sim, on_gpu))
        });
        match built {
            Ok((mut sim, on_gpu)) => {
                self.last = sim.measure_now();
                self.settings.gravity = sim.scene().physics.gravity;
                let g = sim.grid();
                let rho = sim.scene().physics.density as f32;
                let gm = gravity_magnitude(self.settings.gravity).max(1.0) as f32;
                self.settings.style.pressure_max = rho * gm * g.height();
                self.settings.style.speed_max = (2.0 * gm * g.height()).sqrt().max(0.5) * 0.5;
                self.history.clear();
                self.push_history();
                self.sim = Some(sim);
                self.sim_on_gpu = on_gpu;
                self.note = None;
            }
            Err(e) => {
                if self.sim.is_none() {
                    self.error = Some(AppError::Sim(e));
                } else {
                    self.note = Some(format!("reset failed: {e}"));
                }
            }
        }
    }

    fn push_history(&mut self) {
        let m = &self.last;
        self.history.push([
            m.time,
            m.volume_change_pct,
            m.m.kinetic_energy + m.m.potential_energy,
        ]);
        if self.history.len() > 4000 {
            self.history.drain(..self.history.len() - 4000);
        }
    }

    fn step_once(&mut self) {
        let Some(sim) = self.sim.as_mut() else {
            return;
        };
        if sim.fault().is_some() {
            return;
        }
        self.last = sim.step_frame();
        if let Some(f) = sim.fault() {
            self.settings.paused = true;
            self.note = Some(format!("the simulation stopped: {f}"));
        }
        self.push_history();
    }

    fn on_key(&mut self, key: &Key) {
        match key {
            Key::Named(NamedKey::Space) => self.settings.paused = !self.settings.paused,
            Key::Named(NamedKey::Escape) => self.actions.push(Action::Quit),
            Key::Character(c) => match c.as_str() {
                "s" | "S" => self.actions.push(Action::Step),
                "r" | "R" => self.actions.push(Action::Reset),
                "f" | "F" => self.actions.push(Action::Screenshot(None)),
                "q" | "Q" => self.actions.push(Action::Quit),
                "1" | "2" | "3" | "4" => {
                    self.settings.method = match c.as_str() {
                        "1" => Method::Sl,
                        "2" => Method::Pic,
                        "3" => Method::Flip,
                        _ => Method::Apic,
                    };
                    self.actions.push(Action::Reset);
                }
                _ => {}
            },
            _ => {}
        }
    }

    /// The domain's rectangle (points) inside `area`, keeping the box's aspect ratio.
    fn domain_rect(&self, area: egui::Rect) -> egui::Rect {
        let Some(sim) = self.sim.as_ref() else {
            return area;
        };
        let g = sim.grid();
        let aspect = g.width() / g.height();
        let pad = 8.0;
        let a = area.shrink(pad);
        let (w, h) = if a.width() / a.height().max(1.0) > aspect {
            (a.height() * aspect, a.height())
        } else {
            (a.width(), a.width() / aspect)
        };
        egui::Rect::from_center_size(a.center(), egui::vec2(w.max(1.0), h.max(1.0)))
    }

    /// Builds the panel and handles the domain's drags; returns the domain rectangle.
    fn ui(&mut self, ui: &mut egui::Ui) -> egui::Rect {
        egui::Panel::left("controls")
            .resizable(false)
            .exact_size(340.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.panel(ui));
            });
        let mut domain = egui::Rect::NOTHING;
        egui::CentralPanel::default()
            .frame(egui::Frame::NONE)
            .show(ui, |ui| {
                let area = ui.max_rect();
                domain = self.domain_rect(area);
                let resp = ui.allocate_rect(area, egui::Sense::drag());
                self.drags(ui, &resp, domain);
            });
        domain
    }

    fn drags(&mut self, ui: &egui::Ui, resp: &egui::Response, domain: egui::Rect) {
        let Some(sim) = self.sim.as_mut() else {
            return;
        };
        let g = sim.grid();
        let m_per_pt = g.width() / domain.width().max(1.0);
        let to_world = |p: egui::Pos2| {
            [
                (p.x - domain.left()) * m_per_pt,
                (domain.bottom() - p.y) * m_per_pt,
            ]
        };
        if resp.dragged_by(egui::PointerButton::Primary) {
            if let Some(p) = resp.interact_pointer_pos() {
                let d = resp.drag_delta();
                if d.length() > 0.0 {
                    // follow the cursor: the drag's distance over the simulated time of one
                    // drawn frame, capped at 6 m/s
                    let t = sim.config().frame_dt * self.settings.speed.max(1) as f64;
                    let mut v = [d.x * m_per_pt / t as f32, -d.y * m_per_pt / t as f32];
                    let s = (v[0] * v[0] + v[1] * v[1]).sqrt();
                    if s > 6.0 {
                        v = [v[0] * 6.0 / s, v[1] * 6.0 / s];
                    }
                    sim.push(to_world(p), v, 5.0 * g.dx);
                }
            }
        }
        if resp.drag_started_by(egui::PointerButton::Secondary) {
            self.tilt_from = resp.interact_pointer_pos();
        }
        if resp.dragged_by(egui::PointerButton::Secondary) {
            self.tilt_to = resp.interact_pointer_pos();
            if let (Some(a), Some(b)) = (self.tilt_from, self.tilt_to) {
                let d = b - a;
                if d.length() > 8.0 {
                    let gm = gravity_magnitude(self.opts.scene.physics.gravity).max(1.0);
                    let l = d.length() as f64;
                    let grav = [gm * d.x as f64 / l, -gm * d.y as f64 / l];
                    self.settings.gravity = grav;
                    sim.set_gravity(grav);
                }
            }
        } else {
            self.tilt_from = None;
            self.tilt_to = None;
        }
        let painter = ui.painter();
        let stroke = egui::Stroke::new(2.5, egui::Color32::from_rgb(220, 60, 40));
        if let (Some(a), Some(b)) = (self.tilt_from, self.tilt_to) {
            painter.arrow(a, b - a, stroke);
        }
        // the current gravity, always: a small arrow in the domain's top-left corner
        let gv = self.settings.gravity;
        let gl = gravity_magnitude(gv);
        if gl > 0.0 && domain.width() > 60.0 {
            let c = domain.left_top() + egui::vec2(28.0, 28.0);
            let v = egui::vec2((gv[0] / gl) as f32, (-gv[1] / gl) as f32) * 20.0;
            painter.arrow(
                c - v * 0.5,
                v,
                egui::Stroke::new(2.0, egui::Color32::from_rgb(30, 30, 40)),
            );
        }
    }

    fn panel(&mut self, ui: &mut egui::Ui) {
        ui.heading("wavetank");
        if let Some(sim) = self.sim.as_ref() {
            ui.label(format!(
                "{} · {}×{} · {}",
                sim.scene().name,
                sim.grid().nx,
                sim.grid().ny,
                sim.backend_name()
            ));
            ui.label(format!(
                "drawing on {}{}",
                self.adapter_name,
                if self.sim_on_gpu {
                    " (from the backend's buffers)"
                } else {
                    " (state uploaded per frame)"
                }
            ));
        }
        if let Some(n) = &self.note {
            ui.colored_label(egui::Color32::from_rgb(200, 60, 40), n);
        }
        ui.horizontal(|ui| {
            let label = if self.settings.paused { "run" } else { "pause" };
            if ui.button(label).clicked() {
                self.settings.paused = !self.settings.paused;
            }
            if ui.button("step").clicked() {
                self.actions.push(Action::Step);
            }
            if ui.button("reset").clicked() {
                self.actions.push(Action::Reset);
            }
            if ui.button("screenshot").clicked() {
                self.actions.push(Action::Screenshot(None));
            }
        });
        ui.add(egui::Slider::new(&mut self.settings.speed, 1..=8).text("sim frames / drawn frame"));

        ui.separator();
        ui.label("Simulation (method, solver, grid, scene: applied on reset)");
        let mut reset = false;
        egui::ComboBox::from_label("scene")
            .selected_text(self.settings.scene.clone())
            .show_ui(ui, |ui| {
                let mut names: Vec<String> = Scene::builtin_names()
                    .iter()
                    .map(|s| s.to_string())
                    .collect();
                if !names.contains(&self.opts.scene_arg) {
                    names.insert(0, self.opts.scene_arg.clone());
                }
                for n in names {
                    if ui
                        .selectable_value(&mut self.settings.scene, n.clone(), n)
                        .clicked()
                    {
                        if let Ok(s) = Scene::load(&self.settings.scene) {
                            self.settings.grid = s.domain.cells_x;
                        }
                        reset = true;
                    }
                }
            });
        egui::ComboBox::from_label("method")
            .selected_text(self.settings.method.to_string())
            .show_ui(ui, |ui| {
                for m in [Method::Sl, Method::Pic, Method::Flip, Method::Apic] {
                    reset |= ui
                        .selectable_value(&mut self.settings.method, m, m.to_string())
                        .clicked();
                }
            });
        let solvers: &[&str] = if self.sim_on_gpu {
            &["mgpcg", "jpcg", "jacobi:50"]
        } else {
            &["miccg", "mgpcg", "jpcg", "jacobi:50"]
        };
        let shown = if self.settings.pressure.is_empty() {
            solvers[0].to_string()
        } else {
            self.settings.pressure.clone()
        };
        egui::ComboBox::from_label("pressure solver")
            .selected_text(shown)
            .show_ui(ui, |ui| {
                for s in solvers {
                    reset |= ui
                        .selectable_value(&mut self.settings.pressure, s.to_string(), *s)
                        .clicked();
                }
            });
        ui.add(egui::Slider::new(&mut self.settings.grid, 16..=256).text("grid cells (x)"));
        if reset {
            self.actions.push(Action::Reset);
        }
        let mut tune = false;
        ui.add_enabled_ui(self.settings.method == Method::Flip, |ui| {
            tune |= ui
                .add(egui::Slider::new(&mut self.settings.flip_ratio, 0.0..=1.0).text("FLIP ratio"))
                .changed();
        });
        tune |= ui
            .add(egui::Slider::new(&mut self.settings.cfl, 0.25..=5.0).text("CFL"))
            .changed();
        tune |= ui
            .add(egui::Slider::new(&mut self.settings.max_substeps, 1..=32).text("max substeps"))
            .changed();
        let mut gch = false;
        gch |= ui
            .add(egui::Slider::new(&mut self.settings.gravity[0], -20.0..=20.0).text("gravity x"))
            .changed();
        gch |= ui
            .add(egui::Slider::new(&mut self.settings.gravity[1], -20.0..=20.0).text("gravity y"))
            .changed();
        if let Some(sim) = self.sim.as_mut() {
            if tune {
                sim.set_flip_ratio(self.settings.flip_ratio);
                sim.set_substepping(self.settings.cfl, self.settings.max_substeps);
            }
            if gch {
                sim.set_gravity(self.settings.gravity);
            }
        }
        ui.small("left-drag: push the liquid · right-drag: tilt gravity");

        ui.separator();
        ui.label("Layers");
        let l = &mut self.settings.style.layers;
        egui::Grid::new("layers").num_columns(2).show(ui, |ui| {
            ui.checkbox(&mut l.surface, "surface");
            ui.checkbox(&mut l.cells, "liquid cells");
            ui.end_row();
            ui.checkbox(&mut l.particles, "particles");
            ui.checkbox(&mut l.arrows, "velocity arrows");
            ui.end_row();
            ui.checkbox(&mut l.pressure, "pressure colour");
            ui.checkbox(&mut l.contours, "level-set contours");
            ui.end_row();
            ui.checkbox(&mut l.phi, "level-set colour");
            ui.checkbox(&mut l.solids, "solids");
            ui.end_row();
        });
        let st = &mut self.settings.style;
        ui.checkbox(&mut self.settings.auto_range, "auto colour range");
        ui.add_enabled_ui(!self.settings.auto_range, |ui| {
            ui.add(
                egui::Slider::new(&mut st.speed_max, 0.05..=20.0)
                    .logarithmic(true)
                    .text("speed max (m/s)"),
            );
            ui.add(
                egui::Slider::new(&mut st.pressure_max, 1.0..=1e5)
                    .logarithmic(true)
                    .text("|p| max (Pa)"),
            );
        });
        ui.add(egui::Slider::new(&mut st.arrow_stride, 1..=16).text("arrow spacing (cells)"));
        ui.add(egui::Slider::new(&mut st.contour_cells, 0.5..=8.0).text("contour spacing (cells)"));
        legend(ui, &self.settings.style);

        ui.separator();
        self.readouts(ui);
    }

    fn readouts(&self, ui: &mut egui::Ui) {
        let m = &self.last;
        ui.label(format!(
            "frame {} · t = {:.3} s · {:.1} fps",
            m.step, m.time, self.fps
        ));
        egui::Grid::new("readouts")
            .num_columns(2)
            .striped(true)
            .show(ui, |ui| {
                let mut row = |k: &str, v: String| {
                    ui.label(k);
                    ui.monospace(v);
                    ui.end_row();
                };
                row("mean pressure", format!("{:.1} Pa", m.m.mean_pressure));
                row("mean speed", format!("{:.3} m/s", m.m.mean_speed));
                row("max speed", format!("{:.3} m/s", m.m.max_speed));
                row("volume change", format!("{:+.2} %", m.volume_change_pct));
                row(
                    "energy (grid)",
                    format!("{:.3} J/m", m.m.kinetic_energy + m.m.potential_energy),
                );
                row("substeps", format!("{} (CFL {:.2})", m.substeps, m.cfl));
                row("pressure iters", format!("{}", m.pressure_iterations));
                row("particles", format!("{}", m.particles));
                row("step", format!("{:.2} ms", m.step_ms));
            });
        ui.collapsing("ms per stage", |ui| {
            egui::Grid::new("stages").num_columns(2).show(ui, |ui| {
                for (k, name) in STAGES.iter().enumerate() {
                    ui.label(*name);
                    ui.monospace(format!("{:.2}", m.stages.0[k]));
                    ui.end_row();
                }
            });
        });
        plot(ui, &self.history);
    }

    fn apply_actions(&mut self, event_loop: &ActiveEventLoop) {
        for a in std::mem::take(&mut self.actions) {
            match a {
                Action::Reset => self.reset(),
                Action::Step => {
                    self.settings.paused = true;
                    self.step_once();
                }
                Action::Screenshot(_) => self.actions.push(a),
                Action::Quit => event_loop.exit(),
            }
        }
    }

    /// One drawn frame: step, build the UI, draw, present (and screenshots).
    fn redraw(&mut self, event_loop: &ActiveEventLoop) {
        if self.minimised || self.gfx.is_none() {
            return;
        }
        self.apply_actions(event_loop);
        let t0 = Instant::now();
        if !self.settings.paused {
            for _ in 0..self.settings.speed.max(1) {
                self.step_once();
            }
        }
        let t_sim = t0.elapsed().as_secs_f64() * 1e3;
        if self.settings.auto_range {
            let target = (self.last.m.max_speed as f32).max(0.25);
            let s = &mut self.settings.style;
            s.speed_max = if target > s.speed_max {
                target
            } else {
                0.98 * s.speed_max + 0.02 * target
            };
        }
        let t1 = Instant::now();
        let Some(mut gfx) = self.gfx.take() else {
            return;
        };
        let raw = gfx.egui_state.take_egui_input(&gfx.window);
        let ctx = gfx.egui_state.egui_ctx().clone();
        let mut domain = egui::Rect::NOTHING;
        let mut full = ctx.run_ui(raw, |ui| domain = self.ui(ui));
        let mut deltas = std::mem::take(&mut full.textures_delta);
        gfx.egui_state
            .handle_platform_output(&gfx.window, full.platform_output);
        let ppp = full.pixels_per_point;
        let jobs = ctx.tessellate(full.shapes, ppp);
        for (id, set) in &deltas.set {
            for delta in set {
                gfx.egui.update_texture(&gfx.device, &gfx.queue, *id, delta);
            }
        }
        let screen = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [gfx.config.width, gfx.config.height],
            pixels_per_point: ppp,
        };
        let viewport = [
            domain.left() * ppp,
            domain.top() * ppp,
            domain.width() * ppp,
            domain.height() * ppp,
        ];
        // the simulation's fields for the renderer
        let style = self.settings.style;
        let prepared = match self.sim.as_ref() {
            Some(sim) => {
                let src = match sim.view_buffers() {
                    Some(b) if self.sim_on_gpu => Source::Device(b),
                    _ => {
                        gfx.view.upload_state(&gfx.device, &gfx.queue, &sim.state());
                        Source::Host
                    }
                };
                gfx.view
                    .prepare(
                        &gfx.device,
                        &gfx.queue,
                        src,
                        &style,
                        [viewport[2], viewport[3]],
                    )
                    .is_ok()
            }
            None => false,
        };
        let mut enc = gfx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("view frame"),
            });
        let egui_cmds = gfx
            .egui
            .update_buffers(&gfx.device, &gfx.queue, &mut enc, &jobs, &screen);
        let shots: Vec<Option<PathBuf>> = {
            let mut v = vec![];
            self.actions.retain(|a| match a {
                Action::Screenshot(p) => {
                    v.push(p.clone());
                    false
                }
                _ => true,
            });
            v
        };
        let last_frame = self.opts.frames.is_some_and(|n| self.frames + 1 >= n);
        let mut shots = shots;
        if last_frame {
            if let Some(p) = &self.opts.screenshot {
                shots.push(Some(p.clone()));
            }
        }
        match gfx.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(frame)
            | wgpu::CurrentSurfaceTexture::Suboptimal(frame) => {
                let target = frame
                    .texture
                    .create_view(&wgpu::TextureViewDescriptor::default());
                encode(
                    &gfx, &mut enc, &target, prepared, viewport, &style, &jobs, &screen,
                );
                gfx.queue
                    .submit(egui_cmds.into_iter().chain([enc.finish()]));
                gfx.window.pre_present_notify();
                gfx.queue.present(frame);
            }
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                gfx.surface.configure(&gfx.device, &gfx.config);
                gfx.queue
                    .submit(egui_cmds.into_iter().chain([enc.finish()]));
            }
            _ => {
                gfx.queue
                    .submit(egui_cmds.into_iter().chain([enc.finish()]));
            }
        }
        for p in shots {
            let path =
                p.unwrap_or_else(|| PathBuf::from(format!("wavetank-{:05}.png", self.last.step)));
            match screenshot(&gfx, prepared, viewport, &style, &jobs, &screen, &path) {
                Ok(()) => {
                    self.note = Some(format!("saved {}", path.display()));
                    self.screenshots.push(path);
                }
                Err(e) => {
                    if last_frame {
                        self.error = Some(e);
                    } else {
                        self.note = Some(e.to_string());
                    }
                }
            }
        }
        for id in &deltas.free {
            gfx.egui.free_texture(id);
        }
        // handled (epaint insists on being told)
        deltas.clear();
        self.gfx = Some(gfx);
        let now = Instant::now();
        if let Some(prev) = self.last_frame {
            let dt = (now - prev).as_secs_f64();
            if dt > 0.0 {
                self.fps = if self.fps > 0.0 {
                    0.9 * self.fps + 0.1 / dt
                } else {
                    1.0 / dt
                };
            }
        }
        self.first_frame.get_or_insert(now);
        self.last_frame = Some(now);
        self.frames += 1;
        self.sim_ms_total += t_sim;
        self.draw_ms_total += t1.elapsed().as_secs_f64() * 1e3;
        if last_frame {
            event_loop.exit();
        }
    }
}

/// Records the scene (when prepared) and the egui panel into `target`.
#[allow(clippy::too_many_arguments)]
fn encode(
    gfx: &Gfx,
    enc: &mut wgpu::CommandEncoder,
    target: &wgpu::TextureView,
    prepared: bool,
    viewport: [f32; 4],
    style: &ViewStyle,
    jobs: &[egui::ClippedPrimitive],
    screen: &egui_wgpu::ScreenDescriptor,
) {
    {
        let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("view scene"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: target,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color {
                        r: 0.09,
                        g: 0.10,
                        b: 0.12,
                        a: 1.0,
                    }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            ..Default::default()
        });
        let [w, h] = screen.size_in_pixels;
        // clamp the viewport to the target (wgpu rejects one that sticks out)
        let x0 = viewport[0].clamp(0.0, w as f32);
        let y0 = viewport[1].clamp(0.0, h as f32);
        let vp = [
            x0,
            y0,
            viewport[2].min(w as f32 - x0),
            viewport[3].min(h as f32 - y0),
        ];
        if prepared {
            gfx.view.draw(&mut pass, vp, style);
        }
    }
    let mut pass = enc
        .begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("view egui"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: target,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Load,
                    store: wgpu::StoreOp::Store,
                },
            })],
            ..Default::default()
        })
        .forget_lifetime();
    gfx.egui.render(&mut pass, jobs, screen);
}

/// Draws the frame again into an offscreen texture of the window's size and format and
/// saves it as PNG: the window's contents.
fn screenshot(
    gfx: &Gfx,
    prepared: bool,
    viewport: [f32; 4],
    style: &ViewStyle,
    jobs: &[egui::ClippedPrimitive],
    screen: &egui_wgpu::ScreenDescriptor,
    path: &std::path::Path,
) -> Result<(), AppError> {
    let tex = super::render::offscreen_target(
        &gfx.device,
        gfx.config.format,
        gfx.config.width,
        gfx.config.height,
    );
    let target = tex.create_view(&wgpu::TextureViewDescriptor::default());
    let mut enc = gfx
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("screenshot"),
        });
    encode(
        gfx, &mut enc, &target, prepared, viewport, style, jobs, screen,
    );
    gfx.queue.submit([enc.finish()]);
    let mut img =
        read_texture(&gfx.device, &gfx.queue, &tex).map_err(|e| AppError::Io(e.to_string()))?;
    for p in img.pixels_mut() {
        p.0[3] = 255;
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| AppError::Io(format!("cannot create {}: {e}", dir.display())))?;
    }
    img.save(path).map_err(|e| {
        AppError::Io(format!(
            "cannot write the screenshot {}: {e}",
            path.display()
        ))
    })
}

/// System fonts for the panel (egui's bundled fonts need `epaint_default_fonts`, which
/// has no release matching egui 0.38 in the registry): `WAVETANK_FONT` if set, else DejaVu,
/// Liberation or Noto from the usual places. Without any, text draws as boxes.
fn load_fonts(ctx: &egui::Context) {
    let env = std::env::var("WAVETANK_FONT").ok();
    let proportional = env.iter().map(String::as_str).chain([
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
        "/usr/share/fonts/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
        "/usr/share/fonts/truetype/noto/NotoSans-Regular.ttf",
        "/System/Library/Fonts/Supplemental/Arial.ttf",
        "C:\\Windows\\Fonts\\arial.ttf",
    ]);
    let mono = [
        "/usr/share/fonts/truetype/dejavu/DejaVuSansMono.ttf",
        "/usr/share/fonts/TTF/DejaVuSansMono.ttf",
        "/usr/share/fonts/dejavu/DejaVuSansMono.ttf",
        "/usr/share/fonts/truetype/liberation/LiberationMono-Regular.ttf",
        "C:\\Windows\\Fonts\\consola.ttf",
    ];
    fn first<'a>(mut paths: impl Iterator<Item = &'a str>) -> Option<Vec<u8>> {
        paths.find_map(|p| std::fs::read(p).ok())
    }
    let Some(sans) = first(proportional) else {
        eprintln!("wavetank view: no system font found (set WAVETANK_FONT to a .ttf); the panel's text will not be readable");
        return;
    };
    let mut defs = egui::FontDefinitions::default();
    defs.font_data
        .insert("sans".into(), Arc::new(egui::FontData::from_owned(sans)));
    let mono_name = match first(mono.into_iter()) {
        Some(m) => {
            defs.font_data
                .insert("mono".into(), Arc::new(egui::FontData::from_owned(m)));
            "mono"
        }
        None => "sans",
    };
    defs.families
        .entry(egui::FontFamily::Proportional)
        .or_default()
        .insert(0, "sans".into());
    defs.families
        .entry(egui::FontFamily::Monospace)
        .or_default()
        .insert(0, mono_name.into());
    ctx.set_fonts(defs);
}

/// The colour map in use, as a bar with its range.
fn legend(ui: &mut egui::Ui, style: &ViewStyle) {
    let (label, lo, hi) = if style.layers.pressure {
        ("pressure (Pa)", -style.pressure_max, style.pressure_max)
    } else {
        ("speed (m/s)", 0.0, style.speed_max)
    };
    ui.label(label);
    let (rect, _) = ui.allocate_exact_size(egui::vec2(260.0, 14.0), egui::Sense::hover());
    let n = 64;
    let p = ui.painter();
    for k in 0..n {
        let t = (k as f32 + 0.5) / n as f32;
        let c = if style.layers.pressure {
            pressure_colour(2.0 * t - 1.0)
        } else {
            speed_colour(t)
        };
        let x0 = rect.left() + rect.width() * k as f32 / n as f32;
        let x1 = rect.left() + rect.width() * (k + 1) as f32 / n as f32;
        p.rect_filled(
            egui::Rect::from_min_max(
                egui::pos2(x0, rect.top()),
                egui::pos2(x1 + 0.5, rect.bottom()),
            ),
            0.0,
            egui::Color32::from_rgb(c[0], c[1], c[2]),
        );
    }
    ui.horizontal(|ui| {
        ui.monospace(format!("{lo:.3}"));
        ui.add_space(150.0);
        ui.monospace(format!("{hi:.3}"));
    });
}

/// Volume change (%) and grid energy over time, each scaled to its own range.
fn plot(ui: &mut egui::Ui, history: &[[f64; 3]]) {
    ui.label("volume change (blue) and energy (orange)");
    let (rect, _) = ui.allocate_exact_size(egui::vec2(260.0, 90.0), egui::Sense::hover());
    let p = ui.painter();
    p.rect_filled(rect, 2.0, egui::Color32::from_gray(30));
    if history.len() < 2 {
        return;
    }
    let t0 = history[0][0];
    let t1 = history[history.len() - 1][0].max(t0 + 1e-9);
    for (k, colour) in [
        (1usize, egui::Color32::from_rgb(90, 160, 255)),
        (2, egui::Color32::from_rgb(255, 160, 60)),
    ] {
        let (lo, hi) = history
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
                (a.min(h[k]), b.max(h[k]))
            });
        let span = (hi - lo).max(1e-9);
        let pts: Vec<egui::Pos2> = history
            .iter()
            .map(|h| {
                egui::pos2(
                    rect.left() + rect.width() * ((h[0] - t0) / (t1 - t0)) as f32,
                    rect.bottom() - 4.0 - (rect.height() - 8.0) * ((h[k] - lo) / span) as f32,
                )
            })
            .collect();
        p.line(pts, egui::Stroke::new(1.5, colour));
        let text = if k == 1 {
            format!("{lo:+.2} .. {hi:+.2} %")
        } else {
            format!("{lo:.2} .. {hi:.2} J/m")
        };
        p.text(
            rect.left_top() + egui::vec2(4.0, 2.0 + 12.0 * (k - 1) as f32),
            egui::Align2::LEFT_TOP,
            text,
            egui::FontId::monospace(10.0),
            colour,
        );
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.gfx.is_some() {
            return;
        }
        match self.init_gfx(event_loop) {
            Ok(g) => {
                self.adapter_name = g.adapter_name.clone();
                self.gfx = Some(g);
                self.reset();
                if self.error.is_some() {
                    event_loop.exit();
                }
            }
            Err(e) => {
                self.error = Some(e);
                event_loop.exit();
            }
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let consumed = match self.gfx.as_mut() {
            Some(g) => g.egui_state.on_window_event(&g.window, &event).consumed,
            None => false,
        };
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(size) => {
                self.minimised = size.width == 0 || size.height == 0;
                if let Some(g) = self.gfx.as_mut() {
                    if !self.minimised {
                        g.config.width = size.width;
                        g.config.height = size.height;
                        g.surface.configure(&g.device, &g.config);
                        g.window.request_redraw();
                    }
                }
            }
            WindowEvent::RedrawRequested => self.redraw(event_loop),
            WindowEvent::KeyboardInput { event, .. }
                if !consumed && event.state == ElementState::Pressed && !event.repeat =>
            {
                self.on_key(&event.logical_key);
            }
            _ => {}
        }
    }

    fn about_to_wait(&mut self, event_loop: &ActiveEventLoop) {
        if self.minimised {
            event_loop.set_control_flow(ControlFlow::Wait);
            return;
        }
        event_loop.set_control_flow(ControlFlow::Poll);
        if let Some(g) = self.gfx.as_ref() {
            g.window.request_redraw();
        }
    }

    fn exiting(&mut self, _event_loop: &ActiveEventLoop) {
        // finish the device's work before the surface and window go
        if let Some(g) = self.gfx.as_ref() {
            let _ = g.device.poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: Some(std::time::Duration::from_secs(10)),
            });
        }
    }
}
