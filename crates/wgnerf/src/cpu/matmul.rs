//! Reference of `shaders/matmul.wgsl`, the yardstick: y = x w, row-major.

/// y (`n` × `m`) = x (`n` × `k`) w (`k` × `m`).
pub fn matmul(x: &[f64], w: &[f64], n: usize, k: usize, m: usize) -> Vec<f64> {
    (0..n * m).map(|i| (0..k).map(|kk| x[(i / m) * k + kk] * w[kk * m + i % m]).sum()).collect()
}
