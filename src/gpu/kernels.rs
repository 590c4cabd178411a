//! Compute pipelines from `shaders/*.wgsl` and their bind group layouts.
//!
//! Every stage file is compiled as `common.wgsl` + the file (shared indexing and sampling
//! by concatenation); the two families that move particles (particles, maintain) also get
//! `push.wgsl` (box and solid push-out) in front of their file. Each file declares one
//! bind group: binding 0 is the [`Params`] uniform, binding 1 the control words (regions,
//! max reductions), bindings 2.. the file's storage buffers in the order listed in
//! [`FAMILIES`]. A file's entry points share its explicit layout, so a dispatch binds the
//! file's full buffer list.

use bytemuck::{Pod, Zeroable};

/// `shaders/common.wgsl`, prepended to every stage file.
pub const COMMON: &str = include_str!("../../shaders/common.wgsl");

/// `shaders/push.wgsl` + a stage file: the box and solid push-out helpers for the families
/// that move particles (the stage file declares `SPHI`, which they read).
macro_rules! with_push {
    ($file:literal) => {
        concat!(
            include_str!("../../shaders/push.wgsl"),
            "\n",
            include_str!($file)
        )
    };
}

/// Storage bindings of a family after the two common ones: `true` = read-only.
pub type Spec = &'static [bool];

/// Every stage file: name, source, storage bindings 2.. (`true` = read-only).
pub const FAMILIES: &[(&str, &str, Spec)] = &[
    (
        "fields",
        include_str!("../../shaders/fields.wgsl"),
        &[false, false, true, true],
    ),
    (
        "advect",
        include_str!("../../shaders/advect.wgsl"),
        &[true, true, false, true],
    ),
    (
        "classify",
        include_str!("../../shaders/classify.wgsl"),
        &[true, true, false],
    ),
    (
        "bins",
        include_str!("../../shaders/bins.wgsl"),
        &[true, false, false, false, false],
    ),
    (
        "permute",
        include_str!("../../shaders/permute.wgsl"),
        &[true, true, false],
    ),
    (
        "level_set",
        include_str!("../../shaders/level_set.wgsl"),
        &[true, true, false, false, true],
    ),
    (
        "redistance",
        include_str!("../../shaders/redistance.wgsl"),
        &[false, true, false, false, false],
    ),
    (
        "p2g",
        include_str!("../../shaders/p2g.wgsl"),
        &[true, true, true, true, false, false, true],
    ),
    (
        "g2p",
        include_str!("../../shaders/g2p.wgsl"),
        &[true, false, false, true, true, true, true],
    ),
    (
        "particles",
        with_push!("../../shaders/particles.wgsl"),
        &[false, true, true, true],
    ),
    (
        "project",
        include_str!("../../shaders/project.wgsl"),
        &[false, false, true, true, true, true],
    ),
    (
        "divergence",
        include_str!("../../shaders/divergence.wgsl"),
        &[true, true, true, true],
    ),
    (
        "maintain",
        with_push!("../../shaders/maintain.wgsl"),
        &[true, true, true, false],
    ),
    (
        "assemble",
        include_str!("../../shaders/assemble.wgsl"),
        &[true, true, true, true, true, false, false],
    ),
    (
        "measure",
        include_str!("../../shaders/measure.wgsl"),
        &[true, true, true, true, true, true, false],
    ),
    (
        "measure_p",
        include_str!("../../shaders/measure_p.wgsl"),
        &[true, true, true, true, false],
    ),
    (
        "mg",
        include_str!("../../shaders/mg.wgsl"),
        &[true, true, true, false, true, false, false],
    ),
    (
        "scan",
        include_str!("../../shaders/scan.wgsl"),
        &[false, false],
    ),
    (
        "reseed",
        include_str!("../../shaders/reseed.wgsl"),
        &[true, true, true, true, false, false, false],
    ),
    (
        "reseed_gate",
        include_str!("../../shaders/reseed_gate.wgsl"),
        &[false],
    ),
    (
        "reseed_keep",
        include_str!("../../shaders/reseed_keep.wgsl"),
        &[true, true, true, true, false, false, false],
    ),
    (
        "reseed_add",
        include_str!("../../shaders/reseed_add.wgsl"),
        &[true, true, true, true, false, false, false],
    ),
    (
        "cg",
        include_str!("../../shaders/cg.wgsl"),
        &[true, false, false, false, false, false, false],
    ),
    (
        "cg_gate",
        include_str!("../../shaders/cg_gate.wgsl"),
        &[true, false, true],
    ),
];

/// The full WGSL source of a family (common + file), with every `P.` (the params, as the
/// stage files write them) read as `PB.p[PB.sel.x].`: through a run-time index, so
/// lavapipe cannot specialise the kernels on the values (see `common.wgsl`).
pub fn source(file: &str) -> String {
    let full = format!("{COMMON}\n{file}");
    let mut out = String::with_capacity(full.len() + full.len() / 8);
    let mut prev: Option<char> = None;
    let mut chars = full.chars().peekable();
    while let Some(c) = chars.next() {
        let word_start = !prev.is_some_and(|p| p.is_ascii_alphanumeric() || p == '_');
        if c == 'P' && word_start && chars.peek() == Some(&'.') {
            out.push_str("PB.p[PB.sel.x]");
        } else {
            out.push(c);
        }
        prev = Some(c);
    }
    out
}

/// The params uniform as `common.wgsl` declares it (`ParamsBlock`): the params as
/// element 0 of `p`, a zero element 1, and the selector `sel = 0`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ParamsBlock {
    /// `p[0]` is read; `p[1]` only pads the run-time-indexed array.
    pub p: [Params; 2],
    /// `sel[0]` indexes `p` (always 0).
    pub sel: [u32; 4],
}

impl ParamsBlock {
    /// The block holding `p`.
    pub fn new(p: Params) -> Self {
        ParamsBlock {
            p: [p, Params::default()],
            sel: [0; 4],
        }
    }
}

/// The uniform every kernel reads (`Params` in common.wgsl); the meaning of the generic
/// slots is documented at each entry point.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Params {
    /// Cells along x.
    pub nx: u32,
    /// Cells along y.
    pub ny: u32,
    /// Element count (particles) of 1D kernels.
    pub n: u32,
    /// Component (0 = u, 1 = v) or a per-kernel mode.
    pub mode: u32,
    /// Cell size (m).
    pub dx: f32,
    /// 1/dx (1/m), computed on the host as the CPU does.
    pub inv_dx: f32,
    /// Time step (s).
    pub dt: f32,
    /// Generic slots.
    pub f0: f32,
    #[allow(missing_docs)]
    pub f1: f32,
    #[allow(missing_docs)]
    pub f2: f32,
    #[allow(missing_docs)]
    pub f3: f32,
    #[allow(missing_docs)]
    pub f4: f32,
    #[allow(missing_docs)]
    pub u0: u32,
    #[allow(missing_docs)]
    pub u1: u32,
    #[allow(missing_docs)]
    pub u2: u32,
    #[allow(missing_docs)]
    pub u3: u32,
    #[allow(missing_docs)]
    pub u4: u32,
    #[allow(missing_docs)]
    pub u5: u32,
    #[allow(missing_docs)]
    pub u6: u32,
    #[allow(missing_docs)]
    pub u7: u32,
}

/// One entry point with the layout of its family.
pub struct Kernel {
    /// The pipeline.
    pub pipeline: wgpu::ComputePipeline,
    /// Its bind group layout (binding 0 uniform, 1 control, 2.. storage).
    pub layout: wgpu::BindGroupLayout,
    /// Number of storage bindings after the control words.
    pub storage: usize,
    /// `family::entry`, for error messages.
    pub label: String,
}

struct Family {
    module: wgpu::ShaderModule,
    bgl: wgpu::BindGroupLayout,
    pl: wgpu::PipelineLayout,
    storage: usize,
    name: &'static str,
}

fn family(device: &wgpu::Device, name: &'static str) -> Family {
    let (_, src, spec) = FAMILIES
        .iter()
        .find(|f| f.0 == name)
        .expect("family listed in FAMILIES");
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(name),
        source: wgpu::ShaderSource::Wgsl(source(src).into()),
    });
    let mut entries = vec![
        wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        },
        wgpu::BindGroupLayoutEntry {
            binding: 1,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: false },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        },
    ];
    for (n, &ro) in spec.iter().enumerate() {
        entries.push(wgpu::BindGroupLayoutEntry {
            binding: 2 + n as u32,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: ro },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        });
    }
    let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(name),
        entries: &entries,
    });
    let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(name),
        bind_group_layouts: &[Some(&bgl)],
        ..Default::default()
    });
    Family {
        module,
        bgl,
        pl,
        storage: spec.len(),
        name,
    }
}

fn kernel(device: &wgpu::Device, f: &Family, entry: &str) -> Kernel {
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry),
        layout: Some(&f.pl),
        module: &f.module,
        entry_point: Some(entry),
        compilation_options: Default::default(),
        cache: None,
    });
    Kernel {
        pipeline,
        layout: f.bgl.clone(),
        storage: f.storage,
        label: format!("{}::{entry}", f.name),
    }
}

macro_rules! kernels {
    ($( $field:ident : $fam:literal :: $entry:literal ),* $(,)?) => {
        /// Every pipeline the backend dispatches.
        #[allow(missing_docs)]
        pub struct Kernels { $( pub $field: Kernel, )* }
        impl Kernels {
            /// Compiles every family and creates its pipelines.
            pub fn new(device: &wgpu::Device) -> Kernels {
                let fams: Vec<Family> = FAMILIES.iter().map(|f| family(device, f.0)).collect();
                let get = |n: &str| fams.iter().find(|f| f.name == n).expect("family");
                Kernels { $( $field: kernel(device, get($fam), $entry), )* }
            }
        }
    };
}

kernels! {
    forces: "fields"::"forces",
    extrap_layer: "fields"::"extrap_layer",
    zero_unknown: "fields"::"zero_unknown",
    max_abs: "fields"::"max_abs",
    max_abs_values: "fields"::"max_abs_values",
    max_reset: "fields"::"max_reset",
    checks_reset: "fields"::"checks_reset",
    speed_fold: "fields"::"speed_fold",
    ls_note: "fields"::"ls_note",
    advect: "advect"::"advect",
    liq_reset: "classify"::"liq_reset",
    classify: "classify"::"classify",
    liq_final: "classify"::"liq_final",
    bbox_reset: "bins"::"bbox_reset",
    count: "bins"::"count",
    scan: "bins"::"scan",
    scatter: "bins"::"scatter",
    sort_cells: "bins"::"sort_cells",
    region_final: "bins"::"region_final",
    permute: "permute"::"permute",
    reset_prev: "level_set"::"reset_prev",
    phi_particles: "level_set"::"phi_particles",
    rd_init: "redistance"::"init",
    rd_sweep: "redistance"::"sweep",
    rd_finish: "redistance"::"finish",
    rd_clear: "redistance"::"clear_changed",
    rd_tiled: "redistance"::"sweep_tiled",
    rd_arm: "redistance"::"arm",
    rd_gate: "redistance"::"gate",
    p2g: "p2g"::"gather",
    g2p_blend: "g2p"::"blend",
    g2p_apic: "g2p"::"apic",
    padvect: "particles"::"advect",
    separate: "maintain"::"separate",
    coincident: "maintain"::"coincident",
    scan_local: "scan"::"scan_local",
    scan_sums: "scan"::"scan_sums",
    scan_add: "scan"::"scan_add",
    rs_mark: "reseed"::"mark",
    rs_gate: "reseed_gate"::"gate",
    rs_keep: "reseed_keep"::"keep",
    rs_add: "reseed_add"::"add",
    rs_selftest: "reseed_add"::"selftest",
    project: "project"::"project",
    div_reset: "divergence"::"reset",
    divmax: "divergence"::"divmax",
    assemble: "assemble"::"assemble",
    cg_warm: "cg"::"warm",
    cg_residual: "cg"::"residual",
    cg_first_dir: "cg"::"first_dir",
    cg_finish0: "cg"::"finish0",
    cg_matvec: "cg"::"matvec",
    cg_finish_alpha: "cg"::"finish_alpha",
    cg_update: "cg"::"update",
    cg_finish_beta: "cg"::"finish_beta",
    cg_update_dir: "cg"::"update_dir",
    cg_write_p: "cg"::"write_p",
    cg_pres_region: "cg"::"pres_region",
    cg_log: "cg"::"log_solve",
    cg_gate: "cg_gate"::"gate",
    cg_dot_rz: "cg"::"dot_rz",
    cg_jacobi: "cg"::"jacobi",
    cg_copy_sx: "cg"::"copy_sx",
    cg_finish_rz0: "cg"::"finish_rz0",
    cg_first_dir_z: "cg"::"first_dir_z",
    cg_update_dir_z: "cg"::"update_dir_z",
    mg_coarsen: "mg"::"coarsen",
    mg_operator: "mg"::"coarse_operator",
    mg_smooth_zero: "mg"::"jacobi_first",
    mg_smooth: "mg"::"jacobi_sweep",
    mg_restrict: "mg"::"restrict_residual",
    mg_fused: "mg"::"jacobi_fused",
    mg_coarse: "mg"::"coarse_solve",
    m_cells: "measure"::"cells",
    m_finish: "measure"::"finish",
    m_control_volume: "measure"::"control_volume",
    mp_particles: "measure_p"::"particles",
    mp_finish: "measure_p"::"finish",
}

#[cfg(test)]
mod source_tests {
    use super::*;

    #[test]
    fn only_the_params_name_is_rewritten() {
        let s = source("let a = P.nx + SP.x + TMP.y + f(P.u0) + P_X.z;");
        let body = s.rsplit('\n').next().unwrap();
        assert_eq!(
            body,
            "let a = PB.p[PB.sel.x].nx + SP.x + TMP.y + f(PB.p[PB.sel.x].u0) + P_X.z;"
        );
        assert_eq!(std::mem::size_of::<ParamsBlock>(), 176);
    }
}
