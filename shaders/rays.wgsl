// The seed trainer's ray generation and stratified sampling, one invocation per ray:
// `train_rays` draws pixels without replacement (a keyed Feistel permutation in rounds, as in
// crates/wgnerf/src/rng.rs) and jitters each sample inside its bin (renders take bin
// midpoints, `stratified.wgsl`). Cameras use OpenCV axes: x right, y down, z forward; t is
// z-depth. Needs the `random.wgsl` and `camera.wgsl` preludes.

struct Sampling {
    near: f32,
    far: f32,
    n_samples: u32,
    seed: u32,
    step: u32,
    image: u32,    // the step's image, or ALL_IMAGES
    key: u32,      // the step's permutation key
    n_images: u32,
}

@group(0) @binding(0) var<uniform> smp: Sampling;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<storage, read> cameras: array<Camera>;
@group(0) @binding(3) var<storage, read_write> rays: array<vec4<f32>>; // (o, |d|), (d, 0)
@group(0) @binding(4) var<storage, read_write> ts: array<f32>;
@group(0) @binding(5) var images: texture_2d_array<f32>;
@group(0) @binding(6) var<storage, read_write> targets: array<vec4<f32>>;

fn write_ray(i: u32, cam: Camera, px: u32, py: u32) {
    let r = pixel_ray(cam, px, py);
    rays[2u * i] = vec4<f32>(r[0], length(r[1]));
    rays[2u * i + 1u] = vec4<f32>(r[1], 0.0);
    let n = smp.n_samples;
    let span = (smp.far - smp.near) / f32(n);
    let g = chunk.ray_offset + i;
    for (var s = 0u; s < n; s++) {
        let off = unit(hash3(smp.seed ^ 0x9e3779b9u, smp.step, g * n + s));
        ts[i * n + s] = smp.near + span * (f32(s) + off);
    }
}

@compute @workgroup_size(64)
fn train_rays(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * 64u + lid;
    if (i >= chunk.n_rays) {
        return;
    }
    let g = chunk.ray_offset + i;
    let pixels = cameras[0].size.x * cameras[0].size.y;
    let drawn = step_pixel(g, pixels, smp.image, smp.n_images, smp.key);
    let img = drawn.x;
    let pix = drawn.y;
    let cam = cameras[img];
    let px = pix % cam.size.x;
    let py = pix / cam.size.x;
    write_ray(i, cam, px, py);
    // RGBA on a white background.
    let c = textureLoad(images, vec2<i32>(i32(px), i32(py)), i32(img), 0);
    targets[i] = vec4<f32>(c.rgb * c.a + (1.0 - c.a), 1.0);
}
