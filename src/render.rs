//! Frame output for wavetank: anti-aliased PNG frames of the level set coloured by
//! speed, streaming animated GIFs, and NumPy `.npy` dumps of scalar fields.
//!
//! Grid conventions: scalar cell fields are row-major (`j * nx + i`), `j = 0` is the
//! floor; images are flipped so the floor is at the bottom. Depends only on `image`
//! and `thiserror`.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use image::codecs::gif::{GifEncoder, Repeat};
use image::codecs::png::PngEncoder;
use image::imageops::FilterType;
use image::{Delay, ExtendedColorType, Frame, ImageEncoder, ImageError, Rgb, RgbImage};

/// Errors from rendering and file output.
#[derive(thiserror::Error, Debug)]
pub enum RenderError {
    /// Creating or writing a file failed.
    #[error("I/O error on {}: {source}", .path.display())]
    Io {
        /// File being written.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: io::Error,
    },
    /// Image encoding (PNG/GIF) failed.
    #[error("image encoding error on {}: {source}", .path.display())]
    Image {
        /// File being written.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: ImageError,
    },
    /// Inconsistent or invalid arguments (slice lengths, sizes, ...).
    #[error("bad input: {0}")]
    BadInput(String),
}

impl RenderError {
    /// What went wrong without the file's path, for callers whose own message names the
    /// file already ("cannot write P: Is a directory", not "cannot write P: I/O error on
    /// P: Is a directory").
    pub fn cause(&self) -> String {
        match self {
            RenderError::Io { source, .. } => source.to_string(),
            RenderError::Image { source, .. } => format!("image encoding error: {source}"),
            RenderError::BadInput(m) => format!("bad input: {m}"),
        }
    }
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> RenderError + '_ {
    move |source| RenderError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn image_err(path: &Path, e: ImageError) -> RenderError {
    match e {
        ImageError::IoError(source) => RenderError::Io {
            path: path.to_path_buf(),
            source,
        },
        source => RenderError::Image {
            path: path.to_path_buf(),
            source,
        },
    }
}

fn check_len(name: &str, got: usize, want: usize) -> Result<(), RenderError> {
    if got == want {
        Ok(())
    } else {
        Err(RenderError::BadInput(format!(
            "{name} has length {got}, expected {want}"
        )))
    }
}

/// Border / wall colour (dark blue-grey), sRGB.
pub const BACKGROUND: [u8; 3] = [38, 44, 56];
/// Air colour (light grey), sRGB.
pub const AIR: [u8; 3] = [224, 227, 232];
/// Colour of extra solid cells (dark brown-grey), sRGB.
pub const SOLID: [u8; 3] = [96, 80, 66];
const OUTLINE: [u8; 3] = [16, 22, 36];
const OUTLINE_ALPHA: f32 = 0.45;
const PARTICLE: [u8; 3] = [246, 248, 255];
const PARTICLE_ALPHA: f32 = 0.55;
const TEXT: [u8; 3] = [250, 250, 250];
/// Longest image side produced by [`render_frame`] (pixels), unless one pixel per cell
/// is already larger.
pub const MAX_IMAGE_SIDE: u32 = 1024;
/// Default `max_side` for [`GifWriter::create`] (pixels).
pub const DEFAULT_GIF_MAX_SIDE: u32 = 512;
/// Largest accepted `nx` or `ny` for rendering (cells).
pub const MAX_GRID_SIDE: usize = 16384;

/// Viridis sampled at 8 evenly spaced points.
const VIRIDIS: [[u8; 3]; 8] = [
    [68, 1, 84],
    [70, 50, 126],
    [54, 92, 141],
    [39, 127, 142],
    [31, 161, 135],
    [74, 193, 109],
    [160, 218, 57],
    [253, 231, 37],
];

/// Viridis-like perceptual colour map; `t` in [0, 1] (clamped; NaN maps to 0).
pub fn colour_map(t: f32) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (VIRIDIS.len() - 1) as f32;
    let k = (x.floor() as usize).min(VIRIDIS.len() - 2);
    to_u8(mix(f3(VIRIDIS[k]), f3(VIRIDIS[k + 1]), x - k as f32))
}

fn f3(c: [u8; 3]) -> [f32; 3] {
    [c[0] as f32, c[1] as f32, c[2] as f32]
}

fn to_u8(c: [f32; 3]) -> [u8; 3] {
    c.map(|v| v.round().clamp(0.0, 255.0) as u8)
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [0, 1, 2].map(|k| a[k] + (b[k] - a[k]) * t)
}

fn blend_px(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3], alpha: f32) {
    if x < 0 || y < 0 || x >= img.width() as i64 || y >= img.height() as i64 {
        return;
    }
    let p = img.get_pixel_mut(x as u32, y as u32);
    p.0 = to_u8(mix(f3(p.0), f3(c), alpha));
}

/// Borrowed view of one simulation frame to render.
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    /// Cells along x.
    pub nx: usize,
    /// Cells along y (j = 0 is the floor).
    pub ny: usize,
    /// Cell size (m).
    pub dx: f32,
    /// Signed distance at cell centres (m), `nx * ny`, row-major; negative = liquid.
    pub phi: &'a [f32],
    /// Per-cell speed (m/s), `nx * ny`.
    pub speed: &'a [f32],
    /// Extra solid cells, `nx * ny` (the box walls are the image border).
    pub solid: &'a [bool],
    /// Optional particle positions `(x, y)` in metres, drawn as small dots.
    pub particles: Option<(&'a [f32], &'a [f32])>,
    /// Speed mapped to the top of the colour map (m/s); values <= 0 or non-finite fall
    /// back to 1 m/s.
    pub max_speed_for_colour: f32,
    /// Optional text drawn top-left (5x7 bitmap font; `\n` starts a new line).
    pub label: Option<&'a str>,
}

impl FrameView<'_> {
    /// Checks grid size, `dx` and all slice lengths.
    pub fn validate(&self) -> Result<(), RenderError> {
        if self.nx == 0 || self.ny == 0 || self.nx > MAX_GRID_SIDE || self.ny > MAX_GRID_SIDE {
            return Err(RenderError::BadInput(format!(
                "grid {}x{} must have 1..={MAX_GRID_SIDE} cells per side",
                self.nx, self.ny
            )));
        }
        if !(self.dx.is_finite() && self.dx > 0.0) {
            return Err(RenderError::BadInput(format!(
                "dx = {} must be > 0",
                self.dx
            )));
        }
        let n = self.nx * self.ny;
        check_len("phi", self.phi.len(), n)?;
        check_len("speed", self.speed.len(), n)?;
        check_len("solid", self.solid.len(), n)?;
        if let Some((x, y)) = self.particles {
            check_len("particles.y", y.len(), x.len())?;
        }
        Ok(())
    }
}

/// Rendering options.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RenderOptions {
    /// Pixels per grid cell (default 4); reduced so the longer image side is at most
    /// [`MAX_IMAGE_SIDE`], minimum 1.
    pub pixels_per_cell: u32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions { pixels_per_cell: 4 }
    }
}

/// Effective `(width, height, pixels_per_cell)` of the image for an `nx` × `ny` grid.
pub fn image_size(nx: usize, ny: usize, opts: &RenderOptions) -> (u32, u32, u32) {
    let (nx, ny) = (nx.clamp(1, MAX_GRID_SIDE), ny.clamp(1, MAX_GRID_SIDE));
    let longest = nx.max(ny);
    let mut ppc = opts.pixels_per_cell.max(1) as usize;
    if longest * ppc > MAX_IMAGE_SIDE as usize {
        ppc = (MAX_IMAGE_SIDE as usize / longest).max(1);
    }
    ((nx * ppc) as u32, (ny * ppc) as u32, ppc as u32)
}

/// Clamped linear sample position along one axis: `(i0, i1, t)`.
fn axis_sample(g: f32, n: usize) -> (usize, usize, f32) {
    let g = g.clamp(0.0, (n - 1) as f32);
    let i0 = (g.floor() as usize).min(n - 1);
    (i0, (i0 + 1).min(n - 1), g - i0 as f32)
}

/// Bilinear `(phi, speed)` at a point, ignoring samples in solid cells (unless all four
/// are solid).
fn sample(
    v: &FrameView,
    (i0, i1, tx): (usize, usize, f32),
    (j0, j1, ty): (usize, usize, f32),
) -> (f32, f32) {
    let taps = [
        (j0 * v.nx + i0, (1.0 - tx) * (1.0 - ty)),
        (j0 * v.nx + i1, tx * (1.0 - ty)),
        (j1 * v.nx + i0, (1.0 - tx) * ty),
        (j1 * v.nx + i1, tx * ty),
    ];
    let (mut phi, mut spd, mut wsum) = (0.0f32, 0.0f32, 0.0f32);
    for pass in 0..2 {
        for &(k, w) in &taps {
            if pass == 1 || !v.solid[k] {
                phi += w * v.phi[k];
                spd += w * v.speed[k];
                wsum += w;
            }
        }
        if wsum > 1e-6 {
            return (phi / wsum, spd / wsum);
        }
    }
    (phi, spd)
}

/// Colour of a fluid pixel: `d` = phi in pixel units, `s` = speed / max speed.
fn shade(d: f32, s: f32) -> [u8; 3] {
    let d = if d.is_nan() { f32::INFINITY } else { d };
    let coverage = (0.5 - d).clamp(0.0, 1.0);
    let c = mix(f3(AIR), f3(colour_map(s)), coverage);
    let outline = OUTLINE_ALPHA * (1.0 - d.abs()).clamp(0.0, 1.0);
    to_u8(mix(c, f3(OUTLINE), outline))
}

/// Draws one frame (see module docs for conventions). Never panics; on invalid input
/// (see [`FrameView::validate`]) it returns a dark red image with the error message
/// printed on it. Use [`try_render_frame`] to get the error instead.
pub fn render_frame(view: &FrameView, opts: &RenderOptions) -> RgbImage {
    try_render_frame(view, opts).unwrap_or_else(|e| {
        let (w, h, _) = image_size(view.nx, view.ny, opts);
        let mut img = RgbImage::from_pixel(w.max(64), h.max(16), Rgb([110, 16, 16]));
        draw_label(&mut img, &e.to_string());
        img
    })
}

/// Like [`render_frame`], but returns [`RenderError::BadInput`] on invalid input.
pub fn try_render_frame(view: &FrameView, opts: &RenderOptions) -> Result<RgbImage, RenderError> {
    view.validate()?;
    let (nx, ny) = (view.nx, view.ny);
    let (w, h, ppc) = image_size(nx, ny, opts);
    let ppc_f = ppc as f32;
    let pix = view.dx / ppc_f; // pixel size (m)
    let vmax = if view.max_speed_for_colour.is_finite() && view.max_speed_for_colour > 0.0 {
        view.max_speed_for_colour
    } else {
        1.0
    };
    let xs: Vec<_> = (0..w)
        .map(|px| axis_sample((px as f32 + 0.5) / ppc_f - 0.5, nx))
        .collect();
    let mut img = RgbImage::new(w, h);
    for py in 0..h {
        let up = h - 1 - py; // pixel row counted from the floor
        let ys = axis_sample((up as f32 + 0.5) / ppc_f - 0.5, ny);
        let row = (up / ppc) as usize * nx;
        for (px, &xsmp) in xs.iter().enumerate() {
            let c = if view.solid[row + px / ppc as usize] {
                SOLID
            } else {
                let (phi, spd) = sample(view, xsmp, ys);
                shade(phi / pix, spd / vmax)
            };
            img.put_pixel(px as u32, py, Rgb(c));
        }
    }
    if let Some((xs, ys)) = view.particles {
        let size = if ppc >= 4 { 2 } else { 1 };
        for (&x, &y) in xs.iter().zip(ys) {
            let (fx, fy) = (x / pix, h as f32 - y / pix);
            if !(fx.is_finite() && fy.is_finite()) {
                continue;
            }
            let (x0, y0) = if size == 2 {
                (fx.round() as i64 - 1, fy.round() as i64 - 1)
            } else {
                (fx.floor() as i64, fy.floor() as i64)
            };
            for oy in 0..size {
                for ox in 0..size {
                    blend_px(&mut img, x0 + ox, y0 + oy, PARTICLE, PARTICLE_ALPHA);
                }
            }
        }
    }
    for x in 0..w {
        img.put_pixel(x, 0, Rgb(BACKGROUND));
        img.put_pixel(x, h - 1, Rgb(BACKGROUND));
    }
    for y in 0..h {
        img.put_pixel(0, y, Rgb(BACKGROUND));
        img.put_pixel(w - 1, y, Rgb(BACKGROUND));
    }
    if let Some(label) = view.label {
        draw_label(&mut img, label);
    }
    Ok(img)
}

/// 5x7 glyphs (plus one descender row): 8 rows of 5 bits, top row in the high bits.
#[rustfmt::skip]
const FONT: [(char, u64); 74] = [
    ('A', 0x7463f8c620), ('B', 0xf463e8c7c0), ('C', 0x74610845c0), ('D', 0xf46318c7c0),
    ('E', 0xfc21e843e0), ('F', 0xfc21e84200), ('G', 0x746178c5e0), ('H', 0x8c63f8c620),
    ('I', 0x71084211c0), ('J', 0x3884214980), ('K', 0x8ca98a4a20), ('L', 0x84210843e0),
    ('M', 0x8eeb58c620), ('N', 0x8c7359c620), ('O', 0x746318c5c0), ('P', 0xf463e84200),
    ('Q', 0x74631ac9a0), ('R', 0xf463ea4a20), ('S', 0x7c20e087c0), ('T', 0xf908421080),
    ('U', 0x8c6318c5c0), ('V', 0x8c6318a880), ('W', 0x8c635ad540), ('X', 0x8c54454620),
    ('Y', 0x8c54421080), ('Z', 0xf8444443e0), ('0', 0x74675cc5c0), ('1', 0x23084211c0),
    ('2', 0x74422223e0), ('3', 0xf042e087c0), ('4', 0x11952f8840), ('5', 0xfc3c10c5c0),
    ('6', 0x3221e8c5c0), ('7', 0xf844442100), ('8', 0x7462e8c5c0), ('9', 0x7462f08980),
    ('.', 0x0000003180), (',', 0x0000061100), ('=', 0x003e0f8000), (' ', 0x0000000000),
    ('-', 0x0001f00000), ('+', 0x0109f21000), (':', 0x0318063000), ('%', 0xc644444c60),
    ('/', 0x0044444000), ('(', 0x1110841040), (')', 0x4104211100), ('?', 0x7442220080),
    ('a', 0x001c17c5e0), ('b', 0x842d98c7c0), ('c', 0x001d0845c0), ('d', 0x085b38c5e0),
    ('e', 0x001d1fc1c0), ('f', 0x3251c42100), ('g', 0x001f18bc2e), ('h', 0x842d98c620),
    ('i', 0x20184211c0), ('j', 0x100c210a4c), ('k', 0x84254c5240), ('l', 0x61084211c0),
    ('m', 0x00355ad6a0), ('n', 0x002d98c620), ('o', 0x001d18c5c0), ('p', 0x003d18fa10),
    ('q', 0x001f18bc21), ('r', 0x002d984200), ('s', 0x001d0707c0), ('t', 0x42388424c0),
    ('u', 0x002318cda0), ('v', 0x002318a880), ('w', 0x00231ad540), ('x', 0x0022a22a20),
    ('y', 0x002318bc2e), ('z', 0x003e2223e0),
];

fn glyph(c: char) -> u64 {
    let find = |c| FONT.iter().find(|g| g.0 == c).map(|g| g.1);
    find(c).or_else(|| find('?')).unwrap_or(0)
}

/// Draws `text` top-left on a translucent dark box; the font scale grows with image size.
fn draw_label(img: &mut RgbImage, text: &str) {
    let s = 1 + img.width().min(img.height()) as i64 / 400;
    let lines: Vec<&str> = text.lines().collect();
    let cols = lines.iter().map(|l| l.chars().count()).max().unwrap_or(0) as i64;
    if cols == 0 {
        return;
    }
    let (x0, y0, pad) = (1 + 3 * s, 1 + 3 * s, 2 * s);
    let (tw, th) = (cols * 6 * s - s, lines.len() as i64 * 10 * s - 2 * s);
    for y in (y0 - pad)..(y0 + th + pad) {
        for x in (x0 - pad)..(x0 + tw + pad) {
            blend_px(img, x, y, BACKGROUND, 0.75);
        }
    }
    for (li, line) in lines.iter().enumerate() {
        for (ci, ch) in line.chars().enumerate() {
            let g = glyph(ch);
            for r in 0..8i64 {
                for k in 0..5i64 {
                    if (g >> ((7 - r) * 5 + (4 - k))) & 1 == 1 {
                        let (gx, gy) =
                            (x0 + (ci as i64 * 6 + k) * s, y0 + (li as i64 * 10 + r) * s);
                        for dy in 0..s {
                            for dx in 0..s {
                                blend_px(img, gx + dx, gy + dy, TEXT, 1.0);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Writes `img` as a PNG file at `path`.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<(), RenderError> {
    let mut out = BufWriter::new(File::create(path).map_err(io_err(path))?);
    PngEncoder::new(&mut out)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            ExtendedColorType::Rgb8,
        )
        .map_err(|e| image_err(path, e))?;
    out.flush().map_err(io_err(path))
}

/// File sink shared with the GIF encoder; records the first I/O error instead of
/// failing mid-stream (the encoder's `Drop` must not fail), reported by the writer.
struct Sink {
    out: BufWriter<File>,
    error: Option<io::Error>,
}

struct SinkWriter(Arc<Mutex<Sink>>);

impl Write for SinkWriter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let mut s = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if s.error.is_none() {
            if let Err(e) = s.out.write_all(buf) {
                s.error = Some(e);
            }
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Streaming animated GIF writer (infinite loop). Frames are encoded as they are added
/// and not kept in memory. Dropping without [`GifWriter::finish`] still writes a valid
/// file, but errors are then lost.
pub struct GifWriter {
    encoder: Option<GifEncoder<SinkWriter>>,
    sink: Arc<Mutex<Sink>>,
    path: PathBuf,
    delay_ms: u32,
    max_side: u32,
    input_size: Option<(u32, u32)>,
}

impl GifWriter {
    /// Creates (truncates) the GIF at `path`. `delay_ms` is the per-frame delay in
    /// milliseconds (GIF stores 10 ms units; rounded down). Frames whose longer side
    /// exceeds `max_side` pixels (at most 65535; see [`DEFAULT_GIF_MAX_SIDE`]) are
    /// downscaled with a triangle filter.
    pub fn create(path: &Path, delay_ms: u32, max_side: u32) -> Result<GifWriter, RenderError> {
        if max_side == 0 {
            return Err(RenderError::BadInput("GIF max_side must be > 0".into()));
        }
        let file = File::create(path).map_err(io_err(path))?;
        let sink = Arc::new(Mutex::new(Sink {
            out: BufWriter::new(file),
            error: None,
        }));
        let mut encoder = GifEncoder::new_with_speed(SinkWriter(sink.clone()), 20);
        encoder
            .set_repeat(Repeat::Infinite)
            .map_err(|e| image_err(path, e))?;
        Ok(GifWriter {
            encoder: Some(encoder),
            sink,
            path: path.to_path_buf(),
            delay_ms,
            max_side: max_side.min(u16::MAX as u32),
            input_size: None,
        })
    }

    fn take_io_error(&self) -> Result<(), RenderError> {
        let mut s = self.sink.lock().unwrap_or_else(|p| p.into_inner());
        match s.error.take() {
            Some(e) => Err(io_err(&self.path)(e)),
            None => Ok(()),
        }
    }

    /// Appends one frame. All frames must have the size of the first one.
    pub fn add_frame(&mut self, img: &RgbImage) -> Result<(), RenderError> {
        let (w, h) = img.dimensions();
        if w == 0 || h == 0 {
            return Err(RenderError::BadInput("GIF frame is empty".into()));
        }
        let (w0, h0) = *self.input_size.get_or_insert((w, h));
        if (w0, h0) != (w, h) {
            return Err(RenderError::BadInput(format!(
                "GIF frame is {w}x{h}, expected {w0}x{h0} like the first frame"
            )));
        }
        let longest = w.max(h);
        let rgba = if longest > self.max_side {
            let f = self.max_side as f64 / longest as f64;
            let (sw, sh) = (
                (w as f64 * f).round().max(1.0),
                (h as f64 * f).round().max(1.0),
            );
            let small = image::imageops::resize(img, sw as u32, sh as u32, FilterType::Triangle);
            image::DynamicImage::ImageRgb8(small).into_rgba8()
        } else {
            image::DynamicImage::ImageRgb8(img.clone()).into_rgba8()
        };
        let delay = Delay::from_numer_denom_ms(self.delay_ms, 1);
        let encoder = self
            .encoder
            .as_mut()
            .ok_or_else(|| RenderError::BadInput("GifWriter already finished".into()))?;
        encoder
            .encode_frame(Frame::from_parts(rgba, 0, 0, delay))
            .map_err(|e| image_err(&self.path, e))?;
        self.take_io_error()
    }

    /// Writes the trailer and flushes the file. Fails if no frame was added.
    pub fn finish(mut self) -> Result<(), RenderError> {
        drop(self.encoder.take());
        self.take_io_error()?;
        if self.input_size.is_none() {
            return Err(RenderError::BadInput(format!(
                "GIF {} has no frames",
                self.path.display()
            )));
        }
        let mut s = self.sink.lock().unwrap_or_else(|p| p.into_inner());
        s.out.flush().map_err(io_err(&self.path))
    }
}

/// NumPy v1.0 header for little-endian f32, C order, padded to a multiple of 64 bytes.
fn npy_header(shape: &str) -> Vec<u8> {
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
    let pad = (64 - (10 + dict.len() + 1) % 64) % 64;
    let header_len = (dict.len() + pad + 1) as u16;
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&header_len.to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    out
}

fn write_npy(path: &Path, data: &[f32], shape: &str) -> Result<(), RenderError> {
    let mut out = BufWriter::new(File::create(path).map_err(io_err(path))?);
    out.write_all(&npy_header(shape)).map_err(io_err(path))?;
    for v in data {
        out.write_all(&v.to_le_bytes()).map_err(io_err(path))?;
    }
    out.flush().map_err(io_err(path))
}

/// Writes a NumPy `.npy` (v1.0, `<f4`, C order) 2D array of shape `(rows, cols)`;
/// `data` is row-major (for cell fields: `rows = ny`, `cols = nx`).
pub fn write_npy_f32_2d(
    path: &Path,
    data: &[f32],
    rows: usize,
    cols: usize,
) -> Result<(), RenderError> {
    let n = rows
        .checked_mul(cols)
        .ok_or_else(|| RenderError::BadInput(format!("npy shape ({rows}, {cols}) overflows")))?;
    check_len("data", data.len(), n)?;
    write_npy(path, data, &format!("({rows}, {cols})"))
}

/// Writes a NumPy `.npy` (v1.0, `<f4`) 1D array of shape `(data.len(),)`.
pub fn write_npy_f32_1d(path: &Path, data: &[f32]) -> Result<(), RenderError> {
    write_npy(path, data, &format!("({},)", data.len()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn temp_path(ext: &str) -> PathBuf {
        static N: AtomicUsize = AtomicUsize::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let n = N.fetch_add(1, Ordering::Relaxed);
        std::env::temp_dir().join(format!(
            "wt_render_{}_{nanos}_{n}.{ext}",
            std::process::id()
        ))
    }

    struct Tank {
        nx: usize,
        ny: usize,
        dx: f32,
        phi: Vec<f32>,
        speed: Vec<f32>,
        solid: Vec<bool>,
    }

    /// Liquid below height `h` (m), at rest.
    fn tank(nx: usize, ny: usize, h: f32) -> Tank {
        let dx = 0.1;
        let phi = (0..nx * ny)
            .map(|k| ((k / nx) as f32 + 0.5) * dx - h)
            .collect();
        Tank {
            nx,
            ny,
            dx,
            phi,
            speed: vec![0.0; nx * ny],
            solid: vec![false; nx * ny],
        }
    }

    fn view<'a>(t: &'a Tank, label: Option<&'a str>) -> FrameView<'a> {
        FrameView {
            nx: t.nx,
            ny: t.ny,
            dx: t.dx,
            phi: &t.phi,
            speed: &t.speed,
            solid: &t.solid,
            particles: None,
            max_speed_for_colour: 1.0,
            label,
        }
    }

    fn dist(a: [u8; 3], b: [u8; 3]) -> i32 {
        (0..3)
            .map(|k| (a[k] as i32 - b[k] as i32).abs())
            .max()
            .unwrap()
    }

    #[test]
    fn half_full_tank_is_liquid_below_air_above_with_aa_edge() {
        // Surface at 8.3 cells = 33.2 px above the floor (ppc 4, 64 px tall).
        let t = tank(16, 16, 0.83);
        let img = render_frame(&view(&t, None), &RenderOptions::default());
        assert_eq!(img.dimensions(), (64, 64));
        let x = 30;
        let liquid = colour_map(0.0);
        assert_eq!(img.get_pixel(x, 62).0, liquid, "floor (bottom) is liquid");
        assert_eq!(img.get_pixel(x, 40).0, liquid);
        assert_eq!(img.get_pixel(x, 1).0, AIR, "top is air");
        assert_eq!(img.get_pixel(x, 20).0, AIR);
        // Surface pixel row: 64 - 33.2 = 30.8 -> row 30 is partially covered.
        let c = img.get_pixel(x, 30).0;
        assert!(
            dist(c, AIR) > 20 && dist(c, liquid) > 20,
            "blended edge {c:?}"
        );
        let rows: Vec<_> = (1..63)
            .filter(|&y| {
                let c = img.get_pixel(x, y).0;
                c != AIR && c != liquid
            })
            .collect();
        assert!(
            !rows.is_empty() && rows.iter().all(|&y| (28..=33).contains(&y)),
            "{rows:?}"
        );
        assert_eq!(img.get_pixel(0, 10).0, BACKGROUND, "wall border");
        assert_eq!(img.get_pixel(x, 63).0, BACKGROUND, "floor border");
    }

    #[test]
    fn solid_cell_pixels_use_solid_colour() {
        let mut t = tank(10, 8, 0.4);
        t.solid[2 * 10 + 3] = true; // i = 3, j = 2
        let img = render_frame(&view(&t, None), &RenderOptions::default());
        // Cell (3, 2) covers x 12..16 and, flipped, y 32 - 12 .. 32 - 8 = 20..24.
        for y in 20..24 {
            for x in 12..16 {
                assert_eq!(img.get_pixel(x, y).0, SOLID);
            }
        }
        assert_ne!(img.get_pixel(17, 22).0, SOLID);
        assert_ne!(img.get_pixel(13, 25).0, SOLID);
    }

    #[test]
    fn label_changes_top_left_pixels() {
        let t = tank(32, 32, 1.0);
        let a = render_frame(&view(&t, None), &RenderOptions::default());
        let b = render_frame(
            &view(&t, Some("t = 1.23 s  flip (A-Z:%/)")),
            &RenderOptions::default(),
        );
        let changed = (0..20)
            .flat_map(|y| (0..40).map(move |x| (x, y)))
            .filter(|&(x, y)| a.get_pixel(x, y) != b.get_pixel(x, y))
            .count();
        assert!(changed > 100, "{changed}");
        assert_eq!(a.get_pixel(100, 100), b.get_pixel(100, 100));
        assert!((0..20).any(|y| (0..40).any(|x| b.get_pixel(x, y).0 == TEXT)));
    }

    #[test]
    fn image_size_is_clamped() {
        let o = RenderOptions::default();
        assert_eq!(image_size(128, 64, &o), (512, 256, 4));
        assert_eq!(image_size(512, 100, &o), (1024, 200, 2));
        assert_eq!(image_size(2000, 10, &o), (2000, 10, 1));
    }

    #[test]
    fn particles_draw_dots() {
        let t = tank(16, 16, 0.4);
        let (px, py) = ([1.05f32], [1.25f32]); // pixel (42, 14) from the top
        let mut v = view(&t, None);
        v.particles = Some((&px, &py));
        let img = render_frame(&v, &RenderOptions::default());
        assert_ne!(img.get_pixel(41, 13).0, AIR);
        assert_ne!(img.get_pixel(42, 14).0, AIR);
        assert_eq!(img.get_pixel(44, 14).0, AIR);
    }

    #[test]
    fn gif_roundtrip_three_frames() {
        use image::AnimationDecoder;
        let path = temp_path("gif");
        let mut g = GifWriter::create(&path, 40, 100).unwrap();
        for k in 0..3 {
            let t = tank(50, 25, 0.5 + 0.5 * k as f32);
            g.add_frame(&render_frame(&view(&t, None), &RenderOptions::default()))
                .unwrap();
        }
        assert!(matches!(
            g.add_frame(&RgbImage::new(7, 7)),
            Err(RenderError::BadInput(_))
        ));
        g.finish().unwrap();
        let file = std::io::BufReader::new(File::open(&path).unwrap());
        let frames = image::codecs::gif::GifDecoder::new(file)
            .unwrap()
            .into_frames()
            .collect_frames()
            .unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(frames.len(), 3);
        for f in &frames {
            assert_eq!(f.buffer().dimensions(), (100, 50)); // 200x100 downscaled
            assert_eq!(f.delay().numer_denom_ms(), (40, 1));
        }
    }

    #[test]
    fn npy_2d_layout() {
        let path = temp_path("npy");
        let data = [1.0f32, -2.5, 3.25, 4.0, 5.5, f32::MAX];
        write_npy_f32_2d(&path, &data, 2, 3).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
        let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + hlen]).unwrap();
        assert!(header.contains("'descr': '<f4'"));
        assert!(header.contains("'fortran_order': False"));
        assert!(header.contains("'shape': (2, 3)"));
        assert!(header.ends_with('\n'));
        let expect: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(&bytes[10 + hlen..], &expect[..]);
    }

    #[test]
    fn npy_checked_by_numpy_if_available() {
        let has_numpy = std::process::Command::new("python3")
            .args(["-c", "import numpy"])
            .output()
            .is_ok_and(|o| o.status.success());
        if !has_numpy {
            eprintln!("numpy not available, skipping");
            return;
        }
        let (p2, p1) = (temp_path("npy"), temp_path("npy"));
        write_npy_f32_2d(&p2, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.5], 2, 3).unwrap();
        write_npy_f32_1d(&p1, &[7.0, 8.0]).unwrap();
        let script = "import numpy as np, sys\n\
            a = np.load(sys.argv[1]); b = np.load(sys.argv[2])\n\
            assert a.dtype == np.float32 and a.shape == (2, 3) and a[1, 2] == 6.5 and a[0, 1] == 2\n\
            assert b.shape == (2,) and b[1] == 8";
        let out = std::process::Command::new("python3")
            .args(["-c", script])
            .arg(&p2)
            .arg(&p1)
            .output()
            .unwrap();
        std::fs::remove_file(&p2).ok();
        std::fs::remove_file(&p1).ok();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }

    #[test]
    fn length_mismatch_is_bad_input() {
        let mut t = tank(8, 8, 0.4);
        t.speed.pop();
        let v = view(&t, None);
        match try_render_frame(&v, &RenderOptions::default()) {
            Err(RenderError::BadInput(m)) => {
                assert!(m.contains("speed") && m.contains("64"), "{m}")
            }
            other => panic!("{other:?}"),
        }
        let img = render_frame(&v, &RenderOptions::default()); // must not panic
        assert!(img.width() > 0);
        let (x, y) = ([0.1f32, 0.2], [0.1f32]);
        let t = tank(8, 8, 0.4);
        let mut v = view(&t, None);
        v.particles = Some((&x, &y));
        assert!(matches!(v.validate(), Err(RenderError::BadInput(_))));
        v.particles = None;
        v.nx = 0;
        let _ = render_frame(&v, &RenderOptions::default());
        assert!(matches!(v.validate(), Err(RenderError::BadInput(_))));
        let p = temp_path("npy");
        assert!(matches!(
            write_npy_f32_2d(&p, &[1.0; 5], 2, 3),
            Err(RenderError::BadInput(_))
        ));
        assert!(matches!(
            write_npy_f32_2d(&p, &[], usize::MAX, 2),
            Err(RenderError::BadInput(_))
        ));
        assert!(!p.exists());
    }

    #[test]
    fn io_errors_carry_path() {
        let p = Path::new("/nonexistent_dir_wt/x.png");
        match save_png(&RgbImage::new(2, 2), p) {
            Err(e @ RenderError::Io { .. }) => {
                assert!(e.to_string().contains("nonexistent_dir_wt"));
                assert!(!e.cause().contains("nonexistent_dir_wt"), "{}", e.cause());
            }
            other => panic!("{other:?}"),
        }
        assert!(GifWriter::create(Path::new("/nonexistent_dir_wt/x.gif"), 50, 64).is_err());
    }

    #[test]
    fn gif_writer_is_send() {
        fn is_send<T: Send>() {}
        is_send::<GifWriter>();
    }
}
