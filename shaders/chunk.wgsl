// Shared by every kernel: the slice of a batch one dispatch works on (mirrors `ChunkGpu` in
// crates/wgnerf/src/kernels/mod.rs), and the linear index of a workgroup in a grid that
// `gpu::split_groups` spreads over y.

struct Chunk {
    ray_offset: u32, // global index of this chunk's first ray
    n_rays: u32,
    n_samples: u32,  // n_rays * samples per ray
    index: u32,      // chunk number within the step
}

const GROUP_STRIDE: u32 = 32768u;

fn group_index(wid: vec3<u32>) -> u32 {
    return wid.x + wid.y * GROUP_STRIDE;
}
