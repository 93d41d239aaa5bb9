//! Reference of `shaders/poses.wgsl`: each training image's pose correction (a rotation
//! vector ω and a translation τ in scene-cube sides, 8 floats an image) applied to its rays,
//! and the corrections' gradient from dL/du of the rays' samples.

use glam::DVec3;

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

/// R(ω) v (Rodrigues).
fn rotate(w: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    let (w, v) = (DVec3::from(w), DVec3::from(v));
    let theta = w.length();
    if theta == 0.0 {
        return v.to_array();
    }
    let k = w / theta;
    (v * theta.cos() + k.cross(v) * theta.sin() + k * (k.dot(v) * (1.0 - theta.cos()))).to_array()
}

/// Image `image`'s rotation vector and translation in `table` (`PER_IMAGE` floats an image).
pub fn correction(table: &[f64], image: u32) -> ([f64; 3], [f64; 3]) {
    let e = &table[image as usize * PER_IMAGE..][..PER_IMAGE];
    ([e[0], e[1], e[2]], [e[4], e[5], e[6]])
}

/// `ray` moved by its image's correction: o + size τ, R(ω) d.
pub fn correct(space: &PoseSpace, table: &[f64], ray: &PoseRay) -> PoseRay {
    let (w, t) = correction(table, ray.image);
    let o = DVec3::from(ray.o) + space.size * DVec3::from(t);
    PoseRay { o: o.to_array(), d: rotate(w, ray.d), ..*ray }
}

/// J_l(ω)ᵀ g (SO(3)'s left Jacobian).
fn left_jacobian_t(w: DVec3, g: DVec3) -> DVec3 {
    let theta = w.length();
    let (a, b) = if theta < 1e-6 {
        (0.5, 1.0 / 6.0)
    } else {
        ((1.0 - theta.cos()) / (theta * theta), (theta - theta.sin()) / theta.powi(3))
    };
    g - a * w.cross(g) + b * w.cross(w.cross(g))
}

/// dL/dp from dL/du at p (unit-cube coordinates): the identity in the box, through mip-NeRF
/// 360's contraction in the max norm (u = (c(2p - 1) + 2) / 4) otherwise.
fn through_contraction(contract: bool, p: DVec3, g: DVec3) -> DVec3 {
    if !contract {
        return g;
    }
    let x = 2.0 * p - 1.0;
    let a = x.abs();
    let n = a.max_element();
    if n <= 1.0 {
        return 0.5 * g;
    }
    let k = if a.x >= a.y && a.x >= a.z {
        DVec3::X
    } else if a.y >= a.z {
        DVec3::Y
    } else {
        DVec3::Z
    };
    // c_j = x_j (2/n - 1/n²): dc_j/dx_m = δ_jm (2/n - 1/n²) + x_j (2/n³ - 2/n²) dn/dx_m.
    let grad_n = k * x.dot(k).signum();
    0.5 * ((2.0 / n - 1.0 / (n * n)) * g + grad_n * ((2.0 / n.powi(3) - 2.0 / (n * n)) * x.dot(g)))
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
        let du = DVec3::from(ray.d).normalize();
        let ou = (DVec3::from(ray.o) - DVec3::from(space.lo)) / space.size;
        let (mut g_t, mut g_d) = (DVec3::ZERO, DVec3::ZERO);
        for i in first as usize..(first + count) as usize {
            let s = ts[i] / space.size;
            let g = through_contraction(space.contract, ou + du * s, DVec3::from(d_points[i]));
            g_t += g;
            g_d += s * g;
        }
        let (w, _) = correction(table, ray.image);
        let g_w = left_jacobian_t(DVec3::from(w), du.cross(g_d));
        let at = ray.image as usize * PER_IMAGE;
        grad[at..at + 3].iter_mut().zip(g_w.to_array()).for_each(|(e, v)| *e += v);
        grad[at + 4..at + 7].iter_mut().zip(g_t.to_array()).for_each(|(e, v)| *e += v);
    }
    grad
}
