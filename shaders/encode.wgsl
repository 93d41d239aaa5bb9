// Positional encoding, one invocation per sample: x = o + t d and the unit direction, each
// mapped to [v, sin(2^k v), cos(2^k v)] for k < N (k-major, as in the reference), into the
// encoding row [pos | 0.. | dir | 0..]. Arguments are range-reduced before sin/cos because GPU sin/cos
// are only specified to be accurate near [-pi, pi].

struct Encoding {
    pos_freqs: u32,
    dir_freqs: u32,
    samples_per_ray: u32,
    enc_stride: u32,
    dir_off: u32, // column of the direction part (both parts are padded to vec4 with zeros)
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

const TWO_PI_HI: f32 = 6.28125;              // exact in f32, so k * TWO_PI_HI is exact
const TWO_PI_LO: f32 = 0.0019353071795864769; // 2 pi - TWO_PI_HI
const INV_TWO_PI: f32 = 0.15915494309189535;

@group(0) @binding(0) var<uniform> prm: Encoding;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<storage, read> rays: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> ts: array<f32>;
@group(0) @binding(4) var<storage, read_write> enc: array<f32>;

fn reduce_angle(a: f32) -> f32 {
    let n = round(a * INV_TWO_PI);
    return (a - n * TWO_PI_HI) - n * TWO_PI_LO;
}

fn encode(v: vec3<f32>, freqs: u32, base: u32) {
    enc[base] = v.x;
    enc[base + 1u] = v.y;
    enc[base + 2u] = v.z;
    for (var k = 0u; k < freqs; k++) {
        let scale = f32(1u << k);
        for (var c = 0u; c < 3u; c++) {
            let a = reduce_angle(v[c] * scale);
            enc[base + 3u + 3u * k + c] = sin(a);
            enc[base + 3u + 3u * (freqs + k) + c] = cos(a);
        }
    }
}

@compute @workgroup_size(64)
fn encode_samples(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * 64u + lid;
    if (i >= chunk.n_samples) {
        return;
    }
    let ray = i / prm.samples_per_ray;
    let od = rays[2u * ray];
    let d = rays[2u * ray + 1u].xyz;
    let x = od.xyz + ts[i] * d;
    let base = i * prm.enc_stride;
    encode(x, prm.pos_freqs, base);
    for (var c = 3u + 6u * prm.pos_freqs; c < prm.dir_off; c++) {
        enc[base + c] = 0.0;
    }
    encode(d / od.w, prm.dir_freqs, base + prm.dir_off);
    for (var c = prm.dir_off + 3u + 6u * prm.dir_freqs; c < prm.enc_stride; c++) {
        enc[base + c] = 0.0;
    }
}
