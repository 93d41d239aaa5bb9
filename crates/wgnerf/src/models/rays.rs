//! A step's training rays, the part every model's learner shares: the training images and
//! cameras on the GPU, the ray generator over them (`camera_rays.wgsl`) and its uniforms per
//! step (which image, which pixels).

use crate::camera::Camera;
use crate::error::Result;
use crate::gpu::GpuContext;
use crate::kernels::camera_rays::{
    upload_images, CameraRays, CameraRaysBuffers, RayGenGpu, RaySource, SampleFrom,
};

/// The buffers the rays are drawn into.
pub struct RayBuffers<'a> {
    /// A `Batch`: `n_rays` (and `first_ray`, for the seed's chunks) bound the draw.
    pub batch: &'a wgpu::Buffer,
    /// Two vec4 per ray.
    pub rays: &'a wgpu::Buffer,
    /// The ray's target colour.
    pub targets: &'a wgpu::Buffer,
}

/// The ray generator over the training views, bound to a learner's buffers.
pub struct TrainingRays {
    kernel: CameraRays,
    bind: wgpu::BindGroup,
    gen: wgpu::Buffer,
    n_images: u32,
    sub: u32,
    /// Whether any training image has alpha: only then may training composite on a random
    /// background.
    pub images_have_alpha: bool,
    /// The cameras the bind group reads.
    _cameras: wgpu::Buffer,
}

impl TrainingRays {
    /// Uploads `images` (RGBA8, one per camera, all of one size) and binds the generator,
    /// `sub`² rays a pixel.
    pub fn new(
        ctx: &GpuContext,
        cameras: &[Camera],
        images: &[&[u8]],
        sub: u32,
        b: &RayBuffers<'_>,
    ) -> Result<Self> {
        let gpu_cams: Vec<_> = cameras.iter().map(|c| c.gpu()).collect();
        let cams = ctx.storage_init("cameras", &gpu_cams);
        let (w, h) = cameras.first().map_or((1, 1), |c| (c.width, c.height));
        let images_view = upload_images(ctx, w, h, images);
        let gen = ctx.uniform_init("ray gen", &RayGenGpu::default());
        let kernel = CameraRays::new(ctx, true)?;
        let bind = kernel.bind(
            ctx,
            &CameraRaysBuffers {
                gen: &gen,
                batch: b.batch,
                cameras: &cams,
                rays: b.rays,
                source: RaySource::Train { images: &images_view, targets: b.targets },
            },
        );
        Ok(TrainingRays {
            kernel,
            bind,
            gen,
            n_images: cameras.len() as u32,
            sub,
            images_have_alpha: images.iter().any(|i| crate::dataset::has_alpha(i)),
            _cameras: cams,
        })
    }

    /// Sets the draw of step `step` from run seed `seed` (it takes effect at the next submit).
    pub fn set_step(&self, ctx: &GpuContext, seed: u32, step: u32, from: SampleFrom) {
        let gen = RayGenGpu {
            seed,
            step,
            image: from.image(seed, step, self.n_images),
            key: crate::rng::step_key(seed, step),
            n_images: self.n_images,
            sub: self.sub,
            ..Default::default()
        };
        ctx.queue.write_buffer(&self.gen, 0, bytemuck::bytes_of(&gen));
    }

    /// Draws `n_rays` rays (the batch's count bounds them on the GPU).
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, n_rays: u32) {
        self.kernel.record(pass, &self.bind, n_rays);
    }
}
