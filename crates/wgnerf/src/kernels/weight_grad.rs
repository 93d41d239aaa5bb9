//! Host side of `shaders/weight_grad.wgsl`: the task table of the split-K weight-gradient
//! pass and the slice reduction.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel, UniformSlots};
use crate::kernels::{whole, ChunkGpu};
use crate::network::NetLayout;

const KB: u32 = 32;
const JB: u32 = 64;

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct WgradGpu {
    slice_rows: u32,
    n_slices: u32,
    _pad: [u32; 2],
}

pub struct WeightGrad {
    kernel: Kernel,
    params: wgpu::Buffer,
    tasks: wgpu::Buffer,
    n_tasks: u32,
    n_params: u32,
    pub n_slices: u32,
}

/// Buffers of the weight-gradient pass.
pub struct WeightGradBuffers<'a> {
    pub net: &'a wgpu::Buffer,
    pub chunks: &'a UniformSlots<ChunkGpu>,
    pub acts: &'a wgpu::Buffer,
    pub enc: &'a wgpu::Buffer,
    pub dz: &'a wgpu::Buffer,
    /// `n_slices * n_params` floats (see `partials_len`).
    pub partials: &'a wgpu::Buffer,
    pub grad: &'a wgpu::Buffer,
}

impl WeightGrad {
    /// For chunks of at most `max_samples` samples, reduced in slices of `slice_rows`.
    pub fn new(
        ctx: &GpuContext,
        net: &NetLayout,
        max_samples: u32,
        slice_rows: u32,
    ) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "weight_grad",
            &crate::shaders::source("weight_grad"),
            &["partial_sums", "reduce"],
            &[
                Uniform,
                UniformDynamic,
                Uniform,
                StorageRead,
                StorageRead,
                StorageRead,
                StorageRead,
                Storage,
                Storage,
            ],
            &[],
        )?;
        let n_slices = max_samples.div_ceil(slice_rows).max(1);
        let mut tasks: Vec<[u32; 4]> = Vec::new();
        for (li, l) in net.layers.iter().enumerate() {
            for k0 in (0..l.fan_in).step_by(KB as usize) {
                for j0 in (0..l.fan_out).step_by(JB as usize) {
                    for s in 0..n_slices {
                        tasks.push([li as u32, k0, j0, s]);
                    }
                }
            }
        }
        let params = ctx.uniform_init(
            "weight_grad params",
            &WgradGpu {
                slice_rows,
                n_slices,
                _pad: [0; 2],
            },
        );
        Ok(WeightGrad {
            kernel,
            params,
            tasks: ctx.storage_init("weight_grad tasks", &tasks),
            n_tasks: tasks.len() as u32,
            n_params: net.n_params,
            n_slices,
        })
    }

    pub fn partials_len(&self) -> u64 {
        self.n_slices as u64 * self.n_params as u64
    }

    pub fn bind(&self, ctx: &GpuContext, b: &WeightGradBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(b.net),
                b.chunks.binding(),
                whole(&self.params),
                whole(&self.tasks),
                whole(b.acts),
                whole(b.enc),
                whole(b.dz),
                whole(b.partials),
                whole(b.grad),
            ],
        )
    }

    /// Slice sums of the chunk's weight gradients (slices past the chunk's rows write zeros).
    pub fn record_partials(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        chunk_offset: u32,
    ) {
        self.kernel
            .dispatch(pass, 0, bind, &[chunk_offset], self.n_tasks);
    }

    /// grad = (chunk 0 ? 0 : grad) + sum of the slices.
    pub fn record_reduce(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        chunk_offset: u32,
    ) {
        self.kernel
            .dispatch(pass, 1, bind, &[chunk_offset], self.n_params.div_ceil(256));
    }
}
