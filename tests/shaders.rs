//! Every WGSL stage file (with common.wgsl prepended) parses and validates with naga; no
//! device needed.

use wavetank::gpu::kernels::{source, FAMILIES};

#[test]
fn every_shader_validates_with_naga() {
    let mut failures = vec![];
    for (name, src, spec) in FAMILIES {
        let full = source(src);
        let module = match naga::front::wgsl::parse_str(&full) {
            Ok(m) => m,
            Err(e) => {
                failures.push(format!("{name}: {}", e.emit_to_string(&full)));
                continue;
            }
        };
        let mut v = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        );
        if let Err(e) = v.validate(&module) {
            failures.push(format!("{name}: {}", e.emit_to_string(&full)));
            continue;
        }
        // the layout the host builds: 0 uniform, 1 control, then `spec`
        let mut bindings: Vec<u32> = module
            .global_variables
            .iter()
            .filter_map(|(_, g)| g.binding.as_ref().map(|b| b.binding))
            .collect();
        bindings.sort();
        let expected: Vec<u32> = (0..2 + spec.len() as u32).collect();
        if bindings != expected {
            failures.push(format!(
                "{name}: bindings {bindings:?}, host layout expects {expected:?}"
            ));
        }
        assert!(!module.entry_points.is_empty(), "{name} has no entry point");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}
