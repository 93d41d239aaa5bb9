//! Plain-Rust references of every GPU pass, in f64, written for clarity rather than speed.
//! Each kernel's mirrors the WGSL file of the same name; the tests run both on the same
//! inputs. `rays`, `encode`, `mlp`, `composite` and `loss` are the seed model in its original
//! terms (its network's parameter order, vanilla NeRF's compositing); chained together
//! (`step`, `ngp_step`), the references are a whole training step of each model.

pub mod adam;
pub mod camera_rays;
pub mod composite;
pub mod encode;
pub mod frequency_encoding;
pub mod fused_mlp;
pub mod hash_grid;
pub mod loss;
pub mod march;
pub mod mlp;
pub mod ngp_step;
pub mod occupancy;
pub mod rays;
pub mod sparsity;
pub mod spherical_harmonics;
pub mod step;
pub mod stratified;
pub mod visibility;
pub mod volume;
