//! Poses to render besides a dataset's: an orbit around the scene, and nerfstudio's
//! camera-path JSON (`ns-render camera-path`'s input, as its viewer exports it).

use std::path::Path;

use glam::{DMat4, DVec3, DVec4};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::{Error, Result};

/// Where a set of cameras looks from: the orbit that passes through them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitFit {
    /// The point nearest all optical axes (least squares).
    pub center: DVec3,
    /// The cameras' mean distance to `center`.
    pub radius: f64,
    /// The cameras' mean elevation above the plane through `center` normal to `up`, degrees.
    pub elevation_deg: f64,
    /// The cameras' mean up direction (unit), or +z where they do not agree on one.
    pub up: DVec3,
}

/// Fits an orbit to `cameras` (OpenCV axes: a camera's up is its -y axis).
pub fn fit_orbit(cameras: &[Camera]) -> Result<OrbitFit> {
    if cameras.is_empty() {
        return Err(Error::config("no cameras to fit an orbit to"));
    }
    let center = crate::camera::nearest_to_axes(cameras).ok_or_else(|| {
        Error::config("the cameras' optical axes are parallel: they look at no centre to orbit")
    })?;
    let mean_up: DVec3 = cameras.iter().map(|c| -c.c2w.y_axis.truncate().normalize()).sum();
    let up = if mean_up.length() > 0.5 * cameras.len() as f64 { mean_up.normalize() } else { DVec3::Z };
    let n = cameras.len() as f64;
    let radius = cameras.iter().map(|c| (c.origin() - center).length()).sum::<f64>() / n;
    let elevation_deg = cameras
        .iter()
        .map(|c| {
            let v = c.origin() - center;
            (v.dot(up) / v.length().max(1e-12)).clamp(-1.0, 1.0).asin().to_degrees()
        })
        .sum::<f64>()
        / n;
    if !(center.is_finite() && radius.is_finite() && radius > 0.0) {
        return Err(Error::config("the cameras give no usable orbit (they sit at its centre)"));
    }
    Ok(OrbitFit { center, radius, elevation_deg, up })
}

/// `n` cameras evenly spaced on the circle of `radius` around `center` at `elevation_deg`
/// above the plane normal to `up`, each looking at `center` with `up` up, with the template's
/// intrinsics and size. The first sits in the direction of the template's position (or any
/// where that is along `up`).
pub fn orbit(
    n: usize,
    center: DVec3,
    radius: f64,
    elevation_deg: f64,
    up: DVec3,
    template: &Camera,
) -> Result<Vec<Camera>> {
    if n == 0 {
        return Err(Error::config("an orbit needs at least one pose"));
    }
    if !(radius.is_finite() && radius > 0.0) {
        return Err(Error::config(format!("orbit radius {radius}: needs a positive finite distance")));
    }
    if !(elevation_deg.is_finite() && elevation_deg.abs() < 90.0) {
        return Err(Error::config(format!(
            "orbit elevation {elevation_deg}°: needs to lie strictly between -90 and 90"
        )));
    }
    if !(center.is_finite() && up.is_finite() && up.length() > 1e-12) {
        return Err(Error::config("orbit centre and up direction need finite values (up not zero)"));
    }
    let up = up.normalize();
    let toward = template.origin() - center;
    let flat = toward - up * toward.dot(up);
    let e1 = if flat.length() > 1e-9 * radius { flat.normalize() } else { up.any_orthonormal_vector() };
    let e2 = up.cross(e1);
    let el = elevation_deg.to_radians();
    Ok((0..n)
        .map(|k| {
            let theta = std::f64::consts::TAU * k as f64 / n as f64;
            let dir = el.cos() * (theta.cos() * e1 + theta.sin() * e2) + el.sin() * up;
            let eye = center + radius * dir;
            let look = Camera::look_at(eye, center, up, 1.0, template.width, template.height);
            Camera { c2w: look.c2w, ..template.clone() }
        })
        .collect())
}

/// nerfstudio's camera-path file: OpenGL axes (x right, y up, z back), 4×4 camera-to-world
/// row-major, vertical field of view in degrees; every pose renders at the file's size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraPathFile {
    /// The poses, in render order.
    pub camera_path: Vec<PathCamera>,
    /// Pixels down every frame.
    pub render_height: u32,
    /// Pixels across every frame.
    pub render_width: u32,
    /// nerfstudio's projection: only `perspective` (the default when absent) is rendered;
    /// `fisheye` and `equirectangular` are refused, not drawn as perspective.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_type: Option<String>,
}

/// One pose of a nerfstudio camera path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PathCamera {
    /// 16 values: the 4×4 camera-to-world matrix, row-major, OpenGL axes.
    pub camera_to_world: Vec<f64>,
    /// Vertical field of view, degrees.
    pub fov: f64,
    /// Width over height (the file's render size decides the pixels).
    pub aspect: f64,
}

/// OpenCV camera axes from OpenGL ones and back: y and z flip.
const FLIP_YZ: DMat4 = DMat4::from_cols(DVec4::X, DVec4::NEG_Y, DVec4::NEG_Z, DVec4::W);

/// The narrowest field of view a camera path may give, degrees (a focal length of some 10^5
/// image heights: the renderers hold it in f32).
const MIN_FOV_DEG: f64 = 1e-3;

/// Reads a nerfstudio camera path as cameras (OpenCV axes, principal point at the centre,
/// square pixels: focal `0.5 H / tan(fov / 2)`, as nerfstudio renders it).
pub fn read_camera_path(path: &Path) -> Result<Vec<Camera>> {
    let text = crate::io::read_regular_to_string(path, crate::io::MAX_TEXT, "camera path")?;
    let file: CameraPathFile =
        serde_json::from_str(&text).map_err(|e| Error::bad_file(path, format!("not a camera path: {e}")))?;
    cameras_of(&file).map_err(|reason| Error::bad_file(path, reason))
}

fn cameras_of(file: &CameraPathFile) -> Result<Vec<Camera>, String> {
    let (w, h) = (file.render_width, file.render_height);
    if w == 0 || h == 0 {
        return Err(format!("render_width {w} and render_height {h} must both be positive"));
    }
    if file.camera_path.is_empty() {
        return Err("camera_path holds no cameras".into());
    }
    if let Some(t) = file.camera_type.as_deref().filter(|&t| t != "perspective") {
        let shown: String = t.chars().take(40).collect();
        return Err(format!(
            "camera_type '{shown}' is not supported: wgnerf renders perspective cameras only"
        ));
    }
    file.camera_path
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let m = &c.camera_to_world;
            if m.len() != 16 {
                return Err(format!("camera_path[{i}].camera_to_world has {} numbers, not 16", m.len()));
            }
            if m.iter().any(|v| !v.is_finite()) {
                return Err(format!("camera_path[{i}].camera_to_world holds a value that is not finite"));
            }
            if !(c.fov.is_finite() && c.fov >= MIN_FOV_DEG && c.fov < 180.0) {
                return Err(format!(
                    "camera_path[{i}].fov {} is not between {MIN_FOV_DEG} and 180 degrees",
                    c.fov
                ));
            }
            if !(c.aspect.is_finite() && c.aspect > 0.0) {
                return Err(format!("camera_path[{i}].aspect {} is not a positive number", c.aspect));
            }
            let last = [m[12], m[13], m[14], m[15]];
            if last.iter().zip([0.0, 0.0, 0.0, 1.0]).any(|(a, b)| (a - b).abs() > 1e-6) {
                return Err(format!(
                    "camera_path[{i}].camera_to_world's last row is {last:?}, not [0, 0, 0, 1]"
                ));
            }
            // The last row as exported, made exact.
            let gl = DMat4::from_cols_array(&[
                m[0], m[4], m[8], 0.0, m[1], m[5], m[9], 0.0, m[2], m[6], m[10], 0.0, m[3], m[7], m[11], 1.0,
            ]);
            let focal = 0.5 * h as f64 / (0.5 * c.fov.to_radians()).tan();
            // Rigid, and within what the renderers hold in f32; the focal length from fov.
            let camera = Camera::centred(gl * FLIP_YZ, focal, w, h);
            camera.check().map_err(|reason| {
                format!("camera_path[{i}] (camera_to_world, fov {} at {w}x{h}): {reason}", c.fov)
            })?;
            Ok(camera)
        })
        .collect()
}

/// Writes `cameras` as a nerfstudio camera path; they must share one size (the file has one)
/// and their vertical focal length sets each `fov`.
pub fn write_camera_path(path: &Path, cameras: &[Camera]) -> Result<()> {
    let first = cameras.first().ok_or_else(|| Error::bad_file(path, "no cameras to write"))?;
    if let Some(c) = cameras.iter().find(|c| (c.width, c.height) != (first.width, first.height)) {
        return Err(Error::bad_file(
            path,
            format!(
                "cameras of {}x{} and {}x{}: a camera path has one size",
                first.width, first.height, c.width, c.height
            ),
        ));
    }
    let camera_path = cameras
        .iter()
        .map(|c| {
            let gl = c.c2w * FLIP_YZ;
            PathCamera {
                camera_to_world: gl.transpose().to_cols_array().to_vec(),
                fov: (2.0 * (0.5 * c.height as f64 / c.fy).atan()).to_degrees(),
                aspect: c.width as f64 / c.height as f64,
            }
        })
        .collect();
    let file = CameraPathFile {
        camera_path,
        render_height: first.height,
        render_width: first.width,
        camera_type: None,
    };
    let text =
        serde_json::to_string_pretty(&file).map_err(|e| Error::bad_file(path, format!("JSON: {e}")))?;
    std::fs::write(path, text + "\n").map_err(|e| Error::io(path, e))
}
