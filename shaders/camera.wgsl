#import random

// The ray generator's prelude: pinhole cameras in OpenCV axes (mirrors `CameraGpu` in
// crates/wgnerf/src/camera.rs) and a random permutation of pixels.

struct Camera {
    c2w0: vec4<f32>, // rows of the 3x4 camera-to-world matrix
    c2w1: vec4<f32>,
    c2w2: vec4<f32>,
    intr: vec4<f32>, // fx, fy, cx, cy
    size: vec4<u32>, // width, height
}

// Origin and unnormalised direction (unit z-depth) through image point (x, y), in pixels from
// the image's corner.
fn image_ray(cam: Camera, x: f32, y: f32) -> array<vec3<f32>, 2> {
    let u = (x - cam.intr.z) / cam.intr.x;
    let v = (y - cam.intr.w) / cam.intr.y;
    let d = vec3<f32>(
        cam.c2w0.x * u + cam.c2w0.y * v + cam.c2w0.z,
        cam.c2w1.x * u + cam.c2w1.y * v + cam.c2w1.z,
        cam.c2w2.x * u + cam.c2w2.y * v + cam.c2w2.z,
    );
    let o = vec3<f32>(cam.c2w0.w, cam.c2w1.w, cam.c2w2.w);
    return array<vec3<f32>, 2>(o, d);
}

fn permute(i: u32, n: u32, key: u32) -> u32 {
    if (n <= 1u) {
        return 0u;
    }
    let bits = 32u - countLeadingZeros(n - 1u);
    let half = (bits + 1u) / 2u;
    let mask = (1u << half) - 1u;
    var x = i;
    loop {
        var l = x >> half;
        var r = x & mask;
        for (var round = 0u; round < 4u; round++) {
            let f = pcg(r ^ key ^ (round * 0x68e31da4u)) & mask;
            let next = l ^ f;
            l = r;
            r = next;
        }
        x = (l << half) | r;
        if (x < n) {
            return x;
        }
    }
    return 0u; // unreachable: the walk always ends inside [0, n)
}

// The g-th draw from [0, n) without replacement, in rounds of n (rng::draw).
fn draw(g: u32, n: u32, key: u32) -> u32 {
    let m = max(n, 1u);
    let round = g / m;
    var k = key;
    if (round > 0u) {
        k = hash3(key, round, 0x5eed0003u);
    }
    return permute(g % m, m, k);
}

// `image` value that draws a step's rays from all training images.
const ALL_IMAGES: u32 = 0xffffffffu;

// The (image, pixel) that global ray g of a training step draws (rng's train_pixel): without
// replacement from image `image`, or from the pixels of all `n_images` images.
fn step_pixel(g: u32, pixels_per_image: u32, image: u32, n_images: u32, key: u32) -> vec2<u32> {
    if (image == ALL_IMAGES) {
        let q = draw(g, pixels_per_image * n_images, key);
        return vec2<u32>(q / pixels_per_image, q % pixels_per_image);
    }
    return vec2<u32>(image, draw(g, pixels_per_image, key));
}
