//! Host side of `shaders/rays.wgsl`.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel, UniformSlots};
use crate::kernels::{whole, ChunkGpu};

/// `image` value that draws a step's rays from all training images.
pub const ALL_IMAGES: u32 = u32::MAX;

/// Mirrors `struct Sampling` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SamplingGpu {
    pub near: f32,
    pub far: f32,
    pub n_samples: u32,
    pub seed: u32,
    pub step: u32,
    pub image: u32,
    pub key: u32,
    pub n_images: u32,
}

/// The seed's training rays: a step's pixels, jittered depths and targets.
pub struct Rays {
    kernel: Kernel,
}

/// Buffers a ray-generation dispatch reads and writes.
pub struct RaysBuffers<'a> {
    pub sampling: &'a wgpu::Buffer,
    pub chunks: &'a UniformSlots<ChunkGpu>,
    pub cameras: &'a wgpu::Buffer,
    /// Two vec4 per ray: (origin, |d|), (d, 0).
    pub rays: &'a wgpu::Buffer,
    /// One depth per sample.
    pub ts: &'a wgpu::Buffer,
    /// The training images.
    pub images: &'a wgpu::TextureView,
    /// One target vec4 per ray, written from the images.
    pub targets: &'a wgpu::Buffer,
}

impl Rays {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let bindings = [Uniform, UniformDynamic, StorageRead, Storage, Storage, TextureArray, Storage];
        let src = crate::shaders::source("rays");
        Ok(Rays { kernel: Kernel::new(ctx, "rays", &src, &["train_rays"], &bindings, &[])? })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &RaysBuffers<'_>) -> wgpu::BindGroup {
        let res = [
            whole(b.sampling),
            b.chunks.binding(),
            whole(b.cameras),
            whole(b.rays),
            whole(b.ts),
            wgpu::BindingResource::TextureView(b.images),
            whole(b.targets),
        ];
        self.kernel.bind(ctx, &res)
    }

    /// The training rays of the chunk at `chunk_offset`, with their targets.
    pub fn record(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        chunk_offset: u32,
        n_rays: u32,
    ) {
        self.kernel.dispatch(pass, 0, bind, &[chunk_offset], n_rays.div_ceil(64));
    }
}

/// RGBA8 images, all of one size, as one texture array (8 bits per channel on the GPU).
pub fn upload_images(ctx: &GpuContext, width: u32, height: u32, images: &[&[u8]]) -> wgpu::TextureView {
    let texture = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("training images"),
        size: wgpu::Extent3d { width, height, depth_or_array_layers: images.len().max(1) as u32 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    for (layer, data) in images.iter().enumerate() {
        ctx.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: 0,
                origin: wgpu::Origin3d { x: 0, y: 0, z: layer as u32 },
                aspect: wgpu::TextureAspect::All,
            },
            data,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(width * 4),
                rows_per_image: Some(height),
            },
            wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
        );
    }
    texture.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::D2Array),
        ..Default::default()
    })
}
