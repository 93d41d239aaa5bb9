//! The smallest app that embeds wgnerf: train a few hundred steps on the built-in scene,
//! then render one held-out view to PNG.
//!
//! `cargo run --release -p wgnerf-examples --example hello_nerf [-- OUT.png]`

use std::sync::Arc;

use wgnerf::gpu::GpuContext;
use wgnerf::renderer::{RenderSettings, Renderer};
use wgnerf::scene::{self, SceneViews};
use wgnerf::trainer::{TrainState, Trainer};
use wgnerf::training::view_psnr;
use wgnerf::{picture, Result};

fn main() -> Result<()> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "hello_nerf.png".into());
    let ctx = Arc::new(GpuContext::new(None)?);
    println!("adapter: {}", ctx.adapter);

    // The scene is rendered on the CPU in memory: no files needed.
    let data = scene::builtin(SceneViews { width: 48, height: 48, train: 40, val: 1, test: 0 });
    let mut config = scene::training_config();
    config.batch_rays = 512;
    let (cameras, images) = data.training_views();
    let mut trainer =
        Trainer::new(ctx.clone(), config.clone(), &cameras, &images, &TrainState::initial(&config)?)?;
    for step in 1..=150 {
        trainer.step()?;
        if step % 50 == 0 {
            println!("step {step}: loss {:.5}", trainer.last_loss()?);
        }
    }

    let renderer = Renderer::new(ctx, &trainer.layout, RenderSettings::of(&config))?;
    let view = &data.val[0];
    let rendered = renderer.render(trainer.params(), &view.camera, &mut |_, _| {})?;
    picture::save(&picture::rgb_image(&rendered), std::path::Path::new(&out))?;
    println!(
        "{}: {:.2} dB against the held-out view -> {out}",
        view.name,
        view_psnr(&rendered, view).unwrap_or(f64::NAN)
    );
    Ok(())
}
