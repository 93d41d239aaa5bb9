//! Host side of `shaders/frequency_encoding.wgsl`: the seed field's positional encodings of
//! packed samples, the position into its own rows and the direction into columns of the rows
//! that the colour MLP reads.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::dispatch_args::{Count, DispatchArgs};
use crate::kernels::whole;

/// Samples per workgroup.
const GROUP: u32 = 64;

/// Mirrors `struct FrequencyEncoding` in the shader: where the two encodings go.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct FrequencyEncodingGpu {
    pub pos_freqs: u32,
    pub dir_freqs: u32,
    /// Floats per row of the position encoding (zeros past it).
    pub pos_stride: u32,
    /// Floats per row of the direction's rows.
    pub dir_stride: u32,
    /// Column of the direction encoding in its row.
    pub dir_col: u32,
    /// Column where the zeros after the direction encoding end.
    pub dir_end: u32,
    pub _pad: [u32; 2],
}

/// The buffers of one encoding pass (caller-owned).
pub struct FrequencyEncodingBuffers<'a> {
    /// A `Batch`: its `n_samples` samples are encoded.
    pub batch: &'a wgpu::Buffer,
    /// Two vec4 per packed sample: (x, t), (u, dt).
    pub samples: &'a wgpu::Buffer,
    pub pos: &'a wgpu::Buffer,
    pub dir: &'a wgpu::Buffer,
}

pub struct FrequencyEncoding {
    kernel: Kernel,
    params: wgpu::Buffer,
}

impl FrequencyEncoding {
    pub fn new(ctx: &GpuContext, params: &FrequencyEncodingGpu) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "frequency_encoding",
            &crate::shaders::source("frequency_encoding"),
            &["encode"],
            &[Uniform, StorageRead, StorageRead, Storage, Storage],
            &[],
        )?;
        let params = ctx.uniform_init("frequency encoding", params);
        Ok(FrequencyEncoding { kernel, params })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &FrequencyEncodingBuffers<'_>) -> wgpu::BindGroup {
        self.kernel
            .bind(ctx, &[whole(&self.params), whole(b.batch), whole(b.samples), whole(b.pos), whole(b.dir)])
    }

    /// Over `n` samples (at most the batch's `n_samples` are written).
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n: u32) {
        self.kernel.dispatch(pass, 0, bind, n.div_ceil(GROUP));
    }

    /// Over the batch's samples, sized by `args` (written from the same batch).
    pub fn record_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        args: &DispatchArgs,
    ) {
        let offset = DispatchArgs::offset(Count::Samples, GROUP);
        self.kernel.dispatch_indirect(pass, 0, bind, &args.args, offset);
    }
}
