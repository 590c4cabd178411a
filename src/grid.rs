//! The MAC grid: sizes, flat row-major fields, face velocities, cell kinds.
//!
//! Staggering follows Bridson, *Fluid Simulation for Computer Graphics* (2nd ed.), §2.4,
//! written as per-field origin offsets (the incremental-fluids way):
//!
//! | field      | shape          | sample `(i, j)` sits at (m)          |
//! |------------|----------------|--------------------------------------|
//! | cell (`p`, `phi`, kinds) | `nx × ny`      | `((i + ½)·dx, (j + ½)·dx)` |
//! | `u`        | `(nx+1) × ny`  | `(i·dx, (j + ½)·dx)`                 |
//! | `v`        | `nx × (ny+1)`  | `((i + ½)·dx, j·dx)`                 |
//!
//! `i` runs along x, `j` along y (up); `j = 0` is the floor. Index = `j·w + i`.

/// Grid dimensions and cell size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSize {
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Cell edge length (m).
    pub dx: f32,
}

impl GridSize {
    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.nx * self.ny
    }
    /// Domain width (m).
    pub fn width(&self) -> f32 {
        self.nx as f32 * self.dx
    }
    /// Domain height (m).
    pub fn height(&self) -> f32 {
        self.ny as f32 * self.dx
    }
    /// Flat index of cell `(i, j)`.
    #[inline]
    pub fn cell(&self, i: usize, j: usize) -> usize {
        j * self.nx + i
    }
    /// Flat index of the u face `(i, j)` (left face of cell `(i, j)`).
    #[inline]
    pub fn uidx(&self, i: usize, j: usize) -> usize {
        j * (self.nx + 1) + i
    }
    /// Flat index of the v face `(i, j)` (bottom face of cell `(i, j)`).
    #[inline]
    pub fn vidx(&self, i: usize, j: usize) -> usize {
        j * self.nx + i
    }
}

/// Where a staggered field's sample `(0, 0)` sits, in cells.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stagger {
    /// x offset (cells).
    pub ox: f32,
    /// y offset (cells).
    pub oy: f32,
}

/// Cell-centred samples.
pub const CENTRE: Stagger = Stagger { ox: 0.5, oy: 0.5 };
/// u-face samples.
pub const U_FACE: Stagger = Stagger { ox: 0.0, oy: 0.5 };
/// v-face samples.
pub const V_FACE: Stagger = Stagger { ox: 0.5, oy: 0.0 };

/// A flat, row-major 2D array with explicit `(i, j)` access.
#[derive(Clone, Debug, PartialEq)]
pub struct Field2<T> {
    /// Samples along x.
    pub w: usize,
    /// Samples along y.
    pub h: usize,
    /// `w·h` values, index `j·w + i`.
    pub data: Vec<T>,
}

impl<T: Copy> Field2<T> {
    /// A `w × h` field filled with `value`.
    pub fn new(w: usize, h: usize, value: T) -> Self {
        Field2 {
            w,
            h,
            data: vec![value; w * h],
        }
    }
    /// Value at `(i, j)`.
    #[inline]
    pub fn at(&self, i: usize, j: usize) -> T {
        self.data[j * self.w + i]
    }
    /// Sets `(i, j)`.
    #[inline]
    pub fn set(&mut self, i: usize, j: usize, value: T) {
        self.data[j * self.w + i] = value;
    }
    /// Fills every sample.
    pub fn fill(&mut self, value: T) {
        self.data.iter_mut().for_each(|x| *x = value);
    }
}

/// What a cell holds this step.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CellKind {
    /// Empty: pressure is 0 (Dirichlet).
    Air = 0,
    /// Liquid: a pressure unknown.
    Liquid = 1,
    /// Static solid: faces touching it have zero normal velocity (Neumann).
    Solid = 2,
}

/// Face velocities on the MAC grid (m/s).
#[derive(Clone, Debug, PartialEq)]
pub struct MacVel {
    /// x components on the u faces, `(nx+1) × ny`.
    pub u: Field2<f32>,
    /// y components on the v faces, `nx × (ny+1)`.
    pub v: Field2<f32>,
}

impl MacVel {
    /// A zero velocity field for `g`.
    pub fn zeros(g: &GridSize) -> Self {
        MacVel {
            u: Field2::new(g.nx + 1, g.ny, 0.0),
            v: Field2::new(g.nx, g.ny + 1, 0.0),
        }
    }
}

/// A rectangle of cells `[i0, i1) × [j0, j1)`: the part of the grid a step works on.
///
/// Every per-cell stage is restricted to the liquid's bounding region plus a band, so a
/// small body of water in a large box costs in proportion to the water.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Region {
    /// First cell column.
    pub i0: usize,
    /// One past the last column.
    pub i1: usize,
    /// First cell row.
    pub j0: usize,
    /// One past the last row.
    pub j1: usize,
}

impl Region {
    /// The whole grid.
    pub fn full(g: &GridSize) -> Self {
        Region {
            i0: 0,
            i1: g.nx,
            j0: 0,
            j1: g.ny,
        }
    }
    /// Grows by `m` cells on every side, clamped to the grid.
    pub fn dilate(&self, m: usize, g: &GridSize) -> Self {
        Region {
            i0: self.i0.saturating_sub(m),
            i1: (self.i1 + m).min(g.nx),
            j0: self.j0.saturating_sub(m),
            j1: (self.j1 + m).min(g.ny),
        }
    }
    /// Smallest region holding both.
    pub fn union(&self, o: &Region) -> Self {
        Region {
            i0: self.i0.min(o.i0),
            i1: self.i1.max(o.i1),
            j0: self.j0.min(o.j0),
            j1: self.j1.max(o.j1),
        }
    }
    /// Cells in the region.
    pub fn cells(&self) -> usize {
        (self.i1 - self.i0) * (self.j1 - self.j0)
    }
    /// Whether `(i, j)` lies inside.
    pub fn contains(&self, i: usize, j: usize) -> bool {
        i >= self.i0 && i < self.i1 && j >= self.j0 && j < self.j1
    }
}
