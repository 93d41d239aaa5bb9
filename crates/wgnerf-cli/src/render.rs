//! `render`: renders poses from a checkpoint, tile by tile — a dataset split's (scored with
//! PSNR and SSIM where ground truth exists), an orbit around the scene, or a nerfstudio camera
//! path — and writes pictures, metrics.json, and optionally a video of the frames.
//!
//! The pieces: [`pose_source`] says what to render, [`Model::render`] is the one call into
//! the renderer, [`write_outputs`] writes a view's files, [`print_table`] and
//! [`write_metrics`] report the scores, [`write_video`] assembles frames.

use std::collections::HashMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use clap::Parser;
use serde_json::{json, Value};
use wgnerf::appearance_fit::{fit_appearance, right_half_psnr};
use wgnerf::camera::Camera;
use wgnerf::camera_path::{fit_orbit, orbit, read_camera_path};
use wgnerf::checkpoint;
use wgnerf::dataset::{Dataset, Image, Split, View};
use wgnerf::model::DEFAULT_TILE_RAYS;
use wgnerf::models::CameraCorrection;
use wgnerf::video::{self, VideoFormat};
use wgnerf::Checkpoint;
use wgnerf::RenderedView;
use wgnerf::{metrics, picture, Error, GpuContext, Result};
use wgnerf::{ModelConfig, RenderOptions};

use crate::run_folder::RunFolder;
use crate::{progress_bar, write_json, DataArgs, GpuArgs};

#[derive(Parser, Debug, Clone)]
#[command(name = "render", version, about = "Render novel views from a wgnerf checkpoint.")]
#[command(mut_arg("data", |a| a.help(
    "Dataset folder (NSVF, Blender, transforms.json or COLMAP layout) whose poses to render \
     [the run's own, from its config.json]"
)))]
pub struct RenderArgs {
    /// A run folder (its checkpoint and config.json) or a checkpoint file.
    #[arg(long, value_name = "RUN_DIR_OR_FILE")]
    pub checkpoint: PathBuf,
    #[command(flatten)]
    pub data: DataArgs,
    /// Which poses to render (unless --orbit or --camera-path).
    #[arg(long, default_value = "test", value_parser = ["train", "val", "test"])]
    pub split: String,
    /// Render N poses on a circle around the scene (centre, distance and elevation fitted to
    /// the training cameras) as frame_0000.png, ...
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=100_000), conflicts_with_all = ["camera_path", "views"])]
    pub orbit: Option<u32>,
    /// The orbit's elevation in degrees [the training cameras' mean].
    #[arg(long, value_name = "DEG", requires = "orbit")]
    pub orbit_elevation: Option<f64>,
    /// Render the poses of a nerfstudio camera-path JSON file as frame_0000.png, ...
    #[arg(long, value_name = "FILE", conflicts_with = "views")]
    pub camera_path: Option<PathBuf>,
    /// Also assemble the frames into FILE.gif (built in) or FILE.mp4 (needs ffmpeg on PATH).
    #[arg(long, value_name = "FILE")]
    pub video: Option<PathBuf>,
    /// Frames per second of --video.
    #[arg(long, default_value_t = 24, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub fps: u32,
    /// Output folder: <view>.png, <view>_depth.png (turbo), <view>_depth16.png (raw 16-bit),
    /// <view>_depth.json (the depth range), <view>_compare.png (with ground truth),
    /// metrics.json (and <view>.exr with --exr).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Render at this width (intrinsics scaled); default the poses'.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub width: Option<u32>,
    /// Render at this height (intrinsics scaled); default the poses'.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub height: Option<u32>,
    /// Near bound: the seed model's sampling and the depth pictures' range [the checkpoint's;
    /// ngp: where the scene cube begins].
    #[arg(long, value_parser = finite)]
    pub near: Option<f32>,
    /// Far bound, likewise [the checkpoint's; ngp: where the scene cube ends].
    #[arg(long, value_parser = finite)]
    pub far: Option<f32>,
    /// A ray stops once its transmittance falls below this [ngp: 1e-4; seed: 0, the whole integral].
    #[arg(long)]
    pub min_transmittance: Option<f32>,
    /// Only these views of the split (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    pub views: Vec<String>,
    /// Also write <view>.exr: float premultiplied colour (R, G, B), opacity (A) and depth (Z).
    #[arg(long)]
    pub exr: bool,
    /// Render at most this many views.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Render only what lies inside this box, in world coordinates: XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX
    /// (ngp models; the viewer's crop panel shows the flag of its box).
    #[arg(long, value_name = "BOX", value_parser = crate::parse_crop, allow_hyphen_values = true)]
    pub crop: Option<wgnerf::dataset::Aabb>,
    /// Rays per tile at most: bounds GPU memory whatever the image size.
    #[arg(long, default_value_t = DEFAULT_TILE_RAYS, value_parser = clap::value_parser!(u32).range(1..=1 << 22))]
    pub tile_rays: u32,
    /// Also score each view as NeRF-W does, for models with appearance embeddings: fit an
    /// embedding to the left half of its image in STEPS steps (the rest of the model fixed),
    /// render with it (<view>_fitted.png) and score the right halves, fitted and with the
    /// training images' mean embedding.
    #[arg(long, value_name = "STEPS", value_parser = clap::value_parser!(u32).range(1..=100_000), conflicts_with_all = ["orbit", "camera_path"])]
    pub fit_appearance: Option<u32>,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

/// One pose to render: its output name, camera, and ground truth at the rendered size.
pub struct Pose {
    pub name: String,
    pub camera: Camera,
    pub truth: Option<Image>,
}

/// One rendered pose's report.
struct Row {
    name: String,
    /// None without ground truth at the rendered size.
    psnr: Option<f64>,
    /// None without ground truth, or for images smaller than SSIM's window.
    ssim: Option<f64>,
    seconds: f64,
    /// With --fit-appearance: the right half's PSNR with the mean embedding and with the
    /// fitted one.
    halves: Option<(f64, f64)>,
}

pub fn run(args: RenderArgs) -> Result<()> {
    let signals = crate::signals::Signals::install("the views written so far are kept")?;
    let out = args.out.clone();
    crate::in_out_folder(&out, &[RENDER_MANIFEST], &signals, || render(args, &signals))
}

fn render(args: RenderArgs, signals: &crate::signals::Signals) -> Result<()> {
    if args.gpu.handle_list() {
        return Ok(());
    }
    let file = if args.checkpoint.is_dir() {
        RunFolder { dir: args.checkpoint.clone() }.checkpoint_or_explain()?
    } else {
        args.checkpoint.clone()
    };
    let ck = Checkpoint::load(&file)?;
    let video = args.video.as_deref().map(|p| VideoFormat::of(p).map(|f| (p, f))).transpose()?;
    if video.is_some() && args.orbit.is_none() && args.camera_path.is_none() {
        return Err(Error::config("--video needs frames: pass --orbit N or --camera-path FILE"));
    }
    let corrections = ck.model.camera_corrections(&ck.state.params)?;
    let (what, mut poses) = pose_source(&args, &corrections)?;
    if let Some(n) = args.limit {
        poses.truncate(n);
    }
    check_names(&poses, &args.out, args.video.as_deref())?;
    for pose in &poses {
        wgnerf::Model::check_camera(&pose.camera)
            .map_err(|e| Error::config(format!("view '{}': {e}", pose.name)))?;
    }
    if let Some(steps) = args.fit_appearance {
        check_fit(&ck.model, &poses, steps)?;
    }
    let (near, far) = depth_range(&args, &ck.model, poses.first().map(|p| &p.camera));
    // For ngp models they only scale the depth pictures, but those divide by far - near.
    let given = args.near.is_some() || args.far.is_some();
    if given && !(near.is_finite() && far.is_finite() && 0.0 <= near && near < far) {
        return Err(Error::config(format!(
            "--near {near} and --far {far} must be finite with 0 <= near < far"
        )));
    }
    let ctx = args.gpu.open()?;
    let model = Model::open(ctx.clone(), &args, &ck, near, far)?;
    crate::create_out_folder(&args.out)?;
    let mut names: Vec<String> = poses.iter().flat_map(|p| output_files(&p.name)).collect();
    names.push("metrics.json".into());
    claim_outputs(&args.out, &names)?;
    if let Some((path, _)) = &video {
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        claim_outputs(dir, &[name])?;
    }
    eprintln!("rendering {} {what} poses of step {} into {}", poses.len(), ck.state.step, args.out.display());
    let start = Instant::now();
    let progress = Progress::new(&poses);
    let mut rows = Vec::new();
    for (i, pose) in poses.iter().enumerate() {
        signals.exit_if_received();
        let t0 = Instant::now();
        // A signal ends the process within a tile: the views rendered so far are written.
        let rendered = model.render(&pose.camera, &mut |done, _| {
            progress.within(i, &pose.name, done);
            signals.exit_if_received();
        })?;
        write_outputs(&args.out, pose, &rendered, near, far, args.exr)?;
        let (psnr, ssim) = score(&rendered, pose)?;
        let halves = match (args.fit_appearance, &pose.truth) {
            (Some(steps), Some(truth)) => {
                let view =
                    View { name: pose.name.clone(), camera: pose.camera.clone(), image: Some(truth.clone()) };
                let fitted = fit_appearance(ctx.clone(), &ck, &view, steps, &mut |done, steps| {
                    signals.exit_if_received();
                    progress.fitting(i, &pose.name, done, steps);
                })?;
                let fitted = Model::open(ctx.clone(), &args, &fitted, near, far)?
                    .render(&pose.camera, &mut |_, _| signals.exit_if_received())?;
                picture::save(
                    &picture::rgb_image(&fitted)?,
                    &args.out.join(format!("{}_fitted.png", pose.name)),
                )?;
                Some((right_half_psnr(&rendered, truth)?, right_half_psnr(&fitted, truth)?))
            }
            _ => None,
        };
        let seconds = t0.elapsed().as_secs_f64();
        progress.finished(i, &pose.name, seconds);
        rows.push(Row { name: pose.name.clone(), psnr, ssim, seconds, halves });
    }
    progress.clear();
    let total = start.elapsed().as_secs_f64();
    print_table(&rows);
    print_halves(&rows);
    let meta =
        json!({"step": ck.state.step, "split": what, "near": near, "far": far, "adapter": model.adapter});
    write_metrics(&args.out.join("metrics.json"), meta, &rows, total)?;
    println!("{} views in {total:.1} s -> {}", rows.len(), args.out.display());
    if let Some((path, format)) = video {
        write_video(path, format, &args.out, poses.len(), args.fps)?;
    }
    let broken: Vec<&str> =
        rows.iter().filter(|r| r.psnr.is_some_and(f64::is_nan)).map(|r| &*r.name).collect();
    if !broken.is_empty() {
        return Err(Error::config(format!(
            "PSNR is NaN (the render holds non-finite values) for view{} {}",
            if broken.len() == 1 { "" } else { "s" },
            broken.join(", ")
        )));
    }
    Ok(())
}

/// Refuses --fit-appearance where it cannot run: a model without appearance embeddings, or
/// poses without ground truth at their rendered size.
fn check_fit(model: &ModelConfig, poses: &[Pose], steps: u32) -> Result<()> {
    if !matches!(model, ModelConfig::Ngp(c) if c.appearance > 0) {
        return Err(Error::config(format!(
            "--fit-appearance {steps}: the checkpoint's model has no appearance embeddings (train it with --appearance FLOATS)"
        )));
    }
    if poses.iter().all(|p| p.truth.is_none()) {
        return Err(Error::config(format!(
            "--fit-appearance {steps}: no view has ground truth at the size rendered (leave out --width and --height)"
        )));
    }
    Ok(())
}

// ---- Pose sources -------------------------------------------------------------------------

/// The poses to render and what they are (`test`, `orbit`, `camera path`), at the size asked;
/// training views through `corrections`, the checkpoint's learned pose corrections (camera
/// refinement; empty without), as the model was trained on them.
pub fn pose_source(args: &RenderArgs, corrections: &[CameraCorrection]) -> Result<(String, Vec<Pose>)> {
    if let Some(file) = &args.camera_path {
        let cams = read_camera_path(file)?;
        let poses = frames(cams.iter().map(|c| resized(args, c)).collect::<Result<Vec<_>>>()?);
        return Ok(("camera path".into(), poses));
    }
    let dataset = load_dataset(args)?;
    if let Some(n) = args.orbit {
        let train: Vec<Camera> = dataset.train.iter().map(|v| v.camera.clone()).collect();
        let fit = fit_orbit(&train).map_err(|e| Error::dataset(&dataset.source, format!("--orbit: {e}")))?;
        let template = resized(args, &train[0])?;
        let elevation = args.orbit_elevation.unwrap_or(fit.elevation_deg);
        let cams = orbit(n as usize, fit.center, fit.radius, elevation, fit.up, &template)
            .map_err(|e| Error::config(format!("--orbit {n}: {e}")))?;
        return Ok(("orbit".into(), frames(cams)));
    }
    let split: Split = args.split.parse()?;
    let views = dataset.split(split);
    let unknown: Vec<&str> =
        args.views.iter().filter(|n| !views.iter().any(|v| &v.name == *n)).map(String::as_str).collect();
    if !unknown.is_empty() {
        return Err(Error::dataset(
            &dataset.source,
            format!("--views: no {} view named {}", args.split, unknown.join(", ")),
        ));
    }
    let corrected = split == Split::Train && !corrections.is_empty();
    if corrected && corrections.len() != views.len() {
        return Err(Error::dataset(
            &dataset.source,
            format!(
                "--split train: {} training views, but the checkpoint learned corrections of {} cameras",
                views.len(),
                corrections.len()
            ),
        ));
    }
    let poses = views
        .iter()
        .enumerate()
        .filter(|(_, v)| args.views.is_empty() || args.views.contains(&v.name))
        .map(|(i, v)| {
            let camera = if corrected { corrections[i].apply(&v.camera) } else { v.camera.clone() };
            let camera = resized(args, &camera)?;
            // Ground truth only compares at its own resolution.
            let same = (camera.width, camera.height) == (v.camera.width, v.camera.height);
            Ok(Pose { name: v.name.clone(), camera, truth: v.image.clone().filter(|_| same) })
        })
        .collect::<Result<Vec<_>>>()?;
    if poses.is_empty() {
        return Err(Error::dataset(&dataset.source, format!("no {} views to render", args.split)));
    }
    let what = if corrected { format!("{} (refined cameras)", args.split) } else { args.split.clone() };
    Ok((what, poses))
}

/// --data, else what the checkpoint's run folder trained on; --data is split as the run split
/// its data where the run's config.json is there (so `--split val` is its held-out views).
fn load_dataset(args: &RenderArgs) -> Result<Dataset> {
    let ck_file = checkpoint::resolve(&args.checkpoint);
    let dir = ck_file.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let source = if args.data.data.is_some() {
        let mut source = args.data.source()?;
        if dir.join("config.json").exists() {
            let run = RunFolder::read_config(&dir)?.data;
            // Split and sized as the run's own data.
            (source.holdout_every, source.downscale) = (run.holdout_every, run.downscale);
        }
        source
    } else {
        if !dir.join("config.json").exists() {
            return Err(Error::config(format!(
                "{} has no config.json beside it: pass --data",
                ck_file.display()
            )));
        }
        RunFolder::read_config(&dir)?.data
    };
    source.load()
}

/// Numbered frames, `frame_0000`, ...
fn frames(cams: Vec<Camera>) -> Vec<Pose> {
    cams.into_iter()
        .enumerate()
        .map(|(i, camera)| Pose { name: video::frame_name(i), camera, truth: None })
        .collect()
}

/// `cam` at --width/--height (one of them keeps the aspect ratio).
fn resized(args: &RenderArgs, cam: &Camera) -> Result<Camera> {
    let scaled = |a: u32, num: u32, den: u32| ((a as f64 * num as f64 / den as f64).round() as u32).max(1);
    let (w, h) = match (args.width, args.height) {
        (None, None) => return Ok(cam.clone()),
        (Some(w), Some(h)) => (w, h),
        (Some(w), None) => (w, scaled(cam.height, w, cam.width)),
        (None, Some(h)) => (scaled(cam.width, h, cam.height), h),
    };
    Ok(cam.resized(w, h))
}

// ---- Output names -------------------------------------------------------------------------

/// What a view's files are called, after its name: colour, turbo depth, 16-bit depth,
/// comparison, depth range, EXR (`write_outputs`), and the render with a fitted appearance.
const SUFFIXES: [&str; 7] =
    [".png", "_depth.png", "_depth16.png", "_compare.png", "_depth.json", ".exr", "_fitted.png"];

fn output_files(name: &str) -> [String; 7] {
    SUFFIXES.map(|s| format!("{name}{s}"))
}

/// Refuses view names that are not plain file names, or whose files would overwrite another
/// view's, metrics.json or the video (compared without case, for case-blind file systems).
fn check_names(poses: &[Pose], out: &Path, video: Option<&Path>) -> Result<()> {
    let odd: Vec<&str> = poses
        .iter()
        .map(|p| &*p.name)
        .filter(|n| n.is_empty() || n.contains(['/', '\\']) || *n == "." || *n == "..")
        .collect();
    if !odd.is_empty() {
        return Err(Error::config(format!("view names are not plain file names: {}", odd.join(", "))));
    }
    let mut owner: HashMap<String, String> = HashMap::new();
    owner.insert("metrics.json".into(), "metrics.json".into());
    if let Some(v) = video.filter(|v| v.parent().is_some_and(|p| same_dir(p, out))) {
        let file = v.file_name().map(|f| f.to_string_lossy().to_lowercase()).unwrap_or_default();
        owner.insert(file, format!("--video {}", v.display()));
    }
    let mut clashes = Vec::new();
    for p in poses {
        for f in output_files(&p.name) {
            if let Some(other) = owner.insert(f.to_lowercase(), p.name.clone()) {
                clashes.push(format!("{} ({f} is also {other}'s)", p.name));
            }
        }
    }
    if !clashes.is_empty() {
        clashes.dedup();
        return Err(Error::config(format!(
            "views whose files would overwrite others' in {}: {}",
            out.display(),
            clashes.join(", ")
        )));
    }
    Ok(())
}

/// The list of the files renders wrote in a folder: one name a line, each listed before it is
/// written, so that a render replaces its own files and never another's.
pub const RENDER_MANIFEST: &str = ".wgnerf-render";

/// Lists `names` (files of `dir`) in its render manifest, refusing any that exists there but
/// no render wrote (a dataset's images, a user's pictures).
fn claim_outputs(dir: &Path, names: &[String]) -> Result<()> {
    let manifest = dir.join(RENDER_MANIFEST);
    let listed = crate::read_list(&manifest, "render manifest")?;
    let foreign: Vec<&str> = names
        .iter()
        .filter(|n| !listed.contains(*n) && std::fs::symlink_metadata(dir.join(n)).is_ok())
        .map(String::as_str)
        .collect();
    for n in names {
        crate::refuse_link(&dir.join(n), "a render")?;
    }
    if !foreign.is_empty() {
        return Err(Error::bad_file(
            dir,
            format!(
                "holds files no render wrote, which this one would overwrite ({}): move them or choose another --out",
                foreign.iter().take(5).copied().collect::<Vec<_>>().join(", ")
            ),
        ));
    }
    let new: String = names.iter().filter(|n| !listed.contains(*n)).map(|n| format!("{n}\n")).collect();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&manifest)
        .map_err(|e| Error::io(&manifest, e))?;
    std::io::Write::write_all(&mut f, new.as_bytes()).map_err(|e| Error::io(&manifest, e))
}

fn same_dir(a: &Path, b: &Path) -> bool {
    let a = if a.as_os_str().is_empty() { Path::new(".") } else { a };
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

// ---- Rendering ----------------------------------------------------------------------------

/// A flag's number, refused unless finite (NaN would pass every range check).
fn finite(s: &str) -> std::result::Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{v} is not a finite number")),
        Err(e) => Err(e.to_string()),
    }
}

/// The depth range of the pictures: the flags, else the seed's sampling bounds, else the
/// distances at which the first pose sees the ngp model's scene cube.
fn depth_range(args: &RenderArgs, model: &ModelConfig, first: Option<&Camera>) -> (f32, f32) {
    let (near, far) = match model {
        ModelConfig::Seed(c) => (c.near, c.far),
        ModelConfig::Ngp(c) => match (c.cube, first) {
            (Some(cube), Some(cam)) => {
                let half = cube.size as f64 * 0.5;
                let o = cam.origin();
                let d = (0..3).map(|a| (o[a] - (cube.lo[a] as f64 + half)).powi(2)).sum::<f64>().sqrt();
                let r = half * 3f64.sqrt();
                let near = (d - r).max(0.01);
                (near as f32, (d + r).max(2.0 * near) as f32)
            }
            _ => (0.01, 10.0),
        },
    };
    (args.near.unwrap_or(near), args.far.unwrap_or(far))
}

/// The trained model on the GPU, and the one place that renders it.
struct Model {
    model: wgnerf::model::Model,
    adapter: String,
}

impl Model {
    fn open(ctx: Arc<GpuContext>, args: &RenderArgs, ck: &Checkpoint, near: f32, far: f32) -> Result<Model> {
        let mut options = RenderOptions::default();
        options.tile_rays = Some(args.tile_rays);
        options.near = Some(near);
        options.far = Some(far);
        options.min_transmittance = args.min_transmittance;
        options.crop = args.crop;
        let adapter = ctx.adapter.to_string();
        let model = wgnerf::model::Model::from_checkpoint(ctx, ck, options)?;
        Ok(Model { model, adapter })
    }

    fn render(&self, cam: &Camera, progress: &mut dyn FnMut(u64, u64)) -> Result<RenderedView> {
        self.model.render_with_progress(cam, &mut |done, total| {
            progress(done, total);
            std::ops::ControlFlow::Continue(())
        })
    }
}

/// Per-view progress over pixels, with elapsed time and ETA: a bar on a terminal, one line per
/// finished view otherwise.
struct Progress {
    bar: indicatif::ProgressBar,
    /// Pixels of the views before each view.
    before: Vec<u64>,
    total: u64,
    views: usize,
    start: Instant,
}

impl Progress {
    fn new(poses: &[Pose]) -> Self {
        let mut before = Vec::with_capacity(poses.len());
        let mut total = 0;
        for p in poses {
            before.push(total);
            total += p.camera.pixels() as u64;
        }
        let bar = progress_bar(total, "{elapsed_precise} [{bar:30}] {percent}% ETA {eta_precise} {msg}");
        if !std::io::stderr().is_terminal() {
            bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
        Progress { bar, before, total, views: poses.len(), start: Instant::now() }
    }

    fn within(&self, i: usize, name: &str, done: u64) {
        self.bar.set_position(self.before[i] + done);
        self.bar.set_message(format!("view {}/{} {name}", i + 1, self.views));
    }

    fn fitting(&self, i: usize, name: &str, done: u32, steps: u32) {
        self.bar.set_message(format!(
            "view {}/{} {name}: fitting its appearance, step {done}/{steps}",
            i + 1,
            self.views
        ));
    }

    fn finished(&self, i: usize, name: &str, seconds: f64) {
        let done = self.before.get(i + 1).copied().unwrap_or(self.total);
        self.bar.set_position(done);
        if self.bar.is_hidden() {
            let elapsed = self.start.elapsed().as_secs_f64();
            let eta = elapsed / done.max(1) as f64 * (self.total - done) as f64;
            eprintln!(
                "view {}/{} {name} in {seconds:.1} s; elapsed {}, ETA {}",
                i + 1,
                self.views,
                clock(elapsed),
                clock(eta)
            );
        }
    }

    fn clear(&self) {
        self.bar.finish_and_clear();
    }
}

/// Seconds as h:mm:ss.
fn clock(s: f64) -> String {
    let s = s.round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

// ---- Outputs ------------------------------------------------------------------------------

/// A view's pictures: colour, turbo depth, raw 16-bit depth and its range, the comparison with
/// ground truth, and the EXR when `exr` is set.
pub fn write_outputs(
    out: &Path,
    pose: &Pose,
    view: &RenderedView,
    near: f32,
    far: f32,
    exr: bool,
) -> Result<()> {
    let [png, depth, depth16, compare, depth_json, exr_file, _] =
        output_files(&pose.name).map(|f| out.join(f));
    picture::save(&picture::rgb_image(view)?, &png)?;
    picture::save(&picture::depth_image(view, near, far)?, &depth)?;
    picture::save(&picture::depth16_image(view, near, far)?, &depth16)?;
    write_json(
        &depth_json,
        &json!({
            "near": near,
            "far": far,
            "depth": "z-depth of what the ray hit (sum w t / opacity), world units",
            "colour_map": "turbo from near (blue) to far (red), faded by opacity; black where nothing was hit",
            "depth16": "0 where nothing was hit, else v = 1 + round(65534 (z - near) / (far - near)): z = near + (v - 1) (far - near) / 65534",
        }),
    )?;
    if let Some(truth) = &pose.truth {
        picture::save(&picture::compare_image(view, truth)?, &compare)?;
    }
    if exr {
        picture::save_exr(view, &exr_file)?;
    }
    Ok(())
}

/// PSNR and SSIM against the pose's ground truth, where it has one.
fn score(view: &RenderedView, pose: &Pose) -> Result<(Option<f64>, Option<f64>)> {
    let Some(truth) = &pose.truth else { return Ok((None, None)) };
    let target = truth.on_background(view.background);
    let psnr = metrics::psnr(metrics::mse(&view.rgb, &target));
    let small = view.width < metrics::SSIM_WINDOW || view.height < metrics::SSIM_WINDOW;
    let ssim = if small { None } else { Some(metrics::ssim(&view.rgb, &target, view.width, view.height)?) };
    Ok((Some(psnr), ssim))
}

/// A score for the table: NaN shows as NaN, no score as "-".
fn cell(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:.digits$}"))
}

/// A score for JSON: a number, null without one, or the string "NaN" (JSON has no NaN).
fn json_score(v: Option<f64>) -> Value {
    match v {
        Some(v) if v.is_nan() => json!("NaN"),
        v => json!(v),
    }
}

/// The mean of the scores there are (NaN if any is NaN), None if there are none.
fn mean(scores: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let s: Vec<f64> = scores.flatten().collect();
    (!s.is_empty()).then(|| s.iter().sum::<f64>() / s.len() as f64)
}

/// The per-view table with the means, when any view has ground truth.
fn print_table(rows: &[Row]) {
    if rows.iter().all(|r| r.psnr.is_none()) {
        return;
    }
    println!("{:<24} {:>9} {:>7} {:>9}", "view", "PSNR dB", "SSIM", "seconds");
    for r in rows {
        println!("{:<24} {:>9} {:>7} {:>9.2}", r.name, cell(r.psnr, 2), cell(r.ssim, 4), r.seconds);
    }
    let (p, s) = (mean(rows.iter().map(|r| r.psnr)), mean(rows.iter().map(|r| r.ssim)));
    println!("{:<24} {:>9} {:>7}", "mean", cell(p, 2), cell(s, 4));
}

/// With --fit-appearance, the right halves' scores (NeRF-W's protocol) with their means.
fn print_halves(rows: &[Row]) {
    if rows.iter().all(|r| r.halves.is_none()) {
        return;
    }
    println!("right halves (the left fitted an appearance embedding):");
    println!("{:<24} {:>13} {:>15}", "view", "mean emb. dB", "fitted emb. dB");
    for r in rows {
        let (m, f) = (r.halves.map(|h| h.0), r.halves.map(|h| h.1));
        println!("{:<24} {:>13} {:>15}", r.name, cell(m, 2), cell(f, 2));
    }
    let (m, f) =
        (mean(rows.iter().map(|r| r.halves.map(|h| h.0))), mean(rows.iter().map(|r| r.halves.map(|h| h.1))));
    println!("{:<24} {:>13} {:>15}", "mean", cell(m, 2), cell(f, 2));
}

/// metrics.json: `meta`'s fields, then per view `view`, `psnr`, `ssim`, `seconds` (and the
/// right halves' scores with --fit-appearance), and their means and `seconds`.
fn write_metrics(path: &Path, meta: Value, rows: &[Row], seconds: f64) -> Result<()> {
    let mut doc = meta;
    let views: Vec<Value> = rows
        .iter()
        .map(|r| {
            let mut v = json!({"view": r.name, "psnr": json_score(r.psnr), "ssim": json_score(r.ssim), "seconds": r.seconds});
            if let Some((m, f)) = r.halves {
                v["right_half_psnr_mean_embedding"] = json_score(Some(m));
                v["right_half_psnr_fitted_embedding"] = json_score(Some(f));
            }
            v
        })
        .collect();
    doc["views"] = json!(views);
    doc["mean_psnr"] = json_score(mean(rows.iter().map(|r| r.psnr)));
    doc["mean_ssim"] = json_score(mean(rows.iter().map(|r| r.ssim)));
    if rows.iter().any(|r| r.halves.is_some()) {
        doc["mean_right_half_psnr_mean_embedding"] =
            json_score(mean(rows.iter().map(|r| r.halves.map(|h| h.0))));
        doc["mean_right_half_psnr_fitted_embedding"] =
            json_score(mean(rows.iter().map(|r| r.halves.map(|h| h.1))));
    }
    doc["seconds"] = json!(seconds);
    write_json(path, &doc)
}

/// The frames `frame_0000.png`... in `dir` as a video; without ffmpeg an MP4 is skipped with a
/// warning (the frames stay).
fn write_video(path: &Path, format: VideoFormat, dir: &Path, n: usize, fps: u32) -> Result<()> {
    match format {
        VideoFormat::Gif => {
            let frames: Vec<PathBuf> =
                (0..n).map(|i| dir.join(format!("{}.png", video::frame_name(i)))).collect();
            video::write_gif(path, &frames, fps)?;
        }
        VideoFormat::Mp4 if !video::ffmpeg_available() => {
            eprintln!(
                "warning: --video {}: ffmpeg is not on PATH, so no MP4; the frames are in {} (or ask for a .gif)",
                path.display(),
                dir.display()
            );
            return Ok(());
        }
        VideoFormat::Mp4 => video::write_mp4(path, dir, n, fps)?,
    }
    println!("video -> {}", path.display());
    Ok(())
}
