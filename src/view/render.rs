//! GPU drawing of a simulation state (`shaders/view.wgsl`): the liquid from the level set
//! as a smooth, anti-aliased surface coloured by speed or pressure, with toggleable layers
//! (liquid cells, particles, velocity arrows, pressure, level-set colour and contours,
//! solids).
//!
//! The renderer reads storage buffers in the GPU backend's layout. Its input is either a
//! host [`State`] uploaded with [`ViewRenderer::upload_state`] (CPU backend), or the
//! simulation's own device buffers ([`FieldBuffers`], from [`crate::backend::Backend::view_buffers`]) when the simulation runs
//! on the same device, so nothing goes through the host. It draws into any render pass
//! (a window surface or an offscreen texture: [`render_to_image`]).

use crate::grid::{CellKind, GridSize};
use crate::state::State;
use bytemuck::{Pod, Zeroable};

/// The layers the view can draw; each toggles independently.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layers {
    /// The smooth liquid surface from phi.
    pub surface: bool,
    /// Liquid cells as blocks (cell kinds).
    pub cells: bool,
    /// Particles as small discs.
    pub particles: bool,
    /// Velocity arrows over the liquid.
    pub arrows: bool,
    /// Colour the liquid by pressure instead of speed.
    pub pressure: bool,
    /// Level-set contour lines.
    pub contours: bool,
    /// Solid cells and the box walls.
    pub solids: bool,
    /// Level-set colour (signed distance, diverging map) under everything.
    pub phi: bool,
}

impl Default for Layers {
    fn default() -> Self {
        Layers {
            surface: true,
            cells: false,
            particles: false,
            arrows: false,
            pressure: false,
            contours: false,
            solids: true,
            phi: false,
        }
    }
}

impl Layers {
    fn bits(&self) -> u32 {
        (self.surface as u32)
            | (self.cells as u32) << 1
            | (self.particles as u32) << 2
            | (self.arrows as u32) << 3
            | (self.pressure as u32) << 4
            | (self.contours as u32) << 5
            | (self.solids as u32) << 6
            | (self.phi as u32) << 7
    }
}

/// How to draw: layers and colour-map ranges.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewStyle {
    /// Which layers to draw.
    pub layers: Layers,
    /// Speed at the top of the speed colour map (m/s).
    pub speed_max: f32,
    /// |pressure| at the ends of the diverging pressure map (Pa).
    pub pressure_max: f32,
    /// Spacing of the level-set contours (cells).
    pub contour_cells: f32,
    /// Cells between velocity arrows.
    pub arrow_stride: u32,
    /// Particle disc radius (pixels).
    pub point_px: f32,
}

impl Default for ViewStyle {
    fn default() -> Self {
        ViewStyle {
            layers: Layers::default(),
            speed_max: 2.0,
            pressure_max: 2000.0,
            contour_cells: 2.0,
            arrow_stride: 4,
            point_px: 1.5,
        }
    }
}

/// The uniform of `view.wgsl` (`Params`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct Params {
    nx: u32,
    ny: u32,
    np: u32,
    layers: u32,
    dx: f32,
    speed_max: f32,
    pressure_max: f32,
    contour: f32,
    arrow_stride: u32,
    arrows_x: u32,
    arrow_scale: f32,
    point_px: f32,
    view_px: [f32; 2],
    srgb: u32,
    /// The level set's narrow band (m; `LevelSetParams::distance_cap` cells).
    band: f32,
}

/// Device buffers the renderer reads, in the GPU backend's layout: `phi`, `pressure`
/// (f32, `nx·ny`), `kinds` (u32 codes 0 air, 1 liquid, 2 solid), `u` (`(nx+1)·ny`), `v`
/// (`nx·(ny+1)`), `pos` (`vec2<f32>` per particle).
#[derive(Clone, Copy, Debug)]
pub struct FieldBuffers<'a> {
    /// Grid dimensions.
    pub grid: GridSize,
    /// Particles in `pos`.
    pub particles: usize,
    /// Level set at cell centres.
    pub phi: &'a wgpu::Buffer,
    /// Cell kinds.
    pub kinds: &'a wgpu::Buffer,
    /// Pressure at cell centres.
    pub pressure: &'a wgpu::Buffer,
    /// u faces.
    pub u: &'a wgpu::Buffer,
    /// v faces.
    pub v: &'a wgpu::Buffer,
    /// Particle positions.
    pub pos: &'a wgpu::Buffer,
}

/// Host-side copies of the fields, uploaded from a [`State`].
struct HostBuffers {
    grid: GridSize,
    particles: usize,
    pos_capacity: usize,
    phi: wgpu::Buffer,
    kinds: wgpu::Buffer,
    pressure: wgpu::Buffer,
    u: wgpu::Buffer,
    v: wgpu::Buffer,
    pos: wgpu::Buffer,
}

fn storage(device: &wgpu::Device, label: &str, bytes: usize) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16) as u64,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

impl HostBuffers {
    fn new(device: &wgpu::Device, g: GridSize, np: usize) -> HostBuffers {
        let nc = g.cells();
        HostBuffers {
            grid: g,
            particles: 0,
            pos_capacity: np,
            phi: storage(device, "view phi", nc * 4),
            kinds: storage(device, "view kinds", nc * 4),
            pressure: storage(device, "view pressure", nc * 4),
            u: storage(device, "view u", (g.nx + 1) * g.ny * 4),
            v: storage(device, "view v", g.nx * (g.ny + 1) * 4),
            pos: storage(device, "view pos", np * 8),
        }
    }

    fn fields(&self) -> FieldBuffers<'_> {
        FieldBuffers {
            grid: self.grid,
            particles: self.particles,
            phi: &self.phi,
            kinds: &self.kinds,
            pressure: &self.pressure,
            u: &self.u,
            v: &self.v,
            pos: &self.pos,
        }
    }
}

/// What to draw from.
#[derive(Clone, Copy, Debug)]
pub enum Source<'a> {
    /// The state last given to [`ViewRenderer::upload_state`].
    Host,
    /// Device buffers (e.g. the GPU backend's own), on the renderer's device.
    Device(FieldBuffers<'a>),
}

/// Why drawing failed.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// [`Source::Host`] was asked for before any upload.
    #[error("nothing to draw: no state has been uploaded")]
    NothingUploaded,
    /// No adapter / device for offscreen drawing.
    #[error("no GPU adapter for drawing: {0}")]
    NoAdapter(String),
    /// Reading the image back failed.
    #[error("reading the image back failed: {0}")]
    Readback(String),
}

/// The render pipelines of the view and the host-side field buffers.
pub struct ViewRenderer {
    format: wgpu::TextureFormat,
    layout: wgpu::BindGroupLayout,
    field: wgpu::RenderPipeline,
    particles: wgpu::RenderPipeline,
    arrows: wgpu::RenderPipeline,
    params: wgpu::Buffer,
    spare: wgpu::Buffer,
    host: Option<HostBuffers>,
    prepared: Option<Prepared>,
}

impl ViewRenderer {
    /// Pipelines drawing into targets of `format` (sRGB formats get linear output).
    pub fn new(device: &wgpu::Device, format: wgpu::TextureFormat) -> ViewRenderer {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("view.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../shaders/view.wgsl").into()),
        });
        let vis = wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT;
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: vis,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
        for b in 1..=6 {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: b,
                visibility: vis,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: true },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view"),
            entries: &entries,
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("view"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let make = |vs: &str, fs: &str, blend: Option<wgpu::BlendState>| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(vs),
                layout: Some(&pl),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some(vs),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: wgpu::PrimitiveState::default(),
                depth_stencil: None,
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some(fs),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format,
                        blend,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let field = make("vs_field", "fs_field", None);
        let particles = make(
            "vs_particle",
            "fs_particle",
            Some(wgpu::BlendState::ALPHA_BLENDING),
        );
        let arrows = make(
            "vs_arrow",
            "fs_arrow",
            Some(wgpu::BlendState::ALPHA_BLENDING),
        );
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("view params"),
            size: std::mem::size_of::<Params>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let spare = storage(device, "view spare", 16);
        ViewRenderer {
            format,
            layout,
            field,
            particles,
            arrows,
            params,
            spare,
            host: None,
            prepared: None,
        }
    }

    /// The target format the pipelines were built for.
    pub fn format(&self) -> wgpu::TextureFormat {
        self.format
    }

    /// Copies a host state into the renderer's buffers (reallocating when the grid or the
    /// particle count grew); draw it with [`Source::Host`].
    pub fn upload_state(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, st: &State) {
        let g = st.grid;
        let np = st.particles.len();
        let fits = self
            .host
            .as_ref()
            .is_some_and(|h| h.grid == g && h.pos_capacity >= np);
        if !fits {
            self.host = Some(HostBuffers::new(device, g, np.max(1)));
        }
        let Some(h) = self.host.as_mut() else {
            return;
        };
        let kinds: Vec<u32> = st
            .kinds
            .data
            .iter()
            .zip(&st.solid.data)
            .map(|(&k, &s)| if s { CellKind::Solid as u32 } else { k as u32 })
            .collect();
        let p = &st.particles;
        let pos: Vec<f32> = (0..np).flat_map(|k| [p.x[k], p.y[k]]).collect();
        queue.write_buffer(&h.phi, 0, bytemuck::cast_slice(&st.phi.data));
        queue.write_buffer(&h.kinds, 0, bytemuck::cast_slice(&kinds));
        queue.write_buffer(&h.pressure, 0, bytemuck::cast_slice(&st.pressure.data));
        queue.write_buffer(&h.u, 0, bytemuck::cast_slice(&st.vel.u.data));
        queue.write_buffer(&h.v, 0, bytemuck::cast_slice(&st.vel.v.data));
        if !pos.is_empty() {
            queue.write_buffer(&h.pos, 0, bytemuck::cast_slice(&pos));
        }
        h.particles = np;
    }

    /// Writes the uniform for a viewport of `view_px` = `[w, h]` pixels and binds the
    /// source's buffers; then [`Self::draw`] records the passes.
    pub fn prepare(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        source: Source<'_>,
        style: &ViewStyle,
        view_px: [f32; 2],
    ) -> Result<(), ViewError> {
        let f = match source {
            Source::Host => self
                .host
                .as_ref()
                .ok_or(ViewError::NothingUploaded)?
                .fields(),
            Source::Device(f) => f,
        };
        let g = f.grid;
        let stride = style.arrow_stride.max(1);
        let arrows_x = (g.nx as u32).div_ceil(stride);
        let arrows_y = (g.ny as u32).div_ceil(stride);
        let speed_max = if style.speed_max.is_finite() && style.speed_max > 0.0 {
            style.speed_max
        } else {
            1.0
        };
        let params = Params {
            nx: g.nx as u32,
            ny: g.ny as u32,
            np: f.particles as u32,
            layers: style.layers.bits(),
            dx: g.dx,
            speed_max,
            pressure_max: style.pressure_max.max(1e-6),
            contour: style.contour_cells.max(0.25) * g.dx,
            arrow_stride: stride,
            arrows_x,
            // the top of the colour map draws one stride long
            arrow_scale: stride as f32 * g.dx / speed_max,
            point_px: style.point_px.max(0.5),
            view_px: [view_px[0].max(1.0), view_px[1].max(1.0)],
            srgb: self.format.is_srgb() as u32,
            band: crate::cpu::level_set::LevelSetParams::default().distance_cap * g.dx,
        };
        queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        let pos = if f.particles > 0 { f.pos } else { &self.spare };
        let buffers = [f.phi, f.kinds, f.pressure, f.u, f.v, pos];
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: self.params.as_entire_binding(),
        }];
        for (k, b) in buffers.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry {
                binding: k as u32 + 1,
                resource: b.as_entire_binding(),
            });
        }
        let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("view"),
            layout: &self.layout,
            entries: &entries,
        });
        self.prepared = Some(Prepared {
            bind,
            particles: f.particles as u32,
            arrows: arrows_x * arrows_y,
        });
        Ok(())
    }

    /// Records the drawing into `pass`, into the rectangle `viewport` = `[x, y, w, h]`
    /// (pixels of the pass's target, y down) where the domain is shown. Does nothing
    /// before a successful [`Self::prepare`].
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>, viewport: [f32; 4], style: &ViewStyle) {
        let Some(p) = self.prepared.as_ref() else {
            return;
        };
        if viewport[2] < 1.0 || viewport[3] < 1.0 {
            return;
        }
        pass.set_viewport(viewport[0], viewport[1], viewport[2], viewport[3], 0.0, 1.0);
        pass.set_bind_group(0, &p.bind, &[]);
        pass.set_pipeline(&self.field);
        pass.draw(0..3, 0..1);
        if style.layers.arrows && p.arrows > 0 {
            pass.set_pipeline(&self.arrows);
            pass.draw(0..9, 0..p.arrows);
        }
        if style.layers.particles && p.particles > 0 {
            pass.set_pipeline(&self.particles);
            pass.draw(0..6, 0..p.particles);
        }
    }
}

/// A bind group ready to draw.
struct Prepared {
    bind: wgpu::BindGroup,
    particles: u32,
    arrows: u32,
}

/// Image size for a grid drawn `scale` pixels per cell.
pub fn image_size(g: GridSize, scale: u32) -> (u32, u32) {
    ((g.nx as u32 * scale).max(1), (g.ny as u32 * scale).max(1))
}

/// Copies a texture (RGBA8 or BGRA8, `COPY_SRC`) into an RGBA image.
pub fn read_texture(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
) -> Result<image::RgbaImage, ViewError> {
    let (w, h) = (texture.width(), texture.height());
    let bgra = matches!(
        texture.format(),
        wgpu::TextureFormat::Bgra8Unorm | wgpu::TextureFormat::Bgra8UnormSrgb
    );
    let row =
        (w * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let buf = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("view readback"),
        size: row as u64 * h as u64,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("view readback"),
    });
    enc.copy_texture_to_buffer(
        texture.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &buf,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row),
                rows_per_image: Some(h),
            },
        },
        wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
    );
    queue.submit([enc.finish()]);
    let slice = buf.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: Some(std::time::Duration::from_secs(60)),
        })
        .map_err(|e| ViewError::Readback(e.to_string()))?;
    match rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(ViewError::Readback(e.to_string())),
        Err(e) => return Err(ViewError::Readback(e.to_string())),
    }
    let data = slice
        .get_mapped_range()
        .map_err(|e| ViewError::Readback(e.to_string()))?;
    let mut img = image::RgbaImage::new(w, h);
    for y in 0..h {
        let src = &data[(y * row) as usize..(y * row + w * 4) as usize];
        for x in 0..w {
            let s = &src[(x * 4) as usize..(x * 4 + 4) as usize];
            let px = if bgra {
                [s[2], s[1], s[0], s[3]]
            } else {
                [s[0], s[1], s[2], s[3]]
            };
            img.put_pixel(x, y, image::Rgba(px));
        }
    }
    drop(data);
    buf.unmap();
    Ok(img)
}

/// An offscreen colour target with `RENDER_ATTACHMENT | COPY_SRC`.
pub fn offscreen_target(
    device: &wgpu::Device,
    format: wgpu::TextureFormat,
    w: u32,
    h: u32,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some("view offscreen"),
        size: wgpu::Extent3d {
            width: w.max(1),
            height: h.max(1),
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    })
}

/// Draws `st` with `style` into a new `w × h` RGBA8 offscreen texture (the domain fills
/// it) and reads it back: the headless path of tests and tools.
pub fn render_to_image(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    st: &State,
    style: &ViewStyle,
    w: u32,
    h: u32,
) -> Result<image::RgbaImage, ViewError> {
    let format = wgpu::TextureFormat::Rgba8Unorm;
    let mut r = ViewRenderer::new(device, format);
    r.upload_state(device, queue, st);
    r.prepare(device, queue, Source::Host, style, [w as f32, h as f32])?;
    let tex = offscreen_target(device, format, w, h);
    let view = tex.create_view(&wgpu::TextureViewDescriptor::default());
    let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("view offscreen"),
    });
    {
        let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("view offscreen"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                    store: wgpu::StoreOp::Store,
                },
            })],
            ..Default::default()
        });
        r.draw(&mut pass, [0.0, 0.0, w as f32, h as f32], style);
    }
    queue.submit([enc.finish()]);
    read_texture(device, queue, &tex)
}

/// A device for offscreen drawing: the adapter `choice` selects (see
/// [`crate::gpu::AdapterChoice`]), e.g. lavapipe in tests.
pub fn offscreen_device(
    choice: &crate::gpu::AdapterChoice,
) -> Result<(wgpu::Device, wgpu::Queue), ViewError> {
    let ctx =
        crate::gpu::GpuContext::new(choice).map_err(|e| ViewError::NoAdapter(e.to_string()))?;
    Ok((ctx.device, ctx.queue))
}

/// The speed colour map (viridis, as the shader), `t` in [0, 1], for legends.
pub fn speed_colour(t: f32) -> [u8; 3] {
    crate::render::colour_map(t)
}

/// The diverging pressure colour map (as the shader), `t` in [-1, 1], for legends.
pub fn pressure_colour(t: f32) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(-1.0, 1.0) };
    let blue = [0.230, 0.299, 0.754];
    let white = [0.865f32, 0.865, 0.865];
    let red = [0.706, 0.016, 0.150];
    let (end, s) = if t < 0.0 { (blue, -t) } else { (red, t) };
    [0, 1, 2].map(|k| ((white[k] + (end[k] - white[k]) * s) * 255.0).round() as u8)
}
