// Adam with bias correction, one invocation per parameter:
//   m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2;  p -= lr (m / c1) / (sqrt(v / c2) + eps)
// with c1 = 1 - b1^t, c2 = 1 - b2^t and lr already decayed for step t (host side).

struct Adam {
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    c1: f32,
    c2: f32,
    n: u32,
    _p0: u32,
}

@group(0) @binding(0) var<uniform> prm: Adam;
@group(0) @binding(1) var<storage, read_write> params: array<f32>;
@group(0) @binding(2) var<storage, read> grad: array<f32>;
@group(0) @binding(3) var<storage, read_write> m: array<f32>;
@group(0) @binding(4) var<storage, read_write> v: array<f32>;

@compute @workgroup_size(256)
fn step(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * 256u + lid;
    if (i >= prm.n) {
        return;
    }
    let g = grad[i];
    let mi = prm.beta1 * m[i] + (1.0 - prm.beta1) * g;
    let vi = prm.beta2 * v[i] + (1.0 - prm.beta2) * g * g;
    m[i] = mi;
    v[i] = vi;
    params[i] -= prm.lr * (mi / prm.c1) / (sqrt(vi / prm.c2) + prm.eps);
}
