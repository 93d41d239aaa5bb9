//! `train` with no arguments, through the library's loop: the built-in scene, its network and
//! its schedule reach 25 dB on the held-out views, checkpointing at every evaluation.

use std::sync::Arc;

use wgnerf::gpu::GpuContext;
use wgnerf::scene;
use wgnerf::trainer::{SeedLearner, TrainState};
use wgnerf::training::{self, EvalEvent, Learner, Observer};

#[derive(Default)]
struct Record {
    evaluated: Vec<(u32, f64)>,
    checkpoints: Vec<u32>,
}

impl Observer for Record {
    fn evaluated(&mut self, e: &EvalEvent<'_>) -> wgnerf::Result<()> {
        self.evaluated.push((e.step, e.psnr));
        Ok(())
    }
    fn checkpoint(&mut self, step: u32, learner: &mut dyn Learner) -> wgnerf::Result<()> {
        assert_eq!(learner.checkpoint()?.state.step, step);
        self.checkpoints.push(step);
        Ok(())
    }
}

#[test]
fn default_builtin_run_reaches_25_db_held_out() {
    let ctx = Arc::new(GpuContext::new(None).unwrap_or_else(|e| panic!("GPU tests need an adapter: {e}")));
    let data = scene::builtin(Default::default());
    let config = scene::training_config();
    let schedule = scene::schedule();
    let (cams, imgs) = data.training_views();
    let mut learner =
        SeedLearner::new(ctx, config.clone(), &cams, &imgs, &TrainState::initial(&config).unwrap()).unwrap();
    let mut record = Record::default();
    let summary = training::train(&mut learner, &data.val, &schedule, 0.0, &mut record).unwrap();
    let val = summary.val_psnr.expect("held-out views have images");
    eprintln!("held-out PSNR after {} steps: {val:.2} dB ({:?})", summary.step, summary.val_views);
    assert_eq!(summary.step, schedule.steps);
    assert_eq!(summary.val_views.len(), data.val.len(), "every held-out view scored");
    assert_eq!(record.checkpoints, [100, 200, 300]);
    assert_eq!(record.evaluated.iter().map(|e| e.0).collect::<Vec<_>>(), [100, 200, 300]);
    assert!(val >= 25.0, "held-out PSNR {val:.2} dB < 25 dB");
}
