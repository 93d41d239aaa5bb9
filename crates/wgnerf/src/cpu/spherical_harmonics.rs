//! Reference of `shaders/spherical_harmonics.wgsl`, written from the closed forms of the real
//! spherical harmonics (the shader uses tiny-cuda-nn's evaluated constants).

use std::f64::consts::PI;

/// Degree-4 real spherical harmonics (bands 0..3) of the unit direction `d`.
pub fn encode(d: [f64; 3]) -> [f64; 16] {
    let [x, y, z] = d;
    let (x2, y2, z2) = (x * x, y * y, z * z);
    let sp = PI.sqrt();
    let s = f64::sqrt;
    [
        1.0 / (2.0 * sp),
        -s(3.0) * y / (2.0 * sp),
        s(3.0) * z / (2.0 * sp),
        -s(3.0) * x / (2.0 * sp),
        s(15.0) * x * y / (2.0 * sp),
        -s(15.0) * y * z / (2.0 * sp),
        s(5.0) * (3.0 * z2 - 1.0) / (4.0 * sp),
        -s(15.0) * x * z / (2.0 * sp),
        s(15.0) * (x2 - y2) / (4.0 * sp),
        s(70.0) * y * (-3.0 * x2 + y2) / (8.0 * sp),
        s(105.0) * x * y * z / (2.0 * sp),
        s(42.0) * y * (1.0 - 5.0 * z2) / (8.0 * sp),
        s(7.0) * z * (5.0 * z2 - 3.0) / (4.0 * sp),
        s(42.0) * x * (1.0 - 5.0 * z2) / (8.0 * sp),
        s(105.0) * z * (x2 - y2) / (4.0 * sp),
        s(70.0) * x * (-x2 + 3.0 * y2) / (8.0 * sp),
    ]
}
