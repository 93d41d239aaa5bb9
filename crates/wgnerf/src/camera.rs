//! Pinhole cameras in OpenCV axes (x right, y down, z forward), and their GPU form.

use glam::{DMat3, DMat4, DVec3};

/// A pinhole camera: pose, intrinsics in pixels, image size. Pixel (px, py) covers
/// `[px, px + 1) × [py, py + 1)`; its ray passes through the centre.
///
/// ```
/// use wgnerf::glam::DVec3;
/// let cam = wgnerf::Camera::look_at(DVec3::new(0.0, -4.0, 1.0), DVec3::ZERO, DVec3::Z, 40.0, 64, 48);
/// assert_eq!(cam.pixel_count(), 64 * 48);
/// assert!((cam.origin() - DVec3::new(0.0, -4.0, 1.0)).length() < 1e-12);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// Camera-to-world, OpenCV axes.
    pub c2w: DMat4,
    /// Focal length along x, in pixels.
    pub fx: f64,
    /// Focal length along y, in pixels.
    pub fy: f64,
    /// Principal point x, in pixels from the left edge.
    pub cx: f64,
    /// Principal point y, in pixels from the top edge.
    pub cy: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

/// Mirrors `struct Camera` in `shaders/camera.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
#[doc(hidden)]
pub struct CameraGpu {
    pub c2w: [[f32; 4]; 3],
    pub intr: [f32; 4],
    pub size: [u32; 4],
}

impl CameraGpu {
    /// Byte offsets of the fields (the matrix as its three rows), for checking the mirror
    /// against the shaders.
    pub fn offsets() -> [usize; 5] {
        use std::mem::offset_of;
        let rows = offset_of!(CameraGpu, c2w);
        [rows, rows + 16, rows + 32, offset_of!(CameraGpu, intr), offset_of!(CameraGpu, size)]
    }
}

impl Camera {
    /// The same view at another resolution: intrinsics scale with the image.
    pub fn resized(&self, width: u32, height: u32) -> Camera {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Camera {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            width,
            height,
            ..self.clone()
        }
    }

    /// The camera's centre in world coordinates.
    pub fn origin(&self) -> DVec3 {
        self.c2w.w_axis.truncate()
    }

    /// Unnormalised direction through the centre of pixel (px, py), unit z-depth.
    pub fn direction(&self, px: u32, py: u32) -> DVec3 {
        self.direction_at(px as f64 + 0.5, py as f64 + 0.5)
    }

    /// Unnormalised direction through image point (x, y), in pixels from the image's corner.
    pub fn direction_at(&self, x: f64, y: f64) -> DVec3 {
        let u = (x - self.cx) / self.fx;
        let v = (y - self.cy) / self.fy;
        self.c2w.transform_vector3(DVec3::new(u, v, 1.0))
    }

    /// Why no renderer or trainer can take this camera, if so: a size of 0, a focal length
    /// that is not finite or outside [`FOCAL_RANGE`] times its side (fx the width, fy the
    /// height: rays spread over nearly a half-space, or nearly parallel), a principal point
    /// not finite or more than 100 sides out, a pose that is not finite, beyond [`MAX_COORD`],
    /// not rigid (last row `0 0 0 1`, rotation orthonormal within [`ORTHONORMAL_TOLERANCE`])
    /// or a reflection.
    pub fn check(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!("a {}x{} image has no pixels", self.width, self.height));
        }
        // Each focal length against the side its rays spread over.
        for (what, f, side, name) in
            [("fx", self.fx, self.width, "width"), ("fy", self.fy, self.height, "height")]
        {
            let side = side as f64;
            if !f.is_finite() || f < FOCAL_RANGE.0 * side || f > FOCAL_RANGE.1 * side {
                return Err(format!(
                    "focal length {what} = {f} is degenerate for a {}x{} image (allowed {} to {} times its \
                     {name})",
                    self.width, self.height, FOCAL_RANGE.0, FOCAL_RANGE.1
                ));
            }
        }
        let side = self.width.max(self.height) as f64;
        for (what, p) in [("cx", self.cx), ("cy", self.cy)] {
            if !p.is_finite() || p.abs() > 100.0 * side {
                return Err(format!("principal point {what} = {p} is not finite or far outside the image"));
            }
        }
        let m = self.c2w;
        if !m.is_finite() {
            return Err("pose holds NaN or infinity".into());
        }
        if let Some(v) = m.to_cols_array().into_iter().find(|v| v.abs() > MAX_COORD) {
            return Err(format!("pose holds {v:e}, beyond {MAX_COORD:e}"));
        }
        if (m.row(3) - glam::DVec4::W).abs().max_element() > 1e-9 {
            let r = m.row(3);
            return Err(format!(
                "pose's last row is {} {} {} {}, not 0 0 0 1: a projective matrix, not a camera",
                r.x, r.y, r.z, r.w
            ));
        }
        let r = DMat3::from_mat4(m);
        let off = orthonormal_error(r);
        if off > ORTHONORMAL_TOLERANCE {
            return Err(format!(
                "pose's rotation part is not orthonormal (|RᵀR − I| = {off:.3e}): scaled or sheared"
            ));
        }
        if r.determinant() < 0.0 {
            return Err("pose's rotation part is a reflection (determinant −1)".into());
        }
        Ok(())
    }

    /// The pixel count, computed in u64: a size's product may not fit u32.
    pub fn pixel_count(&self) -> u64 {
        self.width as u64 * self.height as u64
    }

    /// The pixel count as the GPU's u32 pixel index range. Sizes are bounded before any
    /// renderer or trainer sees them (`memory::check_render_size`, 2^28 pixels); beyond u32 it
    /// saturates rather than wrapping to a small, wrong image.
    pub fn pixels(&self) -> u32 {
        u32::try_from(self.pixel_count()).unwrap_or(u32::MAX)
    }

    /// The shaders' form of the camera.
    #[doc(hidden)]
    pub fn gpu(&self) -> CameraGpu {
        let m = self.c2w;
        let row = |r: usize| [m.col(0)[r] as f32, m.col(1)[r] as f32, m.col(2)[r] as f32, m.col(3)[r] as f32];
        CameraGpu {
            c2w: [row(0), row(1), row(2)],
            intr: [self.fx as f32, self.fy as f32, self.cx as f32, self.cy as f32],
            size: [self.width, self.height, 0, 0],
        }
    }

    /// A camera at `eye` looking at `target` with world `up`, OpenCV axes.
    pub fn look_at(eye: DVec3, target: DVec3, up: DVec3, focal: f64, width: u32, height: u32) -> Camera {
        let z = (target - eye).normalize();
        let x = z.cross(up).normalize();
        let y = z.cross(x);
        let c2w = DMat4::from_cols(x.extend(0.0), y.extend(0.0), z.extend(0.0), eye.extend(1.0));
        Camera::centred(c2w, focal, width, height)
    }

    /// A camera at pose `c2w` with square pixels of focal length `focal` and the principal
    /// point at the image's centre (as nerfstudio's camera paths and viewers have them).
    pub fn centred(c2w: DMat4, focal: f64, width: u32, height: u32) -> Camera {
        Camera { c2w, fx: focal, fy: focal, cx: width as f64 / 2.0, cy: height as f64 / 2.0, width, height }
    }
}

/// Focal lengths from this fraction of the image size to this multiple: outside, rays are
/// spread over nearly a half-space or so nearly parallel that f32 cannot tell them apart.
pub const FOCAL_RANGE: (f64, f64) = (1e-2, 1e5);

/// Poses (and scene boxes) beyond this are not a scene wgnerf can sample in f32.
pub const MAX_COORD: f64 = 1e7;

/// How far a pose's rotation part may be from orthonormal (max |RᵀR − I|) and still be
/// taken: exports round to 6-7 digits, a scaled or sheared one is off by far more.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-3;

/// max |RᵀR − I| over the entries: 0 for a rotation (or a reflection).
pub fn orthonormal_error(r: DMat3) -> f64 {
    (r.transpose() * r - DMat3::IDENTITY).to_cols_array().iter().fold(0.0, |a, v| a.max(v.abs()))
}

/// The point nearest every camera's optical axis in the least-squares sense, where their
/// axes fix one: it solves `sum(I - d dᵀ) p = sum(I - d dᵀ) o`. None for fewer than two
/// cameras or axes (nearly) parallel.
pub fn nearest_to_axes(cams: &[Camera]) -> Option<DVec3> {
    let (mut a, mut b) = (DMat3::ZERO, DVec3::ZERO);
    for cam in cams {
        let d = cam.c2w.z_axis.truncate().normalize();
        // Projection onto the plane orthogonal to the axis.
        let m = DMat3::IDENTITY - DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += m;
        b += m * cam.origin();
    }
    let fixed = cams.len() >= 2 && a.determinant().abs() >= 1e-9 * (cams.len() as f64).powi(3);
    let p = fixed.then(|| a.inverse() * b)?;
    p.is_finite().then_some(p)
}

/// The share of cameras that must see the point their axes meet at for them to look inward.
pub const INWARD_SHARE: f64 = 0.9;

/// Whether the cameras look inward, at one object, as synthetic scenes and object captures
/// do: their optical axes meet near a point that lies in front of, and inside the frame of,
/// at least [`INWARD_SHARE`] of them. Cameras that look out at a room or a landscape, or all
/// one way, do not.
pub fn look_inward(cams: &[Camera]) -> bool {
    let Some(p) = nearest_to_axes(cams) else { return false };
    let sees = |c: &Camera| {
        let local = c.c2w.inverse().transform_point3(p);
        let (x, y) = (c.fx * local.x / local.z + c.cx, c.fy * local.y / local.z + c.cy);
        local.z > 0.0 && (0.0..=c.width as f64).contains(&x) && (0.0..=c.height as f64).contains(&y)
    };
    cams.iter().filter(|c| sees(c)).count() as f64 >= INWARD_SHARE * cams.len() as f64
}
