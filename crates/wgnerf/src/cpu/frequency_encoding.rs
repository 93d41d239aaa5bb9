//! Reference of `shaders/frequency_encoding.wgsl`.

use super::encode::encode_vec;
use crate::kernels::frequency_encoding::FrequencyEncodingGpu;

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
