//! Host side of `shaders/occupancy.wgsl`: the occupancy-grid update's passes. The buffers and
//! the schedule live in `estimator::OccupancyGrid`.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;
use crate::rng;

/// Density decay per update (instant-ngp's 0.95).
pub const DECAY: f32 = 0.95;
/// Random cells tried per point drawn among the occupied ones.
pub const TRIES: u32 = 10;
/// A cell is occupied when its density (optical thickness over `OccupancyGpu::dt`, which
/// `estimator::OccupancyGrid` sets to a 1024th of the cube's diagonal) exceeds
/// min(MAX_THRESHOLD, mean density): instant-ngp's.
pub const MAX_THRESHOLD: f32 = 0.01;
/// Cells per workgroup of every pass (also points per workgroup).
pub const GROUP: u32 = 256;

/// The density activation applied to the field's pre-activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// instant-ngp: sigma = exp(s).
    Exp = 0,
    /// sigma = max(s, 0).
    Relu = 1,
}

/// Mirrors `struct Occupancy` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct OccupancyGpu {
    pub res: u32,
    pub n_cells: u32,
    pub n_points: u32,
    pub n_uniform: u32,
    pub seed: u32,
    pub step: u32,
    pub all_cells: u32,
    pub dt: f32,
}

/// Mirrors `struct FieldLayout` in the shader: where the density pre-activation of point p
/// lies, `field[p * stride + col]`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct FieldLayoutGpu {
    pub col: u32,
    pub stride: u32,
    pub first: u32,
    pub _pad: u32,
}

/// The buffers of one update (all caller-owned; `estimator::OccupancyGrid` owns the grid's).
pub struct OccupancyBuffers<'a> {
    /// `OccupancyGpu`.
    pub params: &'a wgpu::Buffer,
    /// `FieldLayoutGpu`.
    pub layout: &'a wgpu::Buffer,
    pub batch: &'a wgpu::Buffer,
    /// vec4 per point: unit position, cell index bits in w.
    pub points: &'a wgpu::Buffer,
    /// The density pre-activation at the points (f32 rows).
    pub field: &'a wgpu::Buffer,
    /// u32 per cell, all zero between updates (the update leaves it so).
    pub tmp: &'a wgpu::Buffer,
    pub density: &'a wgpu::Buffer,
    pub mask: &'a wgpu::Buffer,
    pub bits: &'a wgpu::Buffer,
    /// f32: mean, threshold, then one partial sum per GROUP cells.
    pub stats: &'a wgpu::Buffer,
}

pub struct Occupancy {
    kernel: Kernel,
}

impl Occupancy {
    pub fn new(ctx: &GpuContext, activation: Activation) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "occupancy",
            &crate::shaders::source("occupancy"),
            &["write_points", "splat", "decay", "mean", "write_bits"],
            &[
                Uniform,
                Uniform,
                Storage,
                Storage,
                StorageRead,
                Storage,
                Storage,
                StorageRead,
                Storage,
                Storage,
            ],
            &constants(activation),
        )?;
        Ok(Occupancy { kernel })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &OccupancyBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(b.params),
                whole(b.layout),
                whole(b.batch),
                whole(b.points),
                whole(b.field),
                whole(b.tmp),
                whole(b.density),
                whole(b.mask),
                whole(b.bits),
                whole(b.stats),
            ],
        )
    }

    /// Writes `n_points` points and `batch.n_points`.
    pub fn points(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_points: u32) {
        self.kernel.dispatch(pass, 0, bind, n_points.div_ceil(GROUP).max(1));
    }

    /// Max of sigma dt per cell over the `batch.n_points` points (`n_points` at most).
    pub fn splat(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_points: u32) {
        self.kernel.dispatch(pass, 1, bind, n_points.div_ceil(GROUP));
    }

    /// Decay, mean and bitfield of all `n_cells` cells.
    pub fn update(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_cells: u32) {
        self.kernel.dispatch(pass, 2, bind, n_cells / GROUP);
        self.kernel.dispatch(pass, 3, bind, 1);
        self.kernel.dispatch(pass, 4, bind, n_cells / GROUP);
    }
}

/// The override constants of `occupancy.wgsl`.
pub fn constants(activation: Activation) -> Vec<(&'static str, f64)> {
    vec![
        ("ACTIVATION", activation as u32 as f64),
        ("DECAY", DECAY as f64),
        ("TRIES", TRIES as f64),
        ("MAX_THRESHOLD", MAX_THRESHOLD as f64),
        ("SALT_POINT", rng::SALT_GRID_POINT as f64),
        ("SALT_OCCUPIED", rng::SALT_GRID_OCCUPIED as f64),
    ]
}
