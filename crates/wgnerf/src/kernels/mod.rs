//! Host wrappers of the WGSL kernels, one module per shader file: each builds its pipelines,
//! owns its small uniforms, makes bind groups from caller-owned buffers and records dispatches.
//!
//! Internal: public only with the `internals` feature (the tests drive every kernel alone).

pub mod adam;
pub mod appearance;
pub mod camera_rays;
pub mod dispatch_args;
pub mod frequency_encoding;
pub mod fused_mlp;
pub mod hash_grid;
pub mod march;
// A benchmark of raw matmul throughput, used by `bench` and the tests only.
#[cfg(feature = "internals")]
pub mod matmul;
pub mod occupancy;
pub mod poses;
pub mod rounds;
pub mod sparsity;
pub mod spherical_harmonics;
pub mod stratified;
pub mod view_tiles;
pub mod visibility;
pub mod volume;

/// Mirrors `struct Batch` in `shaders/batch.wgsl`: sizes of a GPU-sized batch, written by the
/// estimator on the GPU (tests write them from the host).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct BatchGpu {
    pub n_rays: u32,
    pub n_samples: u32,
    pub n_points: u32,
    /// The batch's first ray within its step, when a step is cut into batches (the seed's
    /// chunks); what a ray draws depends on its index in the step.
    pub first_ray: u32,
}

/// Binding of a whole buffer.
pub fn whole(buffer: &wgpu::Buffer) -> wgpu::BindingResource<'_> {
    buffer.as_entire_binding()
}
