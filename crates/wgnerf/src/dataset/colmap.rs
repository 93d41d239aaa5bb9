//! COLMAP sparse models, text (`cameras.txt`, `images.txt`, `points3D.txt`) or binary
//! (`.bin`), beside their images: `sparse/0/` or `sparse/` with `images/`, or 3DGS's
//! `distorted/sparse/0/` with `input/`.
//!
//! COLMAP stores world-to-camera rotations (quaternion `qw qx qy qz`) and translations in
//! OpenCV camera axes; the camera-to-world pose is `[Rᵀ | -Rᵀt]`. The world is then centred
//! on the mean camera position and scaled so the cameras fit in [-1, 1]³ (nerfstudio's
//! `poses` centring and automatic scale; no rotation). The scene box is the 1st to 99th
//! percentile of the sparse points per axis, padded by 10% of its extent; without points it
//! is [-1, 1]³. Each camera's distortion is removed from its images at load.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{DMat3, DMat4, DQuat, DVec3};

use super::undistort::Distortion;
use super::{
    check_box, check_camera, check_name, check_size, image_job, read_text, stem, with_images, Dataset,
    LoadOptions, Names, Outside, Pixels, View, MAX_COORD,
};
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::io::{read_regular, MAX_BINARY};

/// Where a COLMAP model and its images are.
pub(super) struct Layout {
    sparse: PathBuf,
    images: PathBuf,
    binary: bool,
}

impl Layout {
    /// The first layout found at `root`: the undistorted ones before 3DGS's distorted input.
    pub(super) fn find(root: &Path) -> Option<Layout> {
        [("sparse/0", "images"), ("sparse", "images"), ("distorted/sparse/0", "input")].into_iter().find_map(
            |(sparse, images)| {
                let (sparse, images) = (root.join(sparse), root.join(images));
                let binary = sparse.join("cameras.bin").exists();
                (images.is_dir() && (binary || sparse.join("cameras.txt").exists())).then_some(Layout {
                    sparse,
                    images,
                    binary,
                })
            },
        )
    }

    pub(super) fn describe(&self, root: &Path) -> String {
        let rel = |p: &Path| p.strip_prefix(root).unwrap_or(p).display().to_string();
        format!("{}/ + {}/", rel(&self.sparse), rel(&self.images))
    }

    fn file(&self, name: &str) -> PathBuf {
        self.sparse.join(format!("{name}.{}", if self.binary { "bin" } else { "txt" }))
    }
}

/// COLMAP's camera models, by model id.
const MODEL_NAMES: [&str; 12] = [
    "SIMPLE_PINHOLE",
    "PINHOLE",
    "SIMPLE_RADIAL",
    "RADIAL",
    "OPENCV",
    "OPENCV_FISHEYE",
    "FULL_OPENCV",
    "FOV",
    "SIMPLE_RADIAL_FISHEYE",
    "RADIAL_FISHEYE",
    "THIN_PRISM_FISHEYE",
    "RAD_TAN_THIN_PRISM_FISHEYE",
];
/// Parameter counts of the supported models (the first five ids).
const SUPPORTED_PARAMS: [usize; 5] = [3, 4, 4, 5, 8];

struct Cam {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    d: Distortion,
}

/// Camera `id` of model `model` (an index into `MODEL_NAMES`) from its parameters.
fn camera(file: &Path, id: u32, model: usize, size: (u64, u64), p: &[f64]) -> Result<Cam> {
    let name = MODEL_NAMES.get(model).copied().unwrap_or("unknown");
    let Some(&n) = SUPPORTED_PARAMS.get(model) else {
        return Err(Error::bad_file(
            file,
            format!(
                "camera {id}: model {name} (id {model}) is not supported (only {})",
                MODEL_NAMES[..SUPPORTED_PARAMS.len()].join(", ")
            ),
        ));
    };
    if p.len() != n {
        return Err(Error::bad_file(
            file,
            format!("camera {id}: {name} has {n} parameters, found {}", p.len()),
        ));
    }
    if p.iter().any(|v| !v.is_finite()) {
        return Err(Error::bad_file(file, format!("camera {id}: parameters hold NaN or infinity")));
    }
    let (width, height) = check_size(file, size.0 as f64, size.1 as f64)?;
    let none = Distortion::default();
    let (fx, fy, cx, cy, d) = match model {
        0 => (p[0], p[0], p[1], p[2], none),
        1 => (p[0], p[1], p[2], p[3], none),
        2 => (p[0], p[0], p[1], p[2], Distortion { k1: p[3], ..none }),
        3 => (p[0], p[0], p[1], p[2], Distortion { k1: p[3], k2: p[4], ..none }),
        _ => (p[0], p[1], p[2], p[3], Distortion { k1: p[4], k2: p[5], p1: p[6], p2: p[7], ..none }),
    };
    Ok(Cam { width, height, fx, fy, cx, cy, d })
}

/// A registered image: world-to-camera rotation and translation, its camera and file.
struct Img {
    id: u32,
    q: [f64; 4],
    t: [f64; 3],
    camera: u32,
    name: String,
}

struct Model {
    cameras: HashMap<u32, Cam>,
    images: Vec<Img>,
    points: Vec<DVec3>,
}

fn add_camera(cameras: &mut HashMap<u32, Cam>, file: &Path, id: u32, cam: Cam) -> Result<()> {
    if cameras.insert(id, cam).is_some() {
        return Err(Error::bad_file(file, format!("camera {id} is defined twice")));
    }
    Ok(())
}

fn parse<T: std::str::FromStr>(file: &Path, line: usize, tok: Option<&str>, what: &str) -> Result<T> {
    let tok = tok.ok_or_else(|| Error::bad_file(file, format!("line {line}: missing {what}")))?;
    tok.parse().map_err(|_| Error::bad_file(file, format!("line {line}: {what} '{tok}' is not valid")))
}

/// Numbered lines that are neither comments nor blank.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

fn read_text_model(layout: &Layout) -> Result<Model> {
    let file = layout.file("cameras");
    let mut cameras = HashMap::new();
    for (n, line) in data_lines(&read_text(&file)?) {
        let mut tok = line.split_whitespace();
        let id: u32 = parse(&file, n, tok.next(), "camera id")?;
        let model_name: String = parse(&file, n, tok.next(), "model")?;
        let model = MODEL_NAMES.iter().position(|m| *m == model_name).unwrap_or(MODEL_NAMES.len());
        let w: u64 = parse(&file, n, tok.next(), "width")?;
        let h: u64 = parse(&file, n, tok.next(), "height")?;
        let params = tok.map(|t| parse(&file, n, Some(t), "parameter")).collect::<Result<Vec<f64>>>()?;
        if model == MODEL_NAMES.len() {
            return Err(Error::bad_file(&file, format!("line {n}: unknown camera model '{model_name}'")));
        }
        add_camera(&mut cameras, &file, id, camera(&file, id, model, (w, h), &params)?)?;
    }

    let file = layout.file("images");
    let text = read_text(&file)?;
    let mut images = Vec::new();
    // Each image takes two lines, the second its 2D points (possibly blank, never parsed).
    let mut points_line_next = false;
    for (i, raw) in text.lines().enumerate() {
        let (n, line) = (i + 1, raw.trim());
        if line.starts_with('#') {
            continue;
        }
        if points_line_next {
            points_line_next = false;
            // A missing POINTS2D line would make the next image's line its points, dropping
            // that image: a points line is whole (x, y, point id) triples of numbers.
            let tok: Vec<&str> = line.split_whitespace().collect();
            let numbers = tok.iter().all(|t| t.parse::<f64>().is_ok());
            if !(numbers && tok.len().is_multiple_of(3)) {
                return Err(Error::bad_file(
                    &file,
                    format!(
                        "line {n}: not the POINTS2D line (X Y POINT3D_ID ...) of the image above: each image \
                         takes two lines, the second may be blank"
                    ),
                ));
            }
            continue;
        }
        if line.is_empty() {
            continue;
        }
        let tok: Vec<&str> = line.split_whitespace().collect();
        if tok.len() < 10 {
            return Err(Error::bad_file(
                &file,
                format!("line {n}: expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME'"),
            ));
        }
        let mut num = [0.0; 7];
        for (k, v) in num.iter_mut().enumerate() {
            *v = parse(&file, n, Some(tok[1 + k]), "pose value")?;
        }
        images.push(Img {
            id: parse(&file, n, Some(tok[0]), "image id")?,
            q: [num[0], num[1], num[2], num[3]],
            t: [num[4], num[5], num[6]],
            camera: parse(&file, n, Some(tok[8]), "camera id")?,
            name: tok[9..].join(" "),
        });
        points_line_next = true;
    }

    let file = layout.file("points3D");
    let mut points = Vec::new();
    for (n, line) in data_lines(&read_text(&file)?) {
        let mut tok = line.split_whitespace().skip(1);
        let mut p = [0.0; 3];
        for v in &mut p {
            *v = parse(&file, n, tok.next(), "point coordinate")?;
        }
        points.push(DVec3::from(p));
    }
    Ok(Model { cameras, images, points })
}

/// A little-endian reader that never reads past the end, and checks counts against the
/// bytes left before anything is allocated for them.
struct Bin<'a> {
    file: &'a Path,
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Bin<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.bytes.len() - self.pos < n {
            return Err(Error::bad_file(self.file, format!("truncated at byte {}", self.pos)));
        }
        self.pos += n;
        Ok(&self.bytes[self.pos - n..self.pos])
    }

    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }

    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }

    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }

    fn f64s<const N: usize>(&mut self) -> Result<[f64; N]> {
        let mut v = [0.0; N];
        for x in &mut v {
            *x = self.f64()?;
        }
        Ok(v)
    }

    /// A count of records at least `min_bytes` each, checked against what is left.
    fn count(&mut self, min_bytes: u64, what: &str) -> Result<usize> {
        let n = self.u64()?;
        let left = (self.bytes.len() - self.pos) as u64;
        if n.checked_mul(min_bytes).is_none_or(|b| b > left) {
            return Err(Error::bad_file(
                self.file,
                format!("{n} {what} at byte {} is more than the {left} bytes left hold", self.pos - 8),
            ));
        }
        Ok(n as usize)
    }

    fn skip(&mut self, n: usize, each: usize) -> Result<()> {
        self.take(n * each).map(|_| ())
    }
}

fn read_binary_model(layout: &Layout) -> Result<Model> {
    let file = layout.file("cameras");
    let bytes = read_regular(&file, MAX_BINARY, "COLMAP model")?;
    let mut r = Bin { file: &file, bytes: &bytes, pos: 0 };
    let mut cameras = HashMap::new();
    for _ in 0..r.count(24, "cameras")? {
        let id = r.u32()?;
        let model = r.u32()? as usize;
        let (w, h) = (r.u64()?, r.u64()?);
        let n = SUPPORTED_PARAMS.get(model).copied().unwrap_or(0);
        // Unsupported models are refused here, before their parameters (of unknown count).
        let params = if n > 0 { (0..n).map(|_| r.f64()).collect::<Result<Vec<_>>>()? } else { vec![] };
        add_camera(&mut cameras, &file, id, camera(&file, id, model, (w, h), &params)?)?;
    }

    let file = layout.file("images");
    let bytes = read_regular(&file, MAX_BINARY, "COLMAP model")?;
    let mut r = Bin { file: &file, bytes: &bytes, pos: 0 };
    let n_images = r.count(64 + 8 + 1, "images")?;
    let mut images = Vec::with_capacity(n_images);
    for _ in 0..n_images {
        let id = r.u32()?;
        let q = r.f64s::<4>()?;
        let t = r.f64s::<3>()?;
        let camera = r.u32()?;
        let rest = &r.bytes[r.pos..];
        let len = rest.iter().position(|&b| b == 0).ok_or_else(|| {
            Error::bad_file(&file, format!("image name at byte {} has no terminating zero", r.pos))
        })?;
        let at = r.pos;
        // Refused rather than rewritten: a lossy name would name another file.
        let name = String::from_utf8(r.take(len + 1)?.split_last().expect("len + 1 bytes").1.to_vec())
            .map_err(|_| Error::bad_file(&file, format!("image name at byte {at} is not UTF-8")))?;
        let n_points = r.count(24, "2D points")?;
        r.skip(n_points, 24)?;
        images.push(Img { id, q, t, camera, name });
    }

    let file = layout.file("points3D");
    let bytes = read_regular(&file, MAX_BINARY, "COLMAP model")?;
    let mut r = Bin { file: &file, bytes: &bytes, pos: 0 };
    let n_points = r.count(8 + 24 + 3 + 8 + 8, "points")?;
    let mut points = Vec::with_capacity(n_points);
    for _ in 0..n_points {
        r.u64()?;
        points.push(DVec3::from(r.f64s::<3>()?));
        r.take(3 + 8)?;
        let track = r.count(8, "track elements")?;
        r.skip(track, 8)?;
    }
    Ok(Model { cameras, images, points })
}

/// The 1st and 99th percentiles of `v` (not empty).
fn percentiles(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.01), at(0.99))
}

pub(super) fn load(root: &Path, opts: &LoadOptions, pixels: Pixels) -> Result<Dataset> {
    let layout = Layout::find(root).ok_or_else(|| {
        Error::dataset(
            root,
            "no COLMAP model: expected sparse/0/ or sparse/ (cameras, images, points3D as .bin or .txt) beside \
             images/, or distorted/sparse/0/ beside input/",
        )
    })?;
    let model = if layout.binary { read_binary_model(&layout)? } else { read_text_model(&layout)? };
    let images_file = layout.file("images");
    let cameras_file = layout.file("cameras");

    let mut poses = Vec::with_capacity(model.images.len());
    let mut ids = std::collections::HashSet::new();
    for img in &model.images {
        check_name(&images_file, &img.name)?;
        if !ids.insert(img.id) {
            return Err(Error::bad_file(&images_file, format!("image id {} is listed twice", img.id)));
        }
        let bad = |why: &str| Error::bad_file(&images_file, format!("image '{}': {why}", img.name));
        if img.q.iter().chain(&img.t).any(|v| !v.is_finite()) {
            return Err(bad("pose holds NaN or infinity"));
        }
        if img.t.iter().any(|v| v.abs() > MAX_COORD) {
            return Err(bad("translation is beyond reach"));
        }
        let q = DQuat::from_xyzw(img.q[1], img.q[2], img.q[3], img.q[0]);
        if !(1e-6..1e6).contains(&q.length()) {
            return Err(bad("rotation quaternion is not a rotation (length near 0 or huge)"));
        }
        let rot = DMat3::from_quat(q.normalize()).transpose();
        poses.push((rot, -(rot * DVec3::from(img.t))));
    }
    if poses.is_empty() {
        return Err(Error::bad_file(&images_file, "holds no registered images"));
    }
    let mean = poses.iter().map(|p| p.1).sum::<DVec3>() / poses.len() as f64;
    let spread = poses.iter().map(|p| (p.1 - mean).abs().max_element()).fold(0.0, f64::max);
    let scale = if spread > 1e-9 { 1.0 / spread } else { 1.0 };

    let mut ds = Dataset::empty(root, "");
    ds.unbounded = true;
    let mut names = Names::default();
    let mut outside = Outside::new(root);
    let mut views = Vec::with_capacity(poses.len());
    for (img, (rot, centre)) in model.images.iter().zip(poses) {
        let cam = model.cameras.get(&img.camera).ok_or_else(|| {
            Error::bad_file(
                &images_file,
                format!("image '{}' names camera {}, which is not defined", img.name, img.camera),
            )
        })?;
        let path = layout.images.join(&img.name);
        let name = stem(&path);
        names.add(&images_file, &name, &img.name)?;
        outside.check(&path);
        let c2w = DMat4::from_cols(
            rot.x_axis.extend(0.0),
            rot.y_axis.extend(0.0),
            rot.z_axis.extend(0.0),
            ((centre - mean) * scale).extend(1.0),
        );
        let camera = Camera {
            c2w,
            fx: cam.fx,
            fy: cam.fy,
            cx: cam.cx,
            cy: cam.cy,
            width: cam.width,
            height: cam.height,
        };
        check_camera(&cameras_file, &name, &camera)?;
        if !path.exists() {
            return Err(Error::bad_file(
                &path,
                format!("missing image (listed in {})", images_file.display()),
            ));
        }
        if !cam.d.is_none() {
            cam.d.check(&cameras_file, &name, &camera)?;
        }
        let job = image_job(&path, &camera, &cam.d, pixels);
        views.push(((), View { name, camera, image: None }, job));
    }
    ds.hold_out(with_images(views, pixels)?.into_iter().map(|(_, v)| v).collect(), opts);
    outside.report(&mut ds);

    let points_file = layout.file("points3D");
    if model.points.iter().any(|p| !p.is_finite()) {
        return Err(Error::bad_file(&points_file, "a point holds NaN or infinity"));
    }
    let what = if model.points.is_empty() {
        ds.scene_box = Some(check_box(&points_file, DVec3::splat(-1.0), DVec3::splat(1.0))?);
        "no sparse points: the cameras' box"
    } else {
        let pts: Vec<DVec3> = model.points.iter().map(|p| (*p - mean) * scale).collect();
        let mut lo = DVec3::ZERO;
        let mut hi = DVec3::ZERO;
        for axis in 0..3 {
            let mut v: Vec<f64> = pts.iter().map(|p| p[axis]).collect();
            (lo[axis], hi[axis]) = percentiles(&mut v);
        }
        let pad = (0.1 * (hi - lo)).max(DVec3::splat(0.01 * (hi - lo).max_element().max(0.1)));
        ds.scene_box = Some(check_box(&points_file, lo - pad, hi + pad)?);
        "the sparse points' box"
    };
    if !ds.train.is_empty() {
        ds.bounds_from_scene_box(&points_file, what)?;
    }
    Ok(ds)
}
