//! The WGSL sources, composed with the shared preludes that each file names in `#import`
//! lines (`groups.wgsl`, `batch.wgsl` for the kernels of GPU-sized batches, ...), their
//! validation with naga (no GPU needed), and the layouts naga computes for their structs,
//! against which the host's `#[repr(C)]` mirrors are checked.
//!
//! Internal: public only with the `internals` feature; the naga checks need `validation`.

/// The importable WGSL files (`shaders/<name>.wgsl`), by name. Only the sources live here,
/// for Rust to embed them: what a file needs it says itself with `#import` lines. (They are
/// read through `crates/wgnerf/shaders`, a link to the repository's `shaders/`, so that the
/// packaged crate carries them as files.)
pub const PRELUDES: &[(&str, &str)] = &[
    ("groups", include_str!("../shaders/groups.wgsl")),
    ("batch", include_str!("../shaders/batch.wgsl")),
    ("random", include_str!("../shaders/random.wgsl")),
    ("camera", include_str!("../shaders/camera.wgsl")),
    ("grad_add", include_str!("../shaders/grad_add.wgsl")),
];

/// The kernel files (`shaders/<name>.wgsl`, each with entry points), by name.
pub const KERNELS: &[(&str, &str)] = &[
    ("camera_rays", include_str!("../shaders/camera_rays.wgsl")),
    ("adam", include_str!("../shaders/adam.wgsl")),
    ("matmul", include_str!("../shaders/matmul.wgsl")),
    ("dispatch_args", include_str!("../shaders/dispatch_args.wgsl")),
    ("hash_grid", include_str!("../shaders/hash_grid.wgsl")),
    ("spherical_harmonics", include_str!("../shaders/spherical_harmonics.wgsl")),
    ("appearance", include_str!("../shaders/appearance.wgsl")),
    ("poses", include_str!("../shaders/poses.wgsl")),
    ("occupancy", include_str!("../shaders/occupancy.wgsl")),
    ("march", include_str!("../shaders/march.wgsl")),
    ("volume", include_str!("../shaders/volume.wgsl")),
    ("visibility", include_str!("../shaders/visibility.wgsl")),
    ("sparsity", include_str!("../shaders/sparsity.wgsl")),
    ("stratified", include_str!("../shaders/stratified.wgsl")),
    ("view_tiles", include_str!("../shaders/view_tiles.wgsl")),
    ("rounds", include_str!("../shaders/rounds.wgsl")),
    ("frequency_encoding", include_str!("../shaders/frequency_encoding.wgsl")),
];

/// The directive naming a prelude a file needs: a line `#import name` (`shaders/name.wgsl`),
/// one per line, before the file's first line of code (comments and blank lines may come
/// before and between them).
const IMPORT: &str = "#import";

/// `src`'s imports in order, and `src` without its `#import` lines (naga cannot parse them).
fn split_imports<'a>(label: &str, src: &'a str) -> Result<(Vec<&'a str>, String), String> {
    let mut imports = Vec::new();
    let mut body = String::with_capacity(src.len());
    let mut in_header = true;
    for (i, line) in src.lines().enumerate() {
        let t = line.trim();
        if let Some(rest) = t.strip_prefix(IMPORT) {
            let name = rest.trim();
            let valid = rest.starts_with(char::is_whitespace)
                && !name.is_empty()
                && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
            if !valid {
                return Err(format!("{label}:{}: malformed import '{t}' (expected `{IMPORT} name`)", i + 1));
            }
            if !in_header {
                return Err(format!("{label}:{}: '{t}' after code: imports go at the top", i + 1));
            }
            imports.push(name);
            continue;
        }
        if !(t.is_empty() || t.starts_with("//")) {
            in_header = false;
        }
        body.push_str(line);
        body.push('\n');
    }
    Ok((imports, body))
}

/// `src` behind the preludes it imports, resolved in `preludes` (name, source): recursively,
/// each once, every prelude after those it imports, with the `#import` lines stripped. Fails
/// on an unknown name, a malformed or misplaced directive, or a cycle.
pub fn try_compose_with(label: &str, src: &str, preludes: &[(&str, &str)]) -> Result<String, String> {
    fn visit(
        from: &str,
        name: &str,
        preludes: &[(&str, &str)],
        done: &mut Vec<String>,
        open: &mut Vec<String>,
        out: &mut String,
    ) -> Result<(), String> {
        if done.iter().any(|d| d == name) {
            return Ok(());
        }
        if open.iter().any(|o| o == name) {
            return Err(format!("import cycle: {} -> {name}", open.join(" -> ")));
        }
        let Some(&(_, text)) = preludes.iter().find(|(n, _)| *n == name) else {
            let known: Vec<&str> = preludes.iter().map(|p| p.0).collect();
            return Err(format!("{from}: unknown import '{name}' (the preludes are {known:?})"));
        };
        let (imports, body) = split_imports(name, text)?;
        open.push(name.to_string());
        for i in imports {
            visit(name, i, preludes, done, open, out)?;
        }
        open.pop();
        done.push(name.to_string());
        out.push_str(&body);
        out.push('\n');
        Ok(())
    }
    let (imports, body) = split_imports(label, src)?;
    let (mut done, mut open, mut out) = (Vec::new(), Vec::new(), String::new());
    for i in imports {
        visit(label, i, preludes, &mut done, &mut open, &mut out)?;
    }
    out.push_str(&body);
    Ok(out)
}

/// `src` as the device compiles it: behind the preludes its `#import` lines name (also for
/// kernels generated at run time). Panics on a bad import, a programming error that the
/// tests catch for every file.
pub fn compose(label: &str, src: &str) -> String {
    try_compose_with(label, src, PRELUDES).unwrap_or_else(|e| panic!("{e}"))
}

/// The full source of kernel file `name`.
pub fn source(name: &str) -> String {
    let (_, src) =
        KERNELS.iter().find(|(n, _)| *n == name).unwrap_or_else(|| panic!("unknown kernel '{name}'"));
    compose(name, src)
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

/// How many storage buffers each entry point of `src` uses, by name (what
/// `max_storage_buffers_per_shader_stage` must allow of a kernel built with that entry).
#[cfg(feature = "validation")]
pub fn storage_buffers_of(label: &str, src: &str) -> Result<Vec<(String, usize)>, String> {
    use naga::valid::{Capabilities, ValidationFlags, Validator};
    let module = parse(label, src)?;
    let info = Validator::new(ValidationFlags::all(), Capabilities::all())
        .validate(&module)
        .map_err(|e| format!("{label}: {}", e.emit_to_string(src)))?;
    Ok(module
        .entry_points
        .iter()
        .enumerate()
        .map(|(i, entry)| {
            let uses = info.get_entry_point(i);
            let n = module
                .global_variables
                .iter()
                .filter(|(h, g)| {
                    matches!(g.space, naga::AddressSpace::Storage { .. }) && !uses[*h].is_empty()
                })
                .count();
            (entry.name.clone(), n)
        })
        .collect())
}

/// `storage_buffers_of` kernel file `name`.
#[cfg(feature = "validation")]
pub fn storage_buffers(name: &str) -> Result<Vec<(String, usize)>, String> {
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
