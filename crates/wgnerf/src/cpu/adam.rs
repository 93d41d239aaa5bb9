//! Reference of `shaders/adam.wgsl`.

#[derive(Clone, Copy, Debug)]
pub struct AdamStep {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// The step number t (1 for the first update).
    pub t: u32,
}

pub fn step(p: &mut [f64], g: &[f64], m: &mut [f64], v: &mut [f64], a: &AdamStep) {
    let c1 = 1.0 - a.beta1.powi(a.t as i32);
    let c2 = 1.0 - a.beta2.powi(a.t as i32);
    for i in 0..p.len() {
        m[i] = a.beta1 * m[i] + (1.0 - a.beta1) * g[i];
        v[i] = a.beta2 * v[i] + (1.0 - a.beta2) * g[i] * g[i];
        p[i] -= a.lr * (m[i] / c1) / ((v[i] / c2).sqrt() + a.eps);
    }
}
