//! wgnerf: neural radiance fields trained and rendered with WGSL compute shaders on any GPU
//! that wgpu drives (Vulkan, Metal, DX12), or on lavapipe without one.
//!
//! The pieces, bottom up: [`gpu`] (adapter, limits, kernels), [`kernels`] (one host wrapper
//! per WGSL file, each mirrored by a CPU reference in [`cpu`]), [`trainer`] (a training step
//! on the GPU), [`renderer`] (tile-by-tile rendering), [`training`] (the loop), [`dataset`],
//! [`scene`] (the built-in scene), [`checkpoint`], [`picture`] and [`metrics`]; for
//! outputs, [`camera_path`] (orbits, nerfstudio camera paths), [`video`] and [`mesh`].

pub mod camera;
pub mod camera_path;
pub mod checkpoint;
pub mod config;
pub mod cpu;
pub mod dataset;
pub mod error;
pub mod estimator;
pub mod gpu;
pub mod io;
pub mod kernels;
pub mod memory;
pub mod mesh;
pub mod metrics;
pub mod mlp;
pub mod model;
pub mod network;
pub mod ngp;
pub mod params;
pub mod picture;
pub mod profile;
pub mod renderer;
pub mod rng;
pub mod scene;
pub mod shaders;
pub mod trainer;
pub mod training;
pub mod video;

pub use error::{Error, Result};
