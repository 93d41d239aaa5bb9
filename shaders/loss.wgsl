// MSE loss over a step's rays: dL/dC = 2 (C - target) / (3 R), and each workgroup's sum of
// squared errors into its own slot of `partials` (summed on the CPU at log points only).

struct Loss {
    grad_scale: f32,       // 2 / (3 R) for R rays in the step
    groups_per_chunk: u32, // slots of `partials` each chunk owns
    _p0: u32,
    _p1: u32,
}

const WG: u32 = 256u;

@group(0) @binding(0) var<uniform> prm: Loss;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<storage, read> color: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> targets: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> d_color: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> partials: array<f32>;

var<workgroup> sums: array<f32, WG>;

@compute @workgroup_size(256)
fn mse(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let ray = wid.x * WG + lid;
    var err = 0.0;
    if (ray < chunk.n_rays) {
        let diff = color[ray].rgb - targets[ray].rgb;
        d_color[ray] = vec4<f32>(diff * prm.grad_scale, 0.0);
        err = dot(diff, diff);
    }
    sums[lid] = err;
    workgroupBarrier();
    for (var half = WG / 2u; half > 0u; half /= 2u) {
        if (lid < half) {
            sums[lid] += sums[lid + half];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        partials[chunk.index * prm.groups_per_chunk + wid.x] = sums[0];
    }
}
