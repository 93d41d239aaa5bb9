//! Training: [`Trainer`] (a model learning a dataset, what an app holds), and the loop it
//! runs ([`train`]): steps, log points, evaluations on held-out views and the final
//! evaluation. The loop reports through an [`Observer`] and knows nothing of files or
//! terminals; it drives any [`Learner`] (the models' GPU trainers).

use std::sync::Arc;
use std::time::Instant;

use crate::camera::Camera;
use crate::checkpoint::Checkpoint;
use crate::dataset::{Dataset, View};
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::metrics::{mse, psnr};
use crate::model::{Model, ModelConfig, RenderOptions};
use crate::ngp::trainer::{scene_cube, NgpLearner};
use crate::renderer::RenderedView;
use crate::trainer::{SeedLearner, TrainState};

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

/// How long to train and how often to look: built with [`Schedule::steps`] (or `Default`) and
/// field assignment.
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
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

impl Default for Schedule {
    /// 1000 steps, a log point every 100, no evaluation before the final one.
    fn default() -> Self {
        Schedule::steps(1000)
    }
}

impl Schedule {
    /// `steps` steps, a log point every 100 (and at the end), held-out views scored at the end.
    pub fn steps(steps: u32) -> Self {
        Schedule { steps, eval_every: 0, log_every: 100, final_eval: true, max_seconds: None }
    }
}

/// A log point: the loss read back from the GPU.
#[derive(Clone, Debug, serde::Serialize)]
pub struct LogEvent {
    /// Steps done.
    pub step: u32,
    /// The mean loss of the last step's batch.
    pub loss: f64,
    /// That loss as PSNR (dB; exact for the L2 loss).
    pub train_psnr: f64,
    /// The learning rate of the last update.
    pub lr: f64,
    /// Seconds of training so far, earlier sessions of a resumed run included.
    pub elapsed_s: f64,
    /// Rays per second since the previous log point.
    pub rays_per_s: f64,
}

/// A periodic evaluation: one held-out view rendered and scored.
pub struct EvalEvent<'a> {
    /// Steps done.
    pub step: u32,
    /// The held-out view.
    pub view: &'a View,
    /// Its render with the current parameters.
    pub rendered: &'a RenderedView,
    /// PSNR of the render against the view's image (dB).
    pub psnr: f64,
}

/// What the loop tells its caller. Every method has a do-nothing default.
pub trait Observer {
    /// After every queued step (cheap: for progress bars).
    fn stepped(&mut self, _step: u32) {}
    /// At every log point (`log_every`, evaluations, the last step); an error stops the loop.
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

/// How a run ended.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// Steps done.
    pub step: u32,
    /// PSNR of the last logged step's batch (None when this session ran no step).
    pub train_psnr: Option<f64>,
    /// Mean PSNR over every held-out view with an image (None without any).
    pub val_psnr: Option<f64>,
    /// Each held-out view's name and PSNR (empty without a final evaluation).
    pub val_views: Vec<(String, f64)>,
    /// The fraction of each side the final evaluation rendered and scored at (below 1 where
    /// `max_seconds` bounded it; see [`final_evaluation`]); None without one.
    pub eval_scale: Option<f64>,
    /// Seconds of training, evaluations excluded.
    pub seconds: f64,
    /// The run ended at `max_seconds` before its last step.
    pub timed_out: bool,
}

/// PSNR of a rendered view against the view's image on the render's background, if it has one.
pub fn view_psnr(rendered: &RenderedView, view: &View) -> Option<f64> {
    view.image.as_ref().map(|img| psnr(mse(&rendered.rgb, &img.on_background(rendered.background))))
}

/// Renders and scores every view that has an image, at `scale` of its size (camera and
/// image resized together; 1 for full size).
pub fn evaluate_views(
    learner: &mut dyn Learner,
    views: &[View],
    scale: f64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<(String, f64)>> {
    let mut out = Vec::new();
    let scored: Vec<&View> = views.iter().filter(|v| v.image.is_some()).collect();
    for (i, v) in scored.iter().enumerate() {
        let v = scaled_view(v, scale);
        let r = learner.render(&v.camera)?;
        out.push((v.name.clone(), view_psnr(&r, &v).expect("filtered to views with images")));
        progress(i + 1, scored.len());
    }
    Ok(out)
}

/// `view` at `scale` of its size (at least one pixel a side).
fn scaled_view(view: &View, scale: f64) -> View {
    let c = &view.camera;
    let side = |s: u32| ((s as f64 * scale).round() as u32).clamp(1, s);
    let (w, h) = (side(c.width), side(c.height));
    if (w, h) == (c.width, c.height) {
        return view.clone();
    }
    View {
        name: view.name.clone(),
        camera: c.resized(w, h),
        image: view.image.as_ref().map(|i| i.resized(w, h)),
    }
}

/// The share of a `max_seconds` budget that the final scoring may take on top of it.
pub const FINAL_EVAL_SHARE: f64 = 0.2;
/// The least time the final scoring is given under a budget: below it a tiny budget would
/// score a few pixels a view, which says nothing.
pub const FINAL_EVAL_MIN_SECONDS: f64 = 10.0;

/// The final scoring of a run: every view of `views` with an image, at full size, or under a
/// time budget (`max_seconds`, the run's) at the largest scale that should score them within
/// `FINAL_EVAL_SHARE` of it (at least `FINAL_EVAL_MIN_SECONDS`). Returns the scale and each
/// view's name and PSNR.
pub fn final_evaluation(
    learner: &mut dyn Learner,
    views: &[View],
    max_seconds: Option<f64>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(f64, Vec<(String, f64)>)> {
    let scale = match max_seconds {
        Some(m) => eval_scale_within(learner, views, (FINAL_EVAL_SHARE * m).max(FINAL_EVAL_MIN_SECONDS))?,
        None => 1.0,
    };
    Ok((scale, evaluate_views(learner, views, scale, progress)?))
}

/// The scales the final scoring may choose, largest first.
pub const EVAL_SCALES: [f64; 6] = [1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125];

/// The largest of `EVAL_SCALES` at which scoring every view of `views` with an image should
/// take at most `budget_s` seconds, from the time one probe render of the first at about 64
/// pixels a side takes, after one untimed (which compiles the render pipelines); its fixed
/// costs count as per-pixel ones, so the estimate errs long.
pub fn eval_scale_within(learner: &mut dyn Learner, views: &[View], budget_s: f64) -> Result<f64> {
    let scored: Vec<&View> = views.iter().filter(|v| v.image.is_some()).collect();
    let Some(first) = scored.first() else { return Ok(1.0) };
    let side = first.camera.width.max(first.camera.height) as f64;
    let probe = scaled_view(first, (64.0 / side).min(1.0));
    learner.render(&probe.camera)?;
    let t0 = Instant::now();
    learner.render(&probe.camera)?;
    let per_pixel = t0.elapsed().as_secs_f64() / probe.camera.pixel_count() as f64;
    let pixels: f64 = scored.iter().map(|v| v.camera.pixel_count() as f64).sum();
    let fits = |s: &&f64| pixels * *s * *s * per_pixel <= budget_s;
    Ok(*EVAL_SCALES.iter().find(fits).unwrap_or(&EVAL_SCALES[EVAL_SCALES.len() - 1]))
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
        let period_end = schedule.eval_every > 0 && step.is_multiple_of(schedule.eval_every);
        let eval_now = period_end && !held_out.is_empty();
        let log_now = eval_now
            || step == schedule.steps
            || timed_out
            || (schedule.log_every > 0 && step.is_multiple_of(schedule.log_every));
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
    let (eval_scale, val_views) = if schedule.final_eval && finished {
        let views: Vec<View> = held_out.into_iter().cloned().collect();
        let (scale, scores) = final_evaluation(learner, &views, schedule.max_seconds, &mut |_, _| {})?;
        (Some(scale), scores)
    } else {
        (None, Vec::new())
    };
    let val_psnr =
        (!val_views.is_empty()).then(|| val_views.iter().map(|v| v.1).sum::<f64>() / val_views.len() as f64);
    let train_psnr = train_psnr.is_finite().then_some(train_psnr);
    Ok(Summary {
        step: learner.step_count(),
        train_psnr,
        val_psnr,
        val_views,
        eval_scale,
        seconds,
        timed_out,
    })
}

/// A model learning a dataset on the GPU: the library's face of training.
///
/// Build it from a [`ModelConfig`] and a [`Dataset`], then [`step`](Trainer::step) it yourself
/// or [`run`](Trainer::run) a [`Schedule`] with an [`Observer`]; [`checkpoint`](Trainer::checkpoint)
/// saves it and [`model`](Trainer::model) turns it into a [`Model`] for rendering.
///
/// ```
/// use std::sync::Arc;
/// use wgnerf::{scene, GpuContext, ModelConfig, Trainer};
///
/// # fn main() -> wgnerf::Result<()> {
/// let ctx = Arc::new(GpuContext::new(None)?);
/// // Four 16×16 training views and one held out: a few seconds on a CPU rasterizer.
/// let data = scene::builtin(scene::SceneViews::new(16, 16, 4, 1, 0));
/// let mut config = scene::ngp_config();
/// config.samples_per_step = 1 << 12;
/// config.occupancy_res = 16;
/// let mut trainer = Trainer::new(ctx, ModelConfig::Ngp(config), &data)?;
/// for _ in 0..3 {
///     trainer.step()?;
/// }
/// assert_eq!(trainer.step_count(), 3);
/// assert!(trainer.loss()?.is_finite());
/// let view = trainer.render(&data.val[0].camera)?;
/// assert_eq!(view.rgb.len(), 16 * 16);
/// # Ok(())
/// # }
/// ```
pub struct Trainer {
    ctx: Arc<GpuContext>,
    learner: Box<dyn Learner>,
}

impl Trainer {
    /// A new model of `config` (at its initial parameters) on `dataset`'s training views. An
    /// ngp configuration without a scene cube gets the dataset's box, else the cube its
    /// cameras look at; the seed model samples between its configuration's `near` and `far`.
    pub fn new(ctx: Arc<GpuContext>, config: ModelConfig, dataset: &Dataset) -> Result<Self> {
        dataset.require_training()?;
        let mut config = config;
        if let ModelConfig::Ngp(c) = &mut config {
            if c.cube.is_none() {
                let cams: Vec<Camera> = dataset.train.iter().map(|v| v.camera.clone()).collect();
                c.cube = Some(scene_cube(dataset.scene_box, &cams)?);
            }
        }
        config.validate()?;
        let state = config.initial_state()?;
        Self::start(ctx, &config, dataset, &state, None)
    }

    /// Continues `checkpoint`'s model on `dataset`'s training views, from its step.
    pub fn resume(ctx: Arc<GpuContext>, checkpoint: &Checkpoint, dataset: &Dataset) -> Result<Self> {
        dataset.require_training()?;
        Self::start(ctx, &checkpoint.model, dataset, &checkpoint.state, checkpoint.occupancy.as_ref())
    }

    fn start(
        ctx: Arc<GpuContext>,
        config: &ModelConfig,
        dataset: &Dataset,
        state: &TrainState,
        occupancy: Option<&crate::checkpoint::OccupancyState>,
    ) -> Result<Self> {
        if let Some(v) = dataset.train.iter().find(|v| v.image.is_none()) {
            return Err(Error::config(format!("training view '{}' has no image", v.name)));
        }
        let (cams, imgs) = dataset.training_views();
        let learner: Box<dyn Learner> = match config {
            ModelConfig::Seed(c) => Box::new(SeedLearner::new(ctx.clone(), c.clone(), &cams, &imgs, state)?),
            ModelConfig::Ngp(c) => {
                Box::new(NgpLearner::new(ctx.clone(), c.clone(), &cams, &imgs, state, occupancy)?)
            }
        };
        Ok(Trainer { ctx, learner })
    }

    /// Queues one training step (the GPU runs it while the caller goes on).
    pub fn step(&mut self) -> Result<()> {
        self.learner.step()
    }

    /// Steps done.
    pub fn step_count(&self) -> u32 {
        self.learner.step_count()
    }

    /// The mean loss of the last step's batch (waits for the GPU).
    pub fn loss(&mut self) -> Result<f64> {
        self.learner.last_loss()
    }

    /// Trains until `schedule.steps` are done (or its time is up, or `observer` stops it),
    /// evaluating on `val`'s views that have images; see [`train`].
    pub fn run(&mut self, schedule: &Schedule, val: &[View], observer: &mut dyn Observer) -> Result<Summary> {
        train(self.learner.as_mut(), val, schedule, 0.0, observer)
    }

    /// Renders `camera` with the current parameters.
    pub fn render(&mut self, camera: &Camera) -> Result<RenderedView> {
        self.learner.render(camera)
    }

    /// The configuration and current state, to save ([`Checkpoint::save`]) or resume from.
    pub fn checkpoint(&mut self) -> Result<Checkpoint> {
        self.learner.checkpoint()
    }

    /// The model as trained so far, ready to render with `options`.
    pub fn model(&mut self, options: RenderOptions) -> Result<Model> {
        Model::from_checkpoint(self.ctx.clone(), &self.learner.checkpoint()?, options)
    }

    /// The loop's view of the model, for [`train`] and observers.
    pub fn learner(&mut self) -> &mut dyn Learner {
        self.learner.as_mut()
    }
}
