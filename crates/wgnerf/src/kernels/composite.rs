//! Host side of `shaders/composite.wgsl`.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel, UniformSlots};
use crate::kernels::{whole, ChunkGpu};

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct CompositeGpu {
    samples_per_ray: u32,
    background: f32,
    _pad: [u32; 2],
}

pub struct Composite {
    kernel: Kernel,
    params: wgpu::Buffer,
}

/// Buffers of the compositing passes.
pub struct CompositeBuffers<'a> {
    pub chunks: &'a UniformSlots<ChunkGpu>,
    /// (sigma, r, g, b) per sample.
    pub field: &'a wgpu::Buffer,
    pub ts: &'a wgpu::Buffer,
    pub rays: &'a wgpu::Buffer,
    /// (r, g, b, opacity) per ray.
    pub color: &'a wgpu::Buffer,
    pub depth: &'a wgpu::Buffer,
    /// Training only: `d_color` (read) and `d_field` (written) of the backward pass.
    pub grads: Option<(&'a wgpu::Buffer, &'a wgpu::Buffer)>,
}

impl Composite {
    /// `training` adds the backward pass (and its two buffers to the bind group).
    pub fn new(ctx: &GpuContext, samples_per_ray: u32, background: f32, training: bool) -> Result<Self> {
        use Binding::*;
        let (entries, grads): (&[&str], _) = if training {
            (&["forward", "backward"], [StorageRead, Storage])
        } else {
            (&["forward"], [Unused, Unused])
        };
        let bindings = [Uniform, UniformDynamic, StorageRead, StorageRead, StorageRead, Storage, Storage];
        let kernel = Kernel::new(
            ctx,
            "composite",
            &crate::shaders::source("composite"),
            entries,
            &[&bindings[..], &grads[..]].concat(),
            &[],
        )?;
        let params =
            ctx.uniform_init("composite params", &CompositeGpu { samples_per_ray, background, _pad: [0; 2] });
        Ok(Composite { kernel, params })
    }

    /// `b.grads` must be given exactly when the kernel is the training one.
    pub fn bind(&self, ctx: &GpuContext, b: &CompositeBuffers<'_>) -> wgpu::BindGroup {
        let mut res = vec![
            whole(&self.params),
            b.chunks.binding(),
            whole(b.field),
            whole(b.ts),
            whole(b.rays),
            whole(b.color),
            whole(b.depth),
        ];
        if let Some((d_color, d_field)) = b.grads {
            res.extend([whole(d_color), whole(d_field)]);
        }
        self.kernel.bind(ctx, &res)
    }

    pub fn forward(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        chunk_offset: u32,
        n_rays: u32,
    ) {
        self.kernel.dispatch(pass, 0, bind, &[chunk_offset], n_rays.div_ceil(64));
    }

    pub fn backward(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        chunk_offset: u32,
        n_rays: u32,
    ) {
        self.kernel.dispatch(pass, 1, bind, &[chunk_offset], n_rays.div_ceil(64));
    }
}
