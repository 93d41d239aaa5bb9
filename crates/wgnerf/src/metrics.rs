//! Image metrics: PSNR and SSIM on [0, 1] values, as NeRF papers report them.
//!
//! A prediction that is not finite anywhere scores NaN: a broken render must never read as a
//! good one.

use crate::error::{Error, Result};

/// PSNR in dB of an MSE on [0, 1] values; NaN for a NaN or infinite MSE (a perfect match is
/// capped at 200 dB).
pub fn psnr(mse: f64) -> f64 {
    if !mse.is_finite() {
        return f64::NAN;
    }
    -10.0 * mse.max(1e-20).log10()
}

/// A predicted value as the metrics see it: clipped to [0, 1] (as the reference does), but a
/// non-finite value stays NaN so that it shows in the score.
fn clip(p: f32) -> f64 {
    if p.is_finite() {
        p.clamp(0.0, 1.0) as f64
    } else {
        f64::NAN
    }
}

/// MSE between a prediction (clipped to [0, 1]) and a target; NaN if any predicted value is
/// NaN or infinite, or if they are not of one length.
pub fn mse(pred: &[[f32; 3]], target: &[[f64; 3]]) -> f64 {
    if pred.len() != target.len() {
        return f64::NAN;
    }
    let sum: f64 =
        pred.iter().zip(target).map(|(p, t)| (0..3).map(|c| (clip(p[c]) - t[c]).powi(2)).sum::<f64>()).sum();
    sum / (3 * pred.len().max(1)) as f64
}

/// Side of SSIM's Gaussian window: images smaller than this have no SSIM.
pub const SSIM_WINDOW: u32 = 11;
const SSIM_SIGMA: f64 = 1.5;
const SSIM_K1: f64 = 0.01;
const SSIM_K2: f64 = 0.03;

/// The normalised 11-tap Gaussian, σ 1.5.
fn gaussian() -> [f64; SSIM_WINDOW as usize] {
    let half = (SSIM_WINDOW / 2) as f64;
    let mut w = [0.0; SSIM_WINDOW as usize];
    for (i, v) in w.iter_mut().enumerate() {
        *v = (-0.5 * ((i as f64 - half) / SSIM_SIGMA).powi(2)).exp();
    }
    let sum: f64 = w.iter().sum();
    w.map(|v| v / sum)
}

/// 'Valid' separable filtering of a `w`×`h` plane: `(w - 10)`×`(h - 10)` values.
fn filter_valid(plane: &[f64], w: usize, h: usize, g: &[f64]) -> Vec<f64> {
    let k = g.len();
    let (ow, oh) = (w + 1 - k, h + 1 - k);
    let mut rows = vec![0.0; ow * h];
    for y in 0..h {
        for x in 0..ow {
            rows[y * ow + x] = (0..k).map(|i| g[i] * plane[y * w + x + i]).sum();
        }
    }
    let mut out = vec![0.0; ow * oh];
    for y in 0..oh {
        for x in 0..ow {
            out[y * ow + x] = (0..k).map(|i| g[i] * rows[(y + i) * ow + x]).sum();
        }
    }
    out
}

/// SSIM (Wang et al. 2004) of a prediction (clipped to [0, 1]; NaN if any value is not
/// finite) against a target, both `width`×`height` row-major RGB: 11×11 Gaussian window
/// σ 1.5, K1 0.01, K2 0.03, data range 1, over the window's valid positions (no padding), per
/// channel, averaged over channels: the usual NeRF evaluation (mip-NeRF's JAX code, and
/// `skimage.metrics.structural_similarity(gaussian_weights=True, sigma=1.5,
/// use_sample_covariance=False, data_range=1)`).
pub fn ssim(pred: &[[f32; 3]], target: &[[f64; 3]], width: u32, height: u32) -> Result<f64> {
    let n = width as usize * height as usize;
    if pred.len() != n || target.len() != n {
        return Err(Error::config(format!(
            "SSIM of a {width}x{height} image needs {n} pixels, got {} predicted and {} target",
            pred.len(),
            target.len()
        )));
    }
    if width < SSIM_WINDOW || height < SSIM_WINDOW {
        return Err(Error::config(format!(
            "SSIM needs images of at least {SSIM_WINDOW}x{SSIM_WINDOW} pixels, got {width}x{height}"
        )));
    }
    let (w, h) = (width as usize, height as usize);
    let g = gaussian();
    let (c1, c2) = (SSIM_K1.powi(2), SSIM_K2.powi(2));
    let mut total = 0.0;
    for c in 0..3 {
        let x: Vec<f64> = pred.iter().map(|p| clip(p[c])).collect();
        let y: Vec<f64> = target.iter().map(|t| t[c]).collect();
        let prod = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).collect::<Vec<f64>>();
        let [mx, my, mxx, myy, mxy] = [x.clone(), y.clone(), prod(&x, &x), prod(&y, &y), prod(&x, &y)]
            .map(|p| filter_valid(&p, w, h, &g));
        let mut sum = 0.0;
        for i in 0..mx.len() {
            let (sx, sy, sxy) = (mxx[i] - mx[i] * mx[i], myy[i] - my[i] * my[i], mxy[i] - mx[i] * my[i]);
            sum += (2.0 * mx[i] * my[i] + c1) * (2.0 * sxy + c2)
                / ((mx[i] * mx[i] + my[i] * my[i] + c1) * (sx + sy + c2));
        }
        total += sum / mx.len() as f64;
    }
    Ok(total / 3.0)
}
