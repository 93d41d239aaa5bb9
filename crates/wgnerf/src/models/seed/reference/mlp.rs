//! The seed network in its own parameter order (`network::NetLayout`): forward, backward and
//! weight gradients for the reference step, against which the seed field's two generated MLPs
//! are checked through whole steps.

use crate::models::seed::network::{Activation, Layer, NetLayout};

fn input(l: &Layer, acts: &[f64], enc: &[f64], k: usize) -> f64 {
    let a = l.input.acts_len as usize;
    if k < a {
        acts[l.input.acts_off as usize + k]
    } else {
        enc[l.input.enc_off as usize + k - a]
    }
}

fn activate(a: Activation, z: f64) -> f64 {
    match a {
        Activation::Relu => z.max(0.0),
        Activation::Linear => z,
        Activation::Sigmoid => 1.0 / (1.0 + (-z).exp()),
    }
}

/// Every layer's output for every sample: the activation rows (`acts_stride` each) and the
/// `(sigma, r, g, b)` outputs.
pub fn forward(net: &NetLayout, params: &[f64], enc: &[f64]) -> (Vec<f64>, Vec<[f64; 4]>) {
    let n = enc.len() / net.enc_stride as usize;
    let mut acts = vec![0.0; n * net.acts_stride as usize];
    let mut outs = vec![[0.0; 4]; n];
    for s in 0..n {
        let e = &enc[s * net.enc_stride as usize..][..net.enc_stride as usize];
        let row = s * net.acts_stride as usize;
        for l in &net.layers {
            let mut y = vec![0.0; l.fan_out as usize];
            for (j, yj) in y.iter_mut().enumerate() {
                let mut z = params[l.b_off as usize + j];
                for k in 0..l.fan_in as usize {
                    let x = input(l, &acts[row..row + net.acts_stride as usize], e, k);
                    z += params[l.w_off as usize + k * l.fan_out as usize + j] * x;
                }
                *yj = activate(l.activation, z);
            }
            match (l.act_off, l.name.as_str()) {
                (Some(off), _) => acts[row + off as usize..][..y.len()].copy_from_slice(&y),
                (None, "sigma") => outs[s][0] = y[0],
                (None, _) => outs[s][1..4].copy_from_slice(&y),
            }
        }
    }
    (acts, outs)
}

/// Parameters whose gradient hangs on the sign of a ReLU pre-activation that f32 arithmetic
/// may not get right: the bias and incoming weights of every ReLU unit where some sample's
/// pre-activation `z` lies within `rel` of the magnitude of its terms (`|b| + sum |w x|`).
/// There the GPU and this reference may take opposite sides of the kink for that sample.
pub fn near_kinks(net: &NetLayout, params: &[f64], acts: &[f64], enc: &[f64], rel: f64) -> Vec<bool> {
    let n = enc.len() / net.enc_stride as usize;
    let mut marked = vec![false; net.n_params as usize];
    for s in 0..n {
        let e = &enc[s * net.enc_stride as usize..][..net.enc_stride as usize];
        let a = &acts[s * net.acts_stride as usize..][..net.acts_stride as usize];
        for l in net.layers.iter().filter(|l| l.activation == Activation::Relu) {
            for j in 0..l.fan_out as usize {
                let b = params[l.b_off as usize + j];
                let (mut z, mut mag) = (b, b.abs());
                for k in 0..l.fan_in as usize {
                    let t = params[l.w_off as usize + k * l.fan_out as usize + j] * input(l, a, e, k);
                    z += t;
                    mag += t.abs();
                }
                if z.abs() < rel * mag {
                    marked[l.b_off as usize + j] = true;
                    for k in 0..l.fan_in as usize {
                        marked[l.w_off as usize + k * l.fan_out as usize + j] = true;
                    }
                }
            }
        }
    }
    marked
}

/// Pre-activation gradients of every layer (`dz_stride` per sample) from dL/d(sigma, rgb).
pub fn backward(
    net: &NetLayout,
    params: &[f64],
    acts: &[f64],
    outs: &[[f64; 4]],
    d_out: &[[f64; 4]],
) -> Vec<f64> {
    let n = outs.len();
    let mut dz = vec![0.0; n * net.dz_stride as usize];
    let depth = net.depth();
    let (l_sigma, l_feat, l_dir, l_rgb) =
        (&net.layers[depth], &net.layers[depth + 1], &net.layers[depth + 2], &net.layers[depth + 3]);
    for s in 0..n {
        let a = &acts[s * net.acts_stride as usize..][..net.acts_stride as usize];
        let g = &mut dz[s * net.dz_stride as usize..][..net.dz_stride as usize];
        let (o, d) = (outs[s], d_out[s]);
        g[l_sigma.dz_off as usize] = if o[0] > 0.0 { d[0] } else { 0.0 };
        for c in 0..3 {
            g[l_rgb.dz_off as usize + c] = d[c + 1] * o[c + 1] * (1.0 - o[c + 1]);
        }
        // Gradient w.r.t. the first `width` inputs of layer `l`, from its output gradient.
        let back = |g: &[f64], l: &Layer, width: usize| -> Vec<f64> {
            (0..width)
                .map(|k| {
                    (0..l.fan_out as usize)
                        .map(|j| {
                            params[l.w_off as usize + k * l.fan_out as usize + j] * g[l.dz_off as usize + j]
                        })
                        .sum()
                })
                .collect()
        };
        let mask = |v: Vec<f64>, l: &Layer| -> Vec<f64> {
            let off = l.act_off.expect("hidden layer") as usize;
            v.iter().enumerate().map(|(k, x)| if a[off + k] > 0.0 { *x } else { 0.0 }).collect()
        };
        let h_dir = mask(back(g, l_rgb, l_dir.fan_out as usize), l_dir);
        g[l_dir.dz_off as usize..][..h_dir.len()].copy_from_slice(&h_dir);
        let feat = back(g, l_dir, l_feat.fan_out as usize);
        g[l_feat.dz_off as usize..][..feat.len()].copy_from_slice(&feat);
        let hidden = net.config.hidden as usize;
        let mut last = back(g, l_feat, hidden);
        let dz_sigma = g[l_sigma.dz_off as usize];
        for (k, v) in last.iter_mut().enumerate() {
            *v += params[l_sigma.w_off as usize + k] * dz_sigma;
        }
        let last = mask(last, &net.layers[depth - 1]);
        g[net.layers[depth - 1].dz_off as usize..][..hidden].copy_from_slice(&last);
        for i in (1..depth).rev() {
            let below = &net.layers[i - 1];
            let v = mask(back(g, &net.layers[i], hidden), below);
            g[below.dz_off as usize..][..hidden].copy_from_slice(&v);
        }
    }
    dz
}

/// dL/dparams: `sum_s x_s^T dz_s` per layer, biases `sum_s dz_s`.
pub fn weight_grad(net: &NetLayout, acts: &[f64], enc: &[f64], dz: &[f64]) -> Vec<f64> {
    let n = enc.len() / net.enc_stride as usize;
    let mut grad = vec![0.0; net.n_params as usize];
    for s in 0..n {
        let a = &acts[s * net.acts_stride as usize..][..net.acts_stride as usize];
        let e = &enc[s * net.enc_stride as usize..][..net.enc_stride as usize];
        let g = &dz[s * net.dz_stride as usize..][..net.dz_stride as usize];
        for l in &net.layers {
            for j in 0..l.fan_out as usize {
                let gj = g[l.dz_off as usize + j];
                grad[l.b_off as usize + j] += gj;
                for k in 0..l.fan_in as usize {
                    grad[l.w_off as usize + k * l.fan_out as usize + j] += input(l, a, e, k) * gj;
                }
            }
        }
    }
    grad
}
