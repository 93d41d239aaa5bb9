//! Every shader parses, validates and translates with naga under the constants the host
//! uses. Needs no GPU.

use wgnerf::network::NetConfig;
use wgnerf::shaders::{validate, KERNELS};

fn fused(c: &NetConfig, extra: &[(&'static str, f64)]) -> Vec<(&'static str, f64)> {
    let mut v = vec![("HIDDEN", c.hidden as f64), ("TILE_ROWS", c.tile_rows() as f64)];
    v.extend_from_slice(extra);
    v
}

#[test]
fn every_kernel_validates() {
    let configs = [
        NetConfig::default(),
        NetConfig { hidden: 64, layers: 2, skip: 1, pos_freqs: 0, dir_freqs: 0 },
        NetConfig { hidden: 256, layers: 8, skip: 4, pos_freqs: 10, dir_freqs: 4 },
    ];
    for (name, _, _) in KERNELS {
        let sets: Vec<Vec<(&str, f64)>> = match *name {
            "mlp_forward" => configs
                .iter()
                .flat_map(|c| [fused(c, &[("STORE_ACTS", 1.0)]), fused(c, &[("STORE_ACTS", 0.0)])])
                .collect(),
            "mlp_backward" => configs.iter().map(|c| fused(c, &[])).collect(),
            "matmul" => vec![
                vec![("WG", 128.0), ("N", 1000.0), ("K", 128.0), ("M", 128.0)],
                vec![("WG", 64.0), ("N", 37.0), ("K", 250.0), ("M", 3.0)],
            ],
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
    let mut known: Vec<String> = KERNELS.iter().map(|(n, _, _)| format!("{n}.wgsl")).collect();
    known.extend(wgnerf::shaders::PRELUDES.iter().map(|p| p.to_string()));
    known.sort();
    assert_eq!(on_disk, known, "every .wgsl file is a kernel or a prelude, and validated");
}

#[test]
fn the_device_minimum_covers_every_kernels_storage_buffers() {
    let allowed = wgnerf::gpu::Requirements::minimum().storage_buffers as usize;
    assert_eq!(allowed, 8, "the minimum is WebGPU's default per-stage limit");
    for (name, _, _) in KERNELS {
        let n = wgnerf::shaders::storage_buffers(name).unwrap();
        assert!(n <= allowed, "{name} binds {n} storage buffers, the device minimum is {allowed}");
    }
}

#[test]
fn host_mirrors_match_the_shaders() {
    use std::mem::{offset_of, size_of};
    use wgnerf::kernels::BatchGpu;
    let src = wgnerf::shaders::source("dispatch_args");
    let batch =
        [offset_of!(BatchGpu, n_rays), offset_of!(BatchGpu, n_samples), offset_of!(BatchGpu, n_points)];
    wgnerf::shaders::check_mirror(&src, "Batch", size_of::<BatchGpu>(), &batch).unwrap();
    use wgnerf::kernels::ChunkGpu;
    let chunk = [
        offset_of!(ChunkGpu, ray_offset),
        offset_of!(ChunkGpu, n_rays),
        offset_of!(ChunkGpu, n_samples),
        offset_of!(ChunkGpu, index),
    ];
    wgnerf::shaders::check_mirror(&src, "Chunk", size_of::<ChunkGpu>(), &chunk).unwrap();
    // A wrong mirror is caught.
    assert!(wgnerf::shaders::check_mirror(&src, "Batch", 12, &batch[..2]).is_err());
}

/// The generated fused MLP kernels of every supported spec, with and without the optional
/// bindings, validate and bind at most 8 storage buffers.
#[test]
fn generated_fused_mlp_kernels_validate() {
    use wgnerf::kernels::dispatch_args::Count;
    use wgnerf::mlp::{self, Cols, DySource, GradIo, MlpIo, MlpSpec, OutActivation};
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
        MlpSpec::ngp_density(),
        MlpSpec::ngp_colour(),
        MlpSpec::seed_density(),
        MlpSpec::seed_colour(),
        small,
    ];
    for spec in specs {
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
                ("forward", mlp::forward_source(&spec, &io, true)),
                ("inference", mlp::forward_source(&spec, &io, false)),
                ("weight_grad", mlp::weight_grad_source(&spec, &io, 1000)),
            ];
            for (b, n_dx) in [(None, 0), (Some(dy_b), spec.n_in), (Some(dy_b), spec.n_in / 2)] {
                let grads = GradIo { dy_a, dy_b: b, dx: Cols { col: 0, stride: spec.n_in }, n_dx };
                sources.push(("backward", mlp::backward_source(&spec, &io, &grads)));
            }
            for (what, src) in sources {
                let label = format!("{what} {spec:?}");
                if let Err(e) = validate_source(&label, &src, &[]) {
                    panic!("{e}\n{src}");
                }
                let n = storage_buffers_of(&label, &src).unwrap();
                assert!(n <= 8, "{label} binds {n} storage buffers");
            }
        }
    }
}

#[test]
fn fused_mlp_gradient_wiring_is_checked() {
    use wgnerf::mlp::{Cols, DySource, GradIo, MlpSpec};
    let spec = MlpSpec::ngp_colour();
    let at = Cols { col: 0, stride: 4 };
    let ok = GradIo { dy_a: DySource { at, out: 0, width: 3 }, dy_b: None, dx: at, n_dx: 16 };
    ok.validate(&spec).unwrap();
    assert!(GradIo { dy_a: DySource { at, out: 1, width: 3 }, ..ok }.validate(&spec).is_err());
    assert!(GradIo { n_dx: 33, ..ok }.validate(&spec).is_err());
    assert!(GradIo { dy_b: Some(DySource { at, out: 0, width: 2 }), ..ok }.validate(&spec).is_err());
}
