//! Reference of `shaders/adam.wgsl`.

use crate::kernels::adam::AdamGroup;

/// Parameters and Adam state in f64.
#[derive(Clone, Debug)]
pub struct State {
    pub step: u32,
    pub params: Vec<f64>,
    pub m: Vec<f64>,
    pub v: Vec<f64>,
}

/// Runs update `t` (1 for the first) over `groups`; `g` is zeroed where a group says so.
pub fn step(
    p: &mut [f64],
    g: &mut [f64],
    m: &mut [f64],
    v: &mut [f64],
    t: u32,
    (beta1, beta2): (f64, f64),
    groups: &[AdamGroup],
) {
    let c1 = 1.0 - beta1.powi(t as i32);
    let c2 = 1.0 - beta2.powi(t as i32);
    for grp in groups {
        for i in grp.start as usize..grp.end as usize {
            let mut gi = g[i];
            if grp.zero_grad {
                g[i] = 0.0;
            }
            if grp.skip_zero_grad && gi == 0.0 {
                continue;
            }
            gi += grp.weight_decay * p[i];
            m[i] = beta1 * m[i] + (1.0 - beta1) * gi;
            v[i] = beta2 * v[i] + (1.0 - beta2) * gi * gi;
            p[i] -= grp.lr * (m[i] / c1) / ((v[i] / c2).sqrt() + grp.eps);
        }
    }
}
