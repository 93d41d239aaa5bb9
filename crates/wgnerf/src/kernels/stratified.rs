//! Host side of `shaders/stratified.wgsl`: the seed model's estimator, a fixed number of
//! samples a ray in equal bins (jittered for training, midpoints for renders), packed as the
//! occupancy march packs its samples.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

/// Rays per workgroup.
const GROUP: u32 = 64;

/// Mirrors `struct Stratified` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct StratifiedGpu {
    pub near: f32,
    pub far: f32,
    /// Samples a ray.
    pub n_samples: u32,
    /// 1: jittered inside the bins (training), 0: bin midpoints.
    pub jitter: u32,
    pub seed: u32,
    pub step: u32,
    pub _pad: [u32; 2],
}

/// The buffers of one placement (caller-owned).
pub struct StratifiedBuffers<'a> {
    /// A `Batch`: its `n_rays` rays are sampled.
    pub batch: &'a wgpu::Buffer,
    /// Two vec4 per ray (`camera_rays.wgsl`'s layout).
    pub rays: &'a wgpu::Buffer,
    /// `(first, count)` per ray.
    pub ray_ranges: &'a wgpu::Buffer,
    /// Two vec4 per packed sample, `n_samples` a ray.
    pub samples: &'a wgpu::Buffer,
}

pub struct Stratified {
    kernel: Kernel,
    params: wgpu::Buffer,
}

impl Stratified {
    pub fn new(ctx: &GpuContext, params: &StratifiedGpu) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "stratified",
            &crate::shaders::source("stratified"),
            &["place"],
            &[Uniform, StorageRead, StorageRead, Storage, Storage],
            &[],
        )?;
        let params = ctx.uniform_init("stratified", params);
        Ok(Stratified { kernel, params })
    }

    /// Sets the uniform (a training step's seed and step; they take effect at the next submit).
    pub fn set(&self, ctx: &GpuContext, params: &StratifiedGpu) {
        ctx.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(params));
    }

    pub fn bind(&self, ctx: &GpuContext, b: &StratifiedBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[whole(&self.params), whole(b.batch), whole(b.rays), whole(b.ray_ranges), whole(b.samples)],
        )
    }

    /// Over `n_rays` rays (at least the batch's `n_rays`).
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        self.kernel.dispatch(pass, 0, bind, n_rays.div_ceil(GROUP));
    }
}
