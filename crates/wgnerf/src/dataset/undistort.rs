//! Lens distortion removed at load, so the trainer sees pinhole images.
//!
//! The model is OpenCV's (and COLMAP's OPENCV, RADIAL, SIMPLE_RADIAL, nerfstudio's OPENCV):
//! a point (x, y) on the undistorted normalised image plane (`(pixel - c) / f`) appears at
//!
//! ```text
//! r² = x² + y²,  k = 1 + k1 r² + k2 r⁴ + k3 r⁶ + k4 r⁸
//! x_d = x k + 2 p1 x y + p2 (r² + 2 x²)
//! y_d = y k + p1 (r² + 2 y²) + 2 p2 x y
//! ```
//!
//! The undistorted image keeps the size and the intrinsics `fx, fy, cx, cy`. Each of its
//! pixels is sent through the model (forward, so exactly: the inverse the other way round
//! needs iterations) to the spot of the distorted image it shows, read there bilinearly;
//! spots outside the distorted image take its nearest edge pixel.

use std::path::Path;

use super::Image;
use crate::camera::Camera;
use crate::error::{Error, Result};

/// OpenCV distortion coefficients; all zero is a pinhole camera.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub k3: f64,
    pub k4: f64,
    pub p1: f64,
    pub p2: f64,
}

impl Distortion {
    pub fn is_none(&self) -> bool {
        *self == Distortion::default()
    }

    /// Where the undistorted normalised point (x, y) appears in the distorted image.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let k = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * (self.k3 + r2 * self.k4)));
        (
            x * k + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * k + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Refuses coefficients that are not finite or send the image's border to non-finite
    /// or absurdly far spots (the undistorted image would be meaningless).
    pub fn check(&self, file: &Path, view: &str, cam: &Camera) -> Result<()> {
        let c = [self.k1, self.k2, self.k3, self.k4, self.p1, self.p2];
        if c.iter().any(|v| !v.is_finite()) {
            return Err(Error::bad_file(
                file,
                format!("view '{view}': distortion coefficients hold NaN or infinity"),
            ));
        }
        let (w, h) = (cam.width as f64, cam.height as f64);
        for (px, py) in [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h), (w / 2.0, 0.0), (0.0, h / 2.0)] {
            let (xd, yd) = self.distort((px - cam.cx) / cam.fx, (py - cam.cy) / cam.fy);
            let (sx, sy) = (xd * cam.fx + cam.cx, yd * cam.fy + cam.cy);
            if !(sx.is_finite() && sy.is_finite() && sx.abs() <= 100.0 * w && sy.abs() <= 100.0 * h) {
                return Err(Error::bad_file(
                    file,
                    format!(
                        "view '{view}': the distortion sends the image corners out of reach ({sx}, {sy})"
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The pinhole image that `img`, taken by `cam` with lens distortion `d`, shows; rows are
/// shared among the CPU's threads (phone datasets hold hundreds of megapixels).
pub fn undistort(img: &Image, cam: &Camera, d: &Distortion) -> Image {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut rgba = vec![0u8; w * h * 4];
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let rows_per = h.div_ceil(threads).max(1);
    std::thread::scope(|s| {
        for (chunk, out) in rgba.chunks_mut(rows_per * w * 4).enumerate() {
            s.spawn(move || {
                for (r, row) in out.chunks_mut(w * 4).enumerate() {
                    undistort_row(img, cam, d, chunk * rows_per + r, row);
                }
            });
        }
    });
    Image { width: img.width, height: img.height, rgba }
}

fn undistort_row(img: &Image, cam: &Camera, d: &Distortion, py: usize, out: &mut [u8]) {
    let (w, h) = (img.width as usize, img.height as usize);
    let texel = |x: usize, y: usize, c: usize| img.rgba[(y * w + x) * 4 + c] as f64;
    for px in 0..w {
        let x = (px as f64 + 0.5 - cam.cx) / cam.fx;
        let y = (py as f64 + 0.5 - cam.cy) / cam.fy;
        let (xd, yd) = d.distort(x, y);
        // Continuous source coordinates with pixel centres on integers, clamped to the edge.
        let sx = (xd * cam.fx + cam.cx - 0.5).clamp(0.0, (w - 1) as f64);
        let sy = (yd * cam.fy + cam.cy - 0.5).clamp(0.0, (h - 1) as f64);
        // Both are non-negative, so truncation is floor (and rounding adds a half below):
        // without SSE4.1 `floor` and `round` are calls, most of the load time of a capture.
        let (x0, y0) = (sx as usize, sy as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (sx - x0 as f64, sy - y0 as f64);
        for c in 0..4 {
            let top = texel(x0, y0, c) * (1.0 - fx) + texel(x1, y0, c) * fx;
            let bottom = texel(x0, y1, c) * (1.0 - fx) + texel(x1, y1, c) * fx;
            out[px * 4 + c] = (top * (1.0 - fy) + bottom * fy + 0.5) as u8;
        }
    }
}
