//! The training loop: steps, log points, evaluations on held-out views and the final
//! evaluation. It reports through an `Observer` and knows nothing of files or terminals.

use std::time::Instant;

use crate::camera::Camera;
use crate::checkpoint::Checkpoint;
use crate::dataset::View;
use crate::error::{Error, Result};
use crate::metrics::{mse, psnr};
use crate::renderer::RenderedView;

/// What the loop trains: a model's GPU trainer together with the renderer of its field.
pub trait Learner {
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
    /// Renders `camera` with the current parameters.
    fn render(&mut self, camera: &Camera) -> Result<RenderedView>;
    /// The configuration and state, for a checkpoint.
    fn checkpoint(&mut self) -> Result<Checkpoint>;
    /// Waits for the queued steps.
    fn finish(&mut self) -> Result<()>;
}

#[derive(Clone, Copy, Debug)]
pub struct Schedule {
    /// Train until this many steps are done.
    pub steps: u32,
    /// Evaluate one held-out view and checkpoint every this many steps (0: only at the end).
    pub eval_every: u32,
    /// Read the loss back every this many steps (every evaluation is a log point too).
    pub log_every: u32,
    /// Score every held-out view when done.
    pub final_eval: bool,
    /// Stop once this many seconds of training (evaluations excluded, earlier sessions of a
    /// resumed run included) have passed, even before `steps`; the run then ends as usual.
    pub max_seconds: Option<f64>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct LogEvent {
    pub step: u32,
    pub loss: f64,
    pub train_psnr: f64,
    pub lr: f64,
    /// Seconds of training so far, earlier sessions of a resumed run included.
    pub elapsed_s: f64,
    /// Rays per second since the previous log point.
    pub rays_per_s: f64,
}

pub struct EvalEvent<'a> {
    pub step: u32,
    pub view: &'a View,
    pub rendered: &'a RenderedView,
    pub psnr: f64,
}

/// What the loop tells its caller. Every method has a do-nothing default.
pub trait Observer {
    /// After every queued step (cheap: for progress bars).
    fn stepped(&mut self, _step: u32) {}
    fn logged(&mut self, _event: &LogEvent) -> Result<()> {
        Ok(())
    }
    /// After a periodic evaluation.
    fn evaluated(&mut self, _event: &EvalEvent<'_>) -> Result<()> {
        Ok(())
    }
    /// Every `eval_every` steps, held-out views or not (after `evaluated` where there is one):
    /// the time to save the trainer's state.
    fn checkpoint(&mut self, _step: u32, _learner: &mut dyn Learner) -> Result<()> {
        Ok(())
    }
    /// Checked after every step: true stops the loop early (the run stays resumable).
    fn should_stop(&mut self) -> bool {
        false
    }
}

/// An observer that ignores everything.
pub struct Quiet;
impl Observer for Quiet {}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    pub step: u32,
    /// PSNR of the last logged step's batch (None when this session ran no step).
    pub train_psnr: Option<f64>,
    /// Mean PSNR over every held-out view with an image (None without any).
    pub val_psnr: Option<f64>,
    pub val_views: Vec<(String, f64)>,
    pub seconds: f64,
    /// The run ended at `max_seconds` before its last step.
    pub timed_out: bool,
}

/// PSNR of a rendered view against the view's image, if it has one.
pub fn view_psnr(rendered: &RenderedView, view: &View) -> Option<f64> {
    view.image.as_ref().map(|img| psnr(mse(&rendered.rgb, &img.on_white())))
}

/// Renders and scores every view that has an image.
pub fn evaluate_views(
    learner: &mut dyn Learner,
    views: &[View],
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<(String, f64)>> {
    let mut out = Vec::new();
    let scored: Vec<&View> = views.iter().filter(|v| v.image.is_some()).collect();
    for (i, v) in scored.iter().enumerate() {
        let r = learner.render(&v.camera)?;
        out.push((v.name.clone(), view_psnr(&r, v).expect("filtered to views with images")));
        progress(i + 1, scored.len());
    }
    Ok(out)
}

/// Trains until `schedule.steps`, evaluating view `(k mod n)` of `val` at the k-th
/// evaluation (so a resumed run evaluates what an uninterrupted one would), then every view.
pub fn train(
    learner: &mut dyn Learner,
    val: &[View],
    schedule: &Schedule,
    elapsed_before: f64,
    observer: &mut dyn Observer,
) -> Result<Summary> {
    let held_out: Vec<&View> = val.iter().filter(|v| v.image.is_some()).collect();
    let start = Instant::now();
    let mut last_log = (Instant::now(), learner.step_count());
    let mut train_psnr = f64::NAN;
    let mut eval_seconds = 0.0;
    let out_of_time = |eval_seconds: f64| {
        schedule
            .max_seconds
            .is_some_and(|m| elapsed_before + start.elapsed().as_secs_f64() - eval_seconds >= m)
    };
    let mut timed_out = false;
    while learner.step_count() < schedule.steps && !observer.should_stop() && !timed_out {
        learner.step()?;
        let step = learner.step_count();
        observer.stepped(step);
        // The time limit is checked after each step: the last step is logged like any final one.
        timed_out = step < schedule.steps && out_of_time(eval_seconds);
        let period_end = schedule.eval_every > 0 && step % schedule.eval_every == 0;
        let eval_now = period_end && !held_out.is_empty();
        let log_now = eval_now
            || step == schedule.steps
            || timed_out
            || (schedule.log_every > 0 && step % schedule.log_every == 0);
        if log_now {
            let loss = learner.last_loss()?;
            if !loss.is_finite() {
                return Err(Error::Diverged { step, what: format!("the loss is {loss}") });
            }
            train_psnr = psnr(loss);
            let now = Instant::now();
            let dt = now.duration_since(last_log.0).as_secs_f64();
            let event = LogEvent {
                step,
                loss,
                train_psnr,
                lr: learner.lr_at(step - 1),
                elapsed_s: elapsed_before + start.elapsed().as_secs_f64() - eval_seconds,
                rays_per_s: (step - last_log.1) as f64 * learner.rays_per_step() / dt.max(1e-9),
            };
            observer.logged(&event)?;
            last_log = (now, step);
        }
        if eval_now {
            let t0 = Instant::now();
            let view = held_out[((step / schedule.eval_every - 1) as usize) % held_out.len()];
            let rendered = learner.render(&view.camera)?;
            let psnr = view_psnr(&rendered, view).expect("held-out views have images");
            observer.evaluated(&EvalEvent { step, view, rendered: &rendered, psnr })?;
            let spent = t0.elapsed().as_secs_f64();
            eval_seconds += spent;
            // Evaluation time is not training throughput.
            last_log.0 += std::time::Duration::from_secs_f64(spent);
        }
        if period_end {
            observer.checkpoint(step, learner)?;
        }
    }
    learner.finish()?;
    let seconds = elapsed_before + start.elapsed().as_secs_f64() - eval_seconds;
    // A run stopped early skips the final evaluation: it is resumed, not finished.
    let finished = timed_out || learner.step_count() >= schedule.steps;
    let val_views = if schedule.final_eval && finished {
        let views: Vec<View> = held_out.into_iter().cloned().collect();
        evaluate_views(learner, &views, &mut |_, _| {})?
    } else {
        Vec::new()
    };
    let val_psnr =
        (!val_views.is_empty()).then(|| val_views.iter().map(|v| v.1).sum::<f64>() / val_views.len() as f64);
    let train_psnr = train_psnr.is_finite().then_some(train_psnr);
    Ok(Summary { step: learner.step_count(), train_psnr, val_psnr, val_views, seconds, timed_out })
}
