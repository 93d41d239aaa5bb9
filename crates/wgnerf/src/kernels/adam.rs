//! Host side of `shaders/adam.wgsl`.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

/// Mirrors `struct Adam` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct AdamGpu {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub c1: f32,
    pub c2: f32,
    pub n: u32,
    pub _pad: u32,
}

impl AdamGpu {
    /// The update of step `t` (1-based) at learning rate `lr`.
    pub fn at(t: u32, lr: f64, beta1: f64, beta2: f64, eps: f64, n: u32) -> Self {
        AdamGpu {
            lr: lr as f32,
            beta1: beta1 as f32,
            beta2: beta2 as f32,
            eps: eps as f32,
            c1: (1.0 - beta1.powi(t as i32)) as f32,
            c2: (1.0 - beta2.powi(t as i32)) as f32,
            n,
            _pad: 0,
        }
    }
}

pub struct Adam {
    kernel: Kernel,
    pub uniform: wgpu::Buffer,
    n: u32,
}

impl Adam {
    pub fn new(ctx: &GpuContext, n: u32) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "adam",
            &crate::shaders::source("adam"),
            &["step"],
            &[Uniform, Storage, StorageRead, Storage, Storage],
            &[],
        )?;
        let uniform = ctx.uniform_init("adam params", &AdamGpu::at(1, 0.0, 0.9, 0.999, 1e-8, n));
        Ok(Adam { kernel, uniform, n })
    }

    /// Sets the hyperparameters the next recorded step uses (takes effect at the next submit).
    pub fn set(&self, ctx: &GpuContext, step: &AdamGpu) {
        ctx.queue.write_buffer(&self.uniform, 0, bytemuck::bytes_of(step));
    }

    pub fn bind(
        &self,
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        grad: &wgpu::Buffer,
        m: &wgpu::Buffer,
        v: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        self.kernel.bind(ctx, &[whole(&self.uniform), whole(params), whole(grad), whole(m), whole(v)])
    }

    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup) {
        self.kernel.dispatch(pass, 0, bind, &[], self.n.div_ceil(256));
    }
}
