//! Host side of `shaders/camera_rays.wgsl`: rays without sample depths for the GPU-sized
//! pipeline, drawn like the seed's (`rays.wgsl`) for training, by pixel for rendering.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

pub use crate::kernels::rays::ALL_IMAGES;

/// Mirrors `struct RayGen` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RayGenGpu {
    pub seed: u32,
    pub step: u32,
    /// The step's image, or `ALL_IMAGES`.
    pub image: u32,
    /// The step's pixel-permutation key.
    pub key: u32,
    pub n_images: u32,
    /// Rendering: the camera.
    pub camera: u32,
    /// Rendering: the first pixel, or the first entry of the pixel list.
    pub first: u32,
    /// Rendering: 1 when pixels come from the list.
    pub use_list: u32,
    /// Rays per pixel side (supersampling; 0 reads as 1): a pixel's `sub`² rays are
    /// consecutive.
    pub sub: u32,
    pub _p0: u32,
    pub _p1: u32,
    pub _p2: u32,
}

pub struct CameraRays {
    kernel: Kernel,
}

/// Buffers of a ray-generation dispatch.
pub struct CameraRaysBuffers<'a> {
    pub gen: &'a wgpu::Buffer,
    /// A `Batch`: `n_rays` rays are generated.
    pub batch: &'a wgpu::Buffer,
    pub cameras: &'a wgpu::Buffer,
    /// Two vec4 per ray: (origin, |d|), (d, 0).
    pub rays: &'a wgpu::Buffer,
    pub images: &'a wgpu::TextureView,
    /// Training: straight RGBA per pixel.
    pub targets: &'a wgpu::Buffer,
    /// Rendering: pixel indices, when `use_list`.
    pub pixels: &'a wgpu::Buffer,
}

impl CameraRays {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "camera_rays",
            &crate::shaders::source("camera_rays"),
            &["train", "render"],
            &[Uniform, StorageRead, StorageRead, Storage, TextureArray, Storage, StorageRead],
            &[],
        )?;
        Ok(CameraRays { kernel })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &CameraRaysBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(b.gen),
                whole(b.batch),
                whole(b.cameras),
                whole(b.rays),
                wgpu::BindingResource::TextureView(b.images),
                whole(b.targets),
                whole(b.pixels),
            ],
        )
    }

    /// Training rays and targets for the batch's first `n_rays` rays (at most `batch.n_rays`,
    /// whole pixels).
    pub fn record_train(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        self.kernel.dispatch(pass, 0, bind, &[], n_rays.div_ceil(64));
    }

    /// Rays through pixels of `RayGen::camera`.
    pub fn record_render(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        self.kernel.dispatch(pass, 1, bind, &[], n_rays.div_ceil(64));
    }
}
