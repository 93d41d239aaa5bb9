//! Whole ngp training steps on the GPU against the CPU reference step (`models::ngp::reference`),
//! resuming from a checkpoint, and the checkpoint's round trip into a renderable `Model`.

use std::path::Path;
use std::sync::Arc;

use wgnerf::camera::Camera;
use wgnerf::cpu::adam::State;
use wgnerf::cpu::occupancy::{bits as occupancy_bits, threshold};
use wgnerf::cpu::poses::{PoseRay, PoseSpace, PER_IMAGE};
use wgnerf::dataset::has_alpha;
use wgnerf::estimator::{visible_cells, SceneCube, UPDATE_EVERY};
use wgnerf::gpu::GpuContext;
use wgnerf::kernels::hash_grid::HashGridConfig;
use wgnerf::kernels::volume::Background;
use wgnerf::model::{Model, RenderOptions};
use wgnerf::models::learner::Learner;
use wgnerf::models::ngp::field::FieldLayout;
use wgnerf::models::ngp::learner::{NgpLearner, ADAPT_EVERY};
use wgnerf::models::ngp::reference::{occupancy_update, train_rays, train_step, Kink, NgpStep};
use wgnerf::models::ngp::{LossKind, NgpConfig};
use wgnerf::models::{Checkpoint, ModelConfig};
use wgnerf::state::{OccupancyState, TrainState};
use wgnerf_tests::{assert_close, context, norm_rel_err, rng, views};

fn tiny_config(seed: u32, cams: &[Camera]) -> NgpConfig {
    wgnerf_tests::with!(
        NgpConfig::default(),
        grid = wgnerf_tests::with!(
            HashGridConfig::default(),
            levels = 4,
            features = 2,
            log2_table = 10,
            base_resolution = 4,
            finest_resolution = 32,
        ),
        density_hidden = 16,
        colour_hidden = 16,
        occupancy_res = 16,
        // About 40 samples a ray: the initial 64 rays fit the step's samples.
        steps_per_diagonal = 64,
        samples_per_step = 2048,
        seed = seed,
        cube = Some(SceneCube::from_cameras(cams).unwrap()),
    )
}

fn initial(config: &NgpConfig) -> TrainState {
    let params = FieldLayout::new(config).unwrap().init_params(config.seed);
    let n = params.len();
    TrainState { step: 0, params, m: vec![0.0; n], v: vec![0.0; n] }
}

/// A learner from the initial state after `steps` steps.
fn trained(
    ctx: &Arc<GpuContext>,
    config: &NgpConfig,
    cams: &[Camera],
    refs: &[&[u8]],
    steps: u32,
) -> NgpLearner {
    let mut learner =
        NgpLearner::new(ctx.clone(), config.clone(), cams, refs, &initial(config), None).unwrap();
    for _ in 0..steps {
        learner.step().unwrap();
    }
    learner
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// Cells whose bit differs between `got` and `want` must lie at the threshold (within
/// `tol` relative: the density there is the reference's up to rounding), or be `parted`.
fn assert_bits(
    got: &[u32],
    want: &[u32],
    density: &[f32],
    thr: f32,
    tol: f32,
    parted: impl Fn(usize) -> bool,
) {
    for c in 0..density.len() {
        let (g, w) = (got[c / 32] >> (c % 32) & 1, want[c / 32] >> (c % 32) & 1);
        assert!(
            g == w || (density[c] - thr).abs() <= tol * thr || parted(c),
            "occupancy bit of cell {c}: GPU {g}, reference {w} (density {}, threshold {thr})",
            density[c]
        );
    }
}

/// The most units near a ReLU's kink a judged step may have: the GPU may take any subset of
/// them on the other side, and the test tries each subset with the reference (one flipped unit
/// moved the hash grid's gradient by 2e-3).
const MAX_KINKS: usize = 4;

/// What each checked step starts from: the views, and the parameters and warm occupancy grid
/// a few real steps produced.
#[derive(Clone, Copy)]
struct Warm<'a> {
    ctx: &'a Arc<GpuContext>,
    cams: &'a [Camera],
    refs: &'a [&'a [u8]],
    params: &'a [f32],
    occ: &'a OccupancyState,
}

/// The first of `steps` that `check_step` can judge, checked.
fn check_a_step(warm: Warm<'_>, config: &NgpConfig, steps: impl Iterator<Item = u32>) {
    let tried: Vec<u32> = steps.take(16).collect();
    let judged = tried.iter().find(|&&step| check_step(warm, config, step));
    assert!(judged.is_some(), "steps {tried:?} all put too many units at a ReLU's kink: a test of nothing");
}

/// One GPU step at `step` from the warm parameters (Adam's moments zero, so the hash grid's
/// gradient, which Adam zeroes after using it, reads off m) and grid, against the CPU.
/// False, after the checks of the grid, the rays and the loss, where more than `MAX_KINKS`
/// hidden units lie near their kink.
fn check_step(warm: Warm<'_>, config: &NgpConfig, step: u32) -> bool {
    let Warm { ctx, cams, refs, params, occ } = warm;
    let field = FieldLayout::new(config).unwrap();
    let n = params.len();
    let state = TrainState { step, params: params.to_vec(), m: vec![0.0; n], v: vec![0.0; n] };
    let mut learner = NgpLearner::new(ctx.clone(), config.clone(), cams, refs, &state, Some(occ)).unwrap();
    let updates = learner.sampler.grid.needs_update(step);
    // A first round of a few samples a ray: most rays go on into the second.
    learner.set_first_round_samples(Some(3));
    learner.step().unwrap();
    let batch = learner.last_batch().unwrap();
    let rest = learner.last_rest_batch().unwrap();
    assert!(rest.n_samples > batch.n_samples / 4, "{rest:?} of {batch:?} marched in the second round");
    let gpu_rays = learner.last_rays().unwrap();
    let loss = learner.last_loss().unwrap();
    let grad = learner.last_grad().unwrap();
    let after = learner.state().unwrap();
    let occ_after = learner.occupancy().unwrap();
    assert_eq!(after.step, step + 1);

    // The grid: unchanged, or the reference update of the old grid.
    if updates {
        let mask = visible_cells(cams, &config.cube.unwrap(), config.occupancy_res, config.contract);
        let prm = learner.sampler.grid.update_params(step, config.seed);
        let g = &learner.sampler.grid;
        // The thickness is instant-ngp's, over a 1024th of the diagonal, not over the march step.
        assert_eq!(prm.dt, config.cube.unwrap().dt(wgnerf::estimator::THICKNESS_STEPS));
        let (want, mean) = occupancy_update(&field, &f64s(params), &prm, &occ.density, &occ.bits, &mask);
        // exp(σ̂) of f32 MLP outputs: a few ulps of σ̂, relative.
        assert_close("occupancy density", &occ_after.density, &want, 1e-4, 1e-3);
        let gpu_mean = g.read_mean(learner.context()).unwrap();
        assert_close("occupancy mean", &[gpu_mean], &[mean], 1e-4, 0.0);
        let want_bits =
            occupancy_bits(&want.iter().map(|&d| d as f32).collect::<Vec<_>>(), threshold(mean as f32));
        assert_bits(&occ_after.bits, &want_bits, &occ_after.density, threshold(gpu_mean), 1e-3, |_| false);
        assert_ne!(occ_after.density, occ.density, "the update changed no cell");
    } else {
        assert_eq!(&occ_after, occ, "a step without an update changed the grid");
    }

    // Rays: the GPU's against the reference generator, then marched as the GPU saw them.
    assert_eq!(batch.n_rays, learner.n_rays());
    let (mut cpu_rays, targets) = train_rays(config, cams, refs, step, batch.n_rays);
    // With camera refinement the GPU's rays are moved by their images' corrections.
    if let Some(range) = field.params.range("poses") {
        let cube = config.cube.unwrap();
        let space =
            PoseSpace { lo: cube.lo.map(f64::from), size: cube.size as f64, contract: config.contract };
        let table = f64s(&params[range.span()]);
        for pair in cpu_rays.chunks_mut(2) {
            let v3 = |v: [f32; 4]| [0, 1, 2].map(|a| v[a] as f64);
            let ray = PoseRay { o: v3(pair[0]), d: v3(pair[1]), image: pair[1][3] as u32 };
            let moved = wgnerf::cpu::poses::correct(&space, &table, &ray);
            pair[0][..3].iter_mut().zip(moved.o).for_each(|(v, m)| *v = m as f32);
            pair[1][..3].iter_mut().zip(moved.d).for_each(|(v, m)| *v = m as f32);
        }
    }
    let flat = |v: &[[f32; 4]]| v.iter().flatten().map(|&x| x as f64).collect::<Vec<_>>();
    assert_close(
        "rays",
        &gpu_rays.iter().flatten().copied().collect::<Vec<_>>(),
        &flat(&cpu_rays),
        // As the seed's ray test: f32 rounding of the direction's components, judged against
        // a floor of 1% of their scale (a component near zero has no relative precision).
        1e-4,
        1e-2,
    );
    let capacity = learner.capacity();
    let background = config.training_background(refs.iter().any(|i| has_alpha(i)));
    let reference = |config: &NgpConfig, flipped: &[Kink]| {
        let mut cpu = State { step, params: f64s(params), m: vec![0.0; n], v: vec![0.0; n] };
        let want = train_step(
            config,
            &field,
            &gpu_rays,
            &targets,
            background,
            &occ_after.bits,
            capacity,
            flipped,
            &mut cpu,
        );
        (want.unwrap(), cpu)
    };
    let (mut want, mut cpu) = reference(config, &[]);
    assert_eq!(batch.n_samples, want.n_samples, "the march packed another sample set");
    // The field trained on the samples the rays visit (the gradient below tells whether they
    // were the right ones: the reference trains on all of them).
    let kept = learner.last_kept().unwrap();
    assert_eq!(kept.n_rays, batch.n_rays);
    // The sparsity prior's points follow the rays' kept samples.
    let rays_kept = kept.n_samples - config.sparsity_points();
    assert!(rays_kept <= batch.n_samples && rays_kept > 0, "{kept:?} of {batch:?} kept");
    assert!(want.n_samples > 1000, "only {} samples: a test of nothing", want.n_samples);
    // A sum of f32 partials (measured about 2e-7).
    assert_close("loss", &[loss as f32], &[want.loss], 1e-4, 0.0);
    if want.kinks.len() > MAX_KINKS {
        return false;
    }

    // The gradient: the MLPs' from the buffer, the hash grid's and the embeddings' from
    // m = (1 - beta1) g.
    let one_minus_b1 = 1.0 - config.beta1 as f32;
    let mut gpu_grad = grad.clone();
    let scattered =
        ["hash_grid", "appearance", "poses"].map(|name| field.params.range(name).map(|r| (name, r.span())));
    for (name, range) in scattered.into_iter().flatten() {
        assert!(grad[range.clone()].iter().all(|&g| g == 0.0), "Adam left the {name} gradient");
        for i in range {
            gpu_grad[i] = after.m[i] / one_minus_b1;
        }
    }
    // The hash grid's is scatter-added with float atomics (any order): f32 rounding of sums
    // over thousands of samples, about 1e-6 here, the MLPs' a few 1e-7.
    let errors = |want: &NgpStep| {
        ["hash_grid", "density_mlp", "colour_mlp", "appearance", "poses"]
            .into_iter()
            .filter_map(|name| {
                let r = field.params.range(name)?.span();
                Some((name, norm_rel_err(&gpu_grad[r.clone()], &want.grad[r])))
            })
            .collect::<Vec<_>>()
    };
    let worst = |want: &NgpStep| errors(want).iter().map(|e| e.1).fold(0.0, f64::max);
    // Judged against the reference that flips the subset of the kinks nearest to the GPU.
    let kinks = want.kinks.clone();
    for subset in 1..1u32 << kinks.len() {
        let flipped: Vec<Kink> =
            (0..kinks.len()).filter(|b| subset >> b & 1 == 1).map(|b| kinks[b]).collect();
        let other = reference(config, &flipped);
        if worst(&other.0) < worst(&want) {
            (want, cpu) = other;
        }
    }
    for (name, err) in errors(&want) {
        assert!(err < 1e-4, "{name}: gradient differs from the reference step: |dg|/|g| = {err:e}");
    }
    if config.sparsity_loss > 0.0 {
        // The prior weighs in: without it the reference's gradient is far from the GPU's.
        let plain = wgnerf_tests::with!(config.clone(), sparsity_loss = 0.0);
        let (without, _) = reference(&plain, &[]);
        let err = worst(&without);
        assert!(err > 1e-2, "the sparsity prior changed the gradient by only {err:e}");
    }

    // Adam divides by sqrt(v) + eps: from zero moments the update is lr times the gradient's
    // sign, so parameters whose gradient is tiny against the rounding are judged by m and v.
    let lr = config.lr_at(step);
    assert!(after.params.iter().all(|p| p.is_finite()), "updated parameters hold NaN or infinity");
    let g_rms = (want.grad.iter().map(|g| g * g).sum::<f64>() / n as f64).sqrt();
    let mut ambiguous = 0;
    for (i, g) in want.grad.iter().enumerate() {
        let (got, exp) = (after.params[i] as f64 - params[i] as f64, cpu.params[i] - params[i] as f64);
        if *g != 0.0 && g.abs() < 1e-4 * g_rms {
            ambiguous += 1;
            continue;
        }
        // Entries no sample touched (gradient exactly zero) must not move at all.
        assert!((got - exp).abs() <= 1e-3 * lr, "param {i}: update {got} vs reference {exp} (grad {g})");
    }
    // They are mostly hash entries that only samples behind a ray's termination touch: the
    // GPU drops those samples, the reference trains on them with tiny weights. Contracted rays
    // march on far beyond the cube, through many more such entries.
    let most = if config.contract { n / 4 } else { n / 20 };
    assert!(ambiguous < most, "{ambiguous} of {n} parameters with tiny gradients");
    assert_close("adam m", &after.m, &cpu.m, 1e-3, 0.1);
    // v holds g^2: the gradient's error doubled.
    assert_close("adam v", &after.v, &cpu.v, 2e-3, 0.1);
    true
}

/// A step without and one with an occupancy update, both at later step numbers (the learning
/// rate's decay and Adam's bias corrections matter; the first such step no sample puts at a
/// ReLU's kink), from a grid and parameters a few real steps produced.
#[test]
fn ngp_step_matches_reference() {
    let mut r = rng("ngp_step");
    let (cams, imgs) = views(&mut r, 5, 16, 12);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = tiny_config(r.next_u64() as u32, &cams);
    let ctx = context();
    let mut warm = trained(&ctx, &config, &cams, &refs, 2);
    let ck = warm.checkpoint().unwrap();
    drop(warm);
    let occ = ck.occupancy.unwrap();
    let w = Warm { ctx: &ctx, cams: &cams, refs: &refs, params: &ck.state.params, occ: &occ };
    let plain = || (7..).filter(|s| s % UPDATE_EVERY != 0);
    check_a_step(w, &config, plain());
    check_a_step(w, &config, (UPDATE_EVERY..).step_by(UPDATE_EVERY as usize));
    // Supersampled: 2 × 2 rays a pixel, the loss on their mean (the first step's 256 rays,
    // whole workgroups of pixels, need room for their samples).
    let ss =
        wgnerf_tests::with!(config.clone(), supersample = 2, samples_per_step = 4 * config.samples_per_step);
    check_a_step(w, &ss, plain());
    // With the distortion loss.
    let dist = wgnerf_tests::with!(config.clone(), distortion_loss = 0.05);
    check_a_step(w, &dist, plain());
    // With the sparsity prior, at a step with an update and one without.
    let sparse = wgnerf_tests::with!(config.clone(), sparsity_loss = 0.5);
    check_a_step(w, &sparse, plain());
    check_a_step(w, &sparse, (UPDATE_EVERY..).step_by(UPDATE_EVERY as usize));
    // Unbounded: the space beyond the cube contracted into the grids, at a step with an update
    // and one without (its rays march further: room for the kept samples of the first rays).
    let contracted =
        wgnerf_tests::with!(config.clone(), contract = true, samples_per_step = 4 * config.samples_per_step);
    check_a_step(w, &contracted, plain());
    check_a_step(w, &contracted, (UPDATE_EVERY..).step_by(UPDATE_EVERY as usize));
    // Opaque images train on the constant background, random background or not.
    let opaque: Vec<Vec<u8>> =
        imgs.iter().map(|i| i.chunks(4).flat_map(|p| [p[0], p[1], p[2], 255]).collect()).collect();
    let opaque_refs: Vec<&[u8]> = opaque.iter().map(|v| v.as_slice()).collect();
    assert!(config.random_background);
    assert_eq!(config.training_background(false), Background::Constant([config.background; 3]));
    let grey = wgnerf_tests::with!(config.clone(), background = 0.25);
    check_a_step(Warm { refs: &opaque_refs, ..w }, &grey, plain());
    // With appearance embeddings, from a state of their own (more parameters) that a few
    // steps moved off their zero start, at a step with an update and one without.
    let app = wgnerf_tests::with!(config.clone(), appearance = 8, appearance_images = cams.len() as u32);
    let ck = moved_off_zero(&ctx, &app, &cams, &refs, "appearance");
    let occ = ck.occupancy.unwrap();
    let w = Warm { params: &ck.state.params, occ: &occ, ..w };
    check_a_step(w, &app, plain());
    check_a_step(w, &app, (UPDATE_EVERY..).step_by(UPDATE_EVERY as usize));
    // With camera refinement, from corrections a few steps moved off zero, boxed and
    // contracted: the gradient goes on from the samples' positions to the corrections.
    for contract in [false, true] {
        let poses = wgnerf_tests::with!(
            config.clone(),
            camera_lr = 1e-2,
            appearance_images = cams.len() as u32,
            contract = contract,
            samples_per_step = 4 * config.samples_per_step
        );
        let ck = moved_off_zero(&ctx, &poses, &cams, &refs, "poses");
        let occ = ck.occupancy.unwrap();
        check_a_step(Warm { params: &ck.state.params, occ: &occ, ..w }, &poses, plain());
    }
}

/// The checkpoint of 3 steps of `config`, whose parameter range `range` (zero at the start)
/// they moved.
fn moved_off_zero(
    ctx: &Arc<GpuContext>,
    config: &NgpConfig,
    cams: &[Camera],
    refs: &[&[u8]],
    range: &str,
) -> Checkpoint {
    let ck = trained(ctx, config, cams, refs, 3).checkpoint().unwrap();
    let span = FieldLayout::new(config).unwrap().range(range).span();
    assert!(ck.state.params[span].iter().any(|&e| e != 0.0), "{range} never moved");
    ck
}

/// The reference step's gradient (its chain: hash grid, density MLP, the colour MLP's rows of
/// features, embeddings and harmonics, volume rendering with each loss term) against central
/// differences of its loss, in every parameter range, for each option the GPU step is held to
/// it in: the standard must itself be right. Samples are fixed (every cell occupied), so the
/// loss is smooth in the parameters off the ReLU kinks, which the check keeps clear of.
#[test]
fn ngp_reference_gradient_matches_finite_differences() {
    let mut r = rng("ngp_reference_fd");
    let (cams, imgs) = views(&mut r, 3, 16, 12);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let base = tiny_config(r.next_u64() as u32, &cams);
    let images = cams.len() as u32;
    let configs = [
        ("plain", base.clone()),
        ("supersampled", wgnerf_tests::with!(base.clone(), supersample = 2)),
        ("distortion", wgnerf_tests::with!(base.clone(), distortion_loss = 0.05)),
        ("sparsity", wgnerf_tests::with!(base.clone(), sparsity_loss = 0.5)),
        ("contracted", wgnerf_tests::with!(base.clone(), contract = true)),
        ("huber", wgnerf_tests::with!(base.clone(), loss = LossKind::Huber, huber_delta = 0.05)),
        ("appearance", wgnerf_tests::with!(base.clone(), appearance = 8, appearance_images = images)),
    ];
    for (name, config) in configs {
        let field = FieldLayout::new(&config).unwrap();
        let init = f64s(&field.init_params(config.seed));
        // Off their zero start: embeddings (else their rows are a point of symmetry) and the
        // hash grid's tiny entries, so every term weighs in; drawn again where a hidden unit
        // lies at its kink (a difference across it is no derivative).
        let mut draw = || {
            let mut params = init.clone();
            for range in ["appearance", "hash_grid"].iter().filter_map(|n| field.params.range(n)) {
                for p in &mut params[range.span()] {
                    *p = r.range(-0.05, 0.05);
                }
            }
            params
        };
        let step = 7;
        let (rays, targets) = train_rays(&config, &cams, &refs, step, 48);
        let bits = vec![u32::MAX; (config.occupancy_res as usize).pow(3).div_ceil(32)];
        let background = config.training_background(true);
        let n = init.len();
        let run = |p: &[f64]| {
            let mut s = State { step, params: p.to_vec(), m: vec![0.0; n], v: vec![0.0; n] };
            train_step(&config, &field, &rays, &targets, background, &bits, 1 << 20, &[], &mut s).unwrap()
        };
        let (params, at) = (0..10)
            .map(|_| {
                let params = draw();
                let at = run(&params);
                (params, at)
            })
            .find(|(_, at)| at.kinks.is_empty())
            .unwrap_or_else(|| panic!("{name}: units at their ReLU kinks in 10 draws"));
        assert!(at.n_samples > 500, "{name}: only {} samples", at.n_samples);
        let mut checked = 0;
        for range in &field.params.ranges {
            let span = range.span();
            // Judged on the range's own scale: another's larger gradients would pass anything.
            let scale = at.grad[span.clone()].iter().map(|g| g.abs()).fold(0.0, f64::max);
            // The largest gradients of the range, and a few drawn among the rest it moves.
            let mut moved: Vec<usize> = span.clone().filter(|&i| at.grad[i] != 0.0).collect();
            assert!(!moved.is_empty(), "{name}: no gradient in {}", range.name);
            moved.sort_by(|&a, &b| at.grad[b].abs().total_cmp(&at.grad[a].abs()));
            let mut picks: Vec<usize> = moved.iter().take(3).copied().collect();
            picks.extend((0..3).map(|_| moved[(r.next_u64() % moved.len() as u64) as usize]));
            for i in picks {
                let fd = wgnerf_tests::finite_diff(&params, i, 1e-7, |p| run(p).objective);
                let g = at.grad[i];
                // A wrong chain is off by its whole term; a difference may cross a kink a
                // little beyond the margin (1e-3 of it seen at a step of 1e-6), and carries
                // the loss's rounding over the step (about 1e-9).
                assert!(
                    (fd - g).abs() <= 1e-3 * fd.abs() + 1e-5 * scale,
                    "{name}: {} param {i}: backward {g:e} vs finite difference {fd:e}",
                    range.name
                );
                checked += 1;
            }
        }
        assert!(checked >= 18, "{name}: only {checked} checks");
    }
}

/// A frozen field (NeRF-W's held-out fit) trains its appearance embeddings alone: across an
/// occupancy update, every other parameter and the whole grid stay as they were.
#[test]
fn a_frozen_field_trains_only_its_embeddings() {
    let mut r = rng("ngp_frozen");
    let (cams, imgs) = views(&mut r, 3, 16, 12);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = tiny_config(r.next_u64() as u32, &cams);
    // Pose corrections stay too (a held-out view's camera is as given).
    let app =
        wgnerf_tests::with!(config, appearance = 8, appearance_images = cams.len() as u32, camera_lr = 1e-2);
    let ctx = context();
    let mut learner = trained(&ctx, &app, &cams, &refs, 3);
    let before = learner.checkpoint().unwrap();
    learner.freeze_field();
    // Steps 3..=UPDATE_EVERY: the last one would update the grid.
    for _ in 3..=UPDATE_EVERY {
        learner.step().unwrap();
    }
    let after = learner.checkpoint().unwrap();
    assert_eq!(after.state.step, UPDATE_EVERY + 1);
    let table = FieldLayout::new(&app).unwrap().range("appearance").span();
    let (p0, p1) = (&before.state.params, &after.state.params);
    let moved = (0..p0.len()).filter(|i| !table.contains(i) && p0[*i] != p1[*i]).count();
    assert_eq!(moved, 0, "{moved} parameters outside the embeddings moved");
    let changed = table.clone().filter(|&i| p0[i] != p1[i]).count();
    assert!(changed * 2 > table.len(), "only {changed} of {} embedding floats moved", table.len());
    assert!(p1[table].iter().all(|e| e.is_finite()), "non-finite embeddings");
    // The grid's cells stay; its measurement of the rays (`measured`) is the learner's own.
    let cells = |ck: &Checkpoint| ck.occupancy.as_ref().map(|o| (o.density.clone(), o.bits.clone()));
    assert!(cells(&after) == cells(&before), "the occupancy grid changed");
}

/// With `camera_lr`, every training image's pose correction trains (finite, its pads zero),
/// and a step's rays are its cameras' moved by the corrections as they stood at the step's
/// start (the reference generator's, through `cpu::poses::correct`); the library's corrected
/// cameras (`ModelConfig::camera_corrections`, `CameraCorrection::apply`) are the cameras
/// those moved rays leave from.
#[test]
fn camera_refinement_moves_the_rays_by_the_learned_corrections() {
    let mut r = rng("ngp_poses");
    let (cams, imgs) = views(&mut r, 3, 16, 12);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = tiny_config(r.next_u64() as u32, &cams);
    let c = wgnerf_tests::with!(config, camera_lr = 1e-2, appearance_images = cams.len() as u32);
    let poses = FieldLayout::new(&c).unwrap().range("poses").span();
    assert_eq!(poses.len(), PER_IMAGE * cams.len());
    let ctx = context();
    let steps = 6;
    let mut learner = trained(&ctx, &c, &cams, &refs, steps);
    let params = learner.checkpoint().unwrap().state.params;
    let table: Vec<f64> = params[poses].iter().map(|&v| v as f64).collect();
    for (j, e) in table.chunks(PER_IMAGE).enumerate() {
        assert!(e.iter().all(|v| v.is_finite()) && e[3] == 0.0 && e[7] == 0.0, "image {j}: {e:?}");
        // Adam's first step moves each entry by the learning rate (1e-2).
        let moved = e.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(moved > 2e-3, "image {j}'s correction hardly moved: {e:?}");
    }
    learner.step().unwrap();
    let n_rays = learner.last_batch().unwrap().n_rays;
    let gpu: Vec<f32> = learner.last_rays().unwrap().into_iter().flatten().collect();
    let (plain, _) = train_rays(&c, &cams, &refs, steps, n_rays);
    let cube = c.cube.unwrap();
    let space = PoseSpace { lo: cube.lo.map(|v| v as f64), size: cube.size as f64, contract: false };
    let corrections = ModelConfig::Ngp(c.clone()).camera_corrections(&params).unwrap();
    assert_eq!(corrections.len(), cams.len());
    let mut want = Vec::new();
    let mut shift = 0.0f64;
    for pair in plain.chunks(2) {
        let ray = PoseRay {
            o: [0, 1, 2].map(|a| pair[0][a] as f64),
            d: [0, 1, 2].map(|a| pair[1][a] as f64),
            image: pair[1][3] as u32,
        };
        let moved = wgnerf::cpu::poses::correct(&space, &table, &ray);
        // The same ray in the camera's own axes, before and after: one direction.
        let (was, now) =
            (&cams[ray.image as usize], corrections[ray.image as usize].apply(&cams[ray.image as usize]));
        let local = |cam: &Camera, d: [f64; 3]| cam.c2w.inverse().transform_vector3(d.into());
        let (before, after) = (local(was, ray.d), local(&now, moved.d));
        assert!(
            (after - before).length() <= 1e-9 * before.length(),
            "image {}: {after} against {before}",
            ray.image
        );
        let off = |o: [f64; 3], cam: &Camera| (wgnerf::glam::DVec3::from(o) - cam.origin()).length();
        assert!(off(ray.o, was) <= 1e-5 * space.size, "a ray leaves {:?}, not its camera's centre", ray.o);
        assert!(
            off(moved.o, &now) <= 1e-5 * space.size,
            "a moved ray leaves {:?}, not the corrected centre",
            moved.o
        );
        shift = shift.max((0..3).map(|a| (moved.o[a] - ray.o[a]).abs()).fold(0.0, f64::max));
        want.extend([moved.o[0], moved.o[1], moved.o[2], pair[0][3] as f64]);
        want.extend([moved.d[0], moved.d[1], moved.d[2], pair[1][3] as f64]);
    }
    assert!(shift > 1e-3 * space.size, "the corrections moved no origin by more than {shift}");
    // f32 rounding of the direction's components, against a floor of 1% of their scale.
    assert_close("corrected rays", &gpu, &want, 1e-4, 1e-2);
}

/// With `min_alpha`, the learner skips faint samples from its first measurement on, at the
/// threshold capped by the grid's mean density (read back with the batch records); without,
/// at none.
#[test]
fn faint_samples_are_skipped_at_the_grids_mean() {
    let mut r = rng("ngp_min_alpha");
    let (cams, imgs) = views(&mut r, 3, 16, 12);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = tiny_config(r.next_u64() as u32, &cams);
    let ctx = context();
    for min_alpha in [0.0, 0.5] {
        let c = wgnerf_tests::with!(config.clone(), contract = true, min_alpha = min_alpha);
        // Steps 0..ADAPT_EVERY: the grid updated at step 0 only.
        let mut learner = trained(&ctx, &c, &cams, &refs, ADAPT_EVERY);
        assert_eq!(learner.min_alpha(), 0.0, "skipping before the first measurement");
        let mean = learner.checkpoint().unwrap().occupancy.unwrap().mean_density();
        learner.step().unwrap();
        let got = learner.min_alpha();
        if min_alpha == 0.0 {
            assert_eq!(got, 0.0);
        } else {
            // The cap binds: no cell's density comes near 0.5.
            assert!(mean > 0.0 && mean < min_alpha, "grid mean {mean}");
            assert!((got / mean - 1.0).abs() < 1e-4, "skipping below {got}, the grid's mean {mean}");
        }
    }
}

/// |got - want| <= tol * (|want| + floor * rms(want)), as `assert_close` judges.
fn relative(want: &[f32], tol: f64, floor: f64) -> impl Fn(f32) -> f64 {
    let rms = (want.iter().map(|&x| (x as f64).powi(2)).sum::<f64>() / want.len() as f64).sqrt();
    move |w| tol * ((w as f64).abs() + floor * rms)
}

/// Every value finite, and at most a tenth beyond `tol(want)` of `want` (see the resume test).
fn assert_mostly_close(what: &str, got: &[f32], want: &[f32], tol: impl Fn(f32) -> f64) {
    assert_eq!(got.len(), want.len(), "{what}: length differs");
    assert!(got.iter().all(|g| g.is_finite()), "{what}: NaN or infinity");
    assert!(want.iter().all(|w| w.is_finite()), "{what}: NaN or infinity in the reference");
    let off: Vec<(usize, f32, f32)> = (0..got.len())
        .filter(|&i| (got[i] - want[i]).abs() as f64 > tol(want[i]))
        .map(|i| (i, got[i], want[i]))
        .collect();
    let shown = &off[..off.len().min(5)];
    assert!(off.len() * 10 <= got.len(), "{what}: {} of {} off: {shown:?}", off.len(), got.len());
}

fn occupied(bits: &[u32]) -> u32 {
    bits.iter().map(|w| w.count_ones()).sum()
}

/// `steps` straight against `steps / 2`, a checkpoint through bytes, a new learner, and the
/// rest. The split comes after a ray-count adaptation (step 16) and before the next (32): the
/// resumed learner draws the adapted count from the checkpoint, as the straight one does.
#[test]
fn ngp_resume_matches_uninterrupted() {
    let mut r = rng("ngp_resume");
    let (cams, imgs) = views(&mut r, 4, 16, 12);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = tiny_config(r.next_u64() as u32, &cams);
    let ctx = context();
    // 40 steps: occupancy updates at 0, 16 and 32, ray-count adaptations at 16 and 32.
    let steps = 40;
    let start = initial(&config);
    let mut straight = NgpLearner::new(ctx.clone(), config.clone(), &cams, &refs, &start, None).unwrap();
    for _ in 0..steps {
        straight.step().unwrap();
    }
    let mut first = NgpLearner::new(ctx.clone(), config.clone(), &cams, &refs, &start, None).unwrap();
    for _ in 0..steps / 2 {
        first.step().unwrap();
    }
    let bytes = first.checkpoint().unwrap().to_bytes().unwrap();
    let adapted = first.n_rays();
    drop(first);
    let mid = Checkpoint::from_bytes(&bytes, Path::new("resume.ckpt")).unwrap();
    let ModelConfig::Ngp(loaded) = &mid.model else { panic!("an ngp checkpoint loads as {:?}", mid.model) };
    assert_eq!(loaded, &config);
    assert_eq!(mid.state.step, steps / 2);
    let mut resumed =
        NgpLearner::new(ctx, loaded.clone(), &cams, &refs, &mid.state, mid.occupancy.as_ref()).unwrap();
    assert!(mid.occupancy.as_ref().unwrap().measured.is_some(), "no measurement in the checkpoint");
    assert_eq!(resumed.n_rays(), adapted, "the resumed learner's first rays");
    for _ in 0..steps / 2 {
        resumed.step().unwrap();
    }
    assert_eq!(resumed.n_rays(), straight.n_rays(), "the adapted ray count");
    let (a, b) = (resumed.state().unwrap(), straight.state().unwrap());
    assert_eq!(a.step, b.step);
    // Both runs execute the same kernels on the same inputs; only the hash grid's float-atomic
    // gradient sums may round in another order, a relative 1e-6 or so of a gradient per step,
    // which Adam turns into about that fraction of one step's update. Where a sum nearly
    // cancels, Adam (eps 1e-15) scales its rounding up to a sizeable part of lr; that entry
    // then moves the samples that read it, a ReLU near its kink may flip, and the runs part:
    // in one scene 6 runs of 30 had 61% of the 6448 parameters beyond 1e-3 lr, but 0.6%
    // beyond 0.1 lr (median 1.6e-3 lr), Adam's moments and the densities within the bars
    // below. A resume that lost state puts most values far off: Adam's moments or the seed
    // lost, 90-95% of the parameters beyond 0.1 lr (median about 1 lr); the occupancy grid
    // lost, 88% of the densities beyond 1%. So at most a tenth of each parameter range may
    // lie beyond those bars (25 runs today: none beyond them in 23, one value in 2).
    let (oa, ob) = (resumed.occupancy().unwrap(), straight.occupancy().unwrap());
    let lr = config.lr;
    // Range by range: a resume that lost one tensor's state fails in it.
    for range in &FieldLayout::new(&config).unwrap().params.ranges {
        let s = range.span();
        let what = |v: &str| format!("{} {v}", range.name);
        assert_mostly_close(&what("parameters"), &a.params[s.clone()], &b.params[s.clone()], |_| 0.1 * lr);
        assert_mostly_close(
            &what("adam m"),
            &a.m[s.clone()],
            &b.m[s.clone()],
            relative(&b.m[s.clone()], 0.1, 0.1),
        );
        assert_mostly_close(&what("adam v"), &a.v[s.clone()], &b.v[s.clone()], relative(&b.v[s], 0.2, 0.1));
    }
    // The densities come from the parameters at step 32.
    let density_tol = relative(&ob.density, 1e-2, 1e-3);
    let parted = |c: usize| (oa.density[c] - ob.density[c]).abs() as f64 > density_tol(ob.density[c]);
    assert_mostly_close("occupancy density", &oa.density, &ob.density, &density_tol);
    let thr = threshold(straight.sampler.grid.read_mean(straight.context()).unwrap());
    assert_bits(&oa.bits, &ob.bits, &ob.density, thr, 1e-3, parted);
    assert!(occupied(&ob.bits) > 0, "an empty grid");
}

/// A checkpoint saved and loaded is the same checkpoint, occupancy grid included, and the
/// `Model` loaded from it renders what the learner renders.
#[test]
fn ngp_checkpoint_round_trip() {
    let mut r = rng("ngp_checkpoint");
    let (cams, imgs) = views(&mut r, 3, 16, 12);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = tiny_config(r.next_u64() as u32, &cams);
    let ctx = context();
    let mut learner = trained(&ctx, &config, &cams, &refs, 3);
    let ck = learner.checkpoint().unwrap();
    let occ = ck.occupancy.as_ref().expect("an ngp checkpoint holds its occupancy grid");
    let cells = config.occupancy_res.pow(3) as usize;
    assert_eq!((occ.density.len(), occ.bits.len()), (cells, cells / 32));
    assert!(occupied(&occ.bits) > 0 && occ.density.iter().any(|&d| d > 0.0), "a grid never updated");
    let back = Checkpoint::from_bytes(&ck.to_bytes().unwrap(), Path::new("round-trip.ckpt")).unwrap();
    assert_eq!(back, ck, "the checkpoint changed through its bytes");

    let model = Model::from_checkpoint(ctx, &back, RenderOptions::default()).unwrap();
    let cam = &cams[r.next_u64() as usize % cams.len()];
    let view = model.render(cam).unwrap();
    let n = cam.pixels() as usize;
    assert_eq!((view.width, view.height), (cam.width, cam.height));
    assert_eq!((view.rgb.len(), view.opacity.len(), view.depth.len()), (n, n, n));
    let rgb: Vec<f32> = view.rgb.iter().flatten().copied().collect();
    assert!(rgb.iter().chain(&view.opacity).chain(&view.depth).all(|v| v.is_finite()), "non-finite pixels");
    assert!(view.opacity.iter().any(|&a| a > 0.0), "the model renders nothing");
    // The learner's own render of the same state: the same renderer on the same buffers.
    let want = wgnerf::Trainer::from_learner(Box::new(learner), 0.0).unwrap().render(cam).unwrap();
    let f = |v: &[f32]| f64s(v);
    assert_close("rgb", &rgb, &f(&want.rgb.iter().flatten().copied().collect::<Vec<_>>()), 1e-5, 1e-3);
    assert_close("opacity", &view.opacity, &f(&want.opacity), 1e-5, 1e-3);
    assert_close("depth", &view.depth, &f(&want.depth), 1e-5, 1e-3);
}

/// The defaults fitted to the images: the march step puts two samples in a pixel's footprint
/// and the finest hash level three cells, both at the cube's centre, and the levels keep
/// instant-ngp's spacing; images four times as wide get four times the resolution.
#[test]
fn defaults_follow_the_pixel_footprint() {
    let views = |w: u32| wgnerf::scene::builtin(wgnerf::scene::SceneViews::new(w, w, 8, 0, 0));
    let cams = |d: &wgnerf::Dataset| d.train.iter().map(|v| v.camera.clone()).collect::<Vec<_>>();
    let (small, large) = (views(64), views(256));
    let cube = wgnerf::estimator::SceneCube::for_data(small.scene_box, &cams(&small)).unwrap();
    // 64 pixels at a 40° field of view, the side 2 at distance 4: 44 pixels across.
    let pixels = 32.0 / 20f64.to_radians().tan() * cube.size as f64 / 4.0;
    assert_eq!(cube.footprint_resolution(&cams(&small)), ((3.0 * pixels).ceil() as u32).next_multiple_of(16));
    assert_eq!(
        cube.footprint_resolution(&cams(&large)),
        ((12.0 * pixels).ceil() as u32).next_multiple_of(16)
    );
    assert_eq!(cube.footprint_steps(&cams(&small)), 256, "at least 256");
    let want = ((2.0 * 3f64.sqrt() * 4.0 * pixels).ceil() as u32).next_multiple_of(64);
    assert_eq!(cube.footprint_steps(&cams(&large)), want);
    let grid = |finest| wgnerf_tests::with!(HashGridConfig::default(), finest_resolution = finest);
    assert_eq!(grid(2048).levels_for_spacing(), 16, "instant-ngp's own");
    assert_eq!(grid(256).levels_for_spacing(), 10);
    assert_eq!(grid(16).levels_for_spacing(), 1);
    let g = wgnerf_tests::with!(grid(256), levels = grid(256).levels_for_spacing());
    assert!(g.growth() <= (2048f64 / 16.0).powf(1.0 / 15.0) + 1e-12);
}

/// A supersampled model renders the same whatever its tiles: one pixel a tile (room for all
/// its rays) against 16 pixels a tile, whose rays (a few hundred samples each at this march
/// step through a young grid, against room for 64) are dropped and rendered again from the
/// list.
#[test]
fn supersampled_render_is_the_same_in_any_tiling() {
    let mut r = rng("ngp_supersampled_render");
    let (cams, imgs) = views(&mut r, 3, 16, 12);
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let config = wgnerf_tests::with!(
        tiny_config(r.next_u64() as u32, &cams),
        supersample = 2,
        steps_per_diagonal = 512,
        samples_per_step = 1 << 15,
    );
    let ctx = context();
    let mut learner = trained(&ctx, &config, &cams, &refs, 3);
    let ck = learner.checkpoint().unwrap();
    let sixteen_pixels = wgnerf_tests::with!(RenderOptions::default(), tile_rays = Some(64));
    let whole = Model::from_checkpoint(ctx.clone(), &ck, sixteen_pixels).unwrap();
    let one_pixel = wgnerf_tests::with!(RenderOptions::default(), tile_rays = Some(4));
    let tiled = Model::from_checkpoint(ctx, &ck, one_pixel).unwrap();
    let cam = &cams[r.next_u64() as usize % cams.len()];
    let (a, b) = (whole.render(cam).unwrap(), tiled.render(cam).unwrap());
    assert!(a.opacity.iter().any(|&o| o > 0.0), "the model renders nothing");
    let rgb = |v: &wgnerf::picture::RenderedView| v.rgb.iter().flatten().copied().collect::<Vec<f32>>();
    assert_close("rgb", &rgb(&a), &f64s(&rgb(&b)), 1e-6, 1e-3);
    assert_close("opacity", &a.opacity, &f64s(&b.opacity), 1e-6, 1e-3);
    assert_close("depth", &a.depth, &f64s(&b.depth), 1e-6, 1e-3);
}
