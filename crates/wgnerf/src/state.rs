//! What training reaches, in the terms every layer shares: the parameter vector with Adam's
//! moments, and the occupancy grid's cells with what was last measured through it.
//! Checkpoints store these; models fill them.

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

/// The estimator's state (the occupancy grid): optical thickness per cell and the bitfield,
/// and the learner's last measurement of the samples its rays take through it.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyState {
    /// Optical thickness per cell, as the last update left it.
    pub density: Vec<f32>,
    /// Occupied cells, one bit each, 32 to a word.
    pub bits: Vec<u32>,
    /// `None` before the first measurement (and in files written before it was kept).
    pub measured: Option<RayBudget>,
}

/// The most samples a ray may march (`NgpConfig::max_samples_per_ray`).
pub const MAX_SAMPLES_PER_RAY: u32 = 4096;

/// Samples per ray of a step: those its estimator marched and those it trained on (the
/// samples a ray visits before it terminates).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SamplesPerRay {
    /// Marched through the occupied cells, on average.
    pub marched: f64,
    /// Before the ray's transmittance fell below the threshold: what the step trained on.
    pub kept: f64,
}

/// The ray count a learner adapted to its grid, and the samples a ray it measured: with it, a
/// resumed run draws the rays the uninterrupted one would.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RayBudget {
    /// Rays a step draws.
    pub rays_per_step: u32,
    /// The samples a ray marched and kept at that measurement.
    pub per_ray: SamplesPerRay,
}

impl RayBudget {
    /// Whether a file's numbers could be a measurement: rays, and finite means with no more
    /// kept than marched and no more marched than a ray may take.
    pub fn is_valid(&self) -> bool {
        let SamplesPerRay { marched: m, kept: k } = self.per_ray;
        self.rays_per_step > 0
            && k.is_finite()
            && m.is_finite()
            && 0.0 <= k
            && k <= m
            && m <= MAX_SAMPLES_PER_RAY as f64
    }
}

impl OccupancyState {
    /// The mean optical thickness over the cells (the update's own mean, up to rounding).
    pub fn mean_density(&self) -> f32 {
        let sum: f64 = self.density.iter().copied().map(f64::from).sum();
        (sum / self.density.len().max(1) as f64) as f32
    }
}
