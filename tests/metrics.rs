//! PSNR and SSIM: NaN never scores, SSIM matches an independent implementation. Needs no GPU.

use wgnerf::metrics::{mse, psnr, ssim};

#[test]
fn psnr_of_a_broken_render_is_nan() {
    assert!(psnr(f64::NAN).is_nan());
    assert!(psnr(f64::INFINITY).is_nan());
    assert!((psnr(0.01) - 20.0).abs() < 1e-12);
    assert_eq!(psnr(0.0), 200.0, "a perfect match is capped");
    let target = [[0.5; 3]; 4];
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut pred = [[0.5f32; 3]; 4];
        pred[2][1] = bad;
        assert!(mse(&pred, &target).is_nan(), "{bad} hides in the MSE");
        assert!(psnr(mse(&pred, &target)).is_nan(), "{bad} scores");
        let mut image = vec![[0.5f32; 3]; 144];
        image[20][1] = bad;
        assert!(ssim(&image, &[[0.5; 3]; 144], 12, 12).unwrap().is_nan(), "{bad} hides in the SSIM");
    }
    // Out-of-range but finite predictions are clipped, as the reference does.
    assert_eq!(mse(&[[1.7, -0.2, 0.5]], &[[1.0, 0.0, 0.5]]), 0.0);
    // A prediction of another length than its target does not score.
    assert!(mse(&[[0.5; 3]; 3], &target).is_nan(), "a short prediction scores");
    assert!(mse(&[[0.5; 3]; 4], &[]).is_nan(), "an empty target scores");
}

/// The test images of the cross-check, `W`×`H` RGB: pair A smooth, pair B textured (integer
/// hashes, exact in any language). Predictions are f32 as rendered.
const W: u32 = 23;
const H: u32 = 17;

fn pair(which: char) -> (Vec<[f32; 3]>, Vec<[f64; 3]>) {
    let (mut pred, mut target) = (Vec::new(), Vec::new());
    for y in 0..H as i64 {
        for x in 0..W as i64 {
            let mut p = [0.0f32; 3];
            let mut t = [0.0f64; 3];
            for c in 0..3i64 {
                let (xf, yf, cf) = (x as f64, y as f64, c as f64);
                if which == 'A' {
                    t[c as usize] = 0.5 + 0.45 * (0.37 * xf + 0.23 * yf + 1.1 * cf).sin();
                    p[c as usize] = (t[c as usize] + 0.25 * (0.091 * xf * yf + 0.5 * cf).cos() - 0.05) as f32;
                } else {
                    t[c as usize] = ((x * 73 + y * 151 + c * 29) % 97) as f64 / 96.0;
                    p[c as usize] =
                        (((x * 31 + y * 17 + c * 53) % 89) as f64 / 88.0 * 0.6 + t[c as usize] * 0.4) as f32;
                }
            }
            pred.push(p);
            target.push(t);
        }
    }
    (pred, target)
}

/// Reference values computed once, offline, with scikit-image 0.26.0 on the same images
/// (built by the same formulas in numpy, predictions cast to float32, clipped to [0, 1]):
/// `skimage.metrics.structural_similarity(pred, target, gaussian_weights=True, sigma=1.5,
/// use_sample_covariance=False, data_range=1.0, channel_axis=2)`; an independent numpy
/// version of mip-NeRF's `compute_ssim` (scipy.signal.convolve2d 'valid' with the 11×11
/// Gaussian) agrees to 5e-16.
#[test]
fn ssim_matches_scikit_image() {
    for (which, want) in [('A', 0.6452055444712258), ('B', 0.5282868681283645)] {
        let (pred, target) = pair(which);
        let got = ssim(&pred, &target, W, H).unwrap();
        assert!((got - want).abs() < 1e-9, "pair {which}: {got} vs skimage {want}");
    }
    let (_, target) = pair('A');
    let same: Vec<[f32; 3]> = target.iter().map(|t| t.map(|v| v as f32)).collect();
    assert!((ssim(&same, &target, W, H).unwrap() - 1.0).abs() < 1e-6, "an image matches itself");
}

#[test]
fn ssim_checks_sizes() {
    let (pred, target) = pair('A');
    let err = ssim(&pred, &target, W + 1, H).unwrap_err().to_string();
    assert!(err.contains("pixels"), "{err}");
    let err = ssim(&[[0.0; 3]; 100], &[[0.0; 3]; 100], 10, 10).unwrap_err().to_string();
    assert!(err.contains("at least 11x11"), "{err}");
}
