//! A whole ngp training step on the CPU, chaining the references: what `NgpLearner::step`
//! must compute. Marching runs on f32 rays and occupancy bits (the caller passes the ones the
//! GPU used, so the packed sample set is exactly the GPU's, and with camera refinement already
//! corrected); everything after it is f64, the corrections' gradient included.
//! `samples` places the step's samples and `occupancy` updates the grid, as the learner's
//! sampler does on the GPU.

mod occupancy;
mod samples;

use crate::error::Result;
use crate::kernels::volume::{self as volume_gpu, Activation, Background, Loss};
use crate::models::ngp::field::FieldLayout;
use crate::models::ngp::{LossKind, NgpConfig, GEO_FEATURES};

use crate::cpu::adam::State;
use crate::cpu::poses::{self, PoseRay, PoseSpace};
use crate::cpu::{adam, appearance, fused_mlp, hash_grid, sparsity, spherical_harmonics, volume};
pub use occupancy::{density_pre, occupancy_update};
pub use samples::train_rays;
use samples::StepSamples;

/// How near its ReLU's kink a hidden unit lies, relative to the magnitude of its terms, for
/// `NgpStep::kinks` to list it: the GPU's f32 rounding reaches a few 1e-7 of that magnitude.
pub const KINK_MARGIN: f64 = 1e-6;

/// A hidden unit of one sample in one of the field's MLPs: an index into that MLP's
/// activations (sample × acts width + column).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kink {
    Density(usize),
    Colour(usize),
}

/// What a step computed.
#[derive(Clone, Debug)]
pub struct NgpStep {
    /// The loss (already divided by pixels and channels).
    pub loss: f64,
    /// What `grad` is the gradient of: the loss and the regularisers the step trains with
    /// (distortion, the sparsity prior), which `loss` leaves out as the GPU's does.
    pub objective: f64,
    /// dL/dparams over the whole store (no weight decay).
    pub grad: Vec<f64>,
    pub ranges: Vec<[u32; 2]>,
    pub n_samples: u32,
    /// The units within `KINK_MARGIN` of their kink: the GPU may take any of them on the other
    /// side, as the reference does for those passed to it as `flipped`.
    pub kinks: Vec<Kink>,
}

/// Runs step `state.step` on `rays` (the layout of `train_rays`) with occupancy `bits` into
/// `capacity` packed samples, and advances `state` (Adam over `FieldLayout::adam_groups`).
/// The backward takes the ReLUs of the units in `flipped` on their other side; `background`
/// is `config.training_background` of the training images.
#[allow(clippy::too_many_arguments)]
pub fn train_step(
    config: &NgpConfig,
    field: &FieldLayout,
    rays: &[[f32; 4]],
    targets: &[[f64; 4]],
    background: Background,
    bits: &[u32],
    capacity: u32,
    flipped: &[Kink],
    state: &mut State,
) -> Result<NgpStep> {
    let t = state.step;
    let cube = config.cube()?;
    let StepSamples { packed, ranges, n_samples, first_prior, prior } =
        samples::step_samples(config, rays, bits, capacity, t)?;
    let n = packed.len();
    let points: Vec<[f64; 3]> = packed.iter().map(|s| [0, 1, 2].map(|a| s[0][a] as f64)).collect();

    // Field forward.
    let p = &state.params;
    let (grid_r, dens_r, col_r) = (
        field.range("hash_grid").span(),
        field.range("density_mlp").span(),
        field.range("colour_mlp").span(),
    );
    let enc = hash_grid::forward(&field.grid, &p[grid_r.clone()], &points);
    let dens = fused_mlp::forward_with_pre_activations(&field.density, &p[dens_r.clone()], &enc);
    // Rows of the colour MLP: features, the appearance embedding (each ray's image's, the
    // mean for the prior's points), harmonics.
    let (gf, gw, a) = (GEO_FEATURES as usize, field.geo_width() as usize, field.appearance as usize);
    let images: Vec<u32> = rays.chunks(2).map(|r| r[1][3] as u32).collect();
    let app_r = field.params.range("appearance").map(|r| r.span());
    let embeddings = match &app_r {
        Some(r) => appearance::rows(&p[r.clone()], a, &images, &ranges, n),
        None => Vec::new(),
    };
    let mut geo = vec![0.0; n * gw];
    for i in 0..n {
        geo[i * gw..][..gf].copy_from_slice(&dens.y[i * gf..][..gf]);
        geo[i * gw + gf..][..a].copy_from_slice(&embeddings[i * a..][..a]);
        let sh = spherical_harmonics::encode([0, 1, 2].map(|a| packed[i][1][a] as f64));
        geo[i * gw + gf + a..][..16].copy_from_slice(&sh);
    }
    let col = fused_mlp::forward_with_pre_activations(&field.colour, &p[col_r.clone()], &geo);
    let kinks: Vec<Kink> = (dens.near_kinks(KINK_MARGIN).into_iter().map(Kink::Density))
        .chain(col.near_kinks(KINK_MARGIN).into_iter().map(Kink::Colour))
        .collect();
    let (mut d_acts, d_y, mut c_acts, rgb) = (dens.acts, dens.y, col.acts, col.y);
    for k in flipped {
        match *k {
            Kink::Density(j) => fused_mlp::flip_relu(&mut d_acts, j),
            Kink::Colour(j) => fused_mlp::flip_relu(&mut c_acts, j),
        }
    }

    // Volume rendering, loss and its backward.
    let samples = volume::Samples {
        t: packed.iter().map(|s| s[0][3] as f64).collect(),
        dt: packed.iter().map(|s| s[1][3] as f64).collect(),
        sigma_hat: (0..n).map(|i| d_y[i * gf]).collect(),
        rgb: rgb.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
    };
    let set = volume::TrainSettings {
        activation: Activation::Exp,
        loss: match config.loss {
            LossKind::L2 => Loss::L2,
            LossKind::Huber => Loss::Huber { delta: config.huber_delta },
        },
        min_transmittance: volume_gpu::TRAIN_MIN_TRANSMITTANCE as f64,
        background,
        step: t,
        sub_rays: config.rays_per_pixel(),
        distortion: config.distortion_loss as f64 / cube.diagonal(),
        loss_pixels: None,
    };
    let vol = volume::train(&samples, &set, &ranges, targets);

    // Field backward: colour, then density from both gradient sources.
    let d_rgb: Vec<f64> = vol.d_rgb.iter().flatten().copied().collect();
    let (c_dz, c_dx) = fused_mlp::backward(&field.colour, &p[col_r.clone()], &c_acts, &rgb, &d_rgb);
    let prior_sh: Vec<f64> = (first_prior..n).map(|i| d_y[i * gf]).collect();
    let d_prior = sparsity::grad(&prior, &prior_sh);
    let n_pixels = ranges.len() / set.sub_rays as usize;
    let objective = sparsity::loss(&prior, &prior_sh)
        + (0..n_pixels).map(|p| volume::pixel_loss_of(&samples, &set, &ranges, targets, p)).sum::<f64>();
    let mut d_geo = vec![0.0; n * gf];
    for i in 0..n {
        d_geo[i * gf..][..gf].copy_from_slice(&c_dx[i * gw..][..gf]);
        d_geo[i * gf] += if i < first_prior { vol.d_sigma[i] } else { d_prior[i - first_prior] };
    }
    let (d_dz, d_enc) = fused_mlp::backward(&field.density, &p[dens_r.clone()], &d_acts, &d_y, &d_geo);
    let mut grad = vec![0.0; p.len()];
    if let Some(r) = app_r {
        let d_rows: Vec<f64> = (0..n).flat_map(|i| c_dx[i * gw + gf..][..a].to_vec()).collect();
        let n_images = field.appearance_images as usize;
        grad[r].copy_from_slice(&appearance::grad(a, n_images, &images, &ranges, &d_rows));
    }
    if let Some(r) = field.params.range("poses").map(|r| r.span()) {
        // Camera refinement: dL/du of the rays' samples (the rays as corrected: the GPU's) to
        // their images' corrections.
        let d_points = hash_grid::positions(&field.grid, &p[grid_r.clone()], &points, &d_enc);
        let space =
            PoseSpace { lo: cube.lo.map(f64::from), size: cube.size as f64, contract: config.contract };
        let v3 = |v: [f32; 4]| [0, 1, 2].map(|a| v[a] as f64);
        let pose_rays: Vec<PoseRay> =
            rays.chunks(2).map(|c| PoseRay { o: v3(c[0]), d: v3(c[1]), image: c[1][3] as u32 }).collect();
        let ts: Vec<f64> = packed.iter().map(|s| s[0][3] as f64).collect();
        grad[r.clone()].copy_from_slice(&poses::backward(&space, &p[r], &pose_rays, &ranges, &ts, &d_points));
    }
    grad[grid_r].copy_from_slice(&hash_grid::backward(&field.grid, &points, &d_enc));
    grad[dens_r].copy_from_slice(&fused_mlp::weight_grad(&field.density, &enc, &d_acts, &d_dz));
    grad[col_r].copy_from_slice(&fused_mlp::weight_grad(&field.colour, &geo, &c_acts, &c_dz));

    let groups = field.adam_groups(config, config.lr_at(t));
    let mut g = grad.clone();
    adam::step(
        &mut state.params,
        &mut g,
        &mut state.m,
        &mut state.v,
        t + 1,
        (config.beta1, config.beta2),
        &groups,
    );
    state.step += 1;
    Ok(NgpStep { loss: vol.loss, objective, grad, ranges, n_samples, kinks })
}
