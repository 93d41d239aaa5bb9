//! A dataset made in code: the app places cameras and draws their images itself (here an
//! analytic sphere shaded by its normal, on a transparent background), trains the default
//! model on them briefly and scores the views it held out.
//!
//! `cargo run --release -p wgnerf-examples --example custom_scene [-- OUT.png]`

use std::path::Path;
use std::process::ExitCode;
use std::sync::Arc;

use wgnerf::dataset::Aabb;
use wgnerf::glam::DVec3;
use wgnerf::trainer::{LogEvent, Observer};
use wgnerf::{
    picture, scene, Camera, Dataset, GpuContext, Image, ModelConfig, Result, Schedule, Trainer, View,
};

const SIZE: u32 = 32;
const RADIUS: f64 = 0.6;

/// Prints the loss at each log point.
struct Progress;

impl Observer for Progress {
    fn logged(&mut self, e: &LogEvent) -> Result<()> {
        println!("step {:4}: {:.2} dB", e.step, e.train_psnr);
        Ok(())
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// What `camera` sees of a sphere at the origin coloured by its normal, 2×2 supersampled;
/// alpha is the covered fraction of each pixel.
fn draw(camera: &Camera) -> Image {
    let o = camera.origin();
    let mut rgba = Vec::with_capacity(camera.pixel_count() as usize * 4);
    for py in 0..camera.height {
        for px in 0..camera.width {
            let (mut sum, mut covered) = (DVec3::ZERO, 0u32);
            for (sx, sy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                let u = (px as f64 + sx - camera.cx) / camera.fx;
                let v = (py as f64 + sy - camera.cy) / camera.fy;
                let d = camera.c2w.transform_vector3(DVec3::new(u, v, 1.0)).normalize();
                let b = o.dot(d);
                let disc = b * b - (o.length_squared() - RADIUS * RADIUS);
                if disc >= 0.0 {
                    let normal = (o + (-b - disc.sqrt()) * d) / RADIUS;
                    sum += 0.5 + 0.5 * normal;
                    covered += 1;
                }
            }
            let c = if covered > 0 { sum / covered as f64 } else { DVec3::ONE };
            let q = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
            rgba.extend_from_slice(&[q(c.x), q(c.y), q(c.z), q(covered as f64 / 4.0)]);
        }
    }
    Image { width: camera.width, height: camera.height, rgba }
}

fn run() -> Result<()> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "custom_scene.png".into());
    // Cameras on two rings of 14 around the sphere (the upper one turned half a step), every
    // 7th held out.
    let focal = 0.5 * SIZE as f64 / 25f64.to_radians().tan();
    let (mut train, mut val) = (Vec::new(), Vec::new());
    for i in 0..28 {
        let (ring, k) = (i / 14, i % 14);
        let azimuth = (k as f64 + 0.5 * ring as f64) * std::f64::consts::TAU / 14.0;
        let elevation: f64 = if ring == 0 { 0.2 } else { 0.7 };
        let eye = 2.5
            * DVec3::new(elevation.cos() * azimuth.cos(), elevation.cos() * azimuth.sin(), elevation.sin());
        let camera = Camera::look_at(eye, DVec3::ZERO, DVec3::Z, focal, SIZE, SIZE);
        let image = Some(draw(&camera));
        let view = View { name: format!("view_{i:02}"), camera, image };
        if i % 7 == 3 {
            val.push(view)
        } else {
            train.push(view)
        }
    }
    let mut data = Dataset::from_views(train, val)?;
    // The app knows where its scene is; without a box the cube is fitted to the cameras.
    data.scene_box = Some(Aabb { lo: [-1.0; 3], hi: [1.0; 3] });

    let ctx = Arc::new(GpuContext::new(None)?);
    println!("adapter: {}; {} training views, {} held out", ctx.adapter, data.train.len(), data.val.len());
    let mut config = scene::ngp_config();
    config.samples_per_step = 1 << 13;
    config.occupancy_res = 32;
    // `Trainer::new` fits the hash grid's finest level, its levels and the march step to the
    // views, as `train` does.
    let mut trainer = Trainer::new(ctx, ModelConfig::Ngp(config), &data)?;
    let mut schedule = Schedule::steps(150);
    schedule.log_every = 25;
    let summary = trainer.run(&schedule, &data.val, &mut Progress)?;
    for (name, psnr) in &summary.val_views {
        println!("{name}: {psnr:.2} dB");
    }
    let rendered = trainer.render(&data.val[0].camera)?;
    let truth = data.val[0].image.as_ref().expect("drawn above");
    let side = picture::side_by_side(&[
        &picture::target_image(truth, rendered.background)?,
        &picture::rgb_image(&rendered)?,
    ]);
    picture::save(&picture::enlarge(&side, 128), Path::new(&out))?;
    println!("truth | render -> {out}");
    Ok(())
}
