//! The seed model's field over packed samples: the frequency encodings of position and
//! direction, and its network as two generated MLPs (`crate::mlp`), the trunk with the
//! σ̂ and feature heads, then the direction head on the features and the encoded direction.
//! Per-sample rows: `enc [n][pos_stride]` (the encoded position), `geo [n][geo_stride]`
//! (σ̂ in column `SIGMA_COL`, the features from `FEATURES_COL`, the encoded direction right
//! after them), `rgb [n][4]`.
//!
//! The seed's checkpoints keep its network's parameter order (`network::NetLayout`, as the
//! first version of the format did); `SeedField::from_net_params` and `to_net_params` map
//! them onto the field's two ranges and back.

use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::kernels::dispatch_args::{Count, DispatchArgs};
use crate::kernels::frequency_encoding::{FrequencyEncoding, FrequencyEncodingBuffers, FrequencyEncodingGpu};
use crate::kernels::fused_mlp::spec::{Cols, DySource, GradIo, GradWrite, MlpIo, MlpSpec, OutActivation};
use crate::kernels::fused_mlp::{FusedForward, MlpTraining, MlpTrainingBinds};
use crate::models::field::{MlpPairBuffers, SampleBuffers};
use crate::models::seed::network::{NetConfig, NetLayout};
use crate::params::ParamLayout;

/// Column of σ̂ in a `geo` row; the features follow from `FEATURES_COL`, on a quad.
pub const SIGMA_COL: u32 = 3;
/// Column of the first feature in a `geo` row.
pub const FEATURES_COL: u32 = 4;
// The density MLP writes σ̂ and the features as one run of outputs.
const _: () = assert!(SIGMA_COL + 1 == FEATURES_COL);

/// The seed field's shapes and where its parameters live.
#[derive(Clone, Debug)]
pub struct SeedField {
    pub net: NetLayout,
    pub density: MlpSpec,
    pub colour: MlpSpec,
    pub params: ParamLayout,
    /// Floats per row of the encoded position.
    pub pos_stride: u32,
    /// Floats per `geo` row.
    pub geo_stride: u32,
}

/// A run of parameters that the network's order and the field's share: (from, to, len).
type Segment = (u32, u32, u32);

impl SeedField {
    pub fn new(config: &NetConfig) -> Result<Self> {
        let net = config.layout()?;
        let h = config.hidden;
        let density = MlpSpec {
            n_in: config.pos_dim(),
            hidden: vec![h; config.layers as usize],
            n_out: 1 + h,
            skip: (config.skip > 0).then_some(config.skip as usize),
            out_activation: OutActivation::None,
            bias: true,
        };
        let colour = MlpSpec {
            n_in: h + config.dir_dim(),
            hidden: vec![config.dir_hidden()],
            n_out: 3,
            skip: None,
            out_activation: OutActivation::Sigmoid,
            bias: true,
        };
        density.validate()?;
        colour.validate()?;
        let mut params = ParamLayout::default();
        params.push("density_mlp", density.n_params(), density.tensors());
        params.push("colour_mlp", colour.n_params(), colour.tensors());
        let geo_stride = (FEATURES_COL + colour.n_in).next_multiple_of(4);
        Ok(SeedField {
            pos_stride: config.pos_dim().next_multiple_of(4),
            geo_stride,
            net,
            density,
            colour,
            params,
        })
    }

    fn frequency_params(&self) -> FrequencyEncodingGpu {
        let c = &self.net.config;
        let dir_col = FEATURES_COL + c.hidden;
        FrequencyEncodingGpu {
            pos_freqs: c.pos_freqs,
            dir_freqs: c.dir_freqs,
            pos_stride: self.pos_stride,
            dir_stride: self.geo_stride,
            dir_col,
            dir_end: self.geo_stride,
            _pad: [0; 2],
        }
    }

    fn density_io(&self) -> MlpIo {
        MlpIo {
            offset: self.params.range("density_mlp").expect("the field's ranges").offset,
            x: Cols { col: 0, stride: self.pos_stride },
            y: Cols { col: SIGMA_COL, stride: self.geo_stride },
            count: Count::Samples,
        }
    }

    fn colour_io(&self) -> MlpIo {
        MlpIo {
            offset: self.params.range("colour_mlp").expect("the field's ranges").offset,
            x: Cols { col: FEATURES_COL, stride: self.geo_stride },
            y: Cols { col: 0, stride: 4 },
            count: Count::Samples,
        }
    }

    /// Where each parameter of the network's order goes in the field's: the trunk and the
    /// direction head are laid out alike; the σ̂ and feature heads, both on the trunk's last
    /// layer, interleave into the density MLP's output layer (σ̂ first).
    fn segments(&self) -> Vec<Segment> {
        let net = &self.net;
        let d = net.depth();
        let (sigma, feat, dir) = (&net.layers[d], &net.layers[d + 1], &net.layers[d + 2]);
        let h = net.config.hidden;
        let out = &self.density.layers()[d];
        let colour = self.params.range("colour_mlp").expect("the field's ranges").offset;
        let mut seg = vec![(0, 0, sigma.w_off)];
        for k in 0..h {
            seg.push((sigma.w_off + k, out.w_off + k * (1 + h), 1));
            seg.push((feat.w_off + k * h, out.w_off + k * (1 + h) + 1, h));
        }
        seg.push((sigma.b_off, out.b_off, 1));
        seg.push((feat.b_off, out.b_off + 1, h));
        seg.push((dir.w_off, colour, net.n_params - dir.w_off));
        seg
    }

    /// The field's parameters from the network's (a seed checkpoint's order).
    pub fn from_net_params(&self, net_params: &[f32]) -> Result<Vec<f32>> {
        if net_params.len() != self.net.n_params as usize {
            return Err(Error::config(format!(
                "the seed network has {} parameters, the checkpoint {}",
                self.net.n_params,
                net_params.len()
            )));
        }
        let mut out = vec![0.0; self.params.len() as usize];
        for (from, to, len) in self.segments() {
            let (from, to, len) = (from as usize, to as usize, len as usize);
            out[to..to + len].copy_from_slice(&net_params[from..from + len]);
        }
        Ok(out)
    }

    /// The network's parameters (a seed checkpoint's order) from the field's.
    pub fn to_net_params(&self, params: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; self.net.n_params as usize];
        for (from, to, len) in self.segments() {
            let (from, to, len) = (from as usize, to as usize, len as usize);
            out[from..from + len].copy_from_slice(&params[to..to + len]);
        }
        out
    }
}

/// The seed field's forward over packed samples (renders).
pub struct SeedInference {
    encoding: FrequencyEncoding,
    density: FusedForward,
    colour: FusedForward,
}

pub struct SeedInferenceBinds {
    encoding: wgpu::BindGroup,
    density: wgpu::BindGroup,
    colour: wgpu::BindGroup,
}

impl SeedInference {
    pub fn new(ctx: &GpuContext, field: &SeedField) -> Result<Self> {
        Ok(SeedInference {
            encoding: FrequencyEncoding::new(ctx, &field.frequency_params())?,
            density: FusedForward::new(ctx, &field.density, &field.density_io(), false)?,
            colour: FusedForward::new(ctx, &field.colour, &field.colour_io(), false)?,
        })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &SampleBuffers<'_>) -> SeedInferenceBinds {
        SeedInferenceBinds {
            encoding: self.encoding.bind(
                ctx,
                &FrequencyEncodingBuffers { batch: b.batch, samples: b.samples, pos: b.enc, dir: b.geo },
            ),
            density: self.density.bind(ctx, &b.density()),
            colour: self.colour.bind(ctx, &b.colour()),
        }
    }

    /// Encodings, density MLP, colour MLP over the batch's samples.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, binds: &SeedInferenceBinds, args: &DispatchArgs) {
        self.encoding.record_indirect(pass, &binds.encoding, args);
        self.density.record_indirect(pass, &binds.density, args);
        self.colour.record_indirect(pass, &binds.colour, args);
    }
}

/// The seed field's training passes: the forward keeping activations, the backward from the
/// volume renderer's dL/dσ̂ and dL/d rgb to every parameter, the colour MLP's gradient of the
/// features feeding the density MLP's feature outputs. The weight gradients add to `grad`,
/// so a step cut into chunks sums them (the trainer clears it first).
pub struct SeedTraining {
    encoding: FrequencyEncoding,
    density: MlpTraining,
    colour: MlpTraining,
}

pub struct SeedTrainingBinds {
    encoding: wgpu::BindGroup,
    density: MlpTrainingBinds,
    colour: MlpTrainingBinds,
}

/// The seed field's training passes, in dispatch order within the forward and the backward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeedFieldPass {
    Encode,
    DensityMlp,
    ColourMlp,
    ColourBackward,
    ColourWeightGrad,
    DensityBackward,
    DensityWeightGrad,
}

impl SeedTraining {
    /// For chunks of up to `max_samples` samples.
    pub fn new(ctx: &GpuContext, field: &SeedField, max_samples: u32) -> Result<Self> {
        let h = field.net.config.hidden;
        let (density_io, colour_io) = (field.density_io(), field.colour_io());
        let colour_grads = GradIo {
            dy_a: DySource { at: Cols { col: 0, stride: 4 }, out: 0, width: 3 },
            dy_b: None,
            dx: Cols { col: 0, stride: h },
            n_dx: h,
        };
        let density_grads = GradIo {
            dy_a: DySource { at: Cols { col: 0, stride: h }, out: 1, width: h },
            dy_b: Some(DySource { at: Cols { col: 0, stride: 1 }, out: 0, width: 1 }),
            dx: Cols { col: 0, stride: 1 },
            n_dx: 0,
        };
        let write = GradWrite::Add;
        Ok(SeedTraining {
            encoding: FrequencyEncoding::new(ctx, &field.frequency_params())?,
            density: MlpTraining::new(ctx, &field.density, &density_io, &density_grads, max_samples, write)?,
            colour: MlpTraining::new(ctx, &field.colour, &colour_io, &colour_grads, max_samples, write)?,
        })
    }

    /// Floats of the two weight-gradient partial buffers.
    pub fn partials_len(&self) -> (u64, u64) {
        (self.density.partials_len(), self.colour.partials_len())
    }

    /// The passes bound to `b` (sized for the trainer's chunk; `d_features` is dL/d the
    /// features `[n][hidden]`).
    pub fn bind(&self, ctx: &GpuContext, b: &MlpPairBuffers<'_>) -> SeedTrainingBinds {
        let f = &b.forward;
        SeedTrainingBinds {
            encoding: self.encoding.bind(
                ctx,
                &FrequencyEncodingBuffers { batch: f.batch, samples: f.samples, pos: f.enc, dir: f.geo },
            ),
            density: self.density.bind(ctx, &b.density(None)),
            colour: self.colour.bind(ctx, &b.colour()),
        }
    }

    /// One pass over the chunk's `n` samples (the batch's `n_samples`).
    pub fn record_pass(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        b: &SeedTrainingBinds,
        which: SeedFieldPass,
        n: u32,
    ) {
        match which {
            SeedFieldPass::Encode => self.encoding.record(pass, &b.encoding, n),
            SeedFieldPass::DensityMlp => self.density.forward.record(pass, &b.density.forward, n),
            SeedFieldPass::ColourMlp => self.colour.forward.record(pass, &b.colour.forward, n),
            SeedFieldPass::ColourBackward => self.colour.backward.record(pass, &b.colour.backward, n),
            SeedFieldPass::ColourWeightGrad => self.colour.wgrad.record(pass, &b.colour.wgrad, n),
            SeedFieldPass::DensityBackward => self.density.backward.record(pass, &b.density.backward, n),
            SeedFieldPass::DensityWeightGrad => self.density.wgrad.record(pass, &b.density.wgrad, n),
        }
    }
}
