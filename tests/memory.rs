//! Host memory over many training steps and render tiles: RSS must stay flat, for both
//! models. One test runs every phase in turn, so that no other test's allocations share the
//! process's RSS. `probe_uniform_vs_storage` (ignored, a diagnostic without assertions) shows
//! the lavapipe growth that `uniforms_as_storage` in `gpu.rs` avoids:
//! `cargo test --release -p wgnerf-tests --test memory -- --ignored --nocapture`.

use wgnerf::gpu::{Binding, GpuContext, Kernel};

/// Resident set size of this process, in kB.
fn rss_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmRSS")
}

fn probe(ctx: &GpuContext, decl: &str, binding: Binding, usage: wgpu::BufferUsages, n: usize) -> (u64, u64) {
    let src = format!(
        "{decl} prm: vec4<u32>;
@group(0) @binding(1) var<storage, read_write> out: array<u32>;
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {{
    if (id.x >= prm.x) {{ return; }}
    var acc = 0u;
    for (var i = 0u; i < prm.y; i++) {{ acc += i * id.x; }}
    out[id.x] = acc;
}}"
    );
    let k = Kernel::new(ctx, "probe", &src, &["main"], &[binding, Binding::Storage], &[]).unwrap();
    let p = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: 16,
        usage,
        mapped_at_creation: false,
    });
    ctx.queue.write_buffer(&p, 0, bytemuck::cast_slice(&[64u32, 8, 0, 0]));
    let out = ctx.storage("out", 256);
    let bind = k.bind(ctx, &[p.as_entire_binding(), out.as_entire_binding()]);
    let run = |steps: usize| {
        for _ in 0..steps {
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                k.dispatch(&mut pass, 0, &bind, 1);
            }
            ctx.queue.submit([enc.finish()]);
            ctx.wait().unwrap();
        }
    };
    run(20);
    let a = rss_kb();
    run(n);
    let b = rss_kb();
    run(10 * n);
    let c = rss_kb();
    (b - a.min(b), c - b.min(c))
}

#[test]
#[ignore]
fn probe_uniform_vs_storage() {
    let mut ctx = GpuContext::new(None).unwrap();
    // Kernels exactly as declared: this probes the driver, not the workaround.
    ctx.uniforms_as_storage = false;
    eprintln!("adapter: {}", ctx.adapter);
    let n = 50;
    let u = probe(
        &ctx,
        "@group(0) @binding(0) var<uniform>",
        Binding::Uniform,
        wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        n,
    );
    eprintln!("uniform: +{} kB after {n} dispatches, +{} kB after {} more", u.0, u.1, 10 * n);
    let s = probe(
        &ctx,
        "@group(0) @binding(0) var<storage, read>",
        Binding::StorageRead,
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        n,
    );
    eprintln!("storage: +{} kB after {n} dispatches, +{} kB after {} more", s.0, s.1, 10 * n);
}

use std::sync::Arc;

use glam::DVec3;
use wgnerf::camera::Camera;
use wgnerf::models::renderer::{RenderSettings, Renderer};
use wgnerf::models::seed::config::TrainConfig;
use wgnerf::models::seed::field::SeedField;
use wgnerf::models::seed::learner::SeedTrainer;
use wgnerf::models::seed::network::NetConfig;

/// Growth allowed over the long run (allocator noise, lazily grown pools), in kB.
const SLACK_KB: u64 = 8 << 10;

fn tiny() -> (TrainConfig, Vec<Camera>, Vec<Vec<u8>>) {
    let config = wgnerf_tests::with!(
        TrainConfig::default(),
        net = wgnerf_tests::with!(
            NetConfig::default(),
            pos_freqs = 3,
            dir_freqs = 1,
            hidden = 16,
            layers = 2,
            skip = 0
        ),
        batch_rays = 64,
        samples = 8
    );
    let (w, h) = (16, 16);
    let cams: Vec<Camera> = (0..3)
        .map(|i| {
            let a = i as f64 / 3.0 * std::f64::consts::TAU;
            Camera::look_at(DVec3::new(a.cos() * 4.0, a.sin() * 4.0, 1.0), DVec3::ZERO, DVec3::Z, 20.0, w, h)
        })
        .collect();
    let imgs = (0..3).map(|i| (0..w * h * 4).map(|p| ((p * 7 + i * 13) % 256) as u8).collect()).collect();
    (config, cams, imgs)
}

/// RSS after a warm-up, after `n` more calls of `f` and after `10 n` more.
fn growth(n: usize, mut f: impl FnMut()) -> (u64, u64, u64) {
    for _ in 0..n {
        f();
    }
    let a = rss_kb();
    for _ in 0..n {
        f();
    }
    let b = rss_kb();
    for _ in 0..10 * n {
        f();
    }
    (a, b, rss_kb())
}

fn report(what: &str, n: usize, (a, b, c): (u64, u64, u64)) {
    eprintln!(
        "{what}: RSS {a} kB after warm-up, {b} kB after {n} more, {c} kB after {} more ({:+} kB)",
        10 * n,
        c as i64 - b as i64
    );
    assert!(c <= b + SLACK_KB, "{what}: RSS grew by {} kB over {} calls", c - b, 10 * n);
}

fn context() -> Arc<GpuContext> {
    let ctx = GpuContext::new(None).unwrap();
    eprintln!("adapter: {} (uniforms as storage: {})", ctx.adapter, ctx.uniforms_as_storage);
    Arc::new(ctx)
}

/// Steps of a stretch: past an ngp occupancy update and ray-count adaptation (every 16) in each.
const STEPS: usize = 20;

/// `growth` over training steps, the loss read back every tenth (a log point).
fn train(trainer: &mut wgnerf::Trainer) -> (u64, u64, u64) {
    let mut k = 0;
    let g = growth(STEPS, || {
        trainer.step().unwrap();
        k += 1;
        if k % 10 == 0 {
            trainer.loss().unwrap();
        }
    });
    trainer.loss().unwrap();
    g
}

/// The seed's trainer and renderer, then the ngp model's through the library's API: RSS after
/// a warm-up, after n more steps (or views of 16 tiles) and after 10 n more.
#[test]
fn rss_stays_flat_over_steps_and_tiles() {
    let ctx = context();
    let (config, cams, imgs) = tiny();
    let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
    let state = config.initial_state().unwrap();
    let seed = SeedTrainer::new(ctx.clone(), config.clone(), &cams, &refs, &state).unwrap();
    let mut trainer = wgnerf::Trainer::from_learner(Box::new(seed), 0.0).unwrap();
    report("seed training steps", STEPS, train(&mut trainer));
    drop(trainer);

    let settings = wgnerf_tests::with!(RenderSettings::of(&config), tile_rays = 16);
    let renderer = Renderer::seed(ctx.clone(), &config, &settings).unwrap();
    let params = SeedField::new(&config.net).unwrap().from_net_params(&state.params).unwrap();
    let params = ctx.storage_init("params", &params);
    let n = 2;
    let g = growth(n, || {
        renderer.render(&params, None, &cams[0], &mut |_, _| std::ops::ControlFlow::Continue(())).unwrap();
    });
    report("seed views of 16 tiles", n, g);
    drop(renderer);

    // The default model, as an app trains and renders it.
    let data = wgnerf::scene::builtin(wgnerf::scene::SceneViews::new(16, 16, 3, 1, 0));
    let mut ngp = wgnerf::scene::ngp_config();
    ngp.samples_per_step = 1 << 12;
    ngp.occupancy_res = 16;
    let mut trainer = wgnerf::Trainer::new(ctx.clone(), wgnerf::ModelConfig::Ngp(ngp), &data).unwrap();
    report("ngp training steps", STEPS, train(&mut trainer));
    let opts = wgnerf_tests::with!(wgnerf::RenderOptions::default(), tile_rays = Some(16));
    let model = trainer.model(opts).unwrap();
    let camera = &data.val[0].camera;
    let n = 2;
    let g = growth(n, || {
        model.render(camera).unwrap();
    });
    report("ngp views of 16 tiles", n, g);
}
