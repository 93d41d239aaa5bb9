//! Reference of `shaders/sparsity.wgsl`: the points exactly (integer hashes and exact f32),
//! the prior's loss and gradient in f64.

use crate::kernels::sparsity::SparsityGpu;
use crate::kernels::volume::Activation;
use crate::rng::{hash3, SALT_PRIOR, SALT_PRIOR_OFFSET};

use super::occupancy::{draw_occupied, point_in};

/// `reserve`: the points' first sample and how many fit behind `n_kept` kept samples.
pub fn reserve(prm: &SparsityGpu, n_kept: u32) -> (u32, u32) {
    let first = n_kept.min(prm.capacity);
    (first, prm.n_points.min(prm.capacity - first))
}

/// `place`: the unit position of each of `count` points (in the first occupied cell of its
/// draws, else the last one drawn).
pub fn points(prm: &SparsityGpu, bits: &[u32], count: u32) -> Vec<[f32; 3]> {
    let last = prm.n_cells - 1;
    (0..count)
        .map(|p| {
            let cell = draw_occupied(bits, prm.seed ^ SALT_PRIOR, prm.step, p, last);
            point_in(cell, prm.res, hash3(prm.seed ^ SALT_PRIOR_OFFSET, prm.step, p))
        })
        .collect()
}

/// The sample a point stands for: (u, t 0), (direction +z, dt).
pub fn sample(prm: &SparsityGpu, u: [f32; 3]) -> [[f32; 4]; 2] {
    [[u[0], u[1], u[2], 0.0], [0.0, 0.0, 1.0, prm.dt]]
}

/// The prior's loss over the points' density pre-activations.
pub fn loss(prm: &SparsityGpu, sigma_hat: &[f64]) -> f64 {
    let dt = prm.dt as f64;
    prm.scale as f64 * sigma_hat.iter().map(|&sh| 1.0 - (-sh.exp() * dt).exp()).sum::<f64>()
}

/// `grad`: dL/dσ̂ of each point, the exp's derivative clamped as the volume renderer's.
pub fn grad(prm: &SparsityGpu, sigma_hat: &[f64]) -> Vec<f64> {
    let dt = prm.dt as f64;
    sigma_hat
        .iter()
        .map(|&sh| {
            let d = super::volume::density_derivative(Activation::Exp, sh);
            prm.scale as f64 * (-sh.exp() * dt).exp() * dt * d
        })
        .collect()
}
