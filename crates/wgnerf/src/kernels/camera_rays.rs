//! Host side of `shaders/camera_rays.wgsl`: every model's rays, without sample depths, drawn
//! per step for training and by pixel for rendering; and the upload of the training images.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

/// `image` value that draws a step's rays from all training images.
pub const ALL_IMAGES: u32 = u32::MAX;

/// Where a step's rays come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SampleFrom {
    /// All rays of a step from one random training image (the seed's choice).
    Single,
    /// Rays drawn from the pixels of every training image.
    All,
}

impl SampleFrom {
    /// The `image` a step's ray generation takes: a random one of `n_images` (`Single`), else
    /// `ALL_IMAGES`.
    pub fn image(self, seed: u32, step: u32, n_images: u32) -> u32 {
        match self {
            SampleFrom::Single => crate::rng::step_image(seed, step, n_images),
            SampleFrom::All => ALL_IMAGES,
        }
    }
}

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
        self.kernel.dispatch(pass, 0, bind, n_rays.div_ceil(64));
    }
}

/// How many bytes of images `upload_images` stages before it waits for them to be copied.
const UPLOAD_CHUNK: u64 = 64 << 20;

/// RGBA8 images, all of one size, as one texture array (8 bits per channel on the GPU).
pub fn upload_images(ctx: &GpuContext, width: u32, height: u32, images: &[&[u8]]) -> wgpu::TextureView {
    let mut layers = images.len().max(1) as u32;
    // wgpu's GL back end fixes a texture's target at creation and takes a square one of a
    // multiple of 6 layers for a cube map (its 2D-array view then reads zeros): one spare
    // layer keeps it an array.
    if ctx.adapter.backend == "Gl" && width == height && layers.is_multiple_of(6) {
        layers += 1;
    }
    let texture = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("training images"),
        size: wgpu::Extent3d { width, height, depth_or_array_layers: layers },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    let mut staged = 0u64;
    for (layer, data) in images.iter().enumerate() {
        // Each write is staged in host-visible memory until a submission consumes it: waiting
        // every UPLOAD_CHUNK keeps that at one chunk, not a second copy of every image.
        if staged >= UPLOAD_CHUNK {
            ctx.queue.submit([]);
            let _ = ctx.device.poll(wgpu::PollType::wait_indefinitely());
            staged = 0;
        }
        staged += data.len() as u64;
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
