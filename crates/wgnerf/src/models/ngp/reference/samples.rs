//! The samples of an ngp step on the CPU: the step's rays, their march through the occupancy
//! bits into packed samples, and the sparsity prior's points behind them.

use crate::camera::Camera;
use crate::error::Result;
use crate::estimator::{march_params, MarchSettings};
use crate::kernels::camera_rays::SampleFrom;
use crate::kernels::sparsity::SparsityGpu;
use crate::models::ngp::NgpConfig;
use crate::rng;

use crate::cpu::{camera_rays, march, sparsity, volume};

/// The image a step draws from (`None`: all of them).
fn step_image(config: &NgpConfig, step: u32, n_images: u32) -> Option<u32> {
    match config.sample_from {
        SampleFrom::Single => Some(rng::step_image(config.seed, step, n_images)),
        SampleFrom::All => None,
    }
}

/// The `n_rays` training rays of step `step` in the GPU's layout (two vec4 per ray, rounded
/// to f32, the image index in the second's w; `config.rays_per_pixel()` a pixel) and their
/// pixels' RGBA targets.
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
        out.push([d[0] as f32, d[1] as f32, d[2] as f32, rays.images[r] as f32]);
    }
    (out, targets)
}

/// A step's packed samples: the rays' (ranges into them, the count that fit) and the
/// prior's points after them.
pub struct StepSamples {
    /// (u, t), (unit direction, dt) per sample.
    pub packed: Vec<[[f32; 4]; 2]>,
    pub ranges: Vec<[u32; 2]>,
    pub n_samples: u32,
    /// The first of the prior's points in `packed`.
    pub first_prior: usize,
    /// The prior's uniforms.
    pub prior: SparsityGpu,
}

/// The samples of step `t`'s `rays` (the layout of `train_rays`) marched through `bits` into
/// `capacity`, then the sparsity prior's points.
pub fn step_samples(
    config: &NgpConfig,
    rays: &[[f32; 4]],
    bits: &[u32],
    capacity: u32,
    t: u32,
) -> Result<StepSamples> {
    let cube = config.cube()?;
    let settings = MarchSettings {
        training: true,
        seed: config.seed,
        step: t,
        capacity,
        max_samples_per_ray: config.max_samples_per_ray,
    };
    let prm = march_params(
        &cube,
        config.occupancy_res,
        cube.dt(config.steps_per_diagonal),
        config.contract,
        &settings,
    );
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
    Ok(StepSamples { packed, ranges, n_samples, first_prior, prior })
}
