//! A trained model loaded on a GPU for rendering ([`Model`]): what an app holds.

use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;

use crate::camera::Camera;
use crate::dataset::Aabb;
use crate::error::{Error, Result};
use crate::estimator::SceneCube;
use crate::gpu::GpuContext;
use crate::models::field::SampleBuffers;
use crate::models::ngp::field::{FieldLayout, Inference, PointBuffers, PointDensity};
use crate::models::renderer::{RenderSettings, Renderer};
use crate::models::seed::field::SeedField;
use crate::models::{Checkpoint, ModelConfig};
use crate::picture::RenderedView;

/// Rays per render tile by default (`RenderOptions::tile_rays`).
pub use crate::models::renderer::DEFAULT_TILE_RAYS;

/// Rendering options a caller may change from the training configuration's (`None`: the
/// model's own). Built from `Default` and field assignment.
#[derive(Clone, Copy, Debug, Default)]
#[non_exhaustive]
pub struct RenderOptions {
    /// Rays per tile at most (bounds GPU memory).
    pub tile_rays: Option<u32>,
    /// The seed model's near sampling bound.
    pub near: Option<f32>,
    /// The seed model's far sampling bound.
    pub far: Option<f32>,
    /// The early-termination threshold: a ray stops where its transmittance falls below it
    /// (by default 1e-4 for ngp models and 0, the whole integral, for the seed's).
    pub min_transmittance: Option<f32>,
    /// Render only what lies inside this box (world coordinates), as instant-ngp's crop box
    /// does; ngp models only (see [`Model::set_crop`]).
    pub crop: Option<Aabb>,
}

enum Loaded {
    // Boxed: the variants' sizes differ by hundreds of bytes (either way, with the features).
    Seed {
        renderer: Box<Renderer>,
        params: wgpu::Buffer,
    },
    Ngp {
        renderer: Box<Renderer>,
        params: wgpu::Buffer,
        bits: wgpu::Buffer,
        density: Box<PointDensity>,
        field: Box<FieldLayout>,
    },
}

pub use crate::kernels::view_tiles::Show;
pub use crate::models::renderer::TEXTURE_FORMATS;

/// A trained model on a GPU, ready to render: what an app holds.
///
/// ```no_run
/// use std::sync::Arc;
/// use wgnerf::glam::DVec3;
/// use wgnerf::{Camera, GpuContext, Model, RenderOptions};
///
/// # fn main() -> wgnerf::Result<()> {
/// let ctx = Arc::new(GpuContext::new(None)?);
/// let model = Model::load(ctx, std::path::Path::new("runs/latest"), RenderOptions::default())?;
/// let camera = Camera::look_at(DVec3::new(0.0, -4.0, 2.0), DVec3::ZERO, DVec3::Z, 80.0, 128, 128);
/// let view = model.render(&camera)?;
/// wgnerf::picture::save(&wgnerf::picture::rgb_image(&view)?, std::path::Path::new("view.png"))?;
/// # Ok(())
/// # }
/// ```
pub struct Model {
    ctx: Arc<GpuContext>,
    config: ModelConfig,
    step: u32,
    loaded: Loaded,
}

impl Model {
    /// Refuses what a render of `camera` would refuse before it starts: the camera itself
    /// ([`Camera::check`]) and a view whose pixels would not fit host memory. A tool checks
    /// every pose of a long render this way before the first.
    pub fn check_camera(camera: &Camera) -> Result<()> {
        crate::models::renderer::check_view(camera)
    }

    /// The configuration it was trained with.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Steps it was trained for.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// Loads the checkpoint at `path` (a file, or a run folder holding one) onto `ctx`'s device.
    pub fn load(ctx: Arc<GpuContext>, path: &Path, options: RenderOptions) -> Result<Self> {
        Self::from_checkpoint(ctx, &Checkpoint::load(path)?, options)
    }

    /// Loads `ck` (already read, or made in code) for rendering, once [`Checkpoint::check`]
    /// finds nothing wrong with it.
    pub fn from_checkpoint(ctx: Arc<GpuContext>, ck: &Checkpoint, options: RenderOptions) -> Result<Self> {
        ck.check()
            .map_err(|reason| Error::config(format!("checkpoint at step {}: {reason}", ck.state.step)))?;
        ctx.clone().scoped(|| Self::build(ctx, ck, options))
    }

    fn build(ctx: Arc<GpuContext>, ck: &Checkpoint, options: RenderOptions) -> Result<Self> {
        let tile = options.tile_rays.unwrap_or(crate::models::renderer::DEFAULT_TILE_RAYS);
        for (name, v) in [("near", options.near), ("far", options.far)] {
            if let Some(v) = v.filter(|v| !v.is_finite()) {
                return Err(Error::setting(name, format!("{v} must be a finite depth")));
            }
        }
        if let Some(t) = options.min_transmittance {
            if !(0.0..1.0).contains(&t) {
                return Err(Error::setting("min_transmittance", format!("{t} must lie in [0, 1)")));
            }
        }
        let loaded = match &ck.model {
            ModelConfig::Seed(c) => {
                let settings = RenderSettings {
                    near: options.near.unwrap_or(c.near),
                    far: options.far.unwrap_or(c.far),
                    tile_rays: tile,
                    ..RenderSettings::of(c)
                };
                let mut renderer = Renderer::seed(ctx.clone(), c, &settings)?;
                if let Some(t) = options.min_transmittance {
                    renderer.min_transmittance = t;
                }
                renderer.set_crop(options.crop)?;
                // Seed checkpoints keep the network's parameter order.
                let params = SeedField::new(&c.net)?.from_net_params(&ck.state.params)?;
                Loaded::Seed { renderer: Box::new(renderer), params: ctx.storage_init("params", &params) }
            }
            ModelConfig::Ngp(c) => {
                let mut renderer = Renderer::ngp(ctx.clone(), c, tile)?;
                if let Some(t) = options.min_transmittance {
                    renderer.min_transmittance = t;
                }
                renderer.set_crop(options.crop)?;
                let occupancy = ck
                    .occupancy
                    .as_ref()
                    .ok_or_else(|| Error::config("an ngp checkpoint without its occupancy grid"))?;
                renderer.min_alpha = c.skipped_alpha(occupancy.mean_density());
                let field = FieldLayout::new(c)?;
                Loaded::Ngp {
                    renderer: Box::new(renderer),
                    params: ctx.storage_init("params", &ck.state.params),
                    bits: ctx.storage_init("occupancy bits", &occupancy.bits),
                    density: Box::new(PointDensity::new(&ctx, &field)?),
                    field: Box::new(field),
                }
            }
        };
        Ok(Model { ctx, config: ck.model.clone(), step: ck.state.step, loaded })
    }

    /// Renders `camera` to pixels.
    pub fn render(&self, camera: &Camera) -> Result<RenderedView> {
        self.render_with_progress(camera, &mut |_, _| ControlFlow::Continue(()))
    }

    /// Renders `camera`, calling `progress(done, total)` in pixels as tiles finish (large
    /// views take a while on slow adapters); [`ControlFlow::Break`] stops it at once with
    /// [`Error::Stopped`] (a signal, a closed window).
    pub fn render_with_progress(
        &self,
        camera: &Camera,
        progress: &mut dyn FnMut(u64, u64) -> ControlFlow<()>,
    ) -> Result<RenderedView> {
        self.ctx.scoped(|| self.render_unscoped(camera, progress))
    }

    fn render_unscoped(
        &self,
        camera: &Camera,
        progress: &mut dyn FnMut(u64, u64) -> ControlFlow<()>,
    ) -> Result<RenderedView> {
        match &self.loaded {
            Loaded::Seed { renderer, params } => renderer.render(params, None, camera, progress),
            Loaded::Ngp { renderer, params, bits, .. } => {
                renderer.render(params, Some(bits), camera, progress)
            }
        }
    }

    /// Renders `camera` into mip level 0 of `texture`, an app's 2D texture on this model's
    /// device ([`GpuContext::from_device`]) of the camera's size with `COPY_DST` usage, in one of
    /// [`TEXTURE_FORMATS`]. RGB is the render's colour over the model's background (the image
    /// values training fitted, so an sRGB format displays them as the photos looked), A the
    /// accumulated opacity; 8-bit formats clamp to [0, 1] and round. The render stays on the
    /// GPU: see [`record_into_texture`](Model::record_into_texture), which this submits.
    pub fn render_into_texture(&self, camera: &Camera, texture: &wgpu::Texture) -> Result<()> {
        self.ctx.scoped(|| {
            let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
            self.record_unscoped(camera, 0..camera.height, Show::Colour, texture, &mut encoder)?;
            self.ctx.queue.submit([encoder.finish()]);
            // A texture of another device, say, is a validation error rather than a panic.
            self.ctx.check()
        })
    }

    /// Records the render of [`render_into_texture`](Model::render_into_texture) into the app's
    /// `encoder`, to run when the app submits it (after the commands recorded before it).
    /// Nothing is read back: the GPU takes each tile where the last one ended, and the host
    /// records as many tiles as the densest view could need, so a view costs some empty
    /// dispatches beyond its tiles. The texture is checked here; errors in recording show when
    /// the app finishes the encoder.
    pub fn record_into_texture(
        &self,
        camera: &Camera,
        texture: &wgpu::Texture,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<()> {
        self.ctx.scoped(|| self.record_unscoped(camera, 0..camera.height, Show::Colour, texture, encoder))
    }

    /// Records the render of the band `rows` of `camera`'s view only, into the same rows of
    /// `texture`, showing `show` (the colour, the depth or the opacity): a view cut into bands
    /// across an app's frames, so that none of them waits long. The other rows of the texture
    /// keep what they held.
    pub fn record_rows_into_texture(
        &self,
        camera: &Camera,
        rows: std::ops::Range<u32>,
        show: Show,
        texture: &wgpu::Texture,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<()> {
        self.ctx.scoped(|| self.record_unscoped(camera, rows, show, texture, encoder))
    }

    fn record_unscoped(
        &self,
        camera: &Camera,
        rows: std::ops::Range<u32>,
        show: Show,
        texture: &wgpu::Texture,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<()> {
        let format = crate::models::renderer::texture_format(camera, texture)?;
        let (renderer, params, bits) = match &self.loaded {
            Loaded::Seed { renderer, params } => (renderer, params, None),
            Loaded::Ngp { renderer, params, bits, .. } => (renderer, params, Some(bits)),
        };
        renderer.record_into_texture(params, bits, camera, rows, show, texture, format, encoder)
    }

    /// Renders from now on only what lies inside `crop` (world coordinates; `None`: all of
    /// it). A box that is not one (a corner not finite, a low not below its high) or a seed
    /// model (no scene box) is an error.
    pub fn set_crop(&mut self, crop: Option<Aabb>) -> Result<()> {
        self.renderer_mut().set_crop(crop)
    }

    /// The crop box renders keep to.
    pub fn crop(&self) -> Option<Aabb> {
        match &self.loaded {
            Loaded::Seed { renderer, .. } | Loaded::Ngp { renderer, .. } => renderer.crop(),
        }
    }

    fn renderer_mut(&mut self) -> &mut Renderer {
        match &mut self.loaded {
            Loaded::Seed { renderer, .. } | Loaded::Ngp { renderer, .. } => renderer,
        }
    }

    /// The scene cube of an ngp model (`None` for the seed's, which has only near and far).
    pub fn scene_cube(&self) -> Option<SceneCube> {
        match &self.config {
            ModelConfig::Ngp(c) => c.cube,
            ModelConfig::Seed(_) => None,
        }
    }

    /// Where the field's grids hold a point of the cube's unit coordinates: the point itself,
    /// or with `NgpConfig::contract` its contraction.
    fn grid_point(&self, p: [f32; 3]) -> [f32; 3] {
        match &self.config {
            ModelConfig::Ngp(c) if c.contract => crate::estimator::contract_unit(p).0,
            _ => p,
        }
    }

    /// Density σ at `points` given in unit coordinates of the scene cube (ngp models only);
    /// a point that is not finite is refused.
    pub fn densities(&self, points: &[[f32; 3]]) -> Result<Vec<f32>> {
        self.ctx.scoped(|| self.densities_unscoped(points))
    }

    fn densities_unscoped(&self, points: &[[f32; 3]]) -> Result<Vec<f32>> {
        check_points(points)?;
        let Loaded::Ngp { params, density, field, .. } = &self.loaded else {
            return Err(Error::config(
                "densities at points need an ngp model (the seed model has no scene box)",
            ));
        };
        let ctx = &self.ctx;
        let chunk = (1u32 << 16) as usize;
        let e = field.enc_width() as u64;
        let pts = ctx.storage("density points", chunk as u64 * 16);
        let enc = ctx.storage("density enc", chunk as u64 * e * 4);
        let geo = ctx.storage("density geo", chunk as u64 * 16 * 4);
        let batch = ctx.create_buffer("density batch", 16, crate::gpu::storage_usage());
        let binds = density.bind(
            ctx,
            field,
            0,
            &PointBuffers { batch: &batch, params, points: &pts, enc: &enc, geo: &geo },
        );
        let mut out = Vec::with_capacity(points.len());
        for part in points.chunks(chunk) {
            let v: Vec<[f32; 4]> = part
                .iter()
                .map(|p| {
                    let g = self.grid_point(*p);
                    [g[0], g[1], g[2], 0.0]
                })
                .collect();
            ctx.queue.write_buffer(&pts, 0, bytemuck::cast_slice(&v));
            let record = crate::kernels::BatchGpu { n_points: part.len() as u32, ..Default::default() };
            ctx.queue.write_buffer(&batch, 0, bytemuck::bytes_of(&record));
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            {
                let mut pass = encoder.begin_compute_pass(&Default::default());
                density.record(&mut pass, &binds, part.len() as u32);
            }
            ctx.queue.submit([encoder.finish()]);
            let g: Vec<f32> = ctx.read(&geo, 0, part.len() * 16)?;
            out.extend(g.chunks(16).map(|r| r[0].min(15.0).exp()));
        }
        Ok(out)
    }

    /// The colour MLP's RGB (sigmoid, in [0, 1]) at `points` in unit coordinates of the scene
    /// cube, seen looking from each point towards the cube's centre (ngp models only). That
    /// direction is a stand-in for "looking inward along the normal": it needs no gradient of
    /// the density and is the view of a camera outside a surface that faces outward. A point
    /// that is not finite is refused.
    pub fn colours(&self, points: &[[f32; 3]]) -> Result<Vec<[f32; 3]>> {
        self.ctx.scoped(|| self.colours_unscoped(points))
    }

    fn colours_unscoped(&self, points: &[[f32; 3]]) -> Result<Vec<[f32; 3]>> {
        check_points(points)?;
        let Loaded::Ngp { params, field, .. } = &self.loaded else {
            return Err(Error::config(
                "colours at points need an ngp model (the seed model has no scene box)",
            ));
        };
        let ctx = &self.ctx;
        let inference = Inference::new(ctx, field)?;
        let chunk = (1u32 << 16) as usize;
        let samples = ctx.storage("colour samples", chunk as u64 * 32);
        let enc = ctx.storage("colour enc", chunk as u64 * field.enc_width() as u64 * 4);
        let geo = ctx.storage("colour geo", chunk as u64 * field.geo_width() as u64 * 4);
        let rgb = ctx.storage("colour rgb", chunk as u64 * 16);
        let batch = ctx.create_buffer("colour batch", 16, crate::gpu::storage_usage());
        let binds = inference.bind(
            ctx,
            field,
            &SampleBuffers { batch: &batch, params, samples: &samples, enc: &enc, geo: &geo, rgb: &rgb },
        );
        let mut out = Vec::with_capacity(points.len());
        for part in points.chunks(chunk) {
            // Packed like the estimator's samples: (u, t), (unit direction, dt).
            let v: Vec<[f32; 4]> = part
                .iter()
                .flat_map(|p| {
                    let d = p.map(|c| 0.5 - c);
                    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    // At the centre itself any direction will do.
                    let d = if len > 1e-6 { d.map(|c| c / len) } else { [0.0, 0.0, 1.0] };
                    let g = self.grid_point(*p);
                    [[g[0], g[1], g[2], 0.0], [d[0], d[1], d[2], 0.0]]
                })
                .collect();
            ctx.queue.write_buffer(&samples, 0, bytemuck::cast_slice(&v));
            let record = crate::kernels::BatchGpu { n_samples: part.len() as u32, ..Default::default() };
            ctx.queue.write_buffer(&batch, 0, bytemuck::bytes_of(&record));
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            {
                let mut pass = encoder.begin_compute_pass(&Default::default());
                inference.record_direct(&mut pass, &binds, part.len() as u32);
            }
            ctx.queue.submit([encoder.finish()]);
            let c: Vec<f32> = ctx.read(&rgb, 0, part.len() * 4)?;
            out.extend(c.chunks(4).map(|r| [r[0], r[1], r[2]]));
        }
        Ok(out)
    }
}

/// Refuses a point that is not finite: the field has no value there.
fn check_points(points: &[[f32; 3]]) -> Result<()> {
    match points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        Some(i) => Err(Error::config(format!("point {i} {:?} is not finite", points[i]))),
        None => Ok(()),
    }
}
