//! Vanilla NeRF's compositing over the seed's stratified samples, forward and backward: the
//! reference step's (`volume.wgsl` with ReLU density and no early termination on the GPU).

use super::rays::Rays;

/// Vanilla NeRF's last bin, so that a ray ends opaque wherever it has density (mirrors
/// `stratified.wgsl`'s, checked by the shader tests).
pub const FAR_DELTA: f64 = 1e10;

fn delta(rays: &Rays, ray: usize, s: usize, n: usize) -> f64 {
    let t = &rays.ts[ray * n..][..n];
    if s + 1 < n {
        (t[s + 1] - t[s]) * rays.norms[ray]
    } else {
        FAR_DELTA * rays.norms[ray]
    }
}

/// Colour with opacity `(r, g, b, a)` and expected depth of each ray.
pub fn forward(rays: &Rays, field: &[[f64; 4]], background: f64) -> (Vec<[f64; 4]>, Vec<f64>) {
    let n = rays.ts.len() / rays.len().max(1);
    let mut colors = Vec::new();
    let mut depths = Vec::new();
    for r in 0..rays.len() {
        let (mut trans, mut rgb, mut opacity, mut z) = (1.0, [0.0; 3], 0.0, 0.0);
        for s in 0..n {
            let f = field[r * n + s];
            let tau = f[0] * delta(rays, r, s, n);
            let w = trans * -(-tau).exp_m1();
            for c in 0..3 {
                rgb[c] += w * f[c + 1];
            }
            opacity += w;
            z += w * rays.ts[r * n + s];
            trans *= (-tau).exp();
        }
        let c = rgb.map(|v| v + (1.0 - opacity) * background);
        colors.push([c[0], c[1], c[2], opacity]);
        depths.push(z);
    }
    (colors, depths)
}

/// dL/d(sigma, rgb) of every sample from dL/dC of every ray (by the same recurrence as the
/// shader; the tests check it against finite differences of `forward`).
pub fn backward(
    rays: &Rays,
    field: &[[f64; 4]],
    colors: &[[f64; 4]],
    d_color: &[[f64; 3]],
    background: f64,
) -> Vec<[f64; 4]> {
    let n = rays.ts.len() / rays.len().max(1);
    let mut d_field = vec![[0.0; 4]; field.len()];
    for r in 0..rays.len() {
        let c = colors[r];
        let fg = [0, 1, 2].map(|k| c[k] - (1.0 - c[3]) * background);
        let g = d_color[r];
        let (mut trans, mut prefix_rgb, mut prefix_w) = (1.0, [0.0; 3], 0.0);
        for s in 0..n {
            let f = field[r * n + s];
            let dl = delta(rays, r, s, n);
            let tau = f[0] * dl;
            let w = trans * -(-tau).exp_m1();
            let next = trans * (-tau).exp();
            for k in 0..3 {
                prefix_rgb[k] += w * f[k + 1];
            }
            prefix_w += w;
            // Nothing lies behind the last sample (exactly, not as total - prefix).
            let last = s + 1 == n;
            let behind_w = if last { 0.0 } else { c[3] - prefix_w };
            let d_tau: f64 = (0..3)
                .map(|k| {
                    let behind = if last { 0.0 } else { fg[k] - prefix_rgb[k] };
                    g[k] * (next * f[k + 1] - behind - background * (next - behind_w))
                })
                .sum();
            d_field[r * n + s] = [d_tau * dl, w * g[0], w * g[1], w * g[2]];
            trans = next;
        }
    }
    d_field
}
