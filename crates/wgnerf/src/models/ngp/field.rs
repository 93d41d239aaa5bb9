//! The ngp field: hash-grid encoding of the position → density MLP (16 geometry features, the
//! first the density pre-activation) → with the spherical harmonics of the direction →
//! colour MLP (sigmoid RGB). Every part reads its parameters from one store (`params`), at the
//! offsets of its range, and writes per-sample rows whose layout `FieldLayout` fixes:
//! `enc [n][E]` (E = levels × features), `geo [n][32 + A]` (features 0..16, the A floats of
//! the appearance embedding, harmonics after them), `rgb [n][4]`.

use crate::error::Result;
use crate::gpu::GpuContext;
use crate::kernels::adam::AdamGroup;
use crate::kernels::appearance::{Appearance, AppearanceBuffers, AppearanceGpu, AppearanceGrads};
use crate::kernels::dispatch_args::{Count, DispatchArgs};
use crate::kernels::fused_mlp::spec::{Cols, DySource, GradIo, GradWrite, MlpIo, MlpSpec, OutActivation};
use crate::kernels::fused_mlp::{ForwardBuffers, FusedForward, MlpTraining, MlpTrainingBinds};
use crate::kernels::hash_grid::{HashGrid, HashGridBind, HashGridBuffers, HashGridIo, HashGridLayout};
use crate::kernels::poses::PER_IMAGE;
use crate::kernels::spherical_harmonics::{ShIo, SphericalHarmonics};
use crate::models::field::{MlpPairBuffers, SampleBuffers};
use crate::models::ngp::{NgpConfig, GEO_FEATURES};
use crate::params::{ParamLayout, ParamRange};

/// The field's shapes and where its parameters live.
#[derive(Clone, Debug)]
pub struct FieldLayout {
    pub grid: HashGridLayout,
    pub density: MlpSpec,
    pub colour: MlpSpec,
    pub params: ParamLayout,
    /// Floats of an image's appearance embedding (0: none), and the images.
    pub appearance: u32,
    pub appearance_images: u32,
    /// Training images whose poses are refined (0: none), `PER_IMAGE` floats each.
    pub poses: u32,
}

impl FieldLayout {
    pub fn new(config: &NgpConfig) -> Result<Self> {
        config.validate()?;
        let grid = config.grid.layout()?;
        let density = MlpSpec {
            n_in: grid.n_outputs(),
            hidden: vec![config.density_hidden],
            n_out: GEO_FEATURES,
            skip: None,
            out_activation: OutActivation::None,
            bias: false,
        };
        let colour = MlpSpec {
            n_in: config.geo_width(),
            hidden: vec![config.colour_hidden; 2],
            n_out: 3,
            skip: None,
            out_activation: OutActivation::Sigmoid,
            bias: false,
        };
        density.validate()?;
        colour.validate()?;
        let mut params = ParamLayout::default();
        let levels = grid
            .levels
            .iter()
            .enumerate()
            .map(|(i, l)| (format!("level{i}"), vec![l.entries, grid.config.features], l.offset))
            .collect();
        params.push("hash_grid", grid.n_params() as u32, levels);
        params.push("density_mlp", density.n_params(), density.tensors());
        params.push("colour_mlp", colour.n_params(), colour.tensors());
        let (appearance, appearance_images) = (config.appearance, config.appearance_images);
        if appearance > 0 && appearance_images == 0 {
            return Err(crate::error::Error::config(
                "appearance embeddings need the training images' count (NgpConfig::fit_to_views sets it)",
            ));
        }
        if appearance > 0 {
            let table = vec![("embeddings".to_string(), vec![appearance_images, appearance], 0)];
            params.push("appearance", appearance * appearance_images, table);
        }
        let poses = if config.camera_lr > 0.0 { appearance_images } else { 0 };
        if config.camera_lr > 0.0 && poses == 0 {
            return Err(crate::error::Error::config(
                "camera refinement needs the training images' count (NgpConfig::fit_to_views sets it)",
            ));
        }
        if poses > 0 {
            let per = PER_IMAGE as u32;
            params.push("poses", per * poses, vec![("corrections".to_string(), vec![poses, per], 0)]);
        }
        Ok(FieldLayout { grid, density, colour, params, appearance, appearance_images, poses })
    }

    /// Columns of the colour MLP's input rows (`NgpConfig::geo_width`).
    pub fn geo_width(&self) -> u32 {
        self.colour.n_in
    }

    /// Columns of their gradient rows: the geometry features', then the embedding's.
    pub fn d_geo_width(&self) -> u32 {
        GEO_FEATURES + self.appearance
    }

    /// Where the appearance kernels read and write, with embeddings.
    fn appearance_io(&self) -> Option<AppearanceGpu> {
        (self.appearance > 0).then(|| AppearanceGpu {
            width: self.appearance,
            n_images: self.appearance_images,
            offset: self.range("appearance").offset,
            geo_stride: self.geo_width(),
            geo_col: GEO_FEATURES,
            d_stride: self.d_geo_width(),
            d_col: GEO_FEATURES,
            _p0: 0,
        })
    }

    /// Columns of the hash encoding.
    pub fn enc_width(&self) -> u32 {
        self.grid.n_outputs()
    }

    pub fn range(&self, name: &str) -> &ParamRange {
        self.params.range(name).expect("the field's ranges")
    }

    /// Initial parameters: hash entries uniform in ±1e-4, Glorot MLP weights, appearance
    /// embeddings zero (every image starts at the mean that held-out views use).
    pub fn init_params(&self, seed: u32) -> Vec<f32> {
        let mut p = vec![0.0f32; self.params.len() as usize];
        let s = seed as u64;
        self.grid.init(&mut p[self.range("hash_grid").span()], s ^ 0x6861_7368);
        self.density.init(&mut p[self.range("density_mlp").span()], s ^ 0x6465_6e73);
        self.colour.init(&mut p[self.range("colour_mlp").span()], s ^ 0x636f_6c72);
        p
    }

    /// Adam's groups at `lr`: the hash tables, the appearance embeddings and the pose
    /// corrections (entries no sample touched skipped, their scatter-added gradient zeroed;
    /// the corrections at `camera_lr`, decayed as `lr` is), and the MLPs with L2 weight decay.
    pub fn adam_groups(&self, config: &NgpConfig, lr: f64) -> Vec<AdamGroup> {
        let grid = self.range("hash_grid");
        let mlps_end = self.range("colour_mlp").end();
        // Ranges the backward passes scatter-add into.
        let scattered = |r: &ParamRange, lr: f64| AdamGroup {
            start: r.offset,
            end: r.end(),
            lr,
            eps: config.eps,
            weight_decay: 0.0,
            skip_zero_grad: true,
            zero_grad: true,
        };
        let mut groups = vec![
            scattered(grid, lr),
            AdamGroup {
                start: grid.end(),
                end: mlps_end,
                lr,
                eps: config.eps,
                weight_decay: config.weight_decay,
                skip_zero_grad: false,
                zero_grad: false,
            },
        ];
        groups.extend(self.params.range("appearance").map(|a| scattered(a, lr)));
        groups.extend(
            self.params.range("poses").map(|p| scattered(p, config.camera_lr as f64 * lr / config.lr)),
        );
        groups
    }

    fn mlp_io(&self, range: &str, x: Cols, y: Cols, count: Count) -> MlpIo {
        MlpIo { offset: self.range(range).offset, x, y, count }
    }

    fn density_io(&self, count: Count) -> MlpIo {
        let e = self.enc_width();
        self.mlp_io(
            "density_mlp",
            Cols { col: 0, stride: e },
            Cols { col: 0, stride: self.geo_width() },
            count,
        )
    }

    fn colour_io(&self) -> MlpIo {
        let geo = Cols { col: 0, stride: self.geo_width() };
        self.mlp_io("colour_mlp", geo, Cols { col: 0, stride: 4 }, Count::Samples)
    }

    fn grid_io(&self, count: Count, in_stride: u32, in_first: u32) -> HashGridIo {
        let e = self.enc_width();
        HashGridIo { count, in_stride, in_first, out_stride: e, out_col: 0, d_stride: e, d_col: 0 }
    }
}

/// The field's forward over packed samples without keeping activations (renders).
pub struct Inference {
    grid: HashGrid,
    sh: SphericalHarmonics,
    /// The mean appearance embedding into every sample's row, with embeddings (boxed: most
    /// models have none).
    appearance: Option<Box<Appearance>>,
    density: FusedForward,
    colour: FusedForward,
}

pub struct InferenceBinds {
    grid: HashGridBind,
    sh: wgpu::BindGroup,
    appearance: Option<wgpu::BindGroup>,
    density: wgpu::BindGroup,
    colour: wgpu::BindGroup,
}

/// The harmonics after the features and the embedding.
fn sh_io(field: &FieldLayout) -> ShIo {
    ShIo { in_stride: 2, in_first: 1, out_stride: field.geo_width(), out_col: field.d_geo_width() }
}

impl Inference {
    pub fn new(ctx: &GpuContext, field: &FieldLayout) -> Result<Self> {
        Ok(Inference {
            grid: HashGrid::new(ctx, &field.grid, field.range("hash_grid").offset, false)?,
            sh: SphericalHarmonics::new(ctx, &sh_io(field))?,
            appearance: field
                .appearance_io()
                .map(|io| Appearance::new(ctx, &io, false).map(Box::new))
                .transpose()?,
            density: FusedForward::new(ctx, &field.density, &field.density_io(Count::Samples), false)?,
            colour: FusedForward::new(ctx, &field.colour, &field.colour_io(), false)?,
        })
    }

    pub fn bind(&self, ctx: &GpuContext, field: &FieldLayout, b: &SampleBuffers<'_>) -> InferenceBinds {
        InferenceBinds {
            grid: self.grid.bind(
                ctx,
                &field.grid_io(Count::Samples, 2, 0),
                &HashGridBuffers {
                    batch: b.batch,
                    points: b.samples,
                    params: b.params,
                    enc: b.enc,
                    grads: None,
                    d_points: None,
                },
            ),
            sh: self.sh.bind(ctx, b.batch, b.samples, b.geo),
            appearance: self.appearance.as_ref().map(|a| {
                a.bind(ctx, &AppearanceBuffers { batch: b.batch, params: b.params, geo: b.geo, grads: None })
            }),
            density: self.density.bind(ctx, &b.density()),
            colour: self.colour.bind(ctx, &b.colour()),
        }
    }

    /// Encoding, density MLP, harmonics, the mean appearance, colour MLP over the batch's
    /// samples.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, binds: &InferenceBinds, args: &DispatchArgs) {
        self.grid.record_indirect(pass, &binds.grid, args);
        self.density.record_indirect(pass, &binds.density, args);
        self.sh.record_indirect(pass, &binds.sh, args);
        if let (Some(a), Some(bind)) = (&self.appearance, &binds.appearance) {
            a.record_fill_indirect(pass, bind, args);
        }
        self.colour.record_indirect(pass, &binds.colour, args);
    }

    /// The same passes over `n` samples counted on the host (the batch's `n_samples` must be
    /// `n`): the field's colour at chosen points and directions (mesh export).
    pub fn record_direct(&self, pass: &mut wgpu::ComputePass<'_>, binds: &InferenceBinds, n: u32) {
        self.grid.record(pass, &binds.grid, n);
        self.density.record(pass, &binds.density, n);
        self.sh.record(pass, &binds.sh, n);
        if let (Some(a), Some(bind)) = (&self.appearance, &binds.appearance) {
            a.record_fill(pass, bind, n);
        }
        self.colour.record(pass, &binds.colour, n);
    }
}

/// Density pre-activations without the colour: at occupancy-grid points, in chunks (the
/// encodings of all the points of an update would not fit one storage binding), or at the
/// packed samples of a march (for the visibility pass).
pub struct PointDensity {
    grid: HashGrid,
    density: FusedForward,
    count: Count,
}

/// Buffers of one chunk of points: `geo` receives the 16 features (σ̂ in column 0), in rows
/// of `GEO_FEATURES` floats for points, of `FieldLayout::geo_width` for samples.
pub struct PointBuffers<'a> {
    /// A `Batch` whose `n_points` is the chunk's point count (`n_samples` for samples).
    pub batch: &'a wgpu::Buffer,
    pub params: &'a wgpu::Buffer,
    pub points: &'a wgpu::Buffer,
    pub enc: &'a wgpu::Buffer,
    pub geo: &'a wgpu::Buffer,
}

pub struct PointBinds {
    grid: HashGridBind,
    density: wgpu::BindGroup,
}

impl PointDensity {
    /// At points (vec4 each, xyz in the unit cube).
    pub fn new(ctx: &GpuContext, field: &FieldLayout) -> Result<Self> {
        Self::with(ctx, field, Count::Points, GEO_FEATURES)
    }

    /// At packed samples (two vec4 each, (u, t) first).
    pub fn for_samples(ctx: &GpuContext, field: &FieldLayout) -> Result<Self> {
        Self::with(ctx, field, Count::Samples, field.geo_width())
    }

    fn with(ctx: &GpuContext, field: &FieldLayout, count: Count, stride: u32) -> Result<Self> {
        let io = MlpIo { y: Cols { col: 0, stride }, ..field.density_io(count) };
        Ok(PointDensity {
            grid: HashGrid::new(ctx, &field.grid, field.range("hash_grid").offset, false)?,
            density: FusedForward::new(ctx, &field.density, &io, false)?,
            count,
        })
    }

    /// The binds of the chunk of points starting at point `first`.
    pub fn bind(
        &self,
        ctx: &GpuContext,
        field: &FieldLayout,
        first: u32,
        b: &PointBuffers<'_>,
    ) -> PointBinds {
        PointBinds {
            grid: self.grid.bind(
                ctx,
                &field.grid_io(self.count, if self.count == Count::Points { 1 } else { 2 }, first),
                &HashGridBuffers {
                    batch: b.batch,
                    points: b.points,
                    params: b.params,
                    enc: b.enc,
                    grads: None,
                    d_points: None,
                },
            ),
            density: self.density.bind(
                ctx,
                &ForwardBuffers { batch: b.batch, params: b.params, x: b.enc, y: b.geo, acts: None },
            ),
        }
    }

    /// σ̂ of the chunk's `n` points into `geo` column 0.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, binds: &PointBinds, n: u32) {
        self.grid.record(pass, &binds.grid, n);
        self.density.record(pass, &binds.density, n);
    }

    /// The same over the batch's count, sized by `args` (written from the same batch).
    pub fn record_indirect(&self, pass: &mut wgpu::ComputePass<'_>, binds: &PointBinds, args: &DispatchArgs) {
        self.grid.record_indirect(pass, &binds.grid, args);
        self.density.record_indirect(pass, &binds.density, args);
    }
}

/// The field's training passes: forward keeping activations, backward from the volume
/// renderer's gradients to every parameter.
pub struct Training {
    grid: HashGrid,
    /// The grid's point gradient is taken (camera refinement).
    positions: bool,
    sh: SphericalHarmonics,
    appearance: Option<Appearance>,
    density: MlpTraining,
    colour: MlpTraining,
}

/// Training buffers: the MLPs' (`mlps.d_features` is dL/d geometry features and appearance
/// embedding, `[n][FieldLayout::d_geo_width]`), the hash grid's input gradient, and the
/// step's rays and their sample ranges (which image's embedding a sample takes).
pub struct TrainingBuffers<'a> {
    pub mlps: MlpPairBuffers<'a>,
    /// dL/d encoding `[n][E]` (the density MLP's input gradient).
    pub d_enc: &'a wgpu::Buffer,
    pub rays: &'a wgpu::Buffer,
    pub ranges: &'a wgpu::Buffer,
    /// dL/du per sample (vec4), with camera refinement.
    pub d_points: Option<&'a wgpu::Buffer>,
}

pub struct TrainingBinds {
    grid: HashGridBind,
    sh: wgpu::BindGroup,
    appearance: Option<wgpu::BindGroup>,
    density: MlpTrainingBinds,
    colour: MlpTrainingBinds,
}

impl Training {
    pub fn new(ctx: &GpuContext, field: &FieldLayout, max_samples: u32) -> Result<Self> {
        let density_io = field.density_io(Count::Samples);
        let colour_io = field.colour_io();
        // The input gradient of the features and the embedding: the harmonics have no parameters.
        let d_geo = field.d_geo_width();
        let colour_grads = GradIo {
            dy_a: DySource { at: Cols { col: 0, stride: 4 }, out: 0, width: 3 },
            dy_b: None,
            dx: Cols { col: 0, stride: d_geo },
            n_dx: d_geo,
        };
        let e = field.enc_width();
        let density_grads = GradIo {
            dy_a: DySource { at: Cols { col: 0, stride: d_geo }, out: 0, width: GEO_FEATURES },
            dy_b: Some(DySource { at: Cols { col: 0, stride: 1 }, out: 0, width: 1 }),
            dx: Cols { col: 0, stride: e },
            n_dx: e,
        };
        let write = GradWrite::Overwrite;
        Ok(Training {
            grid: if field.poses > 0 {
                HashGrid::with_positions(ctx, &field.grid, field.range("hash_grid").offset)?
            } else {
                HashGrid::new(ctx, &field.grid, field.range("hash_grid").offset, true)?
            },
            positions: field.poses > 0,
            sh: SphericalHarmonics::new(ctx, &sh_io(field))?,
            appearance: field.appearance_io().map(|io| Appearance::new(ctx, &io, true)).transpose()?,
            density: MlpTraining::new(ctx, &field.density, &density_io, &density_grads, max_samples, write)?,
            colour: MlpTraining::new(ctx, &field.colour, &colour_io, &colour_grads, max_samples, write)?,
        })
    }

    /// Floats of the two weight-gradient partial buffers.
    pub fn partials_len(&self) -> (u64, u64) {
        (self.density.partials_len(), self.colour.partials_len())
    }

    pub fn bind(&self, ctx: &GpuContext, field: &FieldLayout, b: &TrainingBuffers<'_>) -> TrainingBinds {
        let f = &b.mlps.forward;
        TrainingBinds {
            grid: self.grid.bind(
                ctx,
                &field.grid_io(Count::Samples, 2, 0),
                &HashGridBuffers {
                    batch: f.batch,
                    points: f.samples,
                    params: f.params,
                    enc: f.enc,
                    grads: Some((b.d_enc, b.mlps.grad)),
                    d_points: b.d_points,
                },
            ),
            sh: self.sh.bind(ctx, f.batch, f.samples, f.geo),
            appearance: self.appearance.as_ref().map(|a| {
                let grads = AppearanceGrads {
                    rays: b.rays,
                    ranges: b.ranges,
                    d_geo: b.mlps.d_features,
                    grad: b.mlps.grad,
                };
                a.bind(
                    ctx,
                    &AppearanceBuffers { batch: f.batch, params: f.params, geo: f.geo, grads: Some(grads) },
                )
            }),
            density: self.density.bind(ctx, &b.mlps.density(Some(b.d_enc))),
            colour: self.colour.bind(ctx, &b.mlps.colour()),
        }
    }

    /// One pass over the batch's samples (of `n_rays` rays). The forward passes keep what the
    /// backward needs; the backward ones go from the volume renderer's dL/dσ̂ and dL/d rgb to
    /// the gradient of every parameter (weights overwritten, hash entries and embeddings added
    /// to: `grad`'s ranges of those must start at zero). The appearance passes record nothing
    /// without embeddings.
    pub fn record_pass(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        b: &TrainingBinds,
        args: &DispatchArgs,
        n_rays: u32,
        which: FieldPass,
    ) {
        let appearance = self.appearance.as_ref().zip(b.appearance.as_ref());
        match which {
            FieldPass::Encode => self.grid.record_indirect(pass, &b.grid, args),
            FieldPass::DensityMlp => self.density.forward.record_indirect(pass, &b.density.forward, args),
            FieldPass::Harmonics => self.sh.record_indirect(pass, &b.sh, args),
            // The mean first, for the sparsity prior's points, which belong to no ray.
            FieldPass::Appearance => {
                if let Some((a, bind)) = appearance {
                    a.record_fill_indirect(pass, bind, args);
                    a.record_gather(pass, bind, n_rays);
                }
            }
            FieldPass::ColourMlp => self.colour.forward.record_indirect(pass, &b.colour.forward, args),
            FieldPass::ColourBackward => self.colour.backward.record_indirect(pass, &b.colour.backward, args),
            FieldPass::AppearanceBackward => {
                if let Some((a, bind)) = appearance {
                    a.record_scatter(pass, bind, n_rays);
                }
            }
            FieldPass::ColourWeightGrad => self.colour.wgrad.record_batch(pass, &b.colour.wgrad),
            FieldPass::DensityBackward => {
                self.density.backward.record_indirect(pass, &b.density.backward, args)
            }
            FieldPass::DensityWeightGrad => self.density.wgrad.record_batch(pass, &b.density.wgrad),
            FieldPass::EncodeBackward => self.grid.record_backward_indirect(pass, &b.grid, args),
            FieldPass::EncodePositions => {
                if self.positions {
                    self.grid.record_positions_indirect(pass, &b.grid, args)
                }
            }
        }
    }
}

/// The field's training passes, in dispatch order within the forward and the backward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldPass {
    Encode,
    DensityMlp,
    Harmonics,
    Appearance,
    ColourMlp,
    ColourBackward,
    AppearanceBackward,
    ColourWeightGrad,
    DensityBackward,
    DensityWeightGrad,
    EncodeBackward,
    /// dL/du of the samples (camera refinement; nothing without it).
    EncodePositions,
}
