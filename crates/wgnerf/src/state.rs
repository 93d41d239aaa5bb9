//! What training reaches, in the terms every layer shares: the parameter vector with Adam's
//! moments, and the occupancy grid's cells. Checkpoints store these; models fill them.

/// A run's step, parameters and Adam's moments.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainState {
    /// Steps completed.
    pub step: u32,
    /// The parameter vector (the model's `ParamLayout` says which range is what; the seed's
    /// is in its network's order).
    pub params: Vec<f32>,
    /// Adam's first moments, one per parameter.
    pub m: Vec<f32>,
    /// Adam's second moments, one per parameter.
    pub v: Vec<f32>,
}

impl TrainState {
    /// Step 0 at `params`, Adam's moments zero.
    pub fn at_start(params: Vec<f32>) -> Self {
        let n = params.len();
        TrainState { step: 0, params, m: vec![0.0; n], v: vec![0.0; n] }
    }
}

/// The estimator's state (the occupancy grid): optical thickness per cell and the bitfield.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyState {
    /// Optical thickness per cell, as the last update left it.
    pub density: Vec<f32>,
    /// Occupied cells, one bit each, 32 to a word.
    pub bits: Vec<u32>,
}

impl OccupancyState {
    /// The mean optical thickness over the cells (the update's own mean, up to rounding).
    pub fn mean_density(&self) -> f32 {
        let sum: f64 = self.density.iter().copied().map(f64::from).sum();
        (sum / self.density.len().max(1) as f64) as f32
    }
}
