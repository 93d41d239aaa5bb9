//! The seed's positional encoding into its network's encoding rows (`frequency_encoding.wgsl`
//! writes the same values into the seed field's rows).

use crate::cpu::frequency_encoding::encode_vec;
use crate::cpu::rays::Rays;
use crate::models::seed::network::NetLayout;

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
