//! What every model's field shares: the per-sample buffers its passes read and write, and
//! those of its two MLPs in training.

use crate::kernels::fused_mlp::{ForwardBuffers, MlpTrainingBuffers};

/// Per-sample buffers of a forward pass over packed samples (owned by the trainer or the
/// renderer, sized for their capacity).
pub struct SampleBuffers<'a> {
    /// A `Batch`: `n_samples` bounds every pass.
    pub batch: &'a wgpu::Buffer,
    /// The model's parameters.
    pub params: &'a wgpu::Buffer,
    /// Packed samples: (u, t), (dir, dt) per sample.
    pub samples: &'a wgpu::Buffer,
    /// The encoded inputs, a row per sample.
    pub enc: &'a wgpu::Buffer,
    /// The density network's outputs (density, geometry features), a row per sample.
    pub geo: &'a wgpu::Buffer,
    /// The colour per sample.
    pub rgb: &'a wgpu::Buffer,
}

impl<'a> SampleBuffers<'a> {
    /// The density MLP's inference: from the encoding to σ̂ and the features.
    pub fn density(&self) -> ForwardBuffers<'a> {
        ForwardBuffers { batch: self.batch, params: self.params, x: self.enc, y: self.geo, acts: None }
    }

    /// The colour MLP's inference: from the features to rgb.
    pub fn colour(&self) -> ForwardBuffers<'a> {
        ForwardBuffers { batch: self.batch, params: self.params, x: self.geo, y: self.rgb, acts: None }
    }
}

/// The buffers of a field's two MLPs in training: the density MLP, and the colour MLP on its
/// features (sized for the trainer's sample capacity).
pub struct MlpPairBuffers<'a> {
    /// The forward's buffers.
    pub forward: SampleBuffers<'a>,
    /// The weight gradients, over the whole parameter store.
    pub grad: &'a wgpu::Buffer,
    /// The density MLP's activations kept for the backward.
    pub density_acts: &'a wgpu::Buffer,
    /// The colour MLP's activations kept for the backward.
    pub colour_acts: &'a wgpu::Buffer,
    /// The density MLP's pre-activation gradients.
    pub density_dz: &'a wgpu::Buffer,
    /// The colour MLP's pre-activation gradients.
    pub colour_dz: &'a wgpu::Buffer,
    /// dL/dσ̂ per sample (from the volume renderer).
    pub d_sigma: &'a wgpu::Buffer,
    /// dL/d rgb per sample (vec4, from the volume renderer).
    pub d_rgb: &'a wgpu::Buffer,
    /// dL/d the colour MLP's input, whose features the density MLP computed.
    pub d_features: &'a wgpu::Buffer,
    /// The density MLP's split-K weight-gradient partial sums.
    pub density_partials: &'a wgpu::Buffer,
    /// The colour MLP's split-K weight-gradient partial sums.
    pub colour_partials: &'a wgpu::Buffer,
}

impl<'a> MlpPairBuffers<'a> {
    /// The density MLP's: from the encoding to σ̂ and the features, its gradients from both;
    /// `d_input` where the encoding before it trains too.
    pub fn density(&self, d_input: Option<&'a wgpu::Buffer>) -> MlpTrainingBuffers<'a> {
        let f = &self.forward;
        MlpTrainingBuffers {
            batch: f.batch,
            params: f.params,
            x: f.enc,
            y: f.geo,
            acts: self.density_acts,
            dz: self.density_dz,
            dy_a: self.d_features,
            dy_b: Some(self.d_sigma),
            dx: d_input,
            partials: self.density_partials,
            grad: self.grad,
        }
    }

    /// The colour MLP's: from the features to rgb, its input's gradient into `d_features`.
    pub fn colour(&self) -> MlpTrainingBuffers<'a> {
        let f = &self.forward;
        MlpTrainingBuffers {
            batch: f.batch,
            params: f.params,
            x: f.geo,
            y: f.rgb,
            acts: self.colour_acts,
            dz: self.colour_dz,
            dy_a: self.d_rgb,
            dy_b: None,
            dx: Some(self.d_features),
            partials: self.colour_partials,
            grad: self.grad,
        }
    }
}
