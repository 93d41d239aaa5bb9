// The seed model's estimator for renders: `n_samples` samples a ray at the midpoints of
// equal bins of z-depth between `near` and `far`, packed ray after ray (ray i's range is
// (i n, n)) in the volume renderer's layout: (x, t), (u, dt) with x = o + z d, u = d / |d|,
// t = z |d| (along u) and dt = (z_{s+1} - z_s) |d|, the last 1e10 |d| (vanilla NeRF's far
// bin, so that a ray ends opaque wherever it has density). One invocation per ray. Needs the
// `batch.wgsl` prelude.

struct Stratified {
    near: f32,
    far: f32,
    n_samples: u32,
    _p0: u32,
}

const FAR_DELTA: f32 = 1e10;

@group(0) @binding(0) var<uniform> prm: Stratified;
@group(0) @binding(1) var<storage, read> batch: Batch;
@group(0) @binding(2) var<storage, read> rays: array<vec4<f32>>; // (o, |d|), (d, 0)
@group(0) @binding(3) var<storage, read_write> ray_ranges: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> samples: array<vec4<f32>>;

fn depth(s: u32) -> f32 {
    return prm.near + (prm.far - prm.near) / f32(prm.n_samples) * (f32(s) + 0.5);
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
    ray_ranges[i] = vec2<u32>(i * n, n);
    for (var s = 0u; s < n; s++) {
        let z = depth(s);
        var dz = FAR_DELTA;
        if (s + 1u < n) {
            dz = depth(s + 1u) - z;
        }
        let k = 2u * (i * n + s);
        samples[k] = vec4<f32>(od.xyz + z * d, z * od.w);
        samples[k + 1u] = vec4<f32>(d / od.w, dz * od.w);
    }
}
