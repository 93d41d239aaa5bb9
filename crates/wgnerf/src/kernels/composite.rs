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
    /// dL/d(rgb) per ray, read by the backward pass.
    pub d_color: &'a wgpu::Buffer,
    /// dL/d(sigma, rgb) per sample, written by the backward pass.
    pub d_field: &'a wgpu::Buffer,
}

impl Composite {
    /// The seed trainer's forward and backward passes.
    pub fn new(ctx: &GpuContext, samples_per_ray: u32, background: f32) -> Result<Self> {
        use Binding::*;
        let bindings = [
            Uniform,
            UniformDynamic,
            StorageRead,
            StorageRead,
            StorageRead,
            Storage,
            Storage,
            StorageRead,
            Storage,
        ];
        let kernel = Kernel::new(
            ctx,
            "composite",
            &crate::shaders::source("composite"),
            &["forward", "backward"],
            &bindings,
            &[],
        )?;
        let params =
            ctx.uniform_init("composite params", &CompositeGpu { samples_per_ray, background, _pad: [0; 2] });
        Ok(Composite { kernel, params })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &CompositeBuffers<'_>) -> wgpu::BindGroup {
        let res = [
            whole(&self.params),
            b.chunks.binding(),
            whole(b.field),
            whole(b.ts),
            whole(b.rays),
            whole(b.color),
            whole(b.depth),
            whole(b.d_color),
            whole(b.d_field),
        ];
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
