//! The GPU side of the seed model's training, on the parts every model shares: a step's rays
//! (`camera_rays.wgsl`), the stratified estimator's jittered samples, the seed field
//! (`field::SeedField`: frequency encodings, its network as two generated MLPs), volume rendering
//! with the loss and its backward (`volume.wgsl`), the field's backward with split-K weight
//! gradients, and Adam. The seed's 4096 rays of 64 samples hold more activations than one
//! storage binding, so a step is cut into chunks whose gradients add up; the step is one
//! submission with no readback.

use std::sync::Arc;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::kernels::adam::{self, Adam, AdamGpu, AdamGroup};
use crate::kernels::stratified::{Stratified, StratifiedBuffers, StratifiedGpu};
use crate::kernels::volume::{self, Background, Loss, TrainBuffers, Volume, VolumeConfig};
use crate::kernels::BatchGpu;
use crate::memory::Budget;
use crate::models::field::{MlpPairBuffers, SampleBuffers};
use crate::models::learner::{check_views, Learner, StepQueue};
use crate::models::rays::{RayBuffers, TrainingRays};
use crate::models::seed::config::TrainConfig;
use crate::models::seed::field::{SeedField, SeedFieldPass, SeedTraining, SeedTrainingBinds, SIGMA_COL};
use crate::models::Checkpoint;
use crate::models::ModelConfig;
use crate::state::TrainState;

/// Most samples in one chunk: enough to fill a large GPU; smaller when the adapter's storage
/// bindings are.
const MAX_CHUNK_SAMPLES: u64 = 131_072;

/// The passes of a chunk, in dispatch order (Adam follows the last chunk).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepPass {
    Rays,
    Samples,
    Field(SeedFieldPass),
    Volume,
}

impl StepPass {
    pub const ALL: [StepPass; 10] = [
        StepPass::Rays,
        StepPass::Samples,
        StepPass::Field(SeedFieldPass::Encode),
        StepPass::Field(SeedFieldPass::DensityMlp),
        StepPass::Field(SeedFieldPass::ColourMlp),
        StepPass::Volume,
        StepPass::Field(SeedFieldPass::ColourBackward),
        StepPass::Field(SeedFieldPass::ColourWeightGrad),
        StepPass::Field(SeedFieldPass::DensityBackward),
        StepPass::Field(SeedFieldPass::DensityWeightGrad),
    ];

    pub fn name(self) -> &'static str {
        match self {
            StepPass::Rays => "rays",
            StepPass::Samples => "stratified",
            StepPass::Field(SeedFieldPass::Encode) => "frequency_encoding",
            StepPass::Field(SeedFieldPass::DensityMlp) => "density_mlp",
            StepPass::Field(SeedFieldPass::ColourMlp) => "colour_mlp",
            StepPass::Volume => "volume",
            StepPass::Field(SeedFieldPass::ColourBackward) => "colour_backward",
            StepPass::Field(SeedFieldPass::ColourWeightGrad) => "colour_weight_grad",
            StepPass::Field(SeedFieldPass::DensityBackward) => "density_backward",
            StepPass::Field(SeedFieldPass::DensityWeightGrad) => "density_weight_grad",
        }
    }
}

/// Buffers the bind groups refer to, and the few the step reads or copies itself.
struct Buffers {
    /// The live batch record: each chunk's is copied in before its passes.
    batch: wgpu::Buffer,
    /// Every chunk's batch record.
    chunk_batches: wgpu::Buffer,
    /// The chunk's loss, one slot per workgroup of rays, copied after each chunk into
    /// `step_losses`.
    loss_partials: wgpu::Buffer,
    step_losses: wgpu::Buffer,
    grad: wgpu::Buffer,
    _keep: Vec<wgpu::Buffer>,
}

pub struct SeedTrainer {
    ctx: Arc<GpuContext>,
    pub config: TrainConfig,
    pub field: SeedField,
    queue: StepQueue,
    params: wgpu::Buffer,
    m: wgpu::Buffer,
    v: wgpu::Buffer,
    chunk_list: Vec<BatchGpu>,
    loss_slots: u32,
    buffers: Buffers,
    rays: TrainingRays,
    stratified: Stratified,
    stratified_bind: wgpu::BindGroup,
    training: SeedTraining,
    training_binds: SeedTrainingBinds,
    volume: Volume,
    volume_bind: wgpu::BindGroup,
    adam: Adam,
    adam_bind: wgpu::BindGroup,
}

impl SeedTrainer {
    /// A trainer on training views `cameras` with RGBA8 `images` (one per camera, all of the
    /// cameras' size), continuing from `state` (in the network's parameter order).
    pub fn new(
        ctx: Arc<GpuContext>,
        config: TrainConfig,
        cameras: &[Camera],
        images: &[&[u8]],
        state: &TrainState,
    ) -> Result<Self> {
        config.validate()?;
        let field = SeedField::new(&config.net)?;
        check_views(cameras, images, &ctx)?;
        let n = field.net.n_params as usize;
        if state.params.len() != n || state.m.len() != n || state.v.len() != n {
            return Err(Error::config(format!(
                "state holds {} parameters, the network has {n}",
                state.params.len()
            )));
        }
        let chunk_list = plan_chunks(&config, &field, &ctx);
        let max_rays = chunk_list.iter().map(|c| c.n_rays).max().unwrap_or(1);
        let max_samples = max_rays * config.samples;
        let (s, r) = (max_samples as u64, max_rays as u64);
        let training = SeedTraining::new(&ctx, &field, max_samples)?;
        let (pd, pc) = training.partials_len();
        let loss_slots = volume::loss_slots(max_rays);
        let h = config.net.hidden as u64;
        let (d, c) = (&field.density, &field.colour);
        let p = adam::padded_len(n) as u64 * 4;
        let sizes = [
            ("rays", r * 32),
            ("targets", r * 16),
            ("ray ranges", r * 8),
            ("samples marched per ray", r * 4),
            ("samples", s * 32),
            ("position encodings", s * field.pos_stride as u64 * 4),
            ("features and direction encodings", s * field.geo_stride as u64 * 4),
            ("colours", s * 16),
            ("density MLP activations", s * d.acts_width() as u64 * 4),
            ("colour MLP activations", s * c.acts_width() as u64 * 4),
            ("density MLP gradients", s * d.dz_width() as u64 * 4),
            ("colour MLP gradients", s * c.dz_width() as u64 * 4),
            ("density gradient", s * 4),
            ("colour gradient", s * 16),
            ("feature gradient", s * h * 4),
            ("density weight-gradient partials", pd * 4),
            ("colour weight-gradient partials", pc * 4),
            ("loss partials", loss_slots as u64 * 4),
            ("step losses", chunk_list.len() as u64 * loss_slots as u64 * 4),
        ];
        let gpu_cams: Vec<_> = cameras.iter().map(|c| c.gpu()).collect();
        let fixed = [
            ("grad", p),
            ("params", p),
            ("adam m", p),
            ("adam v", p),
            ("cameras", std::mem::size_of_val(&gpu_cams[..]) as u64),
        ];
        let image_bytes = images.iter().map(|i| i.len() as u64).sum();
        Budget::of(&ctx).check("seed training", &[&sizes[..], &fixed].concat(), image_bytes)?;
        let [rays_buf, targets, ray_ranges, ray_used, samples, enc, geo, rgb, density_acts, colour_acts, density_dz, colour_dz, d_sigma, d_rgb, d_features, density_partials, colour_partials, loss_partials, step_losses] =
            sizes.map(|(label, bytes)| ctx.storage(label, bytes));
        let grad = ctx.storage_init("grad", &vec![0f32; adam::padded_len(n)]);
        let mapped = |v: &[f32]| -> Result<Vec<f32>> { Ok(adam::padded(&field.from_net_params(v)?)) };
        let params = ctx.storage_init("params", &mapped(&state.params)?);
        let m = ctx.storage_init("adam m", &mapped(&state.m)?);
        let v = ctx.storage_init("adam v", &mapped(&state.v)?);
        let batch = ctx.storage_init("batch", &[BatchGpu::default()]);
        let chunk_batches = ctx.storage_init("chunk batches", &chunk_list);
        let rays = TrainingRays::new(
            &ctx,
            cameras,
            images,
            1,
            &RayBuffers { batch: &batch, rays: &rays_buf, targets: &targets },
        )?;
        let stratified = Stratified::new(
            &ctx,
            &StratifiedGpu {
                near: config.near,
                far: config.far,
                n_samples: config.samples,
                jitter: 1,
                ..Default::default()
            },
        )?;
        let stratified_bind = stratified.bind(
            &ctx,
            &StratifiedBuffers { batch: &batch, rays: &rays_buf, ray_ranges: &ray_ranges, samples: &samples },
        );
        let training_binds = training.bind(
            &ctx,
            &MlpPairBuffers {
                forward: SampleBuffers {
                    batch: &batch,
                    params: &params,
                    samples: &samples,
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
                d_features: &d_features,
                density_partials: &density_partials,
                colour_partials: &colour_partials,
            },
        );
        // The seed's integral: ReLU density, every sample to the far bin, the loss a mean
        // over the whole step.
        let volume_config = VolumeConfig {
            activation: volume::Activation::Relu,
            loss: Loss::L2,
            sigma_col: SIGMA_COL,
            geo_stride: field.geo_stride,
            sub_rays: 1,
            distortion: 0.0,
            loss_pixels: Some(config.batch_rays),
        };
        let volume = Volume::new(&ctx, &volume_config, true)?;
        let volume_bind = volume.bind_train(
            &ctx,
            &TrainBuffers {
                batch: &batch,
                ray_ranges: &ray_ranges,
                samples: &samples,
                geo: &geo,
                rgb: &rgb,
                targets: &targets,
                d_sigma: &d_sigma,
                d_rgb: &d_rgb,
                loss_partials: &loss_partials,
                ray_used: &ray_used,
            },
        );
        let adam = Adam::new(&ctx, n as u32)?;
        let adam_bind = adam.bind(&ctx, &params, &grad, &m, &v)?;
        ctx.check()?;
        let buffers = Buffers {
            batch,
            chunk_batches,
            loss_partials,
            step_losses,
            grad,
            _keep: vec![
                targets,
                rays_buf,
                ray_ranges,
                ray_used,
                samples,
                enc,
                geo,
                rgb,
                density_acts,
                colour_acts,
                density_dz,
                colour_dz,
                d_sigma,
                d_rgb,
                d_features,
                density_partials,
                colour_partials,
            ],
        };
        Ok(SeedTrainer {
            ctx,
            config,
            field,
            queue: StepQueue::new(state.step),

            params,
            m,
            v,
            chunk_list,
            loss_slots,
            buffers,
            rays,
            stratified,
            stratified_bind,
            training,
            training_binds,
            volume,
            volume_bind,
            adam,
            adam_bind,
        })
    }

    /// Steps completed.
    pub fn step_count(&self) -> u32 {
        self.queue.step()
    }

    /// The live parameter buffer, in the field's order (what a `Renderer` reads).
    pub fn params(&self) -> &wgpu::Buffer {
        &self.params
    }

    /// How the batch is split into GPU chunks.
    pub fn chunks(&self) -> &[BatchGpu] {
        &self.chunk_list
    }

    /// Writes the uniforms of step `self.step` (they take effect at the next submit).
    fn set_step_uniforms(&self) {
        let t = self.queue.step();
        let c = &self.config;
        self.rays.set_step(&self.ctx, c.seed, t, c.sample_from);
        self.stratified.set(
            &self.ctx,
            &StratifiedGpu {
                near: c.near,
                far: c.far,
                n_samples: c.samples,
                jitter: 1,
                seed: c.seed,
                step: t,
                _pad: [0; 2],
            },
        );
        self.volume.set_train(&self.ctx, 0.0, Background::Constant([c.background; 3]), t);
        let all = AdamGroup {
            start: 0,
            end: self.field.params.len(),
            lr: c.lr_at(t),
            eps: c.eps,
            weight_decay: 0.0,
            skip_zero_grad: false,
            zero_grad: false,
        };
        let adam = AdamGpu::at(t + 1, c.beta1, c.beta2, &[all]);
        self.adam.set(&self.ctx, &adam).expect("one group over the field's parameters");
    }

    /// Before chunk `i`'s passes: its batch record into the live one.
    fn begin_chunk(&self, encoder: &mut wgpu::CommandEncoder, i: usize) {
        encoder.copy_buffer_to_buffer(&self.buffers.chunk_batches, i as u64 * 16, &self.buffers.batch, 0, 16);
    }

    /// After chunk `i`'s volume pass: its loss slots into the step's.
    fn keep_chunk_loss(&self, encoder: &mut wgpu::CommandEncoder, i: usize) {
        let bytes = self.loss_slots as u64 * 4;
        encoder.copy_buffer_to_buffer(
            &self.buffers.loss_partials,
            0,
            &self.buffers.step_losses,
            i as u64 * bytes,
            bytes,
        );
    }

    /// Queues one training step once the previous one has finished, so the queue never
    /// holds more than the step being recorded ahead of the GPU.
    pub fn step(&mut self) -> Result<()> {
        self.set_step_uniforms();
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        // The chunks' weight gradients add up from zero.
        encoder.clear_buffer(&self.buffers.grad, 0, None);
        for (i, chunk) in self.chunk_list.iter().enumerate() {
            self.begin_chunk(&mut encoder, i);
            {
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("train chunk"),
                    timestamp_writes: None,
                });
                for which in StepPass::ALL {
                    self.record_pass(&mut pass, which, chunk);
                }
            }
            self.keep_chunk_loss(&mut encoder, i);
        }
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            self.adam.record(&mut pass, &self.adam_bind);
        }
        self.queue.submit(&self.ctx, encoder)
    }

    /// One training step with every pass timed: by timestamp queries when `timer` is given
    /// (one submission), else by submitting and waiting for each pass. Returns each pass's
    /// seconds summed over the chunks, in dispatch order, Adam last.
    pub fn timed_step(
        &mut self,
        mut timer: Option<&mut crate::profile::PassTimer>,
    ) -> Result<Vec<(&'static str, f64)>> {
        self.finish()?;
        self.set_step_uniforms();
        let mut passes: Vec<(&'static str, f64)> = StepPass::ALL.iter().map(|p| (p.name(), 0.0)).collect();
        passes.push(("adam", 0.0));
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        encoder.clear_buffer(&self.buffers.grad, 0, None);
        let mut waited = Vec::new();
        let jobs: Vec<(Option<(usize, StepPass)>, &'static str)> = (0..self.chunk_list.len())
            .flat_map(|i| StepPass::ALL.map(|p| (Some((i, p)), p.name())))
            .chain([(None, "adam")])
            .collect();
        for (job, label) in jobs {
            if let Some((i, StepPass::Rays)) = job {
                self.begin_chunk(&mut encoder, i);
            }
            let t0 = std::time::Instant::now();
            {
                let timestamp_writes = timer.as_deref_mut().map(|t| t.next(label));
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some(label),
                    timestamp_writes,
                });
                match job {
                    Some((i, which)) => self.record_pass(&mut pass, which, &self.chunk_list[i]),
                    None => self.adam.record(&mut pass, &self.adam_bind),
                }
            }
            if let Some((i, StepPass::Volume)) = job {
                self.keep_chunk_loss(&mut encoder, i);
            }
            if timer.is_none() {
                let done = std::mem::replace(
                    &mut encoder,
                    self.ctx.device.create_command_encoder(&Default::default()),
                );
                self.ctx.queue.submit([done.finish()]);
                self.ctx.wait()?;
                waited.push((label, t0.elapsed().as_secs_f64()));
            }
        }
        if let Some(t) = timer.as_deref_mut() {
            t.resolve(&mut encoder);
        }
        self.queue.submit_and_wait(&self.ctx, encoder)?;
        let times = match timer {
            Some(t) => t.read(&self.ctx)?,
            None => waited,
        };
        for (label, dt) in times {
            if let Some(p) = passes.iter_mut().find(|p| p.0 == label) {
                p.1 += dt;
            }
        }
        Ok(passes)
    }

    /// One pass of a chunk (its batch record already live).
    fn record_pass(&self, pass: &mut wgpu::ComputePass<'_>, which: StepPass, chunk: &BatchGpu) {
        match which {
            StepPass::Rays => self.rays.record(pass, chunk.n_rays),
            StepPass::Samples => self.stratified.record(pass, &self.stratified_bind, chunk.n_rays),
            StepPass::Field(f) => self.training.record_pass(pass, &self.training_binds, f, chunk.n_samples),
            StepPass::Volume => self.volume.record_train(pass, &self.volume_bind, chunk.n_rays),
        }
    }

    /// Waits for every queued step.
    pub fn finish(&mut self) -> Result<()> {
        self.queue.finish(&self.ctx)
    }

    /// The MSE of the last step (reads back a few partial sums; call at log points only).
    pub fn last_loss(&mut self) -> Result<f64> {
        self.finish()?;
        let partials: Vec<f32> = self.ctx.read_all(&self.buffers.step_losses)?;
        Ok(partials.iter().map(|&v| v as f64).sum())
    }

    /// The gradient of the last step, in the network's order (for tests and diagnostics).
    pub fn last_grad(&mut self) -> Result<Vec<f32>> {
        self.finish()?;
        let grad = self.ctx.read(&self.buffers.grad, 0, self.field.params.len() as usize)?;
        Ok(self.field.to_net_params(&grad))
    }

    /// Parameters and Adam's moments, in the network's order (a seed checkpoint's).
    pub fn state(&mut self) -> Result<TrainState> {
        let n = self.field.params.len() as usize;
        let field = &self.field;
        self.queue.read_state(&self.ctx, [&self.params, &self.m, &self.v], n, |v| field.to_net_params(&v))
    }
}

impl Learner for SeedTrainer {
    fn step(&mut self) -> Result<()> {
        SeedTrainer::step(self)
    }
    fn step_count(&self) -> u32 {
        SeedTrainer::step_count(self)
    }
    fn last_loss(&mut self) -> Result<f64> {
        SeedTrainer::last_loss(self)
    }
    fn lr_at(&self, step: u32) -> f64 {
        self.config.lr_at(step)
    }
    fn rays_per_step(&self) -> f64 {
        self.config.batch_rays as f64
    }
    fn model(&self) -> ModelConfig {
        ModelConfig::Seed(self.config.clone())
    }
    fn field(&mut self) -> Result<(&wgpu::Buffer, Option<&wgpu::Buffer>)> {
        SeedTrainer::finish(self)?;
        Ok((&self.params, None))
    }
    fn checkpoint(&mut self) -> Result<Checkpoint> {
        let state = self.state()?;
        Ok(Checkpoint {
            model: ModelConfig::Seed(self.config.clone()),
            state,
            occupancy: None,
            seconds: None,
        })
    }
    fn finish(&mut self) -> Result<()> {
        SeedTrainer::finish(self)
    }
    fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }
}

/// Chunks of equal size (the last may be shorter) covering the batch, each small enough that
/// its largest per-sample buffer fits one storage binding.
fn plan_chunks(config: &TrainConfig, field: &SeedField, ctx: &GpuContext) -> Vec<BatchGpu> {
    let binding = ctx.limits.max_storage_buffer_binding_size;
    // A sample's row in the widest per-sample buffer: activations, their gradients, encodings.
    let (d, c) = (&field.density, &field.colour);
    let widest =
        [d.acts_width(), d.dz_width(), c.acts_width(), c.dz_width(), field.geo_stride, field.pos_stride, 8];
    let row_bytes = *widest.iter().max().expect("rows") as u64 * 4;
    // The weight-gradient partial sums (one parameter block per slice of 256) must fit too.
    let slices = (binding / (d.n_params().max(c.n_params()) as u64 * 4)).max(1);
    let fit = (binding / row_bytes).min(slices * 256).min(MAX_CHUNK_SAMPLES);
    let mut chunk_rays = ((fit / config.samples as u64) as u32).max(1);
    if config.chunk_rays > 0 {
        chunk_rays = chunk_rays.min(config.chunk_rays);
    }
    let n_chunks = config.batch_rays.div_ceil(chunk_rays);
    let chunk_rays = config.batch_rays.div_ceil(n_chunks);
    (0..n_chunks)
        .map(|i| {
            let first_ray = i * chunk_rays;
            let n_rays = chunk_rays.min(config.batch_rays - first_ray);
            BatchGpu { n_rays, n_samples: n_rays * config.samples, n_points: 0, first_ray }
        })
        .collect()
}
