//! Host side of `shaders/loss.wgsl`.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel, UniformSlots};
use crate::kernels::{whole, ChunkGpu};

const WG: u32 = 256;

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct LossGpu {
    grad_scale: f32,
    groups_per_chunk: u32,
    _pad: [u32; 2],
}

pub struct Loss {
    kernel: Kernel,
    params: wgpu::Buffer,
    pub groups_per_chunk: u32,
}

pub struct LossBuffers<'a> {
    pub chunks: &'a UniformSlots<ChunkGpu>,
    pub color: &'a wgpu::Buffer,
    pub targets: &'a wgpu::Buffer,
    pub d_color: &'a wgpu::Buffer,
    /// `groups_per_chunk` slots per chunk of squared-error sums.
    pub partials: &'a wgpu::Buffer,
}

impl Loss {
    /// MSE over `total_rays` rays, in chunks of at most `max_chunk_rays`.
    pub fn new(ctx: &GpuContext, total_rays: u32, max_chunk_rays: u32) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "loss",
            &crate::shaders::source("loss"),
            &["mse"],
            &[Uniform, UniformDynamic, StorageRead, StorageRead, Storage, Storage],
            &[],
        )?;
        let groups_per_chunk = max_chunk_rays.div_ceil(WG);
        let params = ctx.uniform_init(
            "loss params",
            &LossGpu { grad_scale: 2.0 / (3.0 * total_rays as f32), groups_per_chunk, _pad: [0; 2] },
        );
        Ok(Loss { kernel, params, groups_per_chunk })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &LossBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(&self.params),
                b.chunks.binding(),
                whole(b.color),
                whole(b.targets),
                whole(b.d_color),
                whole(b.partials),
            ],
        )
    }

    /// Every slot of the chunk is written (zero past its rays), so the partial sums of a step
    /// always add up to its loss.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, chunk_offset: u32) {
        self.kernel.dispatch(pass, 0, bind, &[chunk_offset], self.groups_per_chunk);
    }
}
