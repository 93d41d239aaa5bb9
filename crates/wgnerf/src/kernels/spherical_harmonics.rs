//! Host side of `shaders/spherical_harmonics.wgsl`: the degree-4 real spherical harmonics of
//! each sample's direction (tiny-cuda-nn's basis), 16 values.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::dispatch_args::{Count, DispatchArgs};
use crate::kernels::whole;

/// Values per direction: the degree-4 basis.
pub const N_OUTPUTS: u32 = 16;
/// Samples per workgroup, passed to the shader as `WG`.
pub const WG: u32 = 64;

/// Mirrors `struct Sh` in the shader: direction i at `dirs[in_first + i * in_stride].xyz`
/// (vec4s), its harmonics at `out[i * out_stride + out_col ..][..16]` (f32s).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ShIo {
    pub in_stride: u32,
    pub in_first: u32,
    pub out_stride: u32,
    pub out_col: u32,
}

pub struct SphericalHarmonics {
    kernel: Kernel,
    io: wgpu::Buffer,
}

impl SphericalHarmonics {
    pub fn new(ctx: &GpuContext, io: &ShIo) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "spherical_harmonics",
            &crate::shaders::source("spherical_harmonics"),
            &["encode"],
            &[Uniform, StorageRead, StorageRead, Storage],
            &[("WG", WG as f64)],
        )?;
        let io = ctx.uniform_init("spherical harmonics io", io);
        Ok(SphericalHarmonics { kernel, io })
    }

    /// `batch` is a `Batch` (`kernels::BatchGpu`): its `n_samples` bounds every dispatch.
    pub fn bind(
        &self,
        ctx: &GpuContext,
        batch: &wgpu::Buffer,
        dirs: &wgpu::Buffer,
        out: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        self.kernel.bind(ctx, &[whole(&self.io), whole(batch), whole(dirs), whole(out)])
    }

    /// Over `n` samples (at most the batch's `n_samples` are written).
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n: u32) {
        self.kernel.dispatch(pass, 0, bind, n.div_ceil(WG));
    }

    pub fn record_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        args: &DispatchArgs,
    ) {
        let offset = DispatchArgs::offset(Count::Samples, WG);
        self.kernel.dispatch_indirect(pass, 0, bind, &args.args, offset);
    }
}
