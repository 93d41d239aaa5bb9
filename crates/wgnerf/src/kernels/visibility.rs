//! Host side of `shaders/visibility.wgsl`: the marched samples a ray's volume rendering visits
//! before it terminates, over a training step's two rounds of marching, packed anew for the
//! field's training passes; between the rounds, the rays already opaque are ended.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

/// Rays per workgroup (as `march.wgsl`'s, whose scan runs between the two passes).
pub const GROUP: u32 = 64;

/// Mirrors `struct Visibility` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct VisibilityGpu {
    pub min_transmittance: f32,
    pub geo_stride: u32,
    pub sigma_col: u32,
    pub min_tau: f32,
}

/// The optical thickness of a sample of alpha `min_alpha`: -ln(1 - min_alpha).
pub fn min_tau(min_alpha: f32) -> f32 {
    -(-min_alpha).ln_1p()
}

/// The buffers of one visibility pass (caller-owned).
pub struct VisibilityBuffers<'a> {
    /// The march's `Batch` (reads `n_rays`).
    pub batch: &'a wgpu::Buffer,
    /// The first round's `(first, count)` per ray and its packed samples.
    pub marched: &'a wgpu::Buffer,
    pub samples: &'a wgpu::Buffer,
    /// The density MLP's rows over the first round's samples (σ̂ at the configured column).
    pub geo: &'a wgpu::Buffer,
    /// The march's `resume` entries: `end_opaque` sets the opaque rays' done.
    pub resume: &'a wgpu::Buffer,
    /// The second round's ranges, samples and rows, likewise.
    pub rest: &'a wgpu::Buffer,
    pub rest_samples: &'a wgpu::Buffer,
    pub rest_geo: &'a wgpu::Buffer,
    /// The kept set's `Batch` (`n_rays` copied here; the scan writes `n_samples`), ranges and
    /// samples.
    pub kept_batch: &'a wgpu::Buffer,
    pub kept: &'a wgpu::Buffer,
    pub kept_samples: &'a wgpu::Buffer,
}

pub struct Visibility {
    kernel: Kernel,
    params: wgpu::Buffer,
}

impl Visibility {
    /// σ̂ at column `sigma_col` of `geo` rows of `geo_stride` floats; rays stop before the
    /// first sample that finds the transmittance below `min_transmittance`; no sample is
    /// skipped until [`Self::set_min_alpha`].
    pub fn new(ctx: &GpuContext, min_transmittance: f32, geo_stride: u32, sigma_col: u32) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "visibility",
            &crate::shaders::source("visibility"),
            &["end_opaque", "count", "copy"],
            &[
                Uniform,
                StorageRead,
                StorageRead,
                StorageRead,
                StorageRead,
                Storage,
                Storage,
                Storage,
                Storage,
                StorageRead,
                StorageRead,
                StorageRead,
            ],
            &[],
        )?;
        let prm = VisibilityGpu { min_transmittance, geo_stride, sigma_col, min_tau: 0.0 };
        let params = ctx.uniform_init("visibility", &prm);
        Ok(Visibility { kernel, params })
    }

    /// Samples whose alpha (1 - exp(-sigma dt)) is below `min_alpha` in [0, 1) are empty
    /// space from the next pass recorded on: neither kept nor part of any transmittance.
    pub fn set_min_alpha(&self, ctx: &GpuContext, min_alpha: f32) {
        let at = std::mem::offset_of!(VisibilityGpu, min_tau) as u64;
        ctx.queue.write_buffer(&self.params, at, bytemuck::bytes_of(&min_tau(min_alpha)));
    }

    pub fn bind(&self, ctx: &GpuContext, b: &VisibilityBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(&self.params),
                whole(b.batch),
                whole(b.marched),
                whole(b.samples),
                whole(b.geo),
                whole(b.kept_batch),
                whole(b.kept),
                whole(b.kept_samples),
                whole(b.resume),
                whole(b.rest),
                whole(b.rest_samples),
                whole(b.rest_geo),
            ],
        )
    }

    /// Between the rounds: the rays the first left opaque are done, for the second march.
    pub fn record_end_opaque(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        self.kernel.dispatch(pass, 0, bind, n_rays.div_ceil(GROUP).max(1));
    }

    /// The kept count of each of `n_rays` rays (at least the batch's) over both rounds.
    pub fn record_count(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        self.kernel.dispatch(pass, 1, bind, n_rays.div_ceil(GROUP).max(1));
    }

    /// The kept samples into their new ranges (after the scan over the counts).
    pub fn record_copy(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        self.kernel.dispatch(pass, 2, bind, n_rays.div_ceil(GROUP).max(1));
    }
}
