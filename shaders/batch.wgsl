// Shared by the kernels of GPU-sized batches (the ngp pipeline): the sizes of the current
// batch, written on the GPU by the estimator (mirrors `BatchGpu` in
// crates/wgnerf/src/kernels/mod.rs). Kernels bound-check against it; their dispatches are
// indirect, sized by `dispatch_args.wgsl` from the same numbers.

struct Batch {
    n_rays: u32,    // rays of the batch
    n_samples: u32, // packed samples of those rays
    n_points: u32,  // points of an occupancy-grid update
    first_ray: u32, // the batch's first ray in its step (the seed's chunks; else 0)
}

// A ray's packed samples are `ray_ranges[r] = (first, count)`; a ray the march had no room
// for is (DROPPED, 0) (mirrors `kernels::march::DROPPED`).
const DROPPED: u32 = 0xffffffffu;

// A ray's `resume` state in a render's rounds (mirrors `kernels::march::RESUME_*`): 0 (the
// host clears the buffer) not yet marched, paused after a round, or done (marched to its end,
// or made opaque by volume rendering).
const RESUME_PAUSED: u32 = 1u;
const RESUME_DONE: u32 = 2u;
