//! Training: [`Trainer`] (a model learning a dataset, what an app holds), and the loop it
//! runs ([`Trainer::run`]): steps, log points, evaluations on held-out views and the final
//! evaluation. The loop reports through an [`Observer`] and knows nothing of files or
//! terminals; it drives any model's [`Learner`].

use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::camera::Camera;
use crate::dataset::{Dataset, View};
use crate::error::{Error, Result};
use crate::gpu::{AdapterSummary, GpuContext};
use crate::metrics::{mse, psnr};
use crate::model::{Model, RenderOptions};
use crate::models::learner::Learner;
use crate::models::ngp::NgpConfig;
use crate::models::renderer::Renderer;
use crate::models::seed::TrainConfig;
use crate::models::{Checkpoint, ModelConfig};
use crate::picture::RenderedView;
pub use crate::schedule::Schedule;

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
    /// Rays the latest step trained on.
    pub rays_per_step: f64,
    /// Samples a ray marched and kept at the model's last measurement (the ngp model's,
    /// every `models::ngp::learner::ADAPT_EVERY` steps; `None` before it or for the seed).
    pub samples_per_ray: Option<crate::models::learner::SamplesPerRay>,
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
    /// After every queued step, with the trainer: a live view records its renders here
    /// ([`Trainer::record_rows_into_texture`]), between steps on the training thread. Returns
    /// how much of its time training was paused (a window's pause button): that time counts
    /// neither toward `max_seconds` nor in rays/s. An error stops the loop.
    fn between_steps(&mut self, _trainer: &mut Trainer) -> Result<Duration> {
        Ok(Duration::ZERO)
    }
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
    fn checkpoint(&mut self, _step: u32, _trainer: &mut Trainer) -> Result<()> {
        Ok(())
    }
    /// Checked after every step and between the tiles of a periodic evaluation's render: true
    /// stops the loop early (the run stays resumable). A stop during the render abandons that
    /// evaluation (no `evaluated`, and it is not redone on resuming); its `checkpoint` comes.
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
    /// `max_seconds` bounded it; see [`Trainer::final_evaluation`]); None without one.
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

/// `view` at `scale` of its size (at least one pixel a side).
fn scaled_view(view: &View, scale: f64) -> Result<View> {
    let c = &view.camera;
    let side = |s: u32| ((s as f64 * scale).round() as u32).clamp(1, s);
    let (w, h) = (side(c.width), side(c.height));
    if (w, h) == (c.width, c.height) {
        return Ok(view.clone());
    }
    Ok(View {
        name: view.name.clone(),
        camera: c.resized(w, h),
        image: view.image.as_ref().map(|i| i.resized(w, h)).transpose()?,
    })
}

/// The share of a `max_seconds` budget that the final scoring may take on top of it: with
/// loading and the shaders' first compile, a `max_seconds` run ends within a tenth more.
pub const FINAL_EVAL_SHARE: f64 = 0.05;
/// The least time the final scoring is given under a budget: below it a tiny budget would
/// score a few pixels a view, which says nothing.
pub const FINAL_EVAL_MIN_SECONDS: f64 = 10.0;

/// The scales the final scoring may choose, largest first.
pub const EVAL_SCALES: [f64; 6] = [1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125];

/// The defaults of a new run of `model` (`"ngp"` or `"seed"`; another name is refused) on
/// `adapter`, what `train` starts from before its flags: for datasets the seed's
/// hyperparameters or instant-ngp's; for the built-in scene smaller settings that finish in
/// minutes on a CPU rasterizer. ngp trains on fewer samples a step, with a coarser occupancy
/// grid and smaller hash tables, where the adapter is a CPU.
pub fn defaults(model: &str, builtin: bool, adapter: &AdapterSummary) -> Result<(ModelConfig, Schedule)> {
    let schedule = |steps, eval_every, log_every| {
        let mut s = Schedule::steps(steps);
        s.eval_every = eval_every;
        s.log_every = log_every;
        s
    };
    Ok(match (model, builtin) {
        ("seed", true) => (ModelConfig::Seed(crate::scene::training_config()), crate::scene::schedule()),
        ("seed", false) => (ModelConfig::Seed(TrainConfig::default()), schedule(50_000, 500, 100)),
        ("ngp", builtin) => {
            let mut c = if builtin { crate::scene::ngp_config() } else { NgpConfig::default() };
            c.fit_adapter(adapter);
            let s = if builtin { crate::scene::ngp_schedule() } else { schedule(35_000, 1000, 100) };
            (ModelConfig::Ngp(c), s)
        }
        (other, _) => {
            return Err(Error::setting("model", format!("'{other}' is not a model: ngp or seed")));
        }
    })
}

/// A model learning a dataset on the GPU: the library's face of training, and exactly what
/// `train` runs.
///
/// Build it from a [`ModelConfig`] and a [`Dataset`], then [`step`](Trainer::step) it yourself
/// or [`run`](Trainer::run) a [`Schedule`] with an [`Observer`]; [`checkpoint`](Trainer::checkpoint)
/// saves it and [`model`](Trainer::model) turns it into a [`Model`] for rendering. It is
/// `Send`: an app may move it to a worker thread.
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
    learner: Box<dyn Learner>,
    /// Renders the learner's field from its own buffers.
    renderer: Renderer,
    /// Seconds of training so far, earlier sessions of a resumed run included.
    seconds: f64,
}

impl Trainer {
    /// A new model of `config` (at its initial parameters) on `dataset`'s training views, as
    /// `train` starts one. An ngp configuration without a scene cube is fitted to the views
    /// first ([`NgpConfig::fit_to`](crate::NgpConfig::fit_to): the cube of the dataset's box,
    /// else the one its cameras look at, and the march step and hash levels of their pixel
    /// footprint; space is contracted only where `contract` is set, while `train` also
    /// contracts where [`camera::look_inward`](crate::camera::look_inward) is false); one with
    /// a cube is taken as it is. The seed model samples between its
    /// configuration's `near` and `far`.
    pub fn new(ctx: Arc<GpuContext>, config: ModelConfig, dataset: &Dataset) -> Result<Self> {
        dataset.require_training()?;
        let mut config = config;
        if let ModelConfig::Ngp(c) = &mut config {
            if c.cube.is_none() {
                c.fit_to(dataset)?;
            }
        }
        config.validate()?;
        let state = config.initial_state()?;
        let scope = ctx.clone();
        scope.scoped(|| {
            Self::from_learner(crate::models::learner_for(ctx, &config, dataset, &state, None)?, 0.0)
        })
    }

    /// Continues `checkpoint`'s model on `dataset`'s training views, from its step and with
    /// its seconds of training (a [`Schedule::max_seconds`] counts them).
    pub fn resume(ctx: Arc<GpuContext>, checkpoint: &Checkpoint, dataset: &Dataset) -> Result<Self> {
        dataset.require_training()?;
        checkpoint.check().map_err(|reason| {
            Error::config(format!("checkpoint at step {}: {reason}", checkpoint.state.step))
        })?;
        let scope = ctx.clone();
        scope.scoped(|| {
            let ck = checkpoint;
            let learner =
                crate::models::learner_for(ctx, &ck.model, dataset, &ck.state, ck.occupancy.as_ref())?;
            Self::from_learner(learner, ck.seconds.unwrap_or(0.0))
        })
    }

    /// A trainer over a learner built by hand (wgnerf's tests and benchmarks), with `seconds`
    /// of training before.
    #[doc(hidden)]
    pub fn from_learner(learner: Box<dyn Learner>, seconds: f64) -> Result<Self> {
        let renderer = Renderer::for_model(learner.context().clone(), &learner.model())?;
        Ok(Trainer { learner, renderer, seconds })
    }

    /// Queues one training step (the GPU runs it while the caller goes on).
    pub fn step(&mut self) -> Result<()> {
        self.learner.context().clone().scoped(|| self.learner.step())
    }

    /// Steps done.
    pub fn step_count(&self) -> u32 {
        self.learner.step_count()
    }

    /// Seconds of training [`run`](Trainer::run) has counted, earlier sessions included
    /// (steps taken with [`step`](Trainer::step) are not timed).
    pub fn seconds(&self) -> f64 {
        self.seconds
    }

    /// Sets the seconds of training before this session (for runs whose checkpoint predates
    /// the count); a time that is negative or not finite is refused.
    pub fn set_seconds(&mut self, seconds: f64) -> Result<()> {
        if !(seconds.is_finite() && seconds >= 0.0) {
            return Err(Error::config(format!("{seconds} seconds of training: not a time")));
        }
        self.seconds = seconds;
        Ok(())
    }

    /// The mean loss of the last step's batch (waits for the GPU).
    pub fn loss(&mut self) -> Result<f64> {
        self.learner.context().clone().scoped(|| self.learner.last_loss())
    }

    /// The device it trains on (an app records its live views there).
    pub fn context(&self) -> &Arc<GpuContext> {
        self.learner.context()
    }

    /// Renders `camera` with the current parameters, straight from the training buffers (no
    /// parameter readback: cheap enough for a live preview).
    pub fn render(&mut self, camera: &Camera) -> Result<RenderedView> {
        self.learner
            .context()
            .clone()
            .scoped(|| self.render_unscoped(camera, &mut |_, _| ControlFlow::Continue(())))
    }

    /// Records a render of the band `rows` of `camera`'s view (`0..camera.height` for all of
    /// it) with the current parameters into the app's `encoder`, into the same rows of
    /// `texture`, as [`Model::record_rows_into_texture`] does, straight from the training
    /// buffers: a live view that reads nothing back. It runs after the steps submitted before
    /// the app submits `encoder`. With `crop` (world coordinates), only what lies inside the
    /// box shows ([`Model::set_crop`](crate::Model::set_crop)); evaluations never crop.
    #[allow(clippy::too_many_arguments)]
    pub fn record_rows_into_texture(
        &mut self,
        camera: &Camera,
        rows: std::ops::Range<u32>,
        show: crate::model::Show,
        crop: Option<crate::dataset::Aabb>,
        texture: &wgpu::Texture,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<()> {
        let format = crate::models::renderer::texture_format(camera, texture)?;
        self.renderer.set_crop(crop)?;
        self.renderer.min_alpha = self.learner.min_alpha();
        let recorded = self.learner.context().clone().scoped(|| {
            let (params, bits) = self.learner.field()?;
            self.renderer.record_into_texture(params, bits, camera, rows, show, texture, format, encoder)
        });
        self.renderer.set_crop(None)?;
        recorded
    }

    /// Renders and scores every view that has an image, at `scale` of its size (camera and
    /// image resized together; 1 for full size), telling `progress` as in `final_evaluation`.
    fn evaluate_views(
        &mut self,
        views: &[View],
        scale: f64,
        progress: &mut dyn FnMut(usize, usize) -> ControlFlow<()>,
    ) -> Result<Vec<(String, f64)>> {
        let mut out = Vec::new();
        let scored: Vec<&View> = views.iter().filter(|v| v.image.is_some()).collect();
        let n = scored.len();
        for (i, v) in scored.iter().enumerate() {
            let v = scaled_view(v, scale)?;
            let r = self.render_unscoped(&v.camera, &mut |_, _| progress(i, n))?;
            out.push((v.name.clone(), view_psnr(&r, &v).expect("filtered to views with images")));
            if progress(i + 1, n).is_break() {
                return Err(Error::Stopped);
            }
        }
        Ok(out)
    }

    /// The largest of `EVAL_SCALES` at which scoring every view of `views` with an image should
    /// take at most `budget_s` seconds, from the time one probe render of the first at about 64
    /// pixels a side takes, after one untimed (which compiles the render pipelines); its fixed
    /// costs count as per-pixel ones, so the estimate errs long.
    fn eval_scale_within(&mut self, views: &[View], budget_s: f64) -> Result<f64> {
        let scored: Vec<&View> = views.iter().filter(|v| v.image.is_some()).collect();
        let Some(first) = scored.first() else { return Ok(1.0) };
        let side = first.camera.width.max(first.camera.height) as f64;
        let probe = scaled_view(first, (64.0 / side).min(1.0))?;
        let go_on = &mut |_, _| ControlFlow::Continue(());
        self.render_unscoped(&probe.camera, go_on)?;
        let t0 = Instant::now();
        self.render_unscoped(&probe.camera, go_on)?;
        let per_pixel = t0.elapsed().as_secs_f64() / probe.camera.pixel_count() as f64;
        let pixels: f64 = scored.iter().map(|v| v.camera.pixel_count() as f64).sum();
        let fits = |s: &&f64| pixels * *s * *s * per_pixel <= budget_s;
        Ok(*EVAL_SCALES.iter().find(fits).unwrap_or(&EVAL_SCALES[EVAL_SCALES.len() - 1]))
    }

    fn render_unscoped(
        &mut self,
        camera: &Camera,
        progress: &mut dyn FnMut(u64, u64) -> ControlFlow<()>,
    ) -> Result<RenderedView> {
        self.renderer.min_alpha = self.learner.min_alpha();
        let (params, bits) = self.learner.field()?;
        self.renderer.render(params, bits, camera, progress)
    }

    /// The configuration and current state, to save ([`Checkpoint::save`]) or resume from.
    pub fn checkpoint(&mut self) -> Result<Checkpoint> {
        let mut ck = self.learner.context().clone().scoped(|| self.learner.checkpoint())?;
        ck.seconds = Some(self.seconds);
        Ok(ck)
    }

    /// The model as trained so far, ready to render with `options` (reads the parameters back
    /// and builds a renderer: for keeping, not for every frame; see [`render`](Trainer::render)).
    pub fn model(&mut self, options: RenderOptions) -> Result<Model> {
        let ck = self.checkpoint()?;
        Model::from_checkpoint(self.learner.context().clone(), &ck, options)
    }

    /// Scores `views` at the end of a run: every pixel, or where a time budget is given
    /// (`max_seconds`), at the largest of [`EVAL_SCALES`] that fits [`FINAL_EVAL_SHARE`] of
    /// it (at least [`FINAL_EVAL_MIN_SECONDS`]). Returns the scale and each view's PSNR.
    /// `progress(scored, total)` is told after each view and between the tiles of its render;
    /// [`ControlFlow::Break`] stops the scoring at once with [`Error::Stopped`].
    pub fn final_evaluation(
        &mut self,
        views: &[View],
        max_seconds: Option<f64>,
        progress: &mut dyn FnMut(usize, usize) -> ControlFlow<()>,
    ) -> Result<(f64, Vec<(String, f64)>)> {
        for v in views {
            v.check("held-out")?;
        }
        let ctx = self.learner.context().clone();
        ctx.scoped(|| {
            let scale = match max_seconds {
                None => 1.0,
                Some(m) => {
                    self.eval_scale_within(views, (FINAL_EVAL_SHARE * m).max(FINAL_EVAL_MIN_SECONDS))?
                }
            };
            Ok((scale, self.evaluate_views(views, scale, progress)?))
        })
    }

    /// Trains until `schedule.steps` are done (or its time is up, counting earlier sessions,
    /// or `observer` stops it), evaluating view `(k mod n)` of `val`'s views with images at the
    /// k-th evaluation (so a resumed run evaluates what an uninterrupted one would, but for an
    /// evaluation a stop abandoned: see [`Observer::should_stop`]), then every view if
    /// `schedule.final_eval`.
    pub fn run(&mut self, schedule: &Schedule, val: &[View], observer: &mut dyn Observer) -> Result<Summary> {
        self.learner.context().clone().scoped(|| self.run_unscoped(schedule, val, observer))
    }

    fn run_unscoped(
        &mut self,
        schedule: &Schedule,
        val: &[View],
        observer: &mut dyn Observer,
    ) -> Result<Summary> {
        schedule.validate()?;
        for v in val {
            v.check("held-out")?;
        }
        let held_out: Vec<&View> = val.iter().filter(|v| v.image.is_some()).collect();
        let elapsed_before = self.seconds;
        let start = Instant::now();
        let mut last_log = (Instant::now(), self.step_count());
        let mut train_psnr = None;
        // Evaluations and pauses: not training time.
        let mut eval_seconds = 0.0;
        let out_of_time = |eval_seconds: f64| {
            schedule
                .max_seconds
                .is_some_and(|m| elapsed_before + start.elapsed().as_secs_f64() - eval_seconds >= m)
        };
        let (mut timed_out, mut stopped) = (false, false);
        while self.step_count() < schedule.steps && !observer.should_stop() && !timed_out {
            self.learner.step()?;
            let step = self.step_count();
            observer.stepped(step);
            let paused = observer.between_steps(self)?;
            eval_seconds += paused.as_secs_f64();
            last_log.0 += paused;
            // The time limit is checked after each step: the last step is logged like any final one.
            timed_out = step < schedule.steps && out_of_time(eval_seconds);
            let period_end = schedule.eval_every > 0 && step.is_multiple_of(schedule.eval_every);
            let eval_now = period_end && !held_out.is_empty();
            let log_now = eval_now
                || step == schedule.steps
                || timed_out
                || (schedule.log_every > 0 && step.is_multiple_of(schedule.log_every));
            if log_now {
                let loss = self.learner.last_loss()?;
                if !loss.is_finite() {
                    return Err(Error::Diverged { step, what: format!("the loss is {loss}") });
                }
                train_psnr = Some(psnr(loss));
                let now = Instant::now();
                let dt = now.duration_since(last_log.0).as_secs_f64();
                let event = LogEvent {
                    step,
                    loss,
                    train_psnr: psnr(loss),
                    lr: self.learner.lr_at(step - 1),
                    elapsed_s: elapsed_before + start.elapsed().as_secs_f64() - eval_seconds,
                    rays_per_s: (step - last_log.1) as f64 * self.learner.rays_per_step() / dt.max(1e-9),
                    rays_per_step: self.learner.rays_per_step(),
                    samples_per_ray: self.learner.samples_per_ray(),
                };
                observer.logged(&event)?;
                last_log = (now, step);
            }
            if eval_now {
                let t0 = Instant::now();
                let view = held_out[((step / schedule.eval_every - 1) as usize) % held_out.len()];
                // A stop asked for during a long render ends it at the next tile: the steps
                // since the last checkpoint are kept, not lost to the signal's watchdog.
                // The checkpoint below still comes; the abandoned evaluation is not redone.
                let rendered = self.render_unscoped(&view.camera, &mut |_, _| {
                    if observer.should_stop() {
                        ControlFlow::Break(())
                    } else {
                        ControlFlow::Continue(())
                    }
                });
                match rendered {
                    Err(Error::Stopped) => stopped = true,
                    r => {
                        let rendered = r?;
                        let psnr = view_psnr(&rendered, view).expect("held-out views have images");
                        observer.evaluated(&EvalEvent { step, view, rendered: &rendered, psnr })?;
                    }
                }
                let spent = t0.elapsed().as_secs_f64();
                eval_seconds += spent;
                // Evaluation time is not training throughput.
                last_log.0 += std::time::Duration::from_secs_f64(spent);
            }
            if period_end {
                self.seconds = elapsed_before + start.elapsed().as_secs_f64() - eval_seconds;
                observer.checkpoint(step, self)?;
            }
            if stopped {
                break;
            }
        }
        self.learner.finish()?;
        self.seconds = elapsed_before + start.elapsed().as_secs_f64() - eval_seconds;
        // A run stopped early skips the final evaluation: it is resumed, not finished.
        let finished = !stopped && (timed_out || self.step_count() >= schedule.steps);
        let (eval_scale, val_views) = if schedule.final_eval && finished {
            let views: Vec<View> = held_out.into_iter().cloned().collect();
            let go_on = &mut |_, _| ControlFlow::Continue(());
            let (scale, scores) = self.final_evaluation(&views, schedule.max_seconds, go_on)?;
            (Some(scale), scores)
        } else {
            (None, Vec::new())
        };
        let val_psnr = (!val_views.is_empty())
            .then(|| val_views.iter().map(|v| v.1).sum::<f64>() / val_views.len() as f64);
        Ok(Summary {
            step: self.step_count(),
            train_psnr,
            val_psnr,
            val_views,
            eval_scale,
            seconds: self.seconds,
            timed_out,
        })
    }
}
