//! Host side of `shaders/sparsity.wgsl`: the sparsity prior's random points (in occupied cells
//! where the draws find one), appended to a step's kept samples, and the prior's gradient at
//! them.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::occupancy::TRIES;
use crate::kernels::volume::SIGMA_HAT_CLAMP;
use crate::kernels::whole;

/// Points per workgroup of `place` and `grad`.
pub const GROUP: u32 = 64;

/// Mirrors `struct Sparsity` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SparsityGpu {
    pub n_points: u32,
    pub capacity: u32,
    pub res: u32,
    pub n_cells: u32,
    pub seed: u32,
    pub step: u32,
    pub dt: f32,
    pub scale: f32,
    pub geo_stride: u32,
    pub sigma_col: u32,
    pub _pad: [u32; 2],
}

/// The buffers of one prior (caller-owned).
pub struct SparsityBuffers<'a> {
    /// The kept set's `Batch`: its `n_samples` grows by the points.
    pub kept_batch: &'a wgpu::Buffer,
    /// The occupancy bitfield the points are drawn from.
    pub bits: &'a wgpu::Buffer,
    /// `[first, count]` of the points among the samples (written by `reserve`).
    pub placed: &'a wgpu::Buffer,
    /// The kept samples, the field's rows over them and the gradients into the field.
    pub samples: &'a wgpu::Buffer,
    pub geo: &'a wgpu::Buffer,
    pub d_sigma: &'a wgpu::Buffer,
    pub d_rgb: &'a wgpu::Buffer,
}

pub struct Sparsity {
    kernel: Kernel,
    params: wgpu::Buffer,
}

impl Sparsity {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "sparsity",
            &crate::shaders::source("sparsity"),
            &["reserve", "place", "grad"],
            &[Uniform, Storage, StorageRead, Storage, Storage, StorageRead, Storage, Storage],
            &constants(),
        )?;
        let params = ctx.uniform_init("sparsity", &SparsityGpu::default());
        Ok(Sparsity { kernel, params })
    }

    /// The uniforms of the next dispatches.
    pub fn set(&self, ctx: &GpuContext, prm: &SparsityGpu) {
        ctx.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(prm));
    }

    pub fn bind(&self, ctx: &GpuContext, b: &SparsityBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(&self.params),
                whole(b.kept_batch),
                whole(b.bits),
                whole(b.placed),
                whole(b.samples),
                whole(b.geo),
                whole(b.d_sigma),
                whole(b.d_rgb),
            ],
        )
    }

    /// After the kept set is packed: room for up to `n_points` points behind it, and the
    /// points.
    pub fn record_place(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_points: u32) {
        self.kernel.dispatch(pass, 0, bind, 1);
        self.kernel.dispatch(pass, 1, bind, n_points.div_ceil(GROUP));
    }

    /// After the field's forward over them: the points' dL/dσ̂ and dL/d rgb.
    pub fn record_grad(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_points: u32) {
        self.kernel.dispatch(pass, 2, bind, n_points.div_ceil(GROUP));
    }
}

/// The override constants of `sparsity.wgsl`.
pub fn constants() -> Vec<(&'static str, f64)> {
    vec![
        ("TRIES", TRIES as f64),
        ("SALT_PRIOR", crate::rng::SALT_PRIOR as f64),
        ("SALT_PRIOR_OFFSET", crate::rng::SALT_PRIOR_OFFSET as f64),
        ("SIGMA_HAT_CLAMP", SIGMA_HAT_CLAMP as f64),
    ]
}
