#import groups
#import batch

// Real spherical harmonics of degree 4 (16 values, bands 0..3) of a unit direction, with the
// basis and constants of tiny-cuda-nn's SphericalHarmonics encoding (which first maps its
// [0,1] input by 2x - 1; here the input already is the direction). One invocation per sample.

override WG: u32 = 64u; // samples per workgroup (the host sizes dispatches by it)

// Where the pass reads and writes (mirrored by the host).
struct Sh {
    in_stride: u32,  // direction i is dirs[in_first + i * in_stride].xyz
    in_first: u32,
    out_stride: u32, // out[i * out_stride + out_col + k]
    out_col: u32,
}

@group(0) @binding(0) var<uniform> io: Sh;
@group(0) @binding(1) var<storage, read> batch: Batch;
@group(0) @binding(2) var<storage, read> dirs: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(WG)
fn encode(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * WG + lid;
    if (i >= batch.n_samples) {
        return;
    }
    let d = dirs[io.in_first + i * io.in_stride].xyz;
    let x = d.x;
    let y = d.y;
    let z = d.z;
    let xy = x * y;
    let xz = x * z;
    let yz = y * z;
    let x2 = x * x;
    let y2 = y * y;
    let z2 = z * z;
    let o = i * io.out_stride + io.out_col;
    out[o] = 0.28209479177387814;
    out[o + 1u] = -0.48860251190291987 * y;
    out[o + 2u] = 0.48860251190291987 * z;
    out[o + 3u] = -0.48860251190291987 * x;
    out[o + 4u] = 1.0925484305920792 * xy;
    out[o + 5u] = -1.0925484305920792 * yz;
    out[o + 6u] = 0.94617469575755997 * z2 - 0.31539156525251999;
    out[o + 7u] = -1.0925484305920792 * xz;
    out[o + 8u] = 0.54627421529603959 * x2 - 0.54627421529603959 * y2;
    out[o + 9u] = 0.59004358992664352 * y * (-3.0 * x2 + y2);
    out[o + 10u] = 2.8906114426405538 * xy * z;
    out[o + 11u] = 0.45704579946446572 * y * (1.0 - 5.0 * z2);
    out[o + 12u] = 0.3731763325901154 * z * (5.0 * z2 - 3.0);
    out[o + 13u] = 0.45704579946446572 * x * (1.0 - 5.0 * z2);
    out[o + 14u] = 1.4453057213202769 * z * (x2 - y2);
    out[o + 15u] = 0.59004358992664352 * x * (-x2 + 3.0 * y2);
}
