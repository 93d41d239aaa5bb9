// Volume compositing, one invocation per ray:
//   C = sum_i T_i a_i c_i + (1 - sum_i T_i a_i) bg,  a_i = 1 - exp(-sigma_i delta_i),
//   T_i = prod_{j<i} (1 - a_j),  delta_i = (t_{i+1} - t_i) |d|  (last: 1e10 |d|).
// `forward` writes the colour with its opacity and the expected depth; `backward` turns
// dL/dC into dL/dsigma_i and dL/dc_i, recomputing T forwards and taking the colour behind
// sample i as the forward total minus the running prefix.

struct Composite {
    samples_per_ray: u32,
    background: f32,
    _p0: u32,
    _p1: u32,
}

const FAR_DELTA: f32 = 1e10;

@group(0) @binding(0) var<uniform> prm: Composite;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<storage, read> field: array<vec4<f32>>; // (sigma, rgb) per sample
@group(0) @binding(3) var<storage, read> ts: array<f32>;
@group(0) @binding(4) var<storage, read> rays: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> color: array<vec4<f32>>; // (rgb, opacity)
@group(0) @binding(6) var<storage, read_write> depth: array<f32>;
@group(0) @binding(7) var<storage, read> d_color: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> d_field: array<vec4<f32>>;

// 1 - exp(-tau) without the cancellation of the direct form for small tau.
fn one_minus_exp_neg(tau: f32) -> f32 {
    if (tau < 1e-3) {
        return tau * (1.0 - tau * (0.5 - tau * (1.0 / 6.0)));
    }
    return 1.0 - exp(-tau);
}

fn delta(ray: u32, s: u32, norm_d: f32) -> f32 {
    let n = prm.samples_per_ray;
    if (s + 1u < n) {
        return (ts[ray * n + s + 1u] - ts[ray * n + s]) * norm_d;
    }
    return FAR_DELTA * norm_d;
}

fn ray_index(wid: vec3<u32>, lid: u32) -> u32 {
    return group_index(wid) * 64u + lid;
}

@compute @workgroup_size(64)
fn forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let ray = ray_index(wid, lid);
    if (ray >= chunk.n_rays) {
        return;
    }
    let n = prm.samples_per_ray;
    let norm_d = rays[2u * ray].w;
    var trans = 1.0;
    var rgb = vec3<f32>(0.0);
    var opacity = 0.0;
    var z = 0.0;
    for (var s = 0u; s < n; s++) {
        let f = field[ray * n + s];
        let tau = f.x * delta(ray, s, norm_d);
        let w = trans * one_minus_exp_neg(tau);
        rgb += w * f.yzw;
        opacity += w;
        z += w * ts[ray * n + s];
        trans *= exp(-tau);
    }
    color[ray] = vec4<f32>(rgb + (1.0 - opacity) * prm.background, opacity);
    depth[ray] = z;
}

@compute @workgroup_size(64)
fn backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let ray = ray_index(wid, lid);
    if (ray >= chunk.n_rays) {
        return;
    }
    let n = prm.samples_per_ray;
    let norm_d = rays[2u * ray].w;
    let c = color[ray];
    let bg = prm.background;
    let fg = c.rgb - (1.0 - c.a) * bg; // sum_i w_i c_i
    let g = d_color[ray].xyz;
    var trans = 1.0;
    var prefix_rgb = vec3<f32>(0.0);
    var prefix_w = 0.0;
    for (var s = 0u; s < n; s++) {
        let f = field[ray * n + s];
        let dl = delta(ray, s, norm_d);
        let tau = f.x * dl;
        let w = trans * one_minus_exp_neg(tau);
        let next = trans * exp(-tau);
        prefix_rgb += w * f.yzw;
        prefix_w += w;
        // d w_i / d tau_i = T_{i+1}; d w_j / d tau_i = -w_j for j > i. Nothing lies behind
        // the last sample: its huge far delta would turn the rounding of total - prefix into
        // noise there.
        var behind_rgb = fg - prefix_rgb;
        var behind_w = c.a - prefix_w;
        if (s + 1u == n) {
            behind_rgb = vec3<f32>(0.0);
            behind_w = 0.0;
        }
        let d_tau = dot(g, next * f.yzw - behind_rgb - bg * (next - behind_w));
        d_field[ray * n + s] = vec4<f32>(d_tau * dl, w * g);
        trans = next;
    }
}
