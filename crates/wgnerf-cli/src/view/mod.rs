//! `view`: a native window on a checkpoint. winit and a wgpu surface on wgnerf's own device,
//! egui panels; the model renders into textures from its own GPU buffers (nothing read back),
//! coarse at once after a move and finer while the camera rests, in bands of rows that keep
//! each frame within its time. Orbit, pan, dolly and fly; the dataset's cameras; a
//! camera-path editor that saves what `render --camera-path` reads; scripted input and a
//! screenshot for headless tests.

mod controls;
pub mod live;
mod path;
mod refine;
mod script;
mod window;

use std::path::PathBuf;

use clap::Parser;
use wgnerf::dataset::Aabb;
use wgnerf::glam::DVec3;
use wgnerf::models::CameraCorrection;
use wgnerf::{checkpoint, Camera, Checkpoint, Error, ModelConfig, Result};

use crate::run_folder::RunFolder;
use crate::GpuArgs;

#[derive(Parser, Debug, Clone)]
#[command(name = "view", version, about = "Look around a wgnerf checkpoint in a window.")]
pub struct ViewArgs {
    /// A run folder (its checkpoint, and config.json for the dataset's cameras) or a
    /// checkpoint file.
    #[arg(long, value_name = "RUN_DIR_OR_FILE")]
    pub checkpoint: PathBuf,
    /// The window's size in pixels, WIDTHxHEIGHT.
    #[arg(long, default_value = "800x800", value_parser = parse_size)]
    pub size: (u32, u32),
    /// Start at this camera of the dataset (a train or val view's name) [the first val view's].
    #[arg(long, value_name = "NAME")]
    pub camera: Option<String>,
    /// Save the window's pixels to OUT.png once the first view is at full resolution, and exit.
    #[arg(long, value_name = "OUT.png")]
    pub screenshot: Option<PathBuf>,
    /// Replay the input steps of a JSON script (moves, clicks, keys and panel actions, at
    /// times in seconds), for tests.
    #[arg(long, value_name = "FILE")]
    pub script: Option<PathBuf>,
    /// Start with this crop box on, in world coordinates: XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX
    /// (ngp models; the panel edits it).
    #[arg(long, value_name = "BOX", value_parser = crate::parse_crop, allow_hyphen_values = true)]
    pub crop: Option<Aabb>,
    /// The frame-time target in milliseconds that dynamic resolution holds.
    #[arg(long, default_value_t = 33.3, value_parser = frame_ms)]
    pub frame_ms: f64,
    /// Print each resolution level's render time as it completes (for benchmarks).
    #[arg(long)]
    pub timings: bool,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

/// A window side's pixels.
const WINDOW_SIDE: std::ops::RangeInclusive<u32> = 16..=8192;

pub(crate) fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let (lo, hi) = (WINDOW_SIDE.start(), WINDOW_SIDE.end());
    let bad = || format!("'{s}' is not WIDTHxHEIGHT, each {lo} to {hi} pixels");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (w.trim().parse().map_err(|_| bad())?, h.trim().parse().map_err(|_| bad())?);
    if !WINDOW_SIDE.contains(&w) || !WINDOW_SIDE.contains(&h) {
        return Err(bad());
    }
    Ok((w, h))
}

/// A frame's time budget, milliseconds.
const FRAME_MS: std::ops::RangeInclusive<f64> = 1.0..=10_000.0;

fn frame_ms(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && FRAME_MS.contains(&v) => Ok(v),
        _ => Err(format!("'{s}' is not a frame time between {} and {} ms", FRAME_MS.start(), FRAME_MS.end())),
    }
}

/// A named camera of the dataset the run trained on.
pub struct NamedCamera {
    pub name: String,
    pub camera: Camera,
}

/// What a window shows: the model, where it starts, the cameras to step through, and where
/// the scene is.
pub struct Scene {
    /// The model's name, `ngp` or `seed`.
    pub model: &'static str,
    /// The run folder, where saved paths and views go (`None` for a bare checkpoint file).
    pub run: Option<PathBuf>,
    /// Val views first, then train views.
    pub cameras: Vec<NamedCamera>,
    pub start: Camera,
    pub centre: DVec3,
    pub up: DVec3,
    /// How far the scene reaches from `centre` (the depth view's range is around it).
    pub radius: f64,
    /// The scene cube, world coordinates (ngp models): the crop box's limits.
    pub cube: Option<Aabb>,
}

/// Fails with one line where no window can open, before any window code runs.
pub(crate) fn check_display() -> Result<()> {
    #[cfg(all(unix, not(target_os = "macos")))]
    {
        let set = |v: &str| std::env::var_os(v).is_some_and(|s| !s.is_empty());
        if !set("DISPLAY") && !set("WAYLAND_DISPLAY") {
            return Err(Error::config(
                "view needs a display: neither DISPLAY nor WAYLAND_DISPLAY is set (run it on a desktop, or \
                 headless under `xvfb-run`)",
            ));
        }
    }
    Ok(())
}

/// Reads the checkpoint and the cameras of the dataset it trained on.
fn load_scene(args: &ViewArgs) -> Result<(Scene, Checkpoint)> {
    let file = checkpoint::resolve(&args.checkpoint);
    let checkpoint = Checkpoint::load(&file)?;
    let dir = file.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let run = dir.join("config.json").exists().then(|| dir.clone());
    let data = run.as_ref().map(|run| RunFolder::read_config(run)?.data.load()).transpose()?;
    let corrections = checkpoint.model.camera_corrections(&checkpoint.state.params)?;
    let scene = scene_of(data.as_ref(), run, &checkpoint.model, &corrections, args.camera.as_deref())?;
    Ok((scene, checkpoint))
}

/// Where a view of `model` starts and what it can step through, from the dataset it trains
/// on (if known): its training cameras moved by the model's learned `corrections` (camera
/// refinement, one a training view), as the model saw them.
pub(crate) fn scene_of(
    data: Option<&wgnerf::Dataset>,
    run: Option<PathBuf>,
    model: &ModelConfig,
    corrections: &[CameraCorrection],
    camera: Option<&str>,
) -> Result<Scene> {
    let mut cameras = Vec::new();
    if let Some(d) = data {
        cameras.extend(d.val.iter().map(|v| NamedCamera { name: v.name.clone(), camera: v.camera.clone() }));
        let corrected = corrections.len() == d.train.len();
        if !corrected && !corrections.is_empty() {
            eprintln!(
                "warning: the checkpoint learned corrections of {} cameras, the dataset has {} training views: showing them as the data gives them",
                corrections.len(),
                d.train.len()
            );
        }
        cameras.extend(d.train.iter().enumerate().map(|(i, v)| NamedCamera {
            name: v.name.clone(),
            camera: if corrected { corrections[i].apply(&v.camera) } else { v.camera.clone() },
        }));
    }
    let fit = (!cameras.is_empty())
        .then(|| {
            let train: Vec<Camera> = cameras.iter().map(|c| c.camera.clone()).collect();
            wgnerf::camera_path::fit_orbit(&train).ok()
        })
        .flatten();
    let (centre, up) = match (model, fit) {
        (_, Some(f)) => (f.center, f.up),
        (ModelConfig::Ngp(c), None) => {
            let centre = c
                .cube
                .map_or(DVec3::ZERO, |cube| DVec3::from(cube.lo.map(|v| v as f64)) + 0.5 * cube.size as f64);
            (centre, DVec3::Z)
        }
        (ModelConfig::Seed(_), None) => (DVec3::ZERO, DVec3::Z),
    };
    let start = match camera {
        Some(name) => cameras.iter().find(|c| c.name == name).map(|c| c.camera.clone()).ok_or_else(|| {
            Error::config(format!("--camera {name}: the run's dataset has no view of that name"))
        })?,
        None => match cameras.first() {
            Some(c) => c.camera.clone(),
            None => Camera::look_at(centre + DVec3::new(0.0, -4.0, 2.0), centre, up, 400.0, 400, 400),
        },
    };
    let radius = match model {
        ModelConfig::Ngp(c) => c.cube.map_or(1.5, |cube| cube.size as f64 * 0.5 * 3f64.sqrt()),
        ModelConfig::Seed(c) => 0.5 * (c.far - c.near) as f64,
    };
    let cube = match model {
        ModelConfig::Ngp(c) => {
            c.cube.map(|c| Aabb { lo: c.lo.map(f64::from), hi: c.lo.map(|l| l as f64 + c.size as f64) })
        }
        ModelConfig::Seed(_) => None,
    };
    Ok(Scene { model: model.name(), run, cameras, start, centre, up, radius, cube })
}

pub fn run(args: ViewArgs) -> Result<()> {
    if args.gpu.handle_list() {
        return Ok(());
    }
    check_display()?;
    // Nothing to keep: a signal closes the window at once.
    let _signals = crate::signals::Signals::install_immediate("the window was closed")?;
    let (scene, checkpoint) = load_scene(&args)?;
    let script = args.script.as_deref().map(script::read).transpose()?;
    window::run(args, window::Start::Checkpoint(Box::new((scene, checkpoint))), script.unwrap_or_default())
        .map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The training cameras a view steps through are the corrected ones; held-out views keep
    /// theirs, and a model without corrections leaves every camera as the data gives it.
    #[test]
    fn refined_training_cameras_are_shown_where_the_model_learnt_them() {
        let data = wgnerf::scene::builtin(wgnerf::scene::SceneViews::new(8, 8, 3, 2, 0));
        let model = ModelConfig::Ngp(wgnerf::scene::ngp_config());
        let moved = |i: usize| CameraCorrection {
            rotation: DVec3::new(0.01 * (i + 1) as f64, 0.0, 0.0),
            translation: DVec3::new(0.0, 0.05, 0.0),
            shift: 0.05,
        };
        let corrections: Vec<CameraCorrection> = (0..data.train.len()).map(moved).collect();
        let plain = scene_of(Some(&data), None, &model, &[], None).unwrap();
        let refined = scene_of(Some(&data), None, &model, &corrections, None).unwrap();
        let views = data.val.iter().chain(&data.train);
        assert_eq!(refined.cameras.len(), data.val.len() + data.train.len());
        for (i, (v, (p, r))) in views.zip(plain.cameras.iter().zip(&refined.cameras)).enumerate() {
            assert_eq!((&p.name, &r.name), (&v.name, &v.name));
            assert_eq!(p.camera.c2w, v.camera.c2w, "{}: moved without corrections", v.name);
            let want = match i.checked_sub(data.val.len()) {
                Some(t) => corrections[t].apply(&v.camera).c2w,
                None => v.camera.c2w,
            };
            assert_eq!(r.camera.c2w, want, "{}", v.name);
        }
        assert_ne!(refined.cameras[data.val.len()].camera.c2w, data.train[0].camera.c2w);
    }
}
