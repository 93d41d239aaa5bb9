#import groups
#import batch
#import camera

// Rays of every model, one invocation per ray, without sample depths (the estimator places the
// samples): `train` draws a step's pixels without replacement (a keyed Feistel permutation in
// rounds, as in crates/wgnerf/src/rng.rs; ray i of a batch is ray first_ray + i of its step)
// and writes the straight RGBA target, so the volume renderer can composite it on any
// background; `render` takes pixels of one camera, a contiguous range or a list (for
// rays a first pass had no room for). A pixel has `sub`² rays (supersampling) through the
// centres of a `sub` × `sub` grid over it, consecutive: ray i is sub-ray i % sub² of pixel
// i / sub², and a training pixel's target is written once.

struct RayGen {
    seed: u32,
    step: u32,
    image: u32, // the step's image, or ALL_IMAGES
    key: u32,   // the step's permutation key
    n_images: u32,
    camera: u32,   // render: the camera
    first: u32,    // render: first pixel, or first list entry
    use_list: u32, // render: pixels come from `pixels[first + i]`
    sub: u32,      // rays per pixel side (0 reads as 1)
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> gen: RayGen;
@group(0) @binding(1) var<storage, read> batch: Batch;
@group(0) @binding(2) var<storage, read> cameras: array<Camera>;
@group(0) @binding(3) var<storage, read_write> rays: array<vec4<f32>>; // (o, |d|), (d, image)
@group(0) @binding(4) var images: texture_2d_array<f32>;
@group(0) @binding(5) var<storage, read_write> targets: array<vec4<f32>>; // straight RGBA, per pixel
@group(0) @binding(6) var<storage, read> pixels: array<u32>;

fn sub_side() -> u32 {
    return max(gen.sub, 1u);
}

// Ray i through its cell of pixel (px, py), of training image `image` (0 for renders: the
// appearance embeddings read it).
fn put_ray(i: u32, cam: Camera, px: u32, py: u32, image: u32) {
    let s = sub_side();
    let j = i % (s * s);
    let at = (vec2<f32>(f32(j % s), f32(j / s)) + 0.5) / f32(s);
    let r = image_ray(cam, f32(px) + at.x, f32(py) + at.y);
    rays[2u * i] = vec4<f32>(r[0], length(r[1]));
    rays[2u * i + 1u] = vec4<f32>(r[1], f32(image));
}

@compute @workgroup_size(64)
fn train(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * 64u + lid;
    if (i >= batch.n_rays) {
        return;
    }
    let pixels = cameras[0].size.x * cameras[0].size.y;
    let per_pixel = sub_side() * sub_side();
    // The draw follows the ray's index in the step (a batch may be a chunk of it).
    let drawn = step_pixel((batch.first_ray + i) / per_pixel, pixels, gen.image, gen.n_images, gen.key);
    let img = drawn.x;
    let pix = drawn.y;
    let cam = cameras[img];
    let px = pix % cam.size.x;
    let py = pix / cam.size.x;
    put_ray(i, cam, px, py, img);
    if (i % per_pixel == 0u) {
        targets[i / per_pixel] = textureLoad(images, vec2<i32>(i32(px), i32(py)), i32(img), 0);
    }
}

@compute @workgroup_size(64)
fn render(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * 64u + lid;
    if (i >= batch.n_rays) {
        return;
    }
    let cam = cameras[gen.camera];
    let at = gen.first + i / (sub_side() * sub_side());
    var pix = at;
    if (gen.use_list != 0u) {
        pix = pixels[at];
    }
    put_ray(i, cam, pix % cam.size.x, pix / cam.size.x, 0u);
}
