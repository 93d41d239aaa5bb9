#import groups
#import batch
#import random

// A sparsity prior (Plenoxels') against the dust a field leaves where no training ray pins it
// down, such as behind surfaces from every camera: each step, `n_points` random points (in
// occupied cells of the occupancy grid where TRIES draws find one) join the kept samples
// after the rays' ones, so the field's passes evaluate and differentiate them with the rest.
// Their loss is
//   weight / n_points * sum_p (1 - exp(-sigma_p dt)),
// the opacity of a march step at each point: faint density loses it, solid surfaces (opacity
// near 1, gradient near 0) keep it, and the photometric loss holds what the images show.
// Passes: `reserve` (one invocation: the points' first sample is the kept count, which grows
// by the points that fit), `place` (the points), `grad` (after the field's forward: dL/dσ̂
// of each point, dL/d rgb 0). Mirrored by crates/wgnerf/src/cpu/sparsity.rs.

struct Sparsity {
    n_points: u32,
    capacity: u32, // samples the kept buffer holds
    res: u32,      // occupancy cells per side
    n_cells: u32,  // res^3, a power of two
    seed: u32,
    step: u32,
    dt: f32,       // the march step, world units: a point stands for one
    scale: f32,    // weight / n_points
    geo_stride: u32,
    sigma_col: u32,
    _p0: u32,
    _p1: u32,
}

override TRIES: u32;        // random draws per point looking for an occupied cell
override SALT_PRIOR: u32;
override SALT_PRIOR_OFFSET: u32;
// volume.wgsl's clamp of the exp activation's derivative.
override SIGMA_HAT_CLAMP: f32;

@group(0) @binding(0) var<uniform> prm: Sparsity;
@group(0) @binding(1) var<storage, read_write> kept_batch: Batch;
@group(0) @binding(2) var<storage, read> bits: array<u32>;               // occupied cells
@group(0) @binding(3) var<storage, read_write> placed: array<u32>;       // [first, count]
@group(0) @binding(4) var<storage, read_write> samples: array<vec4<f32>>; // (u, t), (dir, dt)
@group(0) @binding(5) var<storage, read> geo: array<f32>;
@group(0) @binding(6) var<storage, read_write> d_sigma: array<f32>;
@group(0) @binding(7) var<storage, read_write> d_rgb: array<vec4<f32>>;

@compute @workgroup_size(1)
fn reserve() {
    let first = min(kept_batch.n_samples, prm.capacity);
    let count = min(prm.n_points, prm.capacity - first);
    placed[0] = first;
    placed[1] = count;
    kept_batch.n_samples = first + count;
}

@compute @workgroup_size(64)
fn place(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let p = group_index(wid) * 64u + lid;
    if (p >= placed[1]) {
        return;
    }
    let last = prm.n_cells - 1u;
    var cell = 0u;
    // The first occupied cell drawn, else the last one drawn (an empty cell: a point then
    // only costs its evaluation).
    for (var j = 0u; j < TRIES; j++) {
        cell = hash3(prm.seed ^ SALT_PRIOR, prm.step, p * TRIES + j) & last;
        if ((bits[cell >> 5u] & (1u << (cell & 31u))) != 0u) {
            break;
        }
    }
    let u = point_in_cell(cell, prm.res, hash3(prm.seed ^ SALT_PRIOR_OFFSET, prm.step, p));
    let s = placed[0] + p;
    // No ray: t 0; the colour MLP's inputs need some unit direction.
    samples[2u * s] = vec4<f32>(u, 0.0);
    samples[2u * s + 1u] = vec4<f32>(0.0, 0.0, 1.0, prm.dt);
}

@compute @workgroup_size(64)
fn grad(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let p = group_index(wid) * 64u + lid;
    if (p >= placed[1]) {
        return;
    }
    let s = placed[0] + p;
    let sh = geo[s * prm.geo_stride + prm.sigma_col];
    let tau = exp(sh) * prm.dt;
    // d/dσ̂ (1 - exp(-σ dt)) = exp(-σ dt) dt dσ/dσ̂, the derivative's exponent clamped.
    d_sigma[s] = prm.scale * exp(-tau) * prm.dt * exp(clamp(sh, -SIGMA_HAT_CLAMP, SIGMA_HAT_CLAMP));
    d_rgb[s] = vec4<f32>(0.0);
}
