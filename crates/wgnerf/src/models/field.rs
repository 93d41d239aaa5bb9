//! What every model's field shares: the per-sample buffers its passes read and write.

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
