//! `wavetank info`: the GPU adapters wgpu finds and the limits that bound the grid.

use super::CmdError;
use clap::Args;
use std::process::ExitCode;
use wavetank::gpu::context::{self, AdapterChoice};

/// Arguments of `wavetank info`.
#[derive(Args, Debug)]
pub struct InfoArgs {}

/// `wavetank info`
pub fn execute(_a: InfoArgs) -> Result<ExitCode, CmdError> {
    let adapters = context::enumerate();
    let lim = wgpu::Limits::default();
    println!(
        "wavetank requests wgpu::Limits::default() on every adapter: max_storage_buffer_binding_size = {} MiB, max_compute_workgroups_per_dimension = {}, max_storage_buffers_per_shader_stage = {}",
        lim.max_storage_buffer_binding_size >> 20,
        lim.max_compute_workgroups_per_dimension,
        lim.max_storage_buffers_per_shader_stage
    );
    println!(
        "largest square grid within those limits: {0}x{0} (the u-face field is the largest grid buffer); at most {1} particles (APIC matrices, 16 bytes each)",
        context::largest_square(&lim),
        context::max_particles(&lim)
    );
    if adapters.is_empty() {
        println!(
            "no GPU adapters found (for lavapipe: apt-get install mesa-vulkan-drivers libvulkan1)"
        );
        println!("--backend auto runs on the CPU");
        return Ok(ExitCode::SUCCESS);
    }
    println!("{} adapter(s):", adapters.len());
    for (n, a) in adapters.iter().enumerate() {
        println!(
            "  [{n}] {} — {} {}, driver: {}",
            a.name,
            a.backend,
            a.device_type,
            if a.driver.is_empty() { "?" } else { &a.driver }
        );
        println!(
            "      kind: {}; timestamp queries: {}",
            if a.software {
                "software (used only with --adapter lavapipe or WAVETANK_ADAPTER=lavapipe)"
            } else {
                "hardware"
            },
            if a.timestamps { "yes" } else { "no" }
        );
        println!(
            "      adapter limits: max_storage_buffer_binding_size = {} MiB, max_compute_workgroups_per_dimension = {}",
            a.adapter_max_binding >> 20,
            a.adapter_max_workgroups
        );
    }
    let auto = match context::GpuContext::new(&AdapterChoice::Hardware) {
        Ok(c) => format!("--backend auto uses {} (hardware)", c.adapter.name),
        Err(_) => "--backend auto runs on the CPU (no hardware adapter)".to_string(),
    };
    println!("{auto}");
    println!(
        "GPU backend: every stage of a step and the frame's measures run on the device (no host fallback)"
    );
    Ok(ExitCode::SUCCESS)
}
