//! The seed's positional encoding into its network's encoding rows (`frequency_encoding.wgsl`
//! writes the same values into the seed field's rows).

use super::rays::Rays;
use crate::models::seed::network::NetLayout;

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

/// Encoding rows `[pos | 0.. | dir | 0..]` (`net.enc_stride` each) of every sample of `rays`.
pub fn encode(rays: &Rays, net: &NetLayout) -> Vec<f64> {
    let (pos_freqs, dir_freqs) = (net.config.pos_freqs, net.config.dir_freqs);
    let n = rays.ts.len() / rays.len().max(1);
    let mut out = Vec::new();
    for (i, &t) in rays.ts.iter().enumerate() {
        let r = i / n;
        let (o, d, norm) = (rays.origins[r], rays.dirs[r], rays.norms[r]);
        let x = [0, 1, 2].map(|c| o[c] + t * d[c]);
        let row = out.len();
        encode_vec(x, pos_freqs, &mut out);
        out.resize(row + net.dir_off as usize, 0.0);
        encode_vec(d.map(|c| c / norm), dir_freqs, &mut out);
        out.resize(row + net.enc_stride as usize, 0.0);
    }
    out
}
