//! Where a render puts a tile's samples: the occupancy grid's march without jitter (`ngp`),
//! or bin midpoints (`seed`).

use crate::dataset::Aabb;
use crate::error::{Error, Result};
use crate::estimator::{march_params, MarchSettings};
use crate::gpu::GpuContext;
use crate::kernels::march::{block_sums_len, March, MarchBuffers, MarchGpu};
use crate::kernels::stratified::{Stratified, StratifiedBuffers, StratifiedGpu};
use crate::models::ngp::NgpConfig;

/// The renderer's buffers a tile's samples go into.
pub struct EstimatorBuffers<'a> {
    pub batch: &'a wgpu::Buffer,
    pub rays: &'a wgpu::Buffer,
    pub ray_ranges: &'a wgpu::Buffer,
    pub samples: &'a wgpu::Buffer,
    /// The march's place per ray between rounds.
    pub resume: &'a wgpu::Buffer,
}

/// A model's estimator at render time.
pub enum Estimator {
    /// The occupancy grid's march, into the bits a render is given.
    Occupancy { march: March, params: wgpu::Buffer, block_sums: wgpu::Buffer, config: Box<NgpConfig> },
    /// `n_samples` a ray at bin midpoints.
    Stratified { kernel: Stratified, n_samples: u32 },
}

impl Estimator {
    /// The march of `config`'s grid for tiles of up to `tile_rays` rays.
    pub fn occupancy(ctx: &GpuContext, config: &NgpConfig, tile_rays: u32) -> Result<Self> {
        Ok(Estimator::Occupancy {
            march: March::new(ctx)?,
            params: ctx.uniform_init("render march", &MarchGpu::default()),
            block_sums: ctx.storage("render block sums", block_sums_len(tile_rays) as u64 * 4),
            config: Box::new(config.clone()),
        })
    }

    /// `n` bins between `near` and `far`, a sample at each midpoint.
    pub fn stratified(ctx: &GpuContext, near: f32, far: f32, n: u32) -> Result<Self> {
        let kernel = Stratified::new(ctx, &StratifiedGpu { near, far, n_samples: n, ..Default::default() })?;
        Ok(Estimator::Stratified { kernel, n_samples: n })
    }

    /// The bind group of a render into `b` with room for `capacity` samples (the march reads
    /// the occupancy `bits`, inside `crop` if given: world coordinates).
    pub fn bind(
        &self,
        ctx: &GpuContext,
        bits: Option<&wgpu::Buffer>,
        capacity: u32,
        crop: Option<&Aabb>,
        b: &EstimatorBuffers<'_>,
    ) -> Result<wgpu::BindGroup> {
        Ok(match self {
            Estimator::Occupancy { march, params, block_sums, config } => {
                let bits = bits.ok_or_else(|| Error::config("an ngp render needs the occupancy bits"))?;
                let cube = config.cube()?;
                let settings = MarchSettings {
                    training: false,
                    seed: 0,
                    step: 0,
                    capacity,
                    max_samples_per_ray: config.max_samples_per_ray,
                };
                let dt = cube.dt(config.steps_per_diagonal);
                let mp = march_params(&cube, config.occupancy_res, dt, config.contract, &settings);
                let mp = crop.map_or(mp, |c| {
                    let (lo, hi) = cube.crop_to_unit(c);
                    mp.cropped(lo, hi)
                });
                ctx.queue.write_buffer(params, 0, bytemuck::bytes_of(&mp));
                march.bind(
                    ctx,
                    &MarchBuffers {
                        params,
                        batch: b.batch,
                        rays: b.rays,
                        bits,
                        ray_ranges: b.ray_ranges,
                        block_sums,
                        samples: b.samples,
                        resume: b.resume,
                    },
                )
            }
            Estimator::Stratified { kernel, .. } => kernel.bind(
                ctx,
                &StratifiedBuffers {
                    batch: b.batch,
                    rays: b.rays,
                    ray_ranges: b.ray_ranges,
                    samples: b.samples,
                },
            ),
        })
    }

    /// Where a round's samples a ray go in the march's uniform (a buffer and byte offset),
    /// for the GPU to write; bins have no rounds. [`Estimator::bind`] sets 0: one march.
    pub fn round_samples_slot(&self) -> Option<(&wgpu::Buffer, u64)> {
        match self {
            Estimator::Occupancy { params, .. } => {
                Some((params, std::mem::offset_of!(MarchGpu, round_samples) as u64))
            }
            Estimator::Stratified { .. } => None,
        }
    }

    /// The samples of `n_rays` rays where the host knows them (bins); the march counts its own
    /// on the GPU (0).
    pub fn samples_of(&self, n_rays: u32) -> u32 {
        match self {
            Estimator::Occupancy { .. } => 0,
            Estimator::Stratified { n_samples, .. } => n_rays * n_samples,
        }
    }

    /// The samples of `n_rays` rays.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        match self {
            Estimator::Occupancy { march, .. } => march.record(pass, bind, n_rays),
            Estimator::Stratified { kernel, .. } => kernel.record(pass, bind, n_rays),
        }
    }
}
