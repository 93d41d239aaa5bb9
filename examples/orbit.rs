//! Renders an orbit around a trained model: the checkpoint a `train` run or an app saved, no
//! dataset needed. The circle is fitted to the model: around the ngp model's scene cube at
//! twice its side, or at the seed model's mid depth around the origin; z is up, as in the
//! built-in scene and the NeRF-synthetic ones.
//!
//! `cargo run --release -p wgnerf-examples --example orbit -- CHECKPOINT [FRAMES] [OUT_DIR]`
//! (CHECKPOINT: a `.wgnerf` file or a run folder; 8 frames into `orbit/` by default).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use wgnerf::glam::DVec3;
use wgnerf::{
    camera_path, picture, video, Camera, Error, GpuContext, Model, ModelConfig, RenderOptions, Result,
};

/// Pixels a side of every frame.
const SIZE: u32 = 96;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: orbit CHECKPOINT [FRAMES] [OUT_DIR]";
    let checkpoint = PathBuf::from(args.next().ok_or_else(|| Error::config(usage))?);
    let frames = match args.next() {
        Some(n) => n.parse().map_err(|_| Error::config(format!("FRAMES '{n}' is not a count ({usage})")))?,
        None => 8,
    };
    let out = PathBuf::from(args.next().unwrap_or_else(|| "orbit".into()));

    let ctx = Arc::new(GpuContext::new(None)?);
    let model = Model::load(ctx, &checkpoint, RenderOptions::default())?;
    println!("{} model at step {}", model.config().name(), model.step());
    let (center, radius) = match (model.config(), model.scene_cube()) {
        (_, Some(cube)) => {
            let half = cube.size as f64 / 2.0;
            (DVec3::from_array(cube.lo.map(f64::from)) + DVec3::splat(half), 4.0 * half)
        }
        (ModelConfig::Seed(c), None) => (DVec3::ZERO, (c.near + c.far) as f64 / 2.0),
        (ModelConfig::Ngp(_), None) => return Err(Error::config("an ngp checkpoint without its scene cube")),
    };
    // A field of view of about 40 degrees; the first pose looks along +y.
    let focal = 0.5 * SIZE as f64 / 20f64.to_radians().tan();
    let template = Camera::look_at(center - DVec3::Y * radius, center, DVec3::Z, focal, SIZE, SIZE);
    let cameras = camera_path::orbit(frames, center, radius, 30.0, DVec3::Z, &template)?;

    std::fs::create_dir_all(&out).map_err(|e| Error::io(&out, e))?;
    for (i, camera) in cameras.iter().enumerate() {
        let view = model.render(camera)?;
        let path = out.join(format!("{}.png", video::frame_name(i)));
        picture::save(&picture::rgb_image(&view)?, &path)?;
        println!("{}", path.display());
    }
    Ok(())
}
