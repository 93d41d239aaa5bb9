//! The field a render's samples go through: the ngp field's inference or the seed field's,
//! and the per-sample rows each needs.

use crate::error::Result;
use crate::gpu::GpuContext;
use crate::kernels::dispatch_args::DispatchArgs;
use crate::kernels::volume::{self, Loss, VolumeConfig};
use crate::models::field::SampleBuffers;
use crate::models::ngp::field::{FieldLayout, Inference, InferenceBinds};
use crate::models::ngp::NgpConfig;
use crate::models::seed::field::{SeedField, SeedInference, SeedInferenceBinds, SIGMA_COL};
use crate::models::seed::TrainConfig;

/// Per-sample floats of a field's two row buffers, `enc` and `geo`.
pub struct Rows {
    pub enc: u32,
    pub geo: u32,
}

/// A model's field at render time.
pub enum Field {
    Ngp { layout: Box<FieldLayout>, inference: Inference },
    Seed { inference: SeedInference },
}

/// A field's bind groups over a renderer's buffers.
pub enum FieldBinds {
    Ngp(InferenceBinds),
    Seed(SeedInferenceBinds),
}

impl Field {
    /// The ngp field of `config`, with its rows.
    pub fn ngp(ctx: &GpuContext, config: &NgpConfig) -> Result<(Self, Rows)> {
        let layout = FieldLayout::new(config)?;
        let rows = Rows { enc: layout.enc_width(), geo: layout.geo_width() };
        let inference = Inference::new(ctx, &layout)?;
        Ok((Field::Ngp { layout: Box::new(layout), inference }, rows))
    }

    /// The seed field of `config`, with its rows and its volume integral (ReLU density to
    /// the far bin).
    pub fn seed(ctx: &GpuContext, config: &TrainConfig) -> Result<(Self, Rows, VolumeConfig)> {
        let layout = SeedField::new(&config.net)?;
        let rows = Rows { enc: layout.pos_stride, geo: layout.geo_stride };
        let volume = VolumeConfig {
            activation: volume::Activation::Relu,
            loss: Loss::L2,
            sigma_col: SIGMA_COL,
            geo_stride: layout.geo_stride,
            sub_rays: 1,
            distortion: 0.0,
            loss_pixels: None,
        };
        Ok((Field::Seed { inference: SeedInference::new(ctx, &layout)? }, rows, volume))
    }

    /// The bind groups of an inference over `b`.
    pub fn bind(&self, ctx: &GpuContext, b: &SampleBuffers<'_>) -> FieldBinds {
        match self {
            Field::Ngp { layout, inference } => FieldBinds::Ngp(inference.bind(ctx, layout, b)),
            Field::Seed { inference } => FieldBinds::Seed(inference.bind(ctx, b)),
        }
    }

    /// The inference over the batch's samples, sized by `args`.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, binds: &FieldBinds, args: &DispatchArgs) {
        match (self, binds) {
            (Field::Ngp { inference, .. }, FieldBinds::Ngp(b)) => inference.record(pass, b, args),
            (Field::Seed { inference }, FieldBinds::Seed(b)) => inference.record(pass, b, args),
            _ => unreachable!("binds are made for the renderer's field"),
        }
    }
}
