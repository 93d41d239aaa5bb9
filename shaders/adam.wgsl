// Adam with bias correction and parameter groups, one invocation per parameter:
//   g += wd p;  m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2;  p -= lr (m / c1) / (sqrt(v / c2) + eps)
// with c1 = 1 - b1^t, c2 = 1 - b2^t and each group's lr already decayed for step t (host side).
// A group covers parameters [start, end) and may skip parameters whose gradient is exactly zero
// (hash-grid entries no sample touched keep their moments, as in tiny-cuda-nn) and zero the
// gradient after use (for passes that scatter-add into it).

const MAX_GROUPS: u32 = 4u;
const SKIP_ZERO_GRAD: u32 = 1u;
const ZERO_GRAD: u32 = 2u;

struct Group {
    start: u32,
    end: u32,
    lr: f32,
    eps: f32,
    weight_decay: f32,
    flags: u32,
    _p0: u32,
    _p1: u32,
}

struct Adam {
    beta1: f32,
    beta2: f32,
    c1: f32,
    c2: f32,
    n_groups: u32,
    n: u32, // parameters covered: the largest group end
    _p0: u32,
    _p1: u32,
    groups: array<Group, MAX_GROUPS>,
}

@group(0) @binding(0) var<uniform> prm: Adam;
@group(0) @binding(1) var<storage, read_write> params: array<f32>;
@group(0) @binding(2) var<storage, read_write> grad: array<f32>;
@group(0) @binding(3) var<storage, read_write> m: array<f32>;
@group(0) @binding(4) var<storage, read_write> v: array<f32>;

@compute @workgroup_size(256)
fn step(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = group_index(wid) * 256u + lid;
    if (i >= prm.n) {
        return;
    }
    for (var k = 0u; k < prm.n_groups; k++) {
        let grp = prm.groups[k];
        if (i < grp.start || i >= grp.end) {
            continue;
        }
        var g = grad[i];
        if ((grp.flags & ZERO_GRAD) != 0u) {
            grad[i] = 0.0;
        }
        if ((grp.flags & SKIP_ZERO_GRAD) != 0u && g == 0.0) {
            return;
        }
        if (grp.weight_decay > 0.0) {
            g += grp.weight_decay * params[i];
        }
        let mi = prm.beta1 * m[i] + (1.0 - prm.beta1) * g;
        let vi = prm.beta2 * v[i] + (1.0 - prm.beta2) * g * g;
        m[i] = mi;
        v[i] = vi;
        params[i] -= grp.lr * (mi / prm.c1) / (sqrt(vi / prm.c2) + grp.eps);
        return;
    }
}
