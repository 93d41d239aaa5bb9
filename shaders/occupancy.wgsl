#import groups
#import batch
#import random

// Occupancy-grid update (instant-ngp's estimator) over res^3 cells, cell x + y res + z res^2 of
// the scene cube. `write_points` picks the points to evaluate: every cell during warm-up, else
// n_uniform random cells then as many drawn among the occupied ones (TRIES random cells, the
// first occupied kept, else the last), one random point in each. The integrator evaluates the
// density pre-activation there; `splat` keeps the max of sigma * dt per cell, `decay` sets
// density = max(that, DECAY * density) (0 where no training camera looks) and sums per
// workgroup, `mean` finishes the mean in a fixed order, `write_bits` marks density > min(
// MAX_THRESHOLD, mean).

struct Occupancy {
    res: u32,
    n_cells: u32,   // res^3, a multiple of 256
    n_points: u32,  // points of this update
    n_uniform: u32, // of which drawn uniformly; the rest among the occupied cells
    seed: u32,
    step: u32,
    all_cells: u32, // warm-up: point p lies in cell p
    dt: f32,        // density is optical thickness sigma * dt (a 1024th of the diagonal)
}

struct FieldLayout {
    col: u32,    // column of the density pre-activation
    stride: u32, // floats per row of `field`
    first: u32,  // the splat's chunk: field row p holds point first + p
    _p0: u32,
}

override ACTIVATION: u32;      // 0: sigma = exp(s), 1: sigma = max(s, 0)
override DECAY: f32;           // per update
override TRIES: u32;           // random draws per point looking for an occupied cell
override MAX_THRESHOLD: f32;   // occupied: density > min(MAX_THRESHOLD, mean)
override SALT_POINT: u32;
override SALT_OCCUPIED: u32;

@group(0) @binding(0) var<uniform> prm: Occupancy;
@group(0) @binding(1) var<uniform> fl: FieldLayout;
@group(0) @binding(2) var<storage, read_write> batch: Batch;
@group(0) @binding(3) var<storage, read_write> points: array<vec4<f32>>; // (u.xyz, cell bits)
@group(0) @binding(4) var<storage, read> field: array<f32>;
@group(0) @binding(5) var<storage, read_write> tmp: array<atomic<u32>>; // max per cell, as bits
@group(0) @binding(6) var<storage, read_write> density: array<f32>;
@group(0) @binding(7) var<storage, read> mask: array<u32>;
@group(0) @binding(8) var<storage, read_write> bits: array<u32>;
// [0] mean, [1] threshold, [2 + g] the sum of workgroup g's cells.
@group(0) @binding(9) var<storage, read_write> stats: array<f32>;

var<workgroup> part: array<f32, 256>;
var<workgroup> words: array<atomic<u32>, 8>;

@compute @workgroup_size(256)
fn write_points(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let p = group_index(wid) * 256u + lid;
    if (p == 0u) {
        batch.n_points = prm.n_points;
    }
    if (p >= prm.n_points) {
        return;
    }
    let h = hash3(prm.seed ^ SALT_POINT, prm.step, p);
    let last = prm.n_cells - 1u; // n_cells is a power of two
    var cell = p;
    if (prm.all_cells == 0u) {
        cell = h & last;
        if (p >= prm.n_uniform) {
            for (var j = 0u; j < TRIES; j++) {
                cell = hash3(prm.seed ^ SALT_OCCUPIED, prm.step, p * TRIES + j) & last;
                if ((bits[cell >> 5u] & (1u << (cell & 31u))) != 0u) {
                    break;
                }
            }
        }
    }
    points[p] = vec4<f32>(point_in_cell(cell, prm.res, pcg(h)), bitcast<f32>(cell));
}

@compute @workgroup_size(256)
fn splat(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let p = group_index(wid) * 256u + lid;
    if (p >= batch.n_points) {
        return;
    }
    let cell = bitcast<u32>(points[fl.first + p].w);
    let s = field[p * fl.stride + fl.col];
    var sigma = max(s, 0.0);
    if (ACTIVATION == 0u) {
        sigma = exp(s);
    }
    let thickness = sigma * prm.dt;
    // A NaN (a diverged field, reported by the loss) must not poison the grid's mean.
    if (!(thickness >= 0.0)) {
        return;
    }
    // Non-negative floats order like their bit patterns.
    atomicMax(&tmp[cell], bitcast<u32>(thickness));
}

fn reduce_part(lid: u32) {
    for (var s = 128u; s > 0u; s >>= 1u) {
        if (lid < s) {
            part[lid] += part[lid + s];
        }
        workgroupBarrier();
    }
}

@compute @workgroup_size(256)
fn decay(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let g = group_index(wid);
    let c = g * 256u + lid;
    var d = 0.0;
    if (c < prm.n_cells) {
        let fresh = bitcast<f32>(atomicExchange(&tmp[c], 0u)); // cleared for the next update
        if ((mask[c >> 5u] & (1u << (c & 31u))) != 0u) {
            d = max(fresh, density[c] * DECAY);
        }
        density[c] = d;
    }
    part[lid] = d;
    workgroupBarrier();
    reduce_part(lid);
    if (lid == 0u) {
        stats[2u + g] = part[0];
    }
}

@compute @workgroup_size(256)
fn mean(@builtin(local_invocation_index) lid: u32) {
    var s = 0.0;
    for (var i = lid; i < prm.n_cells / 256u; i += 256u) {
        s += stats[2u + i];
    }
    part[lid] = s;
    workgroupBarrier();
    reduce_part(lid);
    if (lid == 0u) {
        let m = part[0] / f32(prm.n_cells);
        stats[0] = m;
        stats[1] = min(MAX_THRESHOLD, m);
    }
}

@compute @workgroup_size(256)
fn write_bits(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let g = group_index(wid);
    let c = g * 256u + lid;
    if (lid < 8u) {
        atomicStore(&words[lid], 0u);
    }
    workgroupBarrier();
    if (c < prm.n_cells && density[c] > stats[1]) {
        atomicOr(&words[lid >> 5u], 1u << (lid & 31u));
    }
    workgroupBarrier();
    if (lid < 8u && c < prm.n_cells) {
        bits[g * 8u + lid] = atomicLoad(&words[lid]);
    }
}
