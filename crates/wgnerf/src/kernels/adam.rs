//! Host side of `shaders/adam.wgsl`: Adam over parameter groups.

use crate::error::{Error, Result};
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

/// Adam's settings as every model has them: the learning rate `lr`, falling by `lr_decay`
/// every `lr_decay_steps`, and Adam's betas and eps.
#[derive(Clone, Copy, Debug)]
pub struct AdamSettings {
    pub lr: f64,
    pub lr_decay: f64,
    pub lr_decay_steps: u32,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

/// The largest learning rate taken: Adam moves a parameter by about lr a step, and the
/// kernel holds it in f32 (where 1e39 is infinite).
pub const MAX_LR: f64 = 10.0;

impl AdamSettings {
    /// A positive learning rate (at most `MAX_LR`) and decay, a decay period of at least a
    /// step, betas in [0, 1) and a positive, finite eps.
    pub fn validate(&self) -> Result<()> {
        if !(self.lr.is_finite() && self.lr > 0.0 && self.lr <= MAX_LR) {
            return Err(Error::setting("lr", format!("{} must be positive and at most {MAX_LR}", self.lr)));
        }
        if !(self.lr_decay.is_finite() && self.lr_decay > 0.0) {
            return Err(Error::setting("lr_decay", format!("{} must be positive", self.lr_decay)));
        }
        if self.lr_decay_steps == 0 {
            return Err(Error::setting("lr_decay_steps", "must be at least 1"));
        }
        check_adam(self.beta1, self.beta2, self.eps)
    }
}

/// Adam's betas in [0, 1) and a positive, finite eps.
fn check_adam(beta1: f64, beta2: f64, eps: f64) -> Result<()> {
    if !((0.0..1.0).contains(&beta1) && (0.0..1.0).contains(&beta2)) {
        return Err(Error::config(format!("Adam's betas {beta1}, {beta2} must lie in [0, 1)")));
    }
    if !(eps.is_finite() && eps > 0.0) {
        return Err(Error::config(format!("Adam's eps {eps} must be positive")));
    }
    Ok(())
}

/// Most groups one Adam step holds (`MAX_GROUPS` in the shader, passed nowhere else: a test
/// checks the mirror's size against the shader's struct).
pub const MAX_GROUPS: usize = 4;

/// One parameter group of an update: parameters `[start, end)`, their decayed learning rate,
/// eps and L2 weight decay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamGroup {
    pub start: u32,
    pub end: u32,
    pub lr: f64,
    pub eps: f64,
    pub weight_decay: f64,
    /// Leave parameters whose gradient is exactly zero (and their moments) untouched.
    pub skip_zero_grad: bool,
    /// Zero the gradient after reading it (for gradients accumulated by scatter-adds).
    pub zero_grad: bool,
}

/// Mirrors `struct Group` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GroupGpu {
    pub start: u32,
    pub end: u32,
    pub lr: f32,
    pub eps: f32,
    pub weight_decay: f32,
    pub flags: u32,
    pub _pad: [u32; 2],
}

/// Mirrors `struct Adam` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct AdamGpu {
    pub beta1: f32,
    pub beta2: f32,
    pub c1: f32,
    pub c2: f32,
    pub n_groups: u32,
    pub n: u32,
    pub _pad: [u32; 2],
    pub groups: [GroupGpu; MAX_GROUPS],
}

impl AdamGpu {
    /// The update of step `t` (1-based) over `groups`.
    pub fn at(t: u32, beta1: f64, beta2: f64, groups: &[AdamGroup]) -> Self {
        assert!(groups.len() <= MAX_GROUPS, "at most {MAX_GROUPS} parameter groups");
        let mut g = [GroupGpu::default(); MAX_GROUPS];
        for (dst, src) in g.iter_mut().zip(groups) {
            *dst = GroupGpu {
                start: src.start,
                end: src.end,
                lr: src.lr as f32,
                eps: src.eps as f32,
                weight_decay: src.weight_decay as f32,
                flags: src.skip_zero_grad as u32 | (src.zero_grad as u32) << 1,
                _pad: [0; 2],
            };
        }
        AdamGpu {
            beta1: beta1 as f32,
            beta2: beta2 as f32,
            c1: (1.0 - beta1.powi(t as i32)) as f32,
            c2: (1.0 - beta2.powi(t as i32)) as f32,
            n_groups: groups.len() as u32,
            n: groups.iter().map(|g| g.end).max().unwrap_or(0),
            _pad: [0; 2],
            groups: g,
        }
    }
}

/// Values a buffer bound to Adam holds for `n` parameters: the kernel reads four at a time.
pub fn padded_len(n: usize) -> usize {
    n.next_multiple_of(4)
}

/// `values` with zeros appended up to [`padded_len`].
pub fn padded(values: &[f32]) -> Vec<f32> {
    let mut out = values.to_vec();
    out.resize(padded_len(values.len()), 0.0);
    out
}

pub struct Adam {
    kernel: Kernel,
    pub uniform: wgpu::Buffer,
    n: u32,
}

impl Adam {
    /// For parameter vectors of `n` values.
    pub fn new(ctx: &GpuContext, n: u32) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "adam",
            &crate::shaders::source("adam"),
            &["step"],
            &[Uniform, Storage, Storage, Storage, Storage],
            &[],
        )?;
        let uniform = ctx.uniform_init("adam params", &AdamGpu::at(1, 0.9, 0.999, &[]));
        Ok(Adam { kernel, uniform, n })
    }

    /// Sets the hyperparameters the next recorded step uses (takes effect at the next submit).
    pub fn set(&self, ctx: &GpuContext, step: &AdamGpu) -> Result<()> {
        if step.n > self.n {
            return Err(Error::config(format!(
                "Adam groups reach {}, the parameters are {}",
                step.n, self.n
            )));
        }
        ctx.queue.write_buffer(&self.uniform, 0, bytemuck::bytes_of(step));
        Ok(())
    }

    /// Binds the four buffers, each of at least [`padded_len`] values.
    pub fn bind(
        &self,
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        grad: &wgpu::Buffer,
        m: &wgpu::Buffer,
        v: &wgpu::Buffer,
    ) -> Result<wgpu::BindGroup> {
        let need = padded_len(self.n as usize) as u64 * 4;
        for (what, b) in
            [("parameters", params), ("gradient", grad), ("first moments", m), ("second moments", v)]
        {
            if b.size() < need {
                return Err(Error::config(format!(
                    "Adam's {what} buffer holds {} bytes, {need} are needed",
                    b.size()
                )));
            }
        }
        Ok(self.kernel.bind(ctx, &[whole(&self.uniform), whole(params), whole(grad), whole(m), whole(v)]))
    }

    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup) {
        self.kernel.dispatch(pass, 0, bind, self.n.div_ceil(4 * 256));
    }
}
