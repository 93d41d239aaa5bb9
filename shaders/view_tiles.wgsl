#import groups
#import batch

// A view (or a band of its rows) rendered tile after tile on the GPU, the host recording the
// passes without reading anything back: `next` (one invocation) takes the tile at the cursor,
// pixels [next, next + n) with n = min(tile_pixels, end - next), and sizes the batch for it; the tile's rays, samples,
// field and volume passes follow; then `store` packs each pixel whose rays all found room
// into the image (the band's rows, from `row0`), at its texel, and moves the cursor past the last such pixel. The march drops
// a suffix of a tile's rays (a ray without room, and every later one), so the stored pixels
// are a prefix and the next tile starts at the first pixel dropped. Mirrored by
// crates/wgnerf/src/cpu/view_tiles.rs.

struct ViewTiles {
    end: u32,             // the pixel after the band's last (the cursor starts at its first)
    tile_pixels: u32,     // pixels a tile takes at most
    rays_per_pixel: u32,
    samples_per_ray: u32, // fixed samples a ray (bins), or 0 where the estimator counts them
    width: u32,           // of the view
    row_words: u32,       // u32 words an image row takes (padded for a buffer-to-texture copy)
    format: u32,          // FORMAT_*
    row0: u32,            // the band's first row: the image's row 0
    show: u32,            // SHOW_*
    near: f32,            // SHOW_DEPTH's range
    far: f32,
    _p0: u32,
}

struct Cursor {
    next: u32,     // the first pixel not stored yet
    first: u32,    // the current tile's first pixel
    n_pixels: u32, // the current tile's pixels
    _p0: u32,
}

// Texel layouts of the image (the texture formats they are copied into).
const FORMAT_RGBA8: u32 = 0u;   // bytes r, g, b, a: unorm, clamped and rounded
const FORMAT_BGRA8: u32 = 1u;   // bytes b, g, r, a
const FORMAT_RGBA32F: u32 = 2u; // four f32 words

// What a texel shows.
const SHOW_COLOUR: u32 = 0u;  // RGB over the background, A the opacity
const SHOW_DEPTH: u32 = 1u;   // the depth of what the ray hit, turbo from near to far, faded by
                              // opacity (black where it hit nothing); A 1
const SHOW_OPACITY: u32 = 2u; // the opacity as grey; A 1
// Opacity below which a ray hit nothing (mirrors `picture::EMPTY`, checked by the tests).
const EMPTY: f32 = 1e-3;

@group(0) @binding(0) var<uniform> prm: ViewTiles;
@group(0) @binding(1) var<storage, read_write> cursor: Cursor;
@group(0) @binding(2) var<storage, read_write> batch: Batch;
@group(0) @binding(3) var<storage, read> ray_ranges: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read> color: array<vec4<f32>>; // RGB over the background, opacity; per pixel
@group(0) @binding(5) var<storage, read_write> image: array<u32>;
@group(0) @binding(6) var<storage, read> depth: array<f32>; // sum w t per pixel of the tile

@compute @workgroup_size(1)
fn next() {
    let first = min(cursor.next, prm.end);
    let n = min(prm.tile_pixels, prm.end - first);
    cursor.first = first;
    cursor.n_pixels = n;
    let rays = n * prm.rays_per_pixel;
    batch.n_rays = rays;
    batch.n_samples = rays * prm.samples_per_ray;
    batch.n_points = 0u;
    batch.first_ray = 0u;
}

// Whether every ray of the tile's pixel i found room.
fn kept(i: u32) -> bool {
    for (var j = 0u; j < prm.rays_per_pixel; j++) {
        if (ray_ranges[i * prm.rays_per_pixel + j].x == DROPPED) {
            return false;
        }
    }
    return true;
}

// Turbo (Mikhailov's polynomial fit) at t in [0, 1].
fn turbo(t: f32) -> vec3<f32> {
    let r = 0.13572138 + t * (4.61539260 + t * (-42.66032258 + t * (132.13108234 + t * (-152.94239396 + t * 59.28637943))));
    let g = 0.09140261 + t * (2.19418839 + t * (4.84296658 + t * (-14.18503333 + t * (4.27729857 + t * 2.82956604))));
    let b = 0.10667330 + t * (12.64194608 + t * (-60.58204836 + t * (110.36276771 + t * (-89.90310912 + t * 27.34824973))));
    return clamp(vec3<f32>(r, g, b), vec3<f32>(0.0), vec3<f32>(1.0));
}

// The texel pixel i of the tile shows.
fn shown(i: u32) -> vec4<f32> {
    let c = color[i];
    let a = clamp(c.a, 0.0, 1.0);
    switch prm.show {
        case SHOW_DEPTH: {
            if (c.a < EMPTY) {
                return vec4<f32>(0.0, 0.0, 0.0, 1.0);
            }
            let t = clamp((depth[i] / c.a - prm.near) / (prm.far - prm.near), 0.0, 1.0);
            return vec4<f32>(turbo(t) * a, 1.0);
        }
        case SHOW_OPACITY: {
            return vec4<f32>(a, a, a, 1.0);
        }
        default: {
            return c;
        }
    }
}

fn unorm8(x: f32) -> u32 {
    return u32(clamp(x, 0.0, 1.0) * 255.0 + 0.5);
}

@compute @workgroup_size(64)
fn store(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * 64u + lid;
    let n = cursor.n_pixels;
    if (i >= n || !kept(i)) {
        return;
    }
    if (i + 1u == n || !kept(i + 1u)) {
        cursor.next = cursor.first + i + 1u;
    }
    let p = cursor.first + i;
    let row = (p / prm.width - prm.row0) * prm.row_words;
    let x = p % prm.width;
    let c = shown(i);
    switch prm.format {
        case FORMAT_RGBA32F: {
            for (var k = 0u; k < 4u; k++) {
                image[row + 4u * x + k] = bitcast<u32>(c[k]);
            }
        }
        case FORMAT_BGRA8: {
            image[row + x] = unorm8(c.b) | (unorm8(c.g) << 8u) | (unorm8(c.r) << 16u) | (unorm8(c.a) << 24u);
        }
        default: {
            image[row + x] = unorm8(c.r) | (unorm8(c.g) << 8u) | (unorm8(c.b) << 16u) | (unorm8(c.a) << 24u);
        }
    }
}
