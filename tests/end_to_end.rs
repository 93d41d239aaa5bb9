//! Training on a small built-in scene reaches a held-out PSNR, through the library's loop.

use std::sync::Arc;

use wgnerf::gpu::GpuContext;
use wgnerf::renderer::{RenderSettings, Renderer};
use wgnerf::scene::{self, SceneViews};
use wgnerf::trainer::{TrainState, Trainer};
use wgnerf::training::{self, Quiet, Schedule};

#[test]
fn builtin_scene_reaches_held_out_psnr() {
    let ctx = Arc::new(GpuContext::new(None).unwrap_or_else(|e| panic!("GPU tests need an adapter: {e}")));
    let data = scene::builtin(SceneViews { width: 32, height: 32, train: 40, val: 3, test: 0 });
    let mut config = scene::training_config();
    config.net.hidden = 32;
    config.batch_rays = 512;
    config.samples = 24;
    let (cams, imgs) = data.training_views();
    let mut trainer =
        Trainer::new(ctx.clone(), config.clone(), &cams, &imgs, &TrainState::initial(&config).unwrap())
            .unwrap();
    let settings = RenderSettings {
        samples: config.samples,
        near: config.near,
        far: config.far,
        background: config.background,
        tile_rays: 1024,
    };
    let renderer = Renderer::new(ctx, &trainer.layout, settings).unwrap();
    let schedule = Schedule { steps: 300, eval_every: 0, log_every: 100, final_eval: true };
    let summary = training::train(&mut trainer, &renderer, &data.val, &schedule, 0.0, &mut Quiet).unwrap();
    let val = summary.val_psnr.expect("held-out views have images");
    eprintln!("held-out PSNR after {} steps: {val:.2} dB ({:?})", summary.step, summary.val_views);
    assert_eq!(summary.step, 300);
    assert!(val >= 22.0, "held-out PSNR {val:.2} dB < 22 dB");
}
