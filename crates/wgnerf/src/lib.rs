//! wgnerf: neural radiance fields trained and rendered with WGSL compute shaders on any GPU
//! that wgpu drives (Vulkan, Metal, DX12), or on lavapipe without one.
//!
//! An app needs five things, all at the crate root:
//!
//! - [`GpuContext`]: a device wgnerf opens ([`GpuContext::new`]) or the app's own wgpu
//!   `Device` and `Queue` ([`GpuContext::from_device`]).
//! - [`Dataset`]: posed images, loaded from any supported layout ([`Dataset::load`]), the
//!   built-in scene ([`scene::builtin`]) or built in code from [`View`]s.
//! - [`Trainer`]: a model learning a dataset, one [`Trainer::step`] at a time or
//!   [`Trainer::run`] with an [`Observer`] that hears of log points and evaluations.
//! - [`Model`]: a trained model loaded from a [`Checkpoint`] that renders a [`Camera`] to
//!   pixels ([`Model::render`]) or into the app's texture ([`Model::render_into_texture`]).
//! - [`ModelConfig`]: which model and its hyperparameters ([`NgpConfig`], the default, or the
//!   seed's [`TrainConfig`]).
//!
//! ```no_run
//! use std::sync::Arc;
//! use wgnerf::{scene, GpuContext, ModelConfig, Trainer};
//!
//! # fn main() -> wgnerf::Result<()> {
//! let ctx = Arc::new(GpuContext::new(None)?);
//! let data = scene::builtin(scene::SceneViews::default());
//! let mut trainer = Trainer::new(ctx, ModelConfig::Ngp(scene::ngp_config()), &data)?;
//! let summary = trainer.run(&scene::ngp_schedule(), &data.val, &mut wgnerf::trainer::Quiet)?;
//! println!("held-out PSNR {:?} dB", summary.val_psnr);
//! # Ok(())
//! # }
//! ```
//!
//! Outputs beside renders: [`picture`] (PNG, EXR), [`camera_path`] (orbits, nerfstudio camera
//! paths), [`video`], [`mesh`] and [`metrics`].
//!
//! # Features
//!
//! - `exr` (default): OpenEXR output in [`picture::save_exr`]; without it that returns an error.
//! - `validation`: naga validation of the WGSL sources without a GPU (the tests use it; it
//!   implies `internals`).
//! - `internals`: makes the GPU plumbing public for wgnerf's own tests and benchmarks: the
//!   `kernels` (one host wrapper per WGSL file), their CPU references in `cpu`, the `shaders`
//!   sources, and `gpu`'s kernel and uniform-slot types. It is not part of the API and may
//!   change in any release. Without it those modules are private (`cpu` is not compiled).
//!   Modules the command-line tools reach into (`trainer`, `estimator`, `mlp`, the
//!   submodules of `ngp`, ...) are `#[doc(hidden)]` rather than gated: they are public only
//!   so that the tools stay thin, and are not covered by semver either.

#![cfg_attr(not(feature = "internals"), warn(missing_docs))]

pub mod camera;
pub mod camera_path;
pub mod checkpoint;
#[cfg(feature = "internals")]
pub mod cpu;
pub mod dataset;
pub mod error;
#[doc(hidden)]
pub mod estimator;
pub mod gpu;
#[doc(hidden)]
pub mod io;
#[cfg(feature = "internals")]
pub mod kernels;
#[cfg(not(feature = "internals"))]
mod kernels;
#[doc(hidden)]
pub mod memory;
pub mod mesh;
pub mod metrics;
pub mod model;
pub mod models;
#[doc(hidden)]
pub mod params;
pub mod picture;
#[doc(hidden)]
pub mod profile;
#[doc(hidden)]
pub mod rng;
pub mod scene;
pub mod schedule;
#[cfg(feature = "internals")]
pub mod shaders;
#[cfg(not(feature = "internals"))]
mod shaders;
pub mod state;
pub mod trainer;
pub mod video;

/// The versions wgnerf's API speaks: poses are glam matrices, textures wgpu's.
pub use glam;
pub use wgpu;

pub use camera::Camera;
pub use dataset::{Dataset, Image, LoadOptions, View};
pub use error::{Error, Result};
pub use gpu::GpuContext;
pub use model::{Model, RenderOptions};
pub use models::ngp::NgpConfig;
pub use models::seed::TrainConfig;
pub use models::{Checkpoint, ModelConfig};
pub use picture::RenderedView;
pub use schedule::Schedule;
pub use trainer::{Observer, Summary, Trainer};
