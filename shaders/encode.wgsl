// Positional encoding, one invocation per sample: x = o + t d and the unit direction, each
// frequency-encoded (`frequencies.wgsl`) into the encoding row [pos | 0.. | dir | 0..].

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

@group(0) @binding(0) var<uniform> prm: Encoding;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<storage, read> rays: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> ts: array<f32>;
@group(0) @binding(4) var<storage, read_write> enc: array<f32>;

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
    let pos_dim = 3u + 6u * prm.pos_freqs;
    for (var c = 0u; c < pos_dim; c++) {
        enc[base + c] = frequency(x, prm.pos_freqs, c);
    }
    for (var c = pos_dim; c < prm.dir_off; c++) {
        enc[base + c] = 0.0;
    }
    let dir_dim = 3u + 6u * prm.dir_freqs;
    let u = d / od.w;
    for (var c = 0u; c < dir_dim; c++) {
        enc[base + prm.dir_off + c] = frequency(u, prm.dir_freqs, c);
    }
    for (var c = prm.dir_off + dir_dim; c < prm.enc_stride; c++) {
        enc[base + c] = 0.0;
    }
}
