// Fused MLP forward, in the spirit of tiny-cuda-nn's fully fused MLP: one workgroup runs the
// whole network on TILE samples. Invocation j owns neuron j of every layer and keeps that
// neuron's TILE outputs in registers; the layer input sits in workgroup memory as
// [row][TILE], so each inner step reads one weight (each weight once per workgroup) against
// TILE broadcast activations. Needs the `chunk.wgsl` and `net.wgsl` preludes.

override HIDDEN: u32 = 128u;    // invocations per workgroup = trunk width
override TILE_ROWS: u32 = 161u; // HIDDEN + widest encoding
const TILE: u32 = 32u;
const TQ: u32 = 8u; // TILE / 4: the tile is stored as vec4 columns

@group(0) @binding(0) var<uniform> net: Net;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<storage, read> params: array<f32>;
@group(0) @binding(3) var<storage, read> enc: array<f32>;
@group(0) @binding(4) var<storage, read_write> acts: array<f32>; // every layer's output
@group(0) @binding(5) var<storage, read_write> out: array<vec4<f32>>; // (sigma, r, g, b)

var<workgroup> tile: array<vec4<f32>, TILE_ROWS * TQ>;
var<workgroup> heads: array<vec4<f32>, TILE>;

// Neuron j's outputs of the tile starting at sample `first`, kept in `acts` (column act_col + j)
// for the backward pass.
fn keep_acts(acc: array<vec4<f32>, TQ>, j: u32, act_col: u32, first: u32) {
    let n = chunk.n_samples;
    let stride = net.acts_stride;
    for (var r = 0u; r < TILE; r++) {
        let s = first + r;
        if (s < n) {
            acts[s * stride + act_col + j] = acc[r / 4u][r % 4u];
        }
    }
}

// bias[j] + sum_k W[k][j] * tile[in_row + k][*]
fn matvec(l: Layer, j: u32) -> array<vec4<f32>, TQ> {
    var acc: array<vec4<f32>, TQ>;
    let b = vec4<f32>(params[l.b_off + j]);
    for (var q = 0u; q < TQ; q++) {
        acc[q] = b;
    }
    var w_idx = l.w_off + j;
    var t_idx = l.in_row * TQ;
    for (var k = 0u; k < l.in_dim; k++) {
        let w = vec4<f32>(params[w_idx]);
        for (var q = 0u; q < TQ; q++) {
            acc[q] = fma(w, tile[t_idx + q], acc[q]);
        }
        w_idx += l.out_dim;
        t_idx += TQ;
    }
    return acc;
}

fn relu(acc: array<vec4<f32>, TQ>) -> array<vec4<f32>, TQ> {
    var r: array<vec4<f32>, TQ>;
    for (var q = 0u; q < TQ; q++) {
        r[q] = max(acc[q], vec4<f32>(0.0));
    }
    return r;
}

// Sample r of a narrow head: bias[c] + sum_k W[k][c] * tile[in_row + k][r].
fn head_dot(l: Layer, r: u32, c: u32) -> f32 {
    var z = params[l.b_off + c];
    for (var k = 0u; k < l.in_dim; k++) {
        z = fma(params[l.w_off + k * l.out_dim + c], tile[(l.in_row + k) * TQ + r / 4u][r % 4u], z);
    }
    return z;
}

// Encoding columns [col, col + len) of the tile's samples into tile rows HIDDEN.. (coalesced
// reads along the encoding row).
fn load_enc(first: u32, col: u32, len: u32, lid: u32) {
    // Uniforms read once into registers: lavapipe reloads them inside loops otherwise.
    let n = chunk.n_samples;
    let stride = net.enc_stride;
    for (var i = lid; i < len * TILE; i += HIDDEN) {
        let r = i / len;
        let k = i % len;
        let s = first + r;
        var v = 0.0;
        if (s < n) {
            v = enc[s * stride + col + k];
        }
        tile[(HIDDEN + k) * TQ + r / 4u][r % 4u] = v;
    }
}

// Neuron j's outputs into tile row j and, when training, into the activation buffer.
fn store(acc: array<vec4<f32>, TQ>, j: u32, act_col: u32, first: u32) {
    for (var q = 0u; q < TQ; q++) {
        tile[j * TQ + q] = acc[q];
    }
    keep_acts(acc, j, act_col, first);
}

// Trunk layer i, if the network has it. The trunk is written out as sixteen guarded calls
// rather than a loop: a loop around barriers costs lavapipe half its speed.
fn trunk_layer(i: u32, j: u32, first: u32) {
    if (i < net.depth) {
        let l = net.layers[i];
        let y = relu(matvec(l, j));
        workgroupBarrier();
        store(y, j, l.act_off, first);
        workgroupBarrier();
    }
}

@compute @workgroup_size(HIDDEN)
fn forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) j: u32) {
    let first = group_index(wid) * TILE;
    let depth = net.depth;
    load_enc(first, 0u, net.pos_dim, j);
    workgroupBarrier();
    trunk_layer(0u, j, first);
    trunk_layer(1u, j, first);
    trunk_layer(2u, j, first);
    trunk_layer(3u, j, first);
    trunk_layer(4u, j, first);
    trunk_layer(5u, j, first);
    trunk_layer(6u, j, first);
    trunk_layer(7u, j, first);
    trunk_layer(8u, j, first);
    trunk_layer(9u, j, first);
    trunk_layer(10u, j, first);
    trunk_layer(11u, j, first);
    trunk_layer(12u, j, first);
    trunk_layer(13u, j, first);
    trunk_layer(14u, j, first);
    trunk_layer(15u, j, first);
    let l_sigma = net.layers[depth];
    for (var r = j; r < TILE; r += HIDDEN) {
        heads[r].x = max(head_dot(l_sigma, r, 0u), 0.0);
    }
    let l_feat = net.layers[depth + 1u];
    let feat = matvec(l_feat, j);
    workgroupBarrier();
    store(feat, j, l_feat.act_off, first);
    load_enc(first, net.dir_off, net.dir_dim, j);
    workgroupBarrier();
    let l_dir = net.layers[depth + 2u];
    var h_dir: array<vec4<f32>, TQ>;
    if (j < l_dir.out_dim) {
        h_dir = relu(matvec(l_dir, j));
    }
    workgroupBarrier();
    if (j < l_dir.out_dim) {
        store(h_dir, j, l_dir.act_off, first);
    }
    workgroupBarrier();
    let l_rgb = net.layers[depth + 3u];
    for (var r = j; r < TILE; r += HIDDEN) {
        var o = heads[r];
        for (var c = 0u; c < 3u; c++) {
            o[c + 1u] = 1.0 / (1.0 + exp(-head_dot(l_rgb, r, c)));
        }
        let s = first + r;
        if (s < chunk.n_samples) {
            out[s] = o;
        }
    }
}
