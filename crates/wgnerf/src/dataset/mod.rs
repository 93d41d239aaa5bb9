//! Datasets: the NSVF, Blender (NeRF-synthetic), instant-ngp/nerfstudio (`transforms.json`)
//! and COLMAP layouts, detected automatically, checked thoroughly (every problem is an error
//! naming the file, never a panic), and the built-in procedural scene.
//!
//! Every file is read through [`crate::io::read_regular`] (regular files only, size-limited);
//! image headers are checked before decoding; lens distortion is removed at load
//! ([`mod@undistort`]); views of other sizes than the most common one are resized to it.

mod blender;
mod colmap;
mod ngp;
mod nsvf;
// Lens undistortion, public for its tests.
#[doc(hidden)]
pub mod undistort;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{DMat4, DVec3, DVec4};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::io::{open_regular, read_regular, read_regular_to_string, MAX_IMAGE, MAX_TEXT};
use undistort::{undistort, Distortion};

/// A dataset layout on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// NSVF: `intrinsics.txt`, `pose/*.txt`, `rgb/*.png` (split by the `0_`/`1_`/`2_` prefix).
    Nsvf,
    /// Blender (NeRF-synthetic): `transforms_{train,val,test}.json`.
    Blender,
    /// instant-ngp / nerfstudio: `transforms.json`.
    Ngp,
    /// A COLMAP sparse model (text or binary) beside its images.
    Colmap,
}

impl Format {
    /// Every layout the loaders read.
    pub const ALL: [Format; 4] = [Format::Nsvf, Format::Blender, Format::Ngp, Format::Colmap];

    /// The name `--format` takes.
    pub fn name(self) -> &'static str {
        match self {
            Format::Nsvf => "nsvf",
            Format::Blender => "blender",
            Format::Ngp => "ngp",
            Format::Colmap => "colmap",
        }
    }
}

impl std::str::FromStr for Format {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let names = Format::ALL.map(Format::name);
        let expected = format!("{} or {}", names[..names.len() - 1].join(", "), names[names.len() - 1]);
        by_name(s, &Format::ALL.map(|f| (f.name(), f)), "dataset format", &expected)
    }
}

/// The value named `s` (any case) among `choices`; else an error saying what it should be.
fn by_name<T: Copy>(s: &str, choices: &[(&str, T)], what: &str, expected: &str) -> Result<T> {
    let lower = s.to_ascii_lowercase();
    choices
        .iter()
        .find(|(name, _)| *name == lower)
        .map(|&(_, v)| v)
        .ok_or_else(|| Error::config(format!("unknown {what} '{lower}' ({expected})")))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
/// One of a dataset's three lists of views.
pub enum Split {
    /// What training fits.
    Train,
    /// Held out: scored during and after training.
    Val,
    /// Held out for final reports (renders, not training).
    Test,
}

impl std::str::FromStr for Split {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let splits = [("train", Split::Train), ("val", Split::Val), ("test", Split::Test)];
        by_name(s, &splits, "split", "train, val or test")
    }
}

/// How to load formats that leave some choices open (`Default`, then assign fields).
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct LoadOptions {
    /// Formats without a split of their own (a single `transforms.json`, COLMAP) hold out
    /// every Nth view (in name order, starting with the first) as the validation split;
    /// 0 holds out none.
    pub holdout_every: u32,
    /// Every view shrunk this many times a side (`1`: as they are), `DOWNSCALE_MAX` at most:
    /// the box filter of `Image::downscaled`, intrinsics divided with it. Each image is shrunk
    /// as it is read, so no more than one is ever held at its file's size.
    pub downscale: u32,
    /// Shrink further where the training images would not fit this budget: by the least
    /// factor from `downscale` up at which they do, chosen from the cameras before any pixel
    /// is decoded, with a warning naming it (`Dataset::downscale` says which). None: no limit.
    pub fit: Option<ImageBudget>,
    /// Told as the images are decoded (on every core): images decoded, images listed so far.
    /// A layout of several split files lists each split's in turn, so the second count can
    /// grow. None: not told.
    pub progress: Option<LoadProgress>,
}

/// A callback of [`LoadOptions::progress`], called from the decoding threads with (images
/// decoded, images listed so far).
#[derive(Clone)]
pub struct LoadProgress(pub std::sync::Arc<dyn Fn(usize, usize) + Send + Sync>);

impl std::fmt::Debug for LoadProgress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LoadProgress(..)")
    }
}

/// What the training images may take: `bytes` of RGBA8 in all, `max_side` pixels a side and
/// `max_images` of them (a GPU's texture-array memory, side and layers;
/// [`IMAGE_MEMORY_BUDGET`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageBudget {
    /// RGBA8 bytes of all training images together.
    pub bytes: u64,
    /// The longest side an image may have.
    pub max_side: u32,
    /// The most training images: more are refused before any is decoded.
    pub max_images: u32,
}

/// The most `LoadOptions::downscale` takes.
pub const DOWNSCALE_MAX: u32 = 64;

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions { holdout_every: 8, downscale: 1, fit: None, progress: None }
    }
}

/// An RGBA8 image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Pixels across.
    pub width: u32,
    /// Pixels down.
    pub height: u32,
    /// `width * height` pixels of 4 bytes, straight (not premultiplied) alpha.
    pub rgba: Vec<u8>,
}

impl Image {
    /// Linear RGB over the grey level `background` (scores compare a render with its image on
    /// the background it was rendered on), as f64 for metrics.
    pub fn on_background(&self, background: f32) -> Vec<[f64; 3]> {
        let bg = background as f64;
        self.rgba
            .chunks_exact(4)
            .map(|p| {
                let a = p[3] as f64 / 255.0;
                [0, 1, 2].map(|c| p[c] as f64 / 255.0 * a + (1.0 - a) * bg)
            })
            .collect()
    }

    /// Refuses an image whose bytes are not `width` x `height` RGBA8 pixels.
    pub(crate) fn check_bytes(&self) -> Result<()> {
        let need = self.width as u64 * self.height as u64 * 4;
        if self.rgba.len() as u64 != need {
            return Err(Error::config(format!(
                "a {}x{} image holds {} bytes of RGBA, not {need}",
                self.width,
                self.height,
                self.rgba.len()
            )));
        }
        Ok(())
    }

    /// The image resized to `width` x `height` (bilinear), both positive.
    pub fn resized(&self, width: u32, height: u32) -> Result<Image> {
        self.check_bytes()?;
        if width == 0 || height == 0 {
            return Err(Error::config(format!("an image cannot be resized to {width}x{height}")));
        }
        let buf = image::RgbaImage::from_raw(self.width, self.height, self.rgba.clone())
            .expect("checked: width x height RGBA pixels");
        let out = image::imageops::resize(&buf, width, height, image::imageops::FilterType::Triangle);
        Ok(Image { width, height, rgba: out.into_raw() })
    }

    /// The image shrunk `n` times a side by a box filter: pixel (x, y) is the mean of the
    /// source's `n` × `n` block at (n x, n y), colours weighted by alpha (so transparent
    /// pixels lend no colour to an edge); a partial block at the right or bottom is dropped.
    /// `n` is at least 1 and at most each side.
    pub fn downscaled(&self, n: u32) -> Result<Image> {
        self.check_bytes()?;
        if n == 0 || n > self.width || n > self.height {
            return Err(Error::config(format!(
                "a {}x{} image cannot be shrunk {n} times a side",
                self.width, self.height
            )));
        }
        let (w, h) = (self.width / n, self.height / n);
        let mut rgba = Vec::with_capacity((w * h * 4) as usize);
        for y in 0..h {
            for x in 0..w {
                let (mut sum, mut alpha) = ([0u64; 3], 0u64);
                let mut plain = [0u64; 3];
                for dy in 0..n {
                    let row = ((y * n + dy) * self.width + x * n) as usize * 4;
                    for p in self.rgba[row..row + 4 * n as usize].chunks(4) {
                        let a = p[3] as u64;
                        for c in 0..3 {
                            sum[c] += p[c] as u64 * a;
                            plain[c] += p[c] as u64;
                        }
                        alpha += a;
                    }
                }
                let count = (n * n) as u64;
                // Fully transparent blocks keep their plain mean colour.
                let rgb = if alpha > 0 {
                    sum.map(|s| (s + alpha / 2) / alpha)
                } else {
                    plain.map(|s| (s + count / 2) / count)
                };
                rgba.extend(rgb.map(|v| v as u8));
                rgba.push(((alpha + count / 2) / count) as u8);
            }
        }
        Ok(Image { width: w, height: h, rgba })
    }

    /// Whether any pixel is not opaque: only such images can be trained on a random
    /// background (an opaque image's own background is part of what it shows).
    pub fn has_alpha(&self) -> bool {
        has_alpha(&self.rgba)
    }
}

/// Whether any RGBA8 pixel of `rgba` is not opaque.
pub fn has_alpha(rgba: &[u8]) -> bool {
    rgba.chunks_exact(4).any(|p| p[3] < 255)
}

/// A posed view: a camera and, unless it is a pose to render only, its image.
#[derive(Clone, Debug)]
pub struct View {
    /// The image or pose file stem (`1_val_0007`, `r_7`); unique within its split.
    pub name: String,
    /// Where it was seen from.
    pub camera: Camera,
    /// What was seen, the camera's size (`None`: a pose without an image).
    pub image: Option<Image>,
}

impl View {
    /// Refuses a name that is empty, too long or holds control characters, a camera
    /// [`Camera::check`] refuses, and an image that is not the camera's size in RGBA8 (a view
    /// of `split`, for the error).
    pub fn check(&self, split: &str) -> Result<()> {
        let c = &self.camera;
        if let Some(problem) = name_problem(&self.name) {
            return Err(Error::config(format!("{split} view: {problem}")));
        }
        c.check().map_err(|reason| Error::config(format!("{split} view '{}': {reason}", self.name)))?;
        match &self.image {
            Some(img) if (img.width, img.height) != (c.width, c.height) => Err(Error::config(format!(
                "{split} view '{}': image {}x{}, camera {}x{}",
                self.name, img.width, img.height, c.width, c.height
            ))),
            Some(img) => {
                img.check_bytes().map_err(|e| Error::config(format!("{split} view '{}': {e}", self.name)))
            }
            None => Ok(()),
        }
    }
}

/// An axis-aligned box in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// The corner with the smallest coordinates.
    pub lo: [f64; 3],
    /// The corner with the largest coordinates.
    pub hi: [f64; 3],
}

/// Posed images split into training, held-out and test views, with the bounds the scene
/// lies in.
///
/// Load one from disk ([`Dataset::load`]), take the built-in scene
/// ([`crate::scene::builtin`]) or build one from views made in code
/// ([`Dataset::from_views`]).
#[derive(Clone, Debug)]
pub struct Dataset {
    /// Where it was read from (`builtin` for the procedural scene).
    pub source: String,
    /// What training fits (every view has an image).
    pub train: Vec<View>,
    /// Held-out views, scored during and after training.
    pub val: Vec<View>,
    /// Test views (poses to render; scored where they have images).
    pub test: Vec<View>,
    /// The seed model's default near sampling bound (z-depth).
    pub near: f32,
    /// The seed model's default far sampling bound.
    pub far: f32,
    /// Where `near` and `far` came from, for reports.
    pub bounds_from: String,
    /// The box that holds the scene (`bbox.txt`, ...), for estimators that need one; None
    /// when the data does not say (the estimator then derives one from the cameras).
    pub scene_box: Option<Aabb>,
    /// Where the data says its scene goes on beyond the part in front (instant-ngp's
    /// `aabb_scale` > 1): the box of that part, which a contracted model keeps at full
    /// resolution (`NgpConfig::contract`). None: a contracted model keeps `scene_box`.
    pub foreground_box: Option<Aabb>,
    /// Whether the scene goes on beyond `scene_box` all round: a COLMAP capture's box holds
    /// the core of its sparse points, not the room or the land around them. `train`
    /// contracts space for such data by default (`NgpConfig::contract`).
    pub unbounded: bool,
    /// What the loader did that the user should know about, one line each (files read from
    /// outside the dataset folder, views resized).
    pub warnings: Vec<String>,
    /// How many times a side every view was shrunk from its file (`LoadOptions::downscale`,
    /// or more where `LoadOptions::fit` asked for it); 1 for views made in memory.
    pub downscale: u32,
}

/// The NeRF-synthetic scenes' near and far bounds, the convention where a dataset gives none.
pub const SYNTHETIC_BOUNDS: (f32, f32) = (2.0, 6.0);

impl Dataset {
    /// No views yet, and the synthetic scenes' conventional bounds (`why` says so).
    fn empty(root: &Path, why: &str) -> Self {
        Dataset {
            source: root.display().to_string(),
            train: vec![],
            val: vec![],
            test: vec![],
            near: SYNTHETIC_BOUNDS.0,
            far: SYNTHETIC_BOUNDS.1,
            bounds_from: why.into(),
            scene_box: None,
            foreground_box: None,
            unbounded: false,
            warnings: vec![],
            downscale: 1,
        }
    }

    /// Loads the dataset at `root` in whichever layout is there, with default options.
    ///
    /// ```no_run
    /// let data = wgnerf::Dataset::load(std::path::Path::new("data/lego"))?;
    /// println!("{} training views, {} held out", data.train.len(), data.val.len());
    /// # Ok::<(), wgnerf::Error>(())
    /// ```
    pub fn load(root: &Path) -> Result<Dataset> {
        load(root, None)
    }

    /// Loads the dataset at `root` in `format` (`None`: detected) with `options`.
    pub fn load_with(root: &Path, format: Option<Format>, options: &LoadOptions) -> Result<Dataset> {
        load_with(root, format, options)
    }

    /// A dataset of views an app made: `train` to fit (each with an image of its camera's size,
    /// all one size), `val` to score; names are unique within each. Near and far are the synthetic scenes' convention, 2 to
    /// 6, and there is no scene box: the ngp model fits its cube to what the cameras see.
    ///
    /// ```
    /// use wgnerf::glam::DVec3;
    /// use wgnerf::{Camera, Dataset, Image, View};
    ///
    /// let camera = Camera::look_at(DVec3::new(0.0, -4.0, 0.0), DVec3::ZERO, DVec3::Z, 20.0, 8, 8);
    /// let image = Image { width: 8, height: 8, rgba: vec![255; 8 * 8 * 4] };
    /// let view = View { name: "white".into(), camera, image: Some(image) };
    /// let data = Dataset::from_views(vec![view], vec![])?;
    /// assert_eq!(data.train.len(), 1);
    /// assert!(Dataset::from_views(vec![], vec![]).is_err());
    /// # Ok::<(), wgnerf::Error>(())
    /// ```
    pub fn from_views(train: Vec<View>, val: Vec<View>) -> Result<Dataset> {
        let mut ds = Dataset::empty(Path::new("app"), "the synthetic scenes' convention");
        if train.is_empty() {
            return Err(Error::config("a dataset needs at least one training view"));
        }
        ds.train = train;
        ds.require_training()?;
        for v in &val {
            v.check("held-out")?;
        }
        for (split, views) in [("training", &ds.train), ("held-out", &val)] {
            let mut names = std::collections::HashSet::new();
            if let Some(v) = views.iter().find(|v| !names.insert(&v.name)) {
                return Err(Error::config(format!("two {split} views are named '{}'", v.name)));
            }
        }
        let size = (ds.train[0].camera.width, ds.train[0].camera.height);
        if let Some(v) = ds.train.iter().find(|v| (v.camera.width, v.camera.height) != size) {
            return Err(Error::config(format!(
                "training view '{}' is {}x{}, the first {}x{}: training views share one size",
                v.name, v.camera.width, v.camera.height, size.0, size.1
            )));
        }
        ds.val = val;
        Ok(ds)
    }

    /// The views of `split`.
    pub fn split(&self, split: Split) -> &[View] {
        match split {
            Split::Train => &self.train,
            Split::Val => &self.val,
            Split::Test => &self.test,
        }
    }

    /// Refuses a dataset without training views (one loaded to render a split may have none),
    /// or with one that fails [`View::check`] or has no image.
    pub fn require_training(&self) -> Result<()> {
        if self.train.is_empty() {
            return Err(Error::dataset(&self.source, "the training split is empty"));
        }
        for v in &self.train {
            v.check("training")?;
            if v.image.is_none() {
                return Err(Error::config(format!("training view '{}' has no image", v.name)));
            }
        }
        Ok(())
    }

    /// Training cameras and images, as `Trainer::new` takes them.
    pub fn training_views(&self) -> (Vec<Camera>, Vec<&[u8]>) {
        let cams = self.train.iter().map(|v| v.camera.clone()).collect();
        let imgs =
            self.train.iter().map(|v| v.image.as_ref().map(|i| i.rgba.as_slice()).unwrap_or(&[])).collect();
        (cams, imgs)
    }

    fn push(&mut self, split: Split, view: View) {
        match split {
            Split::Train => self.train.push(view),
            Split::Val => self.val.push(view),
            Split::Test => self.test.push(view),
        }
    }

    /// `views` split by `holdout_every`, in name order.
    fn hold_out(&mut self, mut views: Vec<View>, opts: &LoadOptions) {
        views.sort_by(|a, b| a.name.cmp(&b.name));
        let n = views.len();
        for (i, v) in views.into_iter().enumerate() {
            let held = opts.holdout_every > 0 && n > 1 && i % opts.holdout_every as usize == 0;
            self.push(if held { Split::Val } else { Split::Train }, v);
        }
    }

    /// Near and far from `scene_box` seen from the training cameras.
    fn bounds_from_scene_box(&mut self, file: &Path, what: &str) -> Result<()> {
        let b = self.scene_box.ok_or_else(|| Error::bad_file(file, "no box for the bounds"))?;
        let (near, far) = bounds_from_box(file, &self.train, DVec3::from(b.lo), DVec3::from(b.hi))?;
        self.near = near;
        self.far = far;
        self.bounds_from = format!("{what} seen from the training cameras ({near:.3}, {far:.3})");
        Ok(())
    }
}

/// Loads the dataset at `root`, in `format` or the layout found there, with default options.
pub fn load(root: &Path, format: Option<Format>) -> Result<Dataset> {
    load_with(root, format, &LoadOptions::default())
}

/// Whether the dataset at `root` (in `format`, else the layout found there) splits its views
/// itself, so that `LoadOptions::holdout_every` does not apply to it: NSVF's names, Blender's
/// and a `transforms.json` layout's `transforms_train.json`. Told before any image is read.
pub fn splits_itself(root: &Path, format: Option<Format>) -> Result<bool> {
    let format = match format {
        Some(f) => f,
        None => detect(root)?,
    };
    Ok(match format {
        Format::Nsvf | Format::Blender => true,
        Format::Ngp => ngp::has_split_files(root),
        Format::Colmap => false,
    })
}

/// Loads the dataset at `root`, in `format` or the layout found there.
pub fn load_with(root: &Path, format: Option<Format>, opts: &LoadOptions) -> Result<Dataset> {
    if !(1..=DOWNSCALE_MAX).contains(&opts.downscale) {
        return Err(Error::setting(
            "downscale",
            format!("{} must be between 1 and {DOWNSCALE_MAX}", opts.downscale),
        ));
    }
    let meta = std::fs::metadata(root).map_err(|e| Error::io(root, e))?;
    if !meta.is_dir() {
        return Err(Error::dataset(root, "is not a folder"));
    }
    let format = match format {
        Some(f) => f,
        None => detect(root)?,
    };
    let decoded = Decoded::new(opts.progress.as_ref());
    let read = |pixels: Pixels| -> Result<Dataset> {
        let mut ds = match format {
            Format::Nsvf => nsvf::load(root, pixels)?,
            Format::Blender => blender::load(root, pixels)?,
            Format::Ngp => ngp::load(root, opts, pixels)?,
            Format::Colmap => colmap::load(root, opts, pixels)?,
        };
        // Training needs training views ([`Dataset::require_training`]); rendering a split only it.
        if ds.train.is_empty() && ds.val.is_empty() && ds.test.is_empty() {
            return Err(Error::dataset(root, "holds no views"));
        }
        let n = match pixels {
            Pixels::Shrunk(n, _) => n,
            Pixels::Skipped => 1,
        };
        shrink_cameras(&mut ds, n).map_err(|e| Error::dataset(root, e))?;
        one_size(&mut ds)?;
        ds.downscale = n;
        Ok(ds)
    };
    let Some(budget) = opts.fit else { return read(Pixels::Shrunk(opts.downscale, &decoded)) };
    // The factor comes from the cameras alone, so that no image is decoded at a size that
    // does not fit.
    let cameras = read(Pixels::Skipped)?;
    let n = budget.factor(&cameras.train, opts.downscale)?;
    let mut ds = read(Pixels::Shrunk(n, &decoded))?;
    if n > opts.downscale {
        let (count, first) = (cameras.train.len() as u64, &cameras.train[0].camera);
        ds.warnings.push(format!(
            "{count} training images of {}x{} need {} MiB, over the {} MiB (and {} pixels a side) they may \
             take: loaded at --downscale {n} ({}x{}); pass --downscale N to choose",
            first.width,
            first.height,
            (count * first.pixel_count() * 4) >> 20,
            budget.bytes >> 20,
            budget.max_side,
            first.width / n,
            first.height / n
        ));
    }
    Ok(ds)
}

/// The bytes `train` lets its training images take on the GPU (one RGBA8 texture array): a
/// quarter of an 8 GiB GPU. instant-ngp runs out of memory on 86 photos of 4000×3000 (its
/// issue 182): 3.8 GiB of RGBA8 here.
pub const IMAGE_MEMORY_BUDGET: u64 = 2 << 30;

impl ImageBudget {
    /// The least factor from `from` up at which the training views `train` (cameras of one
    /// size) fit.
    fn factor(&self, train: &[View], from: u32) -> Result<u32> {
        let Some(first) = train.first().map(|v| &v.camera) else { return Ok(from) };
        if train.len() as u64 > self.max_images as u64 {
            return Err(Error::config(format!(
                "{} training images, over the {} the GPU's texture array holds: hold more out \
                 (--holdout-every) or take fewer frames",
                train.len(),
                self.max_images
            )));
        }
        let bytes = |n: u32| train.len() as u64 * (first.width / n) as u64 * (first.height / n) as u64 * 4;
        let fits = |n: u32| {
            bytes(n) <= self.bytes && first.width / n <= self.max_side && first.height / n <= self.max_side
        };
        let most = DOWNSCALE_MAX.min(first.width).min(first.height).max(from);
        (from..=most).find(|&n| fits(n)).ok_or_else(|| {
            Error::config(format!(
                "{} training images of {}x{} do not fit {} MiB even at --downscale {most}",
                train.len(),
                first.width,
                first.height,
                self.bytes >> 20
            ))
        })
    }
}

/// Every camera shrunk `n` times a side, as its image was when it was read (a new pixel
/// covers an `n` × `n` block of old ones from the top-left corner, so focal lengths and the
/// principal point divide by `n`).
fn shrink_cameras(ds: &mut Dataset, n: u32) -> std::result::Result<(), String> {
    if n == 1 {
        return Ok(());
    }
    for v in ds.train.iter_mut().chain(&mut ds.val).chain(&mut ds.test) {
        let c = &mut v.camera;
        if c.width < n || c.height < n {
            return Err(format!(
                "--downscale {n}: view {} is {}x{}, smaller than that",
                v.name, c.width, c.height
            ));
        }
        *c = shrunk(c, n);
    }
    Ok(())
}

fn shrunk(c: &Camera, n: u32) -> Camera {
    let k = n as f64;
    Camera {
        fx: c.fx / k,
        fy: c.fy / k,
        cx: c.cx / k,
        cy: c.cy / k,
        width: c.width / n,
        height: c.height / n,
        c2w: c.c2w,
    }
}

/// How far a loader reads its views' images.
#[derive(Clone, Copy)]
enum Pixels<'a> {
    /// Decoded, undistorted and shrunk `n` times a side (`Image::downscaled`) one at a time,
    /// each counted in the load's tally.
    Shrunk(u32, &'a Decoded<'a>),
    /// Not decoded (views get no image): the cameras alone, to choose a factor from.
    Skipped,
}

/// A load's images decoded and listed so far, told to its `LoadOptions::progress`.
struct Decoded<'a> {
    progress: Option<&'a LoadProgress>,
    listed: std::sync::atomic::AtomicUsize,
    done: std::sync::atomic::AtomicUsize,
}

impl<'a> Decoded<'a> {
    fn new(progress: Option<&'a LoadProgress>) -> Self {
        Decoded { progress, listed: Default::default(), done: Default::default() }
    }

    fn list(&self, n: usize) {
        use std::sync::atomic::Ordering::Relaxed;
        let listed = self.listed.fetch_add(n, Relaxed) + n;
        if let Some(p) = self.progress {
            (p.0)(self.done.load(Relaxed), listed);
        }
    }

    fn one_done(&self) {
        use std::sync::atomic::Ordering::Relaxed;
        let done = self.done.fetch_add(1, Relaxed) + 1;
        if let Some(p) = self.progress {
            (p.0)(done, self.listed.load(Relaxed));
        }
    }
}

/// An image a loader decodes once all its views are listed ([`with_images`]): the file, the
/// camera that took it (of the file's size), its lens distortion, the factor it is shrunk by.
struct ImageJob {
    path: PathBuf,
    camera: Camera,
    d: Distortion,
    n: u32,
}

impl ImageJob {
    /// Read, shrunk, undistorted.
    fn decode(&self) -> Result<Image> {
        let mut image = read_image(&self.path, Some((self.camera.width, self.camera.height)))?;
        // A view smaller than `n` is refused with its camera (`shrink_cameras`).
        let n = if image.width >= self.n && image.height >= self.n { self.n } else { 1 };
        if n > 1 {
            image = image.downscaled(n)?;
        }
        // The distortion is a map of the normalised image plane, the same at any size: removed
        // after shrinking, it costs n² times less.
        if !self.d.is_none() {
            image = undistort(&image, &shrunk(&self.camera, n), &self.d);
        }
        Ok(image)
    }
}

/// The image at `path` of a view taken by `camera` (the file's size) through lens distortion
/// `d`, to read as `pixels` says (`None`: not read).
fn image_job(path: &Path, camera: &Camera, d: &Distortion, pixels: Pixels) -> Option<ImageJob> {
    let Pixels::Shrunk(n, _) = pixels else { return None };
    Some(ImageJob { path: path.to_path_buf(), camera: camera.clone(), d: *d, n })
}

/// `items`' views, each with its job's image: decoded on every core, each worker holding one
/// image at its file's size at a time, each counted in `pixels`' tally. A failing job is the
/// error (the first in order).
fn with_images<T: Send>(items: Vec<(T, View, Option<ImageJob>)>, pixels: Pixels) -> Result<Vec<(T, View)>> {
    use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
    let jobs: Vec<(usize, &ImageJob)> =
        items.iter().enumerate().filter_map(|(i, (_, _, job))| job.as_ref().map(|j| (i, j))).collect();
    let tally = match pixels {
        Pixels::Shrunk(_, tally) => Some(tally),
        Pixels::Skipped => None,
    };
    if let Some(t) = tally.filter(|_| !jobs.is_empty()) {
        t.list(jobs.len());
    }
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, jobs.len().max(1));
    let next = AtomicUsize::new(0);
    // Jobs past the first failure need not run.
    let failed_at = AtomicUsize::new(usize::MAX);
    let decoded: Vec<(usize, Result<Image>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Relaxed);
                        if k >= jobs.len() || k > failed_at.load(Relaxed) {
                            return done;
                        }
                        let image = jobs[k].1.decode();
                        if image.is_err() {
                            failed_at.fetch_min(k, Relaxed);
                        } else if let Some(t) = tally {
                            t.one_done();
                        }
                        done.push((jobs[k].0, image));
                    }
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))).collect()
    });
    let mut images: Vec<Option<Result<Image>>> = (0..items.len()).map(|_| None).collect();
    for (i, image) in decoded {
        images[i] = Some(image);
    }
    items
        .into_iter()
        .zip(images)
        .map(|((tag, view, _), image)| Ok((tag, View { image: image.transpose()?, ..view })))
        .collect()
}

/// The formats whose files are at `root`, each with the file that shows it.
fn formats_at(root: &Path) -> Vec<(Format, String)> {
    let mut found = Vec::new();
    if root.join("intrinsics.txt").is_file() || root.join("pose").is_dir() {
        found.push((Format::Nsvf, "intrinsics.txt".to_string()));
    }
    if root.join("transforms.json").is_file() {
        // A copy of the COLMAP model beside it (`wgnerf prepare` writes one) is that model.
        if !(colmap::Layout::find(root).is_some() && copies_colmap(&root.join("transforms.json"))) {
            found.push((Format::Ngp, "transforms.json".into()));
        }
    } else if let Some(f) = blender::SPLIT_FILES.iter().find(|f| root.join(f).is_file()) {
        found.push((Format::Blender, f.to_string()));
    }
    if let Some(layout) = colmap::Layout::find(root) {
        found.push((Format::Colmap, layout.describe(root)));
    }
    found
}

/// Whether a transforms.json names the COLMAP model it was made from (`"colmap_model"`).
fn copies_colmap(file: &Path) -> bool {
    let Ok(f) = std::fs::File::open(file) else { return false };
    let mut head = Vec::new();
    // The key comes before the frames; a prefix is enough to find it.
    use std::io::Read;
    let _ = f.take(64 * 1024).read_to_end(&mut head);
    String::from_utf8_lossy(&head).contains("\"colmap_model\"")
}

fn detect(root: &Path) -> Result<Format> {
    let found = formats_at(root);
    let list = |found: &[(Format, String)]| {
        found.iter().map(|(f, why)| format!("{} ({why})", f.name())).collect::<Vec<_>>().join(", ")
    };
    match found.len() {
        1 => return Ok(found[0].0),
        0 => {}
        _ => {
            return Err(Error::dataset(
                root,
                format!("holds several datasets: {}; choose one by naming its format", list(&found)),
            ))
        }
    }
    // A folder of datasets (nerf_synthetic/ with lego/, chair/, ...): say which.
    let mut subs: Vec<String> = Vec::new();
    if let Ok(entries) = std::fs::read_dir(root) {
        for e in entries.flatten().take(1000) {
            let p = e.path();
            if p.is_dir() {
                let here = formats_at(&p);
                if !here.is_empty() {
                    subs.push(format!("{}/ {}", stem_or_name(&p), list(&here)));
                }
            }
        }
    }
    subs.sort();
    if !subs.is_empty() {
        return Err(Error::dataset(
            root,
            format!(
                "is not a dataset but holds {} of them: {}; give one of those folders",
                subs.len(),
                subs.join(", ")
            ),
        ));
    }
    Err(Error::dataset(
        root,
        "unknown layout: expected NSVF (intrinsics.txt, pose/, rgb/), Blender (transforms_train.json), \
         instant-ngp (transforms.json) or COLMAP (sparse/0/ or sparse/ beside images/, or distorted/sparse/0/ \
         beside input/)",
    ))
}

fn stem_or_name(p: &Path) -> String {
    p.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

fn read_text(path: &Path) -> Result<String> {
    read_regular_to_string(path, MAX_TEXT, "text file")
}

fn parse_floats(path: &Path, line: &str) -> Result<Vec<f64>> {
    line.split_whitespace()
        .map(|t| t.parse::<f64>().map_err(|_| Error::bad_file(path, format!("'{t}' is not a number"))))
        .collect()
}

/// The most pixels an image may have (RGBA8 in memory: 512 MiB).
pub const MAX_PIXELS: u64 = 1 << 27;
/// The largest width or height of a camera.
pub const MAX_SIDE: u64 = 65536;

/// A camera size from a file, checked: whole, positive, at most `MAX_SIDE` a side and
/// `MAX_PIXELS` in all (u64 arithmetic, before anything allocates).
fn check_size(path: &Path, w: f64, h: f64) -> Result<(u32, u32)> {
    let whole = |v: f64| v >= 1.0 && v.fract() == 0.0 && v <= MAX_SIDE as f64;
    if !(whole(w) && whole(h)) {
        return Err(Error::bad_file(
            path,
            format!("image size '{w} {h}' is not two positive integers up to {MAX_SIDE}"),
        ));
    }
    if (w as u64) * (h as u64) > MAX_PIXELS {
        return Err(Error::bad_file(path, format!("image size {w}x{h} is more than {MAX_PIXELS} pixels")));
    }
    Ok((w as u32, h as u32))
}

/// RGBA8 image of `path`, checked against the expected size; the header is read first, so
/// a huge or wrongly sized image is refused before its pixels are allocated.
pub fn read_image(path: &Path, expect: Option<(u32, u32)>) -> Result<Image> {
    let bytes = read_regular(path, MAX_IMAGE, "image")?;
    let reader = || {
        image::ImageReader::new(std::io::Cursor::new(bytes.as_slice()))
            .with_guessed_format()
            .map_err(|e| Error::io(path, e))
    };
    let unreadable = |e: image::ImageError| Error::bad_file(path, format!("not a readable image: {e}"));
    let (width, height) = reader()?.into_dimensions().map_err(unreadable)?;
    check_image_size(path, (width, height), expect)?;
    // The best codecs spend about a bit on a pixel of flat colour; far fewer bytes than
    // that for a large image is a header over missing data (or a decompression bomb).
    let pixels = width as u64 * height as u64;
    if pixels > 1 << 20 && pixels > bytes.len() as u64 * MAX_PIXELS_PER_BYTE {
        return Err(Error::bad_file(
            path,
            format!("declares {width}x{height} pixels in {} bytes: truncated or not an image", bytes.len()),
        ));
    }
    if jpeg_truncated(&bytes) {
        return Err(Error::bad_file(path, "JPEG is truncated (its image data ends without an end marker)"));
    }
    let mut decoder = reader()?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(width);
    limits.max_image_height = Some(height);
    // RGBA at 16 bits a channel, the widest the enabled decoders produce, and its RGBA8 copy.
    limits.max_alloc = Some(width as u64 * height as u64 * 12 + (1 << 20));
    decoder.limits(limits);
    let img = decoder.decode().map_err(unreadable)?.to_rgba8();
    Ok(Image { width, height, rgba: img.into_raw() })
}

/// The size in the header of the image at `path`, checked as `read_image` checks it; the
/// pixels are not read.
pub fn image_size(path: &Path, expect: Option<(u32, u32)>) -> Result<(u32, u32)> {
    let (file, _) = open_regular(path, MAX_IMAGE, "image")?;
    let size = image::ImageReader::new(std::io::BufReader::new(file))
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .into_dimensions()
        .map_err(|e| Error::bad_file(path, format!("not a readable image: {e}")))?;
    check_image_size(path, size, expect)?;
    Ok(size)
}

fn check_image_size(path: &Path, (width, height): (u32, u32), expect: Option<(u32, u32)>) -> Result<()> {
    if width == 0 || height == 0 || width as u64 * height as u64 > MAX_PIXELS {
        return Err(Error::bad_file(
            path,
            format!("image is {width}x{height}, not between 1 and {MAX_PIXELS} pixels"),
        ));
    }
    match expect {
        Some((w, h)) if (w, h) != (width, height) => {
            Err(Error::bad_file(path, format!("image is {width}x{height}, the camera is {w}x{h}")))
        }
        _ => Ok(()),
    }
}

/// How many pixels one byte of an encoded image may hold at most (see `read_image`).
const MAX_PIXELS_PER_BYTE: u64 = 4096;

/// Whether `bytes`, a JPEG (SOI first), lacks the end-of-image marker after its last scan: the
/// decoder would fill the missing rows with grey and say nothing. Inside a scan 0xFF is always
/// followed by 0x00 or a restart marker, so FF D9 there is the real end; an EXIF thumbnail's
/// own end marker lies before the main image's scans.
fn jpeg_truncated(bytes: &[u8]) -> bool {
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return false;
    }
    let last = |marker: u8| bytes.windows(2).rposition(|w| w == [0xFF, marker]);
    match (last(0xDA), last(0xD9)) {
        (Some(scan), Some(end)) => end < scan,
        (_, None) => true,
        (None, Some(_)) => false,
    }
}

pub(super) use crate::camera::MAX_COORD;

fn check_pose(path: &Path, m: &[f64]) -> Result<DMat4> {
    if m.len() != 16 {
        return Err(Error::bad_file(path, format!("a pose is a 4x4 matrix (16 numbers), found {}", m.len())));
    }
    if m.iter().any(|v| !v.is_finite()) {
        return Err(Error::bad_file(path, "pose holds NaN or infinity"));
    }
    if m.iter().any(|v| v.abs() > MAX_COORD) {
        return Err(Error::bad_file(path, format!("pose holds values beyond {MAX_COORD:e}")));
    }
    // Row-major in the file.
    let mat = DMat4::from_cols_array(&[
        m[0], m[4], m[8], m[12], m[1], m[5], m[9], m[13], m[2], m[6], m[10], m[14], m[3], m[7], m[11], m[15],
    ]);
    if mat.determinant().abs() < 1e-9 {
        return Err(Error::bad_file(path, "pose matrix is singular"));
    }
    rigid(path, mat)
}

/// `m` as a rigid camera-to-world transform: its last row `0 0 0 1`, its rotation part
/// orthonormal within `camera::ORTHONORMAL_TOLERANCE` (then made exactly so) and not a
/// reflection.
fn rigid(path: &Path, m: DMat4) -> Result<DMat4> {
    if (m.row(3) - DVec4::W).abs().max_element() > 1e-9 {
        let r = m.row(3);
        return Err(Error::bad_file(
            path,
            format!(
                "pose's last row is {} {} {} {}, not 0 0 0 1: a projective matrix, not a camera",
                r.x, r.y, r.z, r.w
            ),
        ));
    }
    let r = glam::DMat3::from_mat4(m);
    let off = crate::camera::orthonormal_error(r);
    if off > crate::camera::ORTHONORMAL_TOLERANCE {
        return Err(Error::bad_file(
            path,
            format!("pose's rotation part is not orthonormal (|RᵀR − I| = {off:.3e}): scaled or sheared"),
        ));
    }
    if r.determinant() < 0.0 {
        return Err(Error::bad_file(path, "pose's rotation part is a reflection (determinant −1)"));
    }
    // Gram-Schmidt: the nearest orthonormal frame to a nearly orthonormal one.
    let x = r.x_axis.normalize();
    let y = (r.y_axis - x * x.dot(r.y_axis)).normalize();
    let z = x.cross(y);
    Ok(DMat4::from_cols(x.extend(0.0), y.extend(0.0), z.extend(0.0), m.w_axis))
}

fn check_intrinsic(path: &Path, what: &str, v: f64) -> Result<f64> {
    if !v.is_finite() {
        return Err(Error::bad_file(path, format!("{what} is not finite")));
    }
    if what.starts_with("focal") && v <= 0.0 {
        return Err(Error::bad_file(path, format!("{what} must be positive, found {v}")));
    }
    Ok(v)
}

/// Refuses a camera whose rays would be non-finite, degenerate or nearly parallel
/// ([`Camera::check`]), naming `path` and `view`.
fn check_camera(path: &Path, view: &str, c: &Camera) -> Result<()> {
    c.check().map_err(|reason| Error::bad_file(path, format!("view '{view}': {reason}")))
}

/// Near and far z-depths that hold the box in front of every training camera.
fn bounds_from_box(file: &Path, views: &[View], lo: DVec3, hi: DVec3) -> Result<(f32, f32)> {
    let mut near = f64::INFINITY;
    let mut far: f64 = 0.0;
    for v in views {
        let w2c = v.camera.c2w.inverse();
        for i in 0..8 {
            let corner = DVec3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            );
            let z = (w2c * DVec4::new(corner.x, corner.y, corner.z, 1.0)).z;
            near = near.min(z);
            far = far.max(z);
        }
    }
    let margin = 0.02 * (far - near);
    let (near, far) = ((near - margin).max(0.01) as f32, (far + margin) as f32);
    if !(near.is_finite() && far.is_finite() && far > near) {
        return Err(Error::bad_file(
            file,
            format!("the scene box gives no usable near/far ({near}, {far}) from the training cameras"),
        ));
    }
    Ok((near, far))
}

/// A box from a file: finite, within `MAX_COORD`, lo < hi on every axis.
fn check_box(file: &Path, lo: DVec3, hi: DVec3) -> Result<Aabb> {
    let ok = lo.is_finite()
        && hi.is_finite()
        && lo.cmplt(hi).all()
        && lo.abs().max_element() <= MAX_COORD
        && hi.abs().max_element() <= MAX_COORD;
    if !ok {
        return Err(Error::bad_file(file, format!("scene box {lo} to {hi} is empty, non-finite or huge")));
    }
    Ok(Aabb { lo: lo.to_array(), hi: hi.to_array() })
}

/// The longest image name a dataset file may give (Linux's PATH_MAX): errors quote names, so
/// this also bounds what they echo.
const MAX_NAME: usize = 4096;

/// An image name from a dataset file, refused when empty, longer than `MAX_NAME` bytes or
/// holding control characters (a newline would break one-line errors and the file names of
/// rendered views).
fn check_name(listed_in: &Path, name: &str) -> Result<()> {
    name_problem(name).map_or(Ok(()), |problem| Err(Error::bad_file(listed_in, problem)))
}

/// What is wrong with a view's name, if anything: longer than any path, empty, or holding
/// control characters.
fn name_problem(name: &str) -> Option<String> {
    if name.len() > MAX_NAME {
        let start: String = name.chars().take(40).collect();
        return Some(format!(
            "image name '{}...' is {} bytes, longer than any path ({MAX_NAME})",
            start.escape_debug(),
            name.len()
        ));
    }
    (name.is_empty() || name.chars().any(char::is_control))
        .then(|| format!("image name '{}' is empty or holds control characters", name.escape_debug()))
}

/// View names seen so far and where from: two views of one name are an error naming both.
#[derive(Default)]
struct Names(HashMap<String, String>);

impl Names {
    fn add(&mut self, listed_in: &Path, name: &str, source: &str) -> Result<()> {
        if let Some(first) = self.0.insert(name.to_string(), source.to_string()) {
            return Err(Error::bad_file(
                listed_in,
                format!("'{first}' and '{source}' are two views of the same name '{name}'"),
            ));
        }
        Ok(())
    }
}

/// Paths named by dataset files that resolve outside the dataset folder: read, but reported
/// in `Dataset::warnings`.
struct Outside {
    root: PathBuf,
    found: Vec<String>,
}

impl Outside {
    fn new(root: &Path) -> Self {
        Outside { root: std::fs::canonicalize(root).unwrap_or_else(|_| root.to_path_buf()), found: vec![] }
    }

    fn check(&mut self, path: &Path) {
        if let Ok(p) = std::fs::canonicalize(path) {
            if !p.starts_with(&self.root) {
                self.found.push(path.display().to_string());
            }
        }
    }

    fn report(self, ds: &mut Dataset) {
        if !self.found.is_empty() {
            let shown = self.found.iter().take(5).cloned().collect::<Vec<_>>().join(", ");
            let more = self.found.len().saturating_sub(5);
            ds.warnings.push(format!(
                "{} file(s) outside the dataset folder were read: {shown}{}",
                self.found.len(),
                if more > 0 { format!(" and {more} more") } else { String::new() }
            ));
        }
    }
}

/// One size for every view (the trainer keeps the images in one texture array): views of
/// another size than the most common one (ties: the larger) are resized to it, their
/// intrinsics scaled with them, and a warning says how many.
fn one_size(ds: &mut Dataset) -> Result<()> {
    let mut counts: HashMap<(u32, u32), usize> = HashMap::new();
    for v in ds.train.iter().chain(&ds.val).chain(&ds.test) {
        *counts.entry((v.camera.width, v.camera.height)).or_default() += 1;
    }
    let Some((&(w, h), _)) = counts.iter().max_by_key(|(&(w, h), &n)| (n, w as u64 * h as u64, w)) else {
        return Ok(());
    };
    let mut resized = 0;
    for v in ds.train.iter_mut().chain(&mut ds.val).chain(&mut ds.test) {
        if (v.camera.width, v.camera.height) == (w, h) {
            continue;
        }
        resized += 1;
        v.camera = v.camera.resized(w, h);
        if let Some(img) = &mut v.image {
            *img = img.resized(w, h)?;
        }
    }
    if resized > 0 {
        ds.warnings
            .push(format!("{resized} view(s) of other sizes were resized to the most common size {w}x{h}"));
    }
    Ok(())
}

/// An image file for `file_path` as written in a dataset file: as named, or with the first
/// image extension that exists when it names none (Blender's `./train/r_0`).
fn image_path(root: &Path, file_path: &str) -> PathBuf {
    let p = root.join(file_path);
    if p.extension().is_some() && p.exists() {
        return p;
    }
    IMAGE_EXTENSIONS
        .iter()
        .map(|e| {
            let mut q = p.clone().into_os_string();
            q.push(".");
            q.push(e);
            PathBuf::from(q)
        })
        .find(|q| q.exists())
        .unwrap_or_else(|| if p.extension().is_some() { p.clone() } else { p.with_extension("png") })
}

fn list_dir(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    rd.map(|e| e.map(|e| e.path()).map_err(|e| Error::io(dir, e))).collect()
}

fn has_ext(p: &Path, ext: &str) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case(ext))
}

/// The image files the enabled decoders read (matched without case; where a dataset file
/// names an image without one, they are tried as written, `JPG` too).
pub const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "webp", "bmp", "JPG"];

/// Whether `p` names an image file the loaders read, by its extension.
pub fn is_image(p: &Path) -> bool {
    IMAGE_EXTENSIONS.iter().any(|e| has_ext(p, e))
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}
