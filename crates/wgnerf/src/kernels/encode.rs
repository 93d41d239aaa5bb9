//! Host side of `shaders/encode.wgsl`.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel, UniformSlots};
use crate::kernels::{whole, ChunkGpu};
use crate::network::NetLayout;

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct EncodingGpu {
    pos_freqs: u32,
    dir_freqs: u32,
    samples_per_ray: u32,
    enc_stride: u32,
    dir_off: u32,
    _pad: [u32; 3],
}

pub struct Encode {
    kernel: Kernel,
    params: wgpu::Buffer,
}

impl Encode {
    pub fn new(ctx: &GpuContext, net: &NetLayout, samples_per_ray: u32) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "encode",
            &crate::shaders::source("encode"),
            &["encode_samples"],
            &[Uniform, UniformDynamic, StorageRead, StorageRead, Storage],
            &[],
        )?;
        let params = ctx.uniform_init(
            "encode params",
            &EncodingGpu {
                pos_freqs: net.config.pos_freqs,
                dir_freqs: net.config.dir_freqs,
                samples_per_ray,
                enc_stride: net.enc_stride,
                dir_off: net.dir_off,
                _pad: [0; 3],
            },
        );
        Ok(Encode { kernel, params })
    }

    pub fn bind(
        &self,
        ctx: &GpuContext,
        chunks: &UniformSlots<ChunkGpu>,
        rays: &wgpu::Buffer,
        ts: &wgpu::Buffer,
        enc: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        self.kernel.bind(ctx, &[whole(&self.params), chunks.binding(), whole(rays), whole(ts), whole(enc)])
    }

    pub fn record(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        chunk_offset: u32,
        n_samples: u32,
    ) {
        self.kernel.dispatch(pass, 0, bind, &[chunk_offset], n_samples.div_ceil(64));
    }
}
