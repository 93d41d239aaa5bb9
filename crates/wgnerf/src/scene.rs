//! The built-in scene: a few shaded solids ray-traced on the CPU into RGBA views (alpha is
//! pixel coverage from 3×3 supersampling), so training needs no files at all.

use glam::DVec3;

use crate::camera::Camera;
use crate::dataset::{Dataset, Image, View};
use crate::rng::SplitMix64;

enum Shape {
    Sphere { center: DVec3, radius: f64 },
    Box { center: DVec3, half: DVec3 },
}

struct Solid {
    shape: Shape,
    /// Albedo at the solid's lowest and highest z, blended linearly in between.
    low: DVec3,
    high: DVec3,
    z_range: (f64, f64),
}

/// Settings of the built-in scene's views (`Default`, then assign fields).
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub struct SceneViews {
    /// Pixels across every view.
    pub width: u32,
    /// Pixels down every view.
    pub height: u32,
    /// Training views, scattered over the upper hemisphere.
    pub train: usize,
    /// Held-out views, scattered likewise.
    pub val: usize,
    /// Test views, on a circle at 30 degrees of elevation.
    pub test: usize,
}

impl SceneViews {
    /// `train`, `val` and `test` views of `width` × `height` pixels.
    pub fn new(width: u32, height: u32, train: usize, val: usize, test: usize) -> Self {
        SceneViews { width, height, train, val, test }
    }
}

impl Default for SceneViews {
    fn default() -> Self {
        SceneViews { width: 64, height: 64, train: 60, val: 6, test: 24 }
    }
}

/// Distance of every camera from the scene's centre.
pub const CAMERA_RADIUS: f64 = 4.0;
/// Near bound of the seed model's samples (the solids lie within 1.5 of the centre).
pub const NEAR: f32 = 2.5;
/// Far bound of the seed model's samples.
pub const FAR: f32 = 5.5;

fn solids() -> Vec<Solid> {
    vec![
        Solid {
            shape: Shape::Sphere { center: DVec3::new(0.25, 0.2, 0.05), radius: 0.55 },
            low: DVec3::new(0.85, 0.25, 0.1),
            high: DVec3::new(0.95, 0.75, 0.2),
            z_range: (-0.5, 0.6),
        },
        Solid {
            shape: Shape::Box { center: DVec3::new(-0.45, -0.35, -0.3), half: DVec3::new(0.35, 0.3, 0.3) },
            low: DVec3::new(0.1, 0.25, 0.7),
            high: DVec3::new(0.3, 0.6, 0.9),
            z_range: (-0.6, 0.0),
        },
        Solid {
            shape: Shape::Sphere { center: DVec3::new(-0.3, 0.55, -0.35), radius: 0.25 },
            low: DVec3::new(0.15, 0.6, 0.2),
            high: DVec3::new(0.5, 0.85, 0.3),
            z_range: (-0.6, -0.1),
        },
    ]
}

/// Nearest hit in front of `o` along unit `d`: distance and normal.
fn hit(shape: &Shape, o: DVec3, d: DVec3) -> Option<(f64, DVec3)> {
    match *shape {
        Shape::Sphere { center, radius } => {
            let oc = o - center;
            let b = oc.dot(d);
            let disc = b * b - (oc.length_squared() - radius * radius);
            if disc < 0.0 {
                return None;
            }
            let t = -b - disc.sqrt();
            (t > 1e-6).then(|| (t, (o + t * d - center) / radius))
        }
        Shape::Box { center, half } => {
            let inv = d.recip();
            let t0 = (center - half - o) * inv;
            let t1 = (center + half - o) * inv;
            let tmin = t0.min(t1);
            let tmax = t0.max(t1);
            let enter = tmin.max_element();
            let exit = tmax.min_element();
            if enter > exit || enter <= 1e-6 {
                return None;
            }
            let p = (o + enter * d - center) / half;
            let a = p.abs();
            let n = if a.x >= a.y && a.x >= a.z {
                DVec3::new(p.x.signum(), 0.0, 0.0)
            } else if a.y >= a.z {
                DVec3::new(0.0, p.y.signum(), 0.0)
            } else {
                DVec3::new(0.0, 0.0, p.z.signum())
            };
            Some((enter, n))
        }
    }
}

/// The colour seen along a ray, or `None` for the (transparent) background.
fn trace(solids: &[Solid], o: DVec3, d: DVec3) -> Option<DVec3> {
    let light = DVec3::new(0.4, -0.3, 0.85).normalize();
    let (t, n, s) = solids
        .iter()
        .filter_map(|s| hit(&s.shape, o, d).map(|(t, n)| (t, n, s)))
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    let p = o + t * d;
    let f = ((p.z - s.z_range.0) / (s.z_range.1 - s.z_range.0)).clamp(0.0, 1.0);
    let albedo = s.low.lerp(s.high, f);
    Some(albedo * (0.4 + 0.6 * n.dot(light).max(0.0)))
}

/// Value noise in [0, 1] at `p` (hashed lattice values, smoothly interpolated).
fn noise(p: DVec3) -> f64 {
    let cell = p.floor();
    let f = p - cell;
    let s = f * f * (DVec3::splat(3.0) - 2.0 * f);
    let at = |dx: i64, dy: i64, dz: i64| {
        let (x, y, z) = (cell.x as i64 + dx, cell.y as i64 + dy, cell.z as i64 + dz);
        let h = (x.wrapping_mul(73_856_093) ^ y.wrapping_mul(19_349_663) ^ z.wrapping_mul(83_492_791)) as u64;
        (SplitMix64::new(h).next_u64() >> 11) as f64 / (1u64 << 53) as f64
    };
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let x00 = lerp(at(0, 0, 0), at(1, 0, 0), s.x);
    let x10 = lerp(at(0, 1, 0), at(1, 1, 0), s.x);
    let x01 = lerp(at(0, 0, 1), at(1, 0, 1), s.x);
    let x11 = lerp(at(0, 1, 1), at(1, 1, 1), s.x);
    lerp(lerp(x00, x10, s.y), lerp(x01, x11, s.y), s.z)
}

/// The built-in solids with a texture of their own, inside a textured room (a box 6 wide whose
/// inside walls every ray ends on): what a real capture of an object in a room looks like to
/// the pipeline, opaque and with features enough for SIFT.
fn trace_capture(solids: &[Solid], o: DVec3, d: DVec3) -> DVec3 {
    let light = DVec3::new(0.4, -0.3, 0.85).normalize();
    let detail = |p: DVec3| (0.45 + 0.55 * noise(p * 9.0)) * (0.75 + 0.25 * noise(p * 31.0));
    if let Some((t, n, s)) = solids
        .iter()
        .filter_map(|s| hit(&s.shape, o, d).map(|(t, n)| (t, n, s)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
    {
        let p = o + t * d;
        let f = ((p.z - s.z_range.0) / (s.z_range.1 - s.z_range.0)).clamp(0.0, 1.0);
        return s.low.lerp(s.high, f) * detail(p) * (0.4 + 0.6 * n.dot(light).max(0.0));
    }
    // The room's walls, from inside: where the ray leaves the box.
    let half = DVec3::splat(ROOM_HALF);
    let exit = ((half - o) / d).max((-half - o) / d).min_element();
    let p = o + exit * d;
    let tile = ((p.x * 2.0).floor() + (p.y * 2.0).floor() + (p.z * 2.0).floor()).rem_euclid(2.0);
    let base = DVec3::new(0.55, 0.5, 0.45).lerp(DVec3::new(0.3, 0.35, 0.45), tile);
    base * detail(p * 0.7)
}

/// Half the side of the capture scene's room.
pub const ROOM_HALF: f64 = 3.0;

/// `frames` opaque views of the built-in solids in a textured room (`trace_capture`), from
/// cameras on an arc at `radius` from the centre, a third of a turn in all, rising and falling
/// between 10 and 40 degrees up as a hand-held camera does, each looking at the centre: a
/// video's frames, for the capture pipeline's tests.
pub fn capture(frames: usize, width: u32, height: u32, radius: f64) -> Vec<View> {
    let solids = solids();
    let focal = 0.5 * width as f64 / (30f64.to_radians()).tan();
    (0..frames)
        .map(|i| {
            let az = -0.6 + 2.1 * i as f64 / frames.max(2).saturating_sub(1) as f64;
            let el = (25.0 + 15.0 * (i as f64 * 0.7).sin()).to_radians();
            let eye = DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * radius;
            let camera = Camera::look_at(eye, DVec3::ZERO, DVec3::Z, focal, width, height);
            let o = camera.origin();
            let mut rgba = Vec::with_capacity(camera.pixel_count() as usize * 4);
            for py in 0..height {
                for px in 0..width {
                    let mut sum = DVec3::ZERO;
                    for (sx, sy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                        let u = (px as f64 + sx - camera.cx) / camera.fx;
                        let v = (py as f64 + sy - camera.cy) / camera.fy;
                        let d = camera.c2w.transform_vector3(DVec3::new(u, v, 1.0)).normalize();
                        sum += trace_capture(&solids, o, d);
                    }
                    let c = sum / 4.0;
                    let q = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
                    rgba.extend_from_slice(&[q(c.x), q(c.y), q(c.z), 255]);
                }
            }
            let image = Some(Image { width, height, rgba });
            View { name: format!("frame_{i:04}"), camera, image }
        })
        .collect()
}

/// One RGBA view with 3×3 supersampling (straight alpha: colour of the covered part).
pub fn render_view(cam: &Camera) -> Image {
    let solids = solids();
    let mut rgba = Vec::with_capacity(cam.pixel_count() as usize * 4);
    let o = cam.origin();
    for py in 0..cam.height {
        for px in 0..cam.width {
            let mut sum = DVec3::ZERO;
            let mut covered = 0;
            for sy in 0..3 {
                for sx in 0..3 {
                    let u = (px as f64 + (sx as f64 + 0.5) / 3.0 - cam.cx) / cam.fx;
                    let v = (py as f64 + (sy as f64 + 0.5) / 3.0 - cam.cy) / cam.fy;
                    let d = cam.c2w.transform_vector3(DVec3::new(u, v, 1.0)).normalize();
                    if let Some(c) = trace(&solids, o, d) {
                        sum += c;
                        covered += 1;
                    }
                }
            }
            let color = if covered > 0 { sum / covered as f64 } else { DVec3::ONE };
            let q = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
            rgba.extend_from_slice(&[q(color.x), q(color.y), q(color.z), q(covered as f64 / 9.0)]);
        }
    }
    Image { width: cam.width, height: cam.height, rgba }
}

fn camera_at(azimuth: f64, elevation: f64, views: &SceneViews) -> Camera {
    let eye = DVec3::new(elevation.cos() * azimuth.cos(), elevation.cos() * azimuth.sin(), elevation.sin())
        * CAMERA_RADIUS;
    // A field of view of about 40 degrees, as in the NeRF-synthetic scenes.
    let focal = 0.5 * views.width as f64 / (20f64.to_radians()).tan();
    Camera::look_at(eye, DVec3::ZERO, DVec3::Z, focal, views.width, views.height)
}

/// The built-in scene: training and validation views scattered over the upper hemisphere
/// (seeded, so always the same), test poses on a circle at 30 degrees of elevation.
pub fn builtin(views: SceneViews) -> Dataset {
    let mut rng = SplitMix64::new(2020);
    let mut scattered = |n: usize, prefix: &str| -> Vec<View> {
        (0..n)
            .map(|i| {
                let az = rng.range(0.0, std::f64::consts::TAU);
                let el = rng.range(0.05, 1.0).asin();
                let camera = camera_at(az, el, &views);
                let image = Some(render_view(&camera));
                View { name: format!("{prefix}_{i:04}"), camera, image }
            })
            .collect()
    };
    let train = scattered(views.train, "0_train");
    let val = scattered(views.val, "1_val");
    let test = (0..views.test)
        .map(|i| {
            let az = i as f64 / views.test.max(1) as f64 * std::f64::consts::TAU;
            let camera = camera_at(az, 30f64.to_radians(), &views);
            let image = Some(render_view(&camera));
            View { name: format!("2_test_{i:04}"), camera, image }
        })
        .collect();
    Dataset {
        source: "builtin".into(),
        train,
        val,
        test,
        near: NEAR,
        far: FAR,
        bounds_from: "built-in scene".into(),
        scene_box: Some(crate::dataset::Aabb { lo: [-1.0; 3], hi: [1.0; 3] }),
        foreground_box: None,
        unbounded: false,
        warnings: vec![],
        downscale: 1,
    }
}

/// Training settings for the built-in scene: the seed's network at half width, fewer samples
/// and rays per step, so that the default run takes minutes on a CPU rasterizer.
pub fn training_config() -> crate::models::seed::config::TrainConfig {
    let mut c = crate::models::seed::config::TrainConfig::default();
    c.net.hidden = 64;
    c.batch_rays = 1024;
    c.samples = 24;
    c.near = NEAR;
    c.far = FAR;
    c
}

/// The built-in scene's schedule: 300 steps (about 3½ minutes on lavapipe with 2 cores), an
/// evaluation every 100.
pub fn schedule() -> crate::schedule::Schedule {
    crate::schedule::Schedule {
        steps: 300,
        eval_every: 100,
        log_every: 25,
        final_eval: true,
        max_seconds: None,
    }
}

/// The ngp model for the built-in scene: instant-ngp's configuration with a hash table and
/// finest level that suit 64×64 views, and an occupancy grid of 64³ cells (`train` refits the
/// finest level, the levels and the march step to the views: [`crate::NgpConfig::fit_to_views`]).
pub fn ngp_config() -> crate::models::ngp::NgpConfig {
    let mut c = crate::models::ngp::NgpConfig::default();
    c.grid.log2_table = 16;
    c.grid.levels = 12;
    c.grid.finest_resolution = 512;
    c.occupancy_res = 64;
    c.samples_per_step = 1 << 15;
    c
}

/// The ngp model's schedule on the built-in scene: 400 steps, an evaluation every 100.
pub fn ngp_schedule() -> crate::schedule::Schedule {
    crate::schedule::Schedule {
        steps: 400,
        eval_every: 100,
        log_every: 25,
        final_eval: true,
        max_seconds: None,
    }
}
