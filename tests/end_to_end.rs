//! Training the built-in scene through the library's loop: the default model (ngp) reaches a
//! held-out PSNR in a budget sized for CI on slow CPU rasterizers, checkpointing at every
//! evaluation; the seed model's default run (300 steps, 25 dB) is kept as an ignored test.

use std::sync::Arc;

use wgnerf::gpu::GpuContext;
use wgnerf::ngp::trainer::NgpLearner;
use wgnerf::scene::{self, SceneViews};
use wgnerf::trainer::{SeedLearner, TrainState};
use wgnerf::training::{self, EvalEvent, Learner, Observer, Schedule};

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
        let ck = learner.checkpoint()?;
        assert_eq!(ck.state.step, step);
        assert!(ck.occupancy.is_some() == matches!(ck.model, wgnerf::model::ModelConfig::Ngp(_)));
        self.checkpoints.push(step);
        Ok(())
    }
}

fn context() -> Arc<GpuContext> {
    Arc::new(GpuContext::new(None).unwrap_or_else(|e| panic!("GPU tests need an adapter: {e}")))
}

/// The ngp model on a smaller copy of the built-in scene (48×48 views), 8192 samples a step
/// and an occupancy grid of 32³ cells (its updates would otherwise cost more than training).
#[test]
fn ngp_builtin_run_reaches_23_db_held_out() {
    let data = scene::builtin(wgnerf_tests::with!(
        SceneViews::default(),
        width = 48,
        height = 48,
        train = 40,
        val = 3,
        test = 0
    ));
    let (cams, imgs) = data.training_views();
    let mut config = scene::ngp_config();
    config.samples_per_step = 8192;
    config.occupancy_res = 32;
    // Fitted to the views as `train` fits a new run: finest level, levels and march step.
    config.fit_to(&data).unwrap();
    let model = wgnerf::model::ModelConfig::Ngp(config.clone());
    let state = model.initial_state().unwrap();
    let mut learner = NgpLearner::new(context(), config, &cams, &imgs, &state, None).unwrap();
    let schedule = wgnerf_tests::with!(
        Schedule::default(),
        steps = 240,
        eval_every = 80,
        log_every = 40,
        final_eval = true,
        max_seconds = None
    );
    let mut record = Record::default();
    let summary = training::train(&mut learner, &data.val, &schedule, 0.0, &mut record).unwrap();
    let val = summary.val_psnr.expect("held-out views have images");
    eprintln!("ngp held-out PSNR after {} steps: {val:.2} dB ({:?})", summary.step, summary.val_views);
    assert_eq!(summary.step, schedule.steps);
    assert_eq!(summary.val_views.len(), data.val.len(), "every held-out view scored");
    assert_eq!(record.checkpoints, [80, 160, 240]);
    // 24.1 dB measured (seed 0; the hash grid's float atomics make it vary a little).
    assert!(val >= 23.0, "held-out PSNR {val:.2} dB < 23 dB");
}

/// `train --model seed` on the built-in scene: its network and its 300-step schedule reach
/// 25 dB. About 3½ minutes on a fast 2-core host, an hour on the slowest CI hosts, hence
/// ignored: `cargo test --release -p wgnerf-tests --test end_to_end -- --ignored`.
#[test]
#[ignore]
fn seed_builtin_run_reaches_25_db_held_out() {
    let data = scene::builtin(Default::default());
    let config = scene::training_config();
    let schedule = scene::schedule();
    let (cams, imgs) = data.training_views();
    let mut learner =
        SeedLearner::new(context(), config.clone(), &cams, &imgs, &TrainState::initial(&config).unwrap())
            .unwrap();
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
