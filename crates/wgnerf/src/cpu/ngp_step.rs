//! A whole ngp training step on the CPU, chaining the references: what `NgpLearner::step`
//! must compute. Marching runs on f32 rays and occupancy bits (the caller passes the ones the
//! GPU used, so the packed sample set is exactly the GPU's); everything after it is f64.

use crate::camera::Camera;
use crate::error::Result;
use crate::estimator::{march_params, MarchSettings};
use crate::kernels::occupancy::{Activation as OccActivation, OccupancyGpu};
use crate::kernels::sparsity::SparsityGpu;
use crate::kernels::volume::{self as volume_gpu, Activation, Background, Loss};
use crate::models::ngp::field::FieldLayout;
use crate::models::ngp::{LossKind, NgpConfig, GEO_FEATURES, GEO_WIDTH};
use crate::models::seed::config::SampleFrom;
use crate::rng;

use super::step::State;
use super::{
    adam, camera_rays, fused_mlp, hash_grid, march, occupancy, sparsity, spherical_harmonics, volume,
};

/// The image a step draws from (`None`: all of them).
fn step_image(config: &NgpConfig, step: u32, n_images: u32) -> Option<u32> {
    match config.sample_from {
        SampleFrom::Single => Some(rng::step_image(config.seed, step, n_images)),
        SampleFrom::All => None,
    }
}

/// The `n_rays` training rays of step `step` in the GPU's layout (two vec4 per ray, rounded
/// to f32; `config.rays_per_pixel()` a pixel) and their pixels' RGBA targets.
pub fn train_rays(
    config: &NgpConfig,
    cameras: &[Camera],
    images: &[&[u8]],
    step: u32,
    n_rays: u32,
) -> (Vec<[f32; 4]>, Vec<[f64; 4]>) {
    let image = step_image(config, step, cameras.len() as u32);
    let key = rng::step_key(config.seed, step);
    let (rays, targets) = camera_rays::train(
        cameras,
        images,
        image,
        key,
        (0, n_rays / config.rays_per_pixel()),
        config.supersample,
    );
    let mut out = Vec::with_capacity(2 * rays.len());
    for r in 0..rays.len() {
        let (o, d) = (rays.origins[r], rays.dirs[r]);
        out.push([o[0] as f32, o[1] as f32, o[2] as f32, rays.norms[r] as f32]);
        out.push([d[0] as f32, d[1] as f32, d[2] as f32, 0.0]);
    }
    (out, targets)
}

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
    /// dL/dparams over the whole store (no weight decay).
    pub grad: Vec<f64>,
    pub ranges: Vec<[u32; 2]>,
    pub n_samples: u32,
    /// The units within `KINK_MARGIN` of their kink: the GPU may take any of them on the other
    /// side, as the reference does for those passed to it as `flipped`.
    pub kinks: Vec<Kink>,
}

/// The density pre-activation σ̂ (column 0 of the density MLP) at unit positions `points`.
pub fn density_pre(field: &FieldLayout, params: &[f64], points: &[[f64; 3]]) -> Vec<f64> {
    let enc = hash_grid::forward(&field.grid, &params[field.range("hash_grid").span()], points);
    let (_, y) = fused_mlp::forward(&field.density, &params[field.range("density_mlp").span()], &enc);
    y.chunks(GEO_FEATURES as usize).map(|r| r[0]).collect()
}

/// The occupancy update of step `prm.step`: the new density of every cell and its mean,
/// from the old density and bits (the update's points are drawn from the old bits).
pub fn occupancy_update(
    field: &FieldLayout,
    params: &[f64],
    prm: &OccupancyGpu,
    density: &[f32],
    bits: &[u32],
    mask: &[u32],
    dt: f32,
) -> (Vec<f64>, f64) {
    let pts = occupancy::points(prm, bits);
    let unit: Vec<[f64; 3]> = pts.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
    let cells: Vec<u32> = pts.iter().map(|p| p[3].to_bits()).collect();
    let pre: Vec<f32> = density_pre(field, params, &unit).iter().map(|&s| s as f32).collect();
    occupancy::update(density, &cells, &pre, mask, dt, OccActivation::Exp)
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
    let settings = MarchSettings {
        training: true,
        seed: config.seed,
        step: t,
        capacity,
        max_samples_per_ray: config.max_samples_per_ray,
    };
    let prm = march_params(&cube, config.occupancy_res, cube.dt(config.steps_per_diagonal), &settings);
    let n_rays = (rays.len() / 2) as u32;
    let per_ray: Vec<_> = (0..n_rays).map(|r| march::march_ray(&prm, rays, bits, r)).collect();
    let counts: Vec<u32> = per_ray.iter().map(|s| s.len() as u32).collect();
    let (ranges, n_samples) = march::pack(&counts, capacity);
    let mut packed = Vec::new();
    for (range, s) in ranges.iter().zip(&per_ray) {
        if range[0] != volume::DROPPED {
            packed.extend_from_slice(s);
        }
    }
    // The sparsity prior's points behind the rays' samples (the caller leaves them room).
    let n_prior = config.sparsity_points();
    let res = config.occupancy_res;
    let prior = SparsityGpu {
        n_points: n_prior,
        capacity: u32::MAX,
        res,
        n_cells: res.pow(3),
        seed: config.seed,
        step: t,
        dt: cube.dt(config.steps_per_diagonal),
        scale: if n_prior > 0 { config.sparsity_loss / n_prior as f32 } else { 0.0 },
        ..Default::default()
    };
    let first_prior = packed.len();
    for u in sparsity::points(&prior, bits, prior.n_points) {
        packed.push(sparsity::sample(&prior, u));
    }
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
    let (gf, gw) = (GEO_FEATURES as usize, GEO_WIDTH as usize);
    let mut geo = vec![0.0; n * gw];
    for i in 0..n {
        geo[i * gw..][..gf].copy_from_slice(&dens.y[i * gf..][..gf]);
        let sh = spherical_harmonics::encode([0, 1, 2].map(|a| packed[i][1][a] as f64));
        geo[i * gw + gf..][..gw - gf].copy_from_slice(&sh);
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
    let mut d_geo = vec![0.0; n * gf];
    for i in 0..n {
        d_geo[i * gf..][..gf].copy_from_slice(&c_dx[i * gw..][..gf]);
        d_geo[i * gf] += if i < first_prior { vol.d_sigma[i] } else { d_prior[i - first_prior] };
    }
    let (d_dz, d_enc) = fused_mlp::backward(&field.density, &p[dens_r.clone()], &d_acts, &d_y, &d_geo);
    let mut grad = vec![0.0; p.len()];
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
    Ok(NgpStep { loss: vol.loss, grad, ranges, n_samples, kinks })
}
