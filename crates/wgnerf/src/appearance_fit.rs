//! NeRF-W's held-out protocol for per-image appearance embeddings (Martin-Brualla et al. 2021,
//! §5): a held-out view has no embedding of its own, so it is rendered with the training
//! images' mean, or with one fitted to the left half of its image while the field stays
//! fixed, and then only the right half is scored.

use std::sync::Arc;

use crate::camera::Camera;
use crate::dataset::{Image, View};
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::metrics;
use crate::models::learner::Learner;
use crate::models::ngp::field::FieldLayout;
use crate::models::ngp::learner::NgpLearner;
use crate::models::{Checkpoint, ModelConfig};
use crate::picture::RenderedView;
use crate::state::TrainState;

/// `checkpoint`'s model with one appearance embedding, fitted in `steps` training steps to the
/// left half of `view`'s image (the columns `x < width / 2`) from the training images' mean,
/// every other parameter and the occupancy grid as they are. Render it with
/// [`Model::from_checkpoint`](crate::Model::from_checkpoint) and score it with
/// [`right_half_psnr`]. `progress` hears of each step done, out of `steps`.
pub fn fit_appearance(
    ctx: Arc<GpuContext>,
    checkpoint: &Checkpoint,
    view: &View,
    steps: u32,
    progress: &mut dyn FnMut(u32, u32),
) -> Result<Checkpoint> {
    let ModelConfig::Ngp(config) = &checkpoint.model else {
        return Err(Error::config("fitting an appearance embedding needs an ngp model, not the seed's"));
    };
    if config.appearance == 0 {
        return Err(Error::config(
            "the model has no appearance embeddings to fit (train it with --appearance FLOATS)",
        ));
    }
    let image = view.image.as_ref().ok_or_else(|| {
        Error::config(format!("view {}: no image to fit an appearance embedding to", view.name))
    })?;
    let cam = &view.camera;
    if (image.width, image.height) != (cam.width, cam.height) || cam.width < 2 {
        return Err(Error::config(format!(
            "view {}: its {}×{} image cannot be halved for its {}×{} camera",
            view.name, image.width, image.height, cam.width, cam.height
        )));
    }
    let layout = FieldLayout::new(config)?;
    if checkpoint.state.params.len() != layout.params.len() as usize {
        return Err(Error::config(format!(
            "the checkpoint holds {} parameters, its model {}",
            checkpoint.state.params.len(),
            layout.params.len()
        )));
    }
    let embeddings = layout.range("appearance").span();
    let width = config.appearance as usize;
    let mut params = checkpoint.state.params[..embeddings.start].to_vec();
    params.extend(mean_row(&checkpoint.state.params[embeddings.clone()], width));
    // The training images' pose corrections have no part in a held-out view's (its camera is
    // as given): they are dropped, with the refinement.
    let end = layout.params.range("poses").map_or(layout.params.len(), |p| p.offset);
    params.extend_from_slice(&checkpoint.state.params[embeddings.end..end as usize]);

    let mut one = config.clone();
    one.appearance_images = 1;
    one.camera_lr = 0.0;
    let (half_cam, half) = left_half(cam, image);
    let scope = ctx.clone();
    let fitted = scope.scoped(|| {
        let mut learner = NgpLearner::new(
            ctx,
            one.clone(),
            &[half_cam],
            &[&half],
            &TrainState::at_start(params),
            checkpoint.occupancy.as_ref(),
        )?;
        learner.freeze_field();
        for i in 0..steps {
            learner.step()?;
            progress(i + 1, steps);
        }
        learner.checkpoint()
    })?;
    let state = fitted.state;
    if state.params.iter().any(|p| !p.is_finite()) {
        return Err(Error::config(format!(
            "view {}: fitting its appearance embedding gave non-finite values",
            view.name
        )));
    }
    let n = state.params.len();
    Ok(Checkpoint {
        model: ModelConfig::Ngp(one),
        state: TrainState {
            step: checkpoint.state.step,
            params: state.params,
            m: vec![0.0; n],
            v: vec![0.0; n],
        },
        occupancy: checkpoint.occupancy.clone(),
        seconds: checkpoint.seconds,
    })
}

/// PSNR of the right half of `rendered` (the columns `x >= width / 2`, those
/// [`fit_appearance`] did not see) against `truth` on the render's background.
pub fn right_half_psnr(rendered: &RenderedView, truth: &Image) -> Result<f64> {
    if (rendered.width, rendered.height) != (truth.width, truth.height) {
        return Err(Error::config(format!(
            "a {}×{} render scored against a {}×{} image",
            rendered.width, rendered.height, truth.width, truth.height
        )));
    }
    let (w, x0) = (rendered.width as usize, rendered.width as usize / 2);
    let (pred, target): (Vec<[f32; 3]>, Vec<[f64; 3]>) = (rendered.rgb.iter().copied())
        .zip(truth.on_background(rendered.background))
        .enumerate()
        .filter(|(i, _)| i % w >= x0)
        .map(|(_, pair)| pair)
        .unzip();
    Ok(metrics::psnr(metrics::mse(&pred, &target)))
}

/// The mean of `table`'s rows of `width` floats.
fn mean_row(table: &[f32], width: usize) -> Vec<f32> {
    let rows = (table.len() / width).max(1);
    let mut sum = vec![0.0f64; width];
    for row in table.chunks_exact(width) {
        for (s, v) in sum.iter_mut().zip(row) {
            *s += *v as f64;
        }
    }
    sum.into_iter().map(|s| (s / rows as f64) as f32).collect()
}

/// The camera of the left `width / 2` columns (the principal point stays, so each pixel keeps
/// its ray) and their RGBA bytes.
fn left_half(cam: &Camera, image: &Image) -> (Camera, Vec<u8>) {
    let half = cam.width / 2;
    let row = image.width as usize * 4;
    let bytes = image.rgba.chunks_exact(row).flat_map(|r| &r[..half as usize * 4]).copied().collect();
    (Camera { width: half, ..cam.clone() }, bytes)
}
