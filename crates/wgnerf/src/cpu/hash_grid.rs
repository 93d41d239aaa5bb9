//! Reference of `shaders/hash_grid.wgsl`. Parameters and gradients are the grid's own
//! `n_params` values (the shader's `offset` is the caller's business).

use crate::kernels::hash_grid::{HashGridLayout, HashLevel, FEATURES};

const PRIME_Y: u32 = 2654435761;
const PRIME_Z: u32 = 805459861;

/// The 8 corners of `p`'s cell in `level`: index of feature 0 in the grid's parameters and
/// trilinear weight.
pub fn corners(level: &HashLevel, p: [f64; 3]) -> [(usize, f64); 8] {
    let pos = p.map(|v| v.clamp(0.0, 1.0) * level.scale as f64 + 0.5);
    let low = pos.map(f64::floor);
    let frac = [0, 1, 2].map(|k| pos[k] - low[k]);
    std::array::from_fn(|c| {
        let bits = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
        let g = [0, 1, 2].map(|k| low[k] as u32 + bits[k] as u32);
        let idx = if level.dense {
            let res = level.resolution;
            g[0] + g[1] * res + g[2] * res * res
        } else {
            g[0] ^ g[1].wrapping_mul(PRIME_Y) ^ g[2].wrapping_mul(PRIME_Z)
        };
        let w: f64 = (0..3).map(|k| if bits[k] == 1 { frac[k] } else { 1.0 - frac[k] }).product();
        (level.offset as usize + (idx % level.entries) as usize * FEATURES as usize, w)
    })
}

/// Encodings `[point][level][feature]` of `points`.
pub fn forward(layout: &HashGridLayout, params: &[f64], points: &[[f64; 3]]) -> Vec<f64> {
    let f = FEATURES as usize;
    let mut out = Vec::with_capacity(points.len() * layout.n_outputs() as usize);
    for &p in points {
        for level in &layout.levels {
            let mut acc = [0.0; 2];
            for (e, w) in corners(level, p) {
                for (k, a) in acc.iter_mut().enumerate().take(f) {
                    *a += w * params[e + k];
                }
            }
            out.extend_from_slice(&acc);
        }
    }
    out
}

/// dL/dparams from dL/dencoding (`[point][level][feature]`), accumulated over all points.
pub fn backward(layout: &HashGridLayout, points: &[[f64; 3]], d_enc: &[f64]) -> Vec<f64> {
    let f = FEATURES as usize;
    let per_point = layout.n_outputs() as usize;
    let mut grad = vec![0.0; layout.n_params()];
    for (i, &p) in points.iter().enumerate() {
        for (l, level) in layout.levels.iter().enumerate() {
            let g = &d_enc[i * per_point + l * f..][..f];
            for (e, w) in corners(level, p) {
                for k in 0..f {
                    grad[e + k] += w * g[k];
                }
            }
        }
    }
    grad
}

/// dL/dpoint of each point from dL/dencoding (`[point][level][feature]`): zero along an axis
/// where the point lies outside the unit cube (the encoding clamps it there).
pub fn positions(
    layout: &HashGridLayout,
    params: &[f64],
    points: &[[f64; 3]],
    d_enc: &[f64],
) -> Vec<[f64; 3]> {
    let f = FEATURES as usize;
    let per_point = layout.n_outputs() as usize;
    points
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let mut dp = [0.0; 3];
            for (l, level) in layout.levels.iter().enumerate() {
                let g = &d_enc[i * per_point + l * f..][..f];
                let pos = p.map(|v| v.clamp(0.0, 1.0) * level.scale as f64 + 0.5);
                let frac = pos.map(|v| v - v.floor());
                for (c, (e, _)) in corners(level, p).into_iter().enumerate() {
                    let v: f64 = (0..f).map(|k| params[e + k] * g[k]).sum();
                    let w3: [f64; 3] =
                        std::array::from_fn(|k| if (c >> k) & 1 == 1 { frac[k] } else { 1.0 - frac[k] });
                    for (k, d) in dp.iter_mut().enumerate() {
                        let sign = if (c >> k) & 1 == 1 { 1.0 } else { -1.0 };
                        let others: f64 = (0..3).filter(|&j| j != k).map(|j| w3[j]).product();
                        *d += v * sign * others * level.scale as f64;
                    }
                }
            }
            std::array::from_fn(|k| if (0.0..=1.0).contains(&p[k]) { dp[k] } else { 0.0 })
        })
        .collect()
}
