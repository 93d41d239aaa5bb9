//! Which model a run trains, as recorded in run folders and checkpoints (the seed's vanilla
//! NeRF, or the instant-ngp-class model: hash grid, occupancy grid, small MLPs), and a trained
//! model loaded on a GPU for rendering (`Model`).

use std::path::Path;
use std::sync::Arc;

use crate::camera::Camera;
use crate::checkpoint::Checkpoint;
use crate::error::Error;
use crate::estimator::SceneCube;
use crate::gpu::GpuContext;
use crate::ngp::field::{PointBuffers, PointDensity};
use crate::ngp::renderer::NgpRenderer;
use crate::renderer::{RenderSettings, RenderedView, Renderer};
use crate::trainer::TrainState;

use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::Result;
use crate::ngp::field::FieldLayout;
use crate::ngp::NgpConfig;
use crate::params::ParamLayout;

/// A model's whole configuration, tagged by its kind (`"model": "seed"` in JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "lowercase")]
pub enum ModelConfig {
    /// The seed's NeRF: positional encoding, one MLP, stratified samples.
    Seed(TrainConfig),
    /// instant-ngp's: hash grid, occupancy grid, small fused MLPs.
    Ngp(NgpConfig),
}

impl ModelConfig {
    pub fn validate(&self) -> Result<()> {
        match self {
            ModelConfig::Seed(c) => c.validate(),
            ModelConfig::Ngp(c) => c.validate(),
        }
    }

    /// The parameter ranges, in parameter-vector order.
    pub fn params(&self) -> Result<ParamLayout> {
        match self {
            ModelConfig::Seed(c) => {
                let net = c.net.layout()?;
                let mut layout = ParamLayout::default();
                layout.push("network", net.n_params, net.tensors());
                Ok(layout)
            }
            ModelConfig::Ngp(c) => Ok(FieldLayout::new(c)?.params),
        }
    }

    /// Adam's betas.
    pub fn betas(&self) -> (f64, f64) {
        match self {
            ModelConfig::Seed(c) => (c.beta1, c.beta2),
            ModelConfig::Ngp(c) => (c.beta1, c.beta2),
        }
    }

    /// Cells of the estimator's state that checkpoints keep (0: the estimator has none).
    pub fn estimator_cells(&self) -> u32 {
        match self {
            ModelConfig::Seed(_) => 0,
            ModelConfig::Ngp(c) => c.occupancy_res.pow(3),
        }
    }

    /// Step 0: initial parameters from the configuration's seed, Adam's moments zero.
    pub fn initial_state(&self) -> Result<TrainState> {
        match self {
            ModelConfig::Seed(c) => TrainState::initial(c),
            ModelConfig::Ngp(c) => {
                let params = FieldLayout::new(c)?.init_params(c.seed);
                let n = params.len();
                Ok(TrainState { step: 0, params, m: vec![0.0; n], v: vec![0.0; n] })
            }
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            ModelConfig::Seed(_) => "seed",
            ModelConfig::Ngp(_) => "ngp",
        }
    }
}

/// Rendering options a caller may change from the training configuration's.
#[derive(Clone, Copy, Debug, Default)]
pub struct RenderOptions {
    /// Rays per tile at most (bounds GPU memory).
    pub tile_rays: Option<u32>,
    /// The seed model's sampling bounds.
    pub near: Option<f32>,
    pub far: Option<f32>,
    /// The ngp model's early-termination threshold.
    pub min_transmittance: Option<f32>,
}

enum Loaded {
    Seed {
        renderer: Renderer,
        params: wgpu::Buffer,
    },
    Ngp {
        // Boxed: it is several times the seed variant's size.
        renderer: Box<NgpRenderer>,
        params: wgpu::Buffer,
        bits: wgpu::Buffer,
        density: PointDensity,
        field: FieldLayout,
    },
}

/// A trained model on a GPU, ready to render: what an app holds.
pub struct Model {
    ctx: Arc<GpuContext>,
    /// The configuration it was trained with.
    pub config: ModelConfig,
    /// Steps it was trained for.
    pub step: u32,
    loaded: Loaded,
}

impl Model {
    /// Loads the checkpoint at `path` (a file, or a run folder holding one).
    pub fn load(ctx: Arc<GpuContext>, path: &Path, options: RenderOptions) -> Result<Self> {
        Self::from_checkpoint(ctx, &Checkpoint::load(path)?, options)
    }

    pub fn from_checkpoint(ctx: Arc<GpuContext>, ck: &Checkpoint, options: RenderOptions) -> Result<Self> {
        let tile = options.tile_rays.unwrap_or(crate::renderer::DEFAULT_TILE_RAYS);
        let loaded = match &ck.model {
            ModelConfig::Seed(c) => {
                let layout = c.net.layout()?;
                let settings = RenderSettings {
                    near: options.near.unwrap_or(c.near),
                    far: options.far.unwrap_or(c.far),
                    tile_rays: tile,
                    ..RenderSettings::of(c)
                };
                let renderer = Renderer::new(ctx.clone(), &layout, settings)?;
                Loaded::Seed { renderer, params: ctx.storage_init("params", &ck.state.params) }
            }
            ModelConfig::Ngp(c) => {
                let mut renderer = NgpRenderer::new(ctx.clone(), c, tile)?;
                if let Some(t) = options.min_transmittance {
                    if !(0.0..1.0).contains(&t) {
                        return Err(Error::config(format!("--min-transmittance {t} must lie in [0, 1)")));
                    }
                    renderer.min_transmittance = t;
                }
                let occupancy = ck
                    .occupancy
                    .as_ref()
                    .ok_or_else(|| Error::config("an ngp checkpoint without its occupancy grid"))?;
                let field = FieldLayout::new(c)?;
                Loaded::Ngp {
                    renderer: Box::new(renderer),
                    params: ctx.storage_init("params", &ck.state.params),
                    bits: ctx.storage_init("occupancy bits", &occupancy.bits),
                    density: PointDensity::new(&ctx, &field)?,
                    field,
                }
            }
        };
        Ok(Model { ctx, config: ck.model.clone(), step: ck.state.step, loaded })
    }

    /// Renders `camera`; `progress(done, total)` in pixels as tiles finish.
    pub fn render(&self, camera: &Camera, progress: &mut dyn FnMut(u64, u64)) -> Result<RenderedView> {
        match &self.loaded {
            Loaded::Seed { renderer, params } => renderer.render(params, camera, progress),
            Loaded::Ngp { renderer, params, bits, .. } => renderer.render(params, bits, camera, progress),
        }
    }

    /// The scene cube of an ngp model (`None` for the seed's, which has only near and far).
    pub fn scene_cube(&self) -> Option<SceneCube> {
        match &self.config {
            ModelConfig::Ngp(c) => c.cube,
            ModelConfig::Seed(_) => None,
        }
    }

    /// Density σ at `points` given in unit coordinates of the scene cube (ngp models only).
    pub fn densities(&self, points: &[[f32; 3]]) -> Result<Vec<f32>> {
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
            let v: Vec<[f32; 4]> = part.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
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
}
