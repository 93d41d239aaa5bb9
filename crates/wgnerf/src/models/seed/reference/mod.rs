//! A whole seed training step on the CPU, in the seed network's own terms (its parameter
//! order, its MLP, vanilla NeRF's compositing): what `SeedTrainer::step` must compute through the
//! shared parts, without chunking.

use crate::camera::Camera;
use crate::error::Result;
use crate::models::seed::config::{SampleFrom, TrainConfig};
use crate::rng;

pub use crate::cpu::adam::State;
use crate::cpu::{adam, composite, loss, rays};

pub mod encode;
pub mod mlp;

/// What a reference step computed.
#[derive(Clone, Debug)]
pub struct StepResult {
    /// The mean squared error of the batch.
    pub loss: f64,
    /// dL/dparams.
    pub grad: Vec<f64>,
    /// Parameters of ReLU units that some sample meets at the kink, within f32 rounding
    /// ([`mlp::near_kinks`]): their gradient may differ on a GPU by that sample's term.
    pub near_kinks: Vec<bool>,
}

/// Relative distance from a ReLU's kink, in units of its terms' magnitude, below which f32
/// sums may take the other side: above the rounding of a sum of a few hundred f32 terms (the
/// one seen to flip, in 1 run of about 100, was at 4e-8), and few units come this close.
const KINK_REL: f64 = 1e-6;

/// Runs step `state.step` and advances `state`.
pub fn train_step(
    config: &TrainConfig,
    cameras: &[Camera],
    images: &[&[u8]],
    state: &mut State,
) -> Result<StepResult> {
    let net = config.net.layout()?;
    let t = state.step;
    let image = match config.sample_from {
        SampleFrom::Single => Some(rng::step_image(config.seed, t, cameras.len() as u32)),
        SampleFrom::All => None,
    };
    let smp = rays::Sampling {
        near: config.near as f64,
        far: config.far as f64,
        n_samples: config.samples,
        seed: config.seed,
        step: t,
    };
    let bg = config.background as f64;
    let (rays, targets) = rays::train_rays(
        cameras,
        images,
        &smp,
        image,
        rng::step_key(config.seed, t),
        0,
        config.batch_rays,
        bg,
    );
    let enc = encode::encode(&rays, &net);
    let (acts, field) = mlp::forward(&net, &state.params, &enc);
    let (colors, _) = composite::forward(&rays, &field, bg);
    let (sum, d_color) = loss::mse(&colors, &targets, config.batch_rays as usize);
    let d_field = composite::backward(&rays, &field, &colors, &d_color, bg);
    let dz = mlp::backward(&net, &state.params, &acts, &field, &d_field);
    let grad = mlp::weight_grad(&net, &acts, &enc, &dz);
    let near_kinks = mlp::near_kinks(&net, &state.params, &acts, &enc, KINK_REL);
    let all = crate::kernels::adam::AdamGroup {
        start: 0,
        end: net.n_params,
        lr: config.lr_at(t),
        eps: config.eps,
        weight_decay: 0.0,
        skip_zero_grad: false,
        zero_grad: false,
    };
    let mut g = grad.clone();
    let betas = (config.beta1, config.beta2);
    adam::step(&mut state.params, &mut g, &mut state.m, &mut state.v, t + 1, betas, &[all]);
    state.step += 1;
    Ok(StepResult { loss: sum / (3.0 * config.batch_rays as f64), grad, near_kinks })
}
