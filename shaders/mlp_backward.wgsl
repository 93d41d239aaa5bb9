// Fused MLP backward: one workgroup carries TILE samples from the loss gradients of
// (sigma, rgb) back to every layer's pre-activation gradient, which it writes for the
// weight-gradient pass. Same layout as mlp_forward.wgsl: invocation k owns input neuron k,
// the output gradients of the layer sit in workgroup memory as [row][TILE], and row k of the
// weights is read once per workgroup. ReLU masks come from the stored forward activations.
// Needs the `chunk.wgsl` and `net.wgsl` preludes.

override HIDDEN: u32 = 128u;
override TILE_ROWS: u32 = 161u;
const TILE: u32 = 32u;
const TQ: u32 = 8u;

@group(0) @binding(0) var<uniform> net: Net;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<storage, read> params: array<f32>;
@group(0) @binding(3) var<storage, read> acts: array<f32>;
@group(0) @binding(4) var<storage, read> out: array<vec4<f32>>;   // (sigma, rgb) after activation
@group(0) @binding(5) var<storage, read> d_out: array<vec4<f32>>; // dL/d(sigma, rgb)
@group(0) @binding(6) var<storage, read_write> dz: array<f32>;

var<workgroup> tile: array<vec4<f32>, TILE_ROWS * TQ>;
var<workgroup> heads: array<vec4<f32>, TILE>; // (dz_sigma, dz_rgb)

// sum_j W[k][j] * tile[j][*] over the layer's outputs j (row k of W is contiguous).
fn matvec_t(l: Layer, k: u32) -> array<vec4<f32>, TQ> {
    var acc: array<vec4<f32>, TQ>;
    var w_idx = l.w_off + k * l.out_dim;
    var t_idx = 0u;
    for (var o = 0u; o < l.out_dim; o++) {
        let w = vec4<f32>(params[w_idx]);
        for (var q = 0u; q < TQ; q++) {
            acc[q] = fma(w, tile[t_idx + q], acc[q]);
        }
        w_idx += 1u;
        t_idx += TQ;
    }
    return acc;
}

// Zero the gradient where the forward ReLU output of neuron k was not positive.
fn relu_mask(g: array<vec4<f32>, TQ>, k: u32, act_col: u32, first: u32) -> array<vec4<f32>, TQ> {
    var m = g;
    // Uniforms read once into registers: lavapipe reloads them inside loops otherwise.
    let n = chunk.n_samples;
    let stride = net.acts_stride;
    for (var r = 0u; r < TILE; r++) {
        let s = first + r;
        var y = 0.0;
        if (s < n) {
            y = acts[s * stride + act_col + k];
        }
        if (!(y > 0.0)) {
            m[r / 4u][r % 4u] = 0.0;
        }
    }
    return m;
}

fn store(g: array<vec4<f32>, TQ>, k: u32, dz_col: u32, first: u32) {
    for (var q = 0u; q < TQ; q++) {
        tile[k * TQ + q] = g[q];
    }
    let n = chunk.n_samples;
    let stride = net.dz_stride;
    for (var r = 0u; r < TILE; r++) {
        let s = first + r;
        if (s < n) {
            dz[s * stride + dz_col + k] = g[r / 4u][r % 4u];
        }
    }
}

// From the gradient of trunk layer i's pre-activation (in the tile) to that of layer i - 1,
// if the network has layer i; a skip layer's encoding rows need no gradient. Written out as
// guarded calls rather than a loop: a loop around barriers costs lavapipe half its speed.
fn trunk_layer_back(i: u32, k: u32, first: u32) {
    if (i < net.depth) {
        let below = net.layers[i - 1u];
        let g = relu_mask(matvec_t(net.layers[i], k), k, below.act_off, first);
        workgroupBarrier();
        store(g, k, below.dz_off, first);
        workgroupBarrier();
    }
}

@compute @workgroup_size(HIDDEN)
fn backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) k: u32) {
    let first = group_index(wid) * TILE;
    let depth = net.depth;
    let l_sigma = net.layers[depth];
    let l_feat = net.layers[depth + 1u];
    let l_dir = net.layers[depth + 2u];
    let l_rgb = net.layers[depth + 3u];

    // Heads: sigma = relu(z), rgb = sigmoid(z).
    for (var r = k; r < TILE; r += HIDDEN) {
        let s = first + r;
        var g = vec4<f32>(0.0);
        if (s < chunk.n_samples) {
            let o = out[s];
            let d = d_out[s];
            g = vec4<f32>(select(0.0, d.x, o.x > 0.0), d.yzw * o.yzw * (1.0 - o.yzw));
            dz[s * net.dz_stride + l_sigma.dz_off] = g.x;
            for (var c = 0u; c < 3u; c++) {
                dz[s * net.dz_stride + l_rgb.dz_off + c] = g[c + 1u];
            }
        }
        heads[r] = g;
        for (var c = 0u; c < 3u; c++) {
            tile[c * TQ + r / 4u][r % 4u] = g[c + 1u];
        }
    }
    workgroupBarrier();

    // Direction layer (input of rgb).
    var g_dir: array<vec4<f32>, TQ>;
    if (k < l_dir.out_dim) {
        g_dir = relu_mask(matvec_t(l_rgb, k), k, l_dir.act_off, first);
    }
    workgroupBarrier();
    if (k < l_dir.out_dim) {
        store(g_dir, k, l_dir.dz_off, first);
    }
    workgroupBarrier();

    // Feature layer (linear; the first HIDDEN inputs of the direction layer).
    let g_feat = matvec_t(l_dir, k);
    workgroupBarrier();
    store(g_feat, k, l_feat.dz_off, first);
    workgroupBarrier();

    // Last trunk layer feeds both feat and sigma.
    var g = matvec_t(l_feat, k);
    let w_sigma = params[l_sigma.w_off + k];
    for (var r = 0u; r < TILE; r++) {
        g[r / 4u][r % 4u] = fma(w_sigma, heads[r].x, g[r / 4u][r % 4u]);
    }
    let l_last = net.layers[depth - 1u];
    g = relu_mask(g, k, l_last.act_off, first);
    workgroupBarrier();
    store(g, k, l_last.dz_off, first);
    workgroupBarrier();

    // The rest of the trunk, top down.
    trunk_layer_back(15u, k, first);
    trunk_layer_back(14u, k, first);
    trunk_layer_back(13u, k, first);
    trunk_layer_back(12u, k, first);
    trunk_layer_back(11u, k, first);
    trunk_layer_back(10u, k, first);
    trunk_layer_back(9u, k, first);
    trunk_layer_back(8u, k, first);
    trunk_layer_back(7u, k, first);
    trunk_layer_back(6u, k, first);
    trunk_layer_back(5u, k, first);
    trunk_layer_back(4u, k, first);
    trunk_layer_back(3u, k, first);
    trunk_layer_back(2u, k, first);
    trunk_layer_back(1u, k, first);
}
