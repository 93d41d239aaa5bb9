//! Reference of `shaders/visibility.wgsl`: the marched samples each ray's volume rendering
//! visits before it terminates, over a training step's two rounds of marching, packed anew;
//! and between the rounds, the rays already opaque.

use crate::cpu::march::pack;
use crate::cpu::volume::{self, March, Samples, DROPPED};
use crate::kernels::volume::Activation;

/// One round's march: `(first, count)` per ray into samples with `sigma_hat` and `dt`.
pub struct Round<'a> {
    pub ranges: &'a [[u32; 2]],
    pub sigma_hat: &'a [f64],
    pub dt: &'a [f64],
}

impl Round<'_> {
    fn samples(&self) -> Samples {
        let n = self.sigma_hat.len();
        Samples {
            t: vec![0.0; n],
            dt: self.dt.to_vec(),
            sigma_hat: self.sigma_hat.to_vec(),
            rgb: vec![[0.0; 3]; n],
        }
    }
}

/// Ray `r`'s march through `round` going on from `start` (the volume reference's, exp density).
fn see(round: &Round, s: &Samples, min_transmittance: f64, start: March, r: usize) -> March {
    let [first, count] = round.ranges[r];
    volume::march_on(s, Activation::Exp, min_transmittance, start, first, count)
}

/// The rays `end_opaque` ends after the first round: those it left below `min_transmittance`,
/// and those it dropped.
pub fn ended(first: &Round, min_transmittance: f64) -> Vec<bool> {
    let s = first.samples();
    (0..first.ranges.len())
        .map(|r| {
            first.ranges[r][0] == DROPPED
                || see(first, &s, min_transmittance, March::UNMARCHED, r).trans < min_transmittance
        })
        .collect()
}

/// The kept set of rays marched in two rounds (ray r's samples: `first`'s range, then
/// `rest`'s): its ranges, its sample count and, per kept sample, the round (0 or 1) and the
/// sample of that round it copies. A ray dropped in either round is dropped.
pub fn visibility(
    first: &Round,
    rest: &Round,
    min_transmittance: f64,
    capacity: u32,
) -> (Vec<[u32; 2]>, u32, Vec<(u32, u32)>) {
    let (a, b) = (first.samples(), rest.samples());
    let dropped = |r: usize| first.ranges[r][0] == DROPPED || rest.ranges[r][0] == DROPPED;
    let seen: Vec<(u32, u32)> = (0..first.ranges.len())
        .map(|r| {
            if dropped(r) {
                return (0, 0);
            }
            let m = see(first, &a, min_transmittance, March::UNMARCHED, r);
            (m.used, see(rest, &b, min_transmittance, m, r).used)
        })
        .collect();
    let counts: Vec<u32> = seen.iter().map(|&(x, y)| x + y).collect();
    let (mut kept, n_kept) = pack(&counts, capacity);
    let mut source = Vec::new();
    for (r, k) in kept.iter_mut().enumerate() {
        if dropped(r) {
            *k = [DROPPED, 0];
        } else if k[0] != DROPPED {
            let (x, y) = seen[r];
            source.extend((0..x).map(|i| (0, first.ranges[r][0] + i)));
            source.extend((0..y).map(|i| (1, rest.ranges[r][0] + i)));
        }
    }
    (kept, n_kept, source)
}
