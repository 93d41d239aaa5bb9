//! Host side of `shaders/matmul.wgsl`, the yardstick kernel of the benchmarks.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

const TILE: u32 = 32;

/// Y[n][m] = X[n][k] W[k][m] for one shape (compiled in).
pub struct Matmul {
    kernel: Kernel,
    groups: u32,
}

impl Matmul {
    /// `k` at most 256.
    pub fn new(ctx: &GpuContext, n: u32, k: u32, m: u32) -> Result<Self> {
        use Binding::*;
        if k > 256 {
            return Err(crate::Error::config(format!("the yardstick matmul takes k <= 256, not {k}")));
        }
        let wg = m.clamp(8, 128).next_multiple_of(8);
        let kernel = Kernel::new(
            ctx,
            "matmul",
            &crate::shaders::source("matmul"),
            &["matmul"],
            &[StorageRead, StorageRead, Storage],
            &[("WG", wg as f64), ("N", n as f64), ("K", k as f64), ("M", m as f64)],
        )?;
        Ok(Matmul { kernel, groups: m.div_ceil(wg) * n.div_ceil(TILE) })
    }

    pub fn bind(
        &self,
        ctx: &GpuContext,
        x: &wgpu::Buffer,
        w: &wgpu::Buffer,
        y: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        self.kernel.bind(ctx, &[whole(x), whole(w), whole(y)])
    }

    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup) {
        self.kernel.dispatch(pass, 0, bind, self.groups);
    }
}
