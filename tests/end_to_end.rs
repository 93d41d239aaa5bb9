//! Training the built-in scene through the library's loop: the default model (ngp) reaches a
//! held-out PSNR in a budget sized for CI on slow CPU rasterizers, checkpointing at every
//! evaluation; its RGB-only and COLMAP copies train as well as the RGBA original; the seed
//! model's default run (300 steps, 25 dB) is kept as an ignored test.

use std::sync::Arc;

use wgnerf::gpu::GpuContext;
use wgnerf::models::ngp::learner::NgpLearner;
use wgnerf::models::seed::learner::SeedTrainer;
use wgnerf::scene::{self, SceneViews};
use wgnerf::trainer::{self, EvalEvent, Observer, Schedule};

// The loaders' tests use the rest of the fixtures.
#[allow(dead_code)]
#[path = "dataset_fixtures.rs"]
mod fixtures;

#[derive(Default)]
struct Record {
    evaluated: Vec<(u32, f64)>,
    checkpoints: Vec<u32>,
}

impl Observer for Record {
    fn evaluated(&mut self, e: &EvalEvent<'_>) -> wgnerf::Result<()> {
        self.evaluated.push((e.step, e.psnr));
        Ok(())
    }
    fn checkpoint(&mut self, step: u32, trainer: &mut wgnerf::Trainer) -> wgnerf::Result<()> {
        let ck = trainer.checkpoint()?;
        assert_eq!(ck.state.step, step);
        assert!(ck.occupancy.is_some() == matches!(ck.model, wgnerf::models::ModelConfig::Ngp(_)));
        self.checkpoints.push(step);
        Ok(())
    }
}

/// The test device, on the back end `WGNERF_TEST_BACKEND` names (CI's GL job runs the ngp run
/// there), said so that a log shows which it ran on.
fn context() -> Arc<GpuContext> {
    let ctx = wgnerf_tests::context();
    eprintln!("adapter: {}", ctx.adapter);
    ctx
}

/// A smaller copy of the built-in scene: 48×48 views, `train` of them for training, 3 held out.
fn small_scene(train: usize) -> wgnerf::Dataset {
    scene::builtin(wgnerf_tests::with!(
        SceneViews::default(),
        width = 48,
        height = 48,
        train = train,
        val = 3,
        test = 0
    ))
}

/// A new ngp learner on `data` with 8192 samples a step and an occupancy grid of 32³ cells (its
/// updates would otherwise cost more than training), fitted to the views as `train` fits a new
/// run: finest level, levels and march step.
fn ngp_learner(data: &wgnerf::Dataset) -> NgpLearner {
    let (cams, imgs) = data.training_views();
    let mut config = scene::ngp_config();
    config.samples_per_step = 8192;
    config.occupancy_res = 32;
    config.fit_to(data).unwrap();
    let state = wgnerf::models::ModelConfig::Ngp(config.clone()).initial_state().unwrap();
    NgpLearner::new(context(), config, &cams, &imgs, &state, None).unwrap()
}

/// The ngp model on a smaller copy of the built-in scene.
#[test]
fn ngp_builtin_run_reaches_27_db_held_out() {
    let data = small_scene(40);
    let learner = ngp_learner(&data);
    let schedule = wgnerf_tests::with!(
        Schedule::default(),
        steps = 240,
        eval_every = 80,
        log_every = 40,
        final_eval = true,
        max_seconds = None
    );
    let mut record = Record::default();
    let summary = wgnerf::Trainer::from_learner(Box::new(learner), 0.0)
        .unwrap()
        .run(&schedule, &data.val, &mut record)
        .unwrap();
    let val = summary.val_psnr.expect("held-out views have images");
    eprintln!("ngp held-out PSNR after {} steps: {val:.2} dB ({:?})", summary.step, summary.val_views);
    assert_eq!(summary.step, schedule.steps);
    assert_eq!(summary.val_views.len(), data.val.len(), "every held-out view scored");
    assert_eq!(record.checkpoints, [80, 160, 240]);
    // 29.94 dB measured on Vulkan, 30.00 on GL (seed 0; the hash grid's float atomics make it
    // vary a little).
    assert!(val >= 27.0, "held-out PSNR {val:.2} dB < 27 dB");
}

/// A pause between steps (a window's pause button) is no training time: the trainer's
/// seconds, which `max_seconds` counts, leave it out.
#[test]
fn a_pause_between_steps_is_not_training_time() {
    struct Pause;
    impl Observer for Pause {
        fn between_steps(&mut self, trainer: &mut wgnerf::Trainer) -> wgnerf::Result<std::time::Duration> {
            let pause = std::time::Duration::from_millis(if trainer.step_count() == 3 { 2500 } else { 0 });
            std::thread::sleep(pause);
            Ok(pause)
        }
    }
    let data = small_scene(8);
    let mut trainer = wgnerf::Trainer::from_learner(Box::new(ngp_learner(&data)), 0.0).unwrap();
    let schedule = wgnerf_tests::with!(
        Schedule::default(),
        steps = 6,
        eval_every = 0,
        log_every = 1,
        final_eval = false
    );
    let start = std::time::Instant::now();
    let summary = trainer.run(&schedule, &data.val, &mut Pause).unwrap();
    let wall = start.elapsed().as_secs_f64();
    assert_eq!(summary.step, 6);
    let trained = trainer.seconds();
    eprintln!("{trained:.2} s of training in {wall:.2} s, a 2.5-s pause between");
    assert!(trained > 0.0 && trained <= wall - 2.5 + 0.05, "{trained:.2} s of training in {wall:.2} s");
}

/// A stop asked for while a periodic evaluation renders (a signal during a long render)
/// abandons it at the next tile: no evaluation is reported, the period's checkpoint is, and
/// the final evaluation is skipped.
#[test]
fn a_stop_during_an_evaluation_abandons_it() {
    #[derive(Default)]
    struct StopInEval {
        step: u32,
        record: Record,
    }
    impl Observer for StopInEval {
        fn stepped(&mut self, step: u32) {
            self.step = step;
        }
        // First asked after step 4 inside its evaluation's render.
        fn should_stop(&mut self) -> bool {
            self.step >= 4
        }
        fn evaluated(&mut self, e: &EvalEvent<'_>) -> wgnerf::Result<()> {
            self.record.evaluated(e)
        }
        fn checkpoint(&mut self, step: u32, trainer: &mut wgnerf::Trainer) -> wgnerf::Result<()> {
            self.record.checkpoint(step, trainer)
        }
    }
    let data = small_scene(8);
    let mut trainer = wgnerf::Trainer::from_learner(Box::new(ngp_learner(&data)), 0.0).unwrap();
    let schedule =
        wgnerf_tests::with!(Schedule::default(), steps = 4, eval_every = 4, log_every = 0, final_eval = true);
    let mut observer = StopInEval::default();
    let summary = trainer.run(&schedule, &data.val, &mut observer).unwrap();
    assert_eq!(summary.step, 4);
    assert!(observer.record.evaluated.is_empty(), "evaluated: {:?}", observer.record.evaluated);
    assert_eq!(observer.record.checkpoints, [4], "the period's checkpoint");
    assert!(summary.val_views.is_empty() && summary.eval_scale.is_none(), "a final evaluation ran");
    assert_eq!(trainer.checkpoint().unwrap().state.step, 4);
}

/// A live view, as the viewer records it: bands of rows straight from the training buffers
/// into a texture, between steps, equal to the trainer's own render.
#[test]
fn a_live_view_renders_what_the_trainer_renders() {
    let data = small_scene(8);
    let mut trainer = wgnerf::Trainer::from_learner(Box::new(ngp_learner(&data)), 0.0).unwrap();
    let ctx = trainer.context().clone();
    let camera = &data.val[0].camera;
    let (w, h) = (camera.width, camera.height);
    let texture = ctx.device.create_texture(&wgnerf::wgpu::TextureDescriptor {
        label: Some("live view"),
        size: wgnerf::wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgnerf::wgpu::TextureDimension::D2,
        format: wgnerf::wgpu::TextureFormat::Rgba32Float,
        usage: wgnerf::wgpu::TextureUsages::COPY_DST | wgnerf::wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    });
    for _ in 0..30 {
        trainer.step().unwrap();
    }
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    for rows in [0..h / 3, h / 3..h] {
        trainer
            .record_rows_into_texture(camera, rows, Default::default(), None, &texture, &mut encoder)
            .unwrap();
    }
    ctx.queue.submit([encoder.finish()]);
    let want = trainer.render(camera).unwrap();
    let got: Vec<f32> = bytemuck::cast_slice(&ctx.read_texture(&texture, 16).unwrap()).to_vec();
    for y in 0..h as usize {
        for x in 0..w as usize {
            let g = &got[4 * (y * w as usize + x)..][..4];
            let i = y * w as usize + x;
            let c = want.rgb[i];
            assert_eq!(g, [c[0], c[1], c[2], want.opacity[i]], "pixel ({x}, {y})");
        }
    }
}

/// `train --model seed` on the built-in scene: its network and its 300-step schedule reach
/// 25 dB. About 3½ minutes on a fast 2-core host, an hour on the slowest CI hosts, hence
/// ignored: `cargo test --release -p wgnerf-tests --test end_to_end -- --ignored`.
#[test]
#[ignore]
fn seed_builtin_run_reaches_25_db_held_out() {
    let data = scene::builtin(Default::default());
    let config = scene::training_config();
    let schedule = scene::schedule();
    let (cams, imgs) = data.training_views();
    let learner =
        SeedTrainer::new(context(), config.clone(), &cams, &imgs, &config.initial_state().unwrap()).unwrap();
    let mut record = Record::default();
    let summary = wgnerf::Trainer::from_learner(Box::new(learner), 0.0)
        .unwrap()
        .run(&schedule, &data.val, &mut record)
        .unwrap();
    let val = summary.val_psnr.expect("held-out views have images");
    eprintln!("held-out PSNR after {} steps: {val:.2} dB ({:?})", summary.step, summary.val_views);
    assert_eq!(summary.step, schedule.steps);
    assert_eq!(summary.val_views.len(), data.val.len(), "every held-out view scored");
    assert_eq!(record.checkpoints, [100, 200, 300]);
    assert_eq!(record.evaluated.iter().map(|e| e.0).collect::<Vec<_>>(), [100, 200, 300]);
    assert!(val >= 25.0, "held-out PSNR {val:.2} dB < 25 dB");
}

/// Held-out PSNR of the ngp model after 160 steps on `data` (as the test above, shorter).
fn ngp_psnr(data: &wgnerf::Dataset) -> f64 {
    let learner = ngp_learner(data);
    let schedule = wgnerf_tests::with!(Schedule::default(), steps = 160, log_every = 40, final_eval = true);
    let summary = wgnerf::Trainer::from_learner(Box::new(learner), 0.0)
        .unwrap()
        .run(&schedule, &data.val, &mut trainer::Quiet)
        .unwrap();
    summary.val_psnr.expect("held-out views have images")
}

/// Real captures have no alpha: the built-in scene composited on white (RGB only), and that
/// written out as a COLMAP model (text and binary, PINHOLE-equivalent cameras, sparse points
/// in the scene box, every 15th view held out so that the held-out views are the original's),
/// train far from fog. Before opaque images
/// trained on the constant background, an RGB copy trained to fog: a random background per
/// ray behind targets that keep their white.
#[test]
fn opaque_and_colmap_copies_train_like_the_original() {
    use glam::DVec3;
    let rgba = small_scene(30);
    let on_white = |v: &wgnerf::View| {
        let img = v.image.as_ref().unwrap();
        let px = img.on_background(1.0);
        let rgba =
            px.iter().flat_map(|p| p.map(|c| (c * 255.0).round() as u8).into_iter().chain([255])).collect();
        wgnerf::View { image: Some(wgnerf::Image { rgba, ..img.clone() }), ..v.clone() }
    };
    let mut rgb = rgba.clone();
    rgb.train = rgba.train.iter().map(on_white).collect();
    rgb.val = rgba.val.iter().map(on_white).collect();
    assert!(rgba.train.iter().any(|v| v.image.as_ref().unwrap().has_alpha()));
    assert!(!rgb.train.iter().any(|v| v.image.as_ref().unwrap().has_alpha()));
    // Held out at 0, 15 and 30 of the name order.
    let mut order = Vec::new();
    let (mut val, mut train) = (rgb.val.iter(), rgb.train.iter());
    for i in 0..rgb.train.len() + rgb.val.len() {
        order.push(if i % 15 == 0 { val.next() } else { train.next() }.unwrap());
    }
    let cams: Vec<_> = order.iter().map(|v| v.camera.clone()).collect();
    let images: Vec<_> = order
        .iter()
        .map(|v| {
            let img = v.image.as_ref().unwrap();
            image::RgbaImage::from_raw(img.width, img.height, img.rgba.clone()).unwrap()
        })
        .collect();
    let mut r = wgnerf_tests::rng("colmap points");
    let points: Vec<DVec3> =
        (0..300).map(|_| DVec3::new(r.range(-1.0, 1.0), r.range(-1.0, 1.0), r.range(-1.0, 1.0))).collect();
    let mut opts = wgnerf::dataset::LoadOptions::default();
    opts.holdout_every = 15;
    let mut colmap = Vec::new();
    for binary in [false, true] {
        let d = wgnerf_tests::scratch!(if binary { "capture-colmap-bin" } else { "capture-colmap-txt" });
        let (sparse, dir) = (d.join("sparse/0"), d.join("images"));
        let none = wgnerf::dataset::undistort::Distortion::default();
        fixtures::colmap_with_points(&sparse, &dir, &cams, &none, &images, &points, binary);
        let ds = wgnerf::dataset::load_with(&d, Some(wgnerf::dataset::Format::Colmap), &opts).unwrap();
        let names: Vec<&str> = ds.val.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(names, ["0000", "0015", "0030"]);
        colmap.push(ngp_psnr(&ds));
    }
    let (a, b) = (ngp_psnr(&rgba), ngp_psnr(&rgb));
    eprintln!(
        "held-out PSNR: RGBA {a:.2} dB, RGB {b:.2} dB, COLMAP text {:.2} dB, binary {:.2} dB",
        colmap[0], colmap[1]
    );
    // Measured with the occupancy threshold over the fitted march step (seeds 0, 1, 2): RGBA
    // 24.2, 25.0, 22.6 dB; RGB 18.8, 21.7, 20.8 dB, as the RGBA original trained on a constant
    // background (18.8, 21.6, 20.7); COLMAP 23.2-23.9 dB. With instant-ngp's threshold (over a
    // 1024th of the diagonal): RGBA 27.3, RGB 28.3-28.6, COLMAP 23.8-24.0 dB, with and without
    // the distortion loss. The COLMAP copies' cube is their sparse points' box, 1.17 times the
    // others' a side: the RGB copy in cubes of 1.15, 1.17 and 1.22 times its own scored 28.9,
    // 25.9 and 24.3 dB. At this size and step count the score jumps with the cube, so the
    // COLMAP copies must keep what they reached (stop 35: RGBA 27.36, RGB 28.64, COLMAP 23.40
    // and 23.51 dB). The bars sit 2.4 dB or more below the originals' figures; fog scored 15.
    assert!(a >= 25.0, "the RGBA original reached only {a:.2} dB");
    assert!(b >= 25.0 && b >= a - 3.0, "RGB {b:.2} dB against RGBA {a:.2} dB");
    for c in colmap {
        assert!(c >= 22.0, "COLMAP {c:.2} dB (RGB {b:.2} dB)");
    }
}
