// mlp_forward's training variant: neuron j's outputs of the tile starting at sample `first`
// kept in `acts` (column act_col + j) for the backward pass.

@group(0) @binding(4) var<storage, read_write> acts: array<f32>;

fn keep_acts(acc: array<vec4<f32>, TQ>, j: u32, act_col: u32, first: u32) {
    let n = chunk.n_samples;
    let stride = net.acts_stride;
    for (var r = 0u; r < TILE; r++) {
        let s = first + r;
        if (s < n) {
            acts[s * stride + act_col + j] = acc[r / 4u][r % 4u];
        }
    }
}
