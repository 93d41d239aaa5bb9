//! Reference of `shaders/dispatch_args.wgsl`: the indirect workgroup grid of each entry.

use crate::kernels::dispatch_args::{Count, ENTRIES};
use crate::kernels::BatchGpu;

/// Every entry's (x, y, z) workgroups for `batch`: its count in whole workgroups, spread over
/// y past 32768 as direct dispatches are (`gpu::split_groups`), and (0, 1, 1) for none.
pub fn dispatch_args(batch: &BatchGpu) -> Vec<[u32; 3]> {
    ENTRIES
        .iter()
        .map(|&(count, per_group)| {
            let n = match count {
                Count::Rays => batch.n_rays,
                Count::Samples => batch.n_samples,
                Count::Points => batch.n_points,
            };
            let groups = n.div_ceil(per_group);
            let (x, y) = if groups == 0 { (0, 1) } else { crate::gpu::split_groups(groups) };
            [x, y, 1]
        })
        .collect()
}
