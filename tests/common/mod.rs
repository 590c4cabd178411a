//! Helpers shared by the integration tests.
#![allow(dead_code)]

use wavetank::{FrameMetrics, Method, Scene, SimConfig, Simulation};

/// A built-in scene at `cells` cells along x.
pub fn scene(name: &str, cells: Option<usize>) -> Scene {
    let s = Scene::builtin(name).expect("built-in scene");
    match cells {
        Some(n) => s.with_cells_x(n).expect("resolution"),
        None => s,
    }
}

/// The scene's settings with a method and a substep cap.
pub fn config(scene: &Scene, method: Method, max_substeps: u32) -> SimConfig {
    let mut c = SimConfig::from_scene(scene);
    c.method = method;
    c.max_substeps = max_substeps;
    c.threads = 2;
    c
}

/// Runs `frames` frames and returns every frame's metrics (frame 0 first).
pub fn run(scene: &Scene, cfg: SimConfig, frames: u64) -> (Simulation, Vec<FrameMetrics>) {
    let mut sim = Simulation::new(scene, cfg).expect("simulation");
    let mut out = vec![sim.measure_now()];
    for _ in 0..frames {
        out.push(sim.step_frame());
    }
    (sim, out)
}

/// All four methods.
pub const METHODS: [Method; 4] = [Method::Sl, Method::Pic, Method::Flip, Method::Apic];
