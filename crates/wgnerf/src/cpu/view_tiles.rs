//! Reference of `shaders/view_tiles.wgsl`.

use crate::kernels::march::DROPPED;
use crate::kernels::view_tiles::{CursorGpu, Format, ViewTilesGpu};
use crate::kernels::BatchGpu;
use crate::picture::EMPTY;

/// `next`: the tile at the cursor, and the batch sized for it.
pub fn next(prm: &ViewTilesGpu, cursor: &mut CursorGpu) -> BatchGpu {
    let first = cursor.next.min(prm.end);
    let n = prm.tile_pixels.min(prm.end - first);
    cursor.first = first;
    cursor.n_pixels = n;
    let n_rays = n * prm.rays_per_pixel;
    BatchGpu { n_rays, n_samples: n_rays * prm.samples_per_ray, n_points: 0, first_ray: 0 }
}

/// Turbo at `t` in [0, 1] (Mikhailov's polynomial fit, as the shader evaluates it).
pub fn turbo(t: f32) -> [f32; 3] {
    let p = |c: [f64; 6]| {
        let t = t as f64;
        (c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))))).clamp(0.0, 1.0) as f32
    };
    [
        p([0.13572138, 4.61539260, -42.66032258, 132.13108234, -152.94239396, 59.28637943]),
        p([0.09140261, 2.19418839, 4.84296658, -14.18503333, 4.27729857, 2.82956604]),
        p([0.10667330, 12.64194608, -60.58204836, 110.36276771, -89.90310912, 27.34824973]),
    ]
}

/// The texel a pixel of colour `c` and depth sum `depth` shows (`prm.show`).
pub fn shown(prm: &ViewTilesGpu, c: [f32; 4], depth: f32) -> [f32; 4] {
    let a = c[3].clamp(0.0, 1.0);
    match prm.show {
        1 if c[3] < EMPTY => [0.0, 0.0, 0.0, 1.0],
        1 => {
            let t = ((depth / c[3] - prm.near) / (prm.far - prm.near)).clamp(0.0, 1.0);
            let rgb = turbo(t);
            [rgb[0] * a, rgb[1] * a, rgb[2] * a, 1.0]
        }
        2 => [a, a, a, 1.0],
        _ => c,
    }
}

/// `store`: the tile's pixels whose rays all have samples go into `image` (`prm.row_words`
/// words a row, from row `prm.row0`) from the tile's `ranges` (per ray), `color` and `depth`
/// (per pixel); the cursor moves past the last of them.
pub fn store(
    prm: &ViewTilesGpu,
    cursor: &mut CursorGpu,
    ranges: &[[u32; 2]],
    color: &[[f32; 4]],
    depth: &[f32],
    image: &mut [u32],
) {
    let k = prm.rays_per_pixel as usize;
    let kept = |i: usize| ranges[i * k..(i + 1) * k].iter().all(|r| r[0] != DROPPED);
    let n = cursor.n_pixels as usize;
    let stored = (0..n).take_while(|&i| kept(i)).count();
    let unorm = |x: f32| (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u32;
    let bytes = |c: [f32; 4]| unorm(c[0]) | unorm(c[1]) << 8 | unorm(c[2]) << 16 | unorm(c[3]) << 24;
    for (i, (&c, &z)) in color.iter().zip(depth).enumerate().take(stored) {
        let c = shown(prm, c, z);
        let p = cursor.first as usize + i;
        let (x, y) = (p % prm.width as usize, p / prm.width as usize);
        let row = (y - prm.row0 as usize) * prm.row_words as usize;
        match prm.format {
            f if f == Format::Rgba32Float as u32 => {
                for (j, v) in c.iter().enumerate() {
                    image[row + 4 * x + j] = v.to_bits();
                }
            }
            f if f == Format::Bgra8 as u32 => image[row + x] = bytes([c[2], c[1], c[0], c[3]]),
            _ => image[row + x] = bytes(c),
        }
    }
    if stored > 0 {
        cursor.next = cursor.first + stored as u32;
    }
}
