use wgnerf::cpu::volume::{self as reference, Samples, Stop, TrainSettings, DROPPED};
use wgnerf::kernels::dispatch_args::DispatchArgs;
use wgnerf::kernels::march::{RESUME_DONE, RESUME_PAUSED};
use wgnerf::kernels::visibility::min_tau;
use wgnerf::kernels::volume::{
    loss_slots, Activation, Background, Loss, RenderBuffers, RoundBuffers, TrainBuffers, Volume,
    VolumeConfig, TRAIN_MIN_TRANSMITTANCE,
};
use wgnerf::kernels::BatchGpu;
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{assert_close, assert_close_to_scale, ctx, rng, run};

const RENDER_MIN_TRANSMITTANCE: f64 = 1e-2;

/// A batch as the estimator packs it: rays in a random order over the samples, some dropped,
/// some empty, a few long (> 300 samples), many terminating early, and a few exp rays of one
/// sample past the derivative's clamp; `sub` consecutive rays a pixel.
struct Scene {
    act: Activation,
    sub: u32,
    ranges: Vec<[u32; 2]>,
    samples: Samples,
    /// Directions (unit) and positions, only carried along.
    u: Vec<[f64; 3]>,
    dirs: Vec<[f64; 3]>,
    /// Per pixel.
    targets: Vec<[f64; 4]>,
    norms: Vec<f64>,
    sigma_col: u32,
    geo_stride: u32,
    /// Rays whose sigma_hat lies past the clamp (no finite-difference check there).
    clamped: Vec<bool>,
}

fn f32r(v: f64) -> f64 {
    v as f32 as f64
}

/// Whether the transmittance before any sample of the ray comes within 2% of a threshold
/// (where f32 and f64 could terminate differently, or a finite difference flip it).
fn near_threshold(s: &Samples, act: Activation, idx: &[usize]) -> bool {
    let mut trans = 1.0f64;
    for &i in idx {
        for thr in [TRAIN_MIN_TRANSMITTANCE as f64, RENDER_MIN_TRANSMITTANCE] {
            if (trans.ln() - thr.ln()).abs() < 0.02 {
                return true;
            }
        }
        trans *= (-reference::density(act, s.sigma_hat[i]) * s.dt[i]).exp();
    }
    false
}

fn scene(
    r: &mut SplitMix64,
    act: Activation,
    sub: u32,
    n_rays: usize,
    sigma_col: u32,
    geo_stride: u32,
) -> Scene {
    assert_eq!(n_rays % sub as usize, 0);
    let mut rays: Vec<Samples> = Vec::new();
    let mut dropped = Vec::new();
    let mut clamped = Vec::new();
    for ray in 0..n_rays {
        let kind = r.next_u64() % 20;
        let count = match kind {
            _ if ray % 50 == 7 => 300 + (r.next_u64() % 120) as usize,
            0 => {
                dropped.push(true);
                rays.push(Samples::default());
                clamped.push(false);
                continue;
            }
            1 => 0,
            _ => 1 + (r.next_u64() % 40) as usize,
        };
        dropped.push(false);
        // Densities: empty, thin or opaque stretches; dt on instant-ngp's scale.
        let thick = r.range(0.0, 1.0) < 0.5;
        let clamp_ray = act == Activation::Exp && kind == 3 && ray % 50 != 7;
        clamped.push(clamp_ray);
        let n_here = if clamp_ray { 1 } else { count };
        loop {
            let mut s = Samples::default();
            let mut t = r.range(0.2, 2.0);
            for _ in 0..n_here {
                let dt = if clamp_ray { r.range(0.3, 2.0) * (-16.0f64).exp() } else { r.range(0.002, 0.04) };
                let sigma: f64 = match r.next_u64() % 4 {
                    0 => 0.0,
                    1 => r.range(0.1, 5.0),
                    2 => r.range(5.0, 50.0),
                    _ if thick => r.range(50.0, 600.0),
                    _ => r.range(1.0, 10.0),
                };
                let sh = match act {
                    _ if clamp_ray => r.range(15.5, 17.0),
                    Activation::Exp if sigma == 0.0 => r.range(-14.0, -6.0),
                    Activation::Exp => sigma.ln(),
                    Activation::Relu if sigma == 0.0 => r.range(-3.0, -0.01),
                    Activation::Relu => sigma,
                };
                s.t.push(f32r(t));
                s.dt.push(f32r(dt));
                s.sigma_hat.push(f32r(sh));
                s.rgb.push([0; 3].map(|_| f32r(r.range(0.02, 0.98))));
                t += dt;
            }
            let idx: Vec<usize> = (0..s.dt.len()).collect();
            if !near_threshold(&s, act, &idx) {
                rays.push(s);
                break;
            }
        }
    }
    // Pack the rays' samples in a random order, as the estimator's atomics would.
    let mut order: Vec<usize> = (0..n_rays).collect();
    for i in (1..n_rays).rev() {
        order.swap(i, (r.next_u64() % (i as u64 + 1)) as usize);
    }
    let mut samples = Samples::default();
    let mut ranges = vec![[DROPPED, 0]; n_rays];
    for &ray in &order {
        if dropped[ray] {
            continue;
        }
        let s = &rays[ray];
        ranges[ray] = [samples.dt.len() as u32, s.dt.len() as u32];
        samples.t.extend(&s.t);
        samples.dt.extend(&s.dt);
        samples.sigma_hat.extend(&s.sigma_hat);
        samples.rgb.extend(&s.rgb);
    }
    let n = samples.dt.len();
    let unit3 = |r: &mut SplitMix64| {
        let v = [0; 3].map(|_| r.range(-1.0, 1.0));
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-3);
        v.map(|x| f32r(x / l))
    };
    let u = (0..n).map(|_| [0; 3].map(|_| f32r(r.next_f64()))).collect();
    let dirs = (0..n).map(|_| unit3(r)).collect();
    let targets = (0..n_rays / sub as usize)
        .map(|_| {
            let a = match r.next_u64() % 3 {
                0 => 1.0,
                1 => 0.0,
                _ => r.next_f64(),
            };
            [f32r(r.next_f64()), f32r(r.next_f64()), f32r(r.next_f64()), f32r(a)]
        })
        .collect();
    let norms = (0..n_rays).map(|_| f32r(r.range(1.0, 1.6))).collect();
    Scene { act, sub, ranges, samples, u, dirs, targets, norms, sigma_col, geo_stride, clamped }
}

/// The scene's GPU buffers.
struct Buffers {
    batch: wgpu::Buffer,
    ranges: wgpu::Buffer,
    samples: wgpu::Buffer,
    geo: wgpu::Buffer,
    rgb: wgpu::Buffer,
    targets: wgpu::Buffer,
    rays: wgpu::Buffer,
}

fn upload(sc: &Scene, r: &mut SplitMix64) -> Buffers {
    let ctx = ctx();
    let n = sc.samples.dt.len();
    let s = &sc.samples;
    let packed: Vec<f32> = (0..n)
        .flat_map(|i| {
            let (u, d) = (sc.u[i], sc.dirs[i]);
            [u[0], u[1], u[2], s.t[i], d[0], d[1], d[2], s.dt[i]]
        })
        .map(|v| v as f32)
        .collect();
    // Columns other than sigma_hat hold noise, so a wrong column shows.
    let stride = sc.geo_stride as usize;
    let mut geo: Vec<f32> = (0..n * stride).map(|_| r.range(-20.0, 20.0) as f32).collect();
    for i in 0..n {
        geo[i * stride + sc.sigma_col as usize] = s.sigma_hat[i] as f32;
    }
    let rgb: Vec<f32> =
        s.rgb.iter().flat_map(|c| [c[0] as f32, c[1] as f32, c[2] as f32, f32::NAN]).collect();
    let targets: Vec<f32> = sc.targets.iter().flatten().map(|&v| v as f32).collect();
    let rays: Vec<f32> = sc
        .norms
        .iter()
        .flat_map(|&nd| [r.next_f64(), r.next_f64(), r.next_f64(), nd, 1.0, 0.0, 0.0, 0.0])
        .map(|v| v as f32)
        .collect();
    let batch = BatchGpu { n_rays: sc.ranges.len() as u32, n_samples: n as u32, n_points: 0, first_ray: 0 };
    Buffers {
        batch: ctx.storage_init("batch", &[batch]),
        ranges: ctx.storage_init("ray_ranges", &sc.ranges),
        samples: ctx.storage_init("samples", &packed),
        geo: ctx.storage_init("geo", &geo),
        rgb: ctx.storage_init("rgb", &rgb),
        targets: ctx.storage_init("targets", &targets),
        rays: ctx.storage_init("rays", &rays),
    }
}

fn config(sc: &Scene, loss: Loss, distortion: f32, loss_pixels: Option<u32>) -> VolumeConfig {
    VolumeConfig {
        activation: sc.act,
        loss,
        sigma_col: sc.sigma_col,
        geo_stride: sc.geo_stride,
        sub_rays: sc.sub,
        distortion,
        loss_pixels,
    }
}

/// Outputs of the training entry.
struct TrainOut {
    d_sigma: wgpu::Buffer,
    d_rgb: wgpu::Buffer,
    partials: wgpu::Buffer,
    used: wgpu::Buffer,
}

fn train_out(n_samples: usize, n_rays: usize) -> TrainOut {
    let ctx = ctx();
    TrainOut {
        d_sigma: ctx.storage("d_sigma", n_samples as u64 * 4),
        d_rgb: ctx.storage("d_rgb", n_samples as u64 * 16),
        // Spare slots past the batch's, as a larger earlier batch would leave.
        partials: ctx.storage("loss_partials", (loss_slots(n_rays as u32) + 3) as u64 * 4),
        used: ctx.storage("ray_used", n_rays as u64 * 4),
    }
}

fn bind_train(v: &Volume, b: &Buffers, o: &TrainOut) -> wgpu::BindGroup {
    v.bind_train(
        ctx(),
        &TrainBuffers {
            batch: &b.batch,
            ray_ranges: &b.ranges,
            samples: &b.samples,
            geo: &b.geo,
            rgb: &b.rgb,
            targets: &b.targets,
            d_sigma: &o.d_sigma,
            d_rgb: &o.d_rgb,
            loss_partials: &o.partials,
            ray_used: &o.used,
        },
    )
}

fn check_train(sc: &Scene, o: &TrainOut, want: &reference::Training, what: &str) {
    let ctx = ctx();
    let used: Vec<u32> = ctx.read_all(&o.used).unwrap();
    assert_eq!(used, want.used, "{what}: samples used per ray");
    let partials: Vec<f32> = ctx.read_all(&o.partials).unwrap();
    let slots = loss_slots(sc.ranges.len() as u32) as usize;
    assert!(partials[slots..].iter().all(|&p| p == 0.0), "{what}: spare slots {:?}", &partials[slots..]);
    let loss: f64 = partials.iter().map(|&p| p as f64).sum();
    assert_close(&format!("{what}: loss"), &[loss as f32], &[want.loss], 1e-4, 0.0);
    let d_sigma: Vec<f32> = ctx.read_all(&o.d_sigma).unwrap();
    // The behind-colour total - prefix and dL/dC's colour - target cancel, so each sample is
    // judged against the magnitude of its terms: f32 rounding reached 2.5e-7 of it over 240
    // random scenes, and 3e-6 of it passes (1e-4 of |want| + 3e-2 of the terms' magnitude).
    let floor: Vec<f64> = want.d_sigma_scale.iter().map(|s| s * 3e-2).collect();
    assert_close_to_scale(&format!("{what}: d_sigma"), &d_sigma, &want.d_sigma, 1e-4, &floor);
    let d_rgb: Vec<f32> = ctx.read_all::<f32>(&o.d_rgb).unwrap();
    let want_rgb: Vec<f64> = want.d_rgb.iter().flat_map(|g| [g[0], g[1], g[2], 0.0]).collect();
    let floor: Vec<f64> =
        want.d_rgb_scale.iter().flat_map(|g| [g[0], g[1], g[2], 0.0]).map(|s| s * 3e-2).collect();
    assert_close_to_scale(&format!("{what}: d_rgb"), &d_rgb, &want_rgb, 1e-4, &floor);
}

/// The reference backward against central differences of the reference forward and loss,
/// ray by ray (a sample only moves its own ray's loss).
fn check_finite_differences(sc: &Scene, set: &TrainSettings, want: &reference::Training) {
    let scale = want.d_sigma.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let mut s = sc.samples.clone();
    let mut checked = 0;
    for (ray, range) in sc.ranges.iter().enumerate() {
        if range[0] == DROPPED || sc.clamped[ray] {
            continue;
        }
        for i in (range[0]..range[0] + range[1]).map(|i| i as usize).step_by(3) {
            if set.activation == Activation::Relu && s.sigma_hat[i].abs() < 1e-3 {
                continue;
            }
            for c in 0..4 {
                let x = if c == 0 { s.sigma_hat[i] } else { s.rgb[i][c - 1] };
                let h = 1e-6 * if c == 0 { x.abs().max(1.0) } else { 1.0 };
                let mut at = |v: f64| {
                    if c == 0 {
                        s.sigma_hat[i] = v;
                    } else {
                        s.rgb[i][c - 1] = v;
                    }
                    reference::pixel_loss_of(&s, set, &sc.ranges, &sc.targets, ray / sc.sub as usize)
                };
                let fd = (at(x + h) - at(x - h)) / (2.0 * h);
                at(x);
                let g = if c == 0 { want.d_sigma[i] } else { want.d_rgb[i][c - 1] };
                assert!(
                    (fd - g).abs() <= 1e-4 * fd.abs() + 1e-7 * scale,
                    "ray {ray} sample {i} channel {c}: backward {g} vs finite difference {fd}"
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 200, "only {checked} finite-difference checks ran");
}

#[test]
fn training_matches_reference_and_finite_differences() {
    let ctx = ctx();
    let mut r = rng("volume train");
    // (activation, loss, random background, (sigma column, geo stride), rays a pixel,
    // distortion weight: on the scenes' t, about the photometric gradient's size)
    let combos = [
        (Activation::Exp, Loss::L2, true, (0, 32), 4, 0.3),
        (Activation::Exp, Loss::Huber { delta: 0.1 }, false, (2, 7), 1, 0.0),
        (Activation::Relu, Loss::L2, false, (2, 7), 1, 1.0),
        (Activation::Relu, Loss::Huber { delta: 0.05 }, true, (0, 32), 3, 0.3),
    ];
    for (i, &(act, loss, random, (col, stride), sub, distortion)) in combos.iter().enumerate() {
        let sc = scene(&mut r, act, sub, 156, col, stride);
        let long = sc.ranges.iter().filter(|g| g[0] != DROPPED && g[1] > 300).count();
        let bufs = upload(&sc, &mut r);
        let n = sc.samples.dt.len();
        let out = train_out(n, sc.ranges.len());
        // The seed's case: the batch is a chunk of a step, whose loss is a mean over all of it.
        let loss_pixels = (act == Activation::Relu && loss == Loss::L2).then_some(sc.ranges.len() as u32 * 3);
        let volume = Volume::new(ctx, &config(&sc, loss, distortion, loss_pixels), true).unwrap();
        let background = if random {
            Background::Random { seed: r.next_u64() as u32 }
        } else {
            Background::Constant([0; 3].map(|_| r.next_f64() as f32))
        };
        let step = (r.next_u64() % 100_000) as u32;
        volume.set_train(ctx, TRAIN_MIN_TRANSMITTANCE, background, step);
        let set = TrainSettings {
            activation: act,
            loss,
            min_transmittance: TRAIN_MIN_TRANSMITTANCE as f64,
            background,
            step,
            sub_rays: sub,
            distortion: distortion as f64,
            loss_pixels,
        };
        let want = reference::train(&sc.samples, &set, &sc.ranges, &sc.targets);
        let what = format!("{act:?} {loss:?} {background:?} {sub} rays a pixel, distortion {distortion}");
        if distortion > 0.0 {
            let without = reference::train(
                &sc.samples,
                &TrainSettings { distortion: 0.0, ..set },
                &sc.ranges,
                &sc.targets,
            );
            let moved = wgnerf_tests::norm_rel_err(&wgnerf_tests::as_f32(&without.d_sigma), &want.d_sigma);
            assert!(moved > 0.05, "{what}: the distortion loss moved d_sigma by only {moved:e}");
            assert_eq!(without.loss, want.loss, "{what}: the distortion loss is not in the loss slots");
        }
        let terminated = (0..sc.ranges.len()).filter(|&k| want.used[k] < sc.ranges[k][1]).count();
        assert!(long > 0 && terminated > 10, "{what}: {long} long rays, {terminated} terminated");

        let bind = bind_train(&volume, &bufs, &out);
        run(|pass| volume.record_train(pass, &bind, sc.ranges.len() as u32));
        check_train(&sc, &out, &want, &what);
        if i == 0 {
            // The same through the GPU-sized dispatch, into poisoned outputs.
            let args = DispatchArgs::new(ctx).unwrap();
            let args_bind = args.bind(ctx, &bufs.batch);
            for b in [&out.d_sigma, &out.d_rgb, &out.partials, &out.used] {
                ctx.poison(b);
            }
            run(|pass| {
                args.record(pass, &args_bind);
                volume.record_train_indirect(pass, &bind, &args);
            });
            check_train(&sc, &out, &want, &format!("{what} indirect"));
        }
        check_finite_differences(&sc, &set, &want);
    }
}

/// The shader's random background is `rng::background` bit for bit: empty rays show it, and
/// opaque targets set to the host's values leave exactly zero loss.
#[test]
fn random_background_matches_the_host_bit_for_bit() {
    let ctx = ctx();
    let mut r = rng("volume background");
    let n_rays = 200usize;
    let mut sc = scene(&mut r, Activation::Exp, 1, n_rays, 0, 32);
    sc.ranges = vec![[0, 0]; n_rays];
    let (seed, step) = (r.next_u64() as u32, (r.next_u64() % 1_000_000) as u32);
    sc.targets = (0..n_rays as u32)
        .map(|ray| {
            let c = wgnerf::rng::background(seed, step, ray);
            [c[0] as f64, c[1] as f64, c[2] as f64, 1.0]
        })
        .collect();
    let bufs = upload(&sc, &mut r);
    let out = train_out(sc.samples.dt.len(), n_rays);
    let volume = Volume::new(ctx, &config(&sc, Loss::L2, 0.0, None), true).unwrap();
    let bind = bind_train(&volume, &bufs, &out);
    let loss_at = |step: u32| -> Vec<f32> {
        volume.set_train(ctx, TRAIN_MIN_TRANSMITTANCE, Background::Random { seed }, step);
        ctx.poison(&out.partials);
        run(|pass| volume.record_train(pass, &bind, n_rays as u32));
        ctx.read_all(&out.partials).unwrap()
    };
    assert!(loss_at(step).iter().all(|&p| p == 0.0), "GPU background differs from rng::background");
    assert!(loss_at(step.wrapping_add(1)).iter().any(|&p| p > 0.0), "the background ignores the step");
}

#[test]
fn render_matches_reference() {
    let mut r = rng("volume render");
    for (sub, min_alpha) in [(1, 0.0), (4, 0.0), (1, 0.01)] {
        check_render(&mut r, sub, min_alpha);
    }
}

/// With `min_alpha`, samples fainter are empty space (checked to change the pixels).
fn check_render(r: &mut SplitMix64, sub: u32, min_alpha: f32) {
    let ctx = ctx();
    let act = if r.next_f64() < 0.5 { Activation::Exp } else { Activation::Relu };
    let sc = scene(r, act, sub, 172, 0, 32);
    let bufs = upload(&sc, r);
    let n_rays = sc.ranges.len();
    let n_pixels = n_rays / sub as usize;
    let color = ctx.storage("color", n_pixels as u64 * 16);
    let depth = ctx.storage("depth", n_pixels as u64 * 4);
    let volume = Volume::new(ctx, &config(&sc, Loss::L2, 0.0, None), false).unwrap();
    let bg = [0; 3].map(|_| r.next_f64() as f32);
    volume.set_render(ctx, RENDER_MIN_TRANSMITTANCE as f32, min_alpha, bg);
    let bind = volume.bind_render(
        ctx,
        &RenderBuffers {
            batch: &bufs.batch,
            ray_ranges: &bufs.ranges,
            samples: &bufs.samples,
            geo: &bufs.geo,
            rgb: &bufs.rgb,
            rays: &bufs.rays,
            color: &color,
            depth: &depth,
        },
    );
    let render = |min_alpha: f32| {
        let stop = Stop { min_transmittance: RENDER_MIN_TRANSMITTANCE, min_tau: min_tau(min_alpha) as f64 };
        let (c, d) = reference::render(&sc.samples, act, stop, bg.map(f64::from), &sc.ranges, &sc.norms, sub);
        (c.into_iter().flatten().collect::<Vec<f64>>(), d)
    };
    let (want_c, want_d) = render(min_alpha);
    if min_alpha > 0.0 {
        let changed = want_c.iter().zip(&render(0.0).0).filter(|(a, b)| (*a - *b).abs() > 1e-3).count();
        assert!(changed > want_c.len() / 100, "{changed} of {} channels changed by skipping", want_c.len());
    }
    let args = DispatchArgs::new(ctx).unwrap();
    let args_bind = args.bind(ctx, &bufs.batch);
    for indirect in [false, true] {
        ctx.poison(&color);
        ctx.poison(&depth);
        run(|pass| {
            if indirect {
                args.record(pass, &args_bind);
                volume.record_render_indirect(pass, &bind, &args);
            } else {
                volume.record_render(pass, &bind, n_rays as u32);
            }
        });
        let what = format!("{sub} rays a pixel, indirect {indirect}");
        assert_close(&format!("color, {what}"), &ctx.read_all::<f32>(&color).unwrap(), &want_c, 1e-3, 1e-3);
        assert_close(&format!("depth, {what}"), &ctx.read_all::<f32>(&depth).unwrap(), &want_d, 1e-3, 1e-3);
    }
}

/// Whether, going on from optical depth `optical` over the samples `idx`, the transmittance
/// comes within 2% of the render threshold before any sample or after the last (where f32 and
/// f64 could end the ray differently).
fn near_render_threshold(s: &Samples, act: Activation, idx: &[usize], mut optical: f64) -> bool {
    let near = |optical: f64| (optical + RENDER_MIN_TRANSMITTANCE.ln()).abs() < 0.02;
    for &i in idx {
        if near(optical) {
            return true;
        }
        if optical > -RENDER_MIN_TRANSMITTANCE.ln() {
            return false;
        }
        optical += reference::density(act, s.sigma_hat[i]) * s.dt[i];
    }
    near(optical)
}

/// A render's round: each ray's samples composited onto its march so far (`carry`) as the
/// reference does, the rays that turn opaque set done, the rest counted (a dropped ray waits,
/// a ray done without samples is left alone); then the finish makes the reference's pixels.
#[test]
fn render_rounds_match_reference() {
    let ctx = ctx();
    let mut r = rng("volume rounds");
    for sub in [1, 4] {
        let act = if r.next_f64() < 0.5 { Activation::Exp } else { Activation::Relu };
        let sc = scene(&mut r, act, sub, 172, 0, 32);
        let bufs = upload(&sc, &mut r);
        let n_rays = sc.ranges.len();
        // Marches so far of every kind: none, thin, near opaque; the entries the march left.
        let carry: Vec<reference::March> = sc
            .ranges
            .iter()
            .map(|range| {
                let idx: Vec<usize> =
                    (range[0]..range[0].wrapping_add(range[1])).map(|i| i as usize).collect();
                let idx = if range[0] == DROPPED { Vec::new() } else { idx };
                let optical = [0.0, f32r(r.range(0.0, 2.0)), f32r(r.range(3.0, 4.4))]
                    .into_iter()
                    .cycle()
                    .skip((r.next_u64() % 3) as usize)
                    .take(3)
                    .find(|&o| !near_render_threshold(&sc.samples, act, &idx, o))
                    .unwrap_or(0.0);
                let fg = [0; 3].map(|_| f32r(r.range(0.0, 0.5)));
                let trans = (-optical).exp();
                reference::March { fg, trans, depth_t: f32r(r.range(0.0, 3.0)), used: 0, optical }
            })
            .collect();
        let resume: Vec<[u32; 4]> = (0..n_rays)
            .map(|_| {
                let state = [0, RESUME_PAUSED, RESUME_DONE][(r.next_u64() % 3) as usize];
                [r.next_u64() as u32, r.next_u64() as u32, r.next_u64() as u32, state]
            })
            .collect();
        let carry_gpu: Vec<[f32; 4]> = carry
            .iter()
            .flat_map(|m| {
                [[m.fg[0], m.fg[1], m.fg[2], m.optical], [m.depth_t, 0.0, 0.0, 0.0]]
                    .map(|v| v.map(|x| x as f32))
            })
            .collect();
        let carry_buf = ctx.storage_init("carry", &carry_gpu);
        let resume_buf = ctx.storage_init("resume", &resume);
        let alive = ctx.storage_init("alive", &[0u32]);
        let color = ctx.storage("color", (n_rays / sub as usize) as u64 * 16);
        let depth = ctx.storage("depth", (n_rays / sub as usize) as u64 * 4);
        ctx.poison(&color);
        ctx.poison(&depth);
        let volume = Volume::new(ctx, &config(&sc, Loss::L2, 0.0, None), false).unwrap();
        let bg = [0; 3].map(|_| r.next_f64() as f32);
        // Faint samples skipped in one of the two.
        let min_alpha = if sub == 4 { 0.01 } else { 0.0 };
        volume.set_render(ctx, RENDER_MIN_TRANSMITTANCE as f32, min_alpha, bg);
        let rounds = volume.rounds(ctx).unwrap();
        let binds = rounds.bind(
            ctx,
            &RoundBuffers {
                batch: &bufs.batch,
                ray_ranges: &bufs.ranges,
                samples: &bufs.samples,
                geo: &bufs.geo,
                rgb: &bufs.rgb,
                carry: &carry_buf,
                resume: &resume_buf,
                alive: &alive,
                rays: &bufs.rays,
                color: &color,
                depth: &depth,
            },
        );
        run(|pass| rounds.record_round(pass, &binds, n_rays as u32));
        let (mut want_carry, mut want_resume) = (carry.clone(), resume.clone());
        let want_alive = reference::render_round(
            &sc.samples,
            act,
            Stop { min_transmittance: RENDER_MIN_TRANSMITTANCE, min_tau: min_tau(min_alpha) as f64 },
            &sc.ranges,
            &mut want_carry,
            &mut want_resume,
        );
        let what = format!("{sub} rays a pixel");
        assert_eq!(ctx.read_all::<[u32; 4]>(&resume_buf).unwrap(), want_resume, "resume entries, {what}");
        assert_eq!(ctx.read_all::<u32>(&alive).unwrap()[0], want_alive, "rays alive, {what}");
        let ended =
            (0..n_rays).filter(|&i| resume[i][3] != RESUME_DONE && want_resume[i][3] == RESUME_DONE).count();
        let waiting = (0..n_rays).filter(|&i| want_resume[i][3] != RESUME_DONE).count();
        assert!(ended > 5 && waiting > 5, "{ended} rays ended, {waiting} going on");
        let flat: Vec<f64> = want_carry
            .iter()
            .flat_map(|m| [m.fg[0], m.fg[1], m.fg[2], m.optical, m.depth_t, 0.0, 0.0, 0.0])
            .collect();
        let got: Vec<f32> = ctx.read_all(&carry_buf).unwrap();
        assert_close(&format!("carry, {what}"), &got, &flat, 1e-3, 1e-3);
        run(|pass| rounds.record_finish(pass, &binds, n_rays as u32));
        let (want_c, want_d) = reference::render_finish(&want_carry, bg.map(f64::from), &sc.norms, sub);
        let want_c: Vec<f64> = want_c.into_iter().flatten().collect();
        assert_close(&format!("color, {what}"), &ctx.read_all::<f32>(&color).unwrap(), &want_c, 1e-3, 1e-3);
        assert_close(&format!("depth, {what}"), &ctx.read_all::<f32>(&depth).unwrap(), &want_d, 1e-3, 1e-3);
    }
}
