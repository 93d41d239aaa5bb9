//! Host side of `shaders/poses.wgsl`: camera refinement. Each training image's pose
//! correction (`PER_IMAGE` floats in the parameter buffer) moves the step's rays
//! (`correct`), and the rays' samples give its gradient (`backward`, from the hash grid's
//! `positions`).

use crate::error::{Error, Result};
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

/// Invocations per workgroup, passed to the shader as `WG`: one per ray.
pub const WG: u32 = 64;
/// Floats of one image's correction: ω, a pad, τ, a pad (the shader's `PER_IMAGE`).
pub const PER_IMAGE: usize = 8;

/// Mirrors `struct Poses` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PosesGpu {
    pub lo: [f32; 3],
    pub size: f32,
    pub inv_size: f32,
    /// Image j's correction is `params[offset + PER_IMAGE j ..]`.
    pub offset: u32,
    pub n_images: u32,
    /// 1: space is contracted (the hash grid reads `contract_unit(p)`).
    pub contract: u32,
}

/// The buffers of the bind group.
pub struct PosesBuffers<'a> {
    /// A `Batch`: `n_rays` bounds both passes.
    pub batch: &'a wgpu::Buffer,
    pub params: &'a wgpu::Buffer,
    /// Two vec4 per ray, (o, |d|), (d, image): corrected in place.
    pub rays: &'a wgpu::Buffer,
    /// (first, count) per ray into `samples` and `d_points`.
    pub ranges: &'a wgpu::Buffer,
    /// Packed samples, (u, t) then (d̂, dt).
    pub samples: &'a wgpu::Buffer,
    /// dL/du per sample (vec4).
    pub d_points: &'a wgpu::Buffer,
    /// The parameter gradient, added to.
    pub grad: &'a wgpu::Buffer,
}

pub struct Poses {
    kernel: Kernel,
    io: wgpu::Buffer,
}

impl Poses {
    pub fn new(ctx: &GpuContext, io: &PosesGpu) -> Result<Self> {
        use Binding::*;
        if io.n_images == 0 || !(io.size.is_finite() && io.size > 0.0) {
            return Err(Error::config(format!(
                "camera refinement of {} images in a cube of side {}: needs an image and a positive side",
                io.n_images, io.size
            )));
        }
        let kernel = Kernel::new(
            ctx,
            "poses",
            &crate::shaders::source("poses"),
            &["correct", "backward"],
            &[Uniform, StorageRead, StorageRead, Storage, StorageRead, StorageRead, StorageRead, Storage],
            &[("WG", WG as f64)],
        )?;
        let io = ctx.uniform_init("poses io", io);
        Ok(Poses { kernel, io })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &PosesBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(&self.io),
                whole(b.batch),
                whole(b.params),
                whole(b.rays),
                whole(b.ranges),
                whole(b.samples),
                whole(b.d_points),
                whole(b.grad),
            ],
        )
    }

    /// Each of `n` rays (at most the batch's) moved by its image's correction.
    pub fn record_correct(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n: u32) {
        self.kernel.dispatch(pass, 0, bind, n.div_ceil(WG));
    }

    /// Each of `n` rays' share of its image's correction gradient, added to `grad`.
    pub fn record_backward(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n: u32) {
        self.kernel.dispatch(pass, 1, bind, n.div_ceil(WG));
    }
}
