//! Host side of `shaders/appearance.wgsl`: per-image appearance embeddings into the colour
//! MLP's input rows — the mean embedding for every sample (`fill`), each training ray's own
//! image's for its samples (`gather`), and the embeddings' gradient from the rows' (`scatter`).

use crate::error::{Error, Result};
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::dispatch_args::{Count, DispatchArgs};
use crate::kernels::whole;

/// Invocations per workgroup, passed to the shader as `WG`.
pub const WG: u32 = 64;
/// The widest embedding (mirrors the shader's `MAX_WIDTH`).
pub const MAX_WIDTH: u32 = 64;

/// Mirrors `struct Appearance` in the shader: image j's embedding is
/// `params[offset + j * width ..][..width]`; sample s's goes to
/// `geo[s * geo_stride + geo_col ..]`, its gradient is read from `d_geo[s * d_stride + d_col ..]`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct AppearanceGpu {
    pub width: u32,
    pub n_images: u32,
    pub offset: u32,
    pub geo_stride: u32,
    pub geo_col: u32,
    pub d_stride: u32,
    pub d_col: u32,
    pub _p0: u32,
}

/// What the training passes read and write besides the inference's.
pub struct AppearanceGrads<'a> {
    /// Two vec4 per ray, the ray's image index in the second's w.
    pub rays: &'a wgpu::Buffer,
    /// (first, count) per ray into the samples.
    pub ranges: &'a wgpu::Buffer,
    /// dL/d colour-MLP input rows.
    pub d_geo: &'a wgpu::Buffer,
    /// The parameter gradient, added to.
    pub grad: &'a wgpu::Buffer,
}

pub struct AppearanceBuffers<'a> {
    /// A `Batch`: `n_samples` bounds `fill`, `n_rays` `gather` and `scatter`.
    pub batch: &'a wgpu::Buffer,
    pub params: &'a wgpu::Buffer,
    pub geo: &'a wgpu::Buffer,
    /// Given exactly when the kernel is the training one.
    pub grads: Option<AppearanceGrads<'a>>,
}

pub struct Appearance {
    kernel: Kernel,
    io: wgpu::Buffer,
}

impl Appearance {
    /// `training` adds `gather` and `scatter` (and their buffers to the bind group).
    pub fn new(ctx: &GpuContext, io: &AppearanceGpu, training: bool) -> Result<Self> {
        use Binding::*;
        if !(1..=MAX_WIDTH).contains(&io.width) || io.n_images == 0 {
            return Err(Error::config(format!(
                "appearance embeddings of {} floats for {} images: need 1 to {MAX_WIDTH} floats and an image",
                io.width, io.n_images
            )));
        }
        let kernel = Kernel::new(
            ctx,
            "appearance",
            &crate::shaders::source("appearance"),
            if training { &["fill", "gather", "scatter"] } else { &["fill"] },
            &[
                &[Uniform, StorageRead, StorageRead, Storage][..],
                &if training {
                    [StorageRead, StorageRead, StorageRead, Storage]
                } else {
                    [Unused, Unused, Unused, Unused]
                },
            ]
            .concat(),
            &[("WG", WG as f64)],
        )?;
        let io = ctx.uniform_init("appearance io", io);
        Ok(Appearance { kernel, io })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &AppearanceBuffers<'_>) -> wgpu::BindGroup {
        let mut res = vec![whole(&self.io), whole(b.batch), whole(b.params), whole(b.geo)];
        if let Some(g) = &b.grads {
            res.extend([whole(g.rays), whole(g.ranges), whole(g.d_geo), whole(g.grad)]);
        }
        self.kernel.bind(ctx, &res)
    }

    /// The mean embedding into the rows of `n` samples (at most the batch's `n_samples`).
    pub fn record_fill(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n: u32) {
        self.kernel.dispatch(pass, 0, bind, n.div_ceil(WG));
    }

    /// The same over the batch's samples, sized by `args`.
    pub fn record_fill_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        args: &DispatchArgs,
    ) {
        let offset = DispatchArgs::offset(Count::Samples, WG);
        self.kernel.dispatch_indirect(pass, 0, bind, &args.args, offset);
    }

    /// Each of `n` rays' image's embedding into its samples' rows (training kernel only).
    pub fn record_gather(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n: u32) {
        self.kernel.dispatch(pass, 1, bind, n.div_ceil(WG));
    }

    /// Each of `n` rays' summed row gradient added to its image's embedding gradient.
    pub fn record_scatter(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n: u32) {
        self.kernel.dispatch(pass, 2, bind, n.div_ceil(WG));
    }
}
