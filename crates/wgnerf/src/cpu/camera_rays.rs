//! Reference of `shaders/camera_rays.wgsl`.

use super::rays::{train_pixel, Rays};
use crate::camera::Camera;

/// The `sub` × `sub` rays of pixel (px, py), through the centres of a grid over it.
fn push(rays: &mut Rays, cam: &Camera, px: u32, py: u32, sub: u32) {
    for j in 0..sub * sub {
        let at = |c: u32| (c as f64 + 0.5) / sub as f64;
        let d = cam.direction_at(px as f64 + at(j % sub), py as f64 + at(j / sub));
        rays.origins.push(cam.origin().to_array());
        rays.dirs.push(d.to_array());
        rays.norms.push(d.length());
    }
}

/// Training rays of pixels `first..first + n_pixels` of a step, `sub`² a pixel (no sample
/// depths), and the pixels' straight RGBA targets.
pub fn train(
    cameras: &[Camera],
    images: &[&[u8]],
    image: Option<u32>,
    key: u32,
    (first, n_pixels): (u32, u32),
    sub: u32,
) -> (Rays, Vec<[f64; 4]>) {
    let mut rays = Rays::default();
    let mut targets = Vec::new();
    for g in first..first + n_pixels {
        let (img, px, py) = train_pixel(g, cameras, image, key);
        let cam = &cameras[img as usize];
        push(&mut rays, cam, px, py, sub);
        rays.images.resize(rays.len(), img);
        let o = ((py * cam.width + px) * 4) as usize;
        let p = &images[img as usize][o..o + 4];
        targets.push([0, 1, 2, 3].map(|c| p[c] as f64 / 255.0));
    }
    (rays, targets)
}

/// Rays through `pixels` (row-major indices) of `cam`, `sub`² a pixel.
pub fn render(cam: &Camera, pixels: &[u32], sub: u32) -> Rays {
    let mut rays = Rays::default();
    for &p in pixels {
        push(&mut rays, cam, p % cam.width, p / cam.width, sub);
    }
    rays
}
