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
        // Kernels past the minimum check the adapter for what they bind in their wrapper.
        let allowed = match *name {
            "volume" => wgnerf::kernels::volume::TRAIN_STORAGE_BUFFERS as usize,
            _ => allowed,
        };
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
    ];
    let volume_src = wgnerf::shaders::source("volume");
    wgnerf::shaders::check_mirror(&volume_src, "Volume", size_of::<VolumeGpu>(), &volume).unwrap();
    // A wrong mirror is caught.
    assert!(wgnerf::shaders::check_mirror(&src, "Batch", 12, &batch[..2]).is_err());
}
