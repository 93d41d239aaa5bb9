//! Which model a run trains, as recorded in run folders and checkpoints: the seed's vanilla
//! NeRF, or the instant-ngp-class model (hash grid, occupancy grid, small MLPs).

use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::Result;
use crate::params::ParamLayout;

/// A model's whole configuration, tagged by its kind (`"model": "seed"` in JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "lowercase")]
pub enum ModelConfig {
    /// The seed's NeRF: positional encoding, one MLP, stratified samples.
    Seed(TrainConfig),
}

impl ModelConfig {
    pub fn validate(&self) -> Result<()> {
        match self {
            ModelConfig::Seed(c) => c.validate(),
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
        }
    }

    /// Adam's betas.
    pub fn betas(&self) -> (f64, f64) {
        match self {
            ModelConfig::Seed(c) => (c.beta1, c.beta2),
        }
    }

    /// Cells of the estimator's state that checkpoints keep (0: the estimator has none).
    pub fn estimator_cells(&self) -> u32 {
        match self {
            ModelConfig::Seed(_) => 0,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            ModelConfig::Seed(_) => "seed",
        }
    }
}
