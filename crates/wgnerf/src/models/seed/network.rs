//! The seed's NeRF MLP: its layers and where each tensor lives in its flat parameter vector
//! (the order of its checkpoints, which `field::SeedField` maps onto its two generated MLPs), and
//! where each layer's activations and gradients live in the per-sample rows of the CPU
//! reference (`models::seed::reference::mlp`).
//!
//! Layers, in order: trunk `l1..lD` (ReLU; the encoded position is concatenated to the input
//! of layer `skip + 1`), `sigma` (ReLU density head on `lD`), `feat` (linear), `dir` (ReLU, on
//! `[feat, encoded direction]`, half width), `rgb` (sigmoid). Weights are stored `[fan_in][fan_out]`
//! (row `k` holds input `k`'s weights), as in the reference's `x @ w`.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The widest trunk: renders run the σ̂ and feature heads as one layer of `hidden + 1`
/// outputs, at most a generated layer's width, and trunks are multiples of 8.
pub const MAX_HIDDEN: u32 = (crate::kernels::fused_mlp::spec::MAX_WIDTH - 1) / 8 * 8;
/// The deepest trunk.
pub const MAX_LAYERS: u32 = 16;

/// The seed model's MLP: encodings, width and depth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
#[non_exhaustive]
pub struct NetConfig {
    /// Frequencies of the positional encoding of positions (0: raw xyz only).
    pub pos_freqs: u32,
    /// Frequencies of the encoding of view directions (0: raw direction only).
    pub dir_freqs: u32,
    /// Neurons per trunk layer.
    pub hidden: u32,
    /// Trunk layers.
    pub layers: u32,
    /// The encoded position is concatenated again after this many trunk layers (0: never).
    pub skip: u32,
}

impl Default for NetConfig {
    /// The seed's network: 4×128 with the skip after layer 2, encodings 5/2.
    fn default() -> Self {
        NetConfig { pos_freqs: 5, dir_freqs: 2, hidden: 128, layers: 4, skip: 2 }
    }
}

/// What a layer's input is made of: a slice of the activation row, then a slice of the
/// encoding row (either may be empty).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InputParts {
    pub acts_off: u32,
    pub acts_len: u32,
    pub enc_off: u32,
    pub enc_len: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    Relu,
    Linear,
    Sigmoid,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layer {
    pub name: String,
    pub fan_in: u32,
    pub fan_out: u32,
    pub activation: Activation,
    /// Offset of the `[fan_in][fan_out]` weights in the parameter vector.
    pub w_off: u32,
    /// Offset of the `fan_out` biases.
    pub b_off: u32,
    pub input: InputParts,
    /// Column of the output in the activation row (`None` for sigma and rgb, which go to the
    /// output buffer).
    pub act_off: Option<u32>,
    /// Column of the pre-activation gradient in the gradient row.
    pub dz_off: u32,
}

/// A configuration with every offset worked out.
#[derive(Clone, Debug)]
pub struct NetLayout {
    pub config: NetConfig,
    pub layers: Vec<Layer>,
    pub n_params: u32,
    /// Floats per sample in the encoding row: `[pos | pad | dir | pad]`, each part padded
    /// to a multiple of 4.
    pub enc_stride: u32,
    /// Column of the direction encoding in the encoding row.
    pub dir_off: u32,
    /// Floats per sample in the activation buffer.
    pub acts_stride: u32,
    /// Floats per sample in the gradient buffer.
    pub dz_stride: u32,
}

impl NetConfig {
    pub fn pos_dim(&self) -> u32 {
        3 + 6 * self.pos_freqs
    }
    pub fn dir_dim(&self) -> u32 {
        3 + 6 * self.dir_freqs
    }
    pub fn dir_hidden(&self) -> u32 {
        self.hidden / 2
    }

    pub fn validate(&self) -> Result<()> {
        if self.hidden < 8 || !self.hidden.is_multiple_of(8) || self.hidden > MAX_HIDDEN {
            return Err(Error::setting(
                "net.hidden",
                format!("{} must be a multiple of 8 between 8 and {MAX_HIDDEN}", self.hidden),
            ));
        }
        if self.layers == 0 || self.layers > MAX_LAYERS {
            return Err(Error::setting(
                "net.layers",
                format!("{} must be between 1 and {MAX_LAYERS}", self.layers),
            ));
        }
        if self.skip >= self.layers {
            return Err(Error::setting(
                "net.skip",
                format!(
                    "{} must be below the layer count {} (0 disables the skip connection)",
                    self.skip, self.layers
                ),
            ));
        }
        if self.pos_freqs > 16 || self.dir_freqs > 16 {
            return Err(Error::config("encoding frequencies above 16 overflow f32 precision"));
        }
        Ok(())
    }

    pub fn layout(&self) -> Result<NetLayout> {
        self.validate()?;
        Ok(NetLayout::new(*self))
    }
}

impl NetLayout {
    fn new(config: NetConfig) -> Self {
        let h = config.hidden;
        let d = config.layers;
        let (pos, dir, hd) = (config.pos_dim(), config.dir_dim(), config.dir_hidden());
        let mut layers = Vec::new();
        let mut off = 0u32;
        let mut push = |name: String, input: InputParts, fan_out, activation, act_off, dz_off| {
            let fan_in = input.acts_len + input.enc_len;
            layers.push(Layer {
                name,
                fan_in,
                fan_out,
                activation,
                w_off: off,
                b_off: off + fan_in * fan_out,
                input,
                act_off,
                dz_off,
            });
            off += fan_in * fan_out + fan_out;
        };
        let none = InputParts { acts_off: 0, acts_len: 0, enc_off: 0, enc_len: 0 };
        for i in 0..d {
            let input = if i == 0 {
                InputParts { enc_off: 0, enc_len: pos, ..none }
            } else if i == config.skip {
                InputParts { acts_off: (i - 1) * h, acts_len: h, enc_off: 0, enc_len: pos }
            } else {
                InputParts { acts_off: (i - 1) * h, acts_len: h, ..none }
            };
            push(format!("l{}", i + 1), input, h, Activation::Relu, Some(i * h), i * h);
        }
        let trunk_out = InputParts { acts_off: (d - 1) * h, acts_len: h, ..none };
        let dz_heads = (d + 1) * h + hd;
        push("sigma".into(), trunk_out, 1, Activation::Relu, None, dz_heads);
        push("feat".into(), trunk_out, h, Activation::Linear, Some(d * h), d * h);
        let dir_off = pos.next_multiple_of(4);
        let dir_in = InputParts { acts_off: d * h, acts_len: h, enc_off: dir_off, enc_len: dir };
        push("dir".into(), dir_in, hd, Activation::Relu, Some((d + 1) * h), (d + 1) * h);
        let rgb_in = InputParts { acts_off: (d + 1) * h, acts_len: hd, ..none };
        push("rgb".into(), rgb_in, 3, Activation::Sigmoid, None, dz_heads + 1);
        NetLayout {
            config,
            layers,
            n_params: off,
            enc_stride: dir_off + dir.next_multiple_of(4),
            dir_off,
            acts_stride: ((d + 1) * h + hd).next_multiple_of(4),
            dz_stride: (dz_heads + 4).next_multiple_of(4),
        }
    }

    pub fn depth(&self) -> usize {
        self.config.layers as usize
    }

    /// Tensor names and shapes in parameter-vector order, for checkpoints.
    pub fn tensors(&self) -> Vec<(String, Vec<u32>, u32)> {
        self.layers
            .iter()
            .flat_map(|l| {
                [
                    (format!("{}/w", l.name), vec![l.fan_in, l.fan_out], l.w_off),
                    (format!("{}/b", l.name), vec![l.fan_out], l.b_off),
                ]
            })
            .collect()
    }

    /// Glorot-uniform weights and zero biases (the original NeRF's Keras defaults), from a
    /// seeded generator so runs repeat.
    pub fn init_params(&self, seed: u64) -> Vec<f32> {
        let mut rng = crate::rng::SplitMix64::new(seed ^ 0x6e65_7266);
        let mut p = vec![0.0f32; self.n_params as usize];
        for l in &self.layers {
            let lim = (6.0 / (l.fan_in + l.fan_out) as f64).sqrt();
            for w in &mut p[l.w_off as usize..l.b_off as usize] {
                *w = ((rng.next_f64() * 2.0 - 1.0) * lim) as f32;
            }
        }
        p
    }
}
