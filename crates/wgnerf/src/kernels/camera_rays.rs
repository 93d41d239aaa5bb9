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

/// Two kernels of the one file, so that neither binds what only the other uses.
pub struct CameraRays {
    train: Kernel,
    render: Kernel,
}

/// What the rays are drawn for.
pub enum RaySource<'a> {
    /// Training: pixels drawn per step, their straight RGBA from `images` into `targets`.
    Train { images: &'a wgpu::TextureView, targets: &'a wgpu::Buffer },
    /// Rendering: pixels of `RayGen::camera`, from `pixels` when `use_list`.
    Render { pixels: &'a wgpu::Buffer },
}

/// Buffers of a ray-generation dispatch.
pub struct CameraRaysBuffers<'a> {
    pub gen: &'a wgpu::Buffer,
    /// A `Batch`: `n_rays` rays are generated.
    pub batch: &'a wgpu::Buffer,
    pub cameras: &'a wgpu::Buffer,
    /// Two vec4 per ray: (origin, |d|), (d, 0).
    pub rays: &'a wgpu::Buffer,
    pub source: RaySource<'a>,
}

/// A bind group and the kernel it is for.
pub struct CameraRaysBind {
    group: wgpu::BindGroup,
    train: bool,
}

impl CameraRays {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let src = crate::shaders::source("camera_rays");
        let kernel = |label, entry, tail: [Binding; 3]| {
            let b = [Uniform, StorageRead, StorageRead, Storage];
            Kernel::new(ctx, label, &src, &[entry], &[&b[..], &tail[..]].concat(), &[])
        };
        Ok(CameraRays {
            train: kernel("camera_rays train", "train", [TextureArray, Storage, Unused])?,
            render: kernel("camera_rays render", "render", [Unused, Unused, StorageRead])?,
        })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &CameraRaysBuffers<'_>) -> CameraRaysBind {
        let common = [whole(b.gen), whole(b.batch), whole(b.cameras), whole(b.rays)];
        let (kernel, tail, train) = match b.source {
            RaySource::Train { images, targets } => {
                (&self.train, vec![wgpu::BindingResource::TextureView(images), whole(targets)], true)
            }
            RaySource::Render { pixels } => (&self.render, vec![whole(pixels)], false),
        };
        CameraRaysBind { group: kernel.bind(ctx, &[&common[..], &tail[..]].concat()), train }
    }

    /// The batch's first `n_rays` rays (at most `batch.n_rays`, whole pixels): training rays
    /// with their targets, or rays through pixels of `RayGen::camera`, as the bind's source.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &CameraRaysBind, n_rays: u32) {
        let kernel = if bind.train { &self.train } else { &self.render };
        kernel.dispatch(pass, 0, &bind.group, &[], n_rays.div_ceil(64));
    }
}
