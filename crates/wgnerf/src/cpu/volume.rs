//! Reference of `shaders/volume.wgsl`: the march with early termination, the loss and the
//! backward over packed ray ranges.

pub use crate::kernels::march::DROPPED;
use crate::kernels::march::RESUME_DONE;
use crate::kernels::volume::{Activation, Background, Loss};

/// Packed samples with what the volume pass reads of them.
#[derive(Clone, Debug, Default)]
pub struct Samples {
    /// Distance along the unit direction.
    pub t: Vec<f64>,
    pub dt: Vec<f64>,
    pub sigma_hat: Vec<f64>,
    pub rgb: Vec<[f64; 3]>,
}

pub fn density(act: Activation, sh: f64) -> f64 {
    match act {
        Activation::Exp => sh.exp(),
        Activation::Relu => sh.max(0.0),
    }
}

/// d sigma / d sigma_hat, as the shaders take it (exp's argument clamped).
pub fn density_derivative(act: Activation, sh: f64) -> f64 {
    let c = crate::kernels::volume::SIGMA_HAT_CLAMP as f64;
    match act {
        Activation::Exp => sh.clamp(-c, c).exp(),
        Activation::Relu => f64::from(u8::from(sh > 0.0)),
    }
}

/// One ray's march.
#[derive(Clone, Copy, Debug)]
pub struct March {
    /// sum_i w_i c_i.
    pub fg: [f64; 3],
    /// T_N.
    pub trans: f64,
    /// sum_i w_i t_i.
    pub depth_t: f64,
    /// N, the samples before termination (of the last call of [`march_on`]).
    pub used: u32,
    /// sum_i tau_i: T_N = exp(-optical).
    pub optical: f64,
}

impl March {
    /// Before any sample.
    pub const UNMARCHED: March = March { fg: [0.0; 3], trans: 1.0, depth_t: 0.0, used: 0, optical: 0.0 };
}

/// Where a march stops, and what it takes for empty space.
#[derive(Clone, Copy, Debug)]
pub struct Stop {
    /// A ray stops before the first sample that finds its transmittance below this.
    pub min_transmittance: f64,
    /// Samples of optical thickness below this are skipped: no weight, no part of the
    /// transmittance (the shaders' `min_tau`; 0 for none).
    pub min_tau: f64,
}

impl Stop {
    /// Stopping below `min_transmittance`, skipping nothing.
    pub fn at(min_transmittance: f64) -> Stop {
        Stop { min_transmittance, min_tau: 0.0 }
    }
}

/// The march over `count` samples from `first`, as `stop` says.
pub fn march(s: &Samples, act: Activation, stop: Stop, first: u32, count: u32) -> March {
    march_on(s, act, stop, March::UNMARCHED, first, count)
}

/// [`march`] going on from `start` (a ray's march so far); `used` counts the samples visited,
/// skipped ones too.
pub fn march_on(s: &Samples, act: Activation, stop: Stop, start: March, first: u32, count: u32) -> March {
    let mut m = March { used: 0, ..start };
    while m.used < count && m.trans >= stop.min_transmittance {
        let i = (first + m.used) as usize;
        let tau = density(act, s.sigma_hat[i]) * s.dt[i];
        if tau < stop.min_tau {
            m.used += 1;
            continue;
        }
        let w = m.trans * -(-tau).exp_m1();
        for k in 0..3 {
            m.fg[k] += w * s.rgb[i][k];
        }
        m.depth_t += w * s.t[i];
        m.optical += tau;
        m.trans = (-m.optical).exp();
        m.used += 1;
    }
    m
}

/// sum_{i,j<N} w_i w_j |t_i - t_j| + 1/3 sum_{i<N} w_i^2 dt_i over the `used` samples from
/// `first`: the distortion loss, unweighted, by its definition, every pair (the shader's
/// running sums are another way to it).
fn distortion(s: &Samples, act: Activation, first: u32, used: u32) -> f64 {
    let idx: Vec<usize> = (first..first + used).map(|i| i as usize).collect();
    let (w, _) = ray_weights(s, act, &idx);
    let mut d = 0.0;
    for (a, &i) in idx.iter().enumerate() {
        for (b, &j) in idx.iter().enumerate() {
            d += w[a] * w[b] * (s.t[i] - s.t[j]).abs();
        }
        d += w[a] * w[a] * s.dt[i] / 3.0;
    }
    d
}

/// The background of `pixel` in step `step`.
pub fn background(bg: Background, step: u32, pixel: u32) -> [f64; 3] {
    match bg {
        Background::Constant(c) => c.map(f64::from),
        Background::Random { seed } => crate::rng::background(seed, step, pixel).map(f64::from),
    }
}

/// One pixel's loss (divided by 3 n_pixels) and dL/dC.
pub fn pixel_loss(loss: Loss, color: [f64; 3], target: [f64; 3], n_pixels: u32) -> (f64, [f64; 3]) {
    let scale = 1.0 / (3.0 * n_pixels as f64);
    let mut l = 0.0;
    let mut g = [0.0; 3];
    for k in 0..3 {
        let d = color[k] - target[k];
        let (lk, gk) = match loss {
            Loss::L2 => (d * d, 2.0 * d),
            Loss::Huber { delta } => {
                let delta = delta as f64;
                if d.abs() <= delta {
                    (0.5 * d * d / delta, d / delta)
                } else {
                    (d.abs() - 0.5 * delta, d.signum())
                }
            }
        };
        l += lk * scale;
        g[k] = gk * scale;
    }
    (l, g)
}

/// What the training entry computes.
#[derive(Clone, Debug)]
pub struct Training {
    /// The batch's loss (the sum of the shader's partials).
    pub loss: f64,
    /// Per sample (0 for samples no ray owns as well as behind termination).
    pub d_sigma: Vec<f64>,
    /// Per sample, the magnitude of the terms that `d_sigma` sums (and partly cancels),
    /// with dL/dC taken as its own terms (the colour and the target it is a difference of):
    /// the scale f32 rounding in `d_sigma` is relative to.
    pub d_sigma_scale: Vec<f64>,
    pub d_rgb: Vec<[f64; 3]>,
    /// As `d_sigma_scale`, for `d_rgb`.
    pub d_rgb_scale: Vec<[f64; 3]>,
    pub used: Vec<u32>,
}

/// The largest |d^2 L / dC^2| of [`pixel_loss`] per channel.
fn loss_curvature(loss: Loss, n_pixels: u32) -> f64 {
    let scale = 1.0 / (3.0 * n_pixels as f64);
    match loss {
        Loss::L2 => 2.0 * scale,
        Loss::Huber { delta } => scale / delta as f64,
    }
}

/// The settings of one training pass.
#[derive(Clone, Copy, Debug)]
pub struct TrainSettings {
    pub activation: Activation,
    pub loss: Loss,
    pub min_transmittance: f64,
    pub background: Background,
    pub step: u32,
    /// Rays a pixel has, consecutive.
    pub sub_rays: u32,
    /// The distortion loss's weight per unit of t, averaged over the rays (0: none).
    pub distortion: f64,
    /// Pixels the loss is a mean over (`None`: the batch's).
    pub loss_pixels: Option<u32>,
}

/// One pixel's marches, background, colour (the mean of its rays') and target on the
/// background.
struct Pixel {
    marches: Vec<March>,
    bg: [f64; 3],
    color: [f64; 3],
    target: [f64; 3],
}

/// `None` when a ray of the pixel was dropped.
fn pixel_colour(
    s: &Samples,
    set: &TrainSettings,
    ranges: &[[u32; 2]],
    target: [f64; 4],
    pixel: usize,
) -> Option<Pixel> {
    let k = set.sub_rays as usize;
    let rays = &ranges[pixel * k..][..k];
    if rays.iter().any(|r| r[0] == DROPPED) {
        return None;
    }
    let marches: Vec<March> =
        rays.iter().map(|r| march(s, set.activation, Stop::at(set.min_transmittance), r[0], r[1])).collect();
    let bg = background(set.background, set.step, pixel as u32);
    let color = [0, 1, 2].map(|c| marches.iter().map(|m| m.fg[c] + m.trans * bg[c]).sum::<f64>() / k as f64);
    let target = [0, 1, 2].map(|c| target[c] * target[3] + (1.0 - target[3]) * bg[c]);
    Some(Pixel { marches, bg, color, target })
}

/// What the backward differentiates for pixel `pixel` alone: its loss and its rays'
/// distortion loss (0 if a ray of it was dropped), for finite differences.
pub fn pixel_loss_of(
    s: &Samples,
    set: &TrainSettings,
    ranges: &[[u32; 2]],
    targets: &[[f64; 4]],
    pixel: usize,
) -> f64 {
    let n_pixels = set.loss_pixels.unwrap_or((ranges.len() / set.sub_rays as usize) as u32);
    let lambda = set.distortion / ranges.len() as f64;
    let k = set.sub_rays as usize;
    let rays = &ranges[pixel * k..][..k];
    match pixel_colour(s, set, ranges, targets[pixel], pixel) {
        Some(p) => {
            let d: f64 =
                rays.iter().zip(&p.marches).map(|(r, m)| distortion(s, set.activation, r[0], m.used)).sum();
            pixel_loss(set.loss, p.color, p.target, n_pixels).0 + lambda * d
        }
        None => 0.0,
    }
}

/// Forward, loss and backward of every pixel of the batch (`ranges.len()` rays,
/// `set.sub_rays` a pixel; `targets` per pixel).
pub fn train(s: &Samples, set: &TrainSettings, ranges: &[[u32; 2]], targets: &[[f64; 4]]) -> Training {
    let n = s.dt.len();
    let k = set.sub_rays as usize;
    let n_pixels = (ranges.len() / k) as u32;
    let loss_pixels = set.loss_pixels.unwrap_or(n_pixels);
    let mut out = Training {
        loss: 0.0,
        d_sigma: vec![0.0; n],
        d_sigma_scale: vec![0.0; n],
        d_rgb: vec![[0.0; 3]; n],
        d_rgb_scale: vec![[0.0; 3]; n],
        used: vec![0; ranges.len()],
    };
    for (pixel, &target) in targets.iter().enumerate().take(n_pixels as usize) {
        let Some(Pixel { marches, bg, color, target: tgt }) = pixel_colour(s, set, ranges, target, pixel)
        else {
            continue;
        };
        let (l, g) = pixel_loss(set.loss, color, tgt, loss_pixels);
        out.loss += l;
        // Each ray's share of dL/dC.
        let g = g.map(|g| g / k as f64);
        let curvature = loss_curvature(set.loss, loss_pixels) / k as f64;
        let g_terms = [0, 1, 2].map(|c| g[c].abs() + curvature * (color[c].abs() + tgt[c].abs()));
        for (j, m) in marches.iter().enumerate() {
            let ray = pixel * k + j;
            let range = ranges[ray];
            out.used[ray] = m.used;
            let idx: Vec<usize> = (range[0]..range[0] + m.used).map(|i| i as usize).collect();
            let (w, next) = ray_weights(s, set.activation, &idx);
            let dist = distortion_backward(s, &idx, &w, &next, set.distortion / ranges.len() as f64);
            // dC/dtau_i = T_{i+1} c_i - sum_{j>i} w_j c_j - T_N bg, the sum as total - prefix.
            let mut prefix = [0.0; 3];
            for (a, &i) in idx.iter().enumerate() {
                let c = s.rgb[i];
                let (mut d_tau, mut terms) = (dist.d_tau[a], dist.terms[a]);
                for q in 0..3 {
                    prefix[q] += w[a] * c[q];
                    d_tau += g[q] * (next[a] * c[q] - (m.fg[q] - prefix[q]) - m.trans * bg[q]);
                    terms += g_terms[q]
                        * (next[a] * c[q].abs() + m.fg[q].abs() + prefix[q].abs() + m.trans * bg[q].abs());
                }
                let d_tau_d_sigma_hat = s.dt[i] * density_derivative(set.activation, s.sigma_hat[i]);
                out.d_sigma[i] = d_tau * d_tau_d_sigma_hat;
                out.d_sigma_scale[i] = terms * d_tau_d_sigma_hat.abs();
                out.d_rgb[i] = g.map(|gq| w[a] * gq);
                out.d_rgb_scale[i] = g_terms.map(|gq| w[a] * gq);
            }
        }
    }
    out
}

/// The weights w_i and transmittances T_{i+1} of the samples `idx` of one ray.
fn ray_weights(s: &Samples, act: Activation, idx: &[usize]) -> (Vec<f64>, Vec<f64>) {
    let (mut w, mut next, mut optical) = (Vec::new(), Vec::new(), 0.0f64);
    for &i in idx {
        let tau = density(act, s.sigma_hat[i]) * s.dt[i];
        w.push((-optical).exp() * -(-tau).exp_m1());
        optical += tau;
        next.push((-optical).exp());
    }
    (w, next)
}

/// The distortion loss's dL/dtau of a ray's samples `idx` (weight `lambda`), and the
/// magnitude of the terms the shader's running sums give it by.
struct DistortionBackward {
    d_tau: Vec<f64>,
    terms: Vec<f64>,
}

fn distortion_backward(
    s: &Samples,
    idx: &[usize],
    w: &[f64],
    next: &[f64],
    lambda: f64,
) -> DistortionBackward {
    let n = idx.len();
    // dD/dw_i = 2 sum_j w_j |t_i - t_j| + 2/3 w_i dt_i; d w_i/d tau_i = T_{i+1}, d w_j/d tau_i
    // = -w_j for j > i.
    let d_w: Vec<f64> = (0..n)
        .map(|a| {
            2.0 * (0..n).map(|b| w[b] * (s.t[idx[a]] - s.t[idx[b]]).abs()).sum::<f64>()
                + 2.0 / 3.0 * w[a] * s.dt[idx[a]]
        })
        .collect();
    let d_tau = (0..n)
        .map(|a| lambda * (d_w[a] * next[a] - (a + 1..n).map(|b| d_w[b] * w[b]).sum::<f64>()))
        .collect();
    // The shader: t_i (2 W_<i - W) + S - 2 S_<i for the pairs, and the suffix as 2 D minus
    // the prefix of w dD/dw.
    let (total_w, total_s) = (w.iter().sum::<f64>(), (0..n).map(|a| w[a] * s.t[idx[a]]).sum::<f64>());
    let (mut w_pre, mut s_pre) = (0.0, 0.0);
    let mut d_w_terms = Vec::with_capacity(n);
    for a in 0..n {
        let t = s.t[idx[a]].abs();
        d_w_terms.push(
            2.0 * (t * (2.0 * w_pre + total_w) + total_s + 2.0 * s_pre) + 2.0 / 3.0 * w[a] * s.dt[idx[a]],
        );
        w_pre += w[a];
        s_pre += w[a] * s.t[idx[a]];
    }
    let total: f64 = (0..n).map(|a| w[a] * d_w_terms[a]).sum();
    let mut pre = 0.0;
    let terms = (0..n)
        .map(|a| {
            pre += w[a] * d_w_terms[a];
            lambda.abs() * (d_w_terms[a] * next[a] + total + pre)
        })
        .collect();
    DistortionBackward { d_tau, terms }
}

/// The render entry: per pixel, the mean over its `sub_rays` rays of (rgb on `background`,
/// opacity) and of the z-depth `sum_i w_i t_i / |d|`.
pub fn render(
    s: &Samples,
    act: Activation,
    stop: Stop,
    background: [f64; 3],
    ranges: &[[u32; 2]],
    norms: &[f64],
    sub_rays: u32,
) -> (Vec<[f64; 4]>, Vec<f64>) {
    let marches: Vec<March> = ranges
        .iter()
        .map(
            |&range| {
                if range[0] == DROPPED {
                    March::UNMARCHED
                } else {
                    march(s, act, stop, range[0], range[1])
                }
            },
        )
        .collect();
    render_finish(&marches, background, norms, sub_rays)
}

/// The `render_round` entry: each ray's samples of the round composited onto its march so far
/// (`carry`), a ray found below `stop.min_transmittance` set done in `resume` (a dropped ray
/// waits; a ray done with no samples is left alone). Returns the rays not done.
pub fn render_round(
    s: &Samples,
    act: Activation,
    stop: Stop,
    ranges: &[[u32; 2]],
    carry: &mut [March],
    resume: &mut [[u32; 4]],
) -> u32 {
    let mut alive = 0;
    for (r, &range) in ranges.iter().enumerate() {
        if resume[r][3] == RESUME_DONE && range[1] == 0 {
            continue;
        }
        if range[0] != DROPPED {
            carry[r] = march_on(s, act, stop, carry[r], range[0], range[1]);
            if carry[r].trans < stop.min_transmittance {
                resume[r][3] = RESUME_DONE;
            }
        }
        alive += u32::from(resume[r][3] != RESUME_DONE);
    }
    alive
}

/// The `render_finish` entry: [`render`]'s pixels from each ray's whole march.
pub fn render_finish(
    marches: &[March],
    background: [f64; 3],
    norms: &[f64],
    sub_rays: u32,
) -> (Vec<[f64; 4]>, Vec<f64>) {
    let k = sub_rays as usize;
    let per_ray: Vec<([f64; 4], f64)> = marches
        .iter()
        .zip(norms)
        .map(|(m, &norm)| {
            let c = [0, 1, 2].map(|q| m.fg[q] + m.trans * background[q]);
            ([c[0], c[1], c[2], 1.0 - m.trans], m.depth_t / norm)
        })
        .collect();
    per_ray
        .chunks_exact(k)
        .map(|rays| {
            let color = [0, 1, 2, 3].map(|q| rays.iter().map(|r| r.0[q]).sum::<f64>() / k as f64);
            (color, rays.iter().map(|r| r.1).sum::<f64>() / k as f64)
        })
        .unzip()
}
