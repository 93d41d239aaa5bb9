#import groups
#import batch

// The seed field's encodings over packed samples, one invocation per sample: the position
// (xyz of the sample's first vec4) frequency-encoded into row i of `pos` (`pos_stride`
// floats, zeros past the encoding), and the unit direction (xyz of its second vec4) into
// columns `dir_col..dir_end` of row i of `dir` (`dir_stride` floats; zeros past the
// encoding), beside the features the density MLP writes there for the colour MLP. The
// encoding of v is [v, sin(2^k v), cos(2^k v)] for k < N (k-major, as in the reference);
// arguments are range-reduced before sin/cos because GPU sin/cos are only specified to be
// accurate near [-pi, pi].

struct FrequencyEncoding {
    pos_freqs: u32,
    dir_freqs: u32,
    pos_stride: u32,
    dir_stride: u32,
    dir_col: u32,
    dir_end: u32,
    _p0: u32,
    _p1: u32,
}

const TWO_PI_HI: f32 = 6.28125;              // exact in f32, so k * TWO_PI_HI is exact
const TWO_PI_LO: f32 = 0.0019353071795864769; // 2 pi - TWO_PI_HI
const INV_TWO_PI: f32 = 0.15915494309189535;

fn reduce_angle(a: f32) -> f32 {
    let n = round(a * INV_TWO_PI);
    return (a - n * TWO_PI_HI) - n * TWO_PI_LO;
}

// Column `col` (< 3 + 6 freqs) of the encoding of `v`.
fn frequency(v: vec3<f32>, freqs: u32, col: u32) -> f32 {
    if (col < 3u) {
        return v[col];
    }
    let j = col - 3u;
    let cosine = j >= 3u * freqs;
    let m = select(j, j - 3u * freqs, cosine);
    let a = reduce_angle(v[m % 3u] * f32(1u << (m / 3u)));
    return select(sin(a), cos(a), cosine);
}

@group(0) @binding(0) var<uniform> prm: FrequencyEncoding;
@group(0) @binding(1) var<storage, read> batch: Batch;
@group(0) @binding(2) var<storage, read> samples: array<vec4<f32>>; // (x, t), (dir, dt)
@group(0) @binding(3) var<storage, read_write> pos: array<f32>;
@group(0) @binding(4) var<storage, read_write> dir: array<f32>;

@compute @workgroup_size(64)
fn encode(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * 64u + lid;
    if (i >= batch.n_samples) {
        return;
    }
    let x = samples[2u * i].xyz;
    let base = i * prm.pos_stride;
    let pos_dim = 3u + 6u * prm.pos_freqs;
    for (var c = 0u; c < pos_dim; c++) {
        pos[base + c] = frequency(x, prm.pos_freqs, c);
    }
    for (var c = pos_dim; c < prm.pos_stride; c++) {
        pos[base + c] = 0.0;
    }
    let u = samples[2u * i + 1u].xyz;
    let row = i * prm.dir_stride + prm.dir_col;
    let dir_dim = 3u + 6u * prm.dir_freqs;
    for (var c = 0u; c < dir_dim; c++) {
        dir[row + c] = frequency(u, prm.dir_freqs, c);
    }
    for (var c = dir_dim; c < prm.dir_end - prm.dir_col; c++) {
        dir[row + c] = 0.0;
    }
}
