//! The occupancy grid's update on the CPU: densities at the update's points, splatted into
//! the cells.

use crate::kernels::occupancy::{Activation as OccActivation, OccupancyGpu};
use crate::models::ngp::field::FieldLayout;
use crate::models::ngp::GEO_FEATURES;

use crate::cpu::{fused_mlp, hash_grid, occupancy};

/// The density pre-activation σ̂ (column 0 of the density MLP) at unit positions `points`.
pub fn density_pre(field: &FieldLayout, params: &[f64], points: &[[f64; 3]]) -> Vec<f64> {
    let enc = hash_grid::forward(&field.grid, &params[field.range("hash_grid").span()], points);
    let (_, y) = fused_mlp::forward(&field.density, &params[field.range("density_mlp").span()], &enc);
    y.chunks(GEO_FEATURES as usize).map(|r| r[0]).collect()
}

/// The occupancy update of step `prm.step`: the new density of every cell and its mean,
/// from the old density and bits (the update's points are drawn from the old bits), each
/// cell's thickness taken over `prm.dt`.
pub fn occupancy_update(
    field: &FieldLayout,
    params: &[f64],
    prm: &OccupancyGpu,
    density: &[f32],
    bits: &[u32],
    mask: &[u32],
) -> (Vec<f64>, f64) {
    let pts = occupancy::points(prm, bits);
    let unit: Vec<[f64; 3]> = pts.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
    let cells: Vec<u32> = pts.iter().map(|p| p[3].to_bits()).collect();
    let pre: Vec<f32> = density_pre(field, params, &unit).iter().map(|&s| s as f32).collect();
    occupancy::update(density, &cells, &pre, mask, prm.dt, OccActivation::Exp)
}
