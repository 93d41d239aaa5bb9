//! Image metrics.

/// PSNR in dB of an MSE on [0, 1] values.
pub fn psnr(mse: f64) -> f64 {
    -10.0 * mse.max(1e-20).log10()
}

/// MSE between a prediction (clipped to [0, 1], as the reference does) and a target.
pub fn mse(pred: &[[f32; 3]], target: &[[f64; 3]]) -> f64 {
    let sum: f64 = pred
        .iter()
        .zip(target)
        .map(|(p, t)| (0..3).map(|c| (p[c].clamp(0.0, 1.0) as f64 - t[c]).powi(2)).sum::<f64>())
        .sum();
    sum / (3 * pred.len().max(1)) as f64
}
