//! The WGSL sources, composed with the shared preludes (`chunk.wgsl` for all, `net.wgsl` for
//! the MLP kernels), and their validation with naga (no GPU needed).

const CHUNK: &str = include_str!("../../../shaders/chunk.wgsl");
const NET: &str = include_str!("../../../shaders/net.wgsl");

/// Every kernel file: (name, source, needs the `net.wgsl` prelude). All of them get the
/// `chunk.wgsl` prelude.
pub const KERNELS: &[(&str, &str, bool)] = &[
    ("rays", include_str!("../../../shaders/rays.wgsl"), false),
    ("encode", include_str!("../../../shaders/encode.wgsl"), false),
    ("mlp_forward", include_str!("../../../shaders/mlp_forward.wgsl"), true),
    ("mlp_backward", include_str!("../../../shaders/mlp_backward.wgsl"), true),
    ("weight_grad", include_str!("../../../shaders/weight_grad.wgsl"), true),
    ("composite", include_str!("../../../shaders/composite.wgsl"), false),
    ("loss", include_str!("../../../shaders/loss.wgsl"), false),
    ("adam", include_str!("../../../shaders/adam.wgsl"), false),
    ("matmul", include_str!("../../../shaders/matmul.wgsl"), false),
];

/// The preludes, by file name.
pub const PRELUDES: &[&str] = &["chunk.wgsl", "net.wgsl"];

/// The full source of kernel `name` as the device compiles it.
pub fn source(name: &str) -> String {
    let (_, src, needs_net) =
        KERNELS.iter().find(|(n, _, _)| *n == name).unwrap_or_else(|| panic!("unknown kernel '{name}'"));
    let net = if *needs_net { NET } else { "" };
    format!("{CHUNK}\n{net}\n{src}")
}

/// Parses, validates, specialises with `constants` and translates to SPIR-V, as wgpu's
/// Vulkan path does; returns naga's message on failure.
pub fn validate(name: &str, constants: &[(&str, f64)]) -> Result<(), String> {
    use naga::valid::{Capabilities, ValidationFlags, Validator};
    let src = source(name);
    let module = naga::front::wgsl::parse_str(&src).map_err(|e| e.emit_to_string(&src))?;
    let mut validator = Validator::new(ValidationFlags::all(), Capabilities::all());
    let info = validator.validate(&module).map_err(|e| e.emit_to_string(&src))?;
    let mut values = naga::back::PipelineConstants::default();
    for (k, v) in constants {
        values.insert((*k).to_string(), *v);
    }
    let (module, info) = naga::back::pipeline_constants::process_overrides(&module, &info, None, &values)
        .map_err(|e| format!("{name}: overrides: {e}"))?;
    naga::back::spv::write_vec(&module, &info, &naga::back::spv::Options::default(), None)
        .map_err(|e| format!("{name}: SPIR-V: {e}"))?;
    Ok(())
}

/// How many storage buffers kernel `name` binds (what `max_storage_buffers_per_shader_stage`
/// must allow).
pub fn storage_buffers(name: &str) -> Result<usize, String> {
    let src = source(name);
    let module = naga::front::wgsl::parse_str(&src).map_err(|e| e.emit_to_string(&src))?;
    Ok(module
        .global_variables
        .iter()
        .filter(|(_, g)| matches!(g.space, naga::AddressSpace::Storage { .. }))
        .count())
}
