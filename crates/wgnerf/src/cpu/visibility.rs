//! Reference of `shaders/visibility.wgsl`: the marched samples each ray's volume rendering
//! visits before it terminates, less those too faint to be anything but empty space, over a
//! training step's two rounds of marching, packed anew; and between the rounds, the rays
//! already opaque.

use crate::cpu::march::pack;
use crate::cpu::volume::{Stop, DROPPED};

/// One round's march: `(first, count)` per ray into samples with `sigma_hat` and `dt`.
pub struct Round<'a> {
    pub ranges: &'a [[u32; 2]],
    pub sigma_hat: &'a [f64],
    pub dt: &'a [f64],
}

/// A ray's march so far: its optical depth, and per kept sample its round and index there.
#[derive(Clone, Debug, Default)]
struct Seen {
    optical: f64,
    kept: Vec<(u32, u32)>,
}

impl Seen {
    fn transmittance(&self) -> f64 {
        (-self.optical).exp()
    }

    /// Ray `r`'s march going on through `round` (number `which`) until it is opaque; the exp
    /// density of the ngp model, as volume.wgsl takes it.
    fn go_on(&mut self, round: &Round, which: u32, stop: Stop, r: usize) {
        let [first, count] = round.ranges[r];
        for i in first..first + count {
            if self.transmittance() < stop.min_transmittance {
                return;
            }
            let tau = round.sigma_hat[i as usize].exp() * round.dt[i as usize];
            if tau < stop.min_tau {
                continue;
            }
            self.optical += tau;
            self.kept.push((which, i));
        }
    }
}

/// The rays `end_opaque` ends after the first round: those it left opaque, and those it
/// dropped.
pub fn ended(first: &Round, stop: Stop) -> Vec<bool> {
    (0..first.ranges.len())
        .map(|r| {
            if first.ranges[r][0] == DROPPED {
                return true;
            }
            let mut seen = Seen::default();
            seen.go_on(first, 0, stop, r);
            seen.transmittance() < stop.min_transmittance
        })
        .collect()
}

/// The kept set of rays marched in two rounds (ray r's samples: `first`'s range, then
/// `rest`'s): its ranges, its sample count and, per kept sample, the round (0 or 1) and the
/// sample of that round it copies. A ray dropped in either round is dropped.
pub fn visibility(
    first: &Round,
    rest: &Round,
    stop: Stop,
    capacity: u32,
) -> (Vec<[u32; 2]>, u32, Vec<(u32, u32)>) {
    let dropped = |r: usize| first.ranges[r][0] == DROPPED || rest.ranges[r][0] == DROPPED;
    let seen: Vec<Seen> = (0..first.ranges.len())
        .map(|r| {
            let mut seen = Seen::default();
            if !dropped(r) {
                seen.go_on(first, 0, stop, r);
                seen.go_on(rest, 1, stop, r);
            }
            seen
        })
        .collect();
    let counts: Vec<u32> = seen.iter().map(|s| s.kept.len() as u32).collect();
    let (mut kept, n_kept) = pack(&counts, capacity);
    let mut source = Vec::new();
    for (r, k) in kept.iter_mut().enumerate() {
        if dropped(r) {
            *k = [DROPPED, 0];
        } else if k[0] != DROPPED {
            source.extend_from_slice(&seen[r].kept);
        }
    }
    (kept, n_kept, source)
}
