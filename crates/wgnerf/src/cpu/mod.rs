//! Plain-Rust references of every GPU pass, in f64, written for clarity rather than speed.
//! Each mirrors the WGSL file of the same name; the tests run both on the same inputs.
//! Chained together (`step`), they are a whole training step.

pub mod adam;
pub mod composite;
pub mod encode;
pub mod loss;
pub mod mlp;
pub mod rays;
pub mod step;
pub mod volume;
