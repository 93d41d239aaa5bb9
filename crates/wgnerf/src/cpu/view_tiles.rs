//! Reference of `shaders/view_tiles.wgsl`.

use crate::kernels::march::DROPPED;
use crate::kernels::view_tiles::{CursorGpu, Format, ViewTilesGpu};
use crate::kernels::BatchGpu;

/// `next`: the tile at the cursor, and the batch sized for it.
pub fn next(prm: &ViewTilesGpu, cursor: &mut CursorGpu) -> BatchGpu {
    let first = cursor.next.min(prm.end);
    let n = prm.tile_pixels.min(prm.end - first);
    cursor.first = first;
    cursor.n_pixels = n;
    let n_rays = n * prm.rays_per_pixel;
    BatchGpu { n_rays, n_samples: n_rays * prm.samples_per_ray, n_points: 0, first_ray: 0 }
}

/// `store`: the tile's pixels whose rays all have samples go into `image` (`prm.row_words`
/// words a row, from row `prm.row0`) from the tile's `ranges` (per ray) and `color` (per pixel); the cursor moves
/// past the last of them.
pub fn store(
    prm: &ViewTilesGpu,
    cursor: &mut CursorGpu,
    ranges: &[[u32; 2]],
    color: &[[f32; 4]],
    image: &mut [u32],
) {
    let k = prm.rays_per_pixel as usize;
    let kept = |i: usize| ranges[i * k..(i + 1) * k].iter().all(|r| r[0] != DROPPED);
    let n = cursor.n_pixels as usize;
    let stored = (0..n).take_while(|&i| kept(i)).count();
    let unorm = |x: f32| (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u32;
    let bytes = |c: [f32; 4]| unorm(c[0]) | unorm(c[1]) << 8 | unorm(c[2]) << 16 | unorm(c[3]) << 24;
    for (i, &c) in color.iter().enumerate().take(stored) {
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
