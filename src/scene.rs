//! Scene descriptions for wavetank.
//!
//! A scene is a resolution-independent TOML file describing a 2D tank: the
//! domain (metres) and its grid resolution, time stepping, physics, particle
//! seeding, the simulation method, and the initial liquid and extra solids as
//! unions of simple shapes. All lengths are in metres and all times in
//! seconds. Unknown keys anywhere are rejected; every key except the
//! `[[liquid]]` list, `domain.width` and the parameters of a shape (or of
//! `[physics.shake]`, when present) has a default, documented on the field.
//!
//! ```toml
//! name = "tilted"
//! [domain]
//! width = 2.56          # m
//! cells_x = 128         # dx = width / cells_x
//! [time]
//! dt = 0.033            # s per frame
//! duration = 29.7       # s
//! [[liquid]]
//! shape = "polygon"
//! points = [[0.0, 0.0], [1.92, 0.0], [0.0, 1.92]]
//! ```
//!
//! The built-in scenes live in `scenes/*.toml` and are embedded in the
//! binary; [`Scene::load`] accepts a built-in name or a path.
#![warn(missing_docs)]

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// Largest grid accepted by [`Scene::validate`], in cells (`cells_x * cells_y`).
pub const MAX_CELLS: u64 = 64_000_000;
/// Largest estimated memory use accepted by [`Scene::validate`], in bytes (16 GiB).
pub const MAX_BYTES: u64 = 16 << 30;
/// Estimated memory per grid cell, in bytes, used for the memory limit.
pub const BYTES_PER_CELL: u64 = 120;
/// Estimated memory per particle, in bytes, used for the memory limit.
pub const BYTES_PER_PARTICLE: u64 = 40;
/// How far a shape's bounding box may stick out of the domain, in metres.
pub const DOMAIN_TOLERANCE: f64 = 1e-9;
/// Tolerance of the cell-centre inside test, as a fraction of `dx`.
pub const CELL_TOLERANCE: f64 = 1e-4;
/// Relative tolerance for `height / dx` to count as a whole number of cells.
pub const WHOLE_CELLS_TOLERANCE: f64 = 1e-6;
/// Most points a polygon may have (the simplicity check is quadratic).
pub const MAX_POLYGON_POINTS: usize = 10_000;
/// Largest `time.max_substeps` (`--max-substeps`): substeps one frame may take.
pub const MAX_SUBSTEPS_LIMIT: u32 = 1000;

/// Names of the built-in scenes, in listing order.
const BUILTIN_NAMES: &[&str] = &[
    "hat",
    "tilted",
    "block",
    "shake",
    "sideways",
    "still",
    "dam-break",
    "standing-wave",
];

/// The built-in scenes' TOML sources, in the same order as [`BUILTIN_NAMES`].
const BUILTIN_SOURCES: &[(&str, &str)] = &[
    ("hat", include_str!("../scenes/hat.toml")),
    ("tilted", include_str!("../scenes/tilted.toml")),
    ("block", include_str!("../scenes/block.toml")),
    ("shake", include_str!("../scenes/shake.toml")),
    ("sideways", include_str!("../scenes/sideways.toml")),
    ("still", include_str!("../scenes/still.toml")),
    ("dam-break", include_str!("../scenes/dam-break.toml")),
    (
        "standing-wave",
        include_str!("../scenes/standing-wave.toml"),
    ),
];

/// Prefix of the origin string of a built-in scene (`builtin:NAME`).
const BUILTIN_PREFIX: &str = "builtin:";

// ---------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------

/// Why a scene could not be loaded or is invalid. Every message names the
/// origin (file path or `builtin:NAME`) it came from.
#[derive(thiserror::Error, Debug)]
pub enum SceneError {
    /// Malformed TOML, an unknown or missing key, or a value of the wrong
    /// type. `message` is the toml crate's message (with line and column).
    #[error("{origin}: {message}")]
    Parse {
        /// File path or `builtin:NAME`.
        origin: String,
        /// The toml crate's message.
        message: String,
    },
    /// A value outside its allowed range.
    #[error("{origin}: {key} = {value}: {allowed}")]
    Invalid {
        /// File path or `builtin:NAME`.
        origin: String,
        /// Dotted key, e.g. `time.dt` or `liquid[2].radius`.
        key: String,
        /// The offending value as written.
        value: String,
        /// What is allowed instead.
        allowed: String,
    },
    /// A shape's bounding box extends outside the domain.
    #[error("{origin}: {key} extends {} m outside the domain: {detail}", fmt_num(*.excess))]
    OutsideDomain {
        /// File path or `builtin:NAME`.
        origin: String,
        /// The shape, e.g. `liquid[0]`.
        key: String,
        /// How far the bounding box sticks out, m.
        excess: f64,
        /// The shape kind, the domain and the bounding box, formatted.
        detail: String,
    },
    /// No cell centre lies inside the liquid (and outside every solid).
    #[error(
        "{origin}: scene has no liquid cells at dx = {dx} m ({cells_x} x {cells_y} grid): no cell centre \
         lies inside a [[liquid]] shape and outside every [[solid]]; enlarge the liquid or raise domain.cells_x"
    )]
    NoLiquid {
        /// File path or `builtin:NAME`.
        origin: String,
        /// Cell size, m (formatted).
        dx: String,
        /// Cells along x.
        cells_x: usize,
        /// Cells along y.
        cells_y: usize,
    },
    /// The grid or its estimated memory use is over the limits.
    #[error(
        "{origin}: a {cells_x} x {cells_y} grid ({cells} cells, up to {particles} particles) would need about \
         {bytes} bytes ({gib:.1} GiB); the limits are {MAX_CELLS} cells and {MAX_BYTES} bytes (16 GiB); lower domain.cells_x",
        cells = *.cells_x as u128 * *.cells_y as u128,
        particles = *.cells_x as u128 * *.cells_y as u128 * u128::from(*.per_cell),
        gib = *.bytes as f64 / f64::from(1u32 << 30),
    )]
    TooLarge {
        /// File path or `builtin:NAME`.
        origin: String,
        /// Cells along x.
        cells_x: usize,
        /// Cells along y.
        cells_y: usize,
        /// Particles per cell.
        per_cell: u32,
        /// Estimated bytes: `cells * 120 + cells * per_cell * 40`.
        bytes: u128,
    },
    /// A scene file exists but could not be read.
    #[error("cannot read scene file `{path}`: {source}")]
    Io {
        /// The path given.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The argument is neither a built-in scene nor an existing file.
    #[error("unknown scene `{name}`: not a built-in scene ({builtins}) and no such file")]
    UnknownScene {
        /// The argument given.
        name: String,
        /// The built-in names, comma separated.
        builtins: String,
    },
}

/// Error of [`MethodName::from_str`]: the input and the allowed names.
#[derive(thiserror::Error, Debug, Clone, PartialEq, Eq)]
#[error("unknown method `{input}`: expected one of sl, pic, flip, apic")]
pub struct ParseMethodError {
    /// The string that was not a method name.
    pub input: String,
}

/// Builds a [`SceneError::Invalid`].
fn invalid(
    origin: &str,
    key: impl Into<String>,
    value: impl fmt::Display,
    allowed: impl Into<String>,
) -> SceneError {
    SceneError::Invalid {
        origin: origin.to_string(),
        key: key.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// `Ok(())` when `ok`, else a [`SceneError::Invalid`].
fn require(
    ok: bool,
    origin: &str,
    key: &str,
    value: impl fmt::Display,
    allowed: &str,
) -> Result<(), SceneError> {
    if ok {
        Ok(())
    } else {
        Err(invalid(origin, key, value, allowed))
    }
}

/// Formats a computed number compactly (at most 9 decimals, no trailing zeros).
fn fmt_num(v: f64) -> String {
    let a = v.abs();
    if !v.is_finite() || v == 0.0 || !(1e-6..1e12).contains(&a) {
        return format!("{v}");
    }
    let s = format!("{v:.9}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Formats a 2D point as `[x, y]`.
fn fmt_pair(p: [f64; 2]) -> String {
    format!("[{}, {}]", p[0], p[1])
}

/// True when both coordinates are finite.
fn finite_pair(p: [f64; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

// ---------------------------------------------------------------------------
// Method
// ---------------------------------------------------------------------------

/// Velocity transfer / advection method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MethodName {
    /// Semi-Lagrangian advection of grid velocities (`"sl"`).
    Sl,
    /// Particle-in-cell (`"pic"`).
    Pic,
    /// Fluid-implicit-particle, blended with PIC by `flip_ratio` (`"flip"`).
    #[default]
    Flip,
    /// Affine particle-in-cell (`"apic"`).
    Apic,
}

impl MethodName {
    /// All methods, in the order sl, pic, flip, apic.
    pub const ALL: [MethodName; 4] = [
        MethodName::Sl,
        MethodName::Pic,
        MethodName::Flip,
        MethodName::Apic,
    ];

    /// The lowercase name used in scene files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            MethodName::Sl => "sl",
            MethodName::Pic => "pic",
            MethodName::Flip => "flip",
            MethodName::Apic => "apic",
        }
    }
}

impl fmt::Display for MethodName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for MethodName {
    type Err = ParseMethodError;

    /// Parses `sl`, `pic`, `flip` or `apic` (ASCII case-insensitive,
    /// surrounding whitespace ignored).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let wanted = s.trim();
        MethodName::ALL
            .into_iter()
            .find(|m| m.as_str().eq_ignore_ascii_case(wanted))
            .ok_or_else(|| ParseMethodError {
                input: s.to_string(),
            })
    }
}

// ---------------------------------------------------------------------------
// Settings structs
// ---------------------------------------------------------------------------

/// The rectangular tank `[0, width] x [0, height]` (metres) and its grid.
/// Its walls are always solid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "DomainToml")]
pub struct Domain {
    /// Tank width in m. Required; finite and > 0.
    pub width: f64,
    /// Tank height in m. Default: `width`. Must be a whole number of cells:
    /// `height / dx` within 1e-6 (relative) of an integer >= 1.
    pub height: f64,
    /// Grid cells along x (default 128, >= 1); `dx = width / cells_x` m.
    pub cells_x: usize,
}

/// `[domain]` as written in TOML (height optional).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DomainToml {
    width: f64,
    #[serde(default)]
    height: Option<f64>,
    #[serde(default = "default_cells_x")]
    cells_x: usize,
}

fn default_cells_x() -> usize {
    128
}

impl From<DomainToml> for Domain {
    fn from(d: DomainToml) -> Self {
        Domain {
            width: d.width,
            height: d.height.unwrap_or(d.width),
            cells_x: d.cells_x,
        }
    }
}

impl Domain {
    /// Cell size in m: `width / cells_x`.
    pub fn dx(&self) -> f64 {
        self.width / self.cells_x as f64
    }

    /// Cells along y: `round(height / dx)` (0 for a degenerate domain; not
    /// checked for being whole, see [`Scene::validate`]).
    pub fn cells_y(&self) -> usize {
        let n = (self.height / self.dx()).round();
        if n.is_nan() {
            0
        } else {
            // `as` saturates for huge values, which validation rejects.
            n as usize
        }
    }

    /// Checks width, height and cells_x; returns the whole number of cells along y.
    fn check(&self, origin: &str) -> Result<usize, SceneError> {
        let (w, h) = (self.width, self.height);
        require(
            w > 0.0 && w.is_finite(),
            origin,
            "domain.width",
            w,
            "must be a finite length > 0 m",
        )?;
        require(
            h > 0.0 && h.is_finite(),
            origin,
            "domain.height",
            h,
            "must be a finite length > 0 m",
        )?;
        require(
            self.cells_x >= 1,
            origin,
            "domain.cells_x",
            self.cells_x,
            "must be at least 1",
        )?;
        self.whole_cells_y(origin)
    }

    /// `height / dx` as an integer >= 1, or an error suggesting a fix.
    fn whole_cells_y(&self, origin: &str) -> Result<usize, SceneError> {
        let dx = self.dx();
        let ratio = self.height / dx;
        let n = ratio.round();
        if n.is_nan() || n < 1.0 {
            return Err(invalid(
                origin,
                "domain.height",
                self.height,
                format!(
                    "must be at least one cell high (dx = width/cells_x = {} m); raise domain.cells_x",
                    fmt_num(dx)
                ),
            ));
        }
        if !is_whole(ratio) {
            return Err(invalid(
                origin,
                "domain.height",
                self.height,
                format!(
                    "is not a whole number of cells at dx = width/cells_x = {} m (height/dx = {}); {}",
                    fmt_num(dx),
                    fmt_num(ratio),
                    self.whole_cells_hint(ratio)
                ),
            ));
        }
        Ok(n as usize)
    }

    /// Suggests a `cells_x` and heights that make `height / dx` whole.
    fn whole_cells_hint(&self, ratio: f64) -> String {
        let dx = self.dx();
        let lower = ratio.floor();
        let heights = if lower >= 1.0 {
            format!(
                "domain.height = {} or {}",
                fmt_num(lower * dx),
                fmt_num((lower + 1.0) * dx)
            )
        } else {
            format!("domain.height = {}", fmt_num(dx))
        };
        match self.suggest_cells_x() {
            Some(n) => format!("use domain.cells_x = {n}, or set {heights}"),
            None => format!("set {heights}"),
        }
    }

    /// The `cells_x` nearest to the current one (within 100000) that divides
    /// the height into whole cells.
    fn suggest_cells_x(&self) -> Option<usize> {
        let fits = |n: usize| {
            let ratio = self.height / (self.width / n as f64);
            ratio.round() >= 1.0 && is_whole(ratio)
        };
        (1..=100_000usize).find_map(|d| {
            [self.cells_x.checked_sub(d), self.cells_x.checked_add(d)]
                .into_iter()
                .flatten()
                .find(|&n| n >= 1 && fits(n))
        })
    }
}

/// True when `ratio` is within [`WHOLE_CELLS_TOLERANCE`] (relative) of an integer.
fn is_whole(ratio: f64) -> bool {
    let n = ratio.round();
    (ratio - n).abs() <= WHOLE_CELLS_TOLERANCE * n
}

/// Frame length, duration and substepping.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimeSettings {
    /// Frame length in s (default 0.033); in (0, 1].
    pub dt: f64,
    /// Simulated time in s (default 10.0); finite and > 0.
    pub duration: f64,
    /// CFL number: cells a particle or face value may travel per substep
    /// (default 1.0); in (0, 10].
    pub cfl: f64,
    /// Most substeps per frame (default 32); in 1..=1000.
    pub max_substeps: u32,
}

impl Default for TimeSettings {
    fn default() -> Self {
        TimeSettings {
            dt: 0.033,
            duration: 10.0,
            cfl: 1.0,
            max_substeps: 32,
        }
    }
}

impl TimeSettings {
    fn check(&self, origin: &str) -> Result<(), SceneError> {
        require(
            self.dt > 0.0 && self.dt <= 1.0,
            origin,
            "time.dt",
            self.dt,
            "must be in (0, 1] s",
        )?;
        require(
            self.duration > 0.0 && self.duration.is_finite(),
            origin,
            "time.duration",
            self.duration,
            "must be a finite time > 0 s",
        )?;
        require(
            self.cfl > 0.0 && self.cfl <= 10.0,
            origin,
            "time.cfl",
            self.cfl,
            "must be in (0, 10] cells per substep",
        )?;
        require(
            (1..=MAX_SUBSTEPS_LIMIT).contains(&self.max_substeps),
            origin,
            "time.max_substeps",
            self.max_substeps,
            &format!("must be an integer in 1..={MAX_SUBSTEPS_LIMIT}"),
        )
    }
}

/// Body forces and material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Physics {
    /// Gravity in m/s^2 (default [0.0, -9.81]); finite.
    pub gravity: [f64; 2],
    /// Liquid density in kg/m^3 (default 997.0); finite and > 0.
    pub density: f64,
    /// Optional oscillating acceleration added to gravity (default none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shake: Option<Shake>,
}

impl Default for Physics {
    fn default() -> Self {
        Physics {
            gravity: [0.0, -9.81],
            density: 997.0,
            shake: None,
        }
    }
}

impl Physics {
    fn check(&self, origin: &str) -> Result<(), SceneError> {
        require(
            finite_pair(self.gravity),
            origin,
            "physics.gravity",
            fmt_pair(self.gravity),
            "must be two finite accelerations in m/s^2",
        )?;
        require(
            self.density > 0.0 && self.density.is_finite(),
            origin,
            "physics.density",
            self.density,
            "must be a finite density > 0 kg/m^3",
        )?;
        match &self.shake {
            Some(shake) => shake.check(origin),
            None => Ok(()),
        }
    }
}

/// Oscillating tank acceleration: `a(t) = amplitude * sin(2 pi t / period + phase)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shake {
    /// Peak acceleration in m/s^2 (required when `[physics.shake]` is present); finite.
    pub amplitude: [f64; 2],
    /// Period in s (required when `[physics.shake]` is present); finite and > 0.
    pub period: f64,
    /// Phase in radians (default 0.0); finite.
    #[serde(default)]
    pub phase: f64,
}

impl Shake {
    fn check(&self, origin: &str) -> Result<(), SceneError> {
        require(
            finite_pair(self.amplitude),
            origin,
            "physics.shake.amplitude",
            fmt_pair(self.amplitude),
            "must be two finite accelerations in m/s^2",
        )?;
        require(
            self.period > 0.0 && self.period.is_finite(),
            origin,
            "physics.shake.period",
            self.period,
            "must be a finite time > 0 s",
        )?;
        require(
            self.phase.is_finite(),
            origin,
            "physics.shake.phase",
            self.phase,
            "must be a finite angle in radians",
        )
    }

    /// The shake acceleration at time `t` (s), in m/s^2.
    pub fn acceleration_at(&self, t: f64) -> [f64; 2] {
        let s = (std::f64::consts::TAU * t / self.period + self.phase).sin();
        [self.amplitude[0] * s, self.amplitude[1] * s]
    }
}

/// Particle seeding.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParticleSettings {
    /// Particles per liquid cell (default 4), seeded on a stratified
    /// sqrt x sqrt sub-grid: one of 1, 4, 9, 16.
    pub per_cell: u32,
    /// Random seed for the jitter (default 1); at most `i64::MAX` (TOML integers are signed).
    pub seed: u64,
    /// Jitter as a fraction of the sub-cell spacing (default 0.25); in [0, 1]. Applies to
    /// the pic/flip/apic particles; `sl` markers sit on the unjittered stratified lattice.
    pub jitter: f64,
}

impl Default for ParticleSettings {
    fn default() -> Self {
        ParticleSettings {
            per_cell: 4,
            seed: 1,
            jitter: 0.25,
        }
    }
}

impl ParticleSettings {
    fn check(&self, origin: &str) -> Result<(), SceneError> {
        require(
            matches!(self.per_cell, 1 | 4 | 9 | 16),
            origin,
            "particles.per_cell",
            self.per_cell,
            "must be a perfect square: 1, 4, 9 or 16 (stratified sqrt x sqrt seeding)",
        )?;
        require(
            i64::try_from(self.seed).is_ok(),
            origin,
            "particles.seed",
            self.seed,
            "must be at most 9223372036854775807 (TOML integers are signed 64-bit)",
        )?;
        require(
            (0.0..=1.0).contains(&self.jitter),
            origin,
            "particles.jitter",
            self.jitter,
            "must be in [0, 1] (fraction of the sub-cell spacing)",
        )
    }
}

/// Simulation method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MethodSettings {
    /// Method: `"sl"`, `"pic"`, `"flip"` or `"apic"` (default `"flip"`).
    pub name: MethodName,
    /// FLIP fraction of the FLIP/PIC blend, dimensionless (default 0.95); in [0, 1].
    pub flip_ratio: f64,
}

impl Default for MethodSettings {
    fn default() -> Self {
        MethodSettings {
            name: MethodName::Flip,
            flip_ratio: 0.95,
        }
    }
}

impl MethodSettings {
    fn check(&self, origin: &str) -> Result<(), SceneError> {
        require(
            (0.0..=1.0).contains(&self.flip_ratio),
            origin,
            "method.flip_ratio",
            self.flip_ratio,
            "must be in [0, 1]",
        )
    }
}

// ---------------------------------------------------------------------------
// Shapes
// ---------------------------------------------------------------------------

/// A region of the plane, in metres. Written in TOML with `shape = "box"`
/// (or `"polygon"`, `"circle"`, `"wave"`) and the variant's keys.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Shape {
    /// Axis-aligned box `[min, max]`.
    Box {
        /// Lower-left corner `[x, y]` in m.
        min: [f64; 2],
        /// Upper-right corner `[x, y]` in m; greater than `min` in both axes.
        max: [f64; 2],
    },
    /// Simple polygon, either orientation.
    Polygon {
        /// Vertices `[[x, y], ...]` in m: at least 3, finite, non-zero area,
        /// no self-intersections.
        points: Vec<[f64; 2]>,
    },
    /// Disc.
    Circle {
        /// Centre `[x, y]` in m.
        center: [f64; 2],
        /// Radius in m; > 0.
        radius: f64,
    },
    /// Everything below the surface `y = depth + amplitude * cos(mode * pi * x / width)`
    /// across the full domain width (liquid only).
    Wave {
        /// Mean depth in m; finite and >= 0.
        depth: f64,
        /// Surface amplitude in m; finite.
        amplitude: f64,
        /// Number of half wavelengths across the domain (default 1); >= 1.
        #[serde(default = "default_mode")]
        mode: u32,
    },
}

fn default_mode() -> u32 {
    1
}

impl Shape {
    /// The kind as written in TOML: `box`, `polygon`, `circle` or `wave`.
    pub fn kind(&self) -> &'static str {
        match self {
            Shape::Box { .. } => "box",
            Shape::Polygon { .. } => "polygon",
            Shape::Circle { .. } => "circle",
            Shape::Wave { .. } => "wave",
        }
    }

    /// Signed distance from `p` (m) to the shape's boundary in m, negative
    /// inside. For `Wave` this is the vertical distance `y - surface(x)`,
    /// which needs the domain width (m).
    pub fn signed_distance(&self, p: [f64; 2], domain_width: f64) -> f64 {
        match self {
            Shape::Box { min, max } => box_distance(*min, *max, p),
            Shape::Polygon { points } => polygon_distance(points, p),
            Shape::Circle { center, radius } => (p[0] - center[0]).hypot(p[1] - center[1]) - radius,
            Shape::Wave {
                depth,
                amplitude,
                mode,
            } => {
                let k = f64::from(*mode) * std::f64::consts::PI / domain_width;
                p[1] - (depth + amplitude * (k * p[0]).cos())
            }
        }
    }

    /// Inside test used for rasterising: `signed_distance(p) <= tol` (m).
    pub fn contains(&self, p: [f64; 2], domain_width: f64, tol: f64) -> bool {
        self.signed_distance(p, domain_width) <= tol
    }

    /// Axis-aligned bounding box `(min, max)` in m. A wave spans the full
    /// width from y = 0 up to `depth + |amplitude|`.
    pub fn bounding_box(&self, domain: &Domain) -> ([f64; 2], [f64; 2]) {
        match self {
            Shape::Box { min, max } => (*min, *max),
            Shape::Polygon { points } => points_bounds(points),
            Shape::Circle { center, radius } => (
                [center[0] - radius, center[1] - radius],
                [center[0] + radius, center[1] + radius],
            ),
            Shape::Wave {
                depth, amplitude, ..
            } => ([0.0, 0.0], [domain.width, depth + amplitude.abs()]),
        }
    }

    /// Checks the shape's parameters and that it lies inside the domain.
    /// `key` is e.g. `liquid[2]`.
    fn check(
        &self,
        origin: &str,
        key: &str,
        domain: &Domain,
        allow_wave: bool,
    ) -> Result<(), SceneError> {
        match self {
            Shape::Box { min, max } => check_box(origin, key, *min, *max)?,
            Shape::Polygon { points } => check_polygon(origin, key, points)?,
            Shape::Circle { center, radius } => check_circle(origin, key, *center, *radius)?,
            Shape::Wave {
                depth,
                amplitude,
                mode,
            } => {
                if !allow_wave {
                    return Err(invalid(
                        origin,
                        format!("{key}.shape"),
                        "\"wave\"",
                        "a solid must be a box, polygon or circle (wave is only allowed for liquid)",
                    ));
                }
                check_wave(origin, key, *depth, *amplitude, *mode)?;
            }
        }
        self.check_inside(origin, key, domain)
    }

    /// Error when the bounding box sticks out of the domain by more than
    /// [`DOMAIN_TOLERANCE`].
    fn check_inside(&self, origin: &str, key: &str, domain: &Domain) -> Result<(), SceneError> {
        let (lo, hi) = self.bounding_box(domain);
        let excess = [-lo[0], -lo[1], hi[0] - domain.width, hi[1] - domain.height]
            .into_iter()
            .fold(0.0, f64::max);
        if excess <= DOMAIN_TOLERANCE {
            return Ok(());
        }
        Err(SceneError::OutsideDomain {
            origin: origin.to_string(),
            key: key.to_string(),
            excess,
            detail: format!(
                "the {} has bounding box [{}, {}] x [{}, {}] m, the domain is [0, {}] x [0, {}] m",
                self.kind(),
                fmt_num(lo[0]),
                fmt_num(hi[0]),
                fmt_num(lo[1]),
                fmt_num(hi[1]),
                domain.width,
                domain.height
            ),
        })
    }
}

/// Signed distance to the box `[min, max]`.
fn box_distance(min: [f64; 2], max: [f64; 2], p: [f64; 2]) -> f64 {
    let qx = (min[0] - p[0]).max(p[0] - max[0]);
    let qy = (min[1] - p[1]).max(p[1] - max[1]);
    if qx <= 0.0 && qy <= 0.0 {
        qx.max(qy)
    } else {
        qx.max(0.0).hypot(qy.max(0.0))
    }
}

/// Signed distance to a polygon (even-odd inside test; +inf when empty).
fn polygon_distance(points: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let mut dist2 = f64::INFINITY;
    let mut inside = false;
    let mut prev = match points.last() {
        Some(&last) => last,
        None => return f64::INFINITY,
    };
    for &cur in points {
        dist2 = dist2.min(segment_distance2(p, prev, cur));
        if (prev[1] > p[1]) != (cur[1] > p[1]) {
            let x = prev[0] + (p[1] - prev[1]) * (cur[0] - prev[0]) / (cur[1] - prev[1]);
            if p[0] < x {
                inside = !inside;
            }
        }
        prev = cur;
    }
    let d = dist2.sqrt();
    if inside {
        -d
    } else {
        d
    }
}

/// Squared distance from `p` to the segment `a`-`b`.
fn segment_distance2(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let (px, py) = (p[0] - a[0], p[1] - a[1]);
    let len2 = ex * ex + ey * ey;
    let t = if len2 > 0.0 {
        ((px * ex + py * ey) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (dx, dy) = (px - t * ex, py - t * ey);
    dx * dx + dy * dy
}

/// Bounding box of a point list (`([0,0],[0,0])` when empty).
fn points_bounds(points: &[[f64; 2]]) -> ([f64; 2], [f64; 2]) {
    if points.is_empty() {
        return ([0.0, 0.0], [0.0, 0.0]);
    }
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in points {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}

fn check_box(origin: &str, key: &str, min: [f64; 2], max: [f64; 2]) -> Result<(), SceneError> {
    let finite = "coordinates must be finite numbers in m";
    require(
        finite_pair(min),
        origin,
        &format!("{key}.min"),
        fmt_pair(min),
        finite,
    )?;
    require(
        finite_pair(max),
        origin,
        &format!("{key}.max"),
        fmt_pair(max),
        finite,
    )?;
    require(
        max[0] > min[0] && max[1] > min[1],
        origin,
        &format!("{key}.max"),
        fmt_pair(max),
        &format!(
            "must be greater than min = {} in both x and y",
            fmt_pair(min)
        ),
    )
}

fn check_circle(origin: &str, key: &str, center: [f64; 2], radius: f64) -> Result<(), SceneError> {
    require(
        finite_pair(center),
        origin,
        &format!("{key}.center"),
        fmt_pair(center),
        "coordinates must be finite numbers in m",
    )?;
    require(
        radius > 0.0 && radius.is_finite(),
        origin,
        &format!("{key}.radius"),
        radius,
        "must be a finite length > 0 m",
    )
}

fn check_wave(
    origin: &str,
    key: &str,
    depth: f64,
    amplitude: f64,
    mode: u32,
) -> Result<(), SceneError> {
    require(
        depth >= 0.0 && depth.is_finite(),
        origin,
        &format!("{key}.depth"),
        depth,
        "must be a finite length >= 0 m",
    )?;
    require(
        amplitude.is_finite(),
        origin,
        &format!("{key}.amplitude"),
        amplitude,
        "must be a finite length in m",
    )?;
    require(
        mode >= 1,
        origin,
        &format!("{key}.mode"),
        mode,
        "must be an integer >= 1",
    )
}

fn check_polygon(origin: &str, key: &str, points: &[[f64; 2]]) -> Result<(), SceneError> {
    let n = points.len();
    let pkey = format!("{key}.points");
    require(
        (3..=MAX_POLYGON_POINTS).contains(&n),
        origin,
        &pkey,
        format!("<{n} points>"),
        &format!("a polygon needs at least 3 and at most {MAX_POLYGON_POINTS} points"),
    )?;
    for (k, &p) in points.iter().enumerate() {
        require(
            finite_pair(p),
            origin,
            &format!("{pkey}[{k}]"),
            fmt_pair(p),
            "coordinates must be finite numbers in m",
        )?;
        require(
            p != points[(k + 1) % n],
            origin,
            &format!("{pkey}[{k}]"),
            fmt_pair(p),
            &format!("repeats the next point, {pkey}[{}]", (k + 1) % n),
        )?;
    }
    let area = polygon_area(points).abs();
    let (lo, hi) = points_bounds(points);
    let scale = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let area_ok = area > 1e-12 * scale * scale;
    // A triangle can only self-intersect by being degenerate: report the area.
    if n > 3 {
        if let Some((a, b)) = find_self_intersection(points) {
            return Err(invalid(
                origin,
                pkey,
                format!("<{n} points>"),
                format!(
                    "a polygon must be simple, but edge {a} (points {a}-{}) and edge {b} (points {b}-{}) intersect",
                    (a + 1) % n,
                    (b + 1) % n
                ),
            ));
        }
    }
    require(
        area_ok,
        origin,
        &pkey,
        format!("<{n} points enclosing {} m^2>", fmt_num(area)),
        "a polygon must enclose a non-zero area",
    )
}

/// Shoelace area, positive for counter-clockwise polygons, m^2.
fn polygon_area(points: &[[f64; 2]]) -> f64 {
    let n = points.len();
    let twice: f64 = (0..n)
        .map(|k| {
            let (a, b) = (points[k], points[(k + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    0.5 * twice
}

/// The first pair of edges `(a, b)` (edge k joins points k and k+1) that
/// intersect, other than adjacent edges meeting at their shared vertex.
fn find_self_intersection(points: &[[f64; 2]]) -> Option<(usize, usize)> {
    let n = points.len();
    let edge = |k: usize| (points[k], points[(k + 1) % n]);
    for a in 0..n {
        // Adjacent edges a and a+1 share a vertex; they must not fold back onto each other.
        let (p, v) = edge(a);
        let q = points[(a + 2) % n];
        let (u, w) = ([p[0] - v[0], p[1] - v[1]], [q[0] - v[0], q[1] - v[1]]);
        if u[0] * w[1] - u[1] * w[0] == 0.0 && u[0] * w[0] + u[1] * w[1] > 0.0 {
            return Some((a, (a + 1) % n));
        }
        for b in (a + 2)..n {
            if a == 0 && b == n - 1 {
                continue;
            }
            let (p1, p2) = edge(a);
            let (q1, q2) = edge(b);
            if segments_intersect(p1, p2, q1, q2) {
                return Some((a, b));
            }
        }
    }
    None
}

/// Orientation of `c` relative to the line `a`-`b` (twice the signed triangle area).
fn orient(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// True when `p`, known to be collinear with `a`-`b`, lies within the segment.
fn on_segment(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> bool {
    p[0] >= a[0].min(b[0])
        && p[0] <= a[0].max(b[0])
        && p[1] >= a[1].min(b[1])
        && p[1] <= a[1].max(b[1])
}

/// True when the closed segments `p1`-`p2` and `q1`-`q2` touch or cross.
fn segments_intersect(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let d1 = orient(q1, q2, p1);
    let d2 = orient(q1, q2, p2);
    let d3 = orient(p1, p2, q1);
    let d4 = orient(p1, p2, q2);
    let straddles = |x: f64, y: f64| (x > 0.0 && y < 0.0) || (x < 0.0 && y > 0.0);
    if straddles(d1, d2) && straddles(d3, d4) {
        return true;
    }
    (d1 == 0.0 && on_segment(q1, q2, p1))
        || (d2 == 0.0 && on_segment(q1, q2, p2))
        || (d3 == 0.0 && on_segment(p1, p2, q1))
        || (d4 == 0.0 && on_segment(p1, p2, q2))
}

// ---------------------------------------------------------------------------
// Scene
// ---------------------------------------------------------------------------

/// A complete scene: tank, timing, physics, seeding, method and shapes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Scene name (default: the file stem, or the built-in name).
    #[serde(default)]
    pub name: String,
    /// Free-text description (default "").
    #[serde(default)]
    pub description: String,
    /// The tank and its grid (`[domain]`, required for `width`).
    pub domain: Domain,
    /// Time stepping (`[time]`, all keys defaulted).
    #[serde(default)]
    pub time: TimeSettings,
    /// Body forces and density (`[physics]`, all keys defaulted).
    #[serde(default)]
    pub physics: Physics,
    /// Particle seeding (`[particles]`, all keys defaulted).
    #[serde(default)]
    pub particles: ParticleSettings,
    /// Simulation method (`[method]`, all keys defaulted).
    #[serde(default)]
    pub method: MethodSettings,
    /// Initial liquid, the union of these shapes (`[[liquid]]`, required, non-empty).
    pub liquid: Vec<Shape>,
    /// Extra solids besides the tank walls (`[[solid]]`, default none; no waves).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub solid: Vec<Shape>,
}

impl Scene {
    /// Parses and validates a scene. `origin` (a file path or `builtin:NAME`)
    /// names the source in error messages and provides the default name.
    pub fn from_toml_str(src: &str, origin: &str) -> Result<Scene, SceneError> {
        let mut scene: Scene = toml::from_str(src).map_err(|e| SceneError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        if scene.name.is_empty() {
            scene.name = default_name(origin);
        }
        scene.validate(origin)?;
        Ok(scene)
    }

    /// The built-in scene `name`, parsed and validated (`None` if unknown).
    pub fn builtin(name: &str) -> Option<Scene> {
        let src = Self::builtin_source(name)?;
        Self::from_toml_str(src, &format!("{BUILTIN_PREFIX}{name}")).ok()
    }

    /// Names of the built-in scenes: hat, tilted, block, shake, sideways,
    /// still, dam-break, standing-wave.
    pub fn builtin_names() -> &'static [&'static str] {
        BUILTIN_NAMES
    }

    /// The TOML source of the built-in scene `name` (`None` if unknown).
    pub fn builtin_source(name: &str) -> Option<&'static str> {
        BUILTIN_SOURCES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, src)| *src)
    }

    /// Loads `arg`: a built-in name (optionally written `builtin:NAME`),
    /// else a path to a TOML file. Built-in names win over files of the
    /// same name (write `./hat` for a file called `hat`).
    pub fn load(arg: &str) -> Result<Scene, SceneError> {
        let name = arg.strip_prefix(BUILTIN_PREFIX).unwrap_or(arg);
        if let Some(src) = Self::builtin_source(name) {
            return Self::from_toml_str(src, &format!("{BUILTIN_PREFIX}{name}"));
        }
        match std::fs::read_to_string(arg) {
            Ok(src) => Self::from_toml_str(&src, arg),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(SceneError::UnknownScene {
                name: arg.to_string(),
                builtins: BUILTIN_NAMES.join(", "),
            }),
            Err(e) => Err(SceneError::Io {
                path: arg.to_string(),
                source: e,
            }),
        }
    }

    /// Checks every range, the shapes, the grid size and that there is
    /// liquid. `origin` names the source in messages.
    pub fn validate(&self, origin: &str) -> Result<(), SceneError> {
        let cells_y = self.domain.check(origin)?;
        self.time.check(origin)?;
        self.physics.check(origin)?;
        self.particles.check(origin)?;
        self.method.check(origin)?;
        self.check_memory(origin, cells_y)?;
        self.check_shapes(origin)?;
        self.check_has_liquid(origin, cells_y)
    }

    /// Refuses grids over [`MAX_CELLS`] cells or [`MAX_BYTES`] estimated bytes.
    fn check_memory(&self, origin: &str, cells_y: usize) -> Result<(), SceneError> {
        let cells_x = self.domain.cells_x;
        let cells = (cells_x as u128).saturating_mul(cells_y as u128);
        let particles = cells.saturating_mul(u128::from(self.particles.per_cell));
        let bytes = cells
            .saturating_mul(u128::from(BYTES_PER_CELL))
            .saturating_add(particles.saturating_mul(u128::from(BYTES_PER_PARTICLE)));
        if cells <= u128::from(MAX_CELLS) && bytes <= u128::from(MAX_BYTES) {
            return Ok(());
        }
        Err(SceneError::TooLarge {
            origin: origin.to_string(),
            cells_x,
            cells_y,
            per_cell: self.particles.per_cell,
            bytes,
        })
    }

    /// Checks every liquid and solid shape.
    fn check_shapes(&self, origin: &str) -> Result<(), SceneError> {
        if self.liquid.is_empty() {
            return Err(invalid(
                origin,
                "liquid",
                "[]",
                "at least one [[liquid]] shape is required (the scene has no liquid)",
            ));
        }
        for (k, shape) in self.liquid.iter().enumerate() {
            shape.check(origin, &format!("liquid[{k}]"), &self.domain, true)?;
        }
        for (k, shape) in self.solid.iter().enumerate() {
            shape.check(origin, &format!("solid[{k}]"), &self.domain, false)?;
        }
        Ok(())
    }

    /// Error unless at least one cell is liquid.
    fn check_has_liquid(&self, origin: &str, cells_y: usize) -> Result<(), SceneError> {
        if self.liquid_cells().contains(&true) {
            return Ok(());
        }
        Err(SceneError::NoLiquid {
            origin: origin.to_string(),
            dx: fmt_num(self.dx()),
            cells_x: self.domain.cells_x,
            cells_y,
        })
    }

    /// Cell size in m: `domain.width / domain.cells_x`.
    pub fn dx(&self) -> f64 {
        self.domain.dx()
    }

    /// Cells along y: `round(domain.height / dx)`.
    pub fn cells_y(&self) -> usize {
        self.domain.cells_y()
    }

    /// The same physical scene at `cells_x = n`. Errors when `n == 0` or the
    /// height is not a whole number of cells at the new dx. Does not re-run
    /// the other checks of [`Scene::validate`] (e.g. the grid size limit).
    pub fn with_cells_x(&self, n: usize) -> Result<Scene, SceneError> {
        let origin = format!("scene `{}`", self.name);
        require(n >= 1, &origin, "domain.cells_x", n, "must be at least 1")?;
        let mut scene = self.clone();
        scene.domain.cells_x = n;
        scene.domain.whole_cells_y(&origin)?;
        Ok(scene)
    }

    /// Liquid mask, row-major (`j * cells_x + i`, i along x, j along y): a
    /// cell is liquid when its centre `((i+0.5)dx, (j+0.5)dx)` is inside any
    /// liquid shape (tolerance `1e-4 dx`) and not inside any solid shape.
    /// Empty when the grid has more than [`MAX_CELLS`] cells.
    pub fn liquid_cells(&self) -> Vec<bool> {
        let mut mask = self.empty_mask();
        for shape in &self.liquid {
            self.for_each_covered_cell(shape, |k| mask[k] = true);
        }
        for shape in &self.solid {
            self.for_each_covered_cell(shape, |k| mask[k] = false);
        }
        mask
    }

    /// Solid mask of the `[[solid]]` shapes, row-major like
    /// [`Scene::liquid_cells`] (tolerance `1e-4 dx`). The tank walls are not
    /// included: the solver treats the domain boundary as solid faces.
    /// Empty when the grid has more than [`MAX_CELLS`] cells.
    pub fn solid_cells(&self) -> Vec<bool> {
        let mut mask = self.empty_mask();
        for shape in &self.solid {
            self.for_each_covered_cell(shape, |k| mask[k] = true);
        }
        mask
    }

    /// All-false mask of `cells_x * cells_y` cells (empty when over [`MAX_CELLS`]).
    fn empty_mask(&self) -> Vec<bool> {
        let len = self
            .domain
            .cells_x
            .checked_mul(self.cells_y())
            .filter(|&n| n as u64 <= MAX_CELLS)
            .unwrap_or(0);
        vec![false; len]
    }

    /// Calls `f(j * cells_x + i)` for every cell whose centre `shape` contains.
    /// Does nothing when the grid is over [`MAX_CELLS`] cells.
    fn for_each_covered_cell(&self, shape: &Shape, mut f: impl FnMut(usize)) {
        let (nx, ny) = (self.domain.cells_x, self.cells_y());
        if nx.checked_mul(ny).is_none_or(|n| n as u64 > MAX_CELLS) {
            return;
        }
        let dx = self.dx();
        let tol = CELL_TOLERANCE * dx;
        let (lo, hi) = shape.bounding_box(&self.domain);
        let (i0, i1) = cell_range(lo[0], hi[0], dx, tol, nx);
        let (j0, j1) = cell_range(lo[1], hi[1], dx, tol, ny);
        for j in j0..j1 {
            let y = (j as f64 + 0.5) * dx;
            for i in i0..i1 {
                let x = (i as f64 + 0.5) * dx;
                if shape.contains([x, y], self.domain.width, tol) {
                    f(j * nx + i);
                }
            }
        }
    }

    /// Body acceleration at time `t` (s) in m/s^2: gravity plus the shake term.
    pub fn acceleration_at(&self, t: f64) -> [f64; 2] {
        let g = self.physics.gravity;
        match &self.physics.shake {
            Some(shake) => {
                let s = shake.acceleration_at(t);
                [g[0] + s[0], g[1] + s[1]]
            }
            None => g,
        }
    }

    /// The fully resolved scene (all defaults filled in) as TOML; parsing it
    /// with [`Scene::from_toml_str`] gives the same scene. A scene that TOML
    /// cannot represent (e.g. `seed > i64::MAX`) yields a `#` comment line
    /// naming the problem.
    pub fn to_toml_string(&self) -> String {
        match toml::to_string(self) {
            Ok(s) => s,
            Err(e) => format!("# cannot write scene `{}` as TOML: {e}\n", self.name),
        }
    }
}

/// Range `[first, end)` of cell indices (0..n) whose centres may lie in
/// `[lo - tol, hi + tol]`, widened by a cell on each side.
fn cell_range(lo: f64, hi: f64, dx: f64, tol: f64, n: usize) -> (usize, usize) {
    let first = ((lo - tol) / dx - 0.5).floor() - 1.0;
    let end = ((hi + tol) / dx - 0.5).ceil() + 2.0;
    let clamp = |v: f64| {
        if v.is_nan() {
            0
        } else {
            v.clamp(0.0, n as f64) as usize
        }
    };
    (clamp(first), clamp(end))
}

/// Default scene name from its origin: the built-in name or the file stem.
fn default_name(origin: &str) -> String {
    if let Some(name) = origin.strip_prefix(BUILTIN_PREFIX) {
        return name.to_string();
    }
    Path::new(origin)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| origin.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: usize = 128;

    fn builtin(name: &str) -> Scene {
        match Scene::builtin(name) {
            Some(s) => s,
            None => panic!("builtin {name} failed: {:?}", Scene::load(name).err()),
        }
    }

    fn parse(src: &str) -> Result<Scene, SceneError> {
        Scene::from_toml_str(src, "test.toml")
    }

    /// Compares a scene's liquid mask with a predicate on (i, j).
    fn assert_mask(scene: &Scene, rule: impl Fn(usize, usize) -> bool) {
        let nx = scene.domain.cells_x;
        let ny = scene.cells_y();
        let mask = scene.liquid_cells();
        assert_eq!(mask.len(), nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                assert_eq!(
                    mask[j * nx + i],
                    rule(i, j),
                    "{} cell ({i}, {j})",
                    scene.name
                );
            }
        }
    }

    fn count(mask: &[bool]) -> usize {
        mask.iter().filter(|&&b| b).count()
    }

    #[test]
    fn builtins_parse_validate_and_are_listed_in_order() {
        let expected = [
            "hat",
            "tilted",
            "block",
            "shake",
            "sideways",
            "still",
            "dam-break",
            "standing-wave",
        ];
        assert_eq!(Scene::builtin_names(), expected);
        let source_names: Vec<&str> = BUILTIN_SOURCES.iter().map(|(n, _)| *n).collect();
        assert_eq!(source_names, expected);
        for name in expected {
            let src = Scene::builtin_source(name).expect("source");
            let scene = Scene::from_toml_str(src, &format!("builtin:{name}")).expect(name);
            assert_eq!(scene.name, name);
            assert!(!scene.description.is_empty(), "{name} has a description");
            assert!(
                src.trim_start().starts_with('#'),
                "{name} starts with comments"
            );
            assert_eq!(scene.method.name, MethodName::Flip);
            assert_eq!(scene.method.flip_ratio, 0.95);
            assert_eq!(Scene::load(name).expect(name), scene);
            assert_eq!(Scene::load(&format!("builtin:{name}")).expect(name), scene);
            scene.validate("again").expect(name);
        }
        assert!(Scene::builtin("nope").is_none());
        assert!(Scene::builtin_source("nope").is_none());
    }

    #[test]
    fn builtins_round_trip_through_toml() {
        for &name in Scene::builtin_names() {
            let scene = builtin(name);
            let text = scene.to_toml_string();
            let again = Scene::from_toml_str(&text, "roundtrip.toml")
                .unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
            assert_eq!(again, scene, "{name}");
            assert_eq!(again.liquid_cells(), scene.liquid_cells(), "{name}");
            assert_eq!(again.to_toml_string(), text, "{name}");
        }
    }

    #[test]
    fn paper_scene_settings() {
        for name in ["hat", "tilted", "block", "shake", "sideways"] {
            let s = builtin(name);
            assert_eq!((s.domain.width, s.domain.height), (2.56, 2.56), "{name}");
            assert_eq!((s.domain.cells_x, s.cells_y()), (N, N), "{name}");
            assert!((s.dx() - 0.02).abs() < 1e-15);
            assert_eq!(s.time.dt, 0.033);
            assert_eq!(s.particles.per_cell, 4);
            assert_eq!(s.physics.density, 997.0);
            let frames = (s.time.duration / s.time.dt).round();
            let want = if name == "sideways" { 300.0 } else { 900.0 };
            assert_eq!(frames, want, "{name}");
        }
        assert_eq!(builtin("sideways").physics.gravity, [15.0, -9.8]);
        let shake = builtin("shake").physics.shake.expect("shake");
        assert_eq!((shake.amplitude, shake.period), ([2.0, 0.0], 2.0));
    }

    #[test]
    fn hat_matches_paper_state_a() {
        let s = builtin("hat");
        assert_mask(&s, |i, j| {
            (i < N / 2 && 2 * j <= i + N / 2) || (i >= N / 2 && 2 * j <= 3 * N / 2 - i)
        });
    }

    #[test]
    fn tilted_matches_paper_state_b() {
        let s = builtin("tilted");
        assert_mask(&s, |i, j| i + j < 3 * N / 4);
        assert_eq!(count(&s.liquid_cells()), 4656);
        // shake and sideways start from the same state
        assert_eq!(builtin("shake").liquid_cells(), s.liquid_cells());
        assert_eq!(builtin("sideways").liquid_cells(), s.liquid_cells());
        assert!(
            !s.solid_cells().contains(&true),
            "walls are not solid cells"
        );
    }

    #[test]
    fn block_matches_paper_state_c() {
        let s = builtin("block");
        assert_mask(&s, |i, j| {
            (N / 4..3 * N / 4).contains(&i) && (N / 8..5 * N / 8).contains(&j)
        });
        assert_eq!(count(&s.liquid_cells()), 64 * 64);
    }

    #[test]
    fn other_builtins_rasterise_as_described() {
        let dam = builtin("dam-break");
        assert_eq!((dam.domain.cells_x, dam.cells_y()), (160, 80));
        assert_mask(&dam, |i, j| i < 25 && j < 50);
        let wave = builtin("standing-wave");
        assert_eq!((wave.domain.cells_x, wave.cells_y()), (64, 64));
        assert_eq!(wave.time.dt, 0.01);
        let dx = wave.dx();
        assert_mask(&wave, |i, j| {
            let x = (i as f64 + 0.5) * dx;
            (j as f64 + 0.5) * dx <= 0.5 + 0.01 * (std::f64::consts::PI * x).cos()
        });
    }

    #[test]
    fn with_cells_x_keeps_physical_shapes() {
        let block = builtin("block").with_cells_x(64).expect("64");
        assert_eq!((block.cells_y(), block.dx()), (64, 0.04));
        assert_mask(&block, |i, j| (16..48).contains(&i) && (8..40).contains(&j));
        let tilted = builtin("tilted").with_cells_x(256).expect("256");
        assert_mask(&tilted, |i, j| i + j < 192);
        let hat = builtin("hat").with_cells_x(64).expect("64");
        let hat_dx = hat.dx();
        assert_mask(&hat, |i, j| {
            let (x, y) = ((i as f64 + 0.5) * hat_dx, (j as f64 + 0.5) * hat_dx);
            y <= (x / 2.0 + 0.645).min(1.935 - x / 2.0) + 1e-9
        });
        assert!(builtin("block").with_cells_x(0).is_err());
    }

    #[test]
    fn still_is_half_the_rows_at_any_resolution() {
        let still = builtin("still");
        for n in [2, 4, 10, 16, 64, 100, 128, 250, 256, 1000] {
            let s = still.with_cells_x(n).expect("n");
            assert_mask(&s, |_, j| j < n / 2);
        }
        // At odd n the middle row's centre lies exactly on the surface and
        // the inclusive test keeps it.
        for n in [1, 3, 63, 129] {
            let s = still.with_cells_x(n).expect("n");
            assert_mask(&s, |_, j| j <= n / 2);
        }
    }

    #[test]
    fn with_cells_x_rejects_fractional_height() {
        let dam = builtin("dam-break");
        let err = dam.with_cells_x(161).expect_err("80.5 rows").to_string();
        assert!(err.contains("whole number of cells"), "{err}");
        assert!(err.contains("dam-break"), "{err}");
        assert!(dam.with_cells_x(162).is_ok());
    }

    #[test]
    fn defaults_are_filled_in() {
        let s = Scene::from_toml_str(
            "[domain]\nwidth = 2\n[[liquid]]\nshape = \"wave\"\ndepth = 1\namplitude = 0\n",
            "some/dir/my-scene.toml",
        )
        .expect("minimal scene");
        assert_eq!(s.name, "my-scene");
        assert_eq!(s.description, "");
        assert_eq!(
            s.domain,
            Domain {
                width: 2.0,
                height: 2.0,
                cells_x: 128
            }
        );
        assert_eq!(s.time, TimeSettings::default());
        assert_eq!(
            (s.time.dt, s.time.duration, s.time.cfl, s.time.max_substeps),
            (0.033, 10.0, 1.0, 32)
        );
        assert_eq!(s.physics.gravity, [0.0, -9.81]);
        assert_eq!(s.physics.density, 997.0);
        assert!(s.physics.shake.is_none());
        assert_eq!(
            (s.particles.per_cell, s.particles.seed, s.particles.jitter),
            (4, 1, 0.25)
        );
        assert_eq!(
            (s.method.name, s.method.flip_ratio),
            (MethodName::Flip, 0.95)
        );
        assert_eq!(
            s.liquid,
            vec![Shape::Wave {
                depth: 1.0,
                amplitude: 0.0,
                mode: 1
            }]
        );
        assert!(s.solid.is_empty());
        assert_eq!(count(&s.liquid_cells()), 128 * 64);
    }

    #[test]
    fn solids_are_subtracted_from_liquid() {
        let s = parse(concat!(
            "[domain]\nwidth = 1\ncells_x = 10\n",
            "[[liquid]]\nshape = \"box\"\nmin = [0, 0]\nmax = [1, 0.5]\n",
            "[[solid]]\nshape = \"box\"\nmin = [0.4, 0]\nmax = [0.6, 0.2]\n",
        ))
        .expect("scene");
        let solid = s.solid_cells();
        let liquid = s.liquid_cells();
        for j in 0..10 {
            for i in 0..10 {
                let k = j * 10 + i;
                let in_solid = (4..6).contains(&i) && j < 2;
                assert_eq!(solid[k], in_solid, "solid ({i}, {j})");
                assert_eq!(liquid[k], j < 5 && !in_solid, "liquid ({i}, {j})");
            }
        }
    }

    #[test]
    fn acceleration_adds_shake() {
        let s = builtin("shake");
        let close =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12;
        assert!(close(s.acceleration_at(0.0), [0.0, -9.81]));
        assert!(close(s.acceleration_at(0.5), [2.0, -9.81]));
        assert!(close(s.acceleration_at(1.5), [-2.0, -9.81]));
        assert_eq!(builtin("sideways").acceleration_at(3.0), [15.0, -9.8]);
    }

    #[test]
    fn method_names_parse_and_display() {
        for m in MethodName::ALL {
            assert_eq!(m.to_string().parse::<MethodName>(), Ok(m));
        }
        assert_eq!(" APIC ".parse::<MethodName>(), Ok(MethodName::Apic));
        let err = "foo".parse::<MethodName>().expect_err("foo").to_string();
        for want in ["foo", "sl", "pic", "flip", "apic"] {
            assert!(err.contains(want), "{err}");
        }
        let names: Vec<String> = MethodName::ALL.iter().map(|m| m.to_string()).collect();
        assert_eq!(names, ["sl", "pic", "flip", "apic"]);
    }

    #[test]
    fn signed_distances() {
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        let bx = Shape::Box {
            min: [1.0, 1.0],
            max: [2.0, 3.0],
        };
        assert!(close(bx.signed_distance([5.0, 7.0], 1.0), 5.0)); // corner region (3, 4)
        assert!(close(bx.signed_distance([0.0, 0.0], 1.0), 2f64.sqrt()));
        assert!(close(bx.signed_distance([1.5, 4.0], 1.0), 1.0)); // above the top face
        assert!(close(bx.signed_distance([1.25, 2.0], 1.0), -0.25)); // nearest the left face
        assert!(close(bx.signed_distance([1.5, 1.0], 1.0), 0.0));
        let tri = Shape::Polygon {
            points: vec![[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]],
        };
        let rev = Shape::Polygon {
            points: vec![[0.0, 2.0], [2.0, 0.0], [0.0, 0.0]],
        };
        for t in [&tri, &rev] {
            assert!(close(t.signed_distance([2.0, 2.0], 1.0), 2f64.sqrt())); // hypotenuse
            assert!(close(t.signed_distance([0.5, 0.5], 1.0), -0.5)); // legs
            assert!(close(t.signed_distance([1.0, -1.0], 1.0), 1.0)); // below the bottom edge
            assert!(close(t.signed_distance([5.0, -4.0], 1.0), 5.0)); // vertex (2, 0)
            assert!(close(t.signed_distance([1.0, 1.0], 1.0), 0.0)); // on the hypotenuse
            assert!(t.contains([1.0, 1.0], 1.0, 0.0));
            assert!(!t.contains([1.0, 1.01], 1.0, 0.001));
        }
        let c = Shape::Circle {
            center: [1.0, 2.0],
            radius: 0.5,
        };
        assert!(close(c.signed_distance([1.0, 2.0], 1.0), -0.5));
        assert!(close(c.signed_distance([4.0, 6.0], 1.0), 4.5));
        assert!(close(c.signed_distance([1.3, 2.4], 1.0), 0.0));
        let w = Shape::Wave {
            depth: 0.5,
            amplitude: 0.1,
            mode: 2,
        };
        assert!(close(w.signed_distance([0.0, 0.0], 2.0), -0.6));
        assert!(close(w.signed_distance([1.0, 0.7], 2.0), 0.3)); // cos(pi) = -1
        assert!(close(w.signed_distance([0.5, 0.4], 2.0), -0.1)); // cos(pi / 2) = 0
        assert!(close(w.signed_distance([2.0, 0.6], 2.0), 0.0)); // cos(2 pi) = 1
        let domain = Domain {
            width: 2.0,
            height: 1.0,
            cells_x: 4,
        };
        assert_eq!(w.bounding_box(&domain), ([0.0, 0.0], [2.0, 0.6]));
        assert_eq!(tri.bounding_box(&domain), ([0.0, 0.0], [2.0, 2.0]));
        assert_eq!(c.bounding_box(&domain), ([0.5, 1.5], [1.5, 2.5]));
    }

    macro_rules! block_liquid {
        () => {
            "[[liquid]]\nshape = \"box\"\nmin = [0.64, 0.32]\nmax = [1.92, 1.6]\n"
        };
    }

    macro_rules! with_block {
        ($($s:expr),*) => {
            concat!($($s,)* "[domain]\nwidth = 2.56\n", block_liquid!())
        };
    }

    #[test]
    fn the_base_of_the_bad_input_table_is_valid() {
        parse(with_block!()).expect("base");
    }

    #[test]
    fn bad_input_is_reported_clearly() {
        let cases: &[(&str, &str, &[&str])] = &[
            ("malformed", "[domain\nwidth = 2.56\n", &["line", "column"]),
            (
                "unknown top-level key",
                with_block!("colour = \"blue\"\n"),
                &["colour", "line"],
            ),
            (
                "unknown key in [time]",
                with_block!("[time]\ndtt = 0.1\n"),
                &["dtt", "line"],
            ),
            (
                "unknown key in a shape",
                "[domain]\nwidth = 2.56\n[[liquid]]\nshape = \"circle\"\ncenter = [1, 1]\nradius = 0.3\ncolour = 1\n",
                &["colour"],
            ),
            (
                "unknown shape kind",
                "[domain]\nwidth = 2.56\n[[liquid]]\nshape = \"triangle\"\n",
                &["triangle", "box", "polygon", "circle", "wave"],
            ),
            ("missing width", "[domain]\ncells_x = 4\n[[liquid]]\nshape = \"wave\"\ndepth = 1\namplitude = 0\n", &["width"]),
            ("missing liquid", "[domain]\nwidth = 2.56\n", &["liquid"]),
            ("dt = 0", with_block!("[time]\ndt = 0\n"), &["time.dt = 0", "(0, 1]"]),
            ("dt = -1", with_block!("[time]\ndt = -1\n"), &["time.dt = -1"]),
            ("dt = nan", with_block!("[time]\ndt = nan\n"), &["time.dt = NaN"]),
            ("dt = 2", with_block!("[time]\ndt = 2\n"), &["time.dt = 2"]),
            ("duration = inf", with_block!("[time]\nduration = inf\n"), &["time.duration = inf"]),
            ("cfl = 0", with_block!("[time]\ncfl = 0\n"), &["time.cfl = 0", "(0, 10]"]),
            ("max_substeps = 0", with_block!("[time]\nmax_substeps = 0\n"), &["time.max_substeps = 0"]),
            ("cells_x = 0", concat!("[domain]\nwidth = 2.56\ncells_x = 0\n", block_liquid!()), &["domain.cells_x = 0", "at least 1"]),
            ("cells_x = -1", concat!("[domain]\nwidth = 2.56\ncells_x = -1\n", block_liquid!()), &["-1", "line"]),
            ("width = 0", concat!("[domain]\nwidth = 0\n", block_liquid!()), &["domain.width = 0"]),
            ("density -1", with_block!("[physics]\ndensity = -1\n"), &["physics.density = -1"]),
            ("gravity inf", with_block!("[physics]\ngravity = [0, inf]\n"), &["physics.gravity = [0, inf]"]),
            ("shake period 0", with_block!("[physics.shake]\namplitude = [1, 0]\nperiod = 0\n"), &["physics.shake.period = 0"]),
            ("shake without period", with_block!("[physics.shake]\namplitude = [1, 0]\n"), &["period"]),
            ("per_cell = 3", with_block!("[particles]\nper_cell = 3\n"), &["particles.per_cell = 3", "1, 4, 9 or 16"]),
            ("jitter 2", with_block!("[particles]\njitter = 2\n"), &["particles.jitter = 2", "[0, 1]"]),
            ("flip_ratio 1.5", with_block!("[method]\nflip_ratio = 1.5\n"), &["method.flip_ratio = 1.5", "[0, 1]"]),
            ("method foo", with_block!("[method]\nname = \"foo\"\n"), &["foo", "`sl`", "`pic`", "`flip`", "`apic`"]),
            (
                "liquid outside",
                "[domain]\nwidth = 2.56\n[[liquid]]\nshape = \"box\"\nmin = [0.64, 0.32]\nmax = [3.0, 1.6]\n",
                &["liquid[0]", "0.44 m outside the domain"],
            ),
            (
                "second liquid outside",
                concat!("[domain]\nwidth = 2.56\n", block_liquid!(), "[[liquid]]\nshape = \"circle\"\ncenter = [0.1, 1]\nradius = 0.3\n"),
                &["liquid[1]", "circle", "0.2 m outside"],
            ),
            (
                "wave above the lid",
                "[domain]\nwidth = 1\nheight = 0.5\n[[liquid]]\nshape = \"wave\"\ndepth = 0.5\namplitude = 0.1\n",
                &["liquid[0]", "wave", "0.1 m outside"],
            ),
            ("empty liquid", "liquid = []\n[domain]\nwidth = 2.56\n", &["liquid = []", "no liquid"]),
            (
                "tiny circle",
                "[domain]\nwidth = 2.56\n[[liquid]]\nshape = \"circle\"\ncenter = [1.0, 1.0]\nradius = 0.001\n",
                &["scene has no liquid cells at dx = 0.02 m", "128 x 128"],
            ),
            (
                "liquid all inside a solid",
                concat!(with_block!(), "[[solid]]\nshape = \"box\"\nmin = [0.5, 0.2]\nmax = [2.0, 2.0]\n"),
                &["no liquid cells"],
            ),
            ("grid too large", concat!("[domain]\nwidth = 2.56\ncells_x = 100000\n", block_liquid!()), &["bytes", "100000 x 100000", "16 GiB"]),
            ("memory too large", concat!("[domain]\nwidth = 2.56\ncells_x = 6000\n[particles]\nper_cell = 16\n", block_liquid!()), &["bytes", "36000000 cells"]),
            (
                "height not a multiple of dx",
                "[domain]\nwidth = 1\nheight = 0.55\ncells_x = 10\n[[liquid]]\nshape = \"box\"\nmin = [0, 0]\nmax = [0.5, 0.3]\n",
                &["domain.height = 0.55", "whole number of cells", "dx = width/cells_x = 0.1 m", "height/dx = 5.5", "cells_x = 20", "0.5 or 0.6"],
            ),
            ("polygon with two points", "[domain]\nwidth = 2\n[[liquid]]\nshape = \"polygon\"\npoints = [[0, 0], [1, 1]]\n", &["liquid[0].points", "at least 3"]),
            ("polygon with zero area", "[domain]\nwidth = 2\n[[liquid]]\nshape = \"polygon\"\npoints = [[0, 0], [1, 1], [2, 2]]\n", &["liquid[0].points", "non-zero area"]),
            ("polygon with nan", "[domain]\nwidth = 2\n[[liquid]]\nshape = \"polygon\"\npoints = [[0, 0], [1, nan], [0, 1]]\n", &["liquid[0].points[1] = [1, NaN]", "finite"]),
            ("bow-tie polygon", "[domain]\nwidth = 2\n[[liquid]]\nshape = \"polygon\"\npoints = [[0, 0], [1, 1], [1, 0], [0, 1]]\n", &["liquid[0].points", "simple", "intersect"]),
            ("polygon folding back", "[domain]\nwidth = 2\n[[liquid]]\nshape = \"polygon\"\npoints = [[0, 0], [1, 0], [1, 1], [1, 0.5], [0, 1]]\n", &["simple"]),
            ("repeated point", "[domain]\nwidth = 2\n[[liquid]]\nshape = \"polygon\"\npoints = [[0, 0], [1, 0], [1, 0], [0, 1]]\n", &["liquid[0].points[1]", "repeats"]),
            ("circle radius 0", "[domain]\nwidth = 2\n[[liquid]]\nshape = \"circle\"\ncenter = [1, 1]\nradius = 0\n", &["liquid[0].radius = 0"]),
            ("box min >= max", "[domain]\nwidth = 2\n[[liquid]]\nshape = \"box\"\nmin = [1, 1]\nmax = [1.5, 0.5]\n", &["liquid[0].max = [1.5, 0.5]", "greater than min = [1, 1]"]),
            ("wave mode 0", "[domain]\nwidth = 2\n[[liquid]]\nshape = \"wave\"\ndepth = 1\namplitude = 0\nmode = 0\n", &["liquid[0].mode = 0"]),
            ("solid wave", concat!(with_block!(), "[[solid]]\nshape = \"wave\"\ndepth = 0.1\namplitude = 0\n"), &["solid[0].shape", "only allowed for liquid"]),
        ];
        for (label, src, wants) in cases {
            let err = match parse(src) {
                Ok(_) => panic!("{label}: accepted\n{src}"),
                Err(e) => e.to_string(),
            };
            if std::env::var_os("SHOW_ERRORS").is_some() {
                println!("--- {label}\n{err}");
            }
            assert!(err.starts_with("test.toml: "), "{label}: {err}");
            for want in *wants {
                assert!(err.contains(want), "{label}: `{want}` not in:\n{err}");
            }
        }
    }

    #[test]
    fn load_reports_unknown_names_and_unreadable_files() {
        let err = Scene::load("no-such-scene")
            .expect_err("unknown")
            .to_string();
        for name in Scene::builtin_names() {
            assert!(err.contains(name), "{err}");
        }
        assert!(err.contains("no-such-scene"), "{err}");
        let dir = std::env::temp_dir();
        let dir_str = dir.to_string_lossy().into_owned();
        let err = Scene::load(&dir_str).expect_err("directory");
        assert!(matches!(err, SceneError::Io { .. }), "{err}");
        assert!(err.to_string().contains(&dir_str), "{err}");

        let path = dir.join(format!("wavetank-scene-test-{}.toml", std::process::id()));
        let src = Scene::builtin_source("block")
            .expect("block")
            .replace("name = \"block\"\n", "");
        std::fs::write(&path, src).expect("write temp file");
        let path_str = path.to_string_lossy().into_owned();
        let loaded = Scene::load(&path_str);
        std::fs::write(&path, "[time]\ndt = 0\n").expect("write temp file");
        let bad = Scene::load(&path_str);
        let _ = std::fs::remove_file(&path);
        let loaded = loaded.expect("file loads");
        assert_eq!(
            loaded.name,
            format!("wavetank-scene-test-{}", std::process::id())
        );
        assert_eq!(loaded.liquid_cells(), builtin("block").liquid_cells());
        let bad = bad.expect_err("bad file").to_string();
        assert!(bad.starts_with(&path_str), "{bad}");
    }

    #[test]
    fn no_panics_on_truncated_or_odd_input() {
        for &name in Scene::builtin_names() {
            let src = Scene::builtin_source(name).expect("source");
            for (k, _) in src.char_indices() {
                let _ = Scene::from_toml_str(&src[..k], "cut.toml");
            }
        }
        let odd = [
            "",
            "[domain]\nwidth = 1e308\ncells_x = 1\n[[liquid]]\nshape = \"wave\"\ndepth = 0\namplitude = 0\n",
            "[domain]\nwidth = 1e-300\nheight = 1\ncells_x = 9223372036854775807\n[[liquid]]\nshape = \"circle\"\ncenter = [0, 0]\nradius = 1\n",
            "[domain]\nwidth = 5e-324\ncells_x = 4\n[[liquid]]\nshape = \"circle\"\ncenter = [0, 0]\nradius = 1\n",
            "[domain]\nwidth = 1\n[particles]\nseed = -1\n[[liquid]]\nshape = \"circle\"\ncenter = [0.5, 0.5]\nradius = 0.1\n",
            "[domain]\nwidth = 1\n[[liquid]]\nshape = \"polygon\"\npoints = []\n",
            "[domain]\nwidth = 1\n[[liquid]]\nshape = \"wave\"\ndepth = 0.1\namplitude = 0.5\nmode = 4294967295\n",
        ];
        for src in odd {
            let _ = parse(src);
        }
        // Scenes built in code without validation must not panic either.
        let mut s = builtin("hat");
        s.domain.cells_x = usize::MAX;
        assert!(s.liquid_cells().is_empty());
        s.domain.cells_x = 0;
        assert!(s.liquid_cells().is_empty());
        assert!(s.validate("code").is_err());
        s.particles.seed = u64::MAX;
        s.domain.cells_x = 128;
        assert!(s.validate("code").is_err());
        assert!(s.to_toml_string().starts_with('#'));
        s.liquid = vec![Shape::Polygon { points: vec![] }];
        assert!(!s.liquid_cells().contains(&true));
    }
}
