//! Reference of `shaders/poses.wgsl`: each training image's pose correction (a rotation
//! vector ω and a translation τ in scene-cube sides, 8 floats an image) applied to its rays,
//! and the corrections' gradient from dL/du of the rays' samples.

use crate::kernels::march::DROPPED;
pub use crate::kernels::poses::PER_IMAGE;

/// Where the scene cube lies and whether space is contracted (the shader's `Poses`).
#[derive(Clone, Copy, Debug)]
pub struct PoseSpace {
    pub lo: [f64; 3],
    pub size: f64,
    pub contract: bool,
}

/// A ray as the kernels hold it: origin, direction (any length) and training image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseRay {
    pub o: [f64; 3],
    pub d: [f64; 3],
    pub image: u32,
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// R(ω) v (Rodrigues).
pub fn rotate(w: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    let theta = norm(w);
    if theta == 0.0 {
        return v;
    }
    let k = w.map(|x| x / theta);
    let (c, s) = (theta.cos(), theta.sin());
    let kv = cross(k, v);
    let kd = dot(k, v) * (1.0 - c);
    std::array::from_fn(|a| v[a] * c + kv[a] * s + k[a] * kd)
}

/// Image `image`'s rotation vector and translation in `table` (`PER_IMAGE` floats an image).
pub fn correction(table: &[f64], image: u32) -> ([f64; 3], [f64; 3]) {
    let e = &table[image as usize * PER_IMAGE..][..PER_IMAGE];
    ([e[0], e[1], e[2]], [e[4], e[5], e[6]])
}

/// `ray` moved by its image's correction: o + size τ, R(ω) d.
pub fn correct(space: &PoseSpace, table: &[f64], ray: &PoseRay) -> PoseRay {
    let (w, t) = correction(table, ray.image);
    PoseRay { o: std::array::from_fn(|a| ray.o[a] + space.size * t[a]), d: rotate(w, ray.d), ..*ray }
}

/// J_l(ω)ᵀ g (SO(3)'s left Jacobian).
fn left_jacobian_t(w: [f64; 3], g: [f64; 3]) -> [f64; 3] {
    let theta = norm(w);
    let (a, b) = if theta < 1e-6 {
        (0.5, 1.0 / 6.0)
    } else {
        ((1.0 - theta.cos()) / (theta * theta), (theta - theta.sin()) / theta.powi(3))
    };
    let wg = cross(w, g);
    let wwg = cross(w, wg);
    std::array::from_fn(|k| g[k] - a * wg[k] + b * wwg[k])
}

/// dL/dp from dL/du at p (unit-cube coordinates): the identity in the box, through mip-NeRF
/// 360's contraction in the max norm (u = (c(2p - 1) + 2) / 4) otherwise.
pub fn through_contraction(contract: bool, p: [f64; 3], g: [f64; 3]) -> [f64; 3] {
    if !contract {
        return g;
    }
    let x = p.map(|v| 2.0 * v - 1.0);
    let a = x.map(f64::abs);
    let n = a[0].max(a[1]).max(a[2]);
    if n <= 1.0 {
        return g.map(|v| 0.5 * v);
    }
    let k = if a[0] >= a[1] && a[0] >= a[2] {
        0
    } else if a[1] >= a[2] {
        1
    } else {
        2
    };
    // c_j = x_j (2/n - 1/n²): dc_j/dx_m = δ_jm (2/n - 1/n²) + x_j (2/n³ - 2/n²) dn/dx_m.
    let xg = dot(x, g);
    std::array::from_fn(|m| {
        let mut v = (2.0 / n - 1.0 / (n * n)) * g[m];
        if m == k {
            v += x[k].signum() * (2.0 / n.powi(3) - 2.0 / (n * n)) * xg;
        }
        0.5 * v
    })
}

/// dL/d table (`PER_IMAGE` floats each of `n_images`) from dL/du of the samples of `rays`
/// (already corrected): ray r's are `ranges[r]` (first, count) of `ts` (world depths along
/// the unit direction) and `d_points`; a dropped ray has none.
pub fn backward(
    space: &PoseSpace,
    table: &[f64],
    rays: &[PoseRay],
    ranges: &[[u32; 2]],
    ts: &[f64],
    d_points: &[[f64; 3]],
) -> Vec<f64> {
    let mut grad = vec![0.0; table.len()];
    for (ray, &[first, count]) in rays.iter().zip(ranges) {
        if first == DROPPED {
            continue;
        }
        let du = ray.d.map(|v| v / norm(ray.d));
        let ou: [f64; 3] = std::array::from_fn(|a| (ray.o[a] - space.lo[a]) / space.size);
        let (mut g_t, mut g_d) = ([0.0; 3], [0.0; 3]);
        for i in first as usize..(first + count) as usize {
            let s = ts[i] / space.size;
            let p = std::array::from_fn(|a| ou[a] + du[a] * s);
            let g = through_contraction(space.contract, p, d_points[i]);
            for a in 0..3 {
                g_t[a] += g[a];
                g_d[a] += s * g[a];
            }
        }
        let (w, _) = correction(table, ray.image);
        let g_w = left_jacobian_t(w, cross(du, g_d));
        let at = ray.image as usize * PER_IMAGE;
        for a in 0..3 {
            grad[at + a] += g_w[a];
            grad[at + 4 + a] += g_t[a];
        }
    }
    grad
}
