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
//!   pixels ([`Model::render`]) or into the app's texture on the GPU
//!   ([`Model::render_into_texture`], or [`Model::record_into_texture`] into the app's encoder).
//! - [`ModelConfig`]: which model and its hyperparameters ([`NgpConfig`], the default, or the
//!   seed's [`TrainConfig`]).
//!
//! `train` is these calls: [`trainer::defaults`] gives the configuration and schedule it
//! starts from (per model, for a dataset or the built-in scene, on a GPU or a CPU
//! rasterizer), and [`Trainer::new`] fits an ngp configuration to the views as `train` does.
//!
//! ```no_run
//! use std::sync::Arc;
//! use wgnerf::{scene, GpuContext, Trainer};
//!
//! # fn main() -> wgnerf::Result<()> {
//! let ctx = Arc::new(GpuContext::new(None)?);
//! let data = scene::builtin(scene::SceneViews::default());
//! let (config, schedule) = wgnerf::trainer::defaults("ngp", true, &ctx.adapter)?;
//! let mut trainer = Trainer::new(ctx, config, &data)?;
//! let summary = trainer.run(&schedule, &data.val, &mut wgnerf::trainer::Quiet)?;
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
//!   sources. It is not part of the API and may change in any release. Without it those
//!   modules are private (`cpu` is not compiled). The GPU plumbing of the models and the
//!   device (`estimator`, `memory`, `models::{field, learner, rays, renderer, learner_for}`,
//!   `models::{ngp, seed}::{field, learner}`, `gpu`'s kernel types) is `#[doc(hidden)]`
//!   rather than gated, for wgnerf's tools and benchmarks; it is not covered by semver either.
//!
//! # Layers
//!
//! Modules import only from the layers below their own (no module imports one that imports
//! it back, and none reaches into more than 15):
//!
//! 1. Foundation: [`error`], [`io`], `rng`, `params`, [`camera`], [`camera_path`], [`gpu`]
//!    (the device and kernel plumbing), `shaders` (the WGSL and its `#import` composer),
//!    `memory`, `profile`, [`state`] (what training reaches: parameters, moments, the
//!    occupancy grid), [`checkpoint`] (the file format over a tagged configuration),
//!    [`dataset`], [`picture`], [`video`], [`mesh`], [`metrics`].
//! 2. Kernels: `kernels` (a host wrapper per WGSL file, and the fused MLPs' generator) with
//!    their CPU references in `cpu`.
//! 3. Parts: `estimator` (the scene cube, the occupancy grid and its march).
//! 4. Models: [`models`]: what every model shares (`field`, `learner`, `rays`, `renderer`)
//!    and a folder per model ([`models::ngp`], [`models::seed`]) with its configuration,
//!    field and learner.
//! 5. Training and rendering: [`schedule`], [`scene`] (the built-in scene), [`trainer`]
//!    ([`Trainer`]), [`model`] ([`Model`]), [`appearance_fit`] (NeRF-W's held-out protocol).

#![cfg_attr(not(feature = "internals"), warn(missing_docs))]

pub mod appearance_fit;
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
pub use dataset::{Dataset, Image, LoadOptions, LoadProgress, View};
pub use error::{Error, Result};
pub use gpu::GpuContext;
pub use model::{Model, RenderOptions};
pub use models::ngp::NgpConfig;
pub use models::seed::TrainConfig;
pub use models::{Checkpoint, ModelConfig};
pub use picture::RenderedView;
pub use schedule::Schedule;
pub use trainer::{Observer, Summary, Trainer};
