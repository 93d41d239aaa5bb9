//! Reference of `shaders/stratified.wgsl`.

use crate::cpu::composite::FAR_DELTA;
use crate::kernels::stratified::StratifiedGpu;

/// Ray `r`'s packed samples `(x, t), (u, dt)` for rays in `camera_rays.wgsl`'s layout (two
/// vec4 a ray) of a batch starting at ray `first_ray` of its step: depths in bins of z-depth
/// over `[near, far]` (jittered, else midpoints), t and dt along the unit direction.
pub fn place(prm: &StratifiedGpu, rays: &[[f32; 4]], r: usize, first_ray: u32) -> Vec<[[f64; 4]; 2]> {
    let (od, d) = (rays[2 * r].map(|v| v as f64), rays[2 * r + 1].map(|v| v as f64));
    let (near, far, n) = (prm.near as f64, prm.far as f64, prm.n_samples);
    let g = first_ray + r as u32;
    let off = |s: u32| match prm.jitter {
        0 => 0.5,
        _ => crate::rng::jitter(prm.seed, prm.step, g, s, n) as f64,
    };
    let z = |s: u32| near + (far - near) / n as f64 * (s as f64 + off(s));
    (0..n)
        .map(|s| {
            let dz = if s + 1 < n { z(s + 1) - z(s) } else { FAR_DELTA };
            let norm = od[3];
            [
                [od[0] + z(s) * d[0], od[1] + z(s) * d[1], od[2] + z(s) * d[2], z(s) * norm],
                [d[0] / norm, d[1] / norm, d[2] / norm, dz * norm],
            ]
        })
        .collect()
}
