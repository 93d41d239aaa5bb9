//! Training the ngp model: a step is one submission with no readback — rays, marching through
//! the occupancy grid into packed samples in two rounds (a few samples a ray, their densities,
//! the rays already opaque ended, then the rest of the rays still going), indirect dispatch
//! sizes from the GPU's sample counts, the density at every marched sample and the samples
//! each ray's volume rendering visits before it terminates, less those too faint to be more
//! than empty space (`NgpConfig::min_alpha`), packed anew (`kernels::visibility`; with the
//! sparsity prior, its
//! random points behind them, `kernels::sparsity`), the field forward on those,
//! volume rendering fused with the loss and its backward, the field backward, Adam — preceded
//! every 16 steps by an occupancy-grid update. With camera refinement (`NgpConfig::camera_lr`)
//! the rays are moved by their images' pose corrections before the march, and the field
//! backward goes on to the samples' positions and from them to the corrections
//! (`kernels::poses`). The ray count of a step follows the samples per
//! ray: every `ADAPT_EVERY` steps the two 16-byte batch records (marched and kept) are read
//! back (the one readback between log points; without it the ray count could not track how the
//! grid empties) and the next steps draw `samples_per_step / kept_samples_per_ray` rays; with
//! `min_alpha`, the grid's mean density is read with them, which caps it.

use std::sync::Arc;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::kernels::adam::{self, Adam, AdamGpu};
use crate::kernels::poses::{Poses, PosesBuffers, PosesGpu};
use crate::kernels::volume::{self, Background, TrainBuffers, Volume};
use crate::kernels::BatchGpu;
use crate::models::field::{MlpPairBuffers, SampleBuffers};
use crate::models::learner::StepQueue;
use crate::models::learner::{Learner, SamplesPerRay};
use crate::models::ngp::field::{FieldLayout, FieldPass, Training, TrainingBinds, TrainingBuffers};
use crate::models::ngp::sampler::{Sampler, SamplerBuffers, POINT_CHUNK};
use crate::models::ngp::NgpConfig;
use crate::models::rays::{RayBuffers, TrainingRays};
use crate::models::Checkpoint;
use crate::models::ModelConfig;
use crate::state::{OccupancyState, RayBudget, TrainState};

/// Steps between reads of the batch record that adapt the ray count.
pub const ADAPT_EVERY: u32 = 16;
/// Room for this many times the target samples, so a step whose rays run longer than the
/// last measurement still fits (the rays that do not are dropped, not truncated).
const CAPACITY_SLACK: f64 = 1.5;
/// Room for marching this many times the kept samples, in each of the two rounds: late in
/// training most occupied-cell samples lie behind surfaces (instant-ngp's fox late in a 600-s
/// lavapipe run: 16–19 kept of 61 a ray). Marching in one round, twice the room held its
/// steps to 512 rays (27.51 dB held out); four times let them reach 960, which the kept
/// samples bound (27.92 dB). Contracted captures march 125–170 samples a ray through the
/// shells: eight times let a plush in a room reach 1024 rays a step where four held 512
/// (28.38 dB held out after 600 s against 27.51).
const MARCH_ROOM: u64 = 8;

/// A step's ray count is a multiple of this: whole pixels, in whole workgroups of rays.
fn ray_granule(config: &NgpConfig) -> u32 {
    64 * config.rays_per_pixel()
}

struct Buffers {
    /// The first round's batch record, and the second's.
    batch: wgpu::Buffer,
    rest_batch: wgpu::Buffer,
    kept_batch: wgpu::Buffer,
    rays: wgpu::Buffer,
    targets: wgpu::Buffer,
    ray_ranges: wgpu::Buffer,
    loss_partials: wgpu::Buffer,
}

pub struct NgpLearner {
    ctx: Arc<GpuContext>,
    pub config: NgpConfig,
    pub field: FieldLayout,
    queue: StepQueue,
    /// What training composites behind the rays (random only for images with alpha).
    background: Background,
    params: wgpu::Buffer,
    m: wgpu::Buffer,
    v: wgpu::Buffer,
    grad: wgpu::Buffer,
    /// The occupancy grid, the march and the kept samples.
    pub sampler: Sampler,
    /// Packed samples a march has room for, and the kept set.
    capacity: u32,
    kept_capacity: u32,
    max_rays: u32,
    n_rays: u32,
    /// The last measurement of the samples a ray marched and kept.
    per_ray: Option<SamplesPerRay>,
    /// The first round's samples a ray where fixed (`set_first_round_samples`), not measured.
    first_round: Option<u32>,
    /// The alpha below which samples are empty space (`NgpConfig::skipped_alpha` at the last
    /// measurement).
    min_alpha: f32,
    buffers: Buffers,
    rays: TrainingRays,
    training: Training,
    training_binds: TrainingBinds,
    volume: Volume,
    volume_bind: wgpu::BindGroup,
    adam: Adam,
    adam_bind: wgpu::BindGroup,
    /// Camera refinement's kernel and bind group, with it.
    poses: Option<(Poses, wgpu::BindGroup)>,
    /// Only the appearance embeddings train (`freeze_field`).
    frozen: bool,
    /// Owns the buffers the bind groups above refer to.
    _keep: Vec<wgpu::Buffer>,
}

impl NgpLearner {
    /// A trainer on `cameras` with RGBA8 `images` (all of one size), continuing from `state`
    /// (and the occupancy grid of a checkpoint, if resumed). `config.cube` must be set.
    pub fn new(
        ctx: Arc<GpuContext>,
        config: NgpConfig,
        cameras: &[Camera],
        images: &[&[u8]],
        state: &TrainState,
        occupancy: Option<&OccupancyState>,
    ) -> Result<Self> {
        config.validate()?;
        let field = FieldLayout::new(&config)?;
        let n = field.params.len() as usize;
        if [state.params.len(), state.m.len(), state.v.len()].iter().any(|&l| l != n) {
            return Err(Error::config(format!(
                "state holds {} parameters, the model has {n}",
                state.params.len()
            )));
        }
        crate::models::learner::check_views(cameras, images, &ctx)?;
        if (config.appearance > 0 || field.poses > 0) && cameras.len() != config.appearance_images as usize {
            return Err(Error::config(format!(
                "the model has appearance embeddings or poses of {} images, the data {}",
                config.appearance_images,
                cameras.len()
            )));
        }
        let (geo_width, d_geo_width) = (field.geo_width() as u64, field.d_geo_width() as u64);
        // Capacity: the target samples with slack, within one storage binding of the widest
        // per-sample buffer (the colour MLP's activations).
        let binding = ctx.limits.max_storage_buffer_binding_size;
        let widest = (field.colour.acts_width().max(field.colour.dz_width()).max(field.enc_width()) as u64)
            .max(geo_width)
            * 4;
        let capacity =
            ((config.samples_per_step as f64 * CAPACITY_SLACK) as u64).min(binding / widest) as u32;
        let kept_capacity = capacity / 256 * 256;
        // The sparsity prior's points follow the rays' kept samples.
        let n_prior = config.sparsity_points();
        if kept_capacity < 1024 + n_prior {
            return Err(Error::Unsupported {
                adapter: ctx.adapter.name.clone(),
                reason: format!(
                    "its storage bindings ({binding} bytes) hold fewer than {} samples",
                    1024 + n_prior
                ),
            });
        }
        // The march's samples, encodings and density rows (the kept set's are a prefix).
        let marched_widest = (field.enc_width() as u64).max(geo_width) * 4;
        let capacity = (kept_capacity as u64 * MARCH_ROOM).min(binding / marched_widest) as u32 / 256 * 256;
        let max_rays = (kept_capacity / 2).max(ray_granule(&config));
        let m = capacity as u64;
        let s = kept_capacity as u64;
        let r = max_rays as u64;
        let e = field.enc_width() as u64;
        // Everything this trainer allocates, checked against the adapter and the host first.
        let cells = (config.occupancy_res as u64).pow(3);
        let chunk = (POINT_CHUNK as u64).min(cells);
        let wgrad_slices = s.div_ceil(256);
        let (dw, cw) = (field.density.n_params() as u64, field.colour.n_params() as u64);
        // Adam reads four values at a time: its buffers are padded.
        let param_bytes = adam::padded_len(n) as u64 * 4;
        let sizes = [
            ("marched samples (first round)", m * 32),
            ("marched samples (second round)", m * 32),
            ("second round's density rows", m * geo_width * 4),
            ("march resume entries and second round's ranges", r * 24),
            ("kept samples", s * 32),
            ("encoding", m * e * 4),
            ("encoding gradient", s * e * 4),
            ("geometry features", m * geo_width * 4),
            ("geometry gradient", s * d_geo_width * 4),
            ("colours", s * 16),
            ("colour gradient", s * 16),
            ("density gradient", s * 4),
            ("density MLP activations", s * field.density.acts_width() as u64 * 4),
            ("colour MLP activations", s * field.colour.acts_width() as u64 * 4),
            ("density MLP gradients", s * field.density.dz_width() as u64 * 4),
            ("colour MLP gradients", s * field.colour.dz_width() as u64 * 4),
            ("density weight-gradient partials", wgrad_slices * dw * 4),
            ("colour weight-gradient partials", wgrad_slices * cw * 4),
            ("rays", r * 32),
            ("targets and ray ranges", r * 44),
            ("parameters", param_bytes),
            ("gradient", param_bytes),
            ("Adam first moments", param_bytes),
            ("Adam second moments", param_bytes),
            ("occupancy points", cells * 16),
            ("occupancy density and its update", cells * 12),
            ("occupancy update's encodings", chunk * e * 4),
            ("sample position gradients", if field.poses > 0 { s * 16 } else { 0 }),
        ];
        let image_bytes = images.iter().map(|i| i.len() as u64).sum();
        crate::memory::Budget::of(&ctx).check("ngp training", &sizes, image_bytes)?;
        let storage = |label: &str, bytes: u64| ctx.storage(label, bytes);
        // Zeroed: a learner resumed at a multiple of ADAPT_EVERY reads it before any step
        // wrote it, and an empty record leaves the initial ray count.
        let batch = ctx.storage_init("batch", &[0u32; 4]);
        let kept_batch = ctx.storage_init("kept batch", &[0u32; 4]);
        let rest_batch = ctx.storage_init("rest batch", &[0u32; 4]);
        let resume = storage("march resume", r * 16);
        let rest_ranges = storage("rest ray ranges", r * 8);
        let rest_samples = storage("rest samples", m * 32);
        let rest_geo = storage("rest geo", m * geo_width * 4);
        let samples = storage("marched samples", m * 32);
        let kept_samples = storage("kept samples", s * 32);
        let kept_ranges = storage("kept ray ranges", r * 8);
        let enc = storage("enc", m * e * 4);
        let geo = storage("geo", m * geo_width * 4);
        let rgb = storage("rgb", s * 16);
        let grad = ctx.storage_init("grad", &vec![0f32; adam::padded_len(n)]);
        let density_acts = storage("density acts", s * field.density.acts_width() as u64 * 4);
        let colour_acts = storage("colour acts", s * field.colour.acts_width() as u64 * 4);
        let density_dz = storage("density dz", s * field.density.dz_width() as u64 * 4);
        let colour_dz = storage("colour dz", s * field.colour.dz_width() as u64 * 4);
        let d_sigma = storage("d_sigma", s * 4);
        let d_rgb = storage("d_rgb", s * 16);
        let d_geo = storage("d_geo", s * d_geo_width * 4);
        let d_enc = storage("d_enc", s * e * 4);
        let ray_used = storage("ray_used", r * 4);
        let d_points = (field.poses > 0).then(|| storage("d_points", s * 16));
        let buffers = Buffers {
            kept_batch,
            rays: storage("rays", r * 32),
            targets: storage("targets", r * 16),
            ray_ranges: storage("ray ranges", r * 8),
            loss_partials: storage("loss partials", volume::loss_slots(max_rays) as u64 * 4),
            batch,
            rest_batch,
        };
        let training = Training::new(&ctx, &field, kept_capacity)?;
        let (pd, pc) = training.partials_len();
        let density_partials = storage("density partials", pd * 4);
        let colour_partials = storage("colour partials", pc * 4);
        let params = ctx.storage_init("params", &adam::padded(&state.params));
        let m = ctx.storage_init("adam m", &adam::padded(&state.m));
        let v = ctx.storage_init("adam v", &adam::padded(&state.v));
        let b = &buffers;
        let rays_in = RayBuffers { batch: &b.batch, rays: &b.rays, targets: &b.targets };
        let rays = TrainingRays::new(&ctx, cameras, images, config.supersample, &rays_in)?;
        let sampler = Sampler::new(
            &ctx,
            &config,
            &field,
            cameras,
            occupancy,
            max_rays,
            &SamplerBuffers {
                batch: &b.batch,
                kept_batch: &b.kept_batch,
                rays: &b.rays,
                samples: &samples,
                ray_ranges: &b.ray_ranges,
                resume: &resume,
                rest_batch: &b.rest_batch,
                rest_ranges: &rest_ranges,
                rest_samples: &rest_samples,
                rest_geo: &rest_geo,
                kept_samples: &kept_samples,
                kept_ranges: &kept_ranges,
                enc: &enc,
                geo: &geo,
                params: &params,
                d_sigma: &d_sigma,
                d_rgb: &d_rgb,
            },
        )?;
        let training_binds = training.bind(
            &ctx,
            &field,
            &TrainingBuffers {
                mlps: MlpPairBuffers {
                    forward: SampleBuffers {
                        batch: &b.kept_batch,
                        params: &params,
                        samples: &kept_samples,
                        enc: &enc,
                        geo: &geo,
                        rgb: &rgb,
                    },
                    grad: &grad,
                    density_acts: &density_acts,
                    colour_acts: &colour_acts,
                    density_dz: &density_dz,
                    colour_dz: &colour_dz,
                    d_sigma: &d_sigma,
                    d_rgb: &d_rgb,
                    d_features: &d_geo,
                    density_partials: &density_partials,
                    colour_partials: &colour_partials,
                },
                d_enc: &d_enc,
                rays: &b.rays,
                ranges: &kept_ranges,
                d_points: d_points.as_ref(),
            },
        );
        let volume = Volume::new(&ctx, &config.volume_config(&config.cube()?), true)?;
        let volume_bind = volume.bind_train(
            &ctx,
            &TrainBuffers {
                batch: &b.kept_batch,
                ray_ranges: &kept_ranges,
                samples: &kept_samples,
                geo: &geo,
                rgb: &rgb,
                targets: &b.targets,
                d_sigma: &d_sigma,
                d_rgb: &d_rgb,
                loss_partials: &b.loss_partials,
                ray_used: &ray_used,
            },
        );
        let poses = match &d_points {
            Some(d_points) => {
                let cube = config.cube()?;
                let io = PosesGpu {
                    lo: cube.lo,
                    size: cube.size,
                    inv_size: 1.0 / cube.size,
                    offset: field.range("poses").offset,
                    n_images: field.poses,
                    contract: config.contract as u32,
                };
                let kernel = Poses::new(&ctx, &io)?;
                let bind = kernel.bind(
                    &ctx,
                    &PosesBuffers {
                        batch: &b.batch,
                        params: &params,
                        rays: &b.rays,
                        ranges: &kept_ranges,
                        samples: &kept_samples,
                        d_points,
                        grad: &grad,
                    },
                );
                Some((kernel, bind))
            }
            None => None,
        };
        let adam = Adam::new(&ctx, n as u32)?;
        let adam_bind = adam.bind(&ctx, &params, &grad, &m, &v)?;
        // A resumed run draws the rays its last measurement gave; a new one starts from a guess.
        let measured = occupancy.and_then(|o| o.measured);
        let granule = ray_granule(&config);
        let n_rays = measured.map_or_else(
            || initial_rays(&config, max_rays),
            |m| m.rays_per_step.clamp(granule, max_rays) / granule * granule,
        );
        let per_ray = measured.map(|m| m.per_ray);
        // A resumed grid's faint samples are skipped from its first step, as they were before.
        let min_alpha = occupancy.map_or(0.0, |o| config.skipped_alpha(o.mean_density()));
        sampler.set_min_alpha(&ctx, min_alpha);
        ctx.check()?;
        Ok(NgpLearner {
            background: config.training_background(rays.images_have_alpha),
            queue: StepQueue::new(state.step),
            config,
            field,
            params,
            m,
            v,
            grad: grad.clone(),
            sampler,
            capacity,
            kept_capacity,
            max_rays,
            n_rays,
            per_ray,
            first_round: None,
            min_alpha,
            buffers,
            rays,
            training,
            training_binds,
            volume,
            volume_bind,
            adam,
            adam_bind,
            poses,
            frozen: false,
            _keep: [
                samples,
                resume,
                rest_ranges,
                rest_samples,
                rest_geo,
                kept_samples,
                kept_ranges,
                enc,
                geo,
                rgb,
                grad,
                density_acts,
                colour_acts,
                density_dz,
                colour_dz,
                d_sigma,
                d_rgb,
                d_geo,
                d_enc,
                ray_used,
                density_partials,
                colour_partials,
            ]
            .into_iter()
            .chain(d_points)
            .collect(),
            ctx,
        })
    }

    /// From the next step on, only the appearance embeddings train: every other parameter
    /// (Adam and the backward passes skip them) and the occupancy grid stay as they are. A held-out view's
    /// embedding is fitted so (`appearance_fit`), where the grid's update would empty the
    /// cells its few rays do not see.
    pub fn freeze_field(&mut self) {
        self.frozen = true;
    }

    /// Fixes the first round's samples a ray (within its room) instead of deriving them from
    /// the kept samples a ray, for tests and benchmarks; None: derived again.
    #[cfg(feature = "internals")]
    pub fn set_first_round_samples(&mut self, samples: Option<u32>) {
        self.first_round = samples;
    }

    /// Packed samples a step's march has room for.
    pub fn capacity(&self) -> u32 {
        self.capacity
    }

    /// Rays the next step draws.
    pub fn n_rays(&self) -> u32 {
        self.n_rays
    }

    /// The live parameter buffer.
    pub fn params(&self) -> &wgpu::Buffer {
        &self.params
    }

    fn write_step_uniforms(&self) {
        let (c, t) = (&self.config, self.queue.step());
        self.rays.set_step(&self.ctx, c.seed, t, c.sample_from);
        let q = &self.ctx.queue;
        let record = BatchGpu { n_rays: self.n_rays, ..Default::default() };
        for batch in [&self.buffers.batch, &self.buffers.rest_batch] {
            q.write_buffer(batch, 0, bytemuck::bytes_of(&record));
        }
        let first_round = first_round_samples(self.per_ray, self.first_round, self.n_rays, self.capacity);
        self.sampler.set_step(&self.ctx, c, t, self.n_rays, first_round, self.capacity, self.kept_capacity);
        self.volume.set_train(&self.ctx, volume::TRAIN_MIN_TRANSMITTANCE, self.background, t);
        let mut groups = self.field.adam_groups(c, c.lr_at(t));
        if self.frozen {
            let embeddings = self.field.params.range("appearance").map(|r| r.offset);
            groups.retain(|g| Some(g.start) == embeddings);
        }
        self.adam
            .set(&self.ctx, &AdamGpu::at(t + 1, c.beta1, c.beta2, &groups))
            .expect("the field's groups cover its parameters");
    }

    /// One pass of the step being recorded.
    fn record_pass(&self, pass: &mut wgpu::ComputePass<'_>, which: NgpPass) {
        match which {
            // Frozen, nothing reads the field's own gradients.
            NgpPass::OccupancyUpdate
            | NgpPass::Field(
                FieldPass::ColourWeightGrad
                | FieldPass::DensityBackward
                | FieldPass::DensityWeightGrad
                | FieldPass::EncodeBackward
                | FieldPass::EncodePositions,
            )
            | NgpPass::PoseBackward
                if self.frozen => {}
            NgpPass::OccupancyUpdate => {
                self.sampler.record_update(&self.ctx, pass, self.queue.step(), self.config.seed)
            }
            NgpPass::Rays => self.rays.record(pass, self.n_rays),
            NgpPass::CorrectRays => {
                if let Some((kernel, bind)) = &self.poses {
                    kernel.record_correct(pass, bind, self.n_rays);
                }
            }
            NgpPass::PoseBackward => {
                if let Some((kernel, bind)) = &self.poses {
                    kernel.record_backward(pass, bind, self.n_rays);
                }
            }
            NgpPass::March => self.sampler.record_march(pass, self.n_rays),
            NgpPass::DispatchArgs => self.sampler.record_args(pass),
            NgpPass::MarchedDensity => self.sampler.record_marched_density(pass),
            NgpPass::EndOpaque => self.sampler.record_end_opaque(pass, self.n_rays),
            NgpPass::MarchRest => self.sampler.record_march_rest(pass, self.n_rays),
            NgpPass::RestDensity => self.sampler.record_rest_density(pass),
            NgpPass::Visibility => self.sampler.record_visibility(pass, self.n_rays),
            NgpPass::Field(f) => {
                self.training.record_pass(pass, &self.training_binds, self.sampler.args(), self.n_rays, f)
            }
            NgpPass::Volume => {
                self.volume.record_train(pass, &self.volume_bind, self.n_rays);
                self.sampler.record_prior_grad(pass);
            }
            NgpPass::Adam => self.adam.record(pass, &self.adam_bind),
        }
    }

    /// One step with every pass timed by timestamp queries (`timer` needs room for
    /// `NgpPass::ALL.len()` passes). Returns each pass's seconds, and the step's batch.
    pub fn timed_step(
        &mut self,
        timer: &mut crate::profile::PassTimer,
    ) -> Result<(Vec<(&'static str, f64)>, BatchGpu)> {
        self.finish_queue()?;
        self.write_step_uniforms();
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        for which in NgpPass::ALL {
            let timestamp_writes = Some(timer.next(which.name()));
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(which.name()),
                timestamp_writes,
            });
            self.record_pass(&mut pass, which);
        }
        timer.resolve(&mut encoder);
        self.queue.submit_and_wait(&self.ctx, encoder)?;
        let times = timer.read(&self.ctx)?;
        let batch = self.last_batch()?;
        Ok((times, batch))
    }

    /// Reads the batch record of the last step's march: (rays, packed samples of both rounds).
    pub fn last_batch(&mut self) -> Result<BatchGpu> {
        self.finish_queue()?;
        let first = self.ctx.read::<BatchGpu>(&self.buffers.batch, 0, 1)?[0];
        let rest = self.ctx.read::<BatchGpu>(&self.buffers.rest_batch, 0, 1)?[0];
        Ok(BatchGpu { n_samples: first.n_samples + rest.n_samples, ..first })
    }

    /// Reads the second round's batch record: (rays, packed samples).
    pub fn last_rest_batch(&mut self) -> Result<BatchGpu> {
        self.finish_queue()?;
        Ok(self.ctx.read::<BatchGpu>(&self.buffers.rest_batch, 0, 1)?[0])
    }

    /// Reads the record of the samples the last step trained on: (rays, kept samples).
    pub fn last_kept(&mut self) -> Result<BatchGpu> {
        self.finish_queue()?;
        Ok(self.ctx.read::<BatchGpu>(&self.buffers.kept_batch, 0, 1)?[0])
    }

    /// The last step's rays (two vec4 per ray, `last_batch().n_rays` of them), for tests.
    pub fn last_rays(&mut self) -> Result<Vec<[f32; 4]>> {
        let n = self.last_batch()?.n_rays as usize;
        self.ctx.read(&self.buffers.rays, 0, 2 * n)
    }

    /// The gradient buffer after the last step, for tests: the MLPs' weight gradients (Adam
    /// zeroes the hash grid's range once it has used it).
    pub fn last_grad(&mut self) -> Result<Vec<f32>> {
        self.finish_queue()?;
        self.ctx.read_all(&self.grad)
    }

    fn finish_queue(&mut self) -> Result<()> {
        self.queue.finish(&self.ctx)
    }

    /// The ray count for a measured step: the target samples at its kept samples per ray,
    /// within the second round's room at its samples per ray there (the first round's is
    /// sized to the rays, `first_round_samples`).
    fn adapt(&mut self, first: BatchGpu, rest: BatchGpu, kept: BatchGpu) {
        if first.n_rays == 0 {
            return;
        }
        let rays = first.n_rays as f64;
        let per_ray = SamplesPerRay {
            marched: (first.n_samples + rest.n_samples) as f64 / rays,
            kept: kept.n_samples.saturating_sub(self.sampler.n_prior()) as f64 / rays,
        };
        self.per_ray = Some(per_ray);
        let kept_per_ray = per_ray.kept.max(1.0);
        let rest_per_ray = (rest.n_samples as f64 / rays).max(1.0);
        let n = (self.config.samples_per_step as f64 / kept_per_ray)
            .min(self.capacity as f64 / (CAPACITY_SLACK * rest_per_ray));
        let granule = ray_granule(&self.config);
        self.n_rays = (n as u32).clamp(granule, self.max_rays) / granule * granule;
    }

    /// The occupancy grid's state with the last measurement, for a checkpoint.
    pub fn occupancy(&mut self) -> Result<OccupancyState> {
        self.finish_queue()?;
        let mut state = self.sampler.grid.state(&self.ctx)?;
        state.measured = self.per_ray.map(|per_ray| RayBudget { rays_per_step: self.n_rays, per_ray });
        Ok(state)
    }

    /// Parameters and Adam moments.
    pub fn state(&mut self) -> Result<TrainState> {
        let n = self.field.params.len() as usize;
        self.queue.read_state(&self.ctx, [&self.params, &self.m, &self.v], n, |v| v)
    }
}

/// The passes of an ngp step, in dispatch order (the occupancy update records nothing on the
/// steps without one).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NgpPass {
    OccupancyUpdate,
    Rays,
    /// The rays moved by their images' pose corrections (camera refinement; else nothing).
    CorrectRays,
    March,
    DispatchArgs,
    MarchedDensity,
    EndOpaque,
    MarchRest,
    RestDensity,
    Visibility,
    Field(FieldPass),
    Volume,
    /// The pose corrections' gradient (camera refinement; else nothing).
    PoseBackward,
    Adam,
}

impl NgpPass {
    pub const ALL: [NgpPass; 25] = [
        NgpPass::OccupancyUpdate,
        NgpPass::Rays,
        NgpPass::CorrectRays,
        NgpPass::March,
        NgpPass::DispatchArgs,
        NgpPass::MarchedDensity,
        NgpPass::EndOpaque,
        NgpPass::MarchRest,
        NgpPass::RestDensity,
        NgpPass::Visibility,
        NgpPass::Field(FieldPass::Encode),
        NgpPass::Field(FieldPass::DensityMlp),
        NgpPass::Field(FieldPass::Harmonics),
        NgpPass::Field(FieldPass::Appearance),
        NgpPass::Field(FieldPass::ColourMlp),
        NgpPass::Volume,
        NgpPass::Field(FieldPass::ColourBackward),
        NgpPass::Field(FieldPass::AppearanceBackward),
        NgpPass::Field(FieldPass::ColourWeightGrad),
        NgpPass::Field(FieldPass::DensityBackward),
        NgpPass::Field(FieldPass::DensityWeightGrad),
        NgpPass::Field(FieldPass::EncodeBackward),
        NgpPass::Field(FieldPass::EncodePositions),
        NgpPass::PoseBackward,
        NgpPass::Adam,
    ];

    /// Whether the pass runs over the kept samples (else over the rays or all marched ones).
    pub fn on_kept_samples(self) -> bool {
        matches!(self, NgpPass::Field(_) | NgpPass::Volume)
    }

    pub fn name(self) -> &'static str {
        match self {
            NgpPass::OccupancyUpdate => "occupancy_update",
            NgpPass::Rays => "rays",
            NgpPass::CorrectRays => "correct_rays",
            NgpPass::March => "march",
            NgpPass::DispatchArgs => "dispatch_args",
            NgpPass::MarchedDensity => "marched_density",
            NgpPass::EndOpaque => "end_opaque",
            NgpPass::MarchRest => "march_rest",
            NgpPass::RestDensity => "rest_density",
            NgpPass::Visibility => "visibility",
            NgpPass::Field(FieldPass::Encode) => "hash_grid_forward",
            NgpPass::Field(FieldPass::DensityMlp) => "density_mlp_forward",
            NgpPass::Field(FieldPass::Harmonics) => "spherical_harmonics",
            NgpPass::Field(FieldPass::Appearance) => "appearance",
            NgpPass::Field(FieldPass::ColourMlp) => "colour_mlp_forward",
            NgpPass::Volume => "volume_loss_backward",
            NgpPass::Field(FieldPass::ColourBackward) => "colour_mlp_backward",
            NgpPass::Field(FieldPass::AppearanceBackward) => "appearance_backward",
            NgpPass::Field(FieldPass::ColourWeightGrad) => "colour_weight_grad",
            NgpPass::Field(FieldPass::DensityBackward) => "density_mlp_backward",
            NgpPass::Field(FieldPass::DensityWeightGrad) => "density_weight_grad",
            NgpPass::Field(FieldPass::EncodeBackward) => "hash_grid_backward",
            NgpPass::Field(FieldPass::EncodePositions) => "hash_grid_positions",
            NgpPass::PoseBackward => "pose_backward",
            NgpPass::Adam => "adam",
        }
    }
}

/// The first round's samples a ray: `fixed`, else twice the kept samples a ray at the last
/// measurement (rounded up to 8), so that most rays end in it and the second round marches
/// few; before one, all the room gives (one round, nearly). Never more than the room holds
/// for every ray.
fn first_round_samples(per_ray: Option<SamplesPerRay>, fixed: Option<u32>, n_rays: u32, room: u32) -> u32 {
    let most = (room / n_rays.max(1)).max(1);
    let want = match (fixed, per_ray) {
        (Some(n), _) => n,
        (None, Some(p)) => ((2.0 * p.kept).ceil() as u32).max(8).next_multiple_of(8),
        (None, None) => most,
    };
    want.clamp(1, most)
}

fn initial_rays(config: &NgpConfig, max_rays: u32) -> u32 {
    // Until the first measurement: a guess of 64 samples a ray.
    let granule = ray_granule(config);
    (config.samples_per_step / 64).clamp(granule, max_rays) / granule * granule
}

impl Learner for NgpLearner {
    fn step(&mut self) -> Result<()> {
        if self.queue.step().is_multiple_of(ADAPT_EVERY) && self.queue.step() > 0 {
            self.finish_queue()?;
            let read = |b: &wgpu::Buffer| self.ctx.read::<BatchGpu>(b, 0, 1).map(|r| r[0]);
            let (first, rest, kept) = (
                read(&self.buffers.batch)?,
                read(&self.buffers.rest_batch)?,
                read(&self.buffers.kept_batch)?,
            );
            self.adapt(first, rest, kept);
            if self.config.min_alpha > 0.0 {
                // 0 until the grid's first update (since a restore, whose own mean is set).
                let mean = self.sampler.grid.read_mean(&self.ctx)?;
                if mean > 0.0 {
                    self.min_alpha = self.config.skipped_alpha(mean);
                    self.sampler.set_min_alpha(&self.ctx, self.min_alpha);
                }
            }
        }
        self.write_step_uniforms();
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("ngp train step"),
                timestamp_writes: None,
            });
            for which in NgpPass::ALL {
                self.record_pass(&mut pass, which);
            }
        }
        self.queue.submit(&self.ctx, encoder)
    }

    fn step_count(&self) -> u32 {
        self.queue.step()
    }

    fn last_loss(&mut self) -> Result<f64> {
        self.finish_queue()?;
        // The slots hold the step's loss already divided by its rays and channels (and the
        // slots past its workgroups zero).
        let partials: Vec<f32> = self.ctx.read_all(&self.buffers.loss_partials)?;
        Ok(partials.iter().map(|&v| v as f64).sum())
    }

    fn lr_at(&self, step: u32) -> f64 {
        self.config.lr_at(step)
    }

    fn rays_per_step(&self) -> f64 {
        self.n_rays as f64
    }

    fn samples_per_ray(&self) -> Option<SamplesPerRay> {
        self.per_ray
    }

    fn min_alpha(&self) -> f32 {
        self.min_alpha
    }

    fn model(&self) -> ModelConfig {
        ModelConfig::Ngp(self.config.clone())
    }

    fn field(&mut self) -> Result<(&wgpu::Buffer, Option<&wgpu::Buffer>)> {
        self.finish_queue()?;
        Ok((&self.params, Some(&self.sampler.grid.bits)))
    }

    fn checkpoint(&mut self) -> Result<Checkpoint> {
        let state = self.state()?;
        let occupancy = Some(self.occupancy()?);
        Ok(Checkpoint { model: ModelConfig::Ngp(self.config.clone()), state, occupancy, seconds: None })
    }

    fn finish(&mut self) -> Result<()> {
        self.finish_queue()
    }

    fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }
}
