//! The camera-path editor's model: keyframes (pose, field of view, time), a smooth path
//! through them (positions on a Catmull-Rom spline, rotations by slerp, the field of view
//! linearly), and its frames as cameras: the preview shows them and the saved nerfstudio
//! camera path holds them, so `render --camera-path` renders what the preview showed.

use wgnerf::glam::{DMat4, DQuat, DVec3};
use wgnerf::Camera;

use super::controls::Controls;

/// Seconds between a new keyframe and the one before it.
const KEY_GAP: f64 = 2.0;

#[derive(Clone, Debug, PartialEq)]
pub struct Keyframe {
    pub eye: DVec3,
    /// Camera-to-world rotation, OpenCV axes.
    pub rotation: DQuat,
    /// Vertical field of view, degrees.
    pub fov_deg: f64,
    /// Seconds from the path's start.
    pub time: f64,
}

#[derive(Clone, Debug, Default)]
pub struct CameraPath {
    /// In time order.
    pub keys: Vec<Keyframe>,
}

impl CameraPath {
    /// Adds the view of `controls` as a keyframe, `KEY_GAP` after the last.
    pub fn add(&mut self, controls: &Controls) {
        let time = self.keys.last().map_or(0.0, |k| k.time + KEY_GAP);
        self.keys.push(Keyframe {
            eye: controls.eye,
            rotation: DQuat::from_mat3(&controls.rotation),
            fov_deg: controls.fov_deg(),
            time,
        });
    }

    /// Deletes keyframe `i`.
    pub fn delete(&mut self, i: usize) {
        if i < self.keys.len() {
            self.keys.remove(i);
        }
    }

    /// Swaps keyframe `i` with the next one, keeping the times where they were.
    pub fn move_down(&mut self, i: usize) {
        if i + 1 < self.keys.len() {
            let (a, b) = (self.keys[i].time, self.keys[i + 1].time);
            self.keys.swap(i, i + 1);
            self.keys[i].time = a;
            self.keys[i + 1].time = b;
        }
    }

    /// Sets keyframe `i`'s time (kept between its neighbours', at least 1 ms from each).
    pub fn retime(&mut self, i: usize, time: f64) {
        let lo = if i == 0 { 0.0 } else { self.keys[i - 1].time + 1e-3 };
        let hi = self.keys.get(i + 1).map_or(f64::INFINITY, |k| k.time - 1e-3);
        if let Some(k) = self.keys.get_mut(i) {
            k.time = time.clamp(lo, hi.max(lo));
        }
    }

    /// The path's length in seconds.
    pub fn duration(&self) -> f64 {
        self.keys.last().map_or(0.0, |k| k.time)
    }

    /// The pose and field of view at `t` seconds (clamped to the path), or `None` without keys.
    pub fn at(&self, t: f64) -> Option<(DVec3, DQuat, f64)> {
        let keys = &self.keys;
        let last = keys.len().checked_sub(1)?;
        let t = t.clamp(keys[0].time, keys[last].time);
        let i = keys.iter().rposition(|k| k.time <= t).unwrap_or(0).min(last.saturating_sub(1));
        if last == 0 {
            let k = &keys[0];
            return Some((k.eye, k.rotation, k.fov_deg));
        }
        let (k1, k2) = (&keys[i], &keys[i + 1]);
        let u = ((t - k1.time) / (k2.time - k1.time)).clamp(0.0, 1.0);
        let p0 = keys[i.saturating_sub(1)].eye;
        let p3 = keys[(i + 2).min(last)].eye;
        let eye = catmull_rom(p0, k1.eye, k2.eye, p3, u);
        let q2 = if k1.rotation.dot(k2.rotation) < 0.0 { -k2.rotation } else { k2.rotation };
        let rotation = k1.rotation.slerp(q2, u).normalize();
        Some((eye, rotation, k1.fov_deg + (k2.fov_deg - k1.fov_deg) * u))
    }

    /// The camera at `t` seconds, `width` × `height`: square pixels, centred principal
    /// point, as a nerfstudio camera path renders.
    pub fn camera_at(&self, t: f64, width: u32, height: u32) -> Option<Camera> {
        let (eye, rotation, fov) = self.at(t)?;
        let focal = 0.5 * height as f64 / (0.5 * fov.to_radians()).tan();
        Some(Camera::centred(DMat4::from_rotation_translation(rotation, eye), focal, width, height))
    }

    /// Every frame at `fps` from the first keyframe to the last, both included.
    pub fn frames(&self, fps: f64, width: u32, height: u32) -> Vec<Camera> {
        if self.keys.is_empty() {
            return Vec::new();
        }
        let (t0, t1) = (self.keys[0].time, self.duration());
        let n = ((t1 - t0) * fps).round() as usize + 1;
        (0..n)
            .filter_map(|i| {
                let t = if n == 1 { t0 } else { t0 + (t1 - t0) * i as f64 / (n - 1) as f64 };
                self.camera_at(t, width, height)
            })
            .collect()
    }
}

/// The uniform Catmull-Rom spline through p1 (u = 0) and p2 (u = 1).
fn catmull_rom(p0: DVec3, p1: DVec3, p2: DVec3, p3: DVec3, u: f64) -> DVec3 {
    let (u2, u3) = (u * u, u * u * u);
    0.5 * (2.0 * p1
        + (p2 - p0) * u
        + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * u2
        + (3.0 * p1 - p0 - 3.0 * p2 + p3) * u3)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path() -> CameraPath {
        let mut p = CameraPath::default();
        for (i, eye) in [DVec3::new(0.0, -4.0, 1.0), DVec3::new(4.0, 0.0, 1.5), DVec3::new(0.0, 4.0, 0.5)]
            .iter()
            .enumerate()
        {
            let cam = Camera::look_at(*eye, DVec3::ZERO, DVec3::Z, 80.0 + 20.0 * i as f64, 100, 100);
            p.add(&Controls::from_camera(&cam, DVec3::ZERO, DVec3::Z));
        }
        p
    }

    #[test]
    fn the_path_passes_through_its_keyframes_smoothly() {
        let p = path();
        for k in &p.keys {
            let (eye, q, fov) = p.at(k.time).unwrap();
            assert!(
                (eye - k.eye).length() < 1e-9
                    && q.dot(k.rotation).abs() > 1.0 - 1e-9
                    && (fov - k.fov_deg).abs() < 1e-9
            );
        }
        // No jump across a keyframe: positions just before and after are close.
        let (a, _, _) = p.at(p.keys[1].time - 1e-6).unwrap();
        let (b, _, _) = p.at(p.keys[1].time + 1e-6).unwrap();
        assert!((a - b).length() < 1e-4);
        let frames = p.frames(10.0, 64, 48);
        assert_eq!(frames.len(), 41);
        assert!(frames
            .iter()
            .all(|c| wgnerf::camera::orthonormal_error(wgnerf::glam::DMat3::from_mat4(c.c2w)) < 1e-9));
    }

    #[test]
    fn editing_keeps_times_in_order() {
        let mut p = path();
        let times: Vec<f64> = p.keys.iter().map(|k| k.time).collect();
        let first = p.keys[0].eye;
        p.move_down(0);
        assert_eq!(p.keys[1].eye, first);
        assert_eq!(p.keys.iter().map(|k| k.time).collect::<Vec<_>>(), times);
        p.retime(1, 100.0);
        assert!(p.keys[1].time < p.keys[2].time);
        p.delete(0);
        assert_eq!(p.keys.len(), 2);
    }

    #[test]
    fn a_saved_path_reads_back_as_the_frames_previewed() {
        let p = path();
        let frames = p.frames(5.0, 80, 60);
        let dir = std::env::temp_dir().join(format!("wgnerf-path-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("camera_path.json");
        wgnerf::camera_path::write_camera_path(&file, &frames).unwrap();
        let back = wgnerf::camera_path::read_camera_path(&file).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(back.len(), frames.len());
        for (a, b) in back.iter().zip(&frames) {
            assert!((a.c2w - b.c2w).to_cols_array().iter().all(|v| v.abs() < 1e-9));
            assert!((a.fx - b.fx).abs() < 1e-6 && (a.fy - b.fy).abs() < 1e-6);
            assert_eq!((a.cx, a.cy, a.width, a.height), (b.cx, b.cy, b.width, b.height));
        }
    }
}
