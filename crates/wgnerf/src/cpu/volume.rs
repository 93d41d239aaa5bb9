//! Reference of `shaders/volume.wgsl`: the march with early termination, the loss and the
//! backward over packed ray ranges.

use crate::kernels::volume::{Activation, Background, Loss};

pub const DROPPED: u32 = u32::MAX;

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

/// d sigma / d sigma_hat, as the shader takes it (exp's argument clamped to [-15, 15]).
pub fn density_derivative(act: Activation, sh: f64) -> f64 {
    match act {
        Activation::Exp => sh.clamp(-15.0, 15.0).exp(),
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
    /// N, the samples before termination.
    pub used: u32,
}

/// The march over `count` samples from `first`, stopping before the first sample whose
/// transmittance is below `min_transmittance`.
pub fn march(s: &Samples, act: Activation, min_transmittance: f64, first: u32, count: u32) -> March {
    let mut m = March { fg: [0.0; 3], trans: 1.0, depth_t: 0.0, used: 0 };
    let mut optical = 0.0;
    while m.used < count && m.trans >= min_transmittance {
        let i = (first + m.used) as usize;
        let tau = density(act, s.sigma_hat[i]) * s.dt[i];
        let w = m.trans * -(-tau).exp_m1();
        for k in 0..3 {
            m.fg[k] += w * s.rgb[i][k];
        }
        m.depth_t += w * s.t[i];
        optical += tau;
        m.trans = (-optical).exp();
        m.used += 1;
    }
    m
}

/// The background of `ray` in step `step`.
pub fn background(bg: Background, step: u32, ray: u32) -> [f64; 3] {
    match bg {
        Background::Constant(c) => c.map(f64::from),
        Background::Random { seed } => crate::rng::background(seed, step, ray).map(f64::from),
    }
}

/// One ray's loss (divided by 3 n_rays) and dL/dC.
pub fn ray_loss(loss: Loss, color: [f64; 3], target: [f64; 3], n_rays: u32) -> (f64, [f64; 3]) {
    let scale = 1.0 / (3.0 * n_rays as f64);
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

/// The largest |d^2 L / dC^2| of [`ray_loss`] per channel.
fn loss_curvature(loss: Loss, n_rays: u32) -> f64 {
    let scale = 1.0 / (3.0 * n_rays as f64);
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
}

/// One ray's colour and target on its background, and its march.
fn ray_colour(
    s: &Samples,
    set: &TrainSettings,
    range: [u32; 2],
    target: [f64; 4],
    ray: u32,
) -> (March, [f64; 3], [f64; 3], [f64; 3]) {
    let m = march(s, set.activation, set.min_transmittance, range[0], range[1]);
    let bg = background(set.background, set.step, ray);
    let color = [0, 1, 2].map(|k| m.fg[k] + m.trans * bg[k]);
    let tgt = [0, 1, 2].map(|k| target[k] * target[3] + (1.0 - target[3]) * bg[k]);
    (m, bg, color, tgt)
}

/// The loss of ray `ray` alone (0 if dropped), for finite differences.
pub fn ray_loss_of(
    s: &Samples,
    set: &TrainSettings,
    ranges: &[[u32; 2]],
    targets: &[[f64; 4]],
    ray: usize,
) -> f64 {
    if ranges[ray][0] == DROPPED {
        return 0.0;
    }
    let (_, _, color, tgt) = ray_colour(s, set, ranges[ray], targets[ray], ray as u32);
    ray_loss(set.loss, color, tgt, ranges.len() as u32).0
}

/// Forward, loss and backward of every ray of the batch (`ranges.len()` rays).
pub fn train(s: &Samples, set: &TrainSettings, ranges: &[[u32; 2]], targets: &[[f64; 4]]) -> Training {
    let n = s.dt.len();
    let mut out = Training {
        loss: 0.0,
        d_sigma: vec![0.0; n],
        d_sigma_scale: vec![0.0; n],
        d_rgb: vec![[0.0; 3]; n],
        d_rgb_scale: vec![[0.0; 3]; n],
        used: Vec::new(),
    };
    for (ray, &range) in ranges.iter().enumerate() {
        if range[0] == DROPPED {
            out.used.push(0);
            continue;
        }
        let (m, bg, color, tgt) = ray_colour(s, set, range, targets[ray], ray as u32);
        out.used.push(m.used);
        let (l, g) = ray_loss(set.loss, color, tgt, ranges.len() as u32);
        out.loss += l;
        let g_terms = [0, 1, 2].map(|k| {
            g[k].abs() + loss_curvature(set.loss, ranges.len() as u32) * (color[k].abs() + tgt[k].abs())
        });
        // dC/dtau_i = T_{i+1} c_i - sum_{j>i} w_j c_j - T_N bg, the sum as total - prefix.
        let (mut trans, mut optical, mut prefix) = (1.0, 0.0, [0.0; 3]);
        for i in (range[0]..range[0] + m.used).map(|i| i as usize) {
            let tau = density(set.activation, s.sigma_hat[i]) * s.dt[i];
            let w = trans * -(-tau).exp_m1();
            optical += tau;
            let next = (-optical).exp();
            let c = s.rgb[i];
            let (mut d_tau, mut terms) = (0.0, 0.0);
            for k in 0..3 {
                prefix[k] += w * c[k];
                d_tau += g[k] * (next * c[k] - (m.fg[k] - prefix[k]) - m.trans * bg[k]);
                terms += g_terms[k]
                    * (next * c[k].abs() + m.fg[k].abs() + prefix[k].abs() + m.trans * bg[k].abs());
            }
            let d_tau_d_sigma_hat = s.dt[i] * density_derivative(set.activation, s.sigma_hat[i]);
            out.d_sigma[i] = d_tau * d_tau_d_sigma_hat;
            out.d_sigma_scale[i] = terms * d_tau_d_sigma_hat.abs();
            out.d_rgb[i] = g.map(|gk| w * gk);
            out.d_rgb_scale[i] = g_terms.map(|gk| w * gk);
            trans = next;
        }
    }
    out
}

/// The render entry: (rgb on `background`, opacity) and z-depth `sum_i w_i t_i / |d|` per ray.
pub fn render(
    s: &Samples,
    act: Activation,
    min_transmittance: f64,
    background: [f64; 3],
    ranges: &[[u32; 2]],
    norms: &[f64],
) -> (Vec<[f64; 4]>, Vec<f64>) {
    ranges
        .iter()
        .zip(norms)
        .map(|(&range, &norm)| {
            let m = if range[0] == DROPPED {
                March { fg: [0.0; 3], trans: 1.0, depth_t: 0.0, used: 0 }
            } else {
                march(s, act, min_transmittance, range[0], range[1])
            };
            let c = [0, 1, 2].map(|k| m.fg[k] + m.trans * background[k]);
            ([c[0], c[1], c[2], 1.0 - m.trans], m.depth_t / norm)
        })
        .unzip()
}
