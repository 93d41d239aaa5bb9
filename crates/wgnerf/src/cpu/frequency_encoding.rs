//! Reference of `shaders/frequency_encoding.wgsl`.

use crate::kernels::frequency_encoding::FrequencyEncodingGpu;

/// `[v, sin(2^k v), cos(2^k v)]` for k < freqs, k-major.
pub fn encode_vec(v: [f64; 3], freqs: u32, out: &mut Vec<f64>) {
    out.extend_from_slice(&v);
    for k in 0..freqs {
        out.extend(v.iter().map(|x| (x * (1u32 << k) as f64).sin()));
    }
    for k in 0..freqs {
        out.extend(v.iter().map(|x| (x * (1u32 << k) as f64).cos()));
    }
}

/// The position's row (`pos_stride` floats) and the direction's columns `dir_col..dir_end`
/// of a sample at `x` looking along `u`.
pub fn encode(prm: &FrequencyEncodingGpu, x: [f64; 3], u: [f64; 3]) -> (Vec<f64>, Vec<f64>) {
    let mut pos = Vec::new();
    encode_vec(x, prm.pos_freqs, &mut pos);
    pos.resize(prm.pos_stride as usize, 0.0);
    let mut dir = Vec::new();
    encode_vec(u, prm.dir_freqs, &mut dir);
    dir.resize((prm.dir_end - prm.dir_col) as usize, 0.0);
    (pos, dir)
}
