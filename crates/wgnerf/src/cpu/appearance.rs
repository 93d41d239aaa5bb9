//! Reference of `shaders/appearance.wgsl`: the per-image embeddings in the colour MLP's input
//! rows, and their gradient.

use crate::kernels::march::DROPPED;

/// The mean of the `width`-float embeddings in `table`.
pub fn mean(table: &[f64], width: usize) -> Vec<f64> {
    let n = (table.len() / width).max(1);
    (0..width).map(|k| table.iter().skip(k).step_by(width).sum::<f64>() / n as f64).collect()
}

/// The embedding of each of `n_samples` samples, `width` floats each: ray r's image
/// `images[r]`'s for the samples of its range `ranges[r]` (first, count), the mean for those
/// of no ray (`fill`, then `gather`, on the GPU). Without rays, every sample's is the mean.
pub fn rows(table: &[f64], width: usize, images: &[u32], ranges: &[[u32; 2]], n_samples: usize) -> Vec<f64> {
    let mut out: Vec<f64> = mean(table, width).repeat(n_samples);
    for (r, &[first, count]) in ranges.iter().enumerate() {
        if first == DROPPED {
            continue;
        }
        let e = &table[images[r] as usize * width..][..width];
        for s in first..first + count {
            out[s as usize * width..][..width].copy_from_slice(e);
        }
    }
    out
}

/// dL/d table from dL/d rows (`n_samples` × `width`), over the rays' samples only: what
/// `scatter` adds to the gradient.
pub fn grad(width: usize, n_images: usize, images: &[u32], ranges: &[[u32; 2]], d_rows: &[f64]) -> Vec<f64> {
    let mut g = vec![0.0; n_images * width];
    for (r, &[first, count]) in ranges.iter().enumerate() {
        if first == DROPPED {
            continue;
        }
        let i = images[r] as usize;
        for s in first..first + count {
            for k in 0..width {
                g[i * width + k] += d_rows[s as usize * width + k];
            }
        }
    }
    g
}
