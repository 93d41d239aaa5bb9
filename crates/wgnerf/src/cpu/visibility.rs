//! Reference of `shaders/visibility.wgsl`: the marched samples each ray's volume rendering
//! visits before it terminates, packed anew.

use crate::cpu::march::pack;
use crate::cpu::volume::{self, Samples, DROPPED};
use crate::kernels::volume::Activation;

/// The kept set of `marched` ranges over samples with `sigma_hat` and `dt` (the volume
/// reference's march with the exp density): its ranges, its sample count and, per kept
/// sample, the marched sample it copies.
pub fn visibility(
    marched: &[[u32; 2]],
    sigma_hat: &[f64],
    dt: &[f64],
    min_transmittance: f64,
    capacity: u32,
) -> (Vec<[u32; 2]>, u32, Vec<u32>) {
    let n = sigma_hat.len();
    let s =
        Samples { t: vec![0.0; n], dt: dt.to_vec(), sigma_hat: sigma_hat.to_vec(), rgb: vec![[0.0; 3]; n] };
    let counts: Vec<u32> = marched
        .iter()
        .map(|&[first, count]| {
            if first == DROPPED {
                0
            } else {
                volume::march(&s, Activation::Exp, min_transmittance, first, count).used
            }
        })
        .collect();
    let (mut kept, n_kept) = pack(&counts, capacity);
    let mut source = Vec::new();
    for (k, m) in kept.iter_mut().zip(marched) {
        if m[0] == DROPPED {
            *k = [DROPPED, 0];
        } else if k[0] != DROPPED {
            source.extend(m[0]..m[0] + k[1]);
        }
    }
    (kept, n_kept, source)
}
