//! The instant-ngp-class model: a multiresolution hash grid and spherical harmonics feeding two
//! small fused MLPs (`field`), an occupancy grid that places packed samples
//! (`crate::estimator`), and volume rendering over the packed ray ranges with early
//! termination (`kernels::volume`); `learner` runs a training step as one GPU submission, and
//! `models::renderer` renders its views as every model's.

pub mod config;
// The model's GPU plumbing: public for the command-line tools, not part of the API.
#[doc(hidden)]
pub mod field;
#[doc(hidden)]
pub mod learner;
// The whole step on the CPU, for the tests.
#[cfg(feature = "internals")]
pub mod reference;
#[doc(hidden)]
pub mod sampler;

pub use config::*;
