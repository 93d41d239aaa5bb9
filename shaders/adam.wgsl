#import groups

// Adam with bias correction and parameter groups, one invocation per four parameters (one
// 16-byte load per buffer: CPU rasterizers pay per load instruction, and a GPU per transaction):
//   g += wd p;  m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2;  p -= lr (m / c1) / (sqrt(v / c2) + eps)
// with c1 = 1 - b1^t, c2 = 1 - b2^t and each group's lr already decayed for step t (host side).
// A group covers parameters [start, end) and may skip parameters whose gradient is exactly zero
// (hash-grid entries no sample touched keep their moments, as in tiny-cuda-nn) and zero the
// gradient after use (for passes that scatter-add into it). The buffers hold a multiple of four
// values (`padded_len` on the host); groups may start and end anywhere.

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
@group(0) @binding(1) var<storage, read_write> params: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> grad: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> m: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> v: array<vec4<f32>>;

@compute @workgroup_size(256)
fn step(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let q = group_index(wid) * 256u + lid;
    // A guard rather than an early return: straight-line code stays unmasked on CPU rasterizers.
    if (q * 4u < prm.n) {
        let p0 = params[q];
        let g0 = grad[q];
        var pn = p0;
        var mn = m[q];
        var vn = v[q];
        var gn = g0;
        let idx = vec4<u32>(q * 4u) + vec4<u32>(0u, 1u, 2u, 3u);
        for (var k = 0u; k < prm.n_groups; k++) {
            let grp = prm.groups[k];
            let inside = (idx >= vec4<u32>(grp.start)) & (idx < vec4<u32>(grp.end));
            if ((grp.flags & ZERO_GRAD) != 0u) {
                gn = select(gn, vec4<f32>(0.0), inside);
            }
            var live = inside;
            if ((grp.flags & SKIP_ZERO_GRAD) != 0u) {
                live &= g0 != vec4<f32>(0.0);
            }
            var g = g0;
            if (grp.weight_decay > 0.0) {
                g += grp.weight_decay * p0;
            }
            let mi = prm.beta1 * mn + (1.0 - prm.beta1) * g;
            let vi = prm.beta2 * vn + (1.0 - prm.beta2) * g * g;
            let pi = p0 - grp.lr * (mi / prm.c1) / (sqrt(vi / prm.c2) + grp.eps);
            mn = select(mn, mi, live);
            vn = select(vn, vi, live);
            pn = select(pn, pi, live);
        }
        params[q] = pn;
        grad[q] = gn;
        m[q] = mn;
        v[q] = vn;
    }
}
