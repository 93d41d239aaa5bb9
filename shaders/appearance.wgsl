#import groups
#import batch
#import grad_add

// Per-image appearance (NeRF-W's, nerfacto's): a learned embedding of `width` floats per
// training image enters the colour MLP beside the geometry features, so that exposure and
// white balance that change between images are not baked into the geometry. `fill` writes
// the mean embedding into every sample's row (renders, held-out views, and the sparsity
// prior's points); `gather` writes each training ray's own image's embedding into its samples'
// rows (the image index is the ray's second vec4's w); `scatter` adds each ray's summed
// gradient of its samples' embedding columns to its image's embedding (`grad_add.wgsl`).

override WG: u32 = 64u; // invocations per workgroup (the host sizes dispatches by it)
const MAX_WIDTH: u32 = 64u;

// Where the passes read and write (mirrored by the host).
struct Appearance {
    width: u32,      // floats per embedding, at most MAX_WIDTH
    n_images: u32,   // embeddings in the table
    offset: u32,     // image j's embedding is params[offset + j * width ..]
    geo_stride: u32, // sample s's embedding goes to geo[s * geo_stride + geo_col ..]
    geo_col: u32,
    d_stride: u32,   // its gradient is d_geo[s * d_stride + d_col ..]
    d_col: u32,
    _p0: u32,
}

@group(0) @binding(0) var<uniform> io: Appearance;
@group(0) @binding(1) var<storage, read> batch: Batch;
@group(0) @binding(2) var<storage, read> params: array<f32>;
@group(0) @binding(3) var<storage, read_write> geo: array<f32>;
@group(0) @binding(4) var<storage, read> rays: array<vec4<f32>>; // (o, |d|), (d, image)
@group(0) @binding(5) var<storage, read> ray_ranges: array<vec2<u32>>; // (first, count)
@group(0) @binding(6) var<storage, read> d_geo: array<f32>;
@group(0) @binding(7) var<storage, read_write> grad: array<atomic<u32>>;

var<workgroup> mean: array<f32, MAX_WIDTH>;

@compute @workgroup_size(WG)
fn fill(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    // Each workgroup averages the table itself: no pass or buffer of its own for the mean.
    for (var k = lid; k < io.width; k += WG) {
        var sum = 0.0;
        for (var j = 0u; j < io.n_images; j++) {
            sum += params[io.offset + j * io.width + k];
        }
        mean[k] = sum / f32(max(io.n_images, 1u));
    }
    workgroupBarrier();
    let s = group_index(wid) * WG + lid;
    if (s >= batch.n_samples) {
        return;
    }
    for (var k = 0u; k < io.width; k++) {
        geo[s * io.geo_stride + io.geo_col + k] = mean[k];
    }
}

fn ray_image(r: u32) -> u32 {
    return min(u32(rays[2u * r + 1u].w), io.n_images - 1u);
}

// Ray r's samples (first, count): none past the batch's rays or for a dropped ray.
fn ray_samples(r: u32) -> vec2<u32> {
    if (r >= batch.n_rays) {
        return vec2<u32>(0u);
    }
    let range = ray_ranges[r];
    return select(range, vec2<u32>(0u), range.x == DROPPED);
}

@compute @workgroup_size(WG)
fn gather(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = group_index(wid) * WG + lid;
    let range = ray_samples(r);
    if (range.y == 0u) {
        return;
    }
    let src = io.offset + ray_image(r) * io.width;
    for (var i = 0u; i < range.y; i++) {
        let row = (range.x + i) * io.geo_stride + io.geo_col;
        for (var k = 0u; k < io.width; k++) {
            geo[row + k] = params[src + k];
        }
    }
}

@compute @workgroup_size(WG)
fn scatter(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let r = group_index(wid) * WG + lid;
    let range = ray_samples(r);
    if (range.y == 0u) {
        return;
    }
    let to = io.offset + ray_image(r) * io.width;
    for (var k = 0u; k < io.width; k++) {
        var sum = 0.0;
        for (var i = 0u; i < range.y; i++) {
            sum += d_geo[(range.x + i) * io.d_stride + io.d_col + k];
        }
        // No gradient costs no atomics.
        if (sum != 0.0) {
            add_grad(to + k, sum);
        }
    }
}
