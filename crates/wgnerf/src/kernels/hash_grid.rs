//! Host side of `shaders/hash_grid.wgsl`: the multiresolution hash-grid encoding of
//! instant-ngp (Müller et al. 2022), its configuration, parameter layout and initialisation;
//! with camera refinement, also the encoding's gradient with respect to its points.
//!
//! The backward pass scatter-adds into `grad` with float atomics built from compare-exchange
//! loops, so the order in which contributions to one entry are summed depends on scheduling:
//! gradients match an uninterrupted run's to rounding, not bit for bit (and a resumed run,
//! through Adam's amplification of sums that nearly cancel, now and then parts from it by a
//! small fraction of a step).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::dispatch_args::{Count, DispatchArgs};
use crate::kernels::whole;

/// Features per table entry (fixed: the shader reads pairs).
pub const FEATURES: u32 = 2;
/// Most levels the shader's level table holds.
pub const MAX_LEVELS: usize = 32;
/// Samples (or points) per workgroup, passed to the shader as `GROUP_SAMPLES`.
pub const GROUP_SAMPLES: u32 = 64;
/// Invocations per workgroup of `positions` (the shader's `WG`): one per sample.
pub const WG: u32 = 256;

/// The multiresolution hash grid's shape (instant-ngp's defaults).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
#[non_exhaustive]
pub struct HashGridConfig {
    /// Resolution levels, coarse to fine.
    pub levels: u32,
    /// Features an entry holds.
    pub features: u32,
    /// log2 of the entries of a hashed level's table.
    pub log2_table: u32,
    /// Cells per side of the coarsest level.
    pub base_resolution: u32,
    /// Cells per side of the finest level (levels grow geometrically in between).
    pub finest_resolution: u32,
}

impl Default for HashGridConfig {
    fn default() -> Self {
        HashGridConfig {
            levels: 16,
            features: 2,
            log2_table: 19,
            base_resolution: 16,
            finest_resolution: 2048,
        }
    }
}

/// The finest resolution a level may have: instant-ngp's largest scenes (2048 cells across
/// the object, 128 times that across its outer cascade), with f32 cell coordinates still
/// resolving a tenth of a cell.
pub const MAX_RESOLUTION: u32 = 1 << 18;

impl HashGridConfig {
    /// Refuses shapes the kernels cannot run, naming the flag.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_LEVELS as u32).contains(&self.levels) {
            return Err(Error::setting(
                "grid.levels",
                format!("must be 1..={MAX_LEVELS}, not {}", self.levels),
            ));
        }
        if self.features != FEATURES {
            return Err(Error::config(format!(
                "the hash grid has {FEATURES} features per entry, not {}",
                self.features
            )));
        }
        if !(10..=24).contains(&self.log2_table) {
            return Err(Error::setting(
                "grid.log2_table",
                format!("must be 10..=24, not {}", self.log2_table),
            ));
        }
        if self.base_resolution < 2 {
            return Err(Error::setting(
                "grid.base_resolution",
                format!("must be at least 2, not {}", self.base_resolution),
            ));
        }
        if !(self.base_resolution..=MAX_RESOLUTION).contains(&self.finest_resolution) {
            return Err(Error::setting(
                "grid.finest_resolution",
                format!(
                    "must lie between the base resolution ({}) and {MAX_RESOLUTION}, not {}",
                    self.base_resolution, self.finest_resolution
                ),
            ));
        }
        Ok(())
    }

    /// The fewest levels from the base to the finest resolution that grow by no more than
    /// instant-ngp's factor per level (the default grid's, (2048/16)^(1/15) ≈ 1.38): a grid made
    /// coarser for low-resolution images keeps instant-ngp's spacing rather than crowding
    /// 16 levels into a smaller range.
    pub fn levels_for_spacing(&self) -> u32 {
        let ngp_growth = HashGridConfig::default().growth().ln();
        let span =
            (self.finest_resolution.max(self.base_resolution) as f64 / self.base_resolution as f64).ln();
        // The tolerance keeps instant-ngp's own range at its 16 levels despite rounding.
        (1 + (span / ngp_growth - 1e-9).ceil().max(0.0) as u32).min(MAX_LEVELS as u32)
    }

    /// Growth factor b of the resolution from one level to the next.
    pub fn growth(&self) -> f64 {
        if self.levels < 2 {
            return 1.0;
        }
        (((self.finest_resolution as f64).ln() - (self.base_resolution as f64).ln())
            / (self.levels - 1) as f64)
            .exp()
    }

    /// Where each level lives in the parameter vector.
    #[doc(hidden)]
    pub fn layout(&self) -> Result<HashGridLayout> {
        self.validate()?;
        let table = 1u64 << self.log2_table;
        let growth = self.growth();
        let mut offset = 0u64;
        let mut levels = Vec::new();
        for l in 0..self.levels {
            let scale = (self.base_resolution as f64 * growth.powi(l as i32) - 1.0) as f32;
            let resolution = (scale as f64).ceil() as u64 + 1;
            let cells = resolution.pow(3);
            let entries = table.min(cells.next_multiple_of(8));
            levels.push(HashLevel {
                offset: offset as u32,
                entries: entries as u32,
                resolution: resolution as u32,
                scale,
                dense: cells <= table,
            });
            offset += entries * FEATURES as u64;
        }
        Ok(HashGridLayout { config: *self, levels })
    }
}

/// One level of the grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HashLevel {
    /// Of the level's first parameter, relative to the grid's (entries are `FEATURES` wide).
    pub offset: u32,
    pub entries: u32,
    pub resolution: u32,
    /// A point p lies at `p * scale + 0.5` in this level's grid.
    pub scale: f32,
    /// Indexed densely (`x + y res + z res²`) rather than hashed.
    pub dense: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub struct HashGridLayout {
    pub config: HashGridConfig,
    pub levels: Vec<HashLevel>,
}

impl HashGridLayout {
    /// Parameters of the whole grid, `[level][entry][feature]`.
    pub fn n_params(&self) -> usize {
        self.levels.iter().map(|l| l.entries as usize * FEATURES as usize).sum()
    }

    /// Encoding columns per point: levels × features, level-major.
    pub fn n_outputs(&self) -> u32 {
        self.config.levels * FEATURES
    }

    /// Fills `params` (the grid's `n_params` values) uniformly in ±1e-4, as instant-ngp does.
    pub fn init(&self, params: &mut [f32], seed: u64) {
        assert_eq!(params.len(), self.n_params(), "hash-grid parameter count");
        let mut rng = crate::rng::SplitMix64::new(seed);
        for p in params {
            *p = rng.range(-1e-4, 1e-4) as f32;
        }
    }

    /// The shader's level table for a grid stored at `offset` of the parameter buffer.
    pub fn gpu(&self, offset: u32) -> GridGpu {
        let mut level = [LevelGpu::default(); MAX_LEVELS];
        for (g, l) in level.iter_mut().zip(&self.levels) {
            *g = LevelGpu {
                offset: l.offset,
                entries: l.entries,
                res: l.resolution,
                dense: l.dense as u32,
                scale: l.scale,
                _pad: [0; 3],
            };
        }
        GridGpu { offset, n_levels: self.levels.len() as u32, _pad: [0; 2], level }
    }
}

/// Mirrors `struct Level` in `shaders/hash_grid.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LevelGpu {
    pub offset: u32,
    pub entries: u32,
    pub res: u32,
    pub dense: u32,
    pub scale: f32,
    pub _pad: [u32; 3],
}

/// Mirrors `struct Grid` in `shaders/hash_grid.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GridGpu {
    pub offset: u32,
    pub n_levels: u32,
    pub _pad: [u32; 2],
    pub level: [LevelGpu; MAX_LEVELS],
}

/// Mirrors `struct Io` in `shaders/hash_grid.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct IoGpu {
    pub count: u32,
    pub in_stride: u32,
    pub in_first: u32,
    pub out_stride: u32,
    pub out_col: u32,
    pub d_stride: u32,
    pub d_col: u32,
    pub _pad: u32,
}

/// Where one use of the encoding reads and writes, in elements: point i at
/// `points[in_first + i * in_stride].xyz` (vec4s), its encoding at
/// `enc[i * out_stride + out_col ..][..n_outputs]`, its gradient at
/// `d_enc[i * d_stride + d_col ..][..n_outputs]` (f32s).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HashGridIo {
    /// `Count::Samples` (packed samples) or `Count::Points` (occupancy updates).
    pub count: Count,
    pub in_stride: u32,
    pub in_first: u32,
    pub out_stride: u32,
    pub out_col: u32,
    pub d_stride: u32,
    pub d_col: u32,
}

impl HashGridIo {
    fn gpu(&self) -> IoGpu {
        let count = match self.count {
            Count::Samples => 0,
            Count::Points => 1,
            Count::Rays => panic!("the hash grid encodes samples or points, not rays"),
        };
        IoGpu {
            count,
            in_stride: self.in_stride,
            in_first: self.in_first,
            out_stride: self.out_stride,
            out_col: self.out_col,
            d_stride: self.d_stride,
            d_col: self.d_col,
            _pad: 0,
        }
    }
}

/// The buffers of one bind group. `enc` is written forwards; `grads` (`d_enc` read, `grad`
/// added to) are the backward's, given exactly when the kernel is the training one; `grad`
/// must be zeroed by the caller. `d_points` (dL/dpoint, a vec4 per item) is given exactly
/// when the kernel has `positions`.
pub struct HashGridBuffers<'a> {
    /// A `Batch` (`kernels::BatchGpu`): the count bounds every dispatch.
    pub batch: &'a wgpu::Buffer,
    pub points: &'a wgpu::Buffer,
    pub params: &'a wgpu::Buffer,
    pub enc: &'a wgpu::Buffer,
    pub grads: Option<(&'a wgpu::Buffer, &'a wgpu::Buffer)>,
    pub d_points: Option<&'a wgpu::Buffer>,
}

/// A bind group with the count it covers.
pub struct HashGridBind {
    group: wgpu::BindGroup,
    count: Count,
}

pub struct HashGrid {
    kernel: Kernel,
    grid: wgpu::Buffer,
    /// The tests size their buffers by it.
    #[cfg(feature = "internals")]
    pub layout: HashGridLayout,
}

impl HashGrid {
    /// The encoding of a grid stored at `offset` (in f32s, even: the forward reads an entry's
    /// two features at once) of the parameter buffer; `training` adds the backward (and its
    /// buffers to the bind group).
    pub fn new(ctx: &GpuContext, layout: &HashGridLayout, offset: u32, training: bool) -> Result<Self> {
        Self::build(ctx, layout, offset, training, false)
    }

    /// The training kernel with `positions` as well (camera refinement).
    pub fn with_positions(ctx: &GpuContext, layout: &HashGridLayout, offset: u32) -> Result<Self> {
        Self::build(ctx, layout, offset, true, true)
    }

    fn build(
        ctx: &GpuContext,
        layout: &HashGridLayout,
        offset: u32,
        training: bool,
        positions: bool,
    ) -> Result<Self> {
        use Binding::*;
        if !offset.is_multiple_of(FEATURES) {
            return Err(Error::config(format!(
                "the hash grid's parameters start at {offset}, not a multiple of {FEATURES}"
            )));
        }
        let kernel = Kernel::new(
            ctx,
            "hash_grid",
            &crate::shaders::source("hash_grid"),
            match (training, positions) {
                (_, true) => &["forward", "backward", "positions"],
                (true, false) => &["forward", "backward"],
                (false, false) => &["forward"],
            },
            &[
                &[Uniform, Uniform, StorageRead, StorageRead, StorageRead, Storage][..],
                &if training { [StorageRead, Storage] } else { [Unused, Unused] },
                &[if positions { Storage } else { Unused }],
            ]
            .concat(),
            &[("GROUP_SAMPLES", GROUP_SAMPLES as f64)],
        )?;
        let grid = ctx.uniform_init("hash grid levels", &layout.gpu(offset));
        Ok(HashGrid {
            kernel,
            grid,
            #[cfg(feature = "internals")]
            layout: layout.clone(),
        })
    }

    pub fn bind(&self, ctx: &GpuContext, io: &HashGridIo, b: &HashGridBuffers<'_>) -> HashGridBind {
        // The bind group keeps its uniform alive.
        let io_buf = ctx.uniform_init("hash grid io", &io.gpu());
        let mut res = vec![
            whole(&self.grid),
            whole(&io_buf),
            whole(b.batch),
            whole(b.points),
            whole(b.params),
            whole(b.enc),
        ];
        if let Some((d_enc, grad)) = b.grads {
            res.extend([whole(d_enc), whole(grad)]);
        }
        if let Some(d_points) = b.d_points {
            res.push(whole(d_points));
        }
        let group = self.kernel.bind(ctx, &res);
        HashGridBind { group, count: io.count }
    }

    /// Forward over `n` items (at most the batch's count are written).
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &HashGridBind, n: u32) {
        self.kernel.dispatch(pass, 0, &bind.group, n.div_ceil(GROUP_SAMPLES));
    }

    /// Forward over the batch's count, sized on the GPU.
    pub fn record_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &HashGridBind,
        args: &DispatchArgs,
    ) {
        let offset = DispatchArgs::offset(bind.count, GROUP_SAMPLES);
        self.kernel.dispatch_indirect(pass, 0, &bind.group, &args.args, offset);
    }

    /// Backward over `n` items: adds dL/dparams into `grad` (the tests' direct dispatch).
    #[cfg(feature = "internals")]
    pub fn record_backward(&self, pass: &mut wgpu::ComputePass<'_>, bind: &HashGridBind, n: u32) {
        self.kernel.dispatch(pass, 1, &bind.group, n.div_ceil(GROUP_SAMPLES));
    }

    pub fn record_backward_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &HashGridBind,
        args: &DispatchArgs,
    ) {
        let offset = DispatchArgs::offset(bind.count, GROUP_SAMPLES);
        self.kernel.dispatch_indirect(pass, 1, &bind.group, &args.args, offset);
    }

    /// dL/dpoint of `n` items into `d_points` (the tests' direct dispatch).
    #[cfg(feature = "internals")]
    pub fn record_positions(&self, pass: &mut wgpu::ComputePass<'_>, bind: &HashGridBind, n: u32) {
        self.kernel.dispatch(pass, 2, &bind.group, n.div_ceil(WG));
    }

    /// dL/dpoint of the batch's items into `d_points` (a kernel `with_positions`).
    pub fn record_positions_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &HashGridBind,
        args: &DispatchArgs,
    ) {
        let offset = DispatchArgs::offset(bind.count, WG);
        self.kernel.dispatch_indirect(pass, 2, &bind.group, &args.args, offset);
    }
}
