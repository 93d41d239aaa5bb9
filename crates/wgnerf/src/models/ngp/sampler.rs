//! Where an ngp step's samples come from: the occupancy grid and its update, the march of
//! the step's rays through it in two rounds (a few samples a ray, their densities, the rays
//! already opaque ended; then the rest of the rays still going, and their densities), the
//! visibility pass that keeps the samples a ray sees before it terminates, and the sparsity
//! prior's points behind them.

use crate::camera::Camera;
use crate::error::Result;
use crate::estimator::{visible_cells, MarchIo, MarchSettings, OccupancyGrid, SceneCube};
use crate::gpu::GpuContext;
use crate::kernels::dispatch_args::DispatchArgs;
use crate::kernels::march::{block_sums_len, MarchGpu};
use crate::kernels::sparsity::{Sparsity, SparsityBuffers, SparsityGpu};
use crate::kernels::visibility::{Visibility, VisibilityBuffers};
use crate::kernels::volume::TRAIN_MIN_TRANSMITTANCE;
use crate::kernels::BatchGpu;
use crate::models::ngp::field::{FieldLayout, PointBinds, PointBuffers, PointDensity};
use crate::models::ngp::{NgpConfig, GEO_FEATURES};
use crate::state::OccupancyState;

/// Points of the occupancy update evaluated per dispatch.
pub const POINT_CHUNK: u32 = 1 << 18;

/// The learner's buffers the sampler reads and writes.
pub struct SamplerBuffers<'a> {
    /// The marched batch record, and the kept one.
    pub batch: &'a wgpu::Buffer,
    pub kept_batch: &'a wgpu::Buffer,
    /// The step's rays.
    pub rays: &'a wgpu::Buffer,
    /// The first round's marched samples and their ray ranges.
    pub samples: &'a wgpu::Buffer,
    pub ray_ranges: &'a wgpu::Buffer,
    /// Where the first round paused each ray.
    pub resume: &'a wgpu::Buffer,
    /// The second round's batch record, ranges, samples and density rows.
    pub rest_batch: &'a wgpu::Buffer,
    pub rest_ranges: &'a wgpu::Buffer,
    pub rest_samples: &'a wgpu::Buffer,
    pub rest_geo: &'a wgpu::Buffer,
    /// Kept samples and their ray ranges.
    pub kept_samples: &'a wgpu::Buffer,
    pub kept_ranges: &'a wgpu::Buffer,
    /// The encodings and density rows of the first round's samples (the kept set's are a
    /// prefix; the encodings are the second round's too).
    pub enc: &'a wgpu::Buffer,
    pub geo: &'a wgpu::Buffer,
    pub params: &'a wgpu::Buffer,
    /// The gradients the prior adds to.
    pub d_sigma: &'a wgpu::Buffer,
    pub d_rgb: &'a wgpu::Buffer,
}

/// The sparsity prior's kernel, bound to the trainer's buffers.
struct Prior {
    kernel: Sparsity,
    bind: wgpu::BindGroup,
    /// Where its points lie among the kept samples (the bind group refers to it).
    _placed: wgpu::Buffer,
}

/// The sparsity prior's uniforms at step `step` over `cube`, its points behind the kept
/// samples of a buffer holding `capacity`.
fn sparsity_params(config: &NgpConfig, cube: &SceneCube, capacity: u32, step: u32) -> SparsityGpu {
    let n_points = config.sparsity_points();
    let res = config.occupancy_res;
    SparsityGpu {
        n_points,
        capacity,
        res,
        n_cells: res * res * res,
        seed: config.seed,
        step,
        dt: cube.dt(config.steps_per_diagonal),
        scale: config.sparsity_loss / n_points.max(1) as f32,
        geo_stride: config.geo_width(),
        sigma_col: 0,
        ..Default::default()
    }
}

/// The occupancy update's chunks: a batch record and binds per chunk of points.
struct PointChunks {
    kernel: PointDensity,
    batches: Vec<wgpu::Buffer>,
    binds: Vec<(PointBinds, wgpu::BindGroup)>,
    update: wgpu::BindGroup,
}

impl PointChunks {
    fn new(
        ctx: &GpuContext,
        field: &FieldLayout,
        grid: &OccupancyGrid,
        params: &wgpu::Buffer,
    ) -> Result<Self> {
        let kernel = PointDensity::new(ctx, field)?;
        let n_cells = grid.n_cells();
        let chunk = POINT_CHUNK.min(n_cells);
        let e = field.enc_width() as u64;
        let enc = ctx.storage("point enc", chunk as u64 * e * 4);
        let geo = ctx.storage("point geo", chunk as u64 * GEO_FEATURES as u64 * 4);
        let mut batches = Vec::new();
        let mut binds = Vec::new();
        for first in (0..n_cells).step_by(chunk as usize) {
            let batch = ctx.create_buffer("point chunk batch", 16, crate::gpu::storage_usage());
            let b = PointBuffers { batch: &batch, params, points: &grid.points, enc: &enc, geo: &geo };
            let density = kernel.bind(ctx, field, first, &b);
            let splat = grid.bind_splat(ctx, &batch, &geo, 0, GEO_FEATURES, first);
            binds.push((density, splat));
            batches.push(batch);
        }
        let whole_batch = ctx.create_buffer("occupancy batch", 16, crate::gpu::storage_usage());
        let update = grid.bind_update(ctx, &whole_batch, &geo, 0, GEO_FEATURES);
        batches.push(whole_batch);
        Ok(PointChunks { kernel, batches, binds, update })
    }

    /// The occupancy update of `step`: points, their densities chunk by chunk, the splat of
    /// each chunk, then the decayed max, mean and bitfield over all cells.
    fn record(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        grid: &OccupancyGrid,
        step: u32,
        seed: u32,
    ) {
        grid.record_points(ctx, pass, &self.update, step, seed);
        let n_points = grid.n_points(step);
        let chunk = POINT_CHUNK.min(grid.n_cells());
        for (i, (density, splat)) in self.binds.iter().enumerate() {
            let first = i as u32 * chunk;
            if first >= n_points {
                break;
            }
            let n = chunk.min(n_points - first);
            let record = BatchGpu { n_points: n, ..Default::default() };
            ctx.queue.write_buffer(&self.batches[i], 0, bytemuck::bytes_of(&record));
            self.kernel.record(pass, density, n);
            grid.record_splat(pass, splat, n);
        }
        grid.record_cells_update(pass, &self.update);
    }
}

/// The sampling side of the ngp step, bound to a learner's buffers.
pub struct Sampler {
    pub grid: OccupancyGrid,
    march_params: wgpu::Buffer,
    rest_march_params: wgpu::Buffer,
    rest_march_bind: wgpu::BindGroup,
    rest_args_bind: wgpu::BindGroup,
    rest_density_bind: PointBinds,
    /// The march's parameters with the kept set's capacity, for its scan.
    kept_march_params: wgpu::Buffer,
    march_bind: wgpu::BindGroup,
    kept_scan_bind: wgpu::BindGroup,
    args: DispatchArgs,
    args_bind: wgpu::BindGroup,
    kept_args_bind: wgpu::BindGroup,
    marched_density: PointDensity,
    marched_density_bind: PointBinds,
    visibility: Visibility,
    visibility_bind: wgpu::BindGroup,
    /// The sparsity prior (none without it) and its points a step.
    prior: Option<Prior>,
    n_prior: u32,
    points: PointChunks,
    _block_sums: wgpu::Buffer,
}

impl Sampler {
    /// The grid over `config`'s cube (cells no camera sees left out), restored from
    /// `occupancy` where given, and its passes for up to `max_rays` rays bound to `b`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &GpuContext,
        config: &NgpConfig,
        field: &FieldLayout,
        cameras: &[Camera],
        occupancy: Option<&OccupancyState>,
        max_rays: u32,
        b: &SamplerBuffers<'_>,
    ) -> Result<Self> {
        let cube = config.cube()?;
        let res = config.occupancy_res;
        let dt = cube.dt(config.steps_per_diagonal);
        let mask = visible_cells(cameras, &cube, res, config.contract);
        let mut grid = OccupancyGrid::new(ctx, cube, res, &mask, dt)?;
        grid.contract = config.contract;
        if let Some(o) = occupancy {
            grid.restore(ctx, o)?;
        }
        let march_params = grid.march_params_buffer(ctx);
        let rest_march_params = grid.march_params_buffer(ctx);
        let kept_march_params = grid.march_params_buffer(ctx);
        let block_sums = ctx.storage("block sums", block_sums_len(max_rays) as u64 * 4);
        let march_bind = grid.bind_march(
            ctx,
            &MarchIo {
                params: &march_params,
                batch: b.batch,
                rays: b.rays,
                ray_ranges: b.ray_ranges,
                block_sums: &block_sums,
                samples: b.samples,
                resume: Some(b.resume),
            },
        );
        let rest_march_bind = grid.bind_march(
            ctx,
            &MarchIo {
                params: &rest_march_params,
                batch: b.rest_batch,
                rays: b.rays,
                ray_ranges: b.rest_ranges,
                block_sums: &block_sums,
                samples: b.rest_samples,
                resume: Some(b.resume),
            },
        );
        let args = DispatchArgs::new(ctx)?;
        let args_bind = args.bind(ctx, b.batch);
        let rest_args_bind = args.bind(ctx, b.rest_batch);
        let kept_args_bind = args.bind(ctx, b.kept_batch);
        let marched_density = PointDensity::for_samples(ctx, field)?;
        let marched_density_bind = marched_density.bind(
            ctx,
            field,
            0,
            &PointBuffers { batch: b.batch, params: b.params, points: b.samples, enc: b.enc, geo: b.geo },
        );
        let rest_density_bind = marched_density.bind(
            ctx,
            field,
            0,
            &PointBuffers {
                batch: b.rest_batch,
                params: b.params,
                points: b.rest_samples,
                enc: b.enc,
                geo: b.rest_geo,
            },
        );
        let visibility = Visibility::new(ctx, TRAIN_MIN_TRANSMITTANCE, field.geo_width(), 0)?;
        let visibility_bind = visibility.bind(
            ctx,
            &VisibilityBuffers {
                batch: b.batch,
                marched: b.ray_ranges,
                samples: b.samples,
                geo: b.geo,
                resume: b.resume,
                rest: b.rest_ranges,
                rest_samples: b.rest_samples,
                rest_geo: b.rest_geo,
                kept_batch: b.kept_batch,
                kept: b.kept_ranges,
                kept_samples: b.kept_samples,
            },
        );
        let kept_scan_bind = grid.bind_march(
            ctx,
            &MarchIo {
                params: &kept_march_params,
                batch: b.kept_batch,
                rays: b.rays,
                ray_ranges: b.kept_ranges,
                block_sums: &block_sums,
                samples: b.kept_samples,
                resume: None,
            },
        );
        let n_prior = config.sparsity_points();
        let prior = if n_prior > 0 {
            let kernel = Sparsity::new(ctx)?;
            let placed = ctx.storage("sparsity prior's points", 8);
            let bind = kernel.bind(
                ctx,
                &SparsityBuffers {
                    kept_batch: b.kept_batch,
                    bits: &grid.bits,
                    placed: &placed,
                    samples: b.kept_samples,
                    geo: b.geo,
                    d_sigma: b.d_sigma,
                    d_rgb: b.d_rgb,
                },
            );
            Some(Prior { kernel, bind, _placed: placed })
        } else {
            None
        };
        let points = PointChunks::new(ctx, field, &grid, b.params)?;
        Ok(Sampler {
            grid,
            march_params,
            rest_march_params,
            rest_march_bind,
            rest_args_bind,
            rest_density_bind,
            kept_march_params,
            march_bind,
            kept_scan_bind,
            args,
            args_bind,
            kept_args_bind,
            marched_density,
            marched_density_bind,
            visibility,
            visibility_bind,
            prior,
            n_prior,
            points,
            _block_sums: block_sums,
        })
    }

    /// The indirect dispatches the field's passes take their sizes from.
    pub fn args(&self) -> &DispatchArgs {
        &self.args
    }

    /// The prior's points a step (behind the rays' kept samples).
    pub fn n_prior(&self) -> u32 {
        self.n_prior
    }

    /// Sets the march of step `step`: `n_rays` rays, `first_round` samples a ray at most in
    /// the first round (its room, `capacity`, must hold `n_rays` times that: no ray is dropped
    /// there), room for `capacity` in the second round and for `kept_capacity` kept samples,
    /// the prior's among them; and the prior's draw.
    #[allow(clippy::too_many_arguments)]
    pub fn set_step(
        &self,
        ctx: &GpuContext,
        config: &NgpConfig,
        step: u32,
        n_rays: u32,
        first_round: u32,
        capacity: u32,
        kept_capacity: u32,
    ) {
        assert!(
            first_round >= 1 && n_rays as u64 * first_round as u64 <= capacity as u64,
            "the first round drops no ray"
        );
        let settings = MarchSettings {
            training: true,
            seed: config.seed,
            step,
            capacity,
            max_samples_per_ray: config.max_samples_per_ray,
        };
        let whole = self.grid.march_params(&settings);
        let first = MarchGpu { round_samples: first_round, fresh: 1, ..whole };
        ctx.queue.write_buffer(&self.march_params, 0, bytemuck::bytes_of(&first));
        // The second round marches each ray still going to its end.
        let rest = MarchGpu { round_samples: config.max_samples_per_ray.max(1), ..whole };
        ctx.queue.write_buffer(&self.rest_march_params, 0, bytemuck::bytes_of(&rest));
        let kept = MarchSettings { capacity: kept_capacity - self.n_prior, ..settings };
        self.grid.write_march_params(ctx, &self.kept_march_params, &kept);
        if let Some(p) = &self.prior {
            p.kernel.set(ctx, &sparsity_params(config, &self.grid.cube, kept_capacity, step));
        }
    }

    /// The occupancy update, on the steps that have one.
    pub fn record_update(&self, ctx: &GpuContext, pass: &mut wgpu::ComputePass<'_>, step: u32, seed: u32) {
        if self.grid.needs_update(step) {
            self.points.record(ctx, pass, &self.grid, step, seed);
        }
    }

    /// The march of `n_rays` rays.
    pub fn record_march(&self, pass: &mut wgpu::ComputePass<'_>, n_rays: u32) {
        self.grid.record_march(pass, &self.march_bind, n_rays, None);
    }

    /// The indirect dispatches over the marched samples.
    pub fn record_args(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.args.record(pass, &self.args_bind);
    }

    /// The densities at the first round's samples.
    pub fn record_marched_density(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.marched_density.record_indirect(pass, &self.marched_density_bind, &self.args);
    }

    /// Samples of alpha below `min_alpha` are empty space to visibility from the next step on.
    pub fn set_min_alpha(&self, ctx: &GpuContext, min_alpha: f32) {
        self.visibility.set_min_alpha(ctx, min_alpha);
    }

    /// Between the rounds: the rays the first left opaque are done.
    pub fn record_end_opaque(&self, pass: &mut wgpu::ComputePass<'_>, n_rays: u32) {
        self.visibility.record_end_opaque(pass, &self.visibility_bind, n_rays);
    }

    /// The second round's march of the rays still going, and the dispatches over its samples.
    pub fn record_march_rest(&self, pass: &mut wgpu::ComputePass<'_>, n_rays: u32) {
        self.grid.record_march(pass, &self.rest_march_bind, n_rays, None);
        self.args.record(pass, &self.rest_args_bind);
    }

    /// The densities at the second round's samples.
    pub fn record_rest_density(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.marched_density.record_indirect(pass, &self.rest_density_bind, &self.args);
    }

    /// The kept samples of `n_rays` rays, the prior's points behind them, and the indirect
    /// dispatches over them.
    pub fn record_visibility(&self, pass: &mut wgpu::ComputePass<'_>, n_rays: u32) {
        self.visibility.record_count(pass, &self.visibility_bind, n_rays);
        self.grid.record_scan(pass, &self.kept_scan_bind, n_rays);
        self.visibility.record_copy(pass, &self.visibility_bind, n_rays);
        if let Some(p) = &self.prior {
            p.kernel.record_place(pass, &p.bind, self.n_prior);
        }
        self.args.record(pass, &self.kept_args_bind);
    }

    /// The prior's gradient, after the volume pass.
    pub fn record_prior_grad(&self, pass: &mut wgpu::ComputePass<'_>) {
        if let Some(p) = &self.prior {
            p.kernel.record_grad(pass, &p.bind, self.n_prior);
        }
    }
}
