//! The seed's training rays and sample depths, as the reference step takes them: the pixels
//! `camera_rays.wgsl` draws, `stratified.wgsl`'s depths (jittered; bin midpoints for renders).

use crate::camera::Camera;
use crate::rng;

/// How a step's rays are sampled.
#[derive(Clone, Copy, Debug)]
pub struct Sampling {
    pub near: f64,
    pub far: f64,
    pub n_samples: u32,
    pub seed: u32,
    pub step: u32,
}

/// Rays of a chunk: origin, unnormalised direction, its norm, and the sample depths.
#[derive(Clone, Debug, Default)]
pub struct Rays {
    pub origins: Vec<[f64; 3]>,
    pub dirs: Vec<[f64; 3]>,
    pub norms: Vec<f64>,
    /// `[ray][sample]`, flattened.
    pub ts: Vec<f64>,
    /// The training image of each ray, where they are training rays (`camera_rays::train`;
    /// the GPU's in the w of a ray's second vec4), else empty (0 there).
    pub images: Vec<u32>,
}

impl Rays {
    fn push(&mut self, cam: &Camera, px: u32, py: u32, smp: &Sampling, global_ray: Option<u32>) {
        let d = cam.direction(px, py);
        self.origins.push(cam.origin().to_array());
        self.dirs.push(d.to_array());
        self.norms.push(d.length());
        let n = smp.n_samples;
        let span = (smp.far - smp.near) / n as f64;
        for s in 0..n {
            let off = match global_ray {
                Some(g) => rng::jitter(smp.seed, smp.step, g, s, n) as f64,
                None => 0.5,
            };
            self.ts.push(smp.near + span * (s as f64 + off));
        }
    }

    pub fn len(&self) -> usize {
        self.norms.len()
    }

    pub fn is_empty(&self) -> bool {
        self.norms.is_empty()
    }
}

/// The pixel (image, x, y) that global ray `g` of a training step draws.
pub fn train_pixel(g: u32, cameras: &[Camera], image: Option<u32>, key: u32) -> (u32, u32, u32) {
    let pixels = cameras[0].pixels();
    let (img, pix) = match image {
        Some(img) => (img, rng::draw(g, pixels, key)),
        None => {
            let q = rng::draw(g, pixels * cameras.len() as u32, key);
            (q / pixels, q % pixels)
        }
    };
    let w = cameras[img as usize].width;
    (img, pix % w, pix / w)
}

/// Training rays `ray_offset .. ray_offset + n_rays` of a step; returns the rays and their
/// targets composited on grey level `background`.
#[allow(clippy::too_many_arguments)]
pub fn train_rays(
    cameras: &[Camera],
    images: &[&[u8]],
    smp: &Sampling,
    image: Option<u32>,
    key: u32,
    ray_offset: u32,
    n_rays: u32,
    background: f64,
) -> (Rays, Vec<[f64; 3]>) {
    let mut rays = Rays::default();
    let mut targets = Vec::new();
    for i in 0..n_rays {
        let g = ray_offset + i;
        let (img, px, py) = train_pixel(g, cameras, image, key);
        let cam = &cameras[img as usize];
        rays.push(cam, px, py, smp, Some(g));
        let o = ((py * cam.width + px) * 4) as usize;
        let p = &images[img as usize][o..o + 4];
        let a = p[3] as f64 / 255.0;
        targets.push([0, 1, 2].map(|c| p[c] as f64 / 255.0 * a + (1.0 - a) * background));
    }
    (rays, targets)
}

/// `eval_rays`: pixels `first .. first + n` of `cam` in row-major order, bin midpoints.
pub fn eval_rays(cam: &Camera, smp: &Sampling, first: u32, n: u32) -> Rays {
    let mut rays = Rays::default();
    for p in first..first + n {
        rays.push(cam, p % cam.width, p / cam.width, smp, None);
    }
    rays
}
