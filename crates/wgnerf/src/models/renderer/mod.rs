//! Rendering a camera tile by tile, one wiring for every model: rays through a tile's
//! pixels, the model's estimator into packed samples (the occupancy march for `ngp`, without
//! jitter; bin midpoints for `seed`), its field's inference pass over them, and volume
//! rendering (with early termination at `min_transmittance`). A pixel is the mean of its rays
//! (supersampling, `ngp`). Memory depends on the tile size only, never on the image or the
//! scene.
//!
//! An `ngp` tile marches in rounds: each marches a few more samples of every ray still
//! going, evaluates them and composites them onto the ray, ending the rays it finds opaque,
//! so samples behind a surface (most of a ray's, on real captures) are never evaluated. A
//! round's samples a ray grow as rays end (instant-ngp's compaction, without moving rays),
//! and are worked out on the GPU (`kernels::rounds`) so that no ray ever misses the tile's
//! sample room; the pixels are the one march's, bit for bit. A render read back reads after
//! each round whether rays are still going; a render into a texture records the rounds the
//! worst tile needs (those after its rays end do nothing) and reads nothing back.
//!
//! The seed's bins always fit their tile. A render into a texture stays on the GPU: a cursor
//! there takes each tile where the last one's stored pixels ended (`kernels::view_tiles`), so
//! the host records every tile of a view into one encoder.
//!
//! Apps render through [`crate::Model`] and get [`RenderedView`]s; `Renderer` itself is
//! `#[doc(hidden)]` plumbing.

mod estimator;
mod field;

use std::ops::ControlFlow;
use std::sync::Arc;

use crate::camera::Camera;
use crate::dataset::Aabb;
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::kernels::camera_rays::{CameraRays, CameraRaysBuffers, RayGenGpu, RaySource};
use crate::kernels::dispatch_args::DispatchArgs;
use crate::kernels::rounds::{RoundStateGpu, Rounds, RoundsGpu, ROUND_SAMPLES_AT};
use crate::kernels::view_tiles::{CursorGpu, Format, Show, ViewTiles, ViewTilesBuffers, ViewTilesGpu};
use crate::kernels::volume::{self, RenderBuffers, RenderRounds, RoundBinds, RoundBuffers, Volume};
use crate::kernels::BatchGpu;
use crate::models::field::SampleBuffers;
use crate::models::ngp::NgpConfig;
use crate::models::seed::TrainConfig;
use crate::picture::RenderedView;
use estimator::{Estimator, EstimatorBuffers};
use field::{Field, FieldBinds, Rows};

/// Rays per tile by default (at most: see `SEED_TILE_BYTES`).
pub const DEFAULT_TILE_RAYS: u32 = 4096;
/// Bytes a seed tile's per-sample buffers take at most: its rays all have their 64 samples,
/// about 780 bytes each at the seed's widths, so a tile keeps to about 1300 rays.
const SEED_TILE_BYTES: u64 = 64 << 20;
/// Packed samples an `ngp` tile has room for, per ray of the tile (on average).
const SAMPLES_PER_TILE_RAY: u32 = 64;
/// Samples a round of an `ngp` tile marches, per ray of the tile: the first round's for each
/// ray, and more for each as rays end.
const ROUND_SAMPLES_PER_TILE_RAY: u32 = 8;

/// The seed model's volume rendering integral (the training configuration's, normally).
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

/// Renders views of one model (apps use [`crate::Model`]).
#[doc(hidden)]
pub struct Renderer {
    ctx: Arc<GpuContext>,
    estimator: Estimator,
    field: Field,
    tile_rays: u32,
    rays_per_pixel: u32,
    supersample: u32,
    capacity: u32,
    background: f32,
    /// Transmittance below which a ray stops.
    pub min_transmittance: f32,
    /// Alpha below which a sample is empty space, as in the training it renders
    /// ([`crate::models::ngp::NgpConfig::skipped_alpha`]; 0 for none).
    pub min_alpha: f32,
    crop: Option<Aabb>,
    rays: CameraRays,
    args: DispatchArgs,
    volume: Volume,
    view_tiles: ViewTiles,
    camera: wgpu::Buffer,
    gen: wgpu::Buffer,
    batch: wgpu::Buffer,
    pixels: wgpu::Buffer,
    ray_buf: wgpu::Buffer,
    ray_ranges: wgpu::Buffer,
    samples: wgpu::Buffer,
    enc: wgpu::Buffer,
    geo: wgpu::Buffer,
    rgb: wgpu::Buffer,
    color: wgpu::Buffer,
    depth: wgpu::Buffer,
    readback: wgpu::Buffer,
    /// The march's place per ray between rounds.
    resume: wgpu::Buffer,
    /// Rendering in rounds (`ngp`).
    rounds: Option<InRounds>,
}

/// A render's rounds: their sizing, volume passes and per-ray carry.
struct InRounds {
    sizing: Rounds,
    volume: RenderRounds,
    carry: wgpu::Buffer,
    /// Rounds that take any tile's rays to their ends (what a texture render records).
    to_finish: u32,
}

impl Renderer {
    /// The renderer of `model` at its training configuration's integral, in the default tiles
    /// (what a trainer renders its evaluations and previews with).
    pub fn for_model(ctx: Arc<GpuContext>, model: &crate::models::ModelConfig) -> Result<Self> {
        match model {
            crate::models::ModelConfig::Seed(c) => Self::seed(ctx, c, &RenderSettings::of(c)),
            crate::models::ModelConfig::Ngp(c) => Self::ngp(ctx, c, DEFAULT_TILE_RAYS),
        }
    }

    /// An `ngp` model's renderer, in tiles of at most `tile_rays` rays, whole pixels (fewer
    /// where the adapter's storage bindings are smaller than a tile's samples need; at least
    /// one pixel).
    pub fn ngp(ctx: Arc<GpuContext>, config: &NgpConfig, tile_rays: u32) -> Result<Self> {
        let (field, rows) = Field::ngp(&ctx, config)?;
        let per_pixel = config.rays_per_pixel();
        let tile_rays =
            fit_tile(&ctx, tile_rays, &rows, SAMPLES_PER_TILE_RAY)?.max(per_pixel) / per_pixel * per_pixel;
        // Room for at least one pixel's rays of the most samples.
        let capacity = (tile_rays * SAMPLES_PER_TILE_RAY)
            .max(per_pixel * config.max_samples_per_ray)
            .next_multiple_of(256);
        let estimator = Estimator::occupancy(&ctx, config, tile_rays)?;
        let volume = Volume::new(&ctx, &config.volume_config(&config.cube()?), false)?;
        let sizing = Rounds::new(
            &ctx,
            RoundsGpu {
                tile_rays,
                capacity,
                max_samples: config.max_samples_per_ray,
                first: ROUND_SAMPLES_PER_TILE_RAY,
            },
        )?;
        let rounds = InRounds {
            to_finish: sizing.to_finish(),
            sizing,
            volume: volume.rounds(&ctx)?,
            carry: ctx.storage("render carry", tile_rays as u64 * 32),
        };
        Self::with(ctx, estimator, field, volume, rows, tile_rays, capacity, config.supersample)
            .map(|r| Renderer { background: config.background, rounds: Some(rounds), ..r })
    }

    /// A seed model's renderer, with the integral and tiles of `settings` (tiles shrink to
    /// what one storage binding of the adapter holds).
    pub fn seed(ctx: Arc<GpuContext>, config: &TrainConfig, settings: &RenderSettings) -> Result<Self> {
        let (near, far) = (settings.near, settings.far);
        if !(near.is_finite() && far.is_finite() && near >= 0.0 && far > near) {
            return Err(Error::setting(
                "near",
                format!("{near} and the far bound {far} must be finite with 0 <= near < far"),
            ));
        }
        let n = settings.samples;
        if n == 0 || settings.tile_rays == 0 {
            return Err(Error::config("render tiles and samples must be non-empty"));
        }
        let (field, rows, volume) = Field::seed(&ctx, config)?;
        let per_ray = n as u64 * (32 + 16 + 4 * (rows.enc + rows.geo) as u64);
        let budget = ((SEED_TILE_BYTES / per_ray).max(1) as u32).min(settings.tile_rays);
        let tile_rays = fit_tile(&ctx, budget, &rows, n)?;
        let capacity =
            tile_rays.checked_mul(n).ok_or_else(|| Error::config("render tiles of too many samples"))?;
        let estimator = Estimator::stratified(&ctx, near, far, n)?;
        let volume = Volume::new(&ctx, &volume, false)?;
        let r = Self::with(ctx, estimator, field, volume, rows, tile_rays, capacity, 1)?;
        // The seed's integral runs every ray to its far bin.
        Ok(Renderer { background: settings.background, min_transmittance: 0.0, ..r })
    }

    #[allow(clippy::too_many_arguments)]
    fn with(
        ctx: Arc<GpuContext>,
        estimator: Estimator,
        field: Field,
        volume: Volume,
        rows: Rows,
        tile_rays: u32,
        capacity: u32,
        supersample: u32,
    ) -> Result<Self> {
        let (t, s) = (tile_rays as u64, capacity as u64);
        let st = |label: &str, bytes: u64| ctx.storage(label, bytes);
        Ok(Renderer {
            rays: CameraRays::new(&ctx, false)?,
            args: DispatchArgs::new(&ctx)?,
            view_tiles: ViewTiles::new(&ctx)?,
            camera: st("render camera", std::mem::size_of::<crate::camera::CameraGpu>() as u64),
            gen: ctx.uniform_init("render ray gen", &RayGenGpu::default()),
            batch: ctx.create_buffer("render batch", 16, crate::gpu::storage_usage()),
            // Tiles are contiguous: the ray generator's pixel list is never read.
            pixels: st("render pixel list (unread)", 4),
            ray_buf: st("render rays", t * 32),
            ray_ranges: st("render ray ranges", t * 8),
            samples: st("render samples", s * 32),
            enc: st("render enc", s * rows.enc as u64 * 4),
            geo: st("render geo", s * rows.geo as u64 * 4),
            rgb: st("render rgb", s * 16),
            color: st("render color", t * 16),
            depth: st("render depth", t * 4),
            readback: st("render readback", t * 20),
            resume: st("render resume", t * 16),
            rounds: None,
            min_transmittance: volume::TRAIN_MIN_TRANSMITTANCE,
            min_alpha: 0.0,
            crop: None,
            background: 1.0,
            rays_per_pixel: supersample * supersample,
            supersample,
            estimator,
            field,
            volume,
            tile_rays,
            capacity,
            ctx,
        })
    }

    pub fn tile_rays(&self) -> u32 {
        self.tile_rays
    }

    /// Renders only what lies inside `crop` (world coordinates; `None`: everything). An ngp
    /// model's march skips the rest; the seed model has no scene box to crop: an error.
    pub fn set_crop(&mut self, crop: Option<Aabb>) -> Result<()> {
        if let Some(b) = &crop {
            if matches!(self.estimator, Estimator::Stratified { .. }) {
                return Err(Error::setting(
                    "crop",
                    "a crop box needs an ngp model (the seed model has no scene box)",
                ));
            }
            if !(b.lo.iter().chain(&b.hi).all(|v| v.is_finite()) && (0..3).all(|a| b.lo[a] < b.hi[a])) {
                return Err(Error::setting(
                    "crop",
                    format!("{:?} to {:?} is not a box: finite corners, each low below its high", b.lo, b.hi),
                ));
            }
        }
        self.crop = crop;
        Ok(())
    }

    /// The crop box renders keep to (see [`Renderer::set_crop`]).
    pub fn crop(&self) -> Option<Aabb> {
        self.crop
    }

    /// Renders `cam` with the field's parameters `params` (and for `ngp` the occupancy bits
    /// `bits`) in contiguous tiles, none of whose rays is dropped (rounds give no ray more
    /// than the tile's room; the seed's bins fill it exactly); `progress(done, total)` after
    /// each tile, in pixels: [`ControlFlow::Break`] stops the render ([`Error::Stopped`]).
    pub fn render(
        &self,
        params: &wgpu::Buffer,
        bits: Option<&wgpu::Buffer>,
        cam: &Camera,
        progress: &mut dyn FnMut(u64, u64) -> ControlFlow<()>,
    ) -> Result<RenderedView> {
        let ctx = &self.ctx;
        check_view(cam)?;
        ctx.queue.write_buffer(&self.camera, 0, bytemuck::bytes_of(&cam.gpu()));
        self.volume.set_render(ctx, self.min_transmittance, self.min_alpha, [self.background; 3]);
        let rays_bind = self.rays.bind(
            ctx,
            &CameraRaysBuffers {
                gen: &self.gen,
                batch: &self.batch,
                cameras: &self.camera,
                rays: &self.ray_buf,
                source: RaySource::Render { pixels: &self.pixels },
            },
        );
        let binds = self.binds(params, bits)?;
        let round_binds = self.rounds.as_ref().map(|r| (r, self.round_binds(r)));
        let total = cam.pixel_count();
        let n = total as usize;
        let mut out = RenderedView {
            width: cam.width,
            height: cam.height,
            rgb: vec![[0.0; 3]; n],
            opacity: vec![0.0; n],
            background: self.background,
            depth: vec![0.0; n],
        };
        let per_pixel = self.rays_per_pixel;
        let tile_pixels = self.tile_rays / per_pixel;
        let t = self.tile_rays as u64;
        let mut first = 0u32;
        while first < cam.pixels() {
            let k = tile_pixels.min(cam.pixels() - first);
            let n_rays = k * per_pixel;
            let gen =
                RayGenGpu { camera: 0, first, use_list: 0, sub: self.supersample, ..Default::default() };
            ctx.queue.write_buffer(&self.gen, 0, bytemuck::bytes_of(&gen));
            // The march counts its samples on the GPU; bins are counted here.
            let n_samples = self.estimator.samples_of(n_rays);
            ctx.queue.write_buffer(
                &self.batch,
                0,
                bytemuck::bytes_of(&BatchGpu { n_rays, n_samples, ..Default::default() }),
            );
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            match &round_binds {
                Some((rounds, rb)) => {
                    self.record_tile_start(&mut encoder, rounds, rb, &rays_bind, n_rays);
                    ctx.queue.submit([encoder.finish()]);
                    self.march_rounds(rounds, &binds, rb, n_rays)?;
                    encoder = ctx.device.create_command_encoder(&Default::default());
                    let mut pass = encoder.begin_compute_pass(&Default::default());
                    rounds.volume.record_finish(&mut pass, &rb.volume, n_rays);
                }
                None => {
                    let mut pass = encoder.begin_compute_pass(&Default::default());
                    self.rays.record(&mut pass, &rays_bind, n_rays);
                    self.record_tile(&mut pass, &binds, n_rays);
                }
            }
            encoder.copy_buffer_to_buffer(&self.color, 0, &self.readback, 0, k as u64 * 16);
            encoder.copy_buffer_to_buffer(&self.depth, 0, &self.readback, t * 16, k as u64 * 4);
            ctx.queue.submit([encoder.finish()]);
            let words: Vec<u32> = ctx.read(&self.readback, 0, (t * 5) as usize)?;
            for i in 0..k as usize {
                let p = first as usize + i;
                let c = &words[4 * i..4 * i + 4];
                out.rgb[p] = [0, 1, 2].map(|j| f32::from_bits(c[j]));
                out.opacity[p] = f32::from_bits(c[3]);
                out.depth[p] = f32::from_bits(words[(t * 4) as usize + i]);
            }
            first += k;
            if progress(first as u64, total).is_break() {
                return Err(Error::Stopped);
            }
        }
        Ok(out)
    }

    /// A started tile's rounds, submitted one at a time until no ray is going (each reads
    /// back how many are).
    fn march_rounds(
        &self,
        rounds: &InRounds,
        binds: &TileBinds,
        rb: &InRoundsBinds,
        n_rays: u32,
    ) -> Result<()> {
        let ctx = &self.ctx;
        for round in 1..=rounds.to_finish {
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            self.record_round(&mut encoder, rounds, binds, rb, n_rays);
            ctx.queue.submit([encoder.finish()]);
            let alive = ctx.read::<RoundStateGpu>(&rounds.sizing.state, 0, 1)?[0].alive;
            if alive == 0 {
                return Ok(());
            }
            if round == rounds.to_finish {
                return Err(Error::Gpu(format!(
                    "{alive} rays of a render still marching after {round} rounds"
                )));
            }
        }
        Ok(())
    }

    /// A tile's start in rounds, after its batch is written: its rays, every ray going with
    /// nothing marched (`n_rays` at least the batch's).
    fn record_tile_start(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        rounds: &InRounds,
        round_binds: &InRoundsBinds,
        rays_bind: &wgpu::BindGroup,
        n_rays: u32,
    ) {
        encoder.clear_buffer(&rounds.carry, 0, None);
        encoder.clear_buffer(&self.resume, 0, None);
        let mut pass = encoder.begin_compute_pass(&Default::default());
        self.rays.record(&mut pass, rays_bind, n_rays);
        rounds.sizing.record_start(&mut pass, &round_binds.sizing);
    }

    /// One round of the tile: sized on the GPU from the rays the last left going (the size
    /// copied into the march's uniform), marched, evaluated and composited.
    fn record_round(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        rounds: &InRounds,
        binds: &TileBinds,
        round_binds: &InRoundsBinds,
        n_rays: u32,
    ) {
        rounds.sizing.record_size(&mut encoder.begin_compute_pass(&Default::default()), &round_binds.sizing);
        let (march_params, at) =
            self.estimator.round_samples_slot().expect("rounds march the occupancy grid");
        encoder.copy_buffer_to_buffer(&rounds.sizing.state, ROUND_SAMPLES_AT, march_params, at, 4);
        let mut pass = encoder.begin_compute_pass(&Default::default());
        self.estimator.record(&mut pass, &binds.estimator, n_rays);
        self.args.record(&mut pass, &binds.args);
        self.field.record(&mut pass, &binds.field, &self.args);
        rounds.volume.record_round(&mut pass, &round_binds.volume, n_rays);
    }

    fn round_binds(&self, rounds: &InRounds) -> InRoundsBinds {
        let volume = rounds.volume.bind(
            &self.ctx,
            &RoundBuffers {
                batch: &self.batch,
                ray_ranges: &self.ray_ranges,
                samples: &self.samples,
                geo: &self.geo,
                rgb: &self.rgb,
                carry: &rounds.carry,
                resume: &self.resume,
                alive: &rounds.sizing.state,
                rays: &self.ray_buf,
                color: &self.color,
                depth: &self.depth,
            },
        );
        InRoundsBinds { sizing: rounds.sizing.bind(&self.ctx, &self.batch), volume }
    }

    /// The bind groups of a tile's passes after its rays.
    fn binds(&self, params: &wgpu::Buffer, bits: Option<&wgpu::Buffer>) -> Result<TileBinds> {
        let ctx = &self.ctx;
        let estimator = self.estimator.bind(
            ctx,
            bits,
            self.capacity,
            self.crop.as_ref(),
            &EstimatorBuffers {
                batch: &self.batch,
                rays: &self.ray_buf,
                ray_ranges: &self.ray_ranges,
                samples: &self.samples,
                resume: &self.resume,
            },
        )?;
        let sample_buffers = SampleBuffers {
            batch: &self.batch,
            params,
            samples: &self.samples,
            enc: &self.enc,
            geo: &self.geo,
            rgb: &self.rgb,
        };
        let volume = self.volume.bind_render(
            ctx,
            &RenderBuffers {
                batch: &self.batch,
                ray_ranges: &self.ray_ranges,
                samples: &self.samples,
                geo: &self.geo,
                rgb: &self.rgb,
                rays: &self.ray_buf,
                color: &self.color,
                depth: &self.depth,
            },
        );
        Ok(TileBinds {
            estimator,
            args: self.args.bind(ctx, &self.batch),
            field: self.field.bind(ctx, &sample_buffers),
            volume,
        })
    }

    /// A tile's passes after its rays, over at most `n_rays` rays (the batch's).
    fn record_tile(&self, pass: &mut wgpu::ComputePass<'_>, binds: &TileBinds, n_rays: u32) {
        self.estimator.record(pass, &binds.estimator, n_rays);
        self.args.record(pass, &binds.args);
        self.field.record(pass, &binds.field, &self.args);
        self.volume.record_render(pass, &binds.volume, n_rays);
    }

    /// Records the `rows` of `cam`'s view with the field's parameters `params` (and for `ngp`
    /// the occupancy bits `bits`) into `encoder`, ending in a copy into those rows of `texture`
    /// (of the camera's size, with texels laid out as `format`, showing `show`): nothing is
    /// read back. Every
    /// buffer of the view is its own, so views recorded into one encoder do not disturb each
    /// other.
    #[allow(clippy::too_many_arguments)]
    pub fn record_into_texture(
        &self,
        params: &wgpu::Buffer,
        bits: Option<&wgpu::Buffer>,
        cam: &Camera,
        rows: std::ops::Range<u32>,
        show: Show,
        texture: &wgpu::Texture,
        format: Format,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<()> {
        let ctx = &self.ctx;
        check_camera(cam)?;
        if rows.start >= rows.end || rows.end > cam.height {
            return Err(Error::config(format!(
                "rows {}..{} are not a band of the view's {} rows",
                rows.start, rows.end, cam.height
            )));
        }
        let band = rows.end - rows.start;
        let (show, near, far) = show.code();
        if !(near.is_finite() && far.is_finite() && far > near) {
            return Err(Error::config(format!(
                "a depth view's range {near} to {far} must be finite and increasing"
            )));
        }
        let row_bytes = (cam.width as u64 * format.words() as u64 * 4)
            .next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT as u64);
        let image_bytes = row_bytes * band as u64;
        let binding = ctx.limits.max_storage_buffer_binding_size;
        if image_bytes > binding {
            return Err(Error::config(format!(
                "{band} rows of a {}-wide {format:?} view take {image_bytes} bytes, more than the \
                 adapter's largest storage binding ({binding} bytes): render fewer rows at once",
                cam.width
            )));
        }
        let per_pixel = self.rays_per_pixel;
        let tile_pixels = self.tile_rays / per_pixel;
        // No tile drops a ray: each stores all its pixels.
        let tiles = (band * cam.width).div_ceil(tile_pixels);
        let camera = ctx.storage_init("view camera", &[cam.gpu()]);
        let gen = ctx.uniform_init(
            "view ray gen",
            &RayGenGpu { camera: 0, first: 0, use_list: 0, sub: self.supersample, ..Default::default() },
        );
        let view_params = ctx.uniform_init(
            "view tiles",
            &ViewTilesGpu {
                end: rows.end * cam.width,
                tile_pixels,
                rays_per_pixel: per_pixel,
                samples_per_ray: self.estimator.samples_of(1),
                width: cam.width,
                row_words: (row_bytes / 4) as u32,
                format: format as u32,
                row0: rows.start,
                show,
                near,
                far,
                _pad: 0,
            },
        );
        let start = CursorGpu { next: rows.start * cam.width, ..Default::default() };
        let cursor = ctx.storage_init("view cursor", &[start]);
        let image = ctx.storage("view image", image_bytes);
        self.volume.set_render(ctx, self.min_transmittance, self.min_alpha, [self.background; 3]);
        let rays_bind = self.rays.bind(
            ctx,
            &CameraRaysBuffers {
                gen: &gen,
                batch: &self.batch,
                cameras: &camera,
                rays: &self.ray_buf,
                source: RaySource::Render { pixels: &self.pixels },
            },
        );
        let binds = self.binds(params, bits)?;
        let tiles_bind = self.view_tiles.bind(
            ctx,
            &ViewTilesBuffers {
                params: &view_params,
                cursor: &cursor,
                batch: &self.batch,
                ray_ranges: &self.ray_ranges,
                color: &self.color,
                image: &image,
                depth: &self.depth,
            },
        );
        let first_at = std::mem::offset_of!(CursorGpu, first) as u64;
        let gen_first_at = std::mem::offset_of!(RayGenGpu, first) as u64;
        let round_binds = self.rounds.as_ref().map(|r| (r, self.round_binds(r)));
        let t = self.tile_rays;
        for _ in 0..tiles {
            self.view_tiles.record_next(&mut encoder.begin_compute_pass(&Default::default()), &tiles_bind);
            encoder.copy_buffer_to_buffer(&cursor, first_at, &gen, gen_first_at, 4);
            match &round_binds {
                // As many rounds as the worst tile needs: those after its rays end do nothing.
                Some((rounds, rb)) => {
                    self.record_tile_start(encoder, rounds, rb, &rays_bind, t);
                    for _ in 0..rounds.to_finish {
                        self.record_round(encoder, rounds, &binds, rb, t);
                    }
                    let mut pass = encoder.begin_compute_pass(&Default::default());
                    rounds.volume.record_finish(&mut pass, &rb.volume, t);
                    self.view_tiles.record_store(&mut pass, &tiles_bind, tile_pixels);
                }
                None => {
                    let mut pass = encoder.begin_compute_pass(&Default::default());
                    self.rays.record(&mut pass, &rays_bind, t);
                    self.record_tile(&mut pass, &binds, t);
                    self.view_tiles.record_store(&mut pass, &tiles_bind, tile_pixels);
                }
            }
        }
        encoder.copy_buffer_to_texture(
            wgpu::TexelCopyBufferInfo {
                buffer: &image,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row_bytes as u32),
                    rows_per_image: Some(band),
                },
            },
            wgpu::TexelCopyTextureInfo {
                texture,
                mip_level: 0,
                origin: wgpu::Origin3d { x: 0, y: rows.start, z: 0 },
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::Extent3d { width: cam.width, height: band, depth_or_array_layers: 1 },
        );
        Ok(())
    }
}

/// The bind groups of a render's rounds.
struct InRoundsBinds {
    sizing: wgpu::BindGroup,
    volume: RoundBinds,
}

/// The bind groups of a tile's estimator, field and volume passes.
struct TileBinds {
    estimator: wgpu::BindGroup,
    args: wgpu::BindGroup,
    field: FieldBinds,
    volume: wgpu::BindGroup,
}

/// The texture formats a render goes into.
pub const TEXTURE_FORMATS: [wgpu::TextureFormat; 5] = [
    wgpu::TextureFormat::Rgba8Unorm,
    wgpu::TextureFormat::Rgba8UnormSrgb,
    wgpu::TextureFormat::Bgra8Unorm,
    wgpu::TextureFormat::Bgra8UnormSrgb,
    wgpu::TextureFormat::Rgba32Float,
];

/// Refuses a camera no view can be rendered from ([`Camera::check`]).
fn check_camera(cam: &Camera) -> Result<()> {
    cam.check().map_err(|reason| Error::config(format!("the camera to render: {reason}")))
}

/// Refuses a camera no view can be rendered from, and a view whose pixels would not fit host
/// memory when read back.
pub fn check_view(cam: &Camera) -> Result<()> {
    check_camera(cam)?;
    crate::memory::check_render_size(cam.width, cam.height, crate::memory::host_available())
}

/// The texel layout a render of `camera` writes into `texture`, or why it cannot: the
/// texture must be a single-sampled 2D one of one layer, of the camera's size, in one of
/// `TEXTURE_FORMATS`, with `COPY_DST` usage.
pub fn texture_format(camera: &Camera, texture: &wgpu::Texture) -> Result<Format> {
    use wgpu::TextureFormat as F;
    let format = match texture.format() {
        F::Rgba32Float => Format::Rgba32Float,
        F::Rgba8Unorm | F::Rgba8UnormSrgb => Format::Rgba8,
        F::Bgra8Unorm | F::Bgra8UnormSrgb => Format::Bgra8,
        f => {
            return Err(Error::config(format!(
                "cannot render into a {f:?} texture: use one of {TEXTURE_FORMATS:?}"
            )))
        }
    };
    let size = texture.size();
    if texture.dimension() != wgpu::TextureDimension::D2
        || size.depth_or_array_layers != 1
        || texture.sample_count() != 1
    {
        return Err(Error::config("a render goes into a single-sampled 2D texture of one layer"));
    }
    if (size.width, size.height) != (camera.width, camera.height) {
        return Err(Error::config(format!(
            "the texture is {}x{}, the camera {}x{}: they must match",
            size.width, size.height, camera.width, camera.height
        )));
    }
    if !texture.usage().contains(wgpu::TextureUsages::COPY_DST) {
        return Err(Error::config("the texture needs COPY_DST usage for wgnerf to write it"));
    }
    Ok(format)
}

/// At most `tile_rays` rays, as many as one storage binding holds the rows of at
/// `samples_per_ray` samples each.
fn fit_tile(ctx: &GpuContext, tile_rays: u32, rows: &Rows, samples_per_ray: u32) -> Result<u32> {
    if tile_rays == 0 {
        return Err(Error::setting("tile_rays", "must be at least 1"));
    }
    let binding = ctx.limits.max_storage_buffer_binding_size;
    let per_sample = (rows.enc.max(rows.geo) as u64 * 4).max(32);
    let fit = binding / per_sample / samples_per_ray as u64;
    // Whole workgroups of rays where more than one fits.
    let fit = if fit >= 64 { fit / 64 * 64 } else { fit };
    if fit == 0 {
        return Err(Error::config(format!(
            "one ray of {samples_per_ray} samples exceeds the adapter's storage bindings ({binding} bytes); use fewer samples"
        )));
    }
    Ok(tile_rays.min(fit.min(u32::MAX as u64) as u32))
}
