//! Adapter choice, device creation and the limits that bound the grid size.
//!
//! Hardware adapters (discrete, integrated, virtual GPUs) are preferred; a software
//! rasteriser (Mesa's lavapipe/llvmpipe, `DeviceType::Cpu`) is used only when asked for,
//! with `--adapter lavapipe` or `WAVETANK_ADAPTER=lavapipe`, because it is slower than the
//! native CPU backend. The device is requested with `wgpu::Limits::default()` so a run that
//! works on one adapter works on every WebGPU-conformant one; timestamp queries are enabled
//! when the adapter has them (optional).

use std::sync::{Arc, Mutex};

/// Environment variable that selects an adapter like `--adapter`.
pub const ADAPTER_ENV: &str = "WAVETANK_ADAPTER";

/// Workgroup edge of the 2D grid kernels (threads per axis).
pub const GRID_WG: u32 = 8;
/// Threads per workgroup of the 1D kernels (particles, reductions).
pub const LINEAR_WG: u32 = 64;

/// Seconds of one device wait before [`GpuContext::wait`] prints a note and waits on.
pub const WAIT_SLICE_S: u64 = 60;
/// The environment variable that sets [`device_timeout`] (whole seconds, ≥ 1).
pub const DEVICE_TIMEOUT_ENV: &str = "WAVETANK_DEVICE_TIMEOUT_S";
/// Default of [`device_timeout`]: 30 minutes.
pub const DEFAULT_DEVICE_TIMEOUT_S: u64 = 1800;

/// How long [`GpuContext::wait`] waits for one submission in all before it calls the
/// device hung (s): `WAVETANK_DEVICE_TIMEOUT_S` if it is set and valid, else
/// [`DEFAULT_DEVICE_TIMEOUT_S`] (an invalid value is named on stderr); read once per process.
pub fn device_timeout() -> u64 {
    static TIMEOUT: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *TIMEOUT.get_or_init(|| {
        let v = std::env::var(DEVICE_TIMEOUT_ENV).ok();
        parse_device_timeout(v.as_deref()).unwrap_or_else(|msg| {
            eprintln!("wavetank: {msg}; using {DEFAULT_DEVICE_TIMEOUT_S} s");
            DEFAULT_DEVICE_TIMEOUT_S
        })
    })
}

/// [`device_timeout`]'s value from the variable's text (`None`: unset → the default).
pub fn parse_device_timeout(v: Option<&str>) -> Result<u64, String> {
    match v {
        None => Ok(DEFAULT_DEVICE_TIMEOUT_S),
        Some(t) => match t.trim().parse::<u64>() {
            Ok(n) if n >= 1 => Ok(n),
            _ => Err(format!(
                "ignoring {DEVICE_TIMEOUT_ENV}={t:?} (allowed: whole seconds, at least 1)"
            )),
        },
    }
}

/// Which adapter to use.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum AdapterChoice {
    /// The first hardware adapter (discrete before integrated before virtual); never software.
    Hardware,
    /// Mesa's software Vulkan (lavapipe / llvmpipe) or any `DeviceType::Cpu` adapter.
    Software,
    /// The first adapter whose name contains this text (case-insensitive).
    Named(String),
}

impl AdapterChoice {
    /// Parses `--adapter` / `WAVETANK_ADAPTER`: `hardware` | `gpu` | `lavapipe` | `software`
    /// | `cpu` | any other text (a name filter).
    pub fn parse(s: &str) -> AdapterChoice {
        match s.trim().to_ascii_lowercase().as_str() {
            "" | "hardware" | "gpu" | "auto" => AdapterChoice::Hardware,
            "lavapipe" | "llvmpipe" | "software" | "cpu" => AdapterChoice::Software,
            other => AdapterChoice::Named(other.to_string()),
        }
    }

    /// The explicit choice if given, else `WAVETANK_ADAPTER`, else hardware.
    pub fn resolve(explicit: Option<&str>) -> AdapterChoice {
        match explicit {
            Some(s) => AdapterChoice::parse(s),
            None => match std::env::var(ADAPTER_ENV) {
                Ok(s) => AdapterChoice::parse(&s),
                Err(_) => AdapterChoice::Hardware,
            },
        }
    }
}

/// Why no GPU context could be made.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No adapter matched the choice.
    #[error("no {wanted} GPU adapter found; adapters present: {found}")]
    NoAdapter {
        /// What was asked for.
        wanted: String,
        /// The adapters present, or "none".
        found: String,
    },
    /// The adapter refused the device.
    #[error("adapter {adapter} refused a device with default limits: {msg}")]
    Device {
        /// Adapter name.
        adapter: String,
        /// The error.
        msg: String,
    },
    /// The grid or particle count does not fit the device limits.
    #[error("{what} needs {need} bytes in one storage buffer, over the limit max_storage_buffer_binding_size = {limit} bytes; the largest square grid that fits is {largest}x{largest}")]
    TooLarge {
        /// Which buffer.
        what: String,
        /// Bytes needed.
        need: u64,
        /// The limit.
        limit: u64,
        /// Largest square grid.
        largest: usize,
    },
    /// The grid needs more workgroups than the device allows.
    #[error("a {nx}x{ny} grid needs {groups} workgroups along one axis, over max_compute_workgroups_per_dimension = {limit}; the largest square grid that fits is {largest}x{largest}")]
    TooManyWorkgroups {
        /// Cells along x.
        nx: usize,
        /// Cells along y.
        ny: usize,
        /// Workgroups needed.
        groups: u64,
        /// The limit.
        limit: u32,
        /// Largest square grid.
        largest: usize,
    },
    /// A validation error, out-of-memory or a lost device while running.
    #[error("GPU failure: {0}")]
    Fault(String),
}

impl GpuError {
    /// Whether the request cannot be met on this machine — no adapter of the kind or name
    /// asked for, or a grid over the device's limits — so the command line is what must
    /// change (bad input, exit 2), as against a device that fails while it is being set up
    /// or run (exit 1).
    pub fn is_unmet_request(&self) -> bool {
        matches!(
            self,
            GpuError::NoAdapter { .. }
                | GpuError::TooLarge { .. }
                | GpuError::TooManyWorkgroups { .. }
        )
    }
}

/// One adapter as `wavetank info` shows it.
#[derive(Clone, Debug)]
pub struct AdapterSummary {
    /// Adapter name.
    pub name: String,
    /// Graphics API backend (Vulkan, Metal, ...).
    pub backend: String,
    /// Discrete, integrated, virtual, CPU (software) or other.
    pub device_type: String,
    /// Driver name and version.
    pub driver: String,
    /// Whether it is a software rasteriser.
    pub software: bool,
    /// Whether it has timestamp queries.
    pub timestamps: bool,
    /// Its `max_storage_buffer_binding_size` (bytes).
    pub adapter_max_binding: u64,
    /// Its `max_compute_workgroups_per_dimension`.
    pub adapter_max_workgroups: u32,
}

/// Whether an adapter is a software rasteriser.
pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    let n = info.name.to_ascii_lowercase();
    info.device_type == wgpu::DeviceType::Cpu || n.contains("llvmpipe") || n.contains("lavapipe")
}

fn summary(a: &wgpu::Adapter) -> AdapterSummary {
    let info = a.get_info();
    let lim = a.limits();
    AdapterSummary {
        name: info.name.clone(),
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: format!("{} {}", info.driver, info.driver_info)
            .trim()
            .to_string(),
        software: is_software(&info),
        timestamps: a.features().contains(wgpu::Features::TIMESTAMP_QUERY),
        adapter_max_binding: lim.max_storage_buffer_binding_size,
        adapter_max_workgroups: lim.max_compute_workgroups_per_dimension,
    }
}

/// The wgpu instance: default flags (then the `WGPU_*` environment) less the validation of
/// indirect dispatch arguments, which wgpu does with an extra compute dispatch per indirect
/// dispatch: wavetank's only indirect arguments are written by its own kernels and never
/// exceed the grid's workgroup counts (`WGPU_VALIDATION_INDIRECT_CALL=1` turns it back on).
fn instance() -> wgpu::Instance {
    let mut d = wgpu::InstanceDescriptor::new_without_display_handle();
    d.flags
        .remove(wgpu::InstanceFlags::VALIDATION_INDIRECT_CALL);
    wgpu::Instance::new(d.with_env())
}

/// Every adapter wgpu finds, in its order.
pub fn enumerate() -> Vec<AdapterSummary> {
    let inst = instance();
    pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .map(summary)
        .collect()
}

/// Whether a hardware adapter is present (for `--backend auto`).
pub fn hardware_present() -> bool {
    enumerate()
        .iter()
        .any(|a| !a.software && a.device_type != "Other")
}

/// Bytes of the largest storage buffer a `nx × ny` grid needs (the u faces, f32).
pub fn grid_binding_bytes(nx: usize, ny: usize) -> u64 {
    ((nx + 1) * ny.max(1)) as u64 * 4
}

/// Largest square grid whose buffers and dispatches fit `limits`.
pub fn largest_square(limits: &wgpu::Limits) -> usize {
    let bind = limits.max_storage_buffer_binding_size;
    let wg = limits.max_compute_workgroups_per_dimension as u64 * GRID_WG as u64;
    // (n+1)·n·4 ≤ bind  ⇒ n ≈ sqrt(bind/4)
    let mut n = ((bind / 4) as f64).sqrt() as u64;
    while n > 1 && (n + 1) * n * 4 > bind {
        n -= 1;
    }
    n.min(wg.saturating_sub(1)) as usize
}

/// Most particles whose largest array (APIC's `vec4` matrices, 16 bytes each) fits one
/// storage binding.
pub fn max_particles(limits: &wgpu::Limits) -> usize {
    (limits.max_storage_buffer_binding_size / 16) as usize
}

/// Checks that a grid and a particle count fit the device limits before any allocation.
pub fn check_fits(
    limits: &wgpu::Limits,
    nx: usize,
    ny: usize,
    particles: usize,
) -> Result<(), GpuError> {
    let bind = limits.max_storage_buffer_binding_size;
    let largest = largest_square(limits);
    let need = grid_binding_bytes(nx, ny);
    if need > bind {
        return Err(GpuError::TooLarge {
            what: format!("the u-face field of a {nx}x{ny} grid"),
            need,
            limit: bind,
            largest,
        });
    }
    // particle APIC matrices are vec4<f32> per particle: 16 bytes
    let pneed = particles as u64 * 16;
    if pneed > bind {
        return Err(GpuError::TooLarge {
            what: format!("{particles} particles (APIC matrices, 16 bytes each)"),
            need: pneed,
            limit: bind,
            largest,
        });
    }
    let groups = (nx.max(ny) as u64 + 1).div_ceil(GRID_WG as u64);
    let limit = limits.max_compute_workgroups_per_dimension;
    if groups > limit as u64 {
        return Err(GpuError::TooManyWorkgroups {
            nx,
            ny,
            groups,
            limit,
            largest,
        });
    }
    Ok(())
}

/// A device, its queue, and the first fault reported by wgpu (validation error, out of
/// memory, device lost), which the backend turns into a clear error. Clones share the
/// device (e.g. one device for the many runs of a bench sweep: lavapipe's JIT runs out of
/// memory after some dozens of devices in one process).
#[derive(Clone)]
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The chosen adapter.
    pub adapter: AdapterSummary,
    /// Whether timestamp queries were enabled.
    pub timestamps: bool,
    fault: Arc<Mutex<Option<String>>>,
}

impl GpuContext {
    /// Picks an adapter by `choice` and requests a device with default limits.
    pub fn new(choice: &AdapterChoice) -> Result<GpuContext, GpuError> {
        let inst = instance();
        let adapters = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
        let rank = |t: wgpu::DeviceType| match t {
            wgpu::DeviceType::DiscreteGpu => 0,
            wgpu::DeviceType::IntegratedGpu => 1,
            wgpu::DeviceType::VirtualGpu => 2,
            _ => 3,
        };
        let mut candidates: Vec<&wgpu::Adapter> = adapters
            .iter()
            .filter(|a| {
                let info = a.get_info();
                match choice {
                    AdapterChoice::Hardware => {
                        !is_software(&info) && info.device_type != wgpu::DeviceType::Other
                    }
                    AdapterChoice::Software => is_software(&info),
                    AdapterChoice::Named(n) => info.name.to_ascii_lowercase().contains(n),
                }
            })
            .collect();
        // prefer Vulkan/Metal/DX12 over GL for the same device type
        candidates.sort_by_key(|a| {
            let i = a.get_info();
            (rank(i.device_type), i.backend == wgpu::Backend::Gl)
        });
        let Some(adapter) = candidates.first() else {
            let found: Vec<String> = adapters
                .iter()
                .map(|a| {
                    let i = a.get_info();
                    format!("{} ({:?}, {:?})", i.name, i.backend, i.device_type)
                })
                .collect();
            let wanted = match choice {
                AdapterChoice::Hardware => "hardware".to_string(),
                AdapterChoice::Software => "software (lavapipe)".to_string(),
                AdapterChoice::Named(n) => format!("'{n}'"),
            };
            return Err(GpuError::NoAdapter {
                wanted,
                found: if found.is_empty() {
                    "none (is a Vulkan driver installed? for software: apt-get install mesa-vulkan-drivers libvulkan1)".into()
                } else {
                    found.join("; ")
                },
            });
        };
        let summary = summary(adapter);
        let timestamps = adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        let features = if timestamps {
            wgpu::Features::TIMESTAMP_QUERY
        } else {
            wgpu::Features::empty()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("wavetank"),
            required_features: features,
            required_limits: wgpu::Limits::default(),
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device {
            adapter: summary.name.clone(),
            msg: e.to_string(),
        })?;
        Ok(Self::from_device(adapter, device, queue, timestamps))
    }

    /// A context on a device the caller requested from `adapter` (e.g. the interactive
    /// view's, which also presents to a window), with the same fault recording as
    /// [`Self::new`]. `timestamps`: whether `TIMESTAMP_QUERY` was enabled.
    pub fn from_device(
        adapter: &wgpu::Adapter,
        device: wgpu::Device,
        queue: wgpu::Queue,
        timestamps: bool,
    ) -> GpuContext {
        let summary = summary(adapter);
        let fault = Arc::new(Mutex::new(None::<String>));
        {
            let f = fault.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                let mut slot = f.lock().unwrap_or_else(|p| p.into_inner());
                if slot.is_none() {
                    *slot = Some(e.to_string());
                }
            }));
        }
        {
            let f = fault.clone();
            device.set_device_lost_callback(move |reason, msg| {
                let mut slot = f.lock().unwrap_or_else(|p| p.into_inner());
                if slot.is_none() && reason != wgpu::DeviceLostReason::Destroyed {
                    *slot = Some(format!("device lost ({reason:?}): {msg}"));
                }
            });
        }
        GpuContext {
            device,
            queue,
            adapter: summary,
            timestamps,
            fault,
        }
    }

    /// The first fault wgpu reported, if any.
    pub fn fault(&self) -> Option<String> {
        self.fault.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// The shared fault slot the error callbacks write.
    pub fn fault_slot(&self) -> Arc<Mutex<Option<String>>> {
        self.fault.clone()
    }

    /// Records a fault found by the backend itself (e.g. a failed map).
    pub fn set_fault(&self, msg: String) {
        let mut slot = self.fault.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some(msg);
        }
    }

    /// Waits for all submitted work, in slices of [`WAIT_SLICE_S`] s. A slow adapter can
    /// legitimately take minutes for one submission (under the frame plan a whole frame is
    /// one submission: `block` at 128² on lavapipe takes 9 s, at 512² minutes), so a
    /// slice that runs out only prints a note on stderr; the wait becomes a fault (a hang)
    /// after [`device_timeout`] s in all.
    pub fn wait(&self) {
        let limit = device_timeout();
        let mut waited = 0u64;
        loop {
            let slice = WAIT_SLICE_S.min(limit - waited).max(1);
            match self.device.poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: Some(std::time::Duration::from_secs(slice)),
            }) {
                Ok(_) => return,
                Err(wgpu::PollError::Timeout) if waited + slice < limit => {
                    waited += slice;
                    eprintln!(
                        "wavetank: still waiting for the device after {waited} s (gives up \
                         after {limit} s; {DEVICE_TIMEOUT_ENV} sets that)"
                    );
                }
                Err(e) => {
                    self.set_fault(format!(
                        "waiting for the device failed after {} s: {e}",
                        waited + slice
                    ));
                    return;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_timeout_parses_whole_seconds_and_names_bad_values() {
        assert_eq!(parse_device_timeout(None), Ok(DEFAULT_DEVICE_TIMEOUT_S));
        assert_eq!(parse_device_timeout(Some(" 120 ")), Ok(120));
        for bad in ["0", "-5", "1.5", "soon", ""] {
            let e = parse_device_timeout(Some(bad)).unwrap_err();
            assert!(
                e.contains(DEVICE_TIMEOUT_ENV) && e.contains("at least 1"),
                "{e}"
            );
        }
    }

    #[test]
    fn adapter_choice_parses_names() {
        assert_eq!(AdapterChoice::parse("lavapipe"), AdapterChoice::Software);
        assert_eq!(AdapterChoice::parse(" LLVMpipe "), AdapterChoice::Software);
        assert_eq!(AdapterChoice::parse("hardware"), AdapterChoice::Hardware);
        assert_eq!(
            AdapterChoice::parse("RTX"),
            AdapterChoice::Named("rtx".into())
        );
        assert_eq!(AdapterChoice::resolve(Some("cpu")), AdapterChoice::Software);
    }

    #[test]
    fn grids_beyond_the_default_limits_are_refused_with_the_largest_that_fits() {
        let lim = wgpu::Limits::default();
        let largest = largest_square(&lim);
        assert_eq!(largest, 5792);
        assert!(check_fits(&lim, largest, largest, max_particles(&lim)).is_ok());
        assert!(check_fits(&lim, 64, 64, max_particles(&lim) + 1).is_err());
        assert!(check_fits(&lim, 1024, 1024, 4 << 20).is_ok());
        let e = check_fits(&lim, 8000, 6000, 0).unwrap_err().to_string();
        assert!(
            e.contains("max_storage_buffer_binding_size") && e.contains("5792x5792"),
            "{e}"
        );
        let e = check_fits(&lim, 64, 64, 10_000_000)
            .unwrap_err()
            .to_string();
        assert!(e.contains("10000000 particles"), "{e}");
    }
}
