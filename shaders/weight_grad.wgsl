// Weight gradients as a split-K reduction: dW[k][j] = sum_r x[r][k] * dz[r][j] over the
// chunk's samples r. `partials` gives each workgroup a (layer, 32-row k block, 64-column j
// block, slice of rows) task and writes that slice's sums to its own region: no atomics.
// `reduce` then adds the slices into the gradient (overwriting it in a step's first chunk).
// Needs `net.wgsl` prepended.

const KB: u32 = 32u;  // k rows per task, kept as KB/4 vec4 accumulators
const KQ: u32 = 8u;
const JB: u32 = 64u;  // j columns per task = invocations
const RB: u32 = 32u;  // rows staged in workgroup memory at a time

struct Wgrad {
    slice_rows: u32,
    n_slices: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> net: Net;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<uniform> wg: Wgrad;
@group(0) @binding(3) var<storage, read> tasks: array<vec4<u32>>; // (layer, k0, j0, slice)
@group(0) @binding(4) var<storage, read> acts: array<f32>;
@group(0) @binding(5) var<storage, read> enc: array<f32>;
@group(0) @binding(6) var<storage, read> dz: array<f32>;
@group(0) @binding(7) var<storage, read_write> partials: array<f32>; // [slice][param]
@group(0) @binding(8) var<storage, read_write> grad: array<f32>;

var<workgroup> xs: array<vec4<f32>, RB * KQ>; // [row][k]

// Input k of layer l for sample s: the activation part, then the encoding part.
fn layer_input(l: Layer, s: u32, k: u32) -> f32 {
    if (k < l.x_acts_len) {
        return acts[s * net.acts_stride + l.x_acts_off + k];
    }
    return enc[s * net.enc_stride + l.x_enc_off + k - l.x_acts_len];
}

@compute @workgroup_size(JB)
fn partial_sums(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    let task = tasks[group_index(wid)];
    let l = net.layers[task.x];
    let k0 = task.y;
    let j = task.z + t;
    let in_range = j < l.out_dim;
    let row0 = task.w * wg.slice_rows;
    let row_end = min(row0 + wg.slice_rows, chunk.n_samples);
    var acc: array<vec4<f32>, KQ>;
    var bias = 0.0;
    for (var base = row0; base < row_end; base += RB) {
        for (var e = t; e < RB * KB; e += JB) {
            let r = e / KB;
            let kk = e % KB;
            let s = base + r;
            var v = 0.0;
            if (s < row_end && k0 + kk < l.in_dim) {
                v = layer_input(l, s, k0 + kk);
            }
            xs[r * KQ + kk / 4u][kk % 4u] = v;
        }
        workgroupBarrier();
        if (in_range) {
            let rows = min(RB, row_end - base);
            for (var r = 0u; r < rows; r++) {
                let g = dz[(base + r) * net.dz_stride + l.dz_off + j];
                let gv = vec4<f32>(g);
                for (var q = 0u; q < KQ; q++) {
                    acc[q] = fma(gv, xs[r * KQ + q], acc[q]);
                }
                bias += g;
            }
        }
        workgroupBarrier();
    }
    if (in_range) {
        let dst = task.w * net.n_params;
        for (var kk = 0u; kk < KB; kk++) {
            if (k0 + kk < l.in_dim) {
                partials[dst + l.w_off + (k0 + kk) * l.out_dim + j] = acc[kk / 4u][kk % 4u];
            }
        }
        if (k0 == 0u) {
            partials[dst + l.b_off + j] = bias;
        }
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
