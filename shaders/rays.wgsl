// Ray generation and stratified sampling, one invocation per ray. `train_rays` draws pixels
// without replacement (a keyed Feistel permutation in rounds, as in crates/wgnerf/src/rng.rs) and
// jitters each sample inside its bin; `eval_rays` walks a camera's pixels in order and takes
// bin midpoints (a chunk's ray_offset is then its first pixel). Cameras use OpenCV axes: x right, y down, z forward; t is z-depth.

struct Camera {
    c2w0: vec4<f32>, // rows of the 3x4 camera-to-world matrix
    c2w1: vec4<f32>,
    c2w2: vec4<f32>,
    intr: vec4<f32>, // fx, fy, cx, cy
    size: vec4<u32>, // width, height
}

struct Sampling {
    near: f32,
    far: f32,
    n_samples: u32,
    seed: u32,
    step: u32,
    image: u32,    // the step's image, or ALL_IMAGES
    key: u32,      // the step's permutation key
    n_images: u32,
    camera: u32,   // eval: the camera rendered
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

const ALL_IMAGES: u32 = 0xffffffffu;

@group(0) @binding(0) var<uniform> smp: Sampling;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<storage, read> cameras: array<Camera>;
@group(0) @binding(3) var<storage, read_write> rays: array<vec4<f32>>; // (o, |d|), (d, 0)
@group(0) @binding(4) var<storage, read_write> ts: array<f32>;
@group(0) @binding(5) var images: texture_2d_array<f32>;
@group(0) @binding(6) var<storage, read_write> targets: array<vec4<f32>>;

fn pcg(v: u32) -> u32 {
    let state = v * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

fn hash3(a: u32, b: u32, c: u32) -> u32 {
    return pcg(a ^ pcg(b ^ pcg(c)));
}

fn unit(h: u32) -> f32 {
    return f32(h >> 8u) * (1.0 / 16777216.0);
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

fn write_ray(i: u32, cam: Camera, px: u32, py: u32, jitter: bool) {
    let u = (f32(px) + 0.5 - cam.intr.z) / cam.intr.x;
    let v = (f32(py) + 0.5 - cam.intr.w) / cam.intr.y;
    let d = vec3<f32>(
        cam.c2w0.x * u + cam.c2w0.y * v + cam.c2w0.z,
        cam.c2w1.x * u + cam.c2w1.y * v + cam.c2w1.z,
        cam.c2w2.x * u + cam.c2w2.y * v + cam.c2w2.z,
    );
    let o = vec3<f32>(cam.c2w0.w, cam.c2w1.w, cam.c2w2.w);
    rays[2u * i] = vec4<f32>(o, length(d));
    rays[2u * i + 1u] = vec4<f32>(d, 0.0);
    let n = smp.n_samples;
    let span = (smp.far - smp.near) / f32(n);
    let g = chunk.ray_offset + i;
    for (var s = 0u; s < n; s++) {
        var off = 0.5;
        if (jitter) {
            off = unit(hash3(smp.seed ^ 0x9e3779b9u, smp.step, g * n + s));
        }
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
    let first = cameras[0];
    let pixels = first.size.x * first.size.y;
    var img = smp.image;
    var pix = 0u;
    if (img == ALL_IMAGES) {
        let q = draw(g, pixels * smp.n_images, smp.key);
        img = q / pixels;
        pix = q % pixels;
    } else {
        pix = draw(g, pixels, smp.key);
    }
    let cam = cameras[img];
    let px = pix % cam.size.x;
    let py = pix / cam.size.x;
    write_ray(i, cam, px, py, true);
    // RGBA on a white background.
    let c = textureLoad(images, vec2<i32>(i32(px), i32(py)), i32(img), 0);
    targets[i] = vec4<f32>(c.rgb * c.a + (1.0 - c.a), 1.0);
}

@compute @workgroup_size(64)
fn eval_rays(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * 64u + lid;
    if (i >= chunk.n_rays) {
        return;
    }
    let cam = cameras[smp.camera];
    let pix = chunk.ray_offset + i;
    write_ray(i, cam, pix % cam.size.x, pix / cam.size.x, false);
}
