//! Datasets: the NSVF and Blender (NeRF-synthetic) layouts, detected automatically, checked
//! thoroughly (every problem is an error naming the file), and the built-in procedural scene.

use std::path::{Path, PathBuf};

use glam::{DMat4, DVec3, DVec4};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Nsvf,
    Blender,
}

impl std::str::FromStr for Format {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        by_name(
            s,
            &[("nsvf", Format::Nsvf), ("blender", Format::Blender)],
            "dataset format",
            "nsvf or blender",
        )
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
pub enum Split {
    Train,
    Val,
    Test,
}

impl std::str::FromStr for Split {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let splits = [("train", Split::Train), ("val", Split::Val), ("test", Split::Test)];
        by_name(s, &splits, "split", "train, val or test")
    }
}

/// An RGBA8 image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

impl Image {
    /// Linear RGB over a white background (what training fits), as f64 for metrics.
    pub fn on_white(&self) -> Vec<[f64; 3]> {
        self.rgba.chunks(4).map(|p| crate::cpu::rays::white_background([p[0], p[1], p[2], p[3]])).collect()
    }
}

#[derive(Clone, Debug)]
pub struct View {
    /// The image or pose file stem (`1_val_0007`, `r_7`).
    pub name: String,
    pub camera: Camera,
    pub image: Option<Image>,
}

/// An axis-aligned box in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

#[derive(Clone, Debug)]
pub struct Dataset {
    /// Where it was read from (`builtin` for the procedural scene).
    pub source: String,
    pub train: Vec<View>,
    pub val: Vec<View>,
    pub test: Vec<View>,
    /// Default sampling bounds and where they came from.
    pub near: f32,
    pub far: f32,
    pub bounds_from: String,
    /// The box that holds the scene (`bbox.txt`, ...), for estimators that need one; None
    /// when the data does not say (the estimator then derives one from the cameras).
    pub scene_box: Option<Aabb>,
}

impl Dataset {
    /// No views yet, and the synthetic scenes' conventional bounds 2 to 6 (`why` says so).
    fn empty(root: &Path, why: &str) -> Self {
        Dataset {
            source: root.display().to_string(),
            train: vec![],
            val: vec![],
            test: vec![],
            near: 2.0,
            far: 6.0,
            bounds_from: why.into(),
            scene_box: None,
        }
    }

    pub fn split(&self, split: Split) -> &[View] {
        match split {
            Split::Train => &self.train,
            Split::Val => &self.val,
            Split::Test => &self.test,
        }
    }

    /// Training cameras and images, as `Trainer::new` takes them.
    pub fn training_views(&self) -> (Vec<Camera>, Vec<&[u8]>) {
        let cams = self.train.iter().map(|v| v.camera.clone()).collect();
        let imgs =
            self.train.iter().map(|v| v.image.as_ref().map(|i| i.rgba.as_slice()).unwrap_or(&[])).collect();
        (cams, imgs)
    }
}

/// Loads the dataset at `root`, in `format` or the layout found there.
pub fn load(root: &Path, format: Option<Format>) -> Result<Dataset> {
    if !root.exists() {
        return Err(Error::dataset(root, "no such file or folder"));
    }
    if !root.is_dir() {
        return Err(Error::dataset(root, "is not a folder"));
    }
    let format = match format {
        Some(f) => f,
        None => detect(root)?,
    };
    let ds = match format {
        Format::Nsvf => load_nsvf(root)?,
        Format::Blender => load_blender(root)?,
    };
    if ds.train.is_empty() {
        return Err(Error::dataset(root, "the training split is empty"));
    }
    Ok(ds)
}

fn detect(root: &Path) -> Result<Format> {
    if root.join("intrinsics.txt").is_file() || root.join("pose").is_dir() {
        Ok(Format::Nsvf)
    } else if root.join("transforms_train.json").is_file() {
        Ok(Format::Blender)
    } else {
        Err(Error::dataset(
            root,
            "unknown layout: expected NSVF (intrinsics.txt, pose/, rgb/) or Blender (transforms_train.json)",
        ))
    }
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

fn parse_floats(path: &Path, line: &str) -> Result<Vec<f64>> {
    line.split_whitespace()
        .map(|t| t.parse::<f64>().map_err(|_| Error::bad_file(path, format!("'{t}' is not a number"))))
        .collect()
}

/// RGBA8 image of `path`, checked against the expected size.
pub fn read_image(path: &Path, expect: Option<(u32, u32)>) -> Result<Image> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let img = image::load_from_memory(&bytes)
        .map_err(|e| Error::bad_file(path, format!("not a readable image: {e}")))?
        .to_rgba8();
    let (width, height) = img.dimensions();
    if let Some((w, h)) = expect {
        if (w, h) != (width, height) {
            return Err(Error::bad_file(path, format!("image is {width}x{height}, the camera is {w}x{h}")));
        }
    }
    Ok(Image { width, height, rgba: img.into_raw() })
}

fn check_pose(path: &Path, m: &[f64]) -> Result<DMat4> {
    if m.len() != 16 {
        return Err(Error::bad_file(path, format!("a pose is a 4x4 matrix (16 numbers), found {}", m.len())));
    }
    if m.iter().any(|v| !v.is_finite()) {
        return Err(Error::bad_file(path, "pose holds NaN or infinity"));
    }
    // Row-major in the file.
    let mat = DMat4::from_cols_array(&[
        m[0], m[4], m[8], m[12], m[1], m[5], m[9], m[13], m[2], m[6], m[10], m[14], m[3], m[7], m[11], m[15],
    ]);
    if mat.determinant().abs() < 1e-9 {
        return Err(Error::bad_file(path, "pose matrix is singular"));
    }
    Ok(mat)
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

fn load_nsvf(root: &Path) -> Result<Dataset> {
    let ipath = root.join("intrinsics.txt");
    let text = read_text(&ipath)?;
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    if lines.len() < 2 {
        return Err(Error::bad_file(&ipath, "expected a first line 'f cx cy 0.' and a last line 'W H'"));
    }
    let first = parse_floats(&ipath, lines[0])?;
    let last = parse_floats(&ipath, lines[lines.len() - 1])?;
    if first.len() < 3 || last.len() != 2 {
        return Err(Error::bad_file(&ipath, "expected a first line 'f cx cy 0.' and a last line 'W H'"));
    }
    let focal = check_intrinsic(&ipath, "focal length", first[0])?;
    let cx = check_intrinsic(&ipath, "cx", first[1])?;
    let cy = check_intrinsic(&ipath, "cy", first[2])?;
    let (w, h) = (last[0], last[1]);
    if !(w >= 1.0 && h >= 1.0 && w.fract() == 0.0 && h.fract() == 0.0 && w <= 65536.0 && h <= 65536.0) {
        return Err(Error::bad_file(&ipath, format!("image size '{w} {h}' is not two positive integers")));
    }
    let (width, height) = (w as u32, h as u32);

    let pose_dir = root.join("pose");
    let rgb_dir = root.join("rgb");
    let mut poses: Vec<PathBuf> = list_dir(&pose_dir)?.into_iter().filter(|p| has_ext(p, "txt")).collect();
    poses.sort();
    if poses.is_empty() {
        return Err(Error::dataset(&pose_dir, "no pose files (*.txt)"));
    }
    let images: Vec<PathBuf> = if rgb_dir.is_dir() { list_dir(&rgb_dir)? } else { Vec::new() };
    for img in &images {
        let stem = stem(img);
        if !pose_dir.join(format!("{stem}.txt")).exists() && is_image(img) {
            return Err(Error::bad_file(img, format!("has no pose file pose/{stem}.txt")));
        }
    }
    let mut ds = Dataset::empty(root, "NSVF convention (2, 6): no bbox.txt");
    for pose_path in poses {
        let name = stem(&pose_path);
        let split = match name.split('_').next() {
            Some("0") => Split::Train,
            Some("1") => Split::Val,
            Some("2") => Split::Test,
            _ => continue, // other prefixes (e.g. extra paths) are not part of a split
        };
        let text = read_text(&pose_path)?;
        let nums: Vec<f64> =
            text.lines().map(|l| parse_floats(&pose_path, l)).collect::<Result<Vec<_>>>()?.concat();
        let c2w = check_pose(&pose_path, &nums)?;
        let camera = Camera { c2w, fx: focal, fy: focal, cx, cy, width, height };
        let img_path = images.iter().find(|p| stem(p) == name && is_image(p)).cloned();
        let image = match (&img_path, split) {
            (Some(p), _) => Some(read_image(p, Some((width, height)))?),
            (None, Split::Test) => None,
            (None, _) => {
                return Err(Error::bad_file(
                    rgb_dir.join(format!("{name}.png")),
                    "missing image for a training or validation pose",
                ))
            }
        };
        let view = View { name, camera, image };
        match split {
            Split::Train => ds.train.push(view),
            Split::Val => ds.val.push(view),
            Split::Test => ds.test.push(view),
        }
    }
    let bbox = root.join("bbox.txt");
    if bbox.is_file() {
        let v = parse_floats(&bbox, &read_text(&bbox)?)?;
        if v.len() < 6 || v[..6].iter().any(|x| !x.is_finite()) {
            return Err(Error::bad_file(&bbox, "expected 'x0 y0 z0 x1 y1 z1 [voxel size]'"));
        }
        let (lo, hi) = (DVec3::new(v[0], v[1], v[2]), DVec3::new(v[3], v[4], v[5]));
        let (near, far) = bounds_from_box(&ds.train, lo, hi);
        ds.near = near;
        ds.far = far;
        ds.scene_box = Some(Aabb { lo: lo.to_array(), hi: hi.to_array() });
        ds.bounds_from = format!("bbox.txt seen from the training cameras ({near:.3}, {far:.3})");
    }
    Ok(ds)
}

/// Near and far z-depths that hold the box in front of every training camera.
fn bounds_from_box(views: &[View], lo: DVec3, hi: DVec3) -> (f32, f32) {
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
    ((near - margin).max(0.01) as f32, (far + margin) as f32)
}

#[derive(Deserialize)]
struct Transforms {
    camera_angle_x: Option<f64>,
    fl_x: Option<f64>,
    fl_y: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    frames: Vec<Frame>,
}

#[derive(Deserialize)]
struct Frame {
    file_path: String,
    transform_matrix: Vec<Vec<f64>>,
}

fn load_blender(root: &Path) -> Result<Dataset> {
    let mut ds = Dataset::empty(root, "Blender convention (2, 6)");
    let mut size: Option<(u32, u32)> = None;
    for split in [Split::Train, Split::Val, Split::Test] {
        let name = match split {
            Split::Train => "transforms_train.json",
            Split::Val => "transforms_val.json",
            Split::Test => "transforms_test.json",
        };
        let path = root.join(name);
        if !path.is_file() {
            if split == Split::Train {
                return Err(Error::bad_file(&path, "missing (the Blender layout needs it)"));
            }
            continue;
        }
        let t: Transforms = serde_json::from_str(&read_text(&path)?)
            .map_err(|e| Error::bad_file(&path, format!("malformed transforms file: {e}")))?;
        for frame in &t.frames {
            let rows = &frame.transform_matrix;
            let flat: Vec<f64> = rows.iter().flatten().copied().collect();
            if rows.len() != 4 || rows.iter().any(|r| r.len() != 4) {
                return Err(Error::bad_file(
                    &path,
                    format!("frame '{}': transform_matrix is not 4x4", frame.file_path),
                ));
            }
            let gl = check_pose(&path, &flat).map_err(|_| {
                Error::bad_file(
                    &path,
                    format!(
                        "frame '{}': transform_matrix holds NaN, infinity or is singular",
                        frame.file_path
                    ),
                )
            })?;
            // OpenGL camera axes (y up, z back) to OpenCV (y down, z forward).
            let c2w = gl * DMat4::from_diagonal(glam::DVec4::new(1.0, -1.0, -1.0, 1.0));
            let mut img_path = root.join(&frame.file_path);
            if img_path.extension().is_none() {
                img_path.set_extension("png");
            }
            let image = if img_path.is_file() {
                let img = read_image(&img_path, size)?;
                size.get_or_insert((img.width, img.height));
                Some(img)
            } else if split == Split::Test {
                None
            } else {
                return Err(Error::bad_file(&img_path, "missing image for a training or validation frame"));
            };
            let (w, h) = size.ok_or_else(|| Error::bad_file(&img_path, "no image gives the camera size"))?;
            let focal_x = match (t.fl_x, t.camera_angle_x) {
                (Some(f), _) => f,
                (None, Some(a)) if a.is_finite() && a > 0.0 && a < std::f64::consts::PI => {
                    0.5 * w as f64 / (0.5 * a).tan()
                }
                (None, Some(a)) => {
                    return Err(Error::bad_file(
                        &path,
                        format!("camera_angle_x {a} is not an angle in (0, pi)"),
                    ))
                }
                (None, None) => return Err(Error::bad_file(&path, "missing camera_angle_x")),
            };
            let fx = check_intrinsic(&path, "focal length", focal_x)?;
            let fy = check_intrinsic(&path, "focal length fl_y", t.fl_y.unwrap_or(fx))?;
            let camera = Camera {
                c2w,
                fx,
                fy,
                cx: t.cx.unwrap_or(w as f64 / 2.0),
                cy: t.cy.unwrap_or(h as f64 / 2.0),
                width: w,
                height: h,
            };
            let view = View { name: stem(&img_path), camera, image };
            match split {
                Split::Train => ds.train.push(view),
                Split::Val => ds.val.push(view),
                Split::Test => ds.test.push(view),
            }
        }
    }
    Ok(ds)
}

fn list_dir(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    rd.map(|e| e.map(|e| e.path()).map_err(|e| Error::io(dir, e))).collect()
}

fn has_ext(p: &Path, ext: &str) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case(ext))
}

fn is_image(p: &Path) -> bool {
    ["png", "jpg", "jpeg"].iter().any(|e| has_ext(p, e))
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}
