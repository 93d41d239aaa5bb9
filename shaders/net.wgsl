// Shared by the MLP kernels: the layer table (mirrors `NetGpu` in crates/wgnerf/src/network.rs).

struct Layer {
    w_off: u32,      // [in_dim][out_dim] weights in `params`
    b_off: u32,      // out_dim biases
    in_dim: u32,
    out_dim: u32,
    in_row: u32,     // first input row in the workgroup tile
    act_off: u32,    // output column in the activation row
    dz_off: u32,     // gradient column in the gradient row
    x_acts_off: u32, // input = acts[x_acts_off .. +x_acts_len] ++ enc[x_enc_off .. +x_enc_len]
    x_acts_len: u32,
    x_enc_off: u32,
    x_enc_len: u32,
    _pad: u32,
}

struct Net {
    depth: u32,
    skip: u32,
    hidden: u32,
    pos_dim: u32,
    dir_dim: u32,
    enc_stride: u32,
    acts_stride: u32,
    dz_stride: u32,
    n_params: u32,
    dir_off: u32, // column of the direction encoding
    _p1: u32,
    _p2: u32,
    layers: array<Layer, 20>,
}
