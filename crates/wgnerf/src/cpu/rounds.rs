//! Reference of `shaders/rounds.wgsl`: the samples a ray of the next round of a render.

use crate::kernels::rounds::{RoundStateGpu, RoundsGpu, MAX_DOUBLINGS};

/// The state `size` leaves after `state`.
pub fn size(prm: &RoundsGpu, state: RoundStateGpu) -> RoundStateGpu {
    // No rays going: any size (the shader's 1).
    let k = (prm.tile_rays * prm.first).checked_div(state.alive).map_or(1, |share| {
        let doubled = prm.first << state.round.min(MAX_DOUBLINGS);
        let room = (prm.capacity / state.alive).max(1);
        share.max(doubled).min(room).min(prm.max_samples).max(1)
    });
    RoundStateGpu { alive: 0, round: state.round + 1, round_samples: k, _pad: 0 }
}
