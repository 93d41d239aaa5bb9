//! The seed's loss for the reference step: the mean squared error over the step's rays.

/// Sum of squared errors and dL/dC for `L = sum / (3 * total_rays)`.
pub fn mse(colors: &[[f64; 4]], targets: &[[f64; 3]], total_rays: usize) -> (f64, Vec<[f64; 3]>) {
    let scale = 2.0 / (3.0 * total_rays as f64);
    let mut sum = 0.0;
    let grads = colors
        .iter()
        .zip(targets)
        .map(|(c, t)| {
            let diff = [0, 1, 2].map(|k| c[k] - t[k]);
            sum += diff.iter().map(|d| d * d).sum::<f64>();
            diff.map(|d| d * scale)
        })
        .collect();
    (sum, grads)
}
