//! The host-side copy of everything a step needs: what `upload`/`download` move between
//! backends.

use crate::grid::{CellKind, Field2, GridSize, MacVel};

/// Particles as struct-of-arrays (maps 1:1 to storage buffers).
///
/// Positions are in metres; velocities in m/s. Marker particles (`sl`) carry no velocity:
/// `vx`/`vy` are then empty. `c` is APIC's affine matrix (Jiang et al. 2015) as
/// `[du/dx, du/dy, dv/dx, dv/dy]` (1/s), allocated only for `apic`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Particles {
    /// x positions (m).
    pub x: Vec<f32>,
    /// y positions (m).
    pub y: Vec<f32>,
    /// x velocities (m/s); empty for markers.
    pub vx: Vec<f32>,
    /// y velocities (m/s); empty for markers.
    pub vy: Vec<f32>,
    /// APIC affine rows `[cux, cuy, cvx, cvy]` (1/s); empty unless APIC.
    pub c: [Vec<f32>; 4],
}

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }
    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
    /// Whether the particles carry velocities (PIC, FLIP, APIC).
    pub fn has_velocity(&self) -> bool {
        !self.vx.is_empty()
    }
    /// Whether the particles carry APIC affine matrices.
    pub fn has_affine(&self) -> bool {
        !self.c[0].is_empty()
    }
}

/// Everything that defines the simulation at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// Grid dimensions.
    pub grid: GridSize,
    /// Simulated time (s).
    pub time: f64,
    /// Face velocities (m/s), extrapolated into the air band.
    pub vel: MacVel,
    /// Signed distance to the liquid surface at cell centres (m), negative in liquid.
    pub phi: Field2<f32>,
    /// Cell kinds of the current step.
    pub kinds: Field2<CellKind>,
    /// Pressure at cell centres (Pa); 0 in air.
    pub pressure: Field2<f32>,
    /// Static solid cells from the scene (box walls are the domain border, not cells).
    pub solid: Field2<bool>,
    /// Liquid particles or `sl` markers.
    pub particles: Particles,
}

impl State {
    /// An empty state for a grid (no particles, zero velocity, all air).
    pub fn empty(grid: GridSize) -> Self {
        let far = (grid.nx + grid.ny) as f32 * grid.dx;
        State {
            grid,
            time: 0.0,
            vel: MacVel::zeros(&grid),
            phi: Field2::new(grid.nx, grid.ny, far),
            kinds: Field2::new(grid.nx, grid.ny, CellKind::Air),
            pressure: Field2::new(grid.nx, grid.ny, 0.0),
            solid: Field2::new(grid.nx, grid.ny, false),
            particles: Particles::default(),
        }
    }
    /// Whether the scene has solid cells beyond the box walls.
    pub fn has_solid_cells(&self) -> bool {
        self.solid.data.iter().any(|&s| s)
    }
}
