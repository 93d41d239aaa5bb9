//! What every model's learner shares: the [`Learner`] trait the training loop drives, and
//! [`StepQueue`], the submission core both learners rest on (one step queued ahead of the
//! GPU, the wait for it, the state readback, the step count).

use std::sync::Arc;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::models::{Checkpoint, ModelConfig};
use crate::state::TrainState;

pub use crate::state::SamplesPerRay;

/// What the loop trains: a model's GPU trainer, whose field the trainer renders straight from
/// its buffers. `Send`, so that an app may train on a worker thread.
pub trait Learner: Send {
    /// Queues one training step.
    fn step(&mut self) -> Result<()>;
    /// Steps completed.
    fn step_count(&self) -> u32;
    /// The mean loss of the last step (waits for the GPU).
    fn last_loss(&mut self) -> Result<f64>;
    /// The learning rate of the update made at `step` (for logs).
    fn lr_at(&self, step: u32) -> f64;
    /// Rays a step trains on (the latest steps', where the model adapts it).
    fn rays_per_step(&self) -> f64;
    /// Samples a ray marched and kept at the last measurement, where the model measures
    /// them (the ngp model, from the batch records it reads to adapt its ray count).
    fn samples_per_ray(&self) -> Option<SamplesPerRay> {
        None
    }
    /// The alpha below which its training takes samples for empty space, for renders of the
    /// field to match (0: none).
    fn min_alpha(&self) -> f32 {
        0.0
    }
    /// The model and its whole configuration.
    fn model(&self) -> ModelConfig;
    /// The buffers a render of the current field reads: the parameters and, for a model with
    /// one, the occupancy grid's bits (waits for the queued steps).
    fn field(&mut self) -> Result<(&wgpu::Buffer, Option<&wgpu::Buffer>)>;
    /// The configuration and state, for a checkpoint.
    fn checkpoint(&mut self) -> Result<Checkpoint>;
    /// Waits for the queued steps.
    fn finish(&mut self) -> Result<()>;
    /// The device it trains on.
    fn context(&self) -> &Arc<GpuContext>;
}

/// The step count and the one submission that may still run on the GPU.
pub struct StepQueue {
    step: u32,
    in_flight: Option<wgpu::SubmissionIndex>,
}

impl StepQueue {
    /// A queue at step `step` with nothing submitted.
    pub fn new(step: u32) -> Self {
        StepQueue { step, in_flight: None }
    }

    /// Steps submitted.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// Submits a step's commands once the previous step has finished, so the queue never
    /// holds more than the step being recorded ahead of the GPU.
    pub fn submit(&mut self, ctx: &GpuContext, encoder: wgpu::CommandEncoder) -> Result<()> {
        if let Some(prev) = self.in_flight.take() {
            ctx.device
                .poll(wgpu::PollType::Wait { submission_index: Some(prev), timeout: None })
                .map_err(|e| Error::Gpu(format!("waiting for step {}: {e}", self.step)))?;
        }
        self.in_flight = Some(ctx.queue.submit([encoder.finish()]));
        self.step += 1;
        ctx.check()
    }

    /// Submits a step's commands and waits for them (timed steps).
    pub fn submit_and_wait(&mut self, ctx: &GpuContext, encoder: wgpu::CommandEncoder) -> Result<()> {
        self.finish(ctx)?;
        ctx.queue.submit([encoder.finish()]);
        self.step += 1;
        ctx.wait()
    }

    /// Waits for every queued step.
    pub fn finish(&mut self, ctx: &GpuContext) -> Result<()> {
        self.in_flight = None;
        ctx.wait()
    }

    /// The step with the first `n` values of the parameter and moment buffers (they hold
    /// Adam's padding past them), each put in checkpoint order by `order`.
    pub fn read_state(
        &mut self,
        ctx: &GpuContext,
        [params, m, v]: [&wgpu::Buffer; 3],
        n: usize,
        order: impl Fn(Vec<f32>) -> Vec<f32>,
    ) -> Result<TrainState> {
        self.finish(ctx)?;
        let read = |b: &wgpu::Buffer| -> Result<Vec<f32>> { Ok(order(ctx.read(b, 0, n)?)) };
        Ok(TrainState { step: self.step, params: read(params)?, m: read(m)?, v: read(v)? })
    }
}

/// Checks training views against each other and the adapter's limits.
pub fn check_views(cameras: &[Camera], images: &[&[u8]], ctx: &GpuContext) -> Result<()> {
    let first = cameras.first().ok_or_else(|| Error::config("no training views"))?;
    if images.len() != cameras.len() {
        return Err(Error::config(format!("{} training cameras but {} images", cameras.len(), images.len())));
    }
    for (c, img) in cameras.iter().zip(images) {
        if c.width != first.width || c.height != first.height {
            return Err(Error::config("training views must share one image size"));
        }
        if img.len() as u64 != c.pixel_count() * 4 {
            return Err(Error::config(format!(
                "a training image holds {} bytes, its camera needs {}x{}x4",
                img.len(),
                c.width,
                c.height
            )));
        }
    }
    check_texture_limits(cameras.len(), first.width, first.height, &ctx.limits, &ctx.adapter.name)
}

/// The training images live in one texture array: its layers and size bound the views.
fn check_texture_limits(
    views: usize,
    width: u32,
    height: u32,
    l: &wgpu::Limits,
    adapter: &str,
) -> Result<()> {
    let side = l.max_texture_dimension_2d;
    if views as u64 > l.max_texture_array_layers as u64 {
        return Err(Error::Unsupported {
            adapter: adapter.into(),
            reason: format!(
                "{views} training images exceed its {} texture-array layers: train on at most {} \
                 views (drop images from the dataset's train split, or use a smaller dataset)",
                l.max_texture_array_layers, l.max_texture_array_layers
            ),
        });
    }
    if width > side || height > side {
        return Err(Error::Unsupported {
            adapter: adapter.into(),
            reason: format!(
                "training images of {width}x{height} exceed its {side}x{side} textures: downscale the \
                 dataset's images to at most {side} pixels a side"
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn too_many_views_for_a_fake_limit_are_refused_with_a_way_out() {
        let limits =
            wgpu::Limits { max_texture_array_layers: 4, max_texture_dimension_2d: 64, ..Default::default() };
        assert!(super::check_texture_limits(4, 64, 64, &limits, "fake").is_ok());
        let e = super::check_texture_limits(5, 8, 8, &limits, "fake").unwrap_err().to_string();
        assert!(
            e.contains("5 training images exceed its 4 texture-array layers") && e.contains("at most 4"),
            "{e}"
        );
        let e = super::check_texture_limits(1, 65, 8, &limits, "fake").unwrap_err().to_string();
        assert!(e.contains("65x8") && e.contains("downscale"), "{e}");
    }
}
