//! Rendering a camera tile by tile: per tile, evaluation rays, encoding, the fused MLP
//! forward (inference variant) and compositing, with the results of a few tiles read back
//! together. GPU memory depends on the tile size only, never on the image size.
//!
//! Apps render through [`crate::Model`] and get [`RenderedView`]s; the seed model's
//! `Renderer` itself is `#[doc(hidden)]` plumbing.

use std::sync::Arc;

use crate::camera::Camera;
use crate::config::TrainConfig;
use crate::error::{Error, Result};
use crate::gpu::{GpuContext, UniformSlots};
use crate::kernels::composite::{Composite, CompositeBuffers};
use crate::kernels::encode::Encode;
use crate::kernels::mlp_forward::{net_uniform, ForwardBuffers, MlpForward};
use crate::kernels::rays::{Rays, RaysBuffers, SamplingGpu};
use crate::kernels::ChunkGpu;
use crate::network::NetLayout;

/// Rays per tile by default: 4096 × 64 samples keep a tile's buffers near 60 MB.
pub const DEFAULT_TILE_RAYS: u32 = 4096;
/// Tiles recorded per submission (and read back together).
const TILES_PER_BATCH: usize = 8;

/// What a render produces, row-major, one value per pixel.
#[derive(Clone, Debug)]
pub struct RenderedView {
    /// Pixels across.
    pub width: u32,
    /// Pixels down.
    pub height: u32,
    /// Colour on the background, linear [0, 1] (unclipped).
    pub rgb: Vec<[f32; 3]>,
    /// Accumulated opacity.
    pub opacity: Vec<f32>,
    /// Expected z-depth, `sum_i w_i t_i` (0 where the ray is empty).
    pub depth: Vec<f32>,
}

/// Settings of the volume rendering integral (the training configuration's, normally).
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub struct RenderSettings {
    /// Stratified samples per ray.
    pub samples: u32,
    /// Where samples start along a ray (z-depth).
    pub near: f32,
    /// Where samples end along a ray.
    pub far: f32,
    /// Grey level composited behind every ray.
    pub background: f32,
    /// Rays per tile at most.
    pub tile_rays: u32,
}

impl RenderSettings {
    /// The training configuration's integral, in tiles of `DEFAULT_TILE_RAYS`.
    pub fn of(config: &TrainConfig) -> Self {
        RenderSettings {
            samples: config.samples,
            near: config.near,
            far: config.far,
            background: config.background,
            tile_rays: DEFAULT_TILE_RAYS,
        }
    }
}

/// The seed model's renderer (apps use [`crate::Model`]).
#[doc(hidden)]
pub struct Renderer {
    ctx: Arc<GpuContext>,
    settings: RenderSettings,
    rays: Rays,
    encode: Encode,
    forward: MlpForward,
    composite: Composite,
    camera: wgpu::Buffer,
    slots: UniformSlots<ChunkGpu>,
    color: wgpu::Buffer,
    depth: wgpu::Buffer,
    batch_out: wgpu::Buffer,
    rays_bind: wgpu::BindGroup,
    binds: [wgpu::BindGroup; 2],
    net: wgpu::Buffer,
    enc: wgpu::Buffer,
    field: wgpu::Buffer,
}

impl Renderer {
    /// `settings.tile_rays` is an upper bound: tiles shrink to what one storage binding of the
    /// adapter holds (the encoded samples are the largest buffer).
    pub fn new(ctx: Arc<GpuContext>, layout: &NetLayout, mut settings: RenderSettings) -> Result<Self> {
        if settings.tile_rays == 0 || settings.samples == 0 {
            return Err(Error::config("render tiles and samples must be non-empty"));
        }
        let (near, far) = (settings.near, settings.far);
        if !(near.is_finite() && far.is_finite() && near >= 0.0 && far > near) {
            return Err(Error::config(format!(
                "--near {near} and --far {far} must be finite with 0 <= near < far"
            )));
        }
        let binding = ctx.limits.max_storage_buffer_binding_size;
        let fits = binding / (settings.samples as u64 * layout.enc_stride as u64 * 4);
        // Whole workgroups of rays where more than one fits.
        let fits = if fits >= 64 { fits / 64 * 64 } else { fits };
        if fits == 0 {
            return Err(Error::config(format!(
                "one ray of {} samples exceeds the adapter's storage bindings ({binding} bytes); use fewer samples",
                settings.samples
            )));
        }
        settings.tile_rays = settings.tile_rays.min(fits.min(u32::MAX as u64) as u32);
        let tile = settings.tile_rays as u64;
        let samples = tile * settings.samples as u64;
        let rays = Rays::new(&ctx, false)?;
        let encode = Encode::new(&ctx, layout, settings.samples)?;
        let forward = MlpForward::new(&ctx, layout, false)?;
        let composite = Composite::new(&ctx, settings.samples, settings.background, false)?;
        let sampling = ctx.uniform_init(
            "render sampling",
            &SamplingGpu {
                near: settings.near,
                far: settings.far,
                n_samples: settings.samples,
                ..Default::default()
            },
        );
        let camera = ctx.storage("render camera", std::mem::size_of::<crate::camera::CameraGpu>() as u64);
        let slots = UniformSlots::new(&ctx, "render tiles", &[ChunkGpu::default(); TILES_PER_BATCH]);
        let ray_buf = ctx.storage("render rays", tile * 32);
        let ts = ctx.storage("render ts", samples * 4);
        let enc = ctx.storage("render enc", samples * layout.enc_stride as u64 * 4);
        let field = ctx.storage("render field", samples * 16);
        let color = ctx.storage("render color", tile * 16);
        let depth = ctx.storage("render depth", tile * 4);
        let batch_out = ctx.storage("render batch", TILES_PER_BATCH as u64 * tile * 20);
        let rays_bind = rays.bind(
            &ctx,
            &RaysBuffers {
                sampling: &sampling,
                chunks: &slots,
                cameras: &camera,
                rays: &ray_buf,
                ts: &ts,
                training: None,
            },
        );
        let binds = [
            encode.bind(&ctx, &slots, &ray_buf, &ts, &enc),
            composite.bind(
                &ctx,
                &CompositeBuffers {
                    chunks: &slots,
                    field: &field,
                    ts: &ts,
                    rays: &ray_buf,
                    color: &color,
                    depth: &depth,
                    grads: None,
                },
            ),
        ];
        let net = net_uniform(&ctx, layout);
        Ok(Renderer {
            ctx,
            settings,
            rays,
            encode,
            forward,
            composite,
            camera,
            slots,
            color,
            depth,
            batch_out,
            rays_bind,
            binds,
            net,
            enc,
            field,
        })
    }

    /// One bind group per render call: the parameters may be another buffer each time.
    fn forward_bind(&self, params: &wgpu::Buffer) -> wgpu::BindGroup {
        self.forward.bind(
            &self.ctx,
            &ForwardBuffers {
                net: &self.net,
                chunks: &self.slots,
                params,
                enc: &self.enc,
                acts: None,
                out: &self.field,
            },
        )
    }

    /// Renders `cam` with the network weights in `params`; `progress(done, total)` is called
    /// after each batch of tiles with pixel counts.
    pub fn render(
        &self,
        params: &wgpu::Buffer,
        cam: &Camera,
        progress: &mut dyn FnMut(u64, u64),
    ) -> Result<RenderedView> {
        let forward_bind = self.forward_bind(params);
        let ctx = self.ctx.clone();
        ctx.queue.write_buffer(&self.camera, 0, bytemuck::bytes_of(&cam.gpu()));
        crate::memory::check_render_size(cam.width, cam.height, crate::memory::host_available())?;
        let total = cam.pixel_count();
        let tile = self.settings.tile_rays;
        let n = total as usize;
        let mut out = RenderedView {
            width: cam.width,
            height: cam.height,
            rgb: vec![[0.0; 3]; n],
            opacity: vec![0.0; n],
            depth: vec![0.0; n],
        };
        let tiles: Vec<u32> = (0..cam.pixels()).step_by(tile as usize).collect();
        for batch in tiles.chunks(TILES_PER_BATCH) {
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            for (slot, &first) in batch.iter().enumerate() {
                let n_rays = tile.min(cam.pixels() - first);
                let chunk = ChunkGpu {
                    ray_offset: first,
                    n_rays,
                    n_samples: n_rays * self.settings.samples,
                    index: 0,
                };
                self.slots.write(&ctx, slot, &chunk);
                let off = self.slots.offset(slot);
                {
                    let mut pass = encoder.begin_compute_pass(&Default::default());
                    self.rays.record(&mut pass, &self.rays_bind, off, n_rays);
                    self.encode.record(&mut pass, &self.binds[0], off, chunk.n_samples);
                    self.forward.record(&mut pass, &forward_bind, off, chunk.n_samples);
                    self.composite.forward(&mut pass, &self.binds[1], off, n_rays);
                }
                let base = slot as u64 * tile as u64;
                encoder.copy_buffer_to_buffer(&self.color, 0, &self.batch_out, base * 16, n_rays as u64 * 16);
                let depth_at = TILES_PER_BATCH as u64 * tile as u64 * 16 + base * 4;
                encoder.copy_buffer_to_buffer(&self.depth, 0, &self.batch_out, depth_at, n_rays as u64 * 4);
            }
            ctx.queue.submit([encoder.finish()]);
            let all: Vec<f32> = ctx.read_all(&self.batch_out)?;
            let (colors, depths) = all.split_at(TILES_PER_BATCH * tile as usize * 4);
            for (slot, &first) in batch.iter().enumerate() {
                let n_rays = tile.min(cam.pixels() - first) as usize;
                let base = slot * tile as usize;
                for i in 0..n_rays {
                    let p = first as usize + i;
                    let c = &colors[(base + i) * 4..][..4];
                    out.rgb[p] = [c[0], c[1], c[2]];
                    out.opacity[p] = c[3];
                    out.depth[p] = depths[base + i];
                }
            }
            let done = batch.last().map(|&f| (f as u64 + tile as u64).min(total)).unwrap_or(total);
            progress(done, total);
        }
        Ok(out)
    }
}
