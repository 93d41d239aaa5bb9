//! NeRF-W's held-out protocol (`appearance_fit`): on the built-in scene photographed at two
//! exposures, a held-out view taken darker than both is scored on its right half with the
//! training images' mean embedding and with one fitted to its left half.

use wgnerf::appearance_fit::{fit_appearance, right_half_psnr};
use wgnerf::dataset::{Image, View};
use wgnerf::models::ngp::learner::NgpLearner;
use wgnerf::scene::{self, SceneViews};
use wgnerf::{Checkpoint, Model, ModelConfig, RenderOptions, Trainer};
use wgnerf_tests::{context, rng};

/// `image` with its colour scaled by `exposure` (alpha kept).
fn exposed(image: &Image, exposure: f64) -> Image {
    let rgba = image
        .rgba
        .chunks(4)
        .flat_map(|p| {
            let c = |v: u8| (v as f64 * exposure).round().min(255.0) as u8;
            [c(p[0]), c(p[1]), c(p[2]), p[3]]
        })
        .collect();
    Image { rgba, ..image.clone() }
}

fn render(ck: &Checkpoint, view: &View) -> wgnerf::RenderedView {
    Model::from_checkpoint(context(), ck, RenderOptions::default()).unwrap().render(&view.camera).unwrap()
}

#[test]
fn a_fitted_embedding_scores_the_held_half_better_than_the_mean() {
    let mut r = rng("appearance_fit");
    let mut data = scene::builtin(SceneViews::new(48, 48, 24, 1, 0));
    // Every other training image at 0.7 of the full exposure.
    for (i, v) in data.train.iter_mut().enumerate() {
        let e = if i % 2 == 0 { 1.0 } else { 0.7 };
        v.image = v.image.as_ref().map(|i| exposed(i, e));
    }
    let mut config = scene::ngp_config();
    (config.samples_per_step, config.occupancy_res, config.seed) = (8192, 32, r.next_u64() as u32);
    config.appearance = 8;
    config.fit_to(&data).unwrap();
    let (cams, imgs) = data.training_views();
    let state = ModelConfig::Ngp(config.clone()).initial_state().unwrap();
    let learner = NgpLearner::new(context(), config, &cams, &imgs, &state, None).unwrap();
    let mut trainer = Trainer::from_learner(Box::new(learner), 0.0).unwrap();
    for _ in 0..200 {
        trainer.step().unwrap();
    }
    let ck = trainer.checkpoint().unwrap();
    let val = &data.val[0];
    let dark = View { image: val.image.as_ref().map(|i| exposed(i, 0.5)), ..val.clone() };
    let truth = dark.image.as_ref().unwrap();

    // No steps: the mean embedding, rendered as the model renders it.
    let (mean, unfitted) = (
        render(&ck, &dark),
        render(&fit_appearance(context(), &ck, &dark, 0, &mut |_, _| {}).unwrap(), &dark),
    );
    let diffs: Vec<f32> =
        mean.rgb.iter().flatten().zip(unfitted.rgb.iter().flatten()).map(|(a, b)| (a - b).abs()).collect();
    // NaN fails, where a max over the differences would drop it.
    let off = diffs.iter().position(|d| d.is_nan() || *d > 1e-4);
    assert!(
        off.is_none(),
        "with no steps the render differs from the mean embedding's: {:?}",
        off.map(|i| diffs[i])
    );

    let mut heard = Vec::new();
    let fitted = fit_appearance(context(), &ck, &dark, 60, &mut |done, of| heard.push((done, of))).unwrap();
    assert_eq!(heard, (1..=60).map(|d| (d, 60)).collect::<Vec<_>>());
    let ModelConfig::Ngp(c) = &fitted.model else { panic!("an ngp model") };
    assert_eq!(c.appearance_images, 1);
    let (m, f) =
        (right_half_psnr(&mean, truth).unwrap(), right_half_psnr(&render(&fitted, &dark), truth).unwrap());
    eprintln!("right half: mean embedding {m:.2} dB, fitted {f:.2} dB");
    assert!(m.is_finite() && f.is_finite());
    // Measured over 16 seeds: the mean 21.0-22.9 dB, the fitted 23.4-27.7, gains 1.4-6.3 dB;
    // an embedding that did not fit leaves the gain near 0.
    assert!(f >= m + 1.0, "the fitted embedding scores {f:.2} dB, the mean {m:.2} dB");
}

/// A model without embeddings, a view without an image and the seed model are refused in a
/// line that says why.
#[test]
fn what_cannot_be_fitted_is_refused() {
    let data = scene::builtin(SceneViews::new(16, 16, 4, 1, 0));
    let mut config = scene::ngp_config();
    config.fit_to(&data).unwrap();
    let state = ModelConfig::Ngp(config.clone()).initial_state().unwrap();
    let plain = Checkpoint { model: ModelConfig::Ngp(config.clone()), state, occupancy: None, seconds: None };
    let err = fit_appearance(context(), &plain, &data.val[0], 1, &mut |_, _| {}).expect_err("refused");
    assert!(err.to_string().contains("no appearance embeddings"), "{err}");
    config.appearance = 8;
    let state = ModelConfig::Ngp(config.clone()).initial_state().unwrap();
    let app = Checkpoint { model: ModelConfig::Ngp(config), state, occupancy: None, seconds: None };
    let no_image = View { image: None, ..data.val[0].clone() };
    let err = fit_appearance(context(), &app, &no_image, 1, &mut |_, _| {}).expect_err("refused");
    assert!(err.to_string().contains("no image"), "{err}");
    let seed = ModelConfig::Seed(wgnerf::TrainConfig::default());
    let state = seed.initial_state().unwrap();
    let seed_ck = Checkpoint { model: seed, state, occupancy: None, seconds: None };
    let err = fit_appearance(context(), &seed_ck, &no_image, 1, &mut |_, _| {}).expect_err("refused");
    assert!(err.to_string().contains("ngp model"), "{err}");
}
