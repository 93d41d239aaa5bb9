//! instant-ngp / nerfstudio `transforms.json`, and the parser the Blender layout shares.
//!
//! One file holds every frame (`file_path`, `transform_matrix` camera-to-world in OpenGL
//! axes) and the camera, globally or per frame: `fl_x`/`fl_y` or `camera_angle_x`/`_y`,
//! `cx`, `cy`, `w`, `h`, OpenCV distortion `k1 k2 k3 k4 p1 p2` (removed at load). The box
//! the scene occupies follows instant-ngp: a world point `p` maps to `p * scale + offset`
//! (defaults 0.33 and 0.5), where the unit cube, grown about its centre by `aabb_scale`
//! (default 1, at most 128), holds the scene.

use std::path::Path;

use glam::{DMat4, DVec3, DVec4};
use serde::Deserialize;

use super::undistort::Distortion;
use super::{
    check_box, check_camera, check_name, check_pose, check_size, image_job, image_path, image_size,
    read_text, stem, with_images, Dataset, LoadOptions, Names, Outside, Pixels, Split, View,
};
use crate::camera::Camera;
use crate::error::{Error, Result};

/// Camera fields that a file gives for all frames and a frame may override.
#[derive(Deserialize)]
pub(super) struct Intrinsics {
    camera_angle_x: Option<f64>,
    camera_angle_y: Option<f64>,
    fl_x: Option<f64>,
    fl_y: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    w: Option<f64>,
    h: Option<f64>,
    k1: Option<f64>,
    k2: Option<f64>,
    k3: Option<f64>,
    k4: Option<f64>,
    p1: Option<f64>,
    p2: Option<f64>,
    camera_model: Option<String>,
    is_fisheye: Option<bool>,
}

impl Intrinsics {
    /// The frame's values where it has them, else the file's.
    fn or(&self, global: &Intrinsics) -> Intrinsics {
        let pick = |a: Option<f64>, b: Option<f64>| a.or(b);
        Intrinsics {
            camera_angle_x: pick(self.camera_angle_x, global.camera_angle_x),
            camera_angle_y: pick(self.camera_angle_y, global.camera_angle_y),
            fl_x: pick(self.fl_x, global.fl_x),
            fl_y: pick(self.fl_y, global.fl_y),
            cx: pick(self.cx, global.cx),
            cy: pick(self.cy, global.cy),
            w: pick(self.w, global.w),
            h: pick(self.h, global.h),
            k1: pick(self.k1, global.k1),
            k2: pick(self.k2, global.k2),
            k3: pick(self.k3, global.k3),
            k4: pick(self.k4, global.k4),
            p1: pick(self.p1, global.p1),
            p2: pick(self.p2, global.p2),
            camera_model: self.camera_model.clone().or_else(|| global.camera_model.clone()),
            is_fisheye: self.is_fisheye.or(global.is_fisheye),
        }
    }
}

#[derive(Deserialize)]
pub(super) struct Transforms {
    #[serde(flatten)]
    intr: Intrinsics,
    aabb_scale: Option<f64>,
    scale: Option<f64>,
    offset: Option<Vec<f64>>,
    frames: Vec<Frame>,
}

#[derive(Deserialize)]
struct Frame {
    file_path: String,
    transform_matrix: Vec<Vec<f64>>,
    /// nerfstudio's mask of pixels to leave out: not read (see `warn_of_masks`).
    mask_path: Option<String>,
    #[serde(flatten)]
    intr: Intrinsics,
}

/// The camera models whose distortion `Distortion` covers (nerfstudio's names, COLMAP's).
const MODELS: [&str; 5] = ["OPENCV", "PINHOLE", "SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"];

pub(super) fn read_transforms(path: &Path) -> Result<Transforms> {
    serde_json::from_str(&read_text(path)?)
        .map_err(|e| Error::bad_file(path, format!("malformed transforms file: {e}")))
}

/// How `views` reads frames' images.
pub(super) struct Images<'a> {
    pub pixels: Pixels<'a>,
    /// The first image's size: the camera size of frames with neither an image nor w and h
    /// (Blender's test poses).
    pub first_size: Option<(u32, u32)>,
}

/// Views of the frames of `t` (read from `path`).
pub(super) fn views(
    root: &Path,
    path: &Path,
    t: &Transforms,
    split: Split,
    images: &mut Images,
    names: &mut Names,
    outside: &mut Outside,
) -> Result<Vec<View>> {
    let mut out = Vec::with_capacity(t.frames.len().min(1 << 16));
    for frame in &t.frames {
        let fp = &frame.file_path;
        check_name(path, fp)?;
        let rows = &frame.transform_matrix;
        if rows.len() != 4 || rows.iter().any(|r| r.len() != 4) {
            return Err(Error::bad_file(path, format!("frame '{fp}': transform_matrix is not 4x4")));
        }
        let flat: Vec<f64> = rows.iter().flatten().copied().collect();
        let gl = check_pose(path, &flat).map_err(|e| match e {
            Error::BadFile { reason, .. } => Error::bad_file(path, format!("frame '{fp}': {reason}")),
            other => other,
        })?;
        // OpenGL camera axes (y up, z back) to OpenCV (y down, z forward).
        let c2w = gl * DMat4::from_diagonal(DVec4::new(1.0, -1.0, -1.0, 1.0));
        let intr = frame.intr.or(&t.intr);
        if intr.is_fisheye == Some(true) {
            return Err(Error::bad_file(path, format!("frame '{fp}': fisheye cameras are not supported")));
        }
        if let Some(m) = &intr.camera_model {
            if !MODELS.contains(&m.as_str()) {
                return Err(Error::bad_file(
                    path,
                    format!("frame '{fp}': camera_model {m} is not supported (only {})", MODELS.join(", ")),
                ));
            }
        }
        let img_path = image_path(root, fp);
        let name = stem(&img_path);
        names.add(path, &name, fp)?;
        outside.check(&img_path);
        let given = match (intr.w, intr.h) {
            (Some(w), Some(h)) => Some(check_size(path, w, h)?),
            (None, None) => None,
            _ => return Err(Error::bad_file(path, format!("frame '{fp}': w without h or h without w"))),
        };
        // Without w and h a frame's camera is its image's size (mixed sizes are resized to one
        // after loading); the first image's size serves only frames without an image.
        let found = if img_path.exists() {
            let found = image_size(&img_path, given)?;
            images.first_size.get_or_insert(found);
            Some(found)
        } else if split == Split::Test {
            None
        } else {
            return Err(Error::bad_file(&img_path, "missing image for a training or validation frame"));
        };
        let (w, h) = given
            .or(found)
            .or(images.first_size)
            .ok_or_else(|| Error::bad_file(&img_path, "no image and no w, h give the camera size"))?;
        let angle = |a: f64, what: &str, side: u32| {
            if a.is_finite() && a > 0.0 && a < std::f64::consts::PI {
                Ok(0.5 * side as f64 / (0.5 * a).tan())
            } else {
                Err(Error::bad_file(path, format!("frame '{fp}': {what} {a} is not an angle in (0, pi)")))
            }
        };
        let fx = match (intr.fl_x, intr.camera_angle_x) {
            (Some(f), _) => f,
            (None, Some(a)) => angle(a, "camera_angle_x", w)?,
            (None, None) => return Err(Error::bad_file(path, "missing camera_angle_x (or fl_x)")),
        };
        let fy = match (intr.fl_y, intr.camera_angle_y) {
            (Some(f), _) => f,
            (None, Some(a)) => angle(a, "camera_angle_y", h)?,
            (None, None) => fx,
        };
        if !(fx > 0.0 && fy > 0.0) {
            return Err(Error::bad_file(
                path,
                format!("frame '{fp}': focal length must be positive, found {fx}, {fy}"),
            ));
        }
        let camera = Camera {
            c2w,
            fx,
            fy,
            cx: intr.cx.unwrap_or(w as f64 / 2.0),
            cy: intr.cy.unwrap_or(h as f64 / 2.0),
            width: w,
            height: h,
        };
        check_camera(path, &name, &camera)?;
        let d = Distortion {
            k1: intr.k1.unwrap_or(0.0),
            k2: intr.k2.unwrap_or(0.0),
            k3: intr.k3.unwrap_or(0.0),
            k4: intr.k4.unwrap_or(0.0),
            p1: intr.p1.unwrap_or(0.0),
            p2: intr.p2.unwrap_or(0.0),
        };
        if !d.is_none() {
            d.check(path, &name, &camera)?;
        }
        let job = found.and_then(|_| image_job(&img_path, &camera, &d, images.pixels));
        out.push(((), View { name, camera, image: None }, job));
    }
    Ok(with_images(out, images.pixels)?.into_iter().map(|(_, v)| v).collect())
}

/// The world box instant-ngp samples in for `t`'s `aabb_scale`, `scale` and `offset`.
fn scene_box(path: &Path, t: &Transforms) -> Result<super::Aabb> {
    scene_box_of(path, t, t.aabb_scale.unwrap_or(1.0))
}

/// The world box of `t`'s `scale` and `offset` at aabb_scale `a`.
fn scene_box_of(path: &Path, t: &Transforms, a: f64) -> Result<super::Aabb> {
    let scale = t.scale.unwrap_or(0.33);
    let offset = match &t.offset {
        None => DVec3::splat(0.5),
        Some(o) if o.len() == 3 => DVec3::new(o[0], o[1], o[2]),
        Some(o) => return Err(Error::bad_file(path, format!("offset has {} numbers, not 3", o.len()))),
    };
    if !(a.is_finite() && a > 0.0) {
        return Err(Error::bad_file(path, format!("aabb_scale {a} is not a positive number")));
    }
    if !(scale.is_finite() && scale > 0.0) {
        return Err(Error::bad_file(path, format!("scale {scale} is not a positive number")));
    }
    // instant-ngp caps the box at its largest cascade, 128 unit cubes wide.
    let half = 0.5 * a.min(128.0);
    check_box(path, (DVec3::splat(0.5 - half) - offset) / scale, (DVec3::splat(0.5 + half) - offset) / scale)
}

/// A warning where `t`'s frames name masks: wgnerf trains on every pixel, which the user may
/// have meant to leave out (a hand, a passer-by).
fn warn_of_masks(ds: &mut Dataset, path: &Path, t: &Transforms) {
    let masked = t.frames.iter().filter(|f| f.mask_path.is_some()).count();
    if masked > 0 {
        ds.warnings.push(format!(
            "{}: {masked} frames name a mask_path; wgnerf does not read masks and trains on every pixel",
            path.display()
        ));
    }
}

/// Whether the layout holds a file per split (Blender's) rather than one `transforms.json`.
pub(super) fn has_split_files(root: &Path) -> bool {
    root.join("transforms_train.json").exists()
}

pub(super) fn load(root: &Path, opts: &LoadOptions, pixels: Pixels) -> Result<Dataset> {
    let mut ds = Dataset::empty(root, "");
    let mut names = Names::default();
    let mut outside = Outside::new(root);
    let mut images = Images { pixels, first_size: None };
    let split_files = has_split_files(root);
    let main = if split_files { root.join("transforms_train.json") } else { root.join("transforms.json") };
    let t = read_transforms(&main)?;
    ds.scene_box = Some(scene_box(&main, &t)?);
    warn_of_masks(&mut ds, &main, &t);

    if split_files {
        let train = views(root, &main, &t, Split::Train, &mut images, &mut names, &mut outside)?;
        ds.train = train;
        for (split, file) in [(Split::Val, "transforms_val.json"), (Split::Test, "transforms_test.json")] {
            let path = root.join(file);
            if path.exists() {
                let t = read_transforms(&path)?;
                // Names are unique within a split (the Blender layout's r_0 is in each).
                let mut names = Names::default();
                for v in views(root, &path, &t, split, &mut images, &mut names, &mut outside)? {
                    ds.push(split, v);
                }
            }
        }
    } else {
        let all = views(root, &main, &t, Split::Train, &mut images, &mut names, &mut outside)?;
        ds.hold_out(all, opts);
    }
    if !ds.train.is_empty() {
        ds.bounds_from_scene_box(&main, "the aabb_scale box")?;
    }
    // aabb_scale > 1 says the scene goes on beyond instant-ngp's unit cube, its foreground.
    if t.aabb_scale.is_some_and(|a| a > 1.0) {
        ds.foreground_box = Some(scene_box_of(&main, &t, 1.0)?);
    }
    outside.report(&mut ds);
    Ok(ds)
}
