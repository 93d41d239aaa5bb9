//! The seed model's configuration ([`TrainConfig`]): everything that decides the mathematics
//! of its training, serialised into run folders and checkpoints.
//!
//! Configuration structs are `#[non_exhaustive]` and read with `#[serde(default)]`: build them
//! from `Default` and assign fields, and files written before a field existed still read.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::kernels::adam::AdamSettings;
pub use crate::kernels::camera_rays::SampleFrom;
pub use crate::models::seed::network::NetConfig;
use crate::state::TrainState;

/// The most rays of one seed step (and of one chunk): 2^22, far beyond any useful batch,
/// low enough that a step's per-chunk bookkeeping stays small.
pub const MAX_BATCH_RAYS: u32 = 1 << 22;
/// The most stratified samples a ray takes.
pub const MAX_SAMPLES: u32 = 1024;

/// The seed model (vanilla NeRF): positional encoding, one MLP, stratified samples.
///
/// ```
/// let mut config = wgnerf::TrainConfig::default();
/// config.batch_rays = 1024;
/// config.validate()?;
/// // Older files lack fields that came later: they read as the defaults.
/// let read: wgnerf::TrainConfig = serde_json::from_str(r#"{"batch_rays": 1024}"#).unwrap();
/// assert_eq!(read, config);
/// # Ok::<(), wgnerf::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
#[non_exhaustive]
pub struct TrainConfig {
    /// The MLP's shape and encodings.
    pub net: NetConfig,
    /// Rays per step.
    pub batch_rays: u32,
    /// Stratified samples per ray.
    pub samples: u32,
    /// Where samples start along a ray (z-depth in camera space).
    pub near: f32,
    /// Where samples end along a ray.
    pub far: f32,
    /// Adam's initial learning rate.
    pub lr: f64,
    /// The learning rate is multiplied by `lr_decay` every `lr_decay_steps` steps: smoothly
    /// (`lr * decay^(step / steps)`, as the original NeRF and the reference do) unless
    /// `lr_staircase`, which applies it in whole steps.
    pub lr_decay: f64,
    /// Steps over which the learning rate falls by `lr_decay`.
    pub lr_decay_steps: u32,
    /// Decay in whole periods rather than smoothly.
    pub lr_staircase: bool,
    /// Adam's first-moment decay.
    pub beta1: f64,
    /// Adam's second-moment decay.
    pub beta2: f64,
    /// Adam's denominator floor.
    pub eps: f64,
    /// Where a step's rays come from.
    pub sample_from: SampleFrom,
    /// Seed of the initial weights and of every random choice.
    pub seed: u32,
    /// Background colour (grey level) composited behind every ray.
    pub background: f32,
    /// Rays per GPU chunk of a step (0: chosen from the adapter's limits).
    pub chunk_rays: u32,
}

impl Default for TrainConfig {
    /// The seed's hyperparameters.
    fn default() -> Self {
        TrainConfig {
            net: NetConfig::default(),
            batch_rays: 4096,
            samples: 64,
            near: crate::dataset::SYNTHETIC_BOUNDS.0,
            far: crate::dataset::SYNTHETIC_BOUNDS.1,
            lr: 4e-3,
            lr_decay: 0.25,
            lr_decay_steps: 50_000,
            lr_staircase: false,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            sample_from: SampleFrom::Single,
            seed: 0,
            background: 1.0,
            chunk_rays: 0,
        }
    }
}

impl TrainConfig {
    /// The learning rate of the update made at `step` (0-based, steps done before it).
    pub fn lr_at(&self, step: u32) -> f64 {
        let e = step as f64 / self.lr_decay_steps.max(1) as f64;
        self.lr * self.lr_decay.powf(if self.lr_staircase { e.floor() } else { e })
    }

    /// Step 0: Glorot-initialised parameters from the configuration's seed, in the network's
    /// order (any model: [`ModelConfig::initial_state`](crate::ModelConfig::initial_state)).
    pub fn initial_state(&self) -> Result<TrainState> {
        Ok(TrainState::at_start(self.net.layout()?.init_params(self.seed as u64)))
    }

    /// Refuses values no run could use, naming the flag (`--batch-rays ...`).
    pub fn validate(&self) -> Result<()> {
        self.net.validate()?;
        if self.batch_rays == 0 || self.batch_rays > MAX_BATCH_RAYS {
            return Err(Error::setting(
                "batch_rays",
                format!("{} must be between 1 and {MAX_BATCH_RAYS}", self.batch_rays),
            ));
        }
        if self.chunk_rays > MAX_BATCH_RAYS {
            return Err(Error::setting(
                "chunk_rays",
                format!(
                    "{} must be at most {MAX_BATCH_RAYS} (0: chosen from the adapter's limits)",
                    self.chunk_rays
                ),
            ));
        }
        if self.samples == 0 || self.samples > MAX_SAMPLES {
            return Err(Error::setting(
                "samples",
                format!("{} must be between 1 and {MAX_SAMPLES}", self.samples),
            ));
        }
        if !(self.near.is_finite() && self.far.is_finite() && self.near >= 0.0 && self.far > self.near) {
            return Err(Error::setting(
                "near",
                format!("{} and the far bound {} must be finite with 0 <= near < far", self.near, self.far),
            ));
        }
        let (lr, lr_decay, lr_decay_steps) = (self.lr, self.lr_decay, self.lr_decay_steps);
        let (beta1, beta2, eps) = (self.beta1, self.beta2, self.eps);
        AdamSettings { lr, lr_decay, lr_decay_steps, beta1, beta2, eps }.validate()?;
        crate::kernels::volume::check_background(self.background)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::TrainConfig;

    #[test]
    fn learning_rate_falls_by_the_decay_per_period() {
        let mut c = TrainConfig::default();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b;
        assert!(close(c.lr_at(0), 4e-3));
        assert!(close(c.lr_at(25_000), 2e-3), "smooth: half a period is a factor 0.5");
        assert!(close(c.lr_at(50_000), 1e-3));
        assert!(close(c.lr_at(100_000), 2.5e-4));
        c.lr_staircase = true;
        assert!(close(c.lr_at(49_999), 4e-3), "staircase: constant within a period");
        assert!(close(c.lr_at(50_000), 1e-3));
        assert!(close(c.lr_at(149_999), 2.5e-4));
    }

    #[test]
    fn bad_decay_is_refused() {
        for (decay, steps) in [(-0.5, 50_000), (f64::NAN, 50_000), (0.0, 50_000), (0.25, 0)] {
            let c = TrainConfig { lr_decay: decay, lr_decay_steps: steps, ..TrainConfig::default() };
            assert!(c.validate().is_err(), "decay {decay} per {steps} accepted");
        }
        assert!(TrainConfig::default().validate().is_ok());
    }

    #[test]
    fn huge_batches_are_refused_naming_the_setting() {
        for (batch, chunk, flag) in
            [(u32::MAX, 0, "batch_rays"), (0, 0, "batch_rays"), (4096, u32::MAX, "chunk_rays")]
        {
            let c = TrainConfig { batch_rays: batch, chunk_rays: chunk, ..TrainConfig::default() };
            let e = c.validate().unwrap_err().to_string();
            assert!(e.starts_with(flag), "{e}");
        }
        let c = TrainConfig { batch_rays: super::MAX_BATCH_RAYS, chunk_rays: 1024, ..TrainConfig::default() };
        assert!(c.validate().is_ok());
    }
}
