//! Every WGSL kernel against its CPU reference on fresh random inputs, outputs poisoned
//! beforehand; backward passes also against finite differences. One module per kernel.

mod adam;
mod appearance;
mod camera_rays;
mod dispatch_args;
mod frequency_encoding;
mod fused_mlp;
mod hash_grid;
mod march;
mod matmul;
mod occupancy;
mod poses;
mod rounds;
mod sparsity;
mod spherical_harmonics;
mod stratified;
mod view_tiles;
mod visibility;
mod volume;

use glam::DVec3;
use wgnerf::camera::Camera;
use wgnerf::rng::SplitMix64;

/// A camera on a sphere of radius 3.5–4.5 looking near the origin.
pub fn random_camera(rng: &mut SplitMix64, width: u32, height: u32) -> Camera {
    let theta = rng.range(0.0, std::f64::consts::TAU);
    let z = rng.range(-0.8, 0.8);
    let r = rng.range(3.5, 4.5);
    let eye = DVec3::new((1.0 - z * z).sqrt() * theta.cos(), (1.0 - z * z).sqrt() * theta.sin(), z) * r;
    let target = DVec3::new(rng.range(-0.2, 0.2), rng.range(-0.2, 0.2), rng.range(-0.2, 0.2));
    let mut cam = Camera::look_at(eye, target, DVec3::Z, rng.range(0.8, 1.5) * width as f64, width, height);
    cam.cx += rng.range(-2.0, 2.0);
    cam.cy += rng.range(-2.0, 2.0);
    cam.fy = cam.fx * rng.range(0.95, 1.05);
    cam
}

/// Random rays and sorted sample depths, as `cpu::rays` produces them.
pub fn random_rays(rng: &mut SplitMix64, n_rays: usize, n_samples: usize) -> wgnerf::cpu::rays::Rays {
    let mut rays = wgnerf::cpu::rays::Rays::default();
    for _ in 0..n_rays {
        let o = [0; 3].map(|_| rng.range(-4.0, 4.0) as f32 as f64);
        let d = [0; 3].map(|_| rng.range(-1.2, 1.2) as f32 as f64);
        rays.origins.push(o);
        rays.dirs.push(d);
        rays.norms.push((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() as f32 as f64);
        let (near, far) = (rng.range(0.5, 2.5), rng.range(4.0, 6.5));
        let span = (far - near) / n_samples as f64;
        for s in 0..n_samples {
            rays.ts.push((near + span * (s as f64 + rng.next_f64())) as f32 as f64);
        }
    }
    rays
}

/// The GPU layout of `Rays`: (o, |d|), (d, 0) per ray.
pub fn rays_gpu(rays: &wgnerf::cpu::rays::Rays) -> Vec<f32> {
    (0..rays.len())
        .flat_map(|i| {
            let (o, d) = (rays.origins[i], rays.dirs[i]);
            [o[0], o[1], o[2], rays.norms[i], d[0], d[1], d[2], 0.0]
        })
        .map(|v| v as f32)
        .collect()
}
