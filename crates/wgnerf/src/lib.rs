//! wgnerf: neural radiance fields trained and rendered with WGSL compute shaders on any GPU
//! that wgpu drives (Vulkan, Metal, DX12), or on lavapipe without one.

pub mod camera;
pub mod cpu;
pub mod error;
pub mod gpu;
pub mod kernels;
pub mod network;
pub mod rng;
pub mod shaders;

pub use error::{Error, Result};
pub mod config;
pub mod renderer;
pub mod trainer;
