//! The WGSL sources, composed with the shared preludes (`groups.wgsl` for all, `batch.wgsl`
//! for the kernels of GPU-sized batches, ...), their validation with naga
//! (no GPU needed), and the layouts naga computes for their structs, against which the host's
//! `#[repr(C)]` mirrors are checked.
//!
//! Internal: public only with the `internals` feature; the naga checks need `validation`.

const GROUPS: &str = include_str!("../../../shaders/groups.wgsl");
const BATCH: &str = include_str!("../../../shaders/batch.wgsl");
const CAMERA: &str = include_str!("../../../shaders/camera.wgsl");
const RANDOM: &str = include_str!("../../../shaders/random.wgsl");

/// A prelude a kernel file needs besides `groups.wgsl`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prelude {
    /// `batch.wgsl`: the GPU-written batch sizes.
    Batch,
    /// `random.wgsl`: the counter-based random numbers of `rng`.
    Random,
    /// `camera.wgsl`: pinhole cameras (needs `Random` before it).
    Camera,
}

impl Prelude {
    fn text(self) -> &'static str {
        match self {
            Prelude::Batch => BATCH,
            Prelude::Random => RANDOM,
            Prelude::Camera => CAMERA,
        }
    }
}

/// Every kernel file: (name, source, preludes beyond `groups.wgsl`).
pub const KERNELS: &[(&str, &str, &[Prelude])] = &[
    (
        "camera_rays",
        include_str!("../../../shaders/camera_rays.wgsl"),
        &[Prelude::Random, Prelude::Camera, Prelude::Batch],
    ),
    ("adam", include_str!("../../../shaders/adam.wgsl"), &[]),
    ("matmul", include_str!("../../../shaders/matmul.wgsl"), &[]),
    ("dispatch_args", include_str!("../../../shaders/dispatch_args.wgsl"), &[Prelude::Batch]),
    ("hash_grid", include_str!("../../../shaders/hash_grid.wgsl"), &[Prelude::Batch]),
    ("spherical_harmonics", include_str!("../../../shaders/spherical_harmonics.wgsl"), &[Prelude::Batch]),
    ("occupancy", include_str!("../../../shaders/occupancy.wgsl"), &[Prelude::Batch, Prelude::Random]),
    ("march", include_str!("../../../shaders/march.wgsl"), &[Prelude::Batch, Prelude::Random]),
    ("volume", include_str!("../../../shaders/volume.wgsl"), &[Prelude::Batch, Prelude::Random]),
    ("visibility", include_str!("../../../shaders/visibility.wgsl"), &[Prelude::Batch]),
    ("sparsity", include_str!("../../../shaders/sparsity.wgsl"), &[Prelude::Batch, Prelude::Random]),
    ("stratified", include_str!("../../../shaders/stratified.wgsl"), &[Prelude::Batch, Prelude::Random]),
    ("frequency_encoding", include_str!("../../../shaders/frequency_encoding.wgsl"), &[Prelude::Batch]),
];

/// The preludes, by file name (the tests check that every shader file is known).
#[cfg(feature = "internals")]
pub const PRELUDES: &[&str] = &["groups.wgsl", "batch.wgsl", "random.wgsl", "camera.wgsl"];

/// `body` behind `groups.wgsl` and `preludes`, as the device compiles it (also for kernels
/// generated at run time).
pub fn compose(body: &str, preludes: &[Prelude]) -> String {
    let mut out = String::from(GROUPS);
    for p in preludes {
        out.push('\n');
        out.push_str(p.text());
    }
    out.push('\n');
    out.push_str(body);
    out
}

/// The full source of kernel file `name`.
pub fn source(name: &str) -> String {
    let (_, src, preludes) =
        KERNELS.iter().find(|(n, _, _)| *n == name).unwrap_or_else(|| panic!("unknown kernel '{name}'"));
    compose(src, preludes)
}

#[cfg(feature = "validation")]
fn parse(label: &str, src: &str) -> Result<naga::Module, String> {
    naga::front::wgsl::parse_str(src).map_err(|e| format!("{label}: {}", e.emit_to_string(src)))
}

/// Parses, validates, specialises with `constants` and translates `src` to SPIR-V, as wgpu's
/// Vulkan path does; returns naga's message on failure.
#[cfg(feature = "validation")]
pub fn validate_source(label: &str, src: &str, constants: &[(&str, f64)]) -> Result<(), String> {
    use naga::valid::{Capabilities, ValidationFlags, Validator};
    let module = parse(label, src)?;
    let mut validator = Validator::new(ValidationFlags::all(), Capabilities::all());
    let info = validator.validate(&module).map_err(|e| format!("{label}: {}", e.emit_to_string(src)))?;
    let mut values = naga::back::PipelineConstants::default();
    for (k, v) in constants {
        values.insert((*k).to_string(), *v);
    }
    let (module, info) = naga::back::pipeline_constants::process_overrides(&module, &info, None, &values)
        .map_err(|e| format!("{label}: overrides: {e}"))?;
    naga::back::spv::write_vec(&module, &info, &naga::back::spv::Options::default(), None)
        .map_err(|e| format!("{label}: SPIR-V: {e}"))?;
    translate_for_other_backends(label, &module, &info)
}

/// Translates `module` as wgpu's Metal, DX12 and GL back ends would (MSL 2.1, HLSL shader
/// model 6.0, GLSL ES 3.10 compute, one entry point at a time): the only check of those
/// back ends that runs without their drivers.
#[cfg(feature = "validation")]
fn translate_for_other_backends(
    label: &str,
    module: &naga::Module,
    info: &naga::valid::ModuleInfo,
) -> Result<(), String> {
    use naga::back::{glsl, hlsl, msl};
    let options = msl::Options { lang_version: (2, 1), ..Default::default() };
    msl::write_string(module, info, &options, &msl::PipelineOptions::default())
        .map_err(|e| format!("{label}: MSL: {e}"))?;
    let options = hlsl::Options { shader_model: hlsl::ShaderModel::V6_0, ..Default::default() };
    let mut out = String::new();
    hlsl::Writer::new(&mut out, &options, &hlsl::PipelineOptions::default())
        .write(module, info, None)
        .map_err(|e| format!("{label}: HLSL: {e}"))?;
    for ep in &module.entry_points {
        let options = glsl::Options { version: glsl::Version::new_gles(310), ..Default::default() };
        let pipeline =
            glsl::PipelineOptions { shader_stage: ep.stage, entry_point: ep.name.clone(), multiview: None };
        let mut out = String::new();
        glsl::Writer::new(
            &mut out,
            module,
            info,
            &options,
            &pipeline,
            naga::proc::BoundsCheckPolicies::default(),
        )
        .and_then(|mut w| w.write().map(|_| ()))
        .map_err(|e| format!("{label}: GLSL ({}): {e}", ep.name))?;
    }
    Ok(())
}

/// `validate_source` of kernel file `name`.
#[cfg(feature = "validation")]
pub fn validate(name: &str, constants: &[(&str, f64)]) -> Result<(), String> {
    validate_source(name, &source(name), constants)
}

/// How many storage buffers `src` binds (what `max_storage_buffers_per_shader_stage` must
/// allow).
#[cfg(feature = "validation")]
pub fn storage_buffers_of(label: &str, src: &str) -> Result<usize, String> {
    Ok(parse(label, src)?
        .global_variables
        .iter()
        .filter(|(_, g)| matches!(g.space, naga::AddressSpace::Storage { .. }))
        .count())
}

/// `storage_buffers_of` kernel file `name`.
#[cfg(feature = "validation")]
pub fn storage_buffers(name: &str) -> Result<usize, String> {
    storage_buffers_of(name, &source(name))
}

/// The layout naga gives WGSL struct `name` in `src`: its size in bytes and each member's
/// (name, byte offset), in order. Host mirrors are tested against it.
#[cfg(feature = "validation")]
pub fn struct_layout(src: &str, name: &str) -> Result<(u32, Vec<(String, u32)>), String> {
    let module = parse(name, src)?;
    for (_, ty) in module.types.iter() {
        if ty.name.as_deref() != Some(name) {
            continue;
        }
        if let naga::TypeInner::Struct { members, span } = &ty.inner {
            let members = members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset)).collect();
            return Ok((*span, members));
        }
    }
    Err(format!("no struct {name}"))
}

/// The literal that WGSL `const name` in `src` is initialised with.
#[cfg(feature = "validation")]
fn const_literal(src: &str, name: &str) -> Result<naga::Literal, String> {
    let module = parse(name, src)?;
    let (_, c) = module
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some(name))
        .ok_or_else(|| format!("no const {name}"))?;
    match module.global_expressions[c.init] {
        naga::Expression::Literal(l) => Ok(l),
        ref e => Err(format!("const {name} is {e:?}, not a literal")),
    }
}

/// The value of WGSL `const name: u32` in `src`, for host mirrors of shader constants.
#[cfg(feature = "validation")]
pub fn const_u32(src: &str, name: &str) -> Result<u32, String> {
    match const_literal(src, name)? {
        naga::Literal::U32(v) => Ok(v),
        l => Err(format!("const {name} is {l:?}, not a u32")),
    }
}

/// The value of WGSL `const name: f32` in `src`.
#[cfg(feature = "validation")]
pub fn const_f32(src: &str, name: &str) -> Result<f32, String> {
    match const_literal(src, name)? {
        naga::Literal::F32(v) => Ok(v),
        l => Err(format!("const {name} is {l:?}, not an f32")),
    }
}

/// Checks a host mirror: `size` is `size_of` the Rust struct, `offsets` the byte offsets
/// (`std::mem::offset_of!`) of its fields that are not padding, in declaration order; they
/// must equal those of the WGSL members not named `_…`.
#[cfg(feature = "validation")]
pub fn check_mirror(src: &str, name: &str, size: usize, offsets: &[usize]) -> Result<(), String> {
    let (span, members) = struct_layout(src, name)?;
    if span as usize != size {
        return Err(format!("struct {name}: WGSL size {span}, host size {size}"));
    }
    let wgsl: Vec<u32> = members.iter().filter(|(n, _)| !n.starts_with('_')).map(|m| m.1).collect();
    let host: Vec<u32> = offsets.iter().map(|&o| o as u32).collect();
    if wgsl != host {
        return Err(format!("struct {name}: WGSL member offsets {wgsl:?}, host {host:?}"));
    }
    Ok(())
}
