//! Whole training steps on the GPU against the CPU reference step, and resuming.

use wgnerf::cpu::adam::State;
use wgnerf::models::seed::config::{SampleFrom, TrainConfig};
use wgnerf::models::seed::learner::SeedTrainer;
use wgnerf::models::seed::network::NetConfig;
use wgnerf::models::seed::reference::train_step;
use wgnerf::state::TrainState;
use wgnerf::trainer::{EvalEvent, Observer, Schedule};
use wgnerf_tests::{assert_close, context, norm_rel_err, rng, views};

fn small_config(sample_from: SampleFrom, seed: u32) -> TrainConfig {
    wgnerf_tests::with!(
        TrainConfig::default(),
        net = wgnerf_tests::with!(
            NetConfig::default(),
            pos_freqs = 3,
            dir_freqs = 1,
            hidden = 32,
            layers = 3,
            skip = 1
        ),
        batch_rays = 190,
        samples = 16,
        chunk_rays = 64, // chunks of 64, 64 and 62 rays, so gradients accumulate across them
        sample_from = sample_from,
        seed = seed,
    )
}

/// Moves `state`'s parameters off the ReLU kinks of the step's samples: where a sample's
/// pre-activation lies within f32 rounding of zero, the GPU and the f64 reference may take
/// opposite sides, and that one sample's term then moves its unit's gradient and, through
/// the backward, every layer below (by a few percent of an element, in 1 step of 20). The
/// units' biases move by 1e-3 until no sample is that close (`train_step`'s `near_kinks`,
/// from `models::seed::reference::mlp::near_kinks`).
fn off_the_kinks(
    config: &TrainConfig,
    cams: &[wgnerf::camera::Camera],
    refs: &[&[u8]],
    state: &mut TrainState,
) {
    let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
    let net = config.net.layout().unwrap();
    for round in 0.. {
        let mut probe =
            State { step: state.step, params: f64s(&state.params), m: f64s(&state.m), v: f64s(&state.v) };
        let kinks = train_step(config, cams, refs, &mut probe).unwrap().near_kinks;
        let biases: Vec<usize> = net
            .layers
            .iter()
            .flat_map(|l| l.b_off as usize..(l.b_off + l.fan_out) as usize)
            .filter(|&i| kinks[i])
            .collect();
        if biases.is_empty() {
            return;
        }
        assert!(round < 10, "parameters still at a kink after {round} moves");
        for i in biases {
            state.params[i] += 1e-3;
        }
    }
}

fn check_step(sample_from: SampleFrom) {
    let mut r = rng("train_step");
    let (cams, imgs) = views(&mut r, 5, 16, 12);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = small_config(sample_from, r.next_u64() as u32);
    let mut state = config.initial_state().unwrap();
    state.step = 7; // a later step: the learning-rate schedule and bias corrections matter
    off_the_kinks(&config, &cams, &refs, &mut state);
    let mut trainer = SeedTrainer::new(context(), config.clone(), &cams, &refs, &state).unwrap();
    assert!(trainer.chunks().len() > 1);
    trainer.step().unwrap();
    let loss = trainer.last_loss().unwrap();
    let grad = trainer.last_grad().unwrap();
    let after = trainer.state().unwrap();

    let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
    let mut cpu = State { step: 7, params: f64s(&state.params), m: f64s(&state.m), v: f64s(&state.v) };
    let reference = train_step(&config, &cams, &refs, &mut cpu).unwrap();
    let want_grad = &reference.grad;
    assert_close("loss", &[loss as f32], &[reference.loss], 1e-4, 0.0);
    let err = norm_rel_err(&grad, want_grad);
    assert!(err < 1e-5, "gradient differs from the reference step: |dg|/|g| = {err:e}");
    assert_eq!(after.step, 8);
    // Adam divides by sqrt(v) + eps: where |g| is tiny the update hangs on the gradient's last
    // digits (and on eps), so those parameters are judged by m and v only.
    let g_rms = (want_grad.iter().map(|g| g * g).sum::<f64>() / want_grad.len() as f64).sqrt();
    let lr = config.lr_at(7);
    assert!(after.params.iter().all(|p| p.is_finite()), "updated parameters hold NaN or infinity");
    let mut ambiguous = 0;
    for (i, g) in want_grad.iter().enumerate() {
        let (got, want) =
            (after.params[i] as f64 - state.params[i] as f64, cpu.params[i] - state.params[i] as f64);
        if *g != 0.0 && g.abs() < 1e-3 * g_rms {
            ambiguous += 1;
            continue;
        }
        // Exactly zero gradients (dead ReLU units) must give exactly no update.
        assert!((got - want).abs() <= 1e-3 * lr, "param {i}: update {got} vs reference {want}");
    }
    assert!(ambiguous < want_grad.len() / 4, "{ambiguous} parameters with tiny gradients");
    // From zero moments m is (1 - beta1) g, and an element of g sums 3040 samples' terms that
    // may cancel: judged on the tensor's scale.
    assert_close("adam m", &after.m, &cpu.m, 2e-4, 1.0);
    // v holds g^2: the f32 gradient's error (summed over chunks and slices), doubled.
    assert_close("adam v", &after.v, &cpu.v, 1e-3, 0.1);
}

/// The reference step's gradient (the seed's own backward: its MLP and vanilla NeRF's
/// compositing) against central differences of its loss, off the ReLU kinks: the standard the
/// GPU step is held to must itself be right.
#[test]
fn reference_step_gradient_matches_finite_differences() {
    let mut r = rng("reference_step_fd");
    let (cams, imgs) = views(&mut r, 3, 12, 10);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = wgnerf_tests::with!(small_config(SampleFrom::All, r.next_u64() as u32), batch_rays = 40);
    let mut state = config.initial_state().unwrap();
    // Biases off zero, so that their gradients are checked at a generic point.
    let net = config.net.layout().unwrap();
    for l in &net.layers {
        for b in &mut state.params[l.b_off as usize..][..l.fan_out as usize] {
            *b = r.range(-0.2, 0.2) as f32;
        }
    }
    off_the_kinks(&config, &cams, &refs, &mut state);
    let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
    let run = |params: &[f64]| {
        let mut s = State { step: 0, params: params.to_vec(), m: f64s(&state.m), v: f64s(&state.v) };
        train_step(&config, &cams, &refs, &mut s).unwrap()
    };
    let params = f64s(&state.params);
    let grad = run(&params).grad;
    let scale = grad.iter().map(|g| g.abs()).fold(0.0, f64::max);
    let mut checked = 0;
    // Every layer's weights and biases, a few each.
    for l in &net.layers {
        for i in [l.w_off, l.w_off + l.fan_in * l.fan_out / 2, l.b_off, l.b_off + l.fan_out - 1] {
            let fd = wgnerf_tests::finite_diff(&params, i as usize, 1e-7, |p| run(p).loss);
            let g = grad[i as usize];
            assert!(
                (fd - g).abs() <= 1e-4 * fd.abs() + 1e-6 * scale,
                "{} param {i}: backward {g} vs finite difference {fd}",
                l.name
            );
            checked += 1;
        }
    }
    assert!(checked >= 28, "only {checked} checks ran");
}

#[test]
fn step_matches_reference_single_image() {
    check_step(SampleFrom::Single);
}

#[test]
fn step_matches_reference_all_images() {
    check_step(SampleFrom::All);
}

#[test]
fn resumed_run_equals_uninterrupted_run() {
    let mut r = rng("resume");
    let (cams, imgs) = views(&mut r, 4, 12, 10);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = small_config(SampleFrom::Single, r.next_u64() as u32);
    let ctx = context();
    let start = config.initial_state().unwrap();
    let mut straight = SeedTrainer::new(ctx.clone(), config.clone(), &cams, &refs, &start).unwrap();
    for _ in 0..4 {
        straight.step().unwrap();
    }
    let mut first = SeedTrainer::new(ctx.clone(), config.clone(), &cams, &refs, &start).unwrap();
    first.step().unwrap();
    first.step().unwrap();
    let mid = first.state().unwrap();
    drop(first);
    let mut resumed = SeedTrainer::new(ctx, config, &cams, &refs, &mid).unwrap();
    resumed.step().unwrap();
    resumed.step().unwrap();
    assert_eq!(resumed.state().unwrap(), straight.state().unwrap(), "resuming changes nothing");
}

/// Without held-out views the loop still checkpoints every `eval_every` steps.
#[test]
fn checkpoints_without_held_out_views() {
    struct Checkpoints(Vec<u32>);
    impl Observer for Checkpoints {
        fn evaluated(&mut self, e: &EvalEvent<'_>) -> wgnerf::Result<()> {
            panic!("evaluated {} with no held-out views", e.view.name)
        }
        fn checkpoint(&mut self, step: u32, _trainer: &mut wgnerf::Trainer) -> wgnerf::Result<()> {
            self.0.push(step);
            Ok(())
        }
    }
    let mut r = rng("checkpoints");
    let (cams, imgs) = views(&mut r, 3, 8, 6);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = small_config(SampleFrom::Single, r.next_u64() as u32);
    let ctx = context();
    let learner =
        SeedTrainer::new(ctx, config.clone(), &cams, &refs, &config.initial_state().unwrap()).unwrap();
    let schedule = wgnerf_tests::with!(
        Schedule::default(),
        steps = 5,
        eval_every = 2,
        log_every = 0,
        final_eval = true,
        max_seconds = None
    );
    let mut seen = Checkpoints(Vec::new());
    let summary = wgnerf::Trainer::from_learner(Box::new(learner), 0.0)
        .unwrap()
        .run(&schedule, &[], &mut seen)
        .unwrap();
    assert_eq!(seen.0, [2, 4]);
    assert_eq!(summary.step, 5);
    assert!(summary.val_psnr.is_none());
}

/// A seed model's view through the renderer of every model (bin midpoints, the seed field's
/// generated MLPs on parameters mapped from the network's order, volume rendering to the far
/// bin) against the seed's reference chain: rays, encoding, its MLP and compositing.
#[test]
fn seed_render_matches_reference() {
    use wgnerf::cpu::{composite, rays};
    use wgnerf::models::renderer::{RenderSettings, Renderer};
    use wgnerf::models::seed::field::SeedField;
    use wgnerf::models::seed::reference::{encode, mlp};
    let mut r = rng("seed_render");
    let (cams, _) = views(&mut r, 1, 13, 11);
    let config = small_config(SampleFrom::Single, r.next_u64() as u32);
    let net = config.net.layout().unwrap();
    // Biases off zero, so that every parameter's place is checked.
    let mut params = config.initial_state().unwrap().params;
    for l in &net.layers {
        for b in &mut params[l.b_off as usize..][..l.fan_out as usize] {
            *b = r.range(-0.3, 0.3) as f32;
        }
    }
    let smp = rays::Sampling {
        near: config.near as f64,
        far: config.far as f64,
        n_samples: config.samples,
        seed: 0,
        step: 0,
    };
    let rays = rays::eval_rays(&cams[0], &smp, 0, cams[0].pixels());
    let enc = encode::encode(&rays, &net);
    let forward = |params: &[f32]| {
        let p64: Vec<f64> = params.iter().map(|&p| p as f64).collect();
        mlp::forward(&net, &p64, &enc).1
    };
    // A density head dead at every sample renders only the background: its bias rises until
    // a tenth of the samples have density.
    let sigma_bias = net.layers.iter().find(|l| l.name == "sigma").expect("the density head").b_off as usize;
    let mut out = forward(&params);
    while out.iter().filter(|o| o[0] > 0.0).count() < out.len() / 10 {
        params[sigma_bias] += 0.25;
        out = forward(&params);
    }
    let ctx = context();
    // Tiles of 64 rays: the view takes three.
    let settings = wgnerf_tests::with!(RenderSettings::of(&config), tile_rays = 64);
    let renderer = Renderer::seed(ctx.clone(), &config, &settings).unwrap();
    let field = SeedField::new(&config.net).unwrap();
    let field_params = ctx.storage_init("field params", &field.from_net_params(&params).unwrap());
    let got = renderer
        .render(&field_params, None, &cams[0], &mut |_, _| std::ops::ControlFlow::Continue(()))
        .unwrap();

    let (colors, depths) = composite::forward(&rays, &out, config.background as f64);
    let want: Vec<f64> = colors.iter().flat_map(|c| *c).collect();
    let rgba: Vec<f32> = (0..got.rgb.len())
        .flat_map(|i| [got.rgb[i][0], got.rgb[i][1], got.rgb[i][2], got.opacity[i]])
        .collect();
    assert!(want.iter().step_by(4).any(|&v| v < 0.9), "the view is not all background");
    // Values near zero (a faint opacity, a dark channel) carry the f32 rounding of sums of
    // order one: judged against a hundredth of the view's scale.
    assert_close("rgb and opacity", &rgba, &want, 1e-4, 1e-2);
    assert_close("depth", &got.depth, &depths, 1e-4, 1e-2);

    // The map is a permutation: back and forth in either order changes nothing.
    let mapped = field.from_net_params(&params).unwrap();
    assert_eq!(field.to_net_params(&mapped), params, "network -> field -> network");
    let q: Vec<f32> = (0..mapped.len()).map(|i| i as f32).collect();
    assert_eq!(field.from_net_params(&field.to_net_params(&q)).unwrap(), q, "field -> network -> field");
}
