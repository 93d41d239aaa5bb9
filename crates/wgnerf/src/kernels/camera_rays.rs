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

/// The training or the rendering entry point, each binding only what it uses.
pub struct CameraRays {
    kernel: Kernel,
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

impl CameraRays {
    /// `training`: rays and targets for drawn pixels (`RaySource::Train`); else rays through
    /// a camera's pixels (`RaySource::Render`).
    pub fn new(ctx: &GpuContext, training: bool) -> Result<Self> {
        use Binding::*;
        let (label, entry, tail) = if training {
            ("camera_rays train", "train", [TextureArray, Storage, Unused])
        } else {
            ("camera_rays render", "render", [Unused, Unused, StorageRead])
        };
        let bindings = [&[Uniform, StorageRead, StorageRead, Storage][..], &tail[..]].concat();
        let src = crate::shaders::source("camera_rays");
        Ok(CameraRays { kernel: Kernel::new(ctx, label, &src, &[entry], &bindings, &[])? })
    }

    /// `b.source` must be the kernel's kind.
    pub fn bind(&self, ctx: &GpuContext, b: &CameraRaysBuffers<'_>) -> wgpu::BindGroup {
        let mut res = vec![whole(b.gen), whole(b.batch), whole(b.cameras), whole(b.rays)];
        match b.source {
            RaySource::Train { images, targets } => {
                res.extend([wgpu::BindingResource::TextureView(images), whole(targets)])
            }
            RaySource::Render { pixels } => res.push(whole(pixels)),
        }
        self.kernel.bind(ctx, &res)
    }

    /// The batch's first `n_rays` rays (at most `batch.n_rays`, whole pixels): training rays
    /// with their targets, or rays through pixels of `RayGen::camera`.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        self.kernel.dispatch(pass, 0, bind, &[], n_rays.div_ceil(64));
    }
}
