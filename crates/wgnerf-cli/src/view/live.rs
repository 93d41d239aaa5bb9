//! `train --view`: the window on the main thread, training on another, one device. The
//! window asks for its bands through a channel; between two steps the training thread records
//! them from the training buffers (nothing read back) and says when the GPU is done. Closing
//! the window stops nothing: training goes on to its end (or a signal), keeping its checkpoints.

use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use wgnerf::dataset::Aabb;
use wgnerf::model::Show;
use wgnerf::trainer::{LogEvent, Trainer};
use wgnerf::{wgpu, Camera, Dataset, Error, GpuContext, ModelConfig, Result};

use super::window::{self, Start};
use super::{Scene, ViewArgs};
use crate::train::{self, LiveAsk, LiveHook, Outcome, TrainArgs};

/// A resting view is drawn again once this many times its own render time has gone to
/// training: the view takes at most a fifth of the GPU while the camera rests.
const TRAINING_SHARE: f64 = 4.0;

/// What the window shows of the run.
#[derive(Clone, Debug, Default)]
pub struct Stats {
    pub step: u32,
    pub loss: f64,
    pub lr: f64,
    pub rays_per_s: f64,
    /// (step, dB) of the batches' PSNR at each log point.
    pub train: Vec<[f64; 2]>,
    /// (step, dB) of each held-out evaluation.
    pub val: Vec<[f64; 2]>,
}

/// A band to record from the training buffers.
struct Request {
    camera: Camera,
    rows: Range<u32>,
    show: Show,
    crop: Option<Aabb>,
    texture: wgpu::Texture,
    done: Arc<AtomicBool>,
}

/// The window's end of the run.
pub struct Link {
    requests: Sender<Request>,
    stats: Arc<Mutex<Stats>>,
    paused: Arc<AtomicBool>,
    save: Arc<AtomicBool>,
    refining_since: Option<Instant>,
    /// When the current view was finished, and the seconds it took.
    done_at: Option<(Instant, f64)>,
    drawn_step: u32,
}

impl Link {
    /// Asks for a band; false once training has ended.
    pub fn request(
        &self,
        camera: Camera,
        rows: Range<u32>,
        show: Show,
        crop: Option<Aabb>,
        texture: wgpu::Texture,
        done: Arc<AtomicBool>,
    ) -> bool {
        self.requests.send(Request { camera, rows, show, crop, texture, done }).is_ok()
    }

    fn stats(&self) -> Stats {
        self.stats.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Whether the resting view (finished or not) should be drawn again for the model's progress.
    pub fn redraw_due(&mut self, finished: bool) -> bool {
        let now = Instant::now();
        if !finished {
            self.refining_since.get_or_insert(now);
            self.done_at = None;
            return false;
        }
        let since = self.refining_since.take();
        let (at, took) =
            *self.done_at.get_or_insert_with(|| (now, since.map_or(0.0, |t| (now - t).as_secs_f64())));
        let step = self.stats().step;
        if step > self.drawn_step && (now - at).as_secs_f64() >= TRAINING_SHARE * took {
            self.drawn_step = step;
            self.done_at = None;
            return true;
        }
        false
    }

    /// The run's panel: its figures, a PSNR plot, pause and save.
    pub fn panel(&self, ui: &mut egui::Ui, model: &str) {
        let s = self.stats();
        let paused = self.paused.load(Ordering::Relaxed);
        ui.label(format!("{model} model training: step {}{}", s.step, if paused { " (paused)" } else { "" }));
        ui.label(format!("loss {:.5}, lr {:.2e}, {:.0} rays/s", s.loss, s.lr, s.rays_per_s));
        if let Some([_, db]) = s.train.last() {
            let val = s.val.last().map_or(String::new(), |[_, v]| format!(", held out {v:.2} dB"));
            ui.label(format!("batch PSNR {db:.2} dB{val}"));
        }
        ui.horizontal(|ui| {
            if ui.button(if paused { "resume" } else { "pause" }).clicked() {
                self.paused.store(!paused, Ordering::Relaxed);
            }
            if ui.button("save checkpoint").clicked() {
                self.save.store(true, Ordering::Relaxed);
            }
        });
        egui_plot::Plot::new("psnr").height(120.0).x_axis_label("step").y_axis_label("dB").show(ui, |plot| {
            plot.line(egui_plot::Line::new("train", egui_plot::PlotPoints::from(s.train.clone())));
            plot.points(
                egui_plot::Points::new("held out", egui_plot::PlotPoints::from(s.val.clone())).radius(3.0),
            );
        });
    }
}

/// The training thread's end.
struct Hook {
    requests: Receiver<Request>,
    ready: Option<Sender<Scene>>,
    stats: Arc<Mutex<Stats>>,
    paused: Arc<AtomicBool>,
    save: Arc<AtomicBool>,
}

impl Hook {
    fn serve(trainer: &mut Trainer, r: Request) -> Result<()> {
        let ctx = trainer.context().clone();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        trainer.record_rows_into_texture(&r.camera, r.rows, r.show, r.crop, &r.texture, &mut encoder)?;
        ctx.queue.submit([encoder.finish()]);
        let done = r.done;
        ctx.queue.on_submitted_work_done(move || done.store(true, Ordering::Release));
        Ok(())
    }

    fn update(&self, f: impl FnOnce(&mut Stats)) {
        f(&mut self.stats.lock().unwrap_or_else(|p| p.into_inner()));
    }
}

impl LiveHook for Hook {
    fn started(&mut self, dataset: &Dataset, run: &std::path::Path, model: &ModelConfig) {
        if let Some(ready) = self.ready.take() {
            // Training starts with no camera moved yet.
            match super::scene_of(Some(dataset), Some(run.to_path_buf()), model, &[], None) {
                Ok(scene) => {
                    let _ = ready.send(scene);
                }
                Err(e) => eprintln!("warning: the view has no scene to show: {e}"),
            }
        }
    }

    fn between_steps(&mut self, trainer: &mut Trainer) -> Result<(LiveAsk, Duration)> {
        self.update(|s| s.step = trainer.step_count());
        let mut paused_since = None;
        loop {
            while let Ok(r) = self.requests.try_recv() {
                Self::serve(trainer, r)?;
            }
            if !self.paused.load(Ordering::Relaxed) {
                break;
            }
            paused_since.get_or_insert_with(Instant::now);
            // Paused: the view is still drawn, until the window closes.
            match self.requests.recv_timeout(Duration::from_millis(20)) {
                Ok(r) => Self::serve(trainer, r)?,
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    self.paused.store(false, Ordering::Relaxed);
                }
            }
        }
        let ask = if self.save.swap(false, Ordering::Relaxed) { LiveAsk::Save } else { LiveAsk::Continue };
        Ok((ask, paused_since.map_or(Duration::ZERO, |t| t.elapsed())))
    }

    fn logged(&mut self, e: &LogEvent) {
        self.update(|s| {
            s.loss = e.loss;
            s.lr = e.lr;
            s.rays_per_s = e.rays_per_s;
            s.train.push([e.step as f64, e.train_psnr]);
        });
    }

    fn evaluated(&mut self, step: u32, psnr: f64) {
        self.update(|s| s.val.push([step as f64, psnr]));
    }
}

/// The training thread, running on after the window closes.
pub struct Training(JoinHandle<Result<Outcome>>);

/// A run to start once the window has its device.
pub struct Launch {
    args: TrainArgs,
}

impl Launch {
    /// Starts training on `ctx` and waits until it has its dataset and model.
    pub fn start(self, ctx: Arc<GpuContext>) -> Result<(Scene, Link, Training)> {
        let (requests, requests_rx) = mpsc::channel();
        let (ready, ready_rx) = mpsc::channel();
        let stats = Arc::new(Mutex::new(Stats::default()));
        let (paused, save) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
        let mut hook = Hook {
            requests: requests_rx,
            ready: Some(ready),
            stats: stats.clone(),
            paused: paused.clone(),
            save: save.clone(),
        };
        let args = self.args;
        let handle = std::thread::Builder::new()
            .name("training".into())
            .spawn(move || train::run_on(args, Some(ctx), Some(&mut hook)))
            .map_err(|e| Error::config(format!("cannot start the training thread: {e}")))?;
        let Ok(scene) = ready_rx.recv() else {
            // Training ended before it began (a bad flag, say): its error is the answer.
            return Err(match handle.join() {
                Ok(Err(e)) => e,
                Ok(Ok(_)) => Error::config("training ended before the view could open"),
                Err(_) => Error::config("the training thread panicked"),
            });
        };
        let link = Link { requests, stats, paused, save, refining_since: None, done_at: None, drawn_step: 0 };
        Ok((scene, link, Training(handle)))
    }
}

/// `train --view`.
pub fn run(args: TrainArgs) -> Result<Outcome> {
    super::check_display()?;
    let script = args.view_script.as_deref().map(super::script::read).transpose()?.unwrap_or_default();
    let view = ViewArgs {
        checkpoint: args.out.clone(),
        size: args.view_size,
        camera: None,
        screenshot: None,
        script: args.view_script.clone(),
        crop: None,
        frame_ms: 1000.0 / 30.0,
        timings: false,
        gpu: args.gpu.clone(),
    };
    let training = window::run(view, Start::Live(Box::new(Launch { args })), script)?;
    let Some(Training(handle)) = training else {
        return Err(Error::config("the view closed before training started"));
    };
    if !handle.is_finished() {
        eprintln!("the window is closed; training goes on (Ctrl-C stops it with a checkpoint)");
    }
    handle.join().map_err(|_| Error::config("the training thread panicked"))?
}
