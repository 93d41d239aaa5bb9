//! Host side of `shaders/matmul.wgsl`, the yardstick kernel of the benchmarks.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

const TILE: u32 = 32;

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct DimsGpu {
    n: u32,
    k: u32,
    m: u32,
    col_blocks: u32,
}

/// Y[n][m] = X[n][k] W[k][m] for fixed dimensions.
pub struct Matmul {
    kernel: Kernel,
    dims: wgpu::Buffer,
    groups: u32,
}

impl Matmul {
    pub fn new(ctx: &GpuContext, n: u32, k: u32, m: u32) -> Result<Self> {
        use Binding::*;
        let wg = m.clamp(8, 128).next_multiple_of(8);
        let kernel = Kernel::new(
            ctx,
            "matmul",
            &crate::shaders::source("matmul"),
            &["matmul"],
            &[Uniform, StorageRead, StorageRead, Storage],
            &[("WG", wg as f64)],
        )?;
        let col_blocks = m.div_ceil(wg);
        let dims = ctx.uniform_init("matmul dims", &DimsGpu { n, k, m, col_blocks });
        Ok(Matmul { kernel, dims, groups: col_blocks * n.div_ceil(TILE) })
    }

    pub fn bind(
        &self,
        ctx: &GpuContext,
        x: &wgpu::Buffer,
        w: &wgpu::Buffer,
        y: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        self.kernel.bind(ctx, &[whole(&self.dims), whole(x), whole(w), whole(y)])
    }

    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup) {
        self.kernel.dispatch(pass, 0, bind, &[], self.groups);
    }
}
