//! `bench`: per-pass times of a training step (timestamp queries where the adapter has
//! them, else submit-and-wait), whole-step throughput, render rays/s, and the FLOP rates of
//! the fused MLP kernels against the yardstick matmul on the same adapter.

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use serde_json::json;
use wgnerf::kernels::matmul::Matmul;
use wgnerf::models::renderer::{RenderSettings, Renderer};
use wgnerf::models::seed::config::TrainConfig;
use wgnerf::models::seed::field::SeedField;
use wgnerf::models::seed::learner::SeedTrainer;
use wgnerf::models::seed::network::NetConfig;
use wgnerf::profile::PassTimer;
use wgnerf::scene::{self, SceneViews};
use wgnerf::{Error, Result};

use crate::{write_json, GpuArgs};

#[derive(Parser, Debug, Clone)]
#[command(name = "bench", version, about = "Benchmark wgnerf's passes on an adapter.")]
pub struct BenchArgs {
    /// Which model's step to time: the seed's (the flags below) or the ngp model's.
    #[arg(long, default_value = "seed", value_parser = ["seed", "ngp"])]
    pub model: String,
    /// ngp: samples a step trains on.
    #[arg(long, default_value_t = 1 << 16)]
    pub samples_per_step: u32,
    /// ngp: untimed steps first, so that the occupancy grid has emptied as in training.
    #[arg(long, default_value_t = 64)]
    pub ngp_warmup_steps: u32,
    /// ngp: time the step on this dataset with the model `train` would give it (default: the
    /// built-in scene with its settings).
    #[arg(long, value_name = "DIR", conflicts_with = "checkpoint")]
    pub data: Option<PathBuf>,
    /// ngp: time the step of a trained run (its folder), on its data, from its checkpoint's
    /// parameters and occupancy grid: a step as late in training is, not as at its start.
    #[arg(long, value_name = "RUN_DIR")]
    pub checkpoint: Option<PathBuf>,
    /// ngp: samples a ray in the first of a step's two rounds of marching, fixed [twice the
    /// kept samples a ray at the last measurement].
    #[arg(long, value_name = "N")]
    pub first_round_samples: Option<u32>,
    /// ngp: the alpha below which samples are empty space [the run's, else the model's].
    #[arg(long, value_name = "ALPHA")]
    pub min_alpha: Option<f32>,
    /// Rays per step (the seed model's defaults, here and below).
    #[arg(long, default_value_t = TrainConfig::default().batch_rays)]
    pub batch_rays: u32,
    /// Samples per ray.
    #[arg(long, default_value_t = TrainConfig::default().samples)]
    pub samples: u32,
    #[arg(long, default_value_t = NetConfig::default().hidden)]
    pub hidden: u32,
    #[arg(long, default_value_t = NetConfig::default().layers)]
    pub layers: u32,
    #[arg(long, default_value_t = NetConfig::default().skip)]
    pub skip: u32,
    #[arg(long, default_value_t = NetConfig::default().pos_freqs)]
    pub pos_freqs: u32,
    #[arg(long, default_value_t = NetConfig::default().dir_freqs)]
    pub dir_freqs: u32,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// Untimed repetitions first (the first dispatch compiles the kernels).
    #[arg(long, default_value_t = 1)]
    pub warmup: usize,
    #[arg(long, value_name = "N", help = format!(
        "seed: side of the square view whose render is timed [{DEFAULT_RENDER_SIZE}] (the ngp benchmark \
         renders its first training view)"
    ))]
    pub render_size: Option<u32>,
    /// Rows of the yardstick matmul (columns and depth are --hidden).
    #[arg(long, default_value_t = 65536)]
    pub matmul_rows: u32,
    /// Write the results as JSON here too (a new file, or one an earlier bench wrote).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Time the yardstick matmul only (it tells how fast the host is), for either model: no
    /// training step, no render.
    #[arg(long)]
    pub kernels_only: bool,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

/// The seed benchmark's render side without --render-size.
const DEFAULT_RENDER_SIZE: u32 = 100;

/// The mark a `--json` report carries, so that a later bench writes over its own reports only.
const WRITTEN_BY: &str = "wgnerf bench";

/// Refuses a `--json` path holding a file an earlier bench did not write (or a link), before
/// anything is measured.
fn refuse_foreign_json(path: &std::path::Path) -> Result<()> {
    crate::refuse_link(path, "bench")?;
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    if !parent.is_dir() {
        return Err(Error::bad_file(path, "--json: its folder does not exist"));
    }
    if path.is_dir() {
        return Err(Error::bad_file(path, "--json names a folder, not a file"));
    }
    if !path.exists() {
        return Ok(());
    }
    let ours = wgnerf::io::read_regular_to_string(path, wgnerf::io::MAX_TEXT, "--json")
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .is_some_and(|v| v.get("written_by").and_then(|w| w.as_str()) == Some(WRITTEN_BY));
    if !ours {
        return Err(Error::bad_file(
            path,
            "--json names a file bench did not write; it is kept (name a new file)",
        ));
    }
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// FLOPs per sample of the three MLP passes: forward, backward data gradients (only the
/// inputs that need them) and weight gradients.
/// FLOPs a sample costs in each of the seed field's MLP passes, by pass name: the forward's
/// and the weight gradients' (one multiply-add per weight each), and the backward's, which
/// gives the input gradient of the first `n_dx` inputs only (the colour MLP's features, none
/// of the density MLP's encoding; nor of the skip layer's).
fn mlp_flops(field: &SeedField) -> Vec<(&'static str, f64)> {
    let backward = |spec: &wgnerf::kernels::fused_mlp::spec::MlpSpec, n_dx: u32| -> f64 {
        let rows =
            |l: usize, s: &wgnerf::kernels::fused_mlp::spec::LayerShape| if l == 0 { n_dx } else { s.n_prev };
        spec.layers().iter().enumerate().map(|(l, s)| 2.0 * rows(l, s) as f64 * s.fan_out as f64).sum()
    };
    let (d, c) = (&field.density, &field.colour);
    vec![
        ("density_mlp", d.forward_flops() as f64),
        ("colour_mlp", c.forward_flops() as f64),
        ("colour_backward", backward(c, field.net.config.hidden)),
        ("colour_weight_grad", c.forward_flops() as f64),
        ("density_backward", backward(d, 0)),
        ("density_weight_grad", d.forward_flops() as f64),
    ]
}

fn matmul_rate(ctx: &wgnerf::gpu::GpuContext, n: u32, k: u32, reps: usize, warmup: usize) -> Result<f64> {
    let mm = Matmul::new(ctx, n, k, k)?;
    let x = ctx.storage("matmul x", n as u64 * k as u64 * 4);
    let w = ctx.storage_init("matmul w", &vec![0.01f32; (k * k) as usize]);
    let y = ctx.storage("matmul y", n as u64 * k as u64 * 4);
    ctx.queue.write_buffer(&x, 0, bytemuck::cast_slice(&vec![0.5f32; (n * k) as usize]));
    let bind = mm.bind(ctx, &x, &w, &y);
    let mut timer = PassTimer::new(ctx, 1);
    let mut times = Vec::new();
    for rep in 0..warmup + reps {
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        let t0 = Instant::now();
        {
            let timestamp_writes = timer.as_mut().map(|t| t.next("matmul"));
            let mut pass =
                encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes });
            mm.record(&mut pass, &bind);
        }
        if let Some(t) = &timer {
            t.resolve(&mut encoder);
        }
        ctx.queue.submit([encoder.finish()]);
        ctx.wait()?;
        let wall = t0.elapsed().as_secs_f64();
        let dt = match timer.as_mut() {
            Some(t) => t.read(ctx)?[0].1,
            None => wall,
        };
        if rep >= warmup {
            times.push(dt);
        }
    }
    Ok(2.0 * n as f64 * k as f64 * k as f64 / median(times) / 1e9)
}

pub fn run(args: BenchArgs) -> Result<()> {
    if args.gpu.handle_list() {
        return Ok(());
    }
    // Nothing to keep: a signal ends the benchmark at once.
    let _signals = crate::signals::Signals::install_immediate("nothing was measured to the end")?;
    if args.reps == 0 || args.reps > 10_000 {
        return Err(Error::config(format!("--reps {} must be between 1 and 10000", args.reps)));
    }
    if args.warmup > 10_000 {
        return Err(Error::config(format!("--warmup {} must be at most 10000", args.warmup)));
    }
    if args.matmul_rows == 0 || args.matmul_rows > 1 << 20 {
        return Err(Error::config(format!(
            "--matmul-rows {} must be between 1 and 1048576",
            args.matmul_rows
        )));
    }
    // The render's own check (memory::check_render_size) then bounds it by host memory.
    if let Some(side) = args.render_size.filter(|&s| s == 0 || s > 16384) {
        return Err(Error::config(format!("--render-size {side} must be between 1 and 16384")));
    }
    if args.model == "ngp" && args.render_size.is_some() {
        return Err(Error::config(
            "--render-size applies to --model seed (the ngp benchmark renders its first training view)",
        ));
    }
    if let Some(path) = &args.json {
        refuse_foreign_json(path)?;
    }
    let ctx = args.gpu.open()?;
    if args.model == "ngp" && !args.kernels_only {
        return ngp(&args, ctx);
    }
    let mut net = NetConfig::default();
    net.pos_freqs = args.pos_freqs;
    net.dir_freqs = args.dir_freqs;
    net.hidden = args.hidden;
    net.layers = args.layers;
    net.skip = args.skip;
    let mut config = TrainConfig::default();
    config.net = net;
    config.batch_rays = args.batch_rays;
    config.samples = args.samples;
    config.near = scene::NEAR;
    config.far = scene::FAR;
    config.validate()?;
    let field = SeedField::new(&net)?;
    let timing = if ctx.has_timestamps() { "timestamp queries" } else { "submit and wait" };
    eprintln!("timing by {timing}");

    let yard = matmul_rate(&ctx, args.matmul_rows, args.hidden, args.reps, args.warmup)?;
    eprintln!("yardstick matmul {}x{}x{}: {yard:.2} GFLOP/s", args.matmul_rows, args.hidden, args.hidden);

    let samples = args.batch_rays as f64 * args.samples as f64;
    let mut report = json!({
        "written_by": WRITTEN_BY,
        "adapter": ctx.adapter,
        "timing": timing,
        "config": config,
        "samples_per_step": samples,
        "yardstick": {"rows": args.matmul_rows, "k": args.hidden, "m": args.hidden, "gflops": yard},
    });
    if !args.kernels_only {
        let views = scene::builtin(SceneViews::new(100, 100, 8, 1, 0));
        let (cams, imgs) = views.training_views();
        let mut trainer =
            SeedTrainer::new(ctx.clone(), config.clone(), &cams, &imgs, &config.initial_state()?)?;
        let n_passes = trainer.chunks().len() as u32 * 10 + 1;
        let mut timer = PassTimer::new(&ctx, n_passes);
        let mut per_pass: Vec<(&'static str, Vec<f64>)> = Vec::new();
        for rep in 0..args.warmup + args.reps {
            eprintln!("timed step {}/{}", rep + 1, args.warmup + args.reps);
            let times = trainer.timed_step(timer.as_mut())?;
            if rep >= args.warmup {
                for (name, dt) in times {
                    match per_pass.iter_mut().find(|p| p.0 == name) {
                        Some(p) => p.1.push(dt),
                        None => per_pass.push((name, vec![dt])),
                    }
                }
            }
        }
        let mut step_wall = Vec::new();
        for rep in 0..args.reps {
            eprintln!("whole step {}/{}", rep + 1, args.reps);
            let t0 = Instant::now();
            trainer.step()?;
            trainer.finish()?;
            step_wall.push(t0.elapsed().as_secs_f64());
        }
        let step_wall = median(step_wall);
        let passes: Vec<(&str, f64)> = per_pass.into_iter().map(|(n, v)| (n, median(v))).collect();
        let step_sum: f64 = passes.iter().map(|p| p.1).sum();
        // GFLOP/s of each MLP pass.
        let rates: Vec<(&str, f64)> = mlp_flops(&field)
            .into_iter()
            .filter_map(|(name, flops)| {
                passes.iter().find(|p| p.0 == name).map(|p| (name, flops * samples / p.1 / 1e9))
            })
            .collect();
        let rate = |name: &str| rates.iter().find(|r| r.0 == name).map(|r| r.1);

        let side = args.render_size.unwrap_or(DEFAULT_RENDER_SIZE);
        let cam = views.train[0].camera.resized(side, side);
        // The training integral (samples, bounds, background 1) in default-sized tiles.
        let renderer = Renderer::seed(ctx.clone(), &config, &RenderSettings::of(&config))?;
        let mut render_times = Vec::new();
        for rep in 0..args.warmup + args.reps.min(3) {
            let t0 = Instant::now();
            renderer.render(trainer.params(), None, &cam, &mut |_, _| std::ops::ControlFlow::Continue(()))?;
            if rep >= args.warmup {
                render_times.push(t0.elapsed().as_secs_f64());
            }
        }
        let render_rays = (side * side) as f64 / median(render_times);

        println!("adapter: {}  ({timing})", ctx.adapter);
        println!(
            "config: {} rays x {} samples, {}x{} MLP (skip {}), encoding {}/{}; {} chunk(s)",
            args.batch_rays,
            args.samples,
            args.layers,
            args.hidden,
            args.skip,
            args.pos_freqs,
            args.dir_freqs,
            trainer.chunks().len()
        );
        println!("{:<20} {:>10} {:>7} {:>10}", "pass", "ms", "share", "GFLOP/s");
        for (name, dt) in &passes {
            let g = rate(name);
            println!(
                "{name:<20} {:>10.2} {:>6.1}% {:>10}",
                dt * 1e3,
                100.0 * dt / step_sum,
                g.map_or(String::new(), |g| format!("{g:.2}"))
            );
        }
        println!("{:<20} {:>10.2}", "step (sum of passes)", step_sum * 1e3);
        println!("{:<20} {:>10.2}", "step (wall)", step_wall * 1e3);
        println!(
            "train: {:.0} samples/s, {:.0} rays/s",
            samples / step_wall,
            args.batch_rays as f64 / step_wall
        );
        println!("render {side}x{side}: {render_rays:.0} rays/s");
        println!("yardstick matmul: {yard:.2} GFLOP/s");
        for (name, g) in &rates {
            println!("{name}: {:.0}% of the yardstick", 100.0 * g / yard);
        }
        let obj = report.as_object_mut().expect("object");
        obj.insert(
            "passes".into(),
            json!(passes
                .iter()
                .map(|(n, t)| json!({"pass": n, "ms": t * 1e3, "share": t / step_sum}))
                .collect::<Vec<_>>()),
        );
        obj.insert("chunks".into(), json!(trainer.chunks().len()));
        obj.insert("step_ms_sum".into(), json!(step_sum * 1e3));
        obj.insert("step_ms_wall".into(), json!(step_wall * 1e3));
        obj.insert("train_samples_per_s".into(), json!(samples / step_wall));
        obj.insert("train_rays_per_s".into(), json!(args.batch_rays as f64 / step_wall));
        obj.insert("render".into(), json!({"width": side, "height": side, "rays_per_s": render_rays}));
        let mut gflops: serde_json::Map<String, serde_json::Value> =
            rates.iter().map(|(n, g)| (n.to_string(), json!(g))).collect();
        gflops.insert("yardstick".into(), json!(yard));
        obj.insert("gflops".into(), json!(gflops));
    } else {
        println!("adapter: {}  ({timing})", ctx.adapter);
        println!("yardstick matmul: {yard:.2} GFLOP/s");
    }
    if let Some(path) = &args.json {
        write_report(path, &report)?;
    }
    Ok(())
}

/// Writes a `--json` report, after checking again that no other file took its place while
/// bench measured.
fn write_report(path: &std::path::Path, report: &serde_json::Value) -> Result<()> {
    refuse_foreign_json(path)?;
    write_json(path, report)
}

/// The ngp model's step on the built-in scene at 100×100: every pass by timestamp queries
/// (median over `--reps` steps after `--ngp-warmup-steps`), its samples/s, the whole step's
/// wall time and a render's rays/s.
fn ngp(args: &BenchArgs, ctx: std::sync::Arc<wgnerf::gpu::GpuContext>) -> Result<()> {
    use wgnerf::models::learner::Learner;
    use wgnerf::models::ngp::learner::{NgpLearner, NgpPass};
    let (mut learner, cam) = match &args.checkpoint {
        Some(run) => {
            let ck = wgnerf::Checkpoint::load(
                &crate::run_folder::RunFolder { dir: run.clone() }.checkpoint_or_explain()?,
            )?;
            let wgnerf::models::ModelConfig::Ngp(mut config) = ck.model else {
                return Err(Error::config(format!("--checkpoint {}: not an ngp run", run.display())));
            };
            let views = crate::run_folder::RunFolder::read_config(run)?.data.load()?;
            let (cams, imgs) = views.training_views();
            config.samples_per_step = args.samples_per_step;
            config.min_alpha = args.min_alpha.unwrap_or(config.min_alpha);
            config.validate()?;
            let cam = cams[0].clone();
            (NgpLearner::new(ctx.clone(), config, &cams, &imgs, &ck.state, ck.occupancy.as_ref())?, cam)
        }
        None => {
            let (views, mut config) = match &args.data {
                Some(dir) => {
                    // Its samples a step are the flag's, set below.
                    let mut c = wgnerf::models::ngp::NgpConfig::default();
                    c.fit_adapter(&ctx.adapter);
                    (wgnerf::dataset::Dataset::load(dir)?, c)
                }
                None => (scene::builtin(SceneViews::new(100, 100, 16, 1, 0)), scene::ngp_config()),
            };
            let (cams, imgs) = views.training_views();
            config.samples_per_step = args.samples_per_step;
            config.fit_to(&views)?;
            config.min_alpha = args.min_alpha.unwrap_or(config.min_alpha);
            config.validate()?;
            let model = wgnerf::models::ModelConfig::Ngp(config.clone());
            let cam = cams[0].clone();
            (NgpLearner::new(ctx.clone(), config, &cams, &imgs, &model.initial_state()?, None)?, cam)
        }
    };
    let mut timer = PassTimer::new(&ctx, NgpPass::ALL.len() as u32).ok_or_else(|| {
        Error::config("the ngp benchmark needs timestamp queries, which this adapter lacks")
    })?;
    learner.set_first_round_samples(args.first_round_samples);
    eprintln!("{} untimed steps", args.ngp_warmup_steps);
    for _ in 0..args.ngp_warmup_steps {
        learner.step()?;
    }
    let mut per_pass: Vec<(&'static str, Vec<f64>)> =
        NgpPass::ALL.iter().map(|p| (p.name(), Vec::new())).collect();
    let (mut marched, mut rests, mut samples, mut rays) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for rep in 0..args.reps {
        eprintln!("timed step {}/{}", rep + 1, args.reps);
        let (times, batch) = learner.timed_step(&mut timer)?;
        for ((_, v), (_, t)) in per_pass.iter_mut().zip(times) {
            v.push(t);
        }
        marched.push(batch.n_samples as f64);
        rests.push(learner.last_rest_batch()?.n_samples as f64);
        samples.push(learner.last_kept()?.n_samples as f64);
        rays.push(batch.n_rays as f64);
    }
    let mut wall = Vec::new();
    for _ in 0..args.reps {
        let t0 = Instant::now();
        learner.step()?;
        learner.finish()?;
        wall.push(t0.elapsed().as_secs_f64());
    }
    let (m, rest, n, r, wall) = (median(marched), median(rests), median(samples), median(rays), median(wall));
    // (name, seconds, samples/s) per pass, the rate over the samples it runs on: a round's
    // marched ones up to the visibility pass (both rounds' there), the kept ones after.
    let passes: Vec<(&str, f64, f64)> = NgpPass::ALL
        .iter()
        .zip(per_pass)
        .map(|(p, (name, v))| {
            let t = median(v);
            let over = match p {
                _ if p.on_kept_samples() => n,
                NgpPass::MarchRest | NgpPass::RestDensity => rest,
                NgpPass::March | NgpPass::DispatchArgs | NgpPass::MarchedDensity | NgpPass::EndOpaque => {
                    m - rest
                }
                _ => m,
            };
            (name, t, over / t.max(1e-12))
        })
        .collect();
    let sum: f64 = passes.iter().map(|p| p.1).sum();
    let t0 = Instant::now();
    let mut trainer = wgnerf::Trainer::from_learner(Box::new(learner), 0.0)?;
    let view = trainer.render(&cam)?;
    let render_s = t0.elapsed().as_secs_f64();
    println!("adapter: {}  (timestamp queries)", ctx.adapter);
    println!(
        "ngp step: {r:.0} rays, {m:.0} marched samples ({:.1} a ray, {:.1} in the second round), {n:.0} kept ({:.1} a ray)",
        m / r.max(1.0),
        rest / r.max(1.0),
        n / r.max(1.0)
    );
    println!("{:<22} {:>10} {:>7} {:>14}", "pass", "ms", "share", "samples/s");
    for (name, t, rate) in &passes {
        println!("{name:<22} {:>10.2} {:>6.1}% {rate:>14.0}", t * 1e3, 100.0 * t / sum);
    }
    println!("{:<22} {:>10.2}", "step (sum of passes)", sum * 1e3);
    println!("{:<22} {:>10.2}", "step (wall)", wall * 1e3);
    println!("train: {:.0} samples/s, {:.0} rays/s", n / wall, r / wall);
    println!(
        "render {}x{}: {:.0} rays/s",
        view.width,
        view.height,
        (view.width * view.height) as f64 / render_s
    );
    if let Some(path) = &args.json {
        let report = json!({
            "written_by": WRITTEN_BY,
            "adapter": ctx.adapter,
            "model": "ngp",
            "rays_per_step": r,
            "marched_samples_per_step": m,
            "samples_per_step": n,
            "passes": passes.iter().map(|(p, t, rate)| json!({"pass": p, "ms": t * 1e3, "samples_per_s": rate})).collect::<Vec<_>>(),
            "step_ms_sum": sum * 1e3,
            "step_ms_wall": wall * 1e3,
            "train_samples_per_s": n / wall,
            "render_rays_per_s": (view.width * view.height) as f64 / render_s,
        });
        write_report(path, &report)?;
    }
    Ok(())
}
