// Weight gradients as a split-K reduction: dW[k][j] = sum_r x[r][k] * dz[r][j] over the
// chunk's samples r. `partial_sums` gives each workgroup a (layer, 32-row k block, 64-column
// j block, slice of 256 rows) task and writes that slice's sums to its own region: no atomics.
// `reduce` then adds the slices into the gradient (overwriting it in a step's first chunk).
// Needs the `chunk.wgsl` and `net.wgsl` preludes.

const KB: u32 = 32u;  // k rows per task, kept as KB/4 vec4 accumulators
const KQ: u32 = 8u;
const JB: u32 = 64u;  // j columns per task = invocations

struct Wgrad {
    n_slices: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

// One workgroup's share: inputs [k0, k_end) of `layer` (read from columns x_col.. of `x`,
// rows of x_stride floats), output columns j0 .. j0 + JB, rows of slice `slice`.
struct Task {
    layer: u32,
    k0: u32,
    j0: u32,
    slice: u32,
    x_col: u32,
    x_stride: u32,
    k_end: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> net: Net;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<uniform> wg: Wgrad;
@group(0) @binding(3) var<storage, read> tasks: array<Task>;
// The activation or the encoding buffer: each dispatch covers the tasks of one of them.
@group(0) @binding(4) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> dz: array<f32>;
@group(0) @binding(6) var<storage, read_write> partials: array<f32>; // [slice][param]
@group(0) @binding(7) var<storage, read_write> grad: array<f32>;

const RB: u32 = 32u;     // rows staged in workgroup memory at a time
const BLOCKS: u32 = 8u;  // blocks per slice: slices are RB * BLOCKS rows

var<workgroup> xs: array<vec4<f32>, RB * KQ>; // [row][k]

// Block b of the slice: its rows of inputs staged as vec4 (inputs start on a vec4 boundary;
// the vec4s past k_end hold neighbouring values whose sums are never written), then
// accumulated. Written as guarded calls, not a loop: a loop around barriers costs lavapipe
// half its speed.
fn block(
    b: u32,
    task: Task,
    row_end: u32,
    dz_col: u32,
    live: bool,
    t: u32,
    acc: ptr<function, array<vec4<f32>, KQ>>,
    bias: ptr<function, f32>,
) {
    let base = task.slice * RB * BLOCKS + b * RB;
    if (base < row_end) {
        let rows = min(RB, row_end - base);
        let x_step = task.x_stride / 4u;
        let x_col = task.x_col / 4u;
        for (var e = t; e < RB * KQ; e += JB) {
            let r = e / KQ;
            var v = vec4<f32>(0.0);
            if (r < rows) {
                v = x[(base + r) * x_step + x_col + e % KQ];
            }
            xs[e] = v;
        }
        workgroupBarrier();
        if (live) {
            let dz_step = net.dz_stride;
            for (var r = 0u; r < rows; r++) {
                let g = dz[(base + r) * dz_step + dz_col];
                let gv = vec4<f32>(g);
                for (var q = 0u; q < KQ; q++) {
                    (*acc)[q] = fma(gv, xs[r * KQ + q], (*acc)[q]);
                }
                *bias += g;
            }
        }
        workgroupBarrier();
    }
}

@compute @workgroup_size(JB)
fn partial_sums(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    let task = tasks[group_index(wid)];
    let l = net.layers[task.layer];
    let j = task.j0 + t;
    let live = j < l.out_dim;
    let row_end = min((task.slice + 1u) * RB * BLOCKS, chunk.n_samples);
    let dz_col = l.dz_off + j;
    var acc: array<vec4<f32>, KQ>;
    var bias = 0.0;
    block(0u, task, row_end, dz_col, live, t, &acc, &bias);
    block(1u, task, row_end, dz_col, live, t, &acc, &bias);
    block(2u, task, row_end, dz_col, live, t, &acc, &bias);
    block(3u, task, row_end, dz_col, live, t, &acc, &bias);
    block(4u, task, row_end, dz_col, live, t, &acc, &bias);
    block(5u, task, row_end, dz_col, live, t, &acc, &bias);
    block(6u, task, row_end, dz_col, live, t, &acc, &bias);
    block(7u, task, row_end, dz_col, live, t, &acc, &bias);
    if (!live) {
        return;
    }
    let dst = task.slice * net.n_params;
    for (var k = task.k0; k < task.k_end; k++) {
        partials[dst + l.w_off + k * l.out_dim + j] = acc[(k - task.k0) / 4u][(k - task.k0) % 4u];
    }
    if (task.k0 == 0u) {
        partials[dst + l.b_off + j] = bias;
    }
}

@compute @workgroup_size(256)
fn reduce(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    let p = group_index(wid) * 256u + t;
    if (p >= net.n_params) {
        return;
    }
    var sum = 0.0;
    for (var s = 0u; s < wg.n_slices; s++) {
        sum += partials[s * net.n_params + p];
    }
    if (chunk.index == 0u) {
        grad[p] = sum;
    } else {
        grad[p] += sum;
    }
}
