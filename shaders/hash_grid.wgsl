#import groups
#import batch
#import grad_add

// Multiresolution hash-grid encoding (instant-ngp, Müller et al. 2022) with F = 2 features
// per entry. Level l has scale s_l = base * b^l - 1 and resolution ceil(s_l) + 1; a point p in
// [0,1]^3 sits at p * s_l + 0.5 in its grid and interpolates the 8 corners of its cell
// trilinearly. A level is DENSE (x + y res + z res^2) while res^3 fits the table, else HASHED
// (x ^ y * 2654435761 ^ z * 805459861); either index is taken modulo the level's entries.
// Parameters are `[level][entry][feature]` from `grid.offset` of the model's one `params`
// buffer; gradients sit at the same offset of `grad`.
//
// One invocation per (sample, level) pair: a workgroup takes GROUP_SAMPLES samples and walks
// their GROUP_SAMPLES * levels pairs sample-major, so neighbouring invocations write
// neighbouring encoding columns (coalesced) and spread their table reads over the levels.
// `backward` scatter-adds w_corner * d_enc into `grad` (`grad_add.wgsl`). `positions` (one
// invocation per sample, over its levels) writes dL/dp, the gradient of the encoding with
// respect to the point, for camera refinement: zero along an axis where p is clamped.

override GROUP_SAMPLES: u32 = 64u; // samples per workgroup (the host sizes dispatches by it)
const WG: u32 = 256u;
const F: u32 = 2u;
const MAX_LEVELS: u32 = 32u;
const PRIME_Y: u32 = 2654435761u;
const PRIME_Z: u32 = 805459861u;

struct Level {
    offset: u32,  // of the level's first parameter, relative to the grid's
    entries: u32, // table entries of the level (F parameters each)
    res: u32,     // grid resolution
    dense: u32,   // 1: dense index, 0: hashed
    scale: f32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

struct Grid {
    offset: u32, // of the grid's parameters in `params` (and gradients in `grad`)
    n_levels: u32,
    _p0: u32,
    _p1: u32,
    level: array<Level, MAX_LEVELS>,
}

// What `Io.count` covers (as `HashGridIo::gpu` on the host writes it; not the COUNT_* of
// dispatch_args.wgsl).
const IO_SAMPLES: u32 = 0u;
const IO_POINTS: u32 = 1u;

// Where a bind group reads and writes (element strides and columns of f32 rows).
struct Io {
    count: u32,      // IO_SAMPLES: batch.n_samples items, IO_POINTS: batch.n_points
    in_stride: u32,  // point i is points[in_first + i * in_stride].xyz
    in_first: u32,
    out_stride: u32, // enc[i * out_stride + out_col + l * F + f]
    out_col: u32,
    d_stride: u32,   // d_enc[i * d_stride + d_col + l * F + f]
    d_col: u32,
    _p0: u32,
}

@group(0) @binding(0) var<uniform> grid: Grid;
@group(0) @binding(1) var<uniform> io: Io;
@group(0) @binding(2) var<storage, read> batch: Batch;
@group(0) @binding(3) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> params: array<vec2<f32>>; // an entry's F = 2 features
@group(0) @binding(5) var<storage, read_write> enc: array<f32>;
@group(0) @binding(6) var<storage, read> d_enc: array<f32>;
@group(0) @binding(7) var<storage, read_write> grad: array<atomic<u32>>;
@group(0) @binding(8) var<storage, read_write> d_points: array<vec4<f32>>; // (dL/dp, 0)

fn n_items() -> u32 {
    if (io.count == IO_SAMPLES) {
        return batch.n_samples;
    }
    return batch.n_points; // IO_POINTS
}

// The cell of point i in level `lv`: its low corner and the position within it. Points are
// clamped to the unit cube so that rounding at the box's faces cannot leave the grid.
struct Cell {
    base: vec3<u32>,
    frac: vec3<f32>,
}

fn cell_of(i: u32, lv: Level) -> Cell {
    let p = clamp(points[io.in_first + i * io.in_stride].xyz, vec3<f32>(0.0), vec3<f32>(1.0));
    let pos = p * lv.scale + 0.5;
    let low = floor(pos);
    return Cell(vec3<u32>(low), pos - low);
}

// Corner `c` (bit k: +1 along axis k) of a cell: the index in `grad` of its feature 0 (its
// entry in `params` is e / F) and its trilinear weight.
struct Corner {
    e: u32,
    w: f32,
}

fn corner(lv: Level, cell: Cell, c: u32) -> Corner {
    let bits = vec3<u32>(c, c >> 1u, c >> 2u) & vec3<u32>(1u);
    let g = cell.base + bits;
    var idx = g.x ^ (g.y * PRIME_Y) ^ (g.z * PRIME_Z);
    if (lv.dense != 0u) {
        idx = g.x + (g.y + g.z * lv.res) * lv.res;
    }
    let w3 = select(1.0 - cell.frac, cell.frac, bits == vec3<u32>(1u));
    return Corner(grid.offset + lv.offset + (idx % lv.entries) * F, w3.x * w3.y * w3.z);
}

@compute @workgroup_size(WG)
fn forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let first = group_index(wid) * GROUP_SAMPLES;
    let n = n_items();
    let levels = grid.n_levels;
    for (var item = lid; item < GROUP_SAMPLES * levels; item += WG) {
        let i = first + item / levels;
        if (i >= n) {
            break;
        }
        let l = item % levels;
        let lv = grid.level[l];
        let cell = cell_of(i, lv);
        var acc = vec2<f32>(0.0);
        for (var c = 0u; c < 8u; c++) {
            let k = corner(lv, cell, c);
            acc += k.w * params[k.e / F];
        }
        let o = i * io.out_stride + io.out_col + l * F;
        enc[o] = acc.x;
        enc[o + 1u] = acc.y;
    }
}

// dL/d(item i's level-l features).
fn d_enc_at(i: u32, l: u32) -> vec2<f32> {
    let o = i * io.d_stride + io.d_col + l * F;
    return vec2<f32>(d_enc[o], d_enc[o + 1u]);
}

@compute @workgroup_size(WG)
fn backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let first = group_index(wid) * GROUP_SAMPLES;
    let n = n_items();
    let levels = grid.n_levels;
    for (var item = lid; item < GROUP_SAMPLES * levels; item += WG) {
        let i = first + item / levels;
        if (i >= n) {
            break;
        }
        let l = item % levels;
        let g = d_enc_at(i, l);
        // Zero gradients (dropped rays, empty space) cost no atomics.
        if (all(g == vec2<f32>(0.0))) {
            continue;
        }
        let lv = grid.level[l];
        let cell = cell_of(i, lv);
        for (var c = 0u; c < 8u; c++) {
            let k = corner(lv, cell, c);
            if (k.w != 0.0) {
                add_grad(k.e, k.w * g.x);
                add_grad(k.e + 1u, k.w * g.y);
            }
        }
    }
}

@compute @workgroup_size(WG)
fn positions(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * WG + lid;
    if (i >= n_items()) {
        return;
    }
    let p = points[io.in_first + i * io.in_stride].xyz;
    let inside = vec3<f32>(p >= vec3<f32>(0.0) & p <= vec3<f32>(1.0));
    var dp = vec3<f32>(0.0);
    for (var l = 0u; l < grid.n_levels; l++) {
        let g = d_enc_at(i, l);
        if (all(g == vec2<f32>(0.0))) {
            continue;
        }
        let lv = grid.level[l];
        let cell = cell_of(i, lv);
        for (var c = 0u; c < 8u; c++) {
            let k = corner(lv, cell, c);
            let bits = vec3<u32>(c, c >> 1u, c >> 2u) & vec3<u32>(1u);
            let one = bits == vec3<u32>(1u);
            // The weight's factors along each axis, and their derivatives in the cell's frame.
            let w3 = select(1.0 - cell.frac, cell.frac, one);
            let dw = select(vec3<f32>(-1.0), vec3<f32>(1.0), one);
            let v = dot(params[k.e / F], g);
            dp += v * dw * vec3<f32>(w3.y * w3.z, w3.x * w3.z, w3.x * w3.y) * lv.scale;
        }
    }
    d_points[i] = vec4<f32>(dp * inside, 0.0);
}
