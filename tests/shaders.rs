//! Every shader parses, validates and translates with naga under the constants the host
//! uses. Needs no GPU.

use wgnerf::kernels::march;
use wgnerf::kernels::occupancy::{self, Activation};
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
            "occupancy" => [Activation::Exp, Activation::Relu].map(occupancy::constants).to_vec(),
            "march" => vec![march::constants()],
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
    let layout = [offset_of!(FieldLayoutGpu, col), offset_of!(FieldLayoutGpu, stride)];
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
    ];
    wgnerf::shaders::check_mirror(&src_march, "March", size_of::<MarchGpu>(), &m).unwrap();
    // A wrong mirror is caught.
    assert!(wgnerf::shaders::check_mirror(&src, "Batch", 12, &batch[..2]).is_err());
}
