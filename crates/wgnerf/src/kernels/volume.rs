//! Host side of `shaders/volume.wgsl`: volume rendering over packed ray ranges with early
//! termination, as the fused training pass (forward, loss, backward) and the render pass.

use crate::error::{Error, Result};
use crate::gpu::{Binding, GpuContext, Kernel, Requirements};
#[cfg(feature = "internals")]
use crate::kernels::dispatch_args::{Count, DispatchArgs};
use crate::kernels::whole;

/// Pixels per workgroup (one invocation each); the indirect dispatches use
/// `DispatchArgs::offset(Count::Rays, GROUP)`, a workgroup per `GROUP` rays (so past the
/// pixels when a pixel has several rays).
pub const GROUP: u32 = 64;

/// Storage buffers the training entry binds: more than `Requirements::minimum()`, so
/// `Volume::new` checks the adapter for them when training (render binds 8).
pub const TRAIN_STORAGE_BUFFERS: u32 = 10;

/// Rays a pixel may have (`VolumeConfig::sub_rays`); mirrors the shader's `MAX_SUB_RAYS`.
pub const MAX_SUB_RAYS: u32 = 16;

/// The exp activation's derivative is taken at sigma_hat clamped to ±this (instant-ngp's),
/// so that one huge sigma_hat cannot blow up its gradient; mirrors the shader's constant.
pub const SIGMA_HAT_CLAMP: f32 = 15.0;

/// instant-ngp's termination threshold for training.
pub const TRAIN_MIN_TRANSMITTANCE: f32 = 1e-4;

/// A background grey level: in [0, 1], the colours training fits.
pub fn check_background(background: f32) -> Result<()> {
    if !(0.0..=1.0).contains(&background) {
        return Err(Error::setting("background", format!("{background} must be a grey level in [0, 1]")));
    }
    Ok(())
}

/// The density activation: sigma = act(sigma_hat).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// instant-ngp's; its derivative is taken at sigma_hat within ±`SIGMA_HAT_CLAMP`.
    Exp = 0,
    /// The seed model's.
    Relu = 1,
}

/// The photometric loss, either way a mean over the batch's pixels and 3 channels (pixels
/// with a dropped ray count in the mean but add nothing).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Loss {
    /// (C - target)^2.
    L2,
    /// instant-ngp's Huber: d^2 / (2 delta) for |d| <= delta, |d| - delta / 2 beyond.
    Huber { delta: f32 },
}

impl Loss {
    fn index(self) -> u32 {
        match self {
            Loss::L2 => 0,
            Loss::Huber { .. } => 1,
        }
    }

    fn delta(self) -> f32 {
        match self {
            Loss::L2 => 1.0,
            Loss::Huber { delta } => delta,
        }
    }
}

/// What lies behind the scene in training.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Background {
    Constant([f32; 3]),
    /// `rng::background(seed, step, pixel)` per pixel and step.
    Random {
        seed: u32,
    },
}

/// What a `Volume` is built for: fixed for its pipelines.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VolumeConfig {
    pub activation: Activation,
    pub loss: Loss,
    /// Where sigma_hat is in the field's `geo` rows: column `sigma_col` of rows of
    /// `geo_stride` floats.
    pub sigma_col: u32,
    pub geo_stride: u32,
    /// Rays a pixel has, consecutive in the batch (1 to `MAX_SUB_RAYS`): a pixel's colour
    /// is their mean.
    pub sub_rays: u32,
    /// Training: the weight of the distortion loss per unit of t (so a weight relative to
    /// the scene's size divided by it), averaged over the rays; 0 for none.
    pub distortion: f32,
    /// Training: the pixels the photometric loss is a mean over, when a step is cut into
    /// batches (the seed's chunks); `None`: the batch's. The distortion loss stays a mean over
    /// the batch's rays.
    pub loss_pixels: Option<u32>,
}

/// Mirrors `struct Volume` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct VolumeGpu {
    pub sigma_col: u32,
    pub geo_stride: u32,
    pub min_transmittance: f32,
    pub huber_delta: f32,
    pub background: [f32; 4],
    pub random_background: u32,
    pub seed: u32,
    pub step: u32,
    pub sub_rays: u32,
    pub distortion: f32,
    pub loss_pixels: u32,
    pub min_tau: f32,
    pub _pad: u32,
}

/// Buffers of the training entry; sample arrays are indexed by packed sample, ray arrays by
/// the batch's ray.
pub struct TrainBuffers<'a> {
    /// `Batch` (n_rays is read).
    pub batch: &'a wgpu::Buffer,
    /// `(first, count)` per ray, `first = u32::MAX` for a dropped ray.
    pub ray_ranges: &'a wgpu::Buffer,
    /// `(u, t), (dir, dt)` per sample.
    pub samples: &'a wgpu::Buffer,
    pub geo: &'a wgpu::Buffer,
    /// Sigmoid RGB in xyz per sample.
    pub rgb: &'a wgpu::Buffer,
    /// Straight RGBA per pixel (alpha = coverage).
    pub targets: &'a wgpu::Buffer,
    /// Written: dL/dsigma_hat per sample of every ray (0 behind termination).
    pub d_sigma: &'a wgpu::Buffer,
    /// Written: dL/drgb (xyz, w = 0) per sample of every ray.
    pub d_rgb: &'a wgpu::Buffer,
    /// Written: every slot (at least `loss_slots(max_rays)`); their sum is the batch's loss.
    pub loss_partials: &'a wgpu::Buffer,
    /// Written: per ray, the samples marched before termination (0 for the rays of a pixel
    /// with a dropped ray).
    pub ray_used: &'a wgpu::Buffer,
}

/// Buffers of the render entry.
pub struct RenderBuffers<'a> {
    pub batch: &'a wgpu::Buffer,
    pub ray_ranges: &'a wgpu::Buffer,
    pub samples: &'a wgpu::Buffer,
    pub geo: &'a wgpu::Buffer,
    pub rgb: &'a wgpu::Buffer,
    /// `(o, |d|), (d, 0)` per ray.
    pub rays: &'a wgpu::Buffer,
    /// Written: (rgb on the background, opacity) per pixel.
    pub color: &'a wgpu::Buffer,
    /// Written: expected z-depth `sum_i w_i t_i / |d|` per pixel, its rays' mean (0 where
    /// nothing was hit).
    pub depth: &'a wgpu::Buffer,
}

/// Buffers of a render's rounds: `render_round`'s, then `render_finish`'s.
pub struct RoundBuffers<'a> {
    pub batch: &'a wgpu::Buffer,
    pub ray_ranges: &'a wgpu::Buffer,
    pub samples: &'a wgpu::Buffer,
    pub geo: &'a wgpu::Buffer,
    pub rgb: &'a wgpu::Buffer,
    /// Per ray `(fg, optical depth), (depth_t, 0, 0, 0)`, zero before a tile's first round.
    pub carry: &'a wgpu::Buffer,
    /// The march's `resume` entries: a ray found opaque is set done.
    pub resume: &'a wgpu::Buffer,
    /// u32, added to: the rays still to march after the round.
    pub alive: &'a wgpu::Buffer,
    /// `(o, |d|), (d, 0)` per ray.
    pub rays: &'a wgpu::Buffer,
    /// Written by the finish: as [`RenderBuffers`]'.
    pub color: &'a wgpu::Buffer,
    pub depth: &'a wgpu::Buffer,
}

/// The entry points of a render in rounds (see `march.wgsl`): each round composites the
/// samples marched onto the rays' carry and ends the opaque ones; the finish makes pixels.
pub struct RenderRounds {
    round: Kernel,
    finish: Kernel,
    params: wgpu::Buffer,
    sub_rays: u32,
}

/// The bind groups of a render's rounds.
pub struct RoundBinds {
    round: wgpu::BindGroup,
    finish: wgpu::BindGroup,
}

impl RenderRounds {
    pub fn bind(&self, ctx: &GpuContext, b: &RoundBuffers<'_>) -> RoundBinds {
        let round = self.round.bind(
            ctx,
            &[
                whole(&self.params),
                whole(b.batch),
                whole(b.ray_ranges),
                whole(b.samples),
                whole(b.geo),
                whole(b.rgb),
                whole(b.carry),
                whole(b.resume),
                whole(b.alive),
            ],
        );
        let finish = self.finish.bind(
            ctx,
            &[
                whole(&self.params),
                whole(b.batch),
                whole(b.rays),
                whole(b.depth),
                whole(b.color),
                whole(b.carry),
            ],
        );
        RoundBinds { round, finish }
    }

    /// One round over the batch's `n_rays` rays.
    pub fn record_round(&self, pass: &mut wgpu::ComputePass<'_>, binds: &RoundBinds, n_rays: u32) {
        self.round.dispatch(pass, 0, &binds.round, n_rays.div_ceil(GROUP));
    }

    /// The pixels of the batch's `n_rays` rays from their carry.
    pub fn record_finish(&self, pass: &mut wgpu::ComputePass<'_>, binds: &RoundBinds, n_rays: u32) {
        self.finish.dispatch(pass, 0, &binds.finish, n_rays.div_ceil(self.sub_rays).div_ceil(GROUP));
    }
}

/// The training or the rendering entry point (each binds only its own buffers).
pub struct Volume {
    config: VolumeConfig,
    kernel: Kernel,
    params: wgpu::Buffer,
}

/// The override constants of `volume.wgsl` for `config`.
fn constants(config: &VolumeConfig) -> [(&'static str, f64); 3] {
    [
        ("WG", GROUP as f64),
        ("ACTIVATION", config.activation as u32 as f64),
        ("LOSS", config.loss.index() as f64),
    ]
}

/// Loss partial slots a batch of up to `max_rays` rays writes (one per workgroup).
pub fn loss_slots(max_rays: u32) -> u32 {
    max_rays.div_ceil(GROUP).max(1)
}

impl Volume {
    /// The training pipeline for `config` (`training`), else the rendering one. Training
    /// starts at step 0 on a white background, renders on white with training's termination
    /// threshold (see `set_train`, `set_render`).
    pub fn new(ctx: &GpuContext, config: &VolumeConfig, training: bool) -> Result<Self> {
        use Binding::*;
        if !(1..=MAX_SUB_RAYS).contains(&config.sub_rays) {
            return Err(Error::config(format!(
                "{} rays a pixel: volume rendering takes 1 to {MAX_SUB_RAYS}",
                config.sub_rays
            )));
        }
        if training {
            Requirements { storage_buffers: TRAIN_STORAGE_BUFFERS, ..Requirements::minimum() }
                .check(&ctx.adapter, &ctx.limits)?;
        }
        let src = crate::shaders::source("volume");
        let constants = constants(config);
        let inputs = [Uniform, StorageRead, StorageRead, StorageRead, StorageRead, StorageRead, StorageRead];
        let outputs = if training { 4 } else { 2 };
        let bindings: Vec<Binding> =
            inputs.iter().copied().chain(std::iter::repeat_n(Storage, outputs)).collect();
        let (label, entry) = if training { ("volume train", "train") } else { ("volume render", "render") };
        let kernel = Kernel::new(ctx, label, &src, &[entry], &bindings, &constants)?;
        let params = ctx.uniform_init("volume params", &VolumeGpu::default());
        let volume = Volume { config: *config, kernel, params };
        if training {
            volume.set_train(ctx, TRAIN_MIN_TRANSMITTANCE, Background::Constant([1.0; 3]), 0);
        } else {
            volume.set_render(ctx, TRAIN_MIN_TRANSMITTANCE, 0.0, [1.0; 3]);
        }
        Ok(volume)
    }

    /// The entry points of a render in rounds, with this render pass's settings
    /// ([`Volume::set_render`]).
    pub fn rounds(&self, ctx: &GpuContext) -> Result<RenderRounds> {
        use Binding::*;
        let src = crate::shaders::source("volume");
        let constants = constants(&self.config);
        let read = StorageRead;
        let round = [Uniform, read, read, read, read, read, Unused, Unused, Unused, Unused, Unused];
        let round: Vec<Binding> = round.into_iter().chain([Storage; 3]).collect();
        let finish =
            [Uniform, read, Unused, Unused, Unused, Unused, read, Storage, Storage, Unused, Unused, Storage];
        Ok(RenderRounds {
            round: Kernel::new(ctx, "volume round", &src, &["render_round"], &round, &constants)?,
            finish: Kernel::new(ctx, "volume finish", &src, &["render_finish"], &finish, &constants)?,
            params: self.params.clone(),
            sub_rays: self.config.sub_rays,
        })
    }

    fn params(&self, min_transmittance: f32, min_alpha: f32, background: Background, step: u32) -> VolumeGpu {
        let (rgb, random, seed) = match background {
            Background::Constant(c) => (c, 0, 0),
            Background::Random { seed } => ([0.0; 3], 1, seed),
        };
        VolumeGpu {
            sigma_col: self.config.sigma_col,
            geo_stride: self.config.geo_stride,
            min_transmittance,
            huber_delta: self.config.loss.delta(),
            background: [rgb[0], rgb[1], rgb[2], 0.0],
            random_background: random,
            seed,
            step,
            sub_rays: self.config.sub_rays,
            // Render ignores it.
            distortion: self.config.distortion,
            loss_pixels: self.config.loss_pixels.unwrap_or(0),
            min_tau: crate::kernels::visibility::min_tau(min_alpha),
            _pad: 0,
        }
    }

    /// The training pass's settings (queued: takes effect at the next submit). A random
    /// background changes with `step`, so a training loop calls this every step.
    pub fn set_train(&self, ctx: &GpuContext, min_transmittance: f32, background: Background, step: u32) {
        let p = self.params(min_transmittance, 0.0, background, step);
        ctx.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&p));
    }

    /// The render pass's termination threshold, constant background and the alpha below
    /// which a sample is empty space (`Visibility::set_min_alpha`'s, 0 for none).
    pub fn set_render(&self, ctx: &GpuContext, min_transmittance: f32, min_alpha: f32, background: [f32; 3]) {
        let p = self.params(min_transmittance, min_alpha, Background::Constant(background), 0);
        ctx.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&p));
    }

    pub fn bind_train(&self, ctx: &GpuContext, b: &TrainBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(&self.params),
                whole(b.batch),
                whole(b.ray_ranges),
                whole(b.samples),
                whole(b.geo),
                whole(b.rgb),
                whole(b.targets),
                whole(b.d_sigma),
                whole(b.d_rgb),
                whole(b.loss_partials),
                whole(b.ray_used),
            ],
        )
    }

    pub fn bind_render(&self, ctx: &GpuContext, b: &RenderBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(&self.params),
                whole(b.batch),
                whole(b.ray_ranges),
                whole(b.samples),
                whole(b.geo),
                whole(b.rgb),
                whole(b.rays),
                whole(b.depth),
                whole(b.color),
            ],
        )
    }

    /// Training over the batch's pixels, dispatched for `n_rays` rays (at least
    /// `batch.n_rays`).
    pub fn record_train(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        let pixels = n_rays.div_ceil(self.config.sub_rays);
        self.kernel.dispatch(pass, 0, bind, pixels.div_ceil(GROUP).max(1));
    }

    /// Training over the batch's rays, sized by the GPU-written `args`. An empty batch runs no
    /// workgroup, so its loss slots keep the previous batch's sums. (The trainer fuses it with
    /// the field's passes; the tests dispatch it alone.)
    #[cfg(feature = "internals")]
    pub fn record_train_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        args: &DispatchArgs,
    ) {
        self.kernel.dispatch_indirect(pass, 0, bind, &args.args, DispatchArgs::offset(Count::Rays, GROUP));
    }

    /// Rendering the pixels of the batch's `n_rays` rays.
    pub fn record_render(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        let pixels = n_rays.div_ceil(self.config.sub_rays);
        self.kernel.dispatch(pass, 0, bind, pixels.div_ceil(GROUP));
    }

    /// Rendering over the batch's rays, sized by the GPU-written `args` (the tests' dispatch).
    #[cfg(feature = "internals")]
    pub fn record_render_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        args: &DispatchArgs,
    ) {
        self.kernel.dispatch_indirect(pass, 0, bind, &args.args, DispatchArgs::offset(Count::Rays, GROUP));
    }
}
