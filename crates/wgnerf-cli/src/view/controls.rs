//! The viewer's camera: a pose moved by orbiting about a target, panning, dollying and flying,
//! and a lens that keeps a dataset camera's intrinsics until the field of view changes.

use wgnerf::glam::{DMat3, DMat4, DQuat, DVec3};
use wgnerf::Camera;

/// Radians of orbit per logical point dragged.
const ORBIT_PER_POINT: f64 = 0.005;
/// Dolly factor per scroll step of one point.
const DOLLY_PER_POINT: f64 = 0.995;
/// The closest a dolly brings the camera to its target.
const MIN_DISTANCE: f64 = 1e-3;
/// The farthest: beyond it a scene is a speck, and farther the pose's f32 form loses it.
const MAX_DISTANCE: f64 = 1e6;

/// Where the camera is and how it sees.
#[derive(Clone, Debug, PartialEq)]
pub struct Controls {
    /// Camera-to-world rotation, OpenCV axes (x right, y down, z forward).
    pub rotation: DMat3,
    pub eye: DVec3,
    /// Distance along the view axis to the point orbits turn about.
    pub distance: f64,
    /// World up, the axis orbits yaw about.
    pub up: DVec3,
    /// The intrinsics (at the lens camera's own size).
    pub lens: Camera,
    /// Fly speed, world units a second.
    pub speed: f64,
}

impl Controls {
    /// At `camera`'s pose and intrinsics, orbiting about the point of its view axis nearest
    /// `centre`, with `up` as world up.
    pub fn from_camera(camera: &Camera, centre: DVec3, up: DVec3) -> Self {
        let rotation = DMat3::from_mat4(camera.c2w);
        let eye = camera.origin();
        let forward = rotation.z_axis;
        let distance = (centre - eye).dot(forward).max((centre - eye).length() * 0.1).max(MIN_DISTANCE);
        Controls { rotation, eye, distance, up, lens: camera.clone(), speed: distance * 0.5 }
    }

    pub fn target(&self) -> DVec3 {
        self.eye + self.rotation.z_axis * self.distance
    }

    /// The camera at `width` × `height`: the lens's intrinsics scaled where the aspect ratio is
    /// the lens's, else square pixels at its vertical field of view, centred.
    pub fn camera(&self, width: u32, height: u32) -> Camera {
        let lens = &self.lens;
        let same_aspect = (width as u64 * lens.height as u64).abs_diff(height as u64 * lens.width as u64)
            < lens.height.max(height) as u64;
        let mut c = if same_aspect {
            lens.resized(width, height)
        } else {
            Camera::centred(lens.c2w, lens.fy * height as f64 / lens.height as f64, width, height)
        };
        c.c2w = DMat4::from_mat3(self.rotation);
        c.c2w.w_axis = self.eye.extend(1.0);
        c
    }

    /// Vertical field of view, degrees.
    pub fn fov_deg(&self) -> f64 {
        (2.0 * (0.5 * self.lens.height as f64 / self.lens.fy).atan()).to_degrees()
    }

    /// Sets the vertical field of view (degrees, clamped to 5–150), scaling both focal lengths.
    pub fn set_fov_deg(&mut self, fov: f64) {
        let fov = fov.clamp(5.0, 150.0);
        let fy = 0.5 * self.lens.height as f64 / (0.5 * fov.to_radians()).tan();
        let s = fy / self.lens.fy;
        self.lens.fx *= s;
        self.lens.fy = fy;
    }

    /// Orbits about the target by a drag of (`dx`, `dy`) points: yaw about world up, pitch
    /// about the camera's right axis.
    pub fn orbit(&mut self, dx: f64, dy: f64) {
        let target = self.target();
        let yaw = DQuat::from_axis_angle(self.up, dx * ORBIT_PER_POINT);
        let pitch = DQuat::from_axis_angle(self.rotation.x_axis, -dy * ORBIT_PER_POINT);
        let q = yaw * pitch;
        let rotation = DMat3::from_quat(q) * self.rotation;
        // Never over the pole: the view axis stays off the up axis.
        if rotation.z_axis.dot(self.up).abs() > 0.995 {
            self.rotation = DMat3::from_quat(yaw) * self.rotation;
        } else {
            self.rotation = rotation;
        }
        self.rotation = orthonormalised(self.rotation);
        self.eye = target - self.rotation.z_axis * self.distance;
    }

    /// Pans by a drag of (`dx`, `dy`) pixels of a view `height` pixels high: the point under
    /// the cursor at the target's depth follows it.
    pub fn pan(&mut self, dx: f64, dy: f64, height: u32) {
        let per_pixel = self.distance / (self.lens.fy * height as f64 / self.lens.height as f64);
        self.eye -= (self.rotation.x_axis * dx + self.rotation.y_axis * dy) * per_pixel;
    }

    /// Moves towards the target (`points` > 0) or away, by a factor per point scrolled.
    pub fn dolly(&mut self, points: f64) {
        if points.is_nan() {
            return;
        }
        let target = self.target();
        self.distance = (self.distance * DOLLY_PER_POINT.powf(points)).clamp(MIN_DISTANCE, MAX_DISTANCE);
        self.eye = target - self.rotation.z_axis * self.distance;
    }

    /// Flies for `seconds` along (right, up, forward) = `dir`, at `speed`.
    pub fn fly(&mut self, dir: DVec3, seconds: f64) {
        let r = self.rotation;
        self.eye += (r.x_axis * dir.x - r.y_axis * dir.y + r.z_axis * dir.z) * self.speed * seconds;
    }
}

/// The rotation nearest `r` (Gram–Schmidt on its forward and right axes), so drift never
/// builds up over many small moves.
fn orthonormalised(r: DMat3) -> DMat3 {
    let z = r.z_axis.normalize();
    let x = (r.x_axis - z * r.x_axis.dot(z)).normalize();
    DMat3::from_cols(x, z.cross(x), z)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn controls() -> Controls {
        let cam = Camera::look_at(DVec3::new(0.0, -4.0, 1.0), DVec3::ZERO, DVec3::Z, 80.0, 100, 100);
        Controls::from_camera(&cam, DVec3::ZERO, DVec3::Z)
    }

    #[test]
    fn the_start_is_the_camera_it_came_from() {
        let c = controls();
        let cam = Camera::look_at(DVec3::new(0.0, -4.0, 1.0), DVec3::ZERO, DVec3::Z, 80.0, 100, 100);
        let got = c.camera(400, 400);
        let want = cam.resized(400, 400);
        assert!((got.c2w - want.c2w).to_cols_array().iter().all(|v| v.abs() < 1e-12));
        assert_eq!((got.fx, got.fy, got.cx, got.cy), (want.fx, want.fy, want.cx, want.cy));
        // Another aspect ratio: square pixels, same vertical field of view.
        let wide = c.camera(200, 100);
        assert_eq!((wide.fx, wide.fy, wide.cx, wide.cy), (80.0, 80.0, 100.0, 50.0));
        assert!((c.target().length()) < 1e-9, "the target is the point looked at");
    }

    #[test]
    fn orbits_keep_the_target_and_distance_and_turn_the_view() {
        let mut c = controls();
        let (t0, d0, eye0) = (c.target(), c.distance, c.eye);
        c.orbit(120.0, -40.0);
        assert!((c.target() - t0).length() < 1e-9);
        assert!(((c.eye - t0).length() - d0).abs() < 1e-9);
        assert!((c.eye - eye0).length() > 0.5, "the eye moved");
        let r = c.rotation;
        assert!(wgnerf::camera::orthonormal_error(r) < 1e-12 && r.determinant() > 0.0);
        // Over the pole: pitch stops short of it.
        c.orbit(0.0, 10_000.0);
        assert!(c.rotation.z_axis.dot(c.up).abs() <= 0.995 + 1e-9);
    }

    #[test]
    fn pans_dollies_flies_and_fov() {
        let mut c = controls();
        let t0 = c.target();
        c.pan(10.0, 0.0, 100);
        let moved = c.target() - t0;
        // Dragging right moves the camera left: the scene follows the cursor.
        assert!(moved.dot(c.rotation.x_axis) < 0.0 && moved.dot(c.rotation.z_axis).abs() < 1e-12);
        let d = c.distance;
        c.dolly(100.0);
        assert!(c.distance < d);
        // However far a scroll goes, the pose stays finite.
        let mut far = c.clone();
        far.dolly(-1e300);
        assert_eq!(far.distance, MAX_DISTANCE);
        assert!(far.eye.is_finite() && far.target().is_finite());
        far.dolly(f64::NAN);
        assert!(far.distance.is_finite() && far.eye.is_finite());
        let eye = c.eye;
        c.fly(DVec3::new(0.0, 0.0, 1.0), 1.0);
        assert!(((c.eye - eye).dot(c.rotation.z_axis) - c.speed).abs() < 1e-9);
        c.set_fov_deg(60.0);
        assert!((c.fov_deg() - 60.0).abs() < 1e-9);
        c.set_fov_deg(1000.0);
        assert!((c.fov_deg() - 150.0).abs() < 1e-9);
    }
}
