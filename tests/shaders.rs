//! Every shader parses, validates and translates with naga (SPIR-V, MSL, HLSL and GLSL ES, as
//! wgpu's back ends would) under the constants the host uses. Needs no GPU.

use wgnerf::kernels::march;
use wgnerf::kernels::occupancy::{self, Activation};
use wgnerf::shaders::{validate, KERNELS};

#[test]
fn every_kernel_validates() {
    for (name, _) in KERNELS {
        let sets: Vec<Vec<(&str, f64)>> = match *name {
            "matmul" => vec![
                vec![("WG", 128.0), ("N", 1000.0), ("K", 128.0), ("M", 128.0)],
                vec![("WG", 64.0), ("N", 37.0), ("K", 250.0), ("M", 3.0)],
            ],
            "hash_grid" => {
                vec![vec![("GROUP_SAMPLES", wgnerf::kernels::hash_grid::GROUP_SAMPLES as f64)]]
            }
            "spherical_harmonics" => vec![vec![("WG", wgnerf::kernels::spherical_harmonics::WG as f64)]],
            "occupancy" => [Activation::Exp, Activation::Relu].map(occupancy::constants).to_vec(),
            "march" => vec![march::constants()],
            "sparsity" => vec![wgnerf::kernels::sparsity::constants()],
            "volume" => [0.0, 1.0]
                .into_iter()
                .flat_map(|a| [0.0, 1.0].map(|l| vec![("WG", 64.0), ("ACTIVATION", a), ("LOSS", l)]))
                .collect(),
            _ => vec![vec![]],
        };
        for constants in sets {
            if let Err(e) = validate(name, &constants) {
                panic!("{name} with {constants:?}:\n{e}");
            }
        }
    }
}

#[test]
fn shader_files_on_disk_are_the_ones_compiled_in() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shaders");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .expect("shaders/ exists")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    on_disk.sort();
    let known = KERNELS.iter().chain(wgnerf::shaders::PRELUDES).map(|(n, _)| format!("{n}.wgsl"));
    let mut known: Vec<String> = known.collect();
    known.sort();
    assert_eq!(on_disk, known, "every .wgsl file is a kernel or a prelude, and validated");
}

/// `name`s of the `#import name` lines of `src` (an independent reading of the directive, to
/// check the composer against).
fn imports_of(src: &str) -> Vec<&str> {
    src.lines().filter_map(|l| l.trim().strip_prefix("#import ")).map(str::trim).collect()
}

/// `src` without its `#import` lines, as the composer pastes it.
fn without_imports(src: &str) -> String {
    src.lines().filter(|l| !l.trim_start().starts_with("#import")).map(|l| format!("{l}\n")).collect()
}

#[test]
fn every_import_resolves_and_each_prelude_is_composed_in_once() {
    use wgnerf::shaders::{compose, PRELUDES};
    let prelude = |name: &str| PRELUDES.iter().find(|p| p.0 == name).map(|p| p.1);
    for (name, src) in KERNELS.iter().chain(PRELUDES) {
        let composed = compose(name, src);
        assert!(!composed.contains("#import"), "{name}: the directives are stripped");
        // Every prelude `name` needs, directly or through another prelude.
        let mut needed: Vec<&str> = Vec::new();
        let mut todo = imports_of(src);
        while let Some(i) = todo.pop() {
            let text = prelude(i).unwrap_or_else(|| panic!("{name}: unknown import '{i}'"));
            if !needed.contains(&i) {
                needed.push(i);
                todo.extend(imports_of(text));
            }
        }
        let at = |p: &str| {
            let text = without_imports(prelude(p).unwrap());
            assert_eq!(composed.matches(text.as_str()).count(), 1, "{name}: prelude {p} exactly once");
            composed.find(text.as_str()).unwrap()
        };
        for &p in &needed {
            let pos = at(p);
            for q in imports_of(prelude(p).unwrap()) {
                assert!(at(q) < pos, "{name}: {q} comes before {p}, which imports it");
            }
        }
        for (p, text) in PRELUDES {
            if !needed.contains(p) && p != name {
                assert!(!composed.contains(without_imports(text).as_str()), "{name}: {p} is not imported");
            }
        }
    }
    // Kernels generated at run time say what they need the same way.
    use wgnerf::kernels::dispatch_args::Count;
    use wgnerf::kernels::fused_mlp::spec::{Cols, MlpIo, MlpStyle};
    let spec = wgnerf_tests::ngp_mlps().0;
    let x = Cols { col: 0, stride: spec.n_in };
    let io = MlpIo { offset: 0, x, y: Cols { col: 0, stride: spec.n_out }, count: Count::Samples };
    let generated = MlpStyle::Tiled.forward_source(&spec, &io, false);
    assert!(!generated.contains("#import"));
    assert_eq!(generated.matches(without_imports(prelude("batch").unwrap()).as_str()).count(), 1);
}

#[test]
fn the_composer_orders_dedupes_and_refuses_bad_imports() {
    use wgnerf::shaders::try_compose_with;
    let files = [
        ("a", "// a\n#import b\n#import c\nconst A: u32 = 1u;\n"),
        ("b", "#import c\nconst B: u32 = 2u;\n"),
        ("c", "const C: u32 = 3u;\n"),
        ("x", "#import y\n"),
        ("y", "#import x\n"),
    ];
    let out = try_compose_with("body", "#import a\n\n#import c\nfn f() {}\n", &files).unwrap();
    assert_eq!(out, "const C: u32 = 3u;\n\nconst B: u32 = 2u;\n\n// a\nconst A: u32 = 1u;\n\n\nfn f() {}\n");
    let err = |src: &str| try_compose_with("body", src, &files).unwrap_err();
    let e = err("#import a\n#import nosuch\n");
    assert!(e.contains("unknown import 'nosuch'"), "{e}");
    let e = err("#import x\n");
    assert!(e.contains("cycle"), "{e}");
    let e = err("fn f() {}\n#import a\n");
    assert!(e.contains("at the top"), "{e}");
    for bad in ["#importa\n", "#import a b\n", "#import\n"] {
        assert!(err(bad).contains("malformed"), "{bad}");
    }
}

#[test]
#[should_panic(expected = "unknown import 'nosuch'")]
fn composing_an_unknown_import_panics() {
    wgnerf::shaders::compose("generated", "#import nosuch\n");
}

/// A `const` is declared in one WGSL file only: one shared by several lives in a prelude they
/// import (two with one name but different meanings would also clash in one composition).
#[test]
fn no_const_is_declared_in_two_shader_files() {
    let mut seen: Vec<(String, &str)> = Vec::new();
    for (file, src) in KERNELS.iter().chain(wgnerf::shaders::PRELUDES) {
        for line in src.lines() {
            let Some(rest) = line.trim_start().strip_prefix("const ") else { continue };
            let name: String = rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
            if let Some((_, other)) = seen.iter().find(|(n, _)| *n == name) {
                panic!("const {name} is declared in {other}.wgsl and {file}.wgsl");
            }
            seen.push((name, file));
        }
    }
    assert!(seen.iter().any(|(n, f)| n == "GROUP_STRIDE" && *f == "groups"), "the scan finds consts");
    assert!(seen.iter().any(|(n, f)| n == "DROPPED" && *f == "batch"));
}

#[test]
fn the_device_minimum_covers_every_kernels_storage_buffers() {
    let allowed = wgnerf::gpu::Requirements::minimum().storage_buffers as usize;
    assert_eq!(allowed, 8, "the minimum is WebGPU's default per-stage limit");
    let mut entries = 0;
    for (name, _) in KERNELS {
        for (entry, n) in wgnerf::shaders::storage_buffers(name).unwrap() {
            // Entries past the minimum check the adapter for what they bind in their wrapper.
            let allowed = match (*name, entry.as_str()) {
                ("volume", "train") => wgnerf::kernels::volume::TRAIN_STORAGE_BUFFERS as usize,
                // Its kernel's layout binds all 11 (Kernel::new checks them against the adapter).
                ("visibility", "copy") => 9,
                _ => allowed,
            };
            assert!(
                n <= allowed,
                "{name}'s {entry} binds {n} storage buffers, the device minimum is {allowed}"
            );
            entries += 1;
        }
    }
    assert!(entries > KERNELS.len(), "entry points counted: {entries}");
    let volume = wgnerf::shaders::storage_buffers("volume").unwrap();
    assert!(volume.contains(&("train".to_string(), 10)), "volume's train entry binds 10: {volume:?}");
}

#[test]
fn host_mirrors_match_the_shaders() {
    use std::mem::{offset_of, size_of};
    use wgnerf::kernels::BatchGpu;
    let src = wgnerf::shaders::source("dispatch_args");
    let batch = [
        offset_of!(BatchGpu, n_rays),
        offset_of!(BatchGpu, n_samples),
        offset_of!(BatchGpu, n_points),
        offset_of!(BatchGpu, first_ray),
    ];
    wgnerf::shaders::check_mirror(&src, "Batch", size_of::<BatchGpu>(), &batch).unwrap();
    use wgnerf::kernels::dispatch_args::{Count, EntryGpu};
    let entry = [offset_of!(EntryGpu, count), offset_of!(EntryGpu, group_size)];
    wgnerf::shaders::check_mirror(&src, "Entry", size_of::<EntryGpu>(), &entry).unwrap();
    for count in [Count::Rays, Count::Samples, Count::Points] {
        let name = match count {
            Count::Rays => "COUNT_RAYS",
            Count::Samples => "COUNT_SAMPLES",
            Count::Points => "COUNT_POINTS",
        };
        assert_eq!(wgnerf::shaders::const_u32(&src, name), Ok(count as u32), "{name}");
    }
    assert_eq!(wgnerf::shaders::const_u32(&src, "DROPPED"), Ok(wgnerf::kernels::march::DROPPED));
    for (name, value) in [
        ("RESUME_PAUSED", wgnerf::kernels::march::RESUME_PAUSED),
        ("RESUME_DONE", wgnerf::kernels::march::RESUME_DONE),
    ] {
        assert_eq!(wgnerf::shaders::const_u32(&src, name), Ok(value), "{name}");
    }
    use wgnerf::kernels::adam::{AdamGpu, GroupGpu};
    let adam = wgnerf::shaders::source("adam");
    let group = [
        offset_of!(GroupGpu, start),
        offset_of!(GroupGpu, end),
        offset_of!(GroupGpu, lr),
        offset_of!(GroupGpu, eps),
        offset_of!(GroupGpu, weight_decay),
        offset_of!(GroupGpu, flags),
    ];
    wgnerf::shaders::check_mirror(&adam, "Group", size_of::<GroupGpu>(), &group).unwrap();
    let top = [
        offset_of!(AdamGpu, beta1),
        offset_of!(AdamGpu, beta2),
        offset_of!(AdamGpu, c1),
        offset_of!(AdamGpu, c2),
        offset_of!(AdamGpu, n_groups),
        offset_of!(AdamGpu, n),
        offset_of!(AdamGpu, groups),
    ];
    wgnerf::shaders::check_mirror(&adam, "Adam", size_of::<AdamGpu>(), &top).unwrap();
    use wgnerf::kernels::camera_rays::RayGenGpu;
    let gen = [
        offset_of!(RayGenGpu, seed),
        offset_of!(RayGenGpu, step),
        offset_of!(RayGenGpu, image),
        offset_of!(RayGenGpu, key),
        offset_of!(RayGenGpu, n_images),
        offset_of!(RayGenGpu, camera),
        offset_of!(RayGenGpu, first),
        offset_of!(RayGenGpu, use_list),
        offset_of!(RayGenGpu, sub),
    ];
    let src = wgnerf::shaders::source("camera_rays");
    wgnerf::shaders::check_mirror(&src, "RayGen", size_of::<RayGenGpu>(), &gen).unwrap();
    let cam = wgnerf::camera::CameraGpu::offsets();
    wgnerf::shaders::check_mirror(&src, "Camera", size_of::<wgnerf::camera::CameraGpu>(), &cam).unwrap();
    use wgnerf::kernels::hash_grid::{GridGpu, IoGpu, LevelGpu};
    let src = wgnerf::shaders::source("hash_grid");
    let level = [
        offset_of!(LevelGpu, offset),
        offset_of!(LevelGpu, entries),
        offset_of!(LevelGpu, res),
        offset_of!(LevelGpu, dense),
        offset_of!(LevelGpu, scale),
    ];
    wgnerf::shaders::check_mirror(&src, "Level", size_of::<LevelGpu>(), &level).unwrap();
    let grid = [offset_of!(GridGpu, offset), offset_of!(GridGpu, n_levels), offset_of!(GridGpu, level)];
    wgnerf::shaders::check_mirror(&src, "Grid", size_of::<GridGpu>(), &grid).unwrap();
    let io = [
        offset_of!(IoGpu, count),
        offset_of!(IoGpu, in_stride),
        offset_of!(IoGpu, in_first),
        offset_of!(IoGpu, out_stride),
        offset_of!(IoGpu, out_col),
        offset_of!(IoGpu, d_stride),
        offset_of!(IoGpu, d_col),
    ];
    wgnerf::shaders::check_mirror(&src, "Io", size_of::<IoGpu>(), &io).unwrap();
    assert_eq!(wgnerf::shaders::const_u32(&src, "WG"), Ok(wgnerf::kernels::hash_grid::WG));
    use wgnerf::kernels::poses::PosesGpu;
    let poses = [
        offset_of!(PosesGpu, lo),
        offset_of!(PosesGpu, size),
        offset_of!(PosesGpu, inv_size),
        offset_of!(PosesGpu, offset),
        offset_of!(PosesGpu, n_images),
        offset_of!(PosesGpu, contract),
    ];
    let src = wgnerf::shaders::source("poses");
    wgnerf::shaders::check_mirror(&src, "Poses", size_of::<PosesGpu>(), &poses).unwrap();
    assert_eq!(wgnerf::shaders::const_u32(&src, "PER_IMAGE"), Ok(wgnerf::cpu::poses::PER_IMAGE as u32));
    use wgnerf::kernels::spherical_harmonics::ShIo;
    let sh = [
        offset_of!(ShIo, in_stride),
        offset_of!(ShIo, in_first),
        offset_of!(ShIo, out_stride),
        offset_of!(ShIo, out_col),
    ];
    wgnerf::shaders::check_mirror(
        &wgnerf::shaders::source("spherical_harmonics"),
        "Sh",
        size_of::<ShIo>(),
        &sh,
    )
    .unwrap();
    use wgnerf::kernels::appearance::{AppearanceGpu, MAX_WIDTH};
    let app = [
        offset_of!(AppearanceGpu, width),
        offset_of!(AppearanceGpu, n_images),
        offset_of!(AppearanceGpu, offset),
        offset_of!(AppearanceGpu, geo_stride),
        offset_of!(AppearanceGpu, geo_col),
        offset_of!(AppearanceGpu, d_stride),
        offset_of!(AppearanceGpu, d_col),
    ];
    let src = wgnerf::shaders::source("appearance");
    wgnerf::shaders::check_mirror(&src, "Appearance", size_of::<AppearanceGpu>(), &app).unwrap();
    assert_eq!(wgnerf::shaders::const_u32(&src, "MAX_WIDTH"), Ok(MAX_WIDTH));
    use wgnerf::kernels::occupancy::{FieldLayoutGpu, OccupancyGpu};
    let src = wgnerf::shaders::source("occupancy");
    let occ = [
        offset_of!(OccupancyGpu, res),
        offset_of!(OccupancyGpu, n_cells),
        offset_of!(OccupancyGpu, n_points),
        offset_of!(OccupancyGpu, n_uniform),
        offset_of!(OccupancyGpu, seed),
        offset_of!(OccupancyGpu, step),
        offset_of!(OccupancyGpu, all_cells),
        offset_of!(OccupancyGpu, dt),
    ];
    wgnerf::shaders::check_mirror(&src, "Occupancy", size_of::<OccupancyGpu>(), &occ).unwrap();
    let layout = [
        offset_of!(FieldLayoutGpu, col),
        offset_of!(FieldLayoutGpu, stride),
        offset_of!(FieldLayoutGpu, first),
    ];
    wgnerf::shaders::check_mirror(&src, "FieldLayout", size_of::<FieldLayoutGpu>(), &layout).unwrap();
    use wgnerf::kernels::march::MarchGpu;
    let src_march = wgnerf::shaders::source("march");
    let m = [
        offset_of!(MarchGpu, lo),
        offset_of!(MarchGpu, size),
        offset_of!(MarchGpu, inv_size),
        offset_of!(MarchGpu, ds),
        offset_of!(MarchGpu, inv_ds),
        offset_of!(MarchGpu, dt),
        offset_of!(MarchGpu, res),
        offset_of!(MarchGpu, max_samples),
        offset_of!(MarchGpu, max_steps),
        offset_of!(MarchGpu, capacity),
        offset_of!(MarchGpu, jitter),
        offset_of!(MarchGpu, seed),
        offset_of!(MarchGpu, step),
        offset_of!(MarchGpu, contract),
        offset_of!(MarchGpu, crop_lo),
        offset_of!(MarchGpu, round_samples),
        offset_of!(MarchGpu, crop_hi),
        offset_of!(MarchGpu, fresh),
    ];
    wgnerf::shaders::check_mirror(&src_march, "March", size_of::<MarchGpu>(), &m).unwrap();
    // Constants the CPU references keep as the shaders do.
    assert_eq!(wgnerf::shaders::const_f32(&src_march, "FAR_NORM"), Ok(wgnerf::cpu::march::FAR_NORM));
    let stratified = wgnerf::shaders::source("stratified");
    let far_delta = wgnerf::shaders::const_f32(&stratified, "FAR_DELTA").map(f64::from);
    assert_eq!(far_delta, Ok(wgnerf::cpu::composite::FAR_DELTA as f32 as f64));
    use wgnerf::kernels::rounds::{RoundStateGpu, RoundsGpu, MAX_DOUBLINGS};
    let rounds = wgnerf::shaders::source("rounds");
    let prm = [
        offset_of!(RoundsGpu, tile_rays),
        offset_of!(RoundsGpu, capacity),
        offset_of!(RoundsGpu, max_samples),
        offset_of!(RoundsGpu, first),
    ];
    wgnerf::shaders::check_mirror(&rounds, "Rounds", size_of::<RoundsGpu>(), &prm).unwrap();
    let state = [
        offset_of!(RoundStateGpu, alive),
        offset_of!(RoundStateGpu, round),
        offset_of!(RoundStateGpu, round_samples),
    ];
    wgnerf::shaders::check_mirror(&rounds, "RoundState", size_of::<RoundStateGpu>(), &state).unwrap();
    assert_eq!(wgnerf::shaders::const_u32(&rounds, "MAX_DOUBLINGS"), Ok(MAX_DOUBLINGS));
    use wgnerf::kernels::volume::VolumeGpu;
    let volume = [
        offset_of!(VolumeGpu, sigma_col),
        offset_of!(VolumeGpu, geo_stride),
        offset_of!(VolumeGpu, min_transmittance),
        offset_of!(VolumeGpu, huber_delta),
        offset_of!(VolumeGpu, background),
        offset_of!(VolumeGpu, random_background),
        offset_of!(VolumeGpu, seed),
        offset_of!(VolumeGpu, step),
        offset_of!(VolumeGpu, sub_rays),
        offset_of!(VolumeGpu, distortion),
        offset_of!(VolumeGpu, loss_pixels),
        offset_of!(VolumeGpu, min_tau),
    ];
    let volume_src = wgnerf::shaders::source("volume");
    wgnerf::shaders::check_mirror(&volume_src, "Volume", size_of::<VolumeGpu>(), &volume).unwrap();
    assert_eq!(
        wgnerf::shaders::const_u32(&volume_src, "MAX_SUB_RAYS"),
        Ok(wgnerf::kernels::volume::MAX_SUB_RAYS)
    );
    assert!(wgnerf::shaders::const_u32(&volume_src, "NO_SUCH_CONST").is_err());
    assert_eq!(
        wgnerf::shaders::const_f32(&volume_src, "SIGMA_HAT_CLAMP"),
        Ok(wgnerf::kernels::volume::SIGMA_HAT_CLAMP)
    );
    assert!(wgnerf::shaders::const_u32(&volume_src, "SIGMA_HAT_CLAMP").is_err());
    use wgnerf::kernels::visibility::VisibilityGpu;
    let visibility = [
        offset_of!(VisibilityGpu, min_transmittance),
        offset_of!(VisibilityGpu, geo_stride),
        offset_of!(VisibilityGpu, sigma_col),
        offset_of!(VisibilityGpu, min_tau),
    ];
    let visibility_src = wgnerf::shaders::source("visibility");
    wgnerf::shaders::check_mirror(&visibility_src, "Visibility", size_of::<VisibilityGpu>(), &visibility)
        .unwrap();
    use wgnerf::kernels::sparsity::SparsityGpu;
    let sparsity = [
        offset_of!(SparsityGpu, n_points),
        offset_of!(SparsityGpu, capacity),
        offset_of!(SparsityGpu, res),
        offset_of!(SparsityGpu, n_cells),
        offset_of!(SparsityGpu, seed),
        offset_of!(SparsityGpu, step),
        offset_of!(SparsityGpu, dt),
        offset_of!(SparsityGpu, scale),
        offset_of!(SparsityGpu, geo_stride),
        offset_of!(SparsityGpu, sigma_col),
    ];
    let sparsity_src = wgnerf::shaders::source("sparsity");
    wgnerf::shaders::check_mirror(&sparsity_src, "Sparsity", size_of::<SparsityGpu>(), &sparsity).unwrap();
    use wgnerf::kernels::stratified::StratifiedGpu;
    let stratified = [
        offset_of!(StratifiedGpu, near),
        offset_of!(StratifiedGpu, far),
        offset_of!(StratifiedGpu, n_samples),
        offset_of!(StratifiedGpu, jitter),
        offset_of!(StratifiedGpu, seed),
        offset_of!(StratifiedGpu, step),
    ];
    let stratified_src = wgnerf::shaders::source("stratified");
    wgnerf::shaders::check_mirror(&stratified_src, "Stratified", size_of::<StratifiedGpu>(), &stratified)
        .unwrap();
    use wgnerf::kernels::view_tiles::{CursorGpu, Format, ViewTilesGpu};
    let view_src = wgnerf::shaders::source("view_tiles");
    let view = [
        offset_of!(ViewTilesGpu, end),
        offset_of!(ViewTilesGpu, tile_pixels),
        offset_of!(ViewTilesGpu, rays_per_pixel),
        offset_of!(ViewTilesGpu, samples_per_ray),
        offset_of!(ViewTilesGpu, width),
        offset_of!(ViewTilesGpu, row_words),
        offset_of!(ViewTilesGpu, format),
        offset_of!(ViewTilesGpu, row0),
        offset_of!(ViewTilesGpu, show),
        offset_of!(ViewTilesGpu, near),
        offset_of!(ViewTilesGpu, far),
    ];
    wgnerf::shaders::check_mirror(&view_src, "ViewTiles", size_of::<ViewTilesGpu>(), &view).unwrap();
    let cursor = [offset_of!(CursorGpu, next), offset_of!(CursorGpu, first), offset_of!(CursorGpu, n_pixels)];
    wgnerf::shaders::check_mirror(&view_src, "Cursor", size_of::<CursorGpu>(), &cursor).unwrap();
    for (name, format) in [
        ("FORMAT_RGBA8", Format::Rgba8),
        ("FORMAT_BGRA8", Format::Bgra8),
        ("FORMAT_RGBA32F", Format::Rgba32Float),
    ] {
        assert_eq!(wgnerf::shaders::const_u32(&view_src, name), Ok(format as u32), "{name}");
    }
    use wgnerf::model::Show;
    let depth = Show::Depth { near: 0.0, far: 1.0 };
    for (name, show) in
        [("SHOW_COLOUR", Show::Colour), ("SHOW_DEPTH", depth), ("SHOW_OPACITY", Show::Opacity)]
    {
        assert_eq!(wgnerf::shaders::const_u32(&view_src, name), Ok(show.code().0), "{name}");
    }
    assert_eq!(wgnerf::shaders::const_f32(&view_src, "EMPTY"), Ok(wgnerf::picture::EMPTY));
    use wgnerf::kernels::frequency_encoding::FrequencyEncodingGpu;
    let frequency = [
        offset_of!(FrequencyEncodingGpu, pos_freqs),
        offset_of!(FrequencyEncodingGpu, dir_freqs),
        offset_of!(FrequencyEncodingGpu, pos_stride),
        offset_of!(FrequencyEncodingGpu, dir_stride),
        offset_of!(FrequencyEncodingGpu, dir_col),
        offset_of!(FrequencyEncodingGpu, dir_end),
    ];
    let frequency_src = wgnerf::shaders::source("frequency_encoding");
    let size = size_of::<FrequencyEncodingGpu>();
    wgnerf::shaders::check_mirror(&frequency_src, "FrequencyEncoding", size, &frequency).unwrap();
    // A wrong mirror is caught.
    assert!(wgnerf::shaders::check_mirror(&src, "Batch", 12, &batch[..2]).is_err());
}

/// The generated fused MLP kernels of every supported spec in both styles, with and without
/// the optional bindings, validate and bind at most 8 storage buffers.
#[test]
fn generated_fused_mlp_kernels_validate() {
    use wgnerf::kernels::dispatch_args::Count;
    use wgnerf::kernels::fused_mlp::spec::{
        Cols, DySource, GradIo, GradWrite, MlpIo, MlpSpec, MlpStyle, OutActivation,
    };
    use wgnerf::shaders::{storage_buffers_of, validate_source};
    let small = MlpSpec {
        n_in: 5,
        hidden: vec![8],
        n_out: 2,
        skip: None,
        out_activation: OutActivation::Sigmoid,
        bias: true,
    };
    let specs = [
        wgnerf_tests::ngp_mlps().0,
        wgnerf_tests::ngp_mlps().1,
        seed_field().density,
        seed_field().colour,
        small,
    ];
    // The lanes style only where a CPU rasterizer's 32 KiB of workgroup memory holds the weights.
    let lanes_fit = |s: &MlpSpec| wgnerf::kernels::fused_mlp::spec::lanes::workgroup_bytes(s) <= 32 << 10;
    let cases = specs.into_iter().flat_map(|s| {
        let lanes = lanes_fit(&s).then(|| (s.clone(), MlpStyle::Lanes));
        [(s, MlpStyle::Tiled)].into_iter().chain(lanes)
    });
    for (spec, style) in cases {
        spec.validate().unwrap();
        for count in [Count::Samples, Count::Points] {
            let io = MlpIo {
                offset: 17,
                x: Cols { col: 3, stride: spec.n_in + 5 },
                y: Cols { col: 1, stride: spec.n_out + 2 },
                count,
            };
            let dy_a = DySource { at: Cols { col: 0, stride: 4 }, out: 0, width: spec.n_out.min(4) };
            let dy_b = DySource { at: Cols { col: 0, stride: 1 }, out: 0, width: 1 };
            let mut sources = vec![
                ("forward", style.forward_source(&spec, &io, true)),
                ("inference", style.forward_source(&spec, &io, false)),
                ("weight_grad", style.weight_grad_source(&spec, &io, 1000, GradWrite::Overwrite)),
                ("weight_grad adding", style.weight_grad_source(&spec, &io, 1000, GradWrite::Add)),
            ];
            for (b, n_dx) in [(None, 0), (Some(dy_b), spec.n_in), (Some(dy_b), spec.n_in / 2)] {
                let grads = GradIo { dy_a, dy_b: b, dx: Cols { col: 0, stride: spec.n_in }, n_dx };
                sources.push(("backward", style.backward_source(&spec, &io, &grads)));
            }
            for (what, src) in sources {
                let label = format!("{what} {style:?} {spec:?}");
                if let Err(e) = validate_source(&label, &src, &[]) {
                    panic!("{e}\n{src}");
                }
                for (entry, n) in storage_buffers_of(&label, &src).unwrap() {
                    assert!(n <= 8, "{label}'s {entry} binds {n} storage buffers");
                }
            }
        }
    }
}

#[test]
fn fused_mlp_gradient_wiring_is_checked() {
    use wgnerf::kernels::fused_mlp::spec::{Cols, DySource, GradIo};
    let spec = wgnerf_tests::ngp_mlps().1;
    let at = Cols { col: 0, stride: 4 };
    let ok = GradIo { dy_a: DySource { at, out: 0, width: 3 }, dy_b: None, dx: at, n_dx: 16 };
    ok.validate(&spec).unwrap();
    assert!(GradIo { dy_a: DySource { at, out: 1, width: 3 }, ..ok }.validate(&spec).is_err());
    assert!(GradIo { n_dx: 33, ..ok }.validate(&spec).is_err());
    assert!(GradIo { dy_b: Some(DySource { at, out: 0, width: 2 }), ..ok }.validate(&spec).is_err());
}

/// The seed field at the seed's defaults.
fn seed_field() -> wgnerf::models::seed::field::SeedField {
    wgnerf::models::seed::field::SeedField::new(&wgnerf::models::seed::network::NetConfig::default()).unwrap()
}

/// The translation to the other back ends can fail: a kernel valid for Vulkan but not for
/// GLSL ES (a 64-bit float, which GLSL ES lacks) is refused, naming the back end.
#[test]
fn translation_to_other_backends_catches_what_they_lack() {
    let src = "@group(0) @binding(0) var<storage, read_write> out: array<f32>;\n\
               @compute @workgroup_size(1) fn main() { let x: f64 = 1.0lf; out[0] = f32(x); }";
    let e = wgnerf::shaders::validate_source("f64", src, &[]).expect_err("GLSL ES has no f64");
    assert!(["MSL", "HLSL", "GLSL"].iter().any(|b| e.contains(b)), "{e}");
    let ok = "@group(0) @binding(0) var<storage, read_write> out: array<f32>;\n\
              @compute @workgroup_size(1) fn main() { out[0] = 1.0; }";
    wgnerf::shaders::validate_source("f32", ok, &[]).unwrap();
}
