//! # wavetank
//!
//! A 2D liquid simulator for graphics: a MAC grid with semi-Lagrangian, PIC, FLIP and APIC
//! advection, particle level sets and a ghost-fluid pressure solve, reproducing and
//! improving on *Implementation and comparison of grid-based fluid animation with the
//! Semi-Lagrangian and PIC methods* (2018).
//!
//! The step is written once in [`sim`] as named stages over the [`backend::Backend`]
//! trait; [`cpu::CpuBackend`] is the reference implementation.
//!
//! ```no_run
//! use wavetank::{Scene, SimConfig, Simulation};
//! let scene = Scene::builtin("tilted").unwrap();
//! let mut sim = Simulation::new(&scene, SimConfig::from_scene(&scene)).unwrap();
//! let first = sim.measure_now();
//! let next = sim.step_frame();
//! println!("volume {} -> {} m²", first.m.volume, next.m.volume);
//! ```

#![warn(missing_docs)]

pub mod backend;
pub mod bench;
pub mod charts;
pub mod compare;
pub mod cpu;
pub mod failure;
pub mod gpu;
pub mod grid;
pub mod metrics;
pub mod pool;
pub mod render;
pub mod run;
pub mod scene;
pub mod series;
pub mod sim;
pub mod stability;
pub mod state;
pub mod surge_front;
pub mod sweep;
pub mod view;
pub mod volume_control;

pub use scene::{MethodName as Method, Scene, SceneError};
pub use sim::{FrameMetrics, SimConfig, Simulation};
