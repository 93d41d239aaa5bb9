//! Reference of `shaders/occupancy.wgsl`: the points exactly (integer hashes and exact f32),
//! the update in f64.

use crate::kernels::occupancy::{Activation, OccupancyGpu, DECAY, MAX_THRESHOLD, TRIES};
use crate::rng::{hash3, pcg, SALT_GRID_OCCUPIED, SALT_GRID_POINT};

fn occupied(bits: &[u32], c: u32) -> bool {
    bits[(c >> 5) as usize] & (1 << (c & 31)) != 0
}

/// `random.wgsl`'s `cell_offset`.
fn offset(h: u32) -> f32 {
    (h & 0xffff) as f32 * (1.0 / 65536.0)
}

/// The first occupied cell of point `p`'s `TRIES` draws (`hash3(key, step, p TRIES + j) &
/// last`), else the last one drawn: `occupancy.wgsl`'s and `sparsity.wgsl`'s loop.
pub fn draw_occupied(bits: &[u32], key: u32, step: u32, p: u32, last: u32) -> u32 {
    let mut cell = 0;
    for j in 0..TRIES {
        cell = hash3(key, step, p * TRIES + j) & last;
        if occupied(bits, cell) {
            break;
        }
    }
    cell
}

/// The unit position of a point in cell `cell` of a `res`³ grid, its offsets from hash `r`:
/// `random.wgsl`'s `point_in_cell`.
pub fn point_in(cell: u32, res: u32, r: u32) -> [f32; 3] {
    let xyz = [cell % res, (cell / res) % res, cell / (res * res)];
    let off = [offset(r), offset(r >> 16), offset(pcg(r))];
    [0, 1, 2].map(|a| (xyz[a] as f32 + off[a]) * (1.0 / res as f32))
}

/// `write_points`: (unit position, cell index bits) of each of the update's points.
pub fn points(prm: &OccupancyGpu, bits: &[u32]) -> Vec<[f32; 4]> {
    let last = prm.n_cells - 1;
    (0..prm.n_points)
        .map(|p| {
            let h = hash3(prm.seed ^ SALT_GRID_POINT, prm.step, p);
            let mut cell = p;
            if prm.all_cells == 0 {
                cell = h & last;
                if p >= prm.n_uniform {
                    cell = draw_occupied(bits, prm.seed ^ SALT_GRID_OCCUPIED, prm.step, p, last);
                }
            }
            let u = point_in(cell, prm.res, pcg(h));
            [u[0], u[1], u[2], f32::from_bits(cell)]
        })
        .collect()
}

pub fn activate(s: f64, activation: Activation) -> f64 {
    match activation {
        Activation::Exp => s.exp(),
        Activation::Relu => s.max(0.0),
    }
}

/// `splat` + `decay` + `mean`: the new density of every cell and its mean, from the old
/// density, the points' cells and their density pre-activations.
pub fn update(
    density: &[f32],
    cells: &[u32],
    pre: &[f32],
    mask: &[u32],
    dt: f32,
    activation: Activation,
) -> (Vec<f64>, f64) {
    let mut fresh = vec![0.0f64; density.len()];
    for (&c, &s) in cells.iter().zip(pre) {
        let v = activate(s as f64, activation) * dt as f64;
        fresh[c as usize] = fresh[c as usize].max(v);
    }
    let out: Vec<f64> = (0..density.len())
        .map(|c| if occupied(mask, c as u32) { fresh[c].max(density[c] as f64 * DECAY as f64) } else { 0.0 })
        .collect();
    let mean = out.iter().sum::<f64>() / out.len() as f64;
    (out, mean)
}

/// The occupancy threshold for a mean density.
pub fn threshold(mean: f32) -> f32 {
    MAX_THRESHOLD.min(mean)
}

/// `write_bits`: cell c occupied when density[c] > threshold.
pub fn bits(density: &[f32], threshold: f32) -> Vec<u32> {
    let mut words = vec![0u32; density.len().div_ceil(32)];
    for (c, &d) in density.iter().enumerate() {
        if d > threshold {
            words[c / 32] |= 1 << (c % 32);
        }
    }
    words
}
