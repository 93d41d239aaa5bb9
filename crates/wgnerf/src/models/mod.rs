//! The models and what they share: each model's folder holds its configuration, its field
//! and its learner (`ngp`: hash grid, occupancy grid, small fused MLPs; `seed`: the seed's
//! vanilla NeRF); `learner` is the core both learners rest on, `renderer` renders any
//! model's field. [`ModelConfig`] names a model with its whole configuration, as run folders
//! and checkpoints record it.

#[doc(hidden)]
pub mod field;
#[doc(hidden)]
pub mod learner;
pub mod ngp;
#[doc(hidden)]
pub mod rays;
#[doc(hidden)]
pub mod renderer;
pub mod seed;

use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::checkpoint::CheckpointConfig;
use crate::error::{Error, Result};
use crate::params::{ParamLayout, ParamRange};
use std::sync::Arc;

use crate::dataset::Dataset;
use crate::gpu::GpuContext;
use crate::state::{OccupancyState, TrainState};
use learner::Learner;
use ngp::field::FieldLayout;
use ngp::learner::NgpLearner;
use ngp::NgpConfig;
use seed::learner::SeedTrainer;
use seed::TrainConfig;

/// The learner of `config` on `dataset`'s training views, from `state` (and the occupancy
/// grid's, for models that have one; `None` starts it empty). The caller has checked the
/// views (`Dataset::require_training`, before fitting the model to them).
#[doc(hidden)]
pub fn learner_for(
    ctx: Arc<GpuContext>,
    config: &ModelConfig,
    dataset: &Dataset,
    state: &TrainState,
    occupancy: Option<&OccupancyState>,
) -> Result<Box<dyn Learner>> {
    let (cams, imgs) = dataset.training_views();
    Ok(match config {
        ModelConfig::Seed(c) => Box::new(SeedTrainer::new(ctx, c.clone(), &cams, &imgs, state)?),
        ModelConfig::Ngp(c) => Box::new(NgpLearner::new(ctx, c.clone(), &cams, &imgs, state, occupancy)?),
    })
}

/// A checkpoint of any model: what [`Model`](crate::Model) renders and
/// [`Trainer::resume`](crate::Trainer::resume) continues.
pub type Checkpoint = crate::checkpoint::Checkpoint<ModelConfig>;

/// One training image's learned pose correction (camera refinement): training saw that
/// image's camera turned by `rotation` about its centre, and the centre moved by `translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraCorrection {
    /// The rotation vector (radians, world axes).
    pub rotation: glam::DVec3,
    /// The centre's move, in world units.
    pub translation: glam::DVec3,
    /// That move in sides of the scene cube.
    pub shift: f64,
}

impl CameraCorrection {
    /// The camera's turn, in degrees.
    pub fn degrees(&self) -> f64 {
        self.rotation.length().to_degrees()
    }

    /// `camera` as training saw it (its image's own camera, at any size).
    pub fn apply(&self, camera: &Camera) -> Camera {
        let turn = glam::DMat4::from_quat(glam::DQuat::from_scaled_axis(self.rotation));
        let mut c2w = turn * camera.c2w;
        c2w.w_axis = (camera.origin() + self.translation).extend(1.0);
        Camera { c2w, ..camera.clone() }
    }
}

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
    /// Refuses values no run could use, naming the flag.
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
            ModelConfig::Ngp(c) => c.occupancy_res.saturating_pow(3),
        }
    }

    /// Step 0: initial parameters from the configuration's seed, Adam's moments zero.
    pub fn initial_state(&self) -> Result<TrainState> {
        match self {
            ModelConfig::Seed(c) => c.initial_state(),
            ModelConfig::Ngp(c) => Ok(TrainState::at_start(FieldLayout::new(c)?.init_params(c.seed))),
        }
    }

    /// `"seed"` or `"ngp"`, as `--model` takes it.
    pub fn name(&self) -> &'static str {
        match self {
            ModelConfig::Seed(_) => "seed",
            ModelConfig::Ngp(_) => "ngp",
        }
    }

    /// Camera refinement's (`NgpConfig::camera_lr`) learned correction of each training
    /// image's pose, in training-view order, from the parameters `params`; empty for a model
    /// without it.
    pub fn camera_corrections(&self, params: &[f32]) -> Result<Vec<CameraCorrection>> {
        let ModelConfig::Ngp(c) = self else { return Ok(Vec::new()) };
        let layout = FieldLayout::new(c)?;
        let Some(range) = layout.params.range("poses") else { return Ok(Vec::new()) };
        let size = c
            .cube
            .map(|k| k.size as f64)
            .ok_or_else(|| Error::config("a model with camera refinement needs its scene cube (`cube`)"))?;
        let table = params.get(range.span()).ok_or_else(|| {
            Error::config(format!("{} parameters hold no pose corrections at {}", params.len(), range.offset))
        })?;
        let vec3 = |v: &[f32]| glam::DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64);
        Ok(table
            .chunks_exact(crate::kernels::poses::PER_IMAGE)
            .map(|e| {
                let tau = vec3(&e[4..7]);
                CameraCorrection { rotation: vec3(&e[..3]), translation: size * tau, shift: tau.length() }
            })
            .collect())
    }

    /// The grey level renders and scores composite on.
    pub fn background(&self) -> f32 {
        match self {
            ModelConfig::Seed(c) => c.background,
            ModelConfig::Ngp(c) => c.background,
        }
    }
}

impl CheckpointConfig for ModelConfig {
    fn validate(&self) -> Result<()> {
        ModelConfig::validate(self)
    }
    fn ranges(&self) -> Result<Vec<ParamRange>> {
        Ok(self.params()?.ranges)
    }
    fn estimator_cells(&self) -> u32 {
        ModelConfig::estimator_cells(self)
    }
    fn betas(&self) -> (f64, f64) {
        ModelConfig::betas(self)
    }
    fn from_version_1(config: serde_json::Value) -> Result<Self> {
        serde_json::from_value(config).map(ModelConfig::Seed).map_err(|e| Error::config(e.to_string()))
    }
}
