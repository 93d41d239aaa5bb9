//! The ngp model's configuration ([`NgpConfig`]) and what follows from it alone.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
pub use crate::estimator::SceneCube;
use crate::kernels::adam::AdamSettings;
pub use crate::kernels::camera_rays::SampleFrom;
pub use crate::kernels::hash_grid::HashGridConfig;
use crate::kernels::volume::{self, Background, Loss, VolumeConfig};
use crate::state::MAX_SAMPLES_PER_RAY;

/// The photometric loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LossKind {
    /// Squared error (instant-ngp's NeRF default).
    L2,
    /// Huber: squared below `huber_delta`, linear above (robust to outliers).
    Huber,
}

/// Everything that decides the ngp model's mathematics: the default model.
///
/// Build it from `Default` (instant-ngp's configuration) or [`crate::scene::ngp_config`] and
/// assign fields; older `config.json` files and checkpoint headers lacking later fields read
/// as the defaults:
///
/// ```
/// let read: wgnerf::NgpConfig = serde_json::from_str(r#"{"occupancy_res": 64}"#).unwrap();
/// let mut want = wgnerf::NgpConfig::default();
/// want.occupancy_res = 64;
/// assert_eq!(read, want);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
#[non_exhaustive]
pub struct NgpConfig {
    /// The multiresolution hash encoding of positions.
    pub grid: HashGridConfig,
    /// Width of the density MLP's hidden layer.
    pub density_hidden: u32,
    /// Width of the colour MLP's two hidden layers.
    pub colour_hidden: u32,
    /// Cells per side of the occupancy grid.
    pub occupancy_res: u32,
    /// March steps along the scene cube's diagonal.
    pub steps_per_diagonal: u32,
    /// Samples a ray keeps at most (the march stops there).
    pub max_samples_per_ray: u32,
    /// Samples a step trains on: those its rays visit before they terminate (the ray count
    /// follows from the kept samples per ray measured).
    pub samples_per_step: u32,
    /// Adam's initial learning rate.
    pub lr: f64,
    /// The learning rate is multiplied by `lr_decay` every `lr_decay_steps` steps, smoothly.
    pub lr_decay: f64,
    /// Steps over which the learning rate falls by `lr_decay`.
    pub lr_decay_steps: u32,
    /// Adam's first-moment decay.
    pub beta1: f64,
    /// Adam's second-moment decay.
    pub beta2: f64,
    /// Adam's denominator floor.
    pub eps: f64,
    /// L2 weight decay on the MLP weights.
    pub weight_decay: f64,
    /// The photometric loss.
    pub loss: LossKind,
    /// Where the Huber loss turns linear.
    pub huber_delta: f32,
    /// Train against a random background colour per ray where the training images have alpha
    /// (instant-ngp's way to keep empty space empty); opaque images, whose background is part
    /// of what they show, always train on `background` (see [`Self::training_background`]).
    pub random_background: bool,
    /// Grey level behind evaluations and renders, and behind training on opaque images or
    /// without `random_background`.
    pub background: f32,
    /// Where a step's rays come from.
    pub sample_from: SampleFrom,
    /// Seed of the initial weights and of every random choice.
    pub seed: u32,
    /// The scene cube, fixed when a run starts (from the data's box, else the cameras).
    pub cube: Option<SceneCube>,
    /// Model all of space, not just the cube (unbounded scenes: a capture's room or
    /// landscape): the hash grid and the occupancy grid cover mip-NeRF 360's contraction of
    /// space (in the max norm), the cube in their middle half and everything beyond it in the
    /// shell around, and the march steps grow with the distance beyond the cube.
    pub contract: bool,
    /// Samples whose alpha (1 - exp(-sigma dt)) is below this are empty space in training and
    /// renders (nerfacc's `alpha_thre`): not trained on, and no part of a ray's transmittance.
    /// It is capped by the occupancy grid's mean density ([`Self::skipped_alpha`]); 0 for
    /// none.
    pub min_alpha: f32,
    /// Rays per pixel side: a pixel is the mean of `supersample`² rays through the centres
    /// of a grid over it, in training (the loss is taken on the mean, as the images' pixels
    /// are means over their area) and in renders.
    pub supersample: u32,
    /// Weight of mip-NeRF 360's distortion loss (distances in units of the scene cube's
    /// diagonal), averaged over the rays; 0 for none.
    pub distortion_loss: f32,
    /// Weight of the sparsity prior: the mean opacity of a march step at random points
    /// (`samples_per_step / 8` a step, each in the first occupied cell of 10 random draws,
    /// else in the last, empty one), which empties faint density that the images do not
    /// hold; 0 for none.
    pub sparsity_loss: f32,
    /// Floats of a learned per-image appearance embedding (NeRF-W's, nerfacto's) that enters
    /// the colour MLP, so that exposure and white balance that change between a capture's
    /// images are not baked into the geometry; 0 for none. Held-out views and renders take
    /// the mean embedding.
    pub appearance: u32,
    /// Training images, each with its own embedding and pose correction (set from the views
    /// by [`Self::fit_to_views`]; only read with `appearance` or `camera_lr`).
    pub appearance_images: u32,
    /// Camera refinement (nerfacto's camera optimizer): Adam's learning rate of a learned
    /// correction of each training image's pose (a rotation vector in radians and a
    /// translation in scene-cube sides), decayed as `lr` is; 0 for none. Held-out views and
    /// renders keep their cameras as given. Off by default: on a bonsai capture whose training
    /// poses were turned by 1°, 1e-4 won back 3.8 of the 4.7 dB held out that they cost; on
    /// COLMAP's own poses it cost 0.5 dB there and gained 0.1 dB on a plush toy
    /// (`bench/RESULTS.md`, "Camera refinement").
    pub camera_lr: f32,
}

impl Default for NgpConfig {
    /// instant-ngp's NeRF configuration.
    fn default() -> Self {
        NgpConfig {
            grid: HashGridConfig::default(),
            density_hidden: 64,
            colour_hidden: 64,
            occupancy_res: 128,
            steps_per_diagonal: crate::estimator::STEPS_PER_DIAGONAL,
            max_samples_per_ray: crate::estimator::DEFAULT_MAX_SAMPLES_PER_RAY,
            samples_per_step: 1 << 18,
            lr: 1e-2,
            lr_decay: 0.33,
            lr_decay_steps: 10_000,
            beta1: 0.9,
            beta2: 0.99,
            eps: 1e-15,
            weight_decay: 1e-6,
            loss: LossKind::L2,
            huber_delta: 0.1,
            random_background: true,
            background: 1.0,
            sample_from: SampleFrom::All,
            seed: 0,
            cube: None,
            contract: false,
            min_alpha: 0.0,
            supersample: 1,
            distortion_loss: 0.0,
            sparsity_loss: 0.0,
            appearance: 0,
            appearance_images: 0,
            camera_lr: 0.0,
        }
    }
}

/// Rays crossing the whole cube that a step's samples hold at the fitted march step (see
/// `NgpConfig::budget_steps`). instant-ngp's fox (135×240, 43 views) on lavapipe, 240 s: the
/// footprint's 1024 steps gave 322 steps of about 85 rays, 21.45 dB held out; 256 steps gave
/// 481 steps of about 250 rays, 23.07 dB.
pub const RAYS_ACROSS: u32 = 64;

/// The distortion loss's weight for opaque training images, as captures are (see
/// [`NgpConfig::fit_to_contracting`]): its pull of a ray's weights together keeps a capture's
/// rays short. instant-ngp's fox at 240 s on lavapipe: 0 → 21.98 dB held out, 0.01 → 22.71,
/// 0.1 → 12.08 (everything collapsed onto near surfaces); see bench/RESULTS.md.
pub const CAPTURE_DISTORTION_LOSS: f32 = 0.01;

/// The alpha below which a contracted model's samples are empty space (see
/// [`NgpConfig::fit_to_contracting`]; nerfacc's for unbounded scenes). Many of a capture's
/// samples before its rays terminate are faint: on a trained bonsai (COLMAP, contracted) it
/// took the kept samples a ray from 24.7 to 15.7, and a step's rays from 704 to 1088; after
/// 600 s on lavapipe the bonsai scored 28.13 and 27.35 dB held out against 26.72 and 27.26,
/// a plush toy 28.44 and 28.24 against 28.74 and 28.24 (see bench/RESULTS.md).
pub const CAPTURE_MIN_ALPHA: f32 = 0.01;

/// Samples a step trains on by default on a CPU rasterizer (lavapipe), where a GPU's 2^18
/// would make steps of tens of seconds.
pub const CPU_SAMPLES_PER_STEP: u32 = 1 << 14;

/// Cells per side of the occupancy grid by default on a CPU rasterizer: an update evaluates the
/// density at up to every cell, and 128³ of them cost there as much as a hundred steps.
pub const CPU_OCCUPANCY_RES: u32 = 64;

/// log2 of the hash table's entries per level by default on a CPU rasterizer: a step of
/// `CPU_SAMPLES_PER_STEP` samples touches at most 2^17 entries of a level, and Adam walks
/// every entry every step, so instant-ngp's 2^19 costs there more than the rest of the step
/// (Lego at 100×100 in 120 s: 23.8 dB with 2^17, 21.6 dB with 2^19).
pub const CPU_LOG2_TABLE: u32 = 17;

/// The most rays a pixel side takes (`supersample`).
pub const MAX_SUPERSAMPLE: u32 = 4;
/// March steps along the cube's diagonal a configuration may ask for.
pub const STEPS_PER_DIAGONAL_RANGE: std::ops::RangeInclusive<u32> = 16..=8192;
/// Samples a step may train on.
pub const SAMPLES_PER_STEP_RANGE: std::ops::RangeInclusive<u32> = 1024..=1 << 24;

/// Outputs of the density MLP (geometry features, the first one the density pre-activation).
pub const GEO_FEATURES: u32 = 16;
/// Columns of the colour MLP's input without appearance embeddings: the geometry features,
/// then the spherical harmonics (see [`NgpConfig::geo_width`]).
pub const GEO_WIDTH: u32 = GEO_FEATURES + crate::kernels::spherical_harmonics::N_OUTPUTS;

impl NgpConfig {
    /// Columns of the colour MLP's input rows: the geometry features, the appearance
    /// embedding, then the 16 spherical harmonics of the direction.
    pub fn geo_width(&self) -> u32 {
        GEO_WIDTH + self.appearance
    }

    /// The learning rate of the update made at `step` (0-based).
    pub fn lr_at(&self, step: u32) -> f64 {
        self.lr * self.lr_decay.powf(step as f64 / self.lr_decay_steps.max(1) as f64)
    }

    /// Caps what costs most on a CPU rasterizer at the `CPU_*` constants (samples a step,
    /// occupancy cells, hash-table entries); a GPU keeps every value.
    pub fn fit_adapter(&mut self, adapter: &crate::gpu::AdapterSummary) {
        if adapter.is_cpu() {
            self.samples_per_step = self.samples_per_step.min(CPU_SAMPLES_PER_STEP);
            self.occupancy_res = self.occupancy_res.min(CPU_OCCUPANCY_RES);
            self.grid.log2_table = self.grid.log2_table.min(CPU_LOG2_TABLE);
        }
    }

    /// Sets the scene cube and fits the march step, the finest hash level and the number of
    /// levels to the pixel footprint of `cams` there (what `train` does for a new run; see
    /// [`SceneCube::footprint_steps`], [`SceneCube::footprint_resolution`] and
    /// [`HashGridConfig::levels_for_spacing`]).
    pub fn fit_to_views(&mut self, cube: SceneCube, cams: &[crate::camera::Camera]) {
        self.steps_per_diagonal = cube.footprint_steps(cams).min(self.budget_steps());
        // Contracted, the cube spans half the grid's side: twice the cells for its detail.
        let finest = cube.footprint_resolution(cams) * if self.contract { 2 } else { 1 };
        let finest = finest.min(crate::estimator::MAX_FINEST_RESOLUTION);
        self.grid.finest_resolution = finest.max(self.grid.base_resolution);
        self.grid.levels = self.grid.levels_for_spacing();
        self.cube = Some(cube);
        self.appearance_images = cams.len() as u32;
    }

    /// The most march steps along the cube's diagonal that leave a step's samples room for
    /// `RAYS_ACROSS` rays crossing the whole cube (and at least `MIN_FOOTPRINT_STEPS`): finer steps starve
    /// training of rays where the occupancy grid stays full (captures whose box holds a room).
    fn budget_steps(&self) -> u32 {
        // Never below the footprint rule's own floor, however few samples a step has.
        (self.samples_per_step / RAYS_ACROSS).next_multiple_of(64).max(crate::estimator::MIN_FOOTPRINT_STEPS)
    }

    /// [`Self::fit_to_views`] on `dataset`'s training views, in the cube of its box (else the
    /// one its cameras look at), contracting or not as `self.contract` says: what `train` does
    /// for a new run.
    pub fn fit_to(&mut self, dataset: &crate::dataset::Dataset) -> Result<()> {
        self.fit_to_contracting(dataset, self.contract)
    }

    /// [`Self::fit_to`], contracting or not as `contract` says: a contracted cube is the one of
    /// the dataset's foreground box where it has one, else of its scene box.
    /// Opaque training images (captures) get the distortion loss at
    /// `CAPTURE_DISTORTION_LOSS` where none is set; contracted space gets `min_alpha` at
    /// `CAPTURE_MIN_ALPHA` where none is set.
    pub fn fit_to_contracting(&mut self, dataset: &crate::dataset::Dataset, contract: bool) -> Result<()> {
        let (cams, images) = dataset.training_views();
        let inner = if contract { dataset.foreground_box.or(dataset.scene_box) } else { dataset.scene_box };
        let cube = SceneCube::for_data(inner, &cams)?;
        self.contract = contract;
        self.fit_to_views(cube, &cams);
        if contract && self.min_alpha == 0.0 {
            self.min_alpha = CAPTURE_MIN_ALPHA;
        }
        if self.distortion_loss == 0.0 && !images.iter().any(|i| crate::dataset::has_alpha(i)) {
            self.distortion_loss = CAPTURE_DISTORTION_LOSS;
        }
        Ok(())
    }

    /// The alpha below which samples are empty space while the occupancy grid's mean density
    /// (optical thickness over its `dt`) is `grid_mean`: `min_alpha`, capped by the mean as
    /// nerfacc caps it, so that early training, when every density is faint, skips nothing.
    pub fn skipped_alpha(&self, grid_mean: f32) -> f32 {
        // A NaN mean (a diverged field) skips nothing.
        if grid_mean > 0.0 {
            self.min_alpha.min(grid_mean)
        } else {
            0.0
        }
    }

    /// What training composites behind the rays: a random colour per ray and step needs
    /// images with alpha (`images_have_alpha`); against opaque images, whose targets keep
    /// their own background, a random one could only be matched by fog in front of it.
    pub fn training_background(&self, images_have_alpha: bool) -> Background {
        if self.random_background && images_have_alpha {
            Background::Random { seed: self.seed }
        } else {
            Background::Constant([self.background; 3])
        }
    }

    /// The volume renderer's configuration over `cube`.
    pub fn volume_config(&self, cube: &SceneCube) -> VolumeConfig {
        let loss = match self.loss {
            LossKind::L2 => Loss::L2,
            LossKind::Huber => Loss::Huber { delta: self.huber_delta },
        };
        VolumeConfig {
            activation: volume::Activation::Exp,
            loss,
            sigma_col: 0,
            geo_stride: self.geo_width(),
            sub_rays: self.rays_per_pixel(),
            distortion: (self.distortion_loss as f64 / cube.diagonal()) as f32,
            loss_pixels: None,
        }
    }

    /// Random points a step's sparsity prior evaluates (0 without the prior).
    pub fn sparsity_points(&self) -> u32 {
        if self.sparsity_loss > 0.0 {
            self.samples_per_step / 8
        } else {
            0
        }
    }

    /// Rays a pixel has: `supersample`².
    pub fn rays_per_pixel(&self) -> u32 {
        self.supersample * self.supersample
    }

    /// Refuses values no run could use, naming the flag.
    pub fn validate(&self) -> Result<()> {
        self.grid.validate()?;
        if !(1..=MAX_SUPERSAMPLE).contains(&self.supersample) {
            return Err(Error::setting(
                "supersample",
                format!("{} must be between 1 and {MAX_SUPERSAMPLE} (rays per pixel side)", self.supersample),
            ));
        }
        for (setting, w) in [("density_hidden", self.density_hidden), ("colour_hidden", self.colour_hidden)] {
            let widest = crate::kernels::fused_mlp::spec::MAX_WIDTH;
            if !(8..=widest).contains(&w) || w % 8 != 0 {
                return Err(Error::setting(
                    setting,
                    format!("{w} must be a multiple of 8 between 8 and {widest}"),
                ));
            }
        }
        let res = crate::estimator::OCCUPANCY_RES;
        if !self.occupancy_res.is_power_of_two() || !res.contains(&self.occupancy_res) {
            return Err(Error::setting(
                "occupancy_res",
                format!(
                    "{} must be a power of two between {} and {}",
                    self.occupancy_res,
                    res.start(),
                    res.end()
                ),
            ));
        }
        for (setting, v, range) in [
            ("steps_per_diagonal", self.steps_per_diagonal, STEPS_PER_DIAGONAL_RANGE),
            ("samples_per_step", self.samples_per_step, SAMPLES_PER_STEP_RANGE),
        ] {
            if !range.contains(&v) {
                let (lo, hi) = (range.start(), range.end());
                return Err(Error::setting(setting, format!("{v} must be between {lo} and {hi}")));
            }
        }
        if !(1..=MAX_SAMPLES_PER_RAY).contains(&self.max_samples_per_ray) {
            return Err(Error::setting(
                "max_samples_per_ray",
                format!("{} must be between 1 and {MAX_SAMPLES_PER_RAY}", self.max_samples_per_ray),
            ));
        }
        let (lr, lr_decay, lr_decay_steps) = (self.lr, self.lr_decay, self.lr_decay_steps);
        let (beta1, beta2, eps) = (self.beta1, self.beta2, self.eps);
        AdamSettings { lr, lr_decay, lr_decay_steps, beta1, beta2, eps }.validate()?;
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return Err(Error::setting(
                "weight_decay",
                format!("{} must be non-negative", self.weight_decay),
            ));
        }
        if !(self.distortion_loss.is_finite() && self.distortion_loss >= 0.0) {
            return Err(Error::setting(
                "distortion_loss",
                format!("{} must be non-negative", self.distortion_loss),
            ));
        }
        if !(0.0..=0.1).contains(&self.camera_lr) {
            return Err(Error::setting("camera_lr", format!("{} must lie in [0, 0.1]", self.camera_lr)));
        }
        if !(0.0..1.0).contains(&self.min_alpha) {
            return Err(Error::setting("min_alpha", format!("{} must lie in [0, 1)", self.min_alpha)));
        }
        let max_width = crate::kernels::appearance::MAX_WIDTH;
        if self.appearance > max_width {
            return Err(Error::setting(
                "appearance",
                format!("{} floats: at most {max_width}", self.appearance),
            ));
        }
        if !(self.sparsity_loss.is_finite() && self.sparsity_loss >= 0.0) {
            return Err(Error::setting(
                "sparsity_loss",
                format!("{} must be non-negative", self.sparsity_loss),
            ));
        }
        if !(self.huber_delta.is_finite() && self.huber_delta > 0.0) {
            return Err(Error::setting("huber_delta", format!("{} must be positive", self.huber_delta)));
        }
        crate::kernels::volume::check_background(self.background)?;
        if let Some(c) = &self.cube {
            // Positions are f32 in world units: a side of 1e-9 to 1e15, and a corner within 1e4
            // sides of the origin, where f32 still resolves about a thousandth of a side.
            let (lo, size) = (c.lo.map(f64::from), c.size as f64);
            let sane = size.is_finite()
                && (1e-9..=1e15).contains(&size)
                && lo.iter().all(|v| v.is_finite() && v.abs() <= 1e4 * size);
            if !sane {
                return Err(Error::config(format!(
                    "the scene cube (corner {:?}, side {}) must have a side of 1e-9 to 1e15 and lie within 1e4 sides of the origin",
                    c.lo, c.size
                )));
            }
        }
        Ok(())
    }

    /// The cube training and rendering use (set when a run starts).
    pub fn cube(&self) -> Result<SceneCube> {
        self.cube.ok_or_else(|| Error::config("the ngp model needs its scene cube set before training"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cube whose positions f32 cannot resolve is refused; an ordinary one, near or far
    /// from the origin, passes.
    #[test]
    fn scene_cubes_are_held_to_f32s_precision() {
        let with = |lo: f32, size: f32| NgpConfig {
            cube: Some(SceneCube { lo: [lo; 3], size }),
            ..Default::default()
        };
        for (lo, size) in [(-1.0, 2.0), (5e4, 10.0), (-3e-6, 1e-6)] {
            with(lo, size).validate().unwrap();
        }
        for (lo, size) in [(0.0, 1e-30), (0.0, 1e30), (1e30, 1.0), (0.0, 0.0), (f32::NAN, 1.0)] {
            let e = with(lo, size).validate().unwrap_err().to_string();
            assert!(e.contains("must have a side of 1e-9 to 1e15"), "{lo} {size}: {e}");
        }
    }
}
