//! Host side of `shaders/mlp_backward.wgsl`.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel, UniformSlots};
use crate::kernels::mlp_forward::fused_constants;
use crate::kernels::{whole, ChunkGpu};
use crate::network::{NetLayout, TILE};

pub struct MlpBackward {
    kernel: Kernel,
}

/// Buffers of one backward dispatch.
pub struct BackwardBuffers<'a> {
    pub net: &'a wgpu::Buffer,
    pub chunks: &'a UniformSlots<ChunkGpu>,
    pub params: &'a wgpu::Buffer,
    pub acts: &'a wgpu::Buffer,
    pub out: &'a wgpu::Buffer,
    /// dL/d(sigma, r, g, b) per sample.
    pub d_out: &'a wgpu::Buffer,
    /// Pre-activation gradients (`dz_stride` floats per sample).
    pub dz: &'a wgpu::Buffer,
}

impl MlpBackward {
    pub fn new(ctx: &GpuContext, net: &NetLayout) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "mlp_backward",
            &crate::shaders::source("mlp_backward"),
            &["backward"],
            &[Uniform, UniformDynamic, StorageRead, StorageRead, StorageRead, StorageRead, Storage],
            &fused_constants(ctx, net)?,
        )?;
        Ok(MlpBackward { kernel })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &BackwardBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(b.net),
                b.chunks.binding(),
                whole(b.params),
                whole(b.acts),
                whole(b.out),
                whole(b.d_out),
                whole(b.dz),
            ],
        )
    }

    pub fn record(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        chunk_offset: u32,
        n_samples: u32,
    ) {
        self.kernel.dispatch(pass, 0, bind, &[chunk_offset], n_samples.div_ceil(TILE));
    }
}
