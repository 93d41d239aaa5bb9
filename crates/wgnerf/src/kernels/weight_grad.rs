//! Host side of `shaders/weight_grad.wgsl`: the task tables of the split-K weight-gradient
//! pass (one over the activation buffer, one over the encoding buffer) and the slice reduction.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel, UniformSlots};
use crate::kernels::{whole, ChunkGpu};
use crate::network::NetLayout;

const KB: u32 = 32;
const JB: u32 = 64;

/// Rows per split-K slice (`RB * BLOCKS` in the shader): short slices keep a workgroup's rows
/// in cache and give a GPU many workgroups.
pub const SLICE_ROWS: u32 = 256;

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct WgradGpu {
    n_slices: u32,
    _pad: [u32; 3],
}

/// Mirrors `struct Task` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct TaskGpu {
    layer: u32,
    k0: u32,
    j0: u32,
    slice: u32,
    x_col: u32,
    x_stride: u32,
    k_end: u32,
    _pad: u32,
}

pub struct WeightGrad {
    kernel: Kernel,
    params: wgpu::Buffer,
    /// Tasks reading the activation buffer, then those reading the encoding buffer.
    tasks: [(wgpu::Buffer, u32); 2],
    n_params: u32,
    n_slices: u32,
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

/// The pass's two bind groups (activation tasks, encoding tasks).
pub struct WeightGradBinds([wgpu::BindGroup; 2]);

impl WeightGrad {
    /// For chunks of at most `max_samples` samples.
    pub fn new(ctx: &GpuContext, net: &NetLayout, max_samples: u32) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "weight_grad",
            &crate::shaders::source("weight_grad"),
            &["partial_sums", "reduce"],
            &[Uniform, UniformDynamic, Uniform, StorageRead, StorageRead, StorageRead, Storage, Storage],
            &[],
        )?;
        let n_slices = max_samples.div_ceil(SLICE_ROWS).max(1);
        // k blocks of at most KB inputs that stay inside one part of the layer's input,
        // slice-major: consecutive workgroups read the same rows while they are in cache.
        let mut tables: [Vec<TaskGpu>; 2] = [Vec::new(), Vec::new()];
        for slice in 0..n_slices {
            for (li, l) in net.layers.iter().enumerate() {
                let a = l.input.acts_len;
                let parts = [
                    (0, a, 0, l.input.acts_off, net.acts_stride),
                    (1, l.fan_in, a, l.input.enc_off, net.enc_stride),
                ];
                for (table, end, start, col, stride) in parts {
                    for k0 in (start..end).step_by(KB as usize) {
                        for j0 in (0..l.fan_out).step_by(JB as usize) {
                            tables[table].push(TaskGpu {
                                layer: li as u32,
                                k0,
                                j0,
                                slice,
                                x_col: col + k0 - start,
                                x_stride: stride,
                                k_end: (k0 + KB).min(end),
                                _pad: 0,
                            });
                        }
                    }
                }
            }
        }
        let params = ctx.uniform_init("weight_grad params", &WgradGpu { n_slices, _pad: [0; 3] });
        let tasks = tables.map(|t| (ctx.storage_init("weight_grad tasks", &t), t.len() as u32));
        Ok(WeightGrad { kernel, params, tasks, n_params: net.n_params, n_slices })
    }

    pub fn partials_len(&self) -> u64 {
        self.n_slices as u64 * self.n_params as u64
    }

    pub fn bind(&self, ctx: &GpuContext, b: &WeightGradBuffers<'_>) -> WeightGradBinds {
        let make = |tasks: &wgpu::Buffer, x: &wgpu::Buffer| {
            self.kernel.bind(
                ctx,
                &[
                    whole(b.net),
                    b.chunks.binding(),
                    whole(&self.params),
                    whole(tasks),
                    whole(x),
                    whole(b.dz),
                    whole(b.partials),
                    whole(b.grad),
                ],
            )
        };
        WeightGradBinds([make(&self.tasks[0].0, b.acts), make(&self.tasks[1].0, b.enc)])
    }

    /// Slice sums of the chunk's weight gradients (slices past the chunk's rows write zeros).
    pub fn record_partials(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &WeightGradBinds,
        chunk_offset: u32,
    ) {
        for (i, (_, n)) in self.tasks.iter().enumerate() {
            self.kernel.dispatch(pass, 0, &bind.0[i], &[chunk_offset], *n);
        }
    }

    /// grad = (chunk 0 ? 0 : grad) + sum of the slices.
    pub fn record_reduce(&self, pass: &mut wgpu::ComputePass<'_>, bind: &WeightGradBinds, chunk_offset: u32) {
        self.kernel.dispatch(pass, 1, &bind.0[0], &[chunk_offset], self.n_params.div_ceil(256));
    }
}
