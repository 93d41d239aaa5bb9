//! Small apps that embed wgnerf through its public API alone; each takes under two minutes on
//! a CPU rasterizer (lavapipe):
//!
//! - `train_and_render`: an app with its own wgpu device trains the default model on the
//!   built-in scene, reporting progress through an observer, then renders a held-out view into
//!   its own texture and saves it as PNG.
//! - `orbit CHECKPOINT [FRAMES] [OUT_DIR]`: renders an orbit around a trained model.
//! - `custom_scene`: a dataset made in code (cameras, and images the app draws) trained briefly.
//!
//! Run one with `cargo run --release -p wgnerf-examples --example train_and_render`.
