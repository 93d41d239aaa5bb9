//! Plain-Rust references of every GPU pass, in f64, written for clarity rather than speed.
//! Each kernel's mirrors the WGSL file of the same name; the tests run both on the same
//! inputs. `rays`, `composite` and `loss` are the seed model's in its original terms (vanilla
//! NeRF's compositing; its encoding and network are `models::seed::reference`'s). Chained together, the
//! references are a whole training step of each model: `models::seed::reference` and
//! `models::ngp::reference`.

pub mod adam;
pub mod appearance;
pub mod camera_rays;
pub mod composite;
pub mod dispatch_args;
pub mod frequency_encoding;
pub mod fused_mlp;
pub mod hash_grid;
pub mod loss;
pub mod march;
pub mod matmul;
pub mod occupancy;
pub mod poses;
pub mod rays;
pub mod rounds;
pub mod sparsity;
pub mod spherical_harmonics;
pub mod stratified;
pub mod view_tiles;
pub mod visibility;
pub mod volume;
