//! Host side of `shaders/mlp_forward.wgsl`.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel, Requirements, UniformSlots};
use crate::kernels::{whole, ChunkGpu};
use crate::network::{NetLayout, TILE};

/// The specialisation constants and the limits shared by the fused MLP kernels.
pub(crate) fn fused_constants(ctx: &GpuContext, net: &NetLayout) -> Result<Vec<(&'static str, f64)>> {
    let c = &net.config;
    Requirements {
        storage_binding: 0,
        workgroup_storage: c.workgroup_bytes(),
        invocations: c.hidden,
        storage_buffers: 0,
    }
    .check(&ctx.adapter, &ctx.limits)?;
    Ok(vec![("HIDDEN", c.hidden as f64), ("TILE_ROWS", c.tile_rows() as f64)])
}

/// The network's layer table as a uniform buffer (shared by the MLP kernels).
pub fn net_uniform(ctx: &GpuContext, net: &NetLayout) -> wgpu::Buffer {
    ctx.uniform_init("net layout", &net.gpu())
}

pub struct MlpForward {
    kernel: Kernel,
}

/// Buffers of one forward dispatch.
pub struct ForwardBuffers<'a> {
    pub net: &'a wgpu::Buffer,
    pub chunks: &'a UniformSlots<ChunkGpu>,
    pub params: &'a wgpu::Buffer,
    pub enc: &'a wgpu::Buffer,
    /// Every layer's output (`acts_stride` floats per sample), for the backward pass.
    pub acts: &'a wgpu::Buffer,
    /// (sigma, r, g, b) per sample.
    pub out: &'a wgpu::Buffer,
}

impl MlpForward {
    /// The seed trainer's forward, keeping every layer's output in `acts` for the backward.
    pub fn new(ctx: &GpuContext, net: &NetLayout) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "mlp_forward",
            &crate::shaders::source("mlp_forward"),
            &["forward"],
            &[Uniform, UniformDynamic, StorageRead, StorageRead, Storage, Storage],
            &fused_constants(ctx, net)?,
        )?;
        Ok(MlpForward { kernel })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &ForwardBuffers<'_>) -> wgpu::BindGroup {
        let res =
            [whole(b.net), b.chunks.binding(), whole(b.params), whole(b.enc), whole(b.acts), whole(b.out)];
        self.kernel.bind(ctx, &res)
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
