#import groups
#import batch
#import random

// The seed model's estimator: `n_samples` samples a ray in equal bins of z-depth between
// `near` and `far`, each jittered inside its bin for training (`rng::jitter` of the ray's
// index in the step) or at its midpoint for renders, packed ray after ray (ray i's range is
// (i n, n)) in the volume renderer's layout: (x, t), (u, dt) with x = o + z d, u = d / |d|,
// t = z |d| (along u) and dt = (z_{s+1} - z_s) |d|, the last 1e10 |d| (vanilla NeRF's far
// bin, so that a ray ends opaque wherever it has density). One invocation per ray.

struct Stratified {
    near: f32,
    far: f32,
    n_samples: u32,
    jitter: u32, // 1: training's jittered depths, 0: bin midpoints
    seed: u32,
    step: u32,
    _p0: u32,
    _p1: u32,
}

const FAR_DELTA: f32 = 1e10;

@group(0) @binding(0) var<uniform> prm: Stratified;
@group(0) @binding(1) var<storage, read> batch: Batch;
@group(0) @binding(2) var<storage, read> rays: array<vec4<f32>>; // (o, |d|), (d, 0)
@group(0) @binding(3) var<storage, read_write> ray_ranges: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> samples: array<vec4<f32>>;

// Depth of sample s of the step's ray g.
fn depth(g: u32, s: u32) -> f32 {
    var off = 0.5;
    if (prm.jitter != 0u) {
        off = unit(hash3(prm.seed ^ 0x9e3779b9u, prm.step, g * prm.n_samples + s));
    }
    return prm.near + (prm.far - prm.near) / f32(prm.n_samples) * (f32(s) + off);
}

@compute @workgroup_size(64)
fn place(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * 64u + lid;
    if (i >= batch.n_rays) {
        return;
    }
    let od = rays[2u * i];
    let d = rays[2u * i + 1u].xyz;
    let n = prm.n_samples;
    let g = batch.first_ray + i;
    ray_ranges[i] = vec2<u32>(i * n, n);
    var z = depth(g, 0u);
    for (var s = 0u; s < n; s++) {
        var dz = FAR_DELTA;
        var next = 0.0;
        if (s + 1u < n) {
            next = depth(g, s + 1u);
            dz = next - z;
        }
        let k = 2u * (i * n + s);
        samples[k] = vec4<f32>(od.xyz + z * d, z * od.w);
        samples[k + 1u] = vec4<f32>(d / od.w, dz * od.w);
        z = next;
    }
}
