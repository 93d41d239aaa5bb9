//! Host side of `shaders/dispatch_args.wgsl`: indirect dispatch sizes from the GPU-written
//! batch, so the kernels after the estimator run on exactly the samples it produced without
//! a readback.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

/// Which count of `Batch` an indirect dispatch covers (the discriminants are the shader's
/// `COUNT_*`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Count {
    Rays = 0,
    Samples = 1,
    Points = 2,
}

/// The dispatches the table provides: (count, invocations per workgroup, items per
/// workgroup). Kernels find their entry with `DispatchArgs::offset`.
pub const ENTRIES: &[(Count, u32)] = &[
    (Count::Rays, 64),
    (Count::Samples, 32),
    (Count::Samples, 64),
    (Count::Samples, 128),
    (Count::Samples, 256),
    (Count::Points, 32),
    (Count::Points, 64),
    (Count::Points, 256),
];

/// Mirrors `struct Entry` in the shader: one row of `ENTRIES`.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct EntryGpu {
    /// A `Count` discriminant (the shader's `COUNT_*`).
    pub count: u32,
    pub group_size: u32,
    pub _pad: [u32; 2],
}

pub struct DispatchArgs {
    kernel: Kernel,
    entries: wgpu::Buffer,
    /// `[x, y, z]` per entry of `ENTRIES`, usable as `INDIRECT`.
    pub args: wgpu::Buffer,
}

impl DispatchArgs {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "dispatch_args",
            &crate::shaders::source("dispatch_args"),
            &["write_args"],
            &[StorageRead, StorageRead, Storage],
            &[],
        )?;
        let table: Vec<EntryGpu> =
            ENTRIES.iter().map(|&(c, g)| EntryGpu { count: c as u32, group_size: g, _pad: [0; 2] }).collect();
        let entries = ctx.storage_init("dispatch entries", &table);
        let args = ctx.create_buffer(
            "dispatch args",
            ENTRIES.len() as u64 * 12,
            crate::gpu::storage_usage() | wgpu::BufferUsages::INDIRECT,
        );
        Ok(DispatchArgs { kernel, entries, args })
    }

    /// Byte offset in `args` of the dispatch covering `count` in workgroups of `group_size`.
    /// Panics for a pair outside `ENTRIES` (a programming error, caught by every test).
    pub fn offset(count: Count, group_size: u32) -> u64 {
        let i = ENTRIES
            .iter()
            .position(|&e| e == (count, group_size))
            .unwrap_or_else(|| panic!("no indirect dispatch for {count:?} in groups of {group_size}"));
        i as u64 * 12
    }

    /// The bind group reading `batch` (a `Batch` storage buffer).
    pub fn bind(&self, ctx: &GpuContext, batch: &wgpu::Buffer) -> wgpu::BindGroup {
        self.kernel.bind(ctx, &[whole(batch), whole(&self.entries), whole(&self.args)])
    }

    /// Writes `args` from the batch as it stands when this dispatch runs.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup) {
        self.kernel.dispatch(pass, 0, bind, 1);
    }
}
