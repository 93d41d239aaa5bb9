//! `train`: fits a NeRF to a dataset (or the built-in scene) and keeps everything in a run
//! folder.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use clap::Parser;
use serde_json::json;
use wgnerf::checkpoint::Checkpoint;
use wgnerf::config::{SampleFrom, TrainConfig};
use wgnerf::model::ModelConfig;
use wgnerf::trainer::{SeedLearner, TrainState};
use wgnerf::training::{self, EvalEvent, Learner, LogEvent, Observer, Schedule};
use wgnerf::{picture, Error, Result};

use crate::run_folder::{RunConfig, RunFolder};
use crate::{progress_bar, write_json, DataArgs, GpuArgs};

#[derive(Parser, Debug, Clone, Default)]
#[command(name = "train", version, about = "Train a NeRF with WGSL compute shaders (wgpu).")]
pub struct TrainArgs {
    #[command(flatten)]
    pub data: DataArgs,
    /// Run folder: config.json, log.jsonl, checkpoint, pictures, summary.json.
    #[arg(long, value_name = "RUN_DIR", default_value = "runs/latest")]
    pub out: PathBuf,
    /// Continue the run in --out from its checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Start a new run in an --out that holds one, deleting that run's files.
    #[arg(long, conflicts_with = "resume")]
    pub overwrite: bool,
    /// Train until this many steps are done [dataset: 50000; built-in scene: 300].
    #[arg(long)]
    pub steps: Option<u32>,
    /// Rays per step [4096; built-in scene: 1024].
    #[arg(long)]
    pub batch_rays: Option<u32>,
    /// Stratified samples per ray [64; built-in scene: 24].
    #[arg(long)]
    pub samples: Option<u32>,
    /// Positional-encoding frequencies of positions, 0 to switch it off [5].
    #[arg(long)]
    pub pos_freqs: Option<u32>,
    /// Positional-encoding frequencies of view directions, 0 to switch it off [2].
    #[arg(long)]
    pub dir_freqs: Option<u32>,
    /// Neurons per trunk layer [128; built-in scene: 64].
    #[arg(long)]
    pub hidden: Option<u32>,
    /// Trunk layers [4].
    #[arg(long)]
    pub layers: Option<u32>,
    /// Concatenate the encoded position again after this many layers, 0 for never [2].
    #[arg(long)]
    pub skip: Option<u32>,
    /// Adam learning rate [4e-3].
    #[arg(long)]
    pub lr: Option<f64>,
    /// Learning-rate factor per --lr-decay-steps [0.25].
    #[arg(long)]
    pub lr_decay: Option<f64>,
    /// Steps over which the learning rate falls by --lr-decay [50000].
    #[arg(long)]
    pub lr_decay_steps: Option<u32>,
    /// Decay the learning rate in whole steps rather than smoothly.
    #[arg(long)]
    pub lr_staircase: bool,
    /// Near sampling bound [from bbox.txt, else the dataset's convention].
    #[arg(long)]
    pub near: Option<f32>,
    /// Far sampling bound [from bbox.txt, else the dataset's convention].
    #[arg(long)]
    pub far: Option<f32>,
    /// Draw a step's rays from one random training image or from all of them [single].
    #[arg(long, value_parser = ["single", "all"])]
    pub sample_from: Option<String>,
    /// Evaluate a held-out view (and checkpoint) every N steps [500; built-in scene: 100].
    #[arg(long)]
    pub eval_every: Option<u32>,
    /// Read the loss back every N steps [100; built-in scene: 25].
    #[arg(long)]
    pub log_every: Option<u32>,
    /// Skip scoring every held-out view at the end (for timing runs).
    #[arg(long)]
    pub no_final_eval: bool,
    /// Seed of the initial weights and of every random choice [0].
    #[arg(long)]
    pub seed: Option<u32>,
    /// Rays per GPU chunk of a step [chosen from the adapter's limits].
    #[arg(long)]
    pub chunk_rays: Option<u32>,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

/// The defaults: the seed's hyperparameters for datasets; for the built-in scene a smaller
/// network and batch that finish in minutes on a CPU rasterizer.
fn defaults(builtin: bool) -> (TrainConfig, Schedule) {
    let seed = TrainConfig::default();
    if builtin {
        (wgnerf::scene::training_config(), wgnerf::scene::schedule())
    } else {
        (
            seed,
            Schedule { steps: 50_000, eval_every: 500, log_every: 100, final_eval: true, max_seconds: None },
        )
    }
}

impl TrainArgs {
    /// Flags that change the mathematics (refused on --resume, which keeps the run's).
    fn math_flags(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        let mut check = |set: bool, name| {
            if set {
                v.push(name)
            }
        };
        check(self.batch_rays.is_some(), "--batch-rays");
        check(self.samples.is_some(), "--samples");
        check(self.pos_freqs.is_some(), "--pos-freqs");
        check(self.dir_freqs.is_some(), "--dir-freqs");
        check(self.hidden.is_some(), "--hidden");
        check(self.layers.is_some(), "--layers");
        check(self.skip.is_some(), "--skip");
        check(self.lr.is_some(), "--lr");
        check(self.lr_decay.is_some(), "--lr-decay");
        check(self.lr_decay_steps.is_some(), "--lr-decay-steps");
        check(self.lr_staircase, "--lr-staircase");
        check(self.near.is_some(), "--near");
        check(self.far.is_some(), "--far");
        check(self.sample_from.is_some(), "--sample-from");
        check(self.seed.is_some(), "--seed");
        check(self.chunk_rays.is_some(), "--chunk-rays");
        v
    }

    fn apply_math(&self, c: &mut TrainConfig) {
        let n = &mut c.net;
        macro_rules! set {
            ($($flag:ident => $dst:expr),* $(,)?) => { $( if let Some(v) = self.$flag { $dst = v; } )* };
        }
        set!(
            batch_rays => c.batch_rays, samples => c.samples, pos_freqs => n.pos_freqs,
            dir_freqs => n.dir_freqs, hidden => n.hidden, layers => n.layers, skip => n.skip,
            lr => c.lr, lr_decay => c.lr_decay, lr_decay_steps => c.lr_decay_steps,
            near => c.near, far => c.far, seed => c.seed, chunk_rays => c.chunk_rays,
        );
        c.lr_staircase |= self.lr_staircase;
        if let Some(f) = &self.sample_from {
            c.sample_from = if f == "all" { SampleFrom::All } else { SampleFrom::Single };
        }
    }

    fn apply_schedule(&self, rc: &mut RunConfig) {
        rc.steps = self.steps.unwrap_or(rc.steps);
        rc.eval_every = self.eval_every.unwrap_or(rc.eval_every);
        rc.log_every = self.log_every.unwrap_or(rc.log_every);
    }

    /// A new run's configuration (near and far NaN when the dataset decides them).
    fn new_run(&self) -> Result<RunConfig> {
        let data = self.data.source()?;
        let (mut train, s) = defaults(data.is_builtin());
        train.near = f32::NAN;
        train.far = f32::NAN;
        self.apply_math(&mut train);
        let mut rc = RunConfig {
            data,
            train,
            steps: s.steps,
            eval_every: s.eval_every,
            log_every: s.log_every,
            wgnerf_version: env!("CARGO_PKG_VERSION").into(),
        };
        self.apply_schedule(&mut rc);
        Ok(rc)
    }

    /// The run in --out, its schedule updated by the flags, and its checkpoint's state.
    fn resumed_run(&self, run: &RunFolder) -> Result<(RunConfig, TrainState)> {
        let mut rc = RunFolder::read_config(&run.dir)?;
        let flags = self.math_flags();
        if !flags.is_empty() {
            return Err(Error::config(format!(
                "--resume keeps the run's settings; drop {} (or train a new run)",
                flags.join(", ")
            )));
        }
        let ck = Checkpoint::load(&run.checkpoint_path())?;
        if ck.model != ModelConfig::Seed(rc.train.clone()) {
            return Err(Error::bad_file(
                run.checkpoint_path(),
                "checkpoint does not belong to this run's config.json",
            ));
        }
        if self.data.data.is_some() {
            rc.data = self.data.source()?;
        } else if self.data.format.is_some() {
            rc.data.format = self.data.source()?.format;
        }
        self.apply_schedule(&mut rc);
        eprintln!("resuming {} at step {}", run.dir.display(), ck.state.step);
        Ok((rc, ck.state))
    }
}

/// Writes the log, pictures and checkpoints as the loop reports, and drives the progress bar.
struct RunObserver<'a> {
    run: &'a RunFolder,
    bar: indicatif::ProgressBar,
    pending: Option<serde_json::Value>,
    near_far: (f32, f32),
    /// Set by Ctrl-C: the loop stops after the current step and the run is checkpointed.
    interrupted: Arc<AtomicBool>,
    /// The step of the checkpoint on disk, if there is one.
    saved_at: Option<u32>,
}

impl RunObserver<'_> {
    fn flush(&mut self) -> Result<()> {
        if let Some(record) = self.pending.take() {
            self.run.append_log(&record)?;
        }
        Ok(())
    }
}

impl Observer for RunObserver<'_> {
    fn stepped(&mut self, step: u32) {
        self.bar.set_position(step as u64);
    }

    fn should_stop(&mut self) -> bool {
        self.interrupted.load(Ordering::Relaxed)
    }

    fn logged(&mut self, e: &LogEvent) -> Result<()> {
        self.flush()?;
        let msg = format!("loss {:.5}  train {:.2} dB  {:.0} rays/s", e.loss, e.train_psnr, e.rays_per_s);
        // Without a terminal the bar is hidden: print the log point instead.
        if self.bar.is_hidden() {
            eprintln!("step {}/{}: {msg}", e.step, self.bar.length().unwrap_or(0));
        }
        self.bar.set_message(msg);
        self.pending = Some(serde_json::to_value(e).map_err(|e| Error::config(e.to_string()))?);
        Ok(())
    }

    fn evaluated(&mut self, e: &EvalEvent<'_>) -> Result<()> {
        if let Some(serde_json::Value::Object(m)) = &mut self.pending {
            m.insert("val_psnr".into(), json!(e.psnr));
            m.insert("val_view".into(), json!(e.view.name));
        }
        self.flush()?;
        let pred = picture::rgb_image(e.rendered);
        let depth = picture::depth_image(e.rendered, self.near_far.0, self.near_far.1);
        let mut panels = vec![pred];
        if let Some(img) = &e.view.image {
            panels.push(picture::target_image(img));
        }
        panels.push(depth);
        let refs: Vec<&picture::Rgb> = panels.iter().collect();
        let panel = picture::enlarge(&picture::side_by_side(&refs), 256);
        picture::save(&panel, &self.run.path(&format!("eval_{:06}.png", e.step)))?;
        let line = format!("step {}: {} {:.2} dB (held out)", e.step, e.view.name, e.psnr);
        if self.bar.is_hidden() {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
        Ok(())
    }

    fn checkpoint(&mut self, step: u32, learner: &mut dyn Learner) -> Result<()> {
        // A log point waiting for its evaluation is complete by now.
        self.flush()?;
        self.run.save_checkpoint(&learner.checkpoint()?)?;
        self.saved_at = Some(step);
        self.run.plot()
    }
}

pub fn run(args: TrainArgs) -> Result<()> {
    if args.gpu.handle_list() {
        return Ok(());
    }
    let run = RunFolder::create(&args.out)?;
    let (mut run_config, resumed) = if args.resume {
        let (rc, state) = args.resumed_run(&run)?;
        (rc, Some(state))
    } else if run.holds_run() && !args.overwrite {
        return Err(Error::config(format!(
            "{} already holds a run: continue it with --resume, or start over there with --overwrite",
            run.dir.display()
        )));
    } else {
        (args.new_run()?, None)
    };
    let dataset = run_config.data.load()?;
    let c = &mut run_config.train;
    if c.near.is_nan() {
        c.near = dataset.near;
    }
    if c.far.is_nan() {
        c.far = dataset.far;
    }
    c.validate()?;
    eprintln!(
        "{} training views, {} held-out; near {} far {} ({})",
        dataset.train.len(),
        dataset.val.len(),
        c.near,
        c.far,
        dataset.bounds_from
    );
    let resuming = resumed.is_some();
    let state = match resumed {
        Some(state) => state,
        None => TrainState::initial(c)?,
    };

    let ctx = args.gpu.open()?;
    let config = run_config.train.clone();
    let (cams, imgs) = dataset.training_views();
    let mut learner = SeedLearner::new(ctx.clone(), config.clone(), &cams, &imgs, &state)?;
    // The folder changes only once the run has all it needs: a failed start leaves it as it was.
    if resuming {
        // Records past the checkpoint are redone.
        run.truncate_log(state.step)?;
    } else {
        run.clear()?;
    }
    run.write_config(&run_config)?;
    let elapsed_before =
        run.read_log()?.last().and_then(|r| r.get("elapsed_s").and_then(|v| v.as_f64())).unwrap_or(0.0);
    let schedule = Schedule {
        steps: run_config.steps,
        eval_every: run_config.eval_every,
        log_every: run_config.log_every,
        final_eval: !args.no_final_eval,
        max_seconds: None,
    };
    let bar = progress_bar(
        schedule.steps as u64,
        "{elapsed_precise} [{bar:30}] step {pos}/{len} {msg} (eta {eta})",
    );
    bar.set_position(state.step as u64);
    let interrupted = Arc::new(AtomicBool::new(false));
    let flag = interrupted.clone();
    // Later Ctrl-Cs while stopping change nothing: the checkpoint is being written.
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed));
    let mut observer = RunObserver {
        run: &run,
        bar: bar.clone(),
        pending: None,
        near_far: (config.near, config.far),
        interrupted: interrupted.clone(),
        saved_at: resuming.then_some(state.step),
    };
    let summary = training::train(&mut learner, &dataset.val, &schedule, elapsed_before, &mut observer)?;
    observer.flush()?;
    bar.finish_and_clear();
    if observer.saved_at != Some(learner.step_count()) {
        run.save_checkpoint(&learner.checkpoint()?)?;
        run.plot()?;
    }
    if interrupted.load(Ordering::Relaxed) {
        println!(
            "interrupted at step {}: checkpointed; continue with --resume --out {}",
            learner.step_count(),
            run.dir.display()
        );
        return Ok(());
    }
    let train_psnr = summary.train_psnr.or_else(|| run.read_log().ok()?.last()?.get("train_psnr")?.as_f64());
    write_json(
        &run.path("summary.json"),
        &json!({
            "step": summary.step,
            "train_psnr": train_psnr,
            "val_psnr": summary.val_psnr,
            "seconds": summary.seconds,
            "val_views": summary.val_views,
            "adapter": ctx.adapter,
        }),
    )?;
    println!(
        "step {}: train {} dB, held-out {} dB over {} views, {:.1} s of training -> {}",
        summary.step,
        train_psnr.map_or("-".into(), |p| format!("{p:.2}")),
        summary.val_psnr.map_or("-".into(), |p| format!("{p:.2}")),
        summary.val_views.len(),
        summary.seconds,
        run.dir.display()
    );
    Ok(())
}
