#import batch

// The size of each round of a render in rounds (see `march.wgsl`), on the GPU, so that a
// render into a texture records its rounds without a readback: one invocation. `start` sets a
// tile's rays all going; `size` gives the next round `round_samples` samples a ray from the
// rays the last round left going (`alive`, added to by `volume.wgsl`'s `render_round`) and
// clears that count for the round. A round's samples a ray are the larger of an even share of
// `first` a tile ray and `first` doubled each round, but never more than the tile's sample
// room shared among the rays going (so no ray is ever dropped) nor than `max_samples`.
// Mirrored by crates/wgnerf/src/cpu/rounds.rs.

struct Rounds {
    tile_rays: u32,
    capacity: u32,    // packed samples a tile has room for
    max_samples: u32, // per ray
    first: u32,       // samples a tile ray in the first round
}

struct RoundState {
    alive: u32,         // rays still going (volume.wgsl's `alive`)
    round: u32,         // rounds sized so far in the tile
    round_samples: u32, // copied into the march's uniform before the round
    _pad: u32,
}

// Rounds of a doubling `first` stop doubling here (no overflow).
const MAX_DOUBLINGS: u32 = 16u;

@group(0) @binding(0) var<uniform> prm: Rounds;
@group(0) @binding(1) var<storage, read> batch: Batch;
@group(0) @binding(2) var<storage, read_write> state: RoundState;

@compute @workgroup_size(1)
fn start() {
    state = RoundState(batch.n_rays, 0u, 0u, 0u);
}

@compute @workgroup_size(1)
fn size() {
    let alive = state.alive;
    var k = 1u;
    if (alive > 0u) {
        let share = prm.tile_rays * prm.first / alive;
        let doubled = prm.first << min(state.round, MAX_DOUBLINGS);
        let room = max(prm.capacity / alive, 1u);
        k = max(min(min(max(share, doubled), room), prm.max_samples), 1u);
    }
    state = RoundState(0u, state.round + 1u, k, 0u);
}
