//! The GPU side of training: every buffer of a step, and a step as one fixed sequence of
//! dispatches (per chunk: rays, encoding, fused MLP forward, compositing, loss, compositing
//! backward, fused MLP backward, split-K weight gradients; then Adam) with no readback.

use std::sync::Arc;

use crate::camera::Camera;
use crate::checkpoint::Checkpoint;
use crate::config::{SampleFrom, TrainConfig};
use crate::error::{Error, Result};
use crate::gpu::{GpuContext, UniformSlots};
use crate::kernels::adam::{self, Adam, AdamGpu, AdamGroup};
use crate::kernels::composite::{Composite, CompositeBuffers};
use crate::kernels::encode::Encode;
use crate::kernels::loss::{Loss, LossBuffers};
use crate::kernels::mlp_backward::{BackwardBuffers, MlpBackward};
use crate::kernels::mlp_forward::{net_uniform, ForwardBuffers, MlpForward};
use crate::kernels::rays::{upload_images, Rays, RaysBuffers, SamplingGpu, ALL_IMAGES};
use crate::kernels::weight_grad::{WeightGrad, WeightGradBuffers, SLICE_ROWS};
use crate::kernels::ChunkGpu;
use crate::memory::Budget;
use crate::model::ModelConfig;
use crate::network::NetLayout;
use crate::renderer::{RenderSettings, RenderedView, Renderer};
use crate::rng;
use crate::seed_field::SeedField;
use crate::training::Learner;

/// Most samples in one chunk: enough to fill a large GPU; smaller when the adapter's storage
/// bindings are.
const MAX_CHUNK_SAMPLES: u64 = 131_072;

/// What a checkpoint holds of a run besides its configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainState {
    /// Steps completed.
    pub step: u32,
    /// The parameter vector (the model's `ParamLayout` says which range is what).
    pub params: Vec<f32>,
    /// Adam's first moments, one per parameter.
    pub m: Vec<f32>,
    /// Adam's second moments, one per parameter.
    pub v: Vec<f32>,
}

impl TrainState {
    /// Step 0 of the seed model: Glorot-initialised parameters from the configuration's seed
    /// (any model: [`ModelConfig::initial_state`](crate::ModelConfig::initial_state)).
    pub fn initial(config: &TrainConfig) -> Result<Self> {
        let layout = config.net.layout()?;
        let n = layout.n_params as usize;
        Ok(TrainState {
            step: 0,
            params: layout.init_params(config.seed as u64),
            m: vec![0.0; n],
            v: vec![0.0; n],
        })
    }
}

/// The buffers of one chunk of a training step.
struct StepBuffers {
    cameras: wgpu::Buffer,
    rays: wgpu::Buffer,
    ts: wgpu::Buffer,
    targets: wgpu::Buffer,
    enc: wgpu::Buffer,
    acts: wgpu::Buffer,
    field: wgpu::Buffer,
    d_field: wgpu::Buffer,
    dz: wgpu::Buffer,
    color: wgpu::Buffer,
    depth: wgpu::Buffer,
    d_color: wgpu::Buffer,
    loss_partials: wgpu::Buffer,
    wgrad_partials: wgpu::Buffer,
    grad: wgpu::Buffer,
}

struct Kernels {
    rays: Rays,
    encode: Encode,
    forward: MlpForward,
    backward: MlpBackward,
    wgrad: WeightGrad,
    composite: Composite,
    loss: Loss,
    adam: Adam,
}

struct Binds {
    rays: wgpu::BindGroup,
    encode: wgpu::BindGroup,
    forward: wgpu::BindGroup,
    backward: wgpu::BindGroup,
    wgrad: crate::kernels::weight_grad::WeightGradBinds,
    composite: wgpu::BindGroup,
    loss: wgpu::BindGroup,
    adam: wgpu::BindGroup,
}

pub struct Trainer {
    ctx: Arc<GpuContext>,
    pub config: TrainConfig,
    pub layout: NetLayout,
    step: u32,
    n_images: u32,
    params: wgpu::Buffer,
    m: wgpu::Buffer,
    v: wgpu::Buffer,
    sampling: wgpu::Buffer,
    chunks: UniformSlots<ChunkGpu>,
    chunk_list: Vec<ChunkGpu>,
    buffers: StepBuffers,
    kernels: Kernels,
    binds: Binds,
    in_flight: Option<wgpu::SubmissionIndex>,
}

impl Trainer {
    /// A trainer on training views `cameras` with RGBA8 `images` (one per camera, all of the
    /// cameras' size), continuing from `state`.
    pub fn new(
        ctx: Arc<GpuContext>,
        config: TrainConfig,
        cameras: &[Camera],
        images: &[&[u8]],
        state: &TrainState,
    ) -> Result<Self> {
        config.validate()?;
        let layout = config.net.layout()?;
        check_views(cameras, images, &ctx)?;
        let n = layout.n_params as usize;
        if state.params.len() != n || state.m.len() != n || state.v.len() != n {
            return Err(Error::config(format!(
                "state holds {} parameters, the network has {n}",
                state.params.len()
            )));
        }
        let chunk_list = plan_chunks(&config, &layout, &ctx);
        let max_rays = chunk_list.iter().map(|c| c.n_rays).max().unwrap_or(1);
        let max_samples = max_rays * config.samples;
        let s = max_samples as u64;
        let r = max_rays as u64;

        let kernels = Kernels {
            rays: Rays::new(&ctx)?,
            encode: Encode::new(&ctx, &layout, config.samples)?,
            forward: MlpForward::new(&ctx, &layout)?,
            backward: MlpBackward::new(&ctx, &layout)?,
            wgrad: WeightGrad::new(&ctx, &layout, max_samples)?,
            composite: Composite::new(&ctx, config.samples, config.background)?,
            loss: Loss::new(&ctx, config.batch_rays, max_rays)?,
            adam: Adam::new(&ctx, layout.n_params)?,
        };
        let gpu_cams: Vec<_> = cameras.iter().map(|c| c.gpu()).collect();
        let p = adam::padded_len(n) as u64 * 4;
        let sizes = [
            ("rays", r * 32),
            ("ts", s * 4),
            ("targets", r * 16),
            ("enc", s * layout.enc_stride as u64 * 4),
            ("acts", s * layout.acts_stride as u64 * 4),
            ("field", s * 16),
            ("d_field", s * 16),
            ("dz", s * layout.dz_stride as u64 * 4),
            ("color", r * 16),
            ("depth", r * 4),
            ("d_color", r * 16),
            ("loss partials", chunk_list.len() as u64 * kernels.loss.groups_per_chunk as u64 * 4),
            ("weight-gradient partials", kernels.wgrad.partials_len() * 4),
            ("grad", p),
        ];
        let fixed = [
            ("params", p),
            ("adam m", p),
            ("adam v", p),
            ("cameras", std::mem::size_of_val(&gpu_cams[..]) as u64),
        ];
        let image_bytes = images.iter().map(|i| i.len() as u64).sum();
        Budget::of(&ctx).check("seed training", &[&sizes[..], &fixed].concat(), image_bytes)?;
        let [rays, ts, targets, enc, acts, field, d_field, dz, color, depth, d_color, loss_partials, wgrad_partials, grad] =
            sizes.map(|(label, bytes)| ctx.storage(label, bytes));
        let buffers = StepBuffers {
            cameras: ctx.storage_init("cameras", &gpu_cams),
            rays,
            ts,
            targets,
            enc,
            acts,
            field,
            d_field,
            dz,
            color,
            depth,
            d_color,
            loss_partials,
            wgrad_partials,
            grad,
        };
        let params = ctx.storage_init("params", &adam::padded(&state.params));
        let m = ctx.storage_init("adam m", &adam::padded(&state.m));
        let v = ctx.storage_init("adam v", &adam::padded(&state.v));
        let sampling = ctx.uniform_init("sampling", &SamplingGpu::default());
        let chunks = UniformSlots::new(&ctx, "chunks", &chunk_list);
        let images_view = upload_images(&ctx, cameras[0].width, cameras[0].height, images);
        let net = net_uniform(&ctx, &layout);
        let b = &buffers;
        let binds = Binds {
            rays: kernels.rays.bind(
                &ctx,
                &RaysBuffers {
                    sampling: &sampling,
                    chunks: &chunks,
                    cameras: &b.cameras,
                    rays: &b.rays,
                    ts: &b.ts,
                    images: &images_view,
                    targets: &b.targets,
                },
            ),
            encode: kernels.encode.bind(&ctx, &chunks, &b.rays, &b.ts, &b.enc),
            forward: kernels.forward.bind(
                &ctx,
                &ForwardBuffers {
                    net: &net,
                    chunks: &chunks,
                    params: &params,
                    enc: &b.enc,
                    acts: &b.acts,
                    out: &b.field,
                },
            ),
            backward: kernels.backward.bind(
                &ctx,
                &BackwardBuffers {
                    net: &net,
                    chunks: &chunks,
                    params: &params,
                    acts: &b.acts,
                    out: &b.field,
                    d_out: &b.d_field,
                    dz: &b.dz,
                },
            ),
            wgrad: kernels.wgrad.bind(
                &ctx,
                &WeightGradBuffers {
                    net: &net,
                    chunks: &chunks,
                    acts: &b.acts,
                    enc: &b.enc,
                    dz: &b.dz,
                    partials: &b.wgrad_partials,
                    grad: &b.grad,
                },
            ),
            composite: kernels.composite.bind(
                &ctx,
                &CompositeBuffers {
                    chunks: &chunks,
                    field: &b.field,
                    ts: &b.ts,
                    rays: &b.rays,
                    color: &b.color,
                    depth: &b.depth,
                    d_color: &b.d_color,
                    d_field: &b.d_field,
                },
            ),
            loss: kernels.loss.bind(
                &ctx,
                &LossBuffers {
                    chunks: &chunks,
                    color: &b.color,
                    targets: &b.targets,
                    d_color: &b.d_color,
                    partials: &b.loss_partials,
                },
            ),
            adam: kernels.adam.bind(&ctx, &params, &b.grad, &m, &v)?,
        };
        ctx.check()?;
        Ok(Trainer {
            ctx,
            config,
            layout,
            step: state.step,
            n_images: cameras.len() as u32,
            params,
            m,
            v,
            sampling,
            chunks,
            chunk_list,
            buffers,
            kernels,
            binds,
            in_flight: None,
        })
    }

    /// Steps completed.
    pub fn step_count(&self) -> u32 {
        self.step
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// The live parameter buffer (what a `Renderer` reads).
    pub fn params(&self) -> &wgpu::Buffer {
        &self.params
    }

    /// How the batch is split into GPU chunks.
    pub fn chunks(&self) -> &[ChunkGpu] {
        &self.chunk_list
    }

    /// Writes the uniforms of step `self.step` (they take effect at the next submit).
    fn set_step_uniforms(&self) {
        let t = self.step;
        let c = &self.config;
        let image = match c.sample_from {
            SampleFrom::Single => rng::step_image(c.seed, t, self.n_images),
            SampleFrom::All => ALL_IMAGES,
        };
        let sampling = SamplingGpu {
            near: c.near,
            far: c.far,
            n_samples: c.samples,
            seed: c.seed,
            step: t,
            image,
            key: rng::step_key(c.seed, t),
            n_images: self.n_images,
        };
        self.ctx.queue.write_buffer(&self.sampling, 0, bytemuck::bytes_of(&sampling));
        let all = AdamGroup {
            start: 0,
            end: self.layout.n_params,
            lr: c.lr_at(t),
            eps: c.eps,
            weight_decay: 0.0,
            skip_zero_grad: false,
            zero_grad: false,
        };
        let adam = AdamGpu::at(t + 1, c.beta1, c.beta2, &[all]);
        self.kernels.adam.set(&self.ctx, &adam).expect("one group over the network's parameters");
    }

    /// Queues one training step. At most two steps are in flight: this waits for the one
    /// before the previous, so the queue cannot grow without bound.
    pub fn step(&mut self) -> Result<()> {
        self.set_step_uniforms();
        let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("train step"),
                timestamp_writes: None,
            });
            for (i, chunk) in self.chunk_list.iter().enumerate() {
                for which in StepPass::ALL {
                    self.record_pass(&mut pass, which, self.chunks.offset(i), chunk);
                }
            }
            self.kernels.adam.record(&mut pass, &self.binds.adam);
        }
        if let Some(prev) = self.in_flight.take() {
            self.ctx
                .device
                .poll(wgpu::PollType::Wait { submission_index: Some(prev), timeout: None })
                .map_err(|e| Error::Gpu(format!("waiting for step {}: {e}", self.step)))?;
        }
        self.in_flight = Some(self.ctx.queue.submit([encoder.finish()]));
        self.step += 1;
        self.ctx.check()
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
        let mut waited = Vec::new();
        let jobs: Vec<(Option<(usize, StepPass)>, &'static str)> = self
            .chunk_list
            .iter()
            .enumerate()
            .flat_map(|(i, _)| StepPass::ALL.map(|p| (Some((i, p)), p.name())))
            .chain([(None, "adam")])
            .collect();
        for (job, label) in jobs {
            let t0 = std::time::Instant::now();
            {
                let timestamp_writes = timer.as_deref_mut().map(|t| t.next(label));
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some(label),
                    timestamp_writes,
                });
                match job {
                    Some((i, which)) => {
                        self.record_pass(&mut pass, which, self.chunks.offset(i), &self.chunk_list[i])
                    }
                    None => self.kernels.adam.record(&mut pass, &self.binds.adam),
                }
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
        self.ctx.queue.submit([encoder.finish()]);
        self.ctx.wait()?;
        let times = match timer {
            Some(t) => t.read(&self.ctx)?,
            None => waited,
        };
        for (label, dt) in times {
            if let Some(p) = passes.iter_mut().find(|p| p.0 == label) {
                p.1 += dt;
            }
        }
        self.step += 1;
        Ok(passes)
    }

    /// One pass of a chunk.
    fn record_pass(&self, pass: &mut wgpu::ComputePass<'_>, which: StepPass, off: u32, chunk: &ChunkGpu) {
        let (k, b) = (&self.kernels, &self.binds);
        match which {
            StepPass::Rays => k.rays.record(pass, &b.rays, off, chunk.n_rays),
            StepPass::Encode => k.encode.record(pass, &b.encode, off, chunk.n_samples),
            StepPass::MlpForward => k.forward.record(pass, &b.forward, off, chunk.n_samples),
            StepPass::CompositeForward => k.composite.forward(pass, &b.composite, off, chunk.n_rays),
            StepPass::Loss => k.loss.record(pass, &b.loss, off),
            StepPass::CompositeBackward => k.composite.backward(pass, &b.composite, off, chunk.n_rays),
            StepPass::MlpBackward => k.backward.record(pass, &b.backward, off, chunk.n_samples),
            StepPass::WeightGrad => k.wgrad.record_partials(pass, &b.wgrad, off),
            StepPass::GradReduce => k.wgrad.record_reduce(pass, &b.wgrad, off),
        }
    }

    /// Waits for every queued step.
    pub fn finish(&mut self) -> Result<()> {
        self.in_flight = None;
        self.ctx.wait()
    }

    /// The MSE of the last step (reads back a few partial sums; call at log points only).
    pub fn last_loss(&mut self) -> Result<f64> {
        self.finish()?;
        let partials: Vec<f32> = self.ctx.read_all(&self.buffers.loss_partials)?;
        let sum: f64 = partials.iter().map(|&v| v as f64).sum();
        Ok(sum / (3.0 * self.config.batch_rays as f64))
    }

    /// The gradient of the last step (for tests and diagnostics).
    pub fn last_grad(&mut self) -> Result<Vec<f32>> {
        self.finish()?;
        self.ctx.read(&self.buffers.grad, 0, self.layout.n_params as usize)
    }

    /// Parameters and optimiser state, for a checkpoint.
    pub fn state(&mut self) -> Result<TrainState> {
        self.finish()?;
        // The buffers hold Adam's padding past the parameters.
        let n = self.layout.n_params as usize;
        Ok(TrainState {
            step: self.step,
            params: self.ctx.read(&self.params, 0, n)?,
            m: self.ctx.read(&self.m, 0, n)?,
            v: self.ctx.read(&self.v, 0, n)?,
        })
    }
}

/// The seed model as the training loop drives it: its trainer, and the renderer of every
/// model with the seed's field, whose parameters are mapped from the network's for each
/// render.
pub struct SeedLearner {
    pub trainer: Trainer,
    pub renderer: Renderer,
    field: SeedField,
    field_params: wgpu::Buffer,
}

impl SeedLearner {
    /// A trainer on the training views and a renderer at the training configuration's integral.
    pub fn new(
        ctx: Arc<GpuContext>,
        config: TrainConfig,
        cameras: &[Camera],
        images: &[&[u8]],
        state: &TrainState,
    ) -> Result<Self> {
        let trainer = Trainer::new(ctx.clone(), config.clone(), cameras, images, state)?;
        let renderer = Renderer::seed(ctx.clone(), &config.net, &RenderSettings::of(&config))?;
        let field = SeedField::new(&config.net)?;
        let field_params = ctx.storage("seed field params", field.params.len() as u64 * 4);
        Ok(SeedLearner { trainer, renderer, field, field_params })
    }
}

impl Learner for SeedLearner {
    fn step(&mut self) -> Result<()> {
        self.trainer.step()
    }
    fn step_count(&self) -> u32 {
        self.trainer.step_count()
    }
    fn last_loss(&mut self) -> Result<f64> {
        self.trainer.last_loss()
    }
    fn lr_at(&self, step: u32) -> f64 {
        self.trainer.config.lr_at(step)
    }
    fn rays_per_step(&self) -> f64 {
        self.trainer.config.batch_rays as f64
    }
    fn render(&mut self, camera: &Camera) -> Result<RenderedView> {
        let ctx = &self.trainer.ctx;
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        self.field.record_from_net_params(&mut encoder, self.trainer.params(), &self.field_params);
        ctx.queue.submit([encoder.finish()]);
        self.renderer.render(&self.field_params, None, camera, &mut |_, _| {})
    }
    fn checkpoint(&mut self) -> Result<Checkpoint> {
        let state = self.trainer.state()?;
        Ok(Checkpoint { model: ModelConfig::Seed(self.trainer.config.clone()), state, occupancy: None })
    }
    fn finish(&mut self) -> Result<()> {
        self.trainer.finish()
    }
}

/// The passes of a chunk, in dispatch order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepPass {
    Rays,
    Encode,
    MlpForward,
    CompositeForward,
    Loss,
    CompositeBackward,
    MlpBackward,
    WeightGrad,
    GradReduce,
}

impl StepPass {
    pub const ALL: [StepPass; 9] = [
        StepPass::Rays,
        StepPass::Encode,
        StepPass::MlpForward,
        StepPass::CompositeForward,
        StepPass::Loss,
        StepPass::CompositeBackward,
        StepPass::MlpBackward,
        StepPass::WeightGrad,
        StepPass::GradReduce,
    ];

    pub fn name(self) -> &'static str {
        match self {
            StepPass::Rays => "rays",
            StepPass::Encode => "encode",
            StepPass::MlpForward => "mlp_forward",
            StepPass::CompositeForward => "composite_forward",
            StepPass::Loss => "loss",
            StepPass::CompositeBackward => "composite_backward",
            StepPass::MlpBackward => "mlp_backward",
            StepPass::WeightGrad => "weight_grad",
            StepPass::GradReduce => "grad_reduce",
        }
    }
}

/// Chunks of equal size (the last may be shorter) covering the batch, each small enough that
/// its largest per-sample buffer fits one storage binding.
fn plan_chunks(config: &TrainConfig, layout: &NetLayout, ctx: &GpuContext) -> Vec<ChunkGpu> {
    let binding = ctx.limits.max_storage_buffer_binding_size;
    // A sample's row in the widest per-sample buffer: activations, their gradients or encodings.
    let row_bytes = layout.acts_stride.max(layout.dz_stride).max(layout.enc_stride) as u64 * 4;
    // The weight-gradient partial sums (one parameter vector per slice) must fit too.
    let slices = (binding / (layout.n_params as u64 * 4)).max(1);
    let fit = (binding / row_bytes).min(slices * SLICE_ROWS as u64).min(MAX_CHUNK_SAMPLES);
    let mut chunk_rays = ((fit / config.samples as u64) as u32).max(1);
    if config.chunk_rays > 0 {
        chunk_rays = chunk_rays.min(config.chunk_rays);
    }
    let n_chunks = config.batch_rays.div_ceil(chunk_rays);
    let chunk_rays = config.batch_rays.div_ceil(n_chunks);
    (0..n_chunks)
        .map(|i| {
            let ray_offset = i * chunk_rays;
            let n_rays = chunk_rays.min(config.batch_rays - ray_offset);
            ChunkGpu { ray_offset, n_rays, n_samples: n_rays * config.samples, index: i }
        })
        .collect()
}

pub(crate) fn check_views(cameras: &[Camera], images: &[&[u8]], ctx: &GpuContext) -> Result<()> {
    let first = cameras.first().ok_or_else(|| Error::config("no training views"))?;
    if images.len() != cameras.len() {
        return Err(Error::config(format!("{} training cameras but {} images", cameras.len(), images.len())));
    }
    for (c, img) in cameras.iter().zip(images) {
        if c.width != first.width || c.height != first.height {
            return Err(Error::config("training views must share one image size"));
        }
        if img.len() as u64 != c.pixel_count() * 4 {
            return Err(Error::config(format!(
                "a training image holds {} bytes, its camera needs {}x{}x4",
                img.len(),
                c.width,
                c.height
            )));
        }
    }
    check_texture_limits(cameras.len(), first.width, first.height, &ctx.limits, &ctx.adapter.name)
}

/// The training images live in one texture array: its layers and size bound the views.
fn check_texture_limits(
    views: usize,
    width: u32,
    height: u32,
    l: &wgpu::Limits,
    adapter: &str,
) -> Result<()> {
    let side = l.max_texture_dimension_2d;
    if views as u64 > l.max_texture_array_layers as u64 {
        return Err(Error::Unsupported {
            adapter: adapter.into(),
            reason: format!(
                "{views} training images exceed its {} texture-array layers: train on at most {} \
                 views (drop images from the dataset's train split, or use a smaller dataset)",
                l.max_texture_array_layers, l.max_texture_array_layers
            ),
        });
    }
    if width > side || height > side {
        return Err(Error::Unsupported {
            adapter: adapter.into(),
            reason: format!(
                "training images of {width}x{height} exceed its {side}x{side} textures: downscale the \
                 dataset's images to at most {side} pixels a side"
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn too_many_views_for_a_fake_limit_are_refused_with_a_way_out() {
        let limits =
            wgpu::Limits { max_texture_array_layers: 4, max_texture_dimension_2d: 64, ..Default::default() };
        assert!(super::check_texture_limits(4, 64, 64, &limits, "fake").is_ok());
        let e = super::check_texture_limits(5, 8, 8, &limits, "fake").unwrap_err().to_string();
        assert!(
            e.contains("5 training images exceed its 4 texture-array layers") && e.contains("at most 4"),
            "{e}"
        );
        let e = super::check_texture_limits(1, 65, 8, &limits, "fake").unwrap_err().to_string();
        assert!(e.contains("65x8") && e.contains("downscale"), "{e}");
    }
}
