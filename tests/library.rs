//! The library's face as an app uses it: its own wgpu device, renders into its textures, and
//! configuration files from older versions.

use std::sync::Arc;

use wgnerf::model::TEXTURE_FORMATS;
use wgnerf::state::OccupancyState;
use wgnerf::{
    wgpu, Checkpoint, Error, GpuContext, Model, ModelConfig, NgpConfig, RenderOptions, TrainConfig,
};
use wgnerf_tests::{context, rng, views};

/// A small seed model at its random initial weights: colours and opacities vary over a view.
fn checkpoint(seed: u32) -> Checkpoint {
    let config = wgnerf_tests::with!(
        TrainConfig::default(),
        net = wgnerf_tests::with!(
            wgnerf::models::seed::config::NetConfig::default(),
            hidden = 16,
            layers = 2,
            skip = 1
        ),
        seed = seed,
    );
    let state = config.initial_state().unwrap();
    Checkpoint { model: ModelConfig::Seed(config), state, occupancy: None, seconds: None }
}

fn model(ctx: Arc<GpuContext>, seed: u32) -> Model {
    Model::from_checkpoint(ctx, &checkpoint(seed), RenderOptions::default()).unwrap()
}

fn texture(
    ctx: &GpuContext,
    w: u32,
    h: u32,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("app texture"),
        size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}

/// The texture's bytes, rows unpadded.
fn read_texture(ctx: &GpuContext, texture: &wgpu::Texture, bytes_per_texel: u32) -> Vec<u8> {
    ctx.read_texture(texture, bytes_per_texel).unwrap()
}

#[test]
fn render_into_texture_writes_the_render() {
    let ctx = context();
    let mut r = rng("render_into_texture");
    // An odd width: texture rows are not a multiple of wgpu's 256-byte copy alignment.
    let (w, h) = (13, 7);
    // A view that is not uniform in any channel, so a mix-up shows: a random camera may see
    // little of a random model, so it is drawn again until one does.
    let (camera, model, texels) = (0..20)
        .map(|_| {
            let camera = views(&mut r, 1, w, h).0.remove(0);
            let model = model(ctx.clone(), (r.next_u64() % 1000) as u32);
            let view = model.render(&camera).unwrap();
            let texels: Vec<[f32; 4]> =
                view.rgb.iter().zip(&view.opacity).map(|(c, &a)| [c[0], c[1], c[2], a]).collect();
            (camera, model, texels)
        })
        .find(|(_, _, texels)| {
            let spread = |k: usize| {
                texels.iter().map(|t| t[k]).fold(f32::MIN, f32::max)
                    - texels.iter().map(|t| t[k]).fold(f32::MAX, f32::min)
            };
            (0..4).all(|k| spread(k) > 1e-3)
        })
        .expect("20 random cameras and models all gave a uniform view");
    let usage = wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::COPY_SRC;
    for format in TEXTURE_FORMATS {
        let bpp = if format == wgpu::TextureFormat::Rgba32Float { 16 } else { 4 };
        let tex = texture(&ctx, w, h, format, usage);
        // Poisoned first: a texel the render did not write stays 0xff (NaN as f32).
        ctx.queue.write_texture(
            tex.as_image_copy(),
            &vec![0xff; (w * h * bpp) as usize],
            wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(w * bpp), rows_per_image: Some(h) },
            tex.size(),
        );
        model.render_into_texture(&camera, &tex).unwrap();
        let got = read_texture(&ctx, &tex, bpp);
        if bpp == 16 {
            let got: &[f32] = bytemuck::cast_slice(&got);
            let want: Vec<f32> = texels.iter().flatten().copied().collect();
            assert_eq!(got, &want[..], "{format:?}");
        } else {
            let bgr = matches!(format, wgpu::TextureFormat::Bgra8Unorm | wgpu::TextureFormat::Bgra8UnormSrgb);
            for (i, (g, t)) in got.chunks(4).zip(&texels).enumerate() {
                let t = if bgr { [t[2], t[1], t[0], t[3]] } else { *t };
                for (k, (&g, &v)) in g.iter().zip(&t).enumerate() {
                    let want = v.clamp(0.0, 1.0) * 255.0;
                    assert!(
                        (g as f32 - want).abs() <= 0.5 + 1e-3,
                        "{format:?} texel {i} channel {k}: {g}, want {want}"
                    );
                }
            }
        }
    }
}

/// An ngp model at its initial weights with every occupancy cell set, over `cams`' cube: a
/// ray through the cube takes hundreds of samples.
fn ngp_checkpoint(cams: &[wgnerf::Camera], supersample: u32) -> Checkpoint {
    let ngp = wgnerf_tests::with!(
        NgpConfig::default(),
        occupancy_res = 16,
        supersample = supersample,
        cube = Some(wgnerf::estimator::SceneCube::from_cameras(cams).unwrap()),
    );
    let ngp = ModelConfig::Ngp(ngp);
    let cells = ngp.estimator_cells() as usize;
    Checkpoint {
        state: ngp.initial_state().unwrap(),
        occupancy: Some(OccupancyState {
            density: vec![1.0; cells],
            bits: vec![u32::MAX; cells / 32],
            measured: None,
        }),
        model: ngp,
        seconds: None,
    }
}

#[test]
fn texture_renders_in_small_tiles_match_the_readback_render() {
    let ctx = context();
    let mut r = rng("texture_renders_drop");
    let (w, h) = (23, 11);
    for supersample in [1, 2] {
        let cams = views(&mut r, 2, w, h).0;
        // Tiles of 16 rays with room for 1024 samples (one pixel's most) march in many
        // rounds, sized on the GPU for the texture.
        let options = wgnerf_tests::with!(RenderOptions::default(), tile_rays = Some(16));
        let model =
            Model::from_checkpoint(ctx.clone(), &ngp_checkpoint(&cams, supersample), options).unwrap();
        let usage = wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::COPY_SRC;
        let textures: Vec<wgpu::Texture> =
            cams.iter().map(|_| texture(&ctx, w, h, wgpu::TextureFormat::Rgba32Float, usage)).collect();
        // Both views in one encoder: each has its own cursor and image.
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        for (camera, tex) in cams.iter().zip(&textures) {
            ctx.queue.write_texture(
                tex.as_image_copy(),
                &vec![0xff; (w * h * 16) as usize],
                wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(w * 16),
                    rows_per_image: Some(h),
                },
                tex.size(),
            );
            model.record_into_texture(camera, tex, &mut encoder).unwrap();
        }
        ctx.queue.submit([encoder.finish()]);
        for (camera, tex) in cams.iter().zip(&textures) {
            let mut tiles = 0;
            let view = model
                .render_with_progress(camera, &mut |_, _| {
                    tiles += 1;
                    std::ops::ControlFlow::Continue(())
                })
                .unwrap();
            // Rounds drop no ray: contiguous tiles.
            let tile_pixels = 16 / (supersample * supersample);
            assert_eq!(tiles, (w * h).div_ceil(tile_pixels), "tiles of the readback render");
            let want: Vec<f32> =
                view.rgb.iter().zip(&view.opacity).flat_map(|(c, &a)| [c[0], c[1], c[2], a]).collect();
            assert!(want.iter().all(|v| v.is_finite()));
            let got = read_texture(&ctx, tex, 16);
            let got: &[f32] = bytemuck::cast_slice(&got);
            assert_eq!(got, &want[..], "supersample {supersample}");
            // A band of rows writes those rows only; bands make up the view.
            let (a, b) = (1 + r.next_u64() as u32 % (h - 2), h - 1);
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            poison(&ctx, tex);
            model.record_rows_into_texture(camera, a..b, Default::default(), tex, &mut encoder).unwrap();
            ctx.queue.submit([encoder.finish()]);
            let got = read_texture(&ctx, tex, 16);
            let got: &[f32] = bytemuck::cast_slice(&got);
            let row = 4 * w as usize;
            let inside = a as usize * row..b as usize * row;
            assert_eq!(got[inside.clone()], want[inside.clone()], "rows {a}..{b}");
            assert!(
                got[..inside.start].iter().chain(&got[inside.end..]).all(|v| v.is_nan()),
                "rows outside {a}..{b}"
            );
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            for rows in [0..a, a..b, b..h] {
                model.record_rows_into_texture(camera, rows, Default::default(), tex, &mut encoder).unwrap();
            }
            ctx.queue.submit([encoder.finish()]);
            let got = read_texture(&ctx, tex, 16);
            assert_eq!(bytemuck::cast_slice::<u8, f32>(&got), &want[..], "three bands");
            // Depth and opacity views: the reference's texels of the same render.
            use wgnerf::model::Show;
            for show in [Show::Depth { near: 2.0, far: 6.0 }, Show::Opacity] {
                let mut encoder = ctx.device.create_command_encoder(&Default::default());
                model.record_rows_into_texture(camera, 0..h, show, tex, &mut encoder).unwrap();
                ctx.queue.submit([encoder.finish()]);
                let got = read_texture(&ctx, tex, 16);
                let got: &[f32] = bytemuck::cast_slice(&got);
                let (code, near, far) = show.code();
                let prm =
                    wgnerf::kernels::view_tiles::ViewTilesGpu { show: code, near, far, ..Default::default() };
                for (i, g) in got.chunks(4).enumerate() {
                    let c = [view.rgb[i][0], view.rgb[i][1], view.rgb[i][2], view.opacity[i]];
                    let w = wgnerf::cpu::view_tiles::shown(&prm, c, view.depth[i]);
                    assert!(
                        g.iter().zip(w).all(|(&g, w)| (g - w).abs() <= 1e-5),
                        "{show:?} pixel {i}: {g:?}, want {w:?}"
                    );
                }
            }
        }
    }
    let model = Model::from_checkpoint(
        ctx.clone(),
        &ngp_checkpoint(&views(&mut r, 2, w, h).0, 1),
        Default::default(),
    )
    .unwrap();
    let tex = texture(&ctx, w, h, wgpu::TextureFormat::Rgba32Float, wgpu::TextureUsages::COPY_DST);
    let camera = views(&mut r, 1, w, h).0.remove(0);
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    // Empty, reversed, and past the last row.
    for rows in [3..3, std::ops::Range { start: 5, end: 4 }, 0..h + 1] {
        let e = model
            .record_rows_into_texture(&camera, rows.clone(), Default::default(), &tex, &mut encoder)
            .unwrap_err()
            .to_string();
        assert!(e.contains(&format!("rows {}..{}", rows.start, rows.end)), "{e}");
    }
}

/// Fills an RGBA32F `texture` with NaN.
fn poison(ctx: &GpuContext, texture: &wgpu::Texture) {
    let (w, h) = (texture.width(), texture.height());
    ctx.queue.write_texture(
        texture.as_image_copy(),
        &vec![0xff; (w * h * 16) as usize],
        wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(w * 16), rows_per_image: Some(h) },
        texture.size(),
    );
}

#[test]
fn render_into_texture_refuses_what_it_cannot_write() {
    let ctx = context();
    let mut r = rng("render_into_texture_refuses");
    let camera = views(&mut r, 1, 8, 6).0.remove(0);
    let model = model(ctx.clone(), 1);
    let usage = wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::COPY_SRC;
    let cases = [
        (texture(&ctx, 8, 5, wgpu::TextureFormat::Rgba8Unorm, usage), "8x5, the camera 8x6"),
        (texture(&ctx, 8, 6, wgpu::TextureFormat::R8Unorm, usage), "R8Unorm"),
        (
            texture(&ctx, 8, 6, wgpu::TextureFormat::Rgba8Unorm, wgpu::TextureUsages::TEXTURE_BINDING),
            "COPY_DST",
        ),
    ];
    for (tex, says) in cases {
        let e = model.render_into_texture(&camera, &tex).unwrap_err().to_string();
        assert!(e.contains(says) && !e.contains('\n'), "{e}");
    }
    ctx.check().unwrap();
}

fn app_adapter() -> wgpu::Adapter {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends &= wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12;
    let instance = wgpu::Instance::new(desc);
    pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default())).expect("an adapter")
}

fn app_device(adapter: &wgpu::Adapter, limits: wgpu::Limits) -> (wgpu::Device, wgpu::Queue) {
    let desc = wgpu::DeviceDescriptor { label: Some("app"), required_limits: limits, ..Default::default() };
    pollster::block_on(adapter.request_device(&desc)).expect("a device")
}

/// `built` failed with a one-line `Unsupported` error naming the storage-buffer limit.
fn refused_for_storage_buffers<T>(built: wgnerf::Result<T>, what: &str) {
    match built {
        Err(e @ Error::Unsupported { .. }) => {
            let e = e.to_string();
            assert!(e.contains("max_storage_buffers_per_shader_stage") && !e.contains('\n'), "{e}");
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("{what} was built beyond the device's storage buffers"),
    }
}

/// An app's own device renders as wgnerf's does, into the app's texture; one short of the
/// limits wgnerf needs is refused, naming the limit.
#[test]
fn an_apps_device_renders_and_a_short_one_is_refused() {
    let adapter = app_adapter();
    let (device, queue) = app_device(&adapter, adapter.limits());
    let ctx = Arc::new(GpuContext::from_device(&device, &queue, &adapter.get_info()).unwrap());
    let mut r = rng("from_device");
    let camera = views(&mut r, 1, 9, 9).0.remove(0);
    let ours = model(ctx.clone(), 3).render(&camera).unwrap();
    let theirs = model(context(), 3).render(&camera).unwrap();
    assert_eq!(ours.rgb, theirs.rgb, "the same model renders the same on either device");
    let usage = wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::COPY_SRC;
    let tex = texture(&ctx, 9, 9, wgpu::TextureFormat::Rgba32Float, usage);
    model(ctx.clone(), 3).render_into_texture(&camera, &tex).unwrap();
    let texels = read_texture(&ctx, &tex, 16);
    let want: Vec<f32> =
        ours.rgb.iter().zip(&ours.opacity).flat_map(|(c, &a)| [c[0], c[1], c[2], a]).collect();
    assert_eq!(bytemuck::cast_slice::<u8, f32>(&texels), &want[..], "the app's texture holds the render");

    // wgpu's defaults: 8 storage buffers a stage. With uniforms bound as storage (as on
    // lavapipe, forced here on any adapter) the renderer's volume kernel binds 9: refused,
    // naming the limit; so is training, whose volume pass binds 10.
    let (device, queue) = app_device(&adapter, wgpu::Limits::default());
    let mut short = GpuContext::from_device(&device, &queue, &adapter.get_info()).unwrap();
    short.uniforms_as_storage = true;
    let short = Arc::new(short);
    refused_for_storage_buffers(
        Model::from_checkpoint(short.clone(), &checkpoint(3), RenderOptions::default()),
        "the seed renderer",
    );
    let (cams, images) = views(&mut r, 2, 9, 9);
    let ngp_checkpoint = ngp_checkpoint(&cams, 1);
    refused_for_storage_buffers(
        Model::from_checkpoint(short.clone(), &ngp_checkpoint, RenderOptions::default()),
        "the ngp renderer",
    );
    // With uniforms bound as uniforms (any other driver) rendering binds 8: both models render
    // on wgpu's defaults (no kernel binds what its entry points do not use), the seed's as on
    // wgnerf's own device.
    let mut plain = GpuContext::from_device(&device, &queue, &adapter.get_info()).unwrap();
    plain.uniforms_as_storage = false;
    let plain = Arc::new(plain);
    let rendered = model(plain.clone(), 3).render(&camera).unwrap();
    assert_eq!(rendered.rgb, theirs.rgb, "wgpu's default limits render the same");
    let ngp_view = Model::from_checkpoint(plain, &ngp_checkpoint, RenderOptions::default())
        .unwrap()
        .render(&camera)
        .unwrap();
    assert!(
        ngp_view.rgb.iter().flatten().chain(&ngp_view.opacity).all(|v| v.is_finite()),
        "non-finite pixels"
    );
    let ngp_ours = Model::from_checkpoint(context(), &ngp_checkpoint, RenderOptions::default())
        .unwrap()
        .render(&camera)
        .unwrap();
    assert_eq!(ngp_view.rgb, ngp_ours.rgb, "the ngp model renders on wgpu's defaults as on wgnerf's device");
    assert_eq!(ngp_view.opacity, ngp_ours.opacity);
    let images: Vec<&[u8]> = images.iter().map(|i| i.as_slice()).collect();
    let config = match checkpoint(3).model {
        ModelConfig::Seed(c) => c,
        ModelConfig::Ngp(_) => unreachable!("a seed checkpoint"),
    };
    let state = config.initial_state().unwrap();
    refused_for_storage_buffers(
        wgnerf::models::seed::learner::SeedTrainer::new(short, config, &cams, &images, &state),
        "the seed trainer",
    );

    let (device, queue) = app_device(&adapter, wgpu::Limits::downlevel_webgl2_defaults());
    match GpuContext::from_device(&device, &queue, &adapter.get_info()) {
        Err(e @ Error::Unsupported { .. }) => assert!(e.to_string().contains("storage"), "{e}"),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a device without storage buffers was accepted"),
    }
}

/// Files written before a field existed read with that field's default; a wrong type and a
/// missing model tag are still refused.
#[test]
fn older_configurations_still_read() {
    let ngp: ModelConfig =
        serde_json::from_str(r#"{"model": "ngp", "occupancy_res": 64, "grid": {"levels": 8}}"#).unwrap();
    let mut want = NgpConfig::default();
    want.occupancy_res = 64;
    want.grid.levels = 8;
    assert_eq!(ngp, ModelConfig::Ngp(want));
    let seed: ModelConfig =
        serde_json::from_str(r#"{"model": "seed", "batch_rays": 512, "net": {"hidden": 32}}"#).unwrap();
    let mut want = TrainConfig::default();
    want.batch_rays = 512;
    want.net.hidden = 32;
    assert_eq!(seed, ModelConfig::Seed(want));
    assert!(serde_json::from_str::<ModelConfig>(r#"{"model": "seed", "batch_rays": "many"}"#).is_err());
    assert!(
        serde_json::from_str::<ModelConfig>(r#"{"occupancy_res": 64}"#).is_err(),
        "the model tag stays required"
    );
}

/// An app may move a trainer or a model to a worker thread, or hold one as a Bevy resource:
/// this test does not compile if either stops being `Send` (or `Sync`, for a shared model).
#[test]
fn trainer_and_model_can_cross_threads() {
    fn send<T: Send>() {}
    fn sync<T: Sync>() {}
    send::<wgnerf::Trainer>();
    send::<wgnerf::Model>();
    sync::<wgnerf::Model>();
    send::<wgnerf::GpuContext>();
}

/// On an app's device wgnerf leaves the app's error handler in place: an error of wgnerf's
/// own work comes back from its call, the app's errors still reach the app's handler.
#[test]
fn an_apps_error_handler_is_left_alone() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let adapter = app_adapter();
    let (device, queue) = app_device(&adapter, adapter.limits());
    let seen = Arc::new(AtomicUsize::new(0));
    let count = seen.clone();
    device.on_uncaptured_error(Arc::new(move |_| {
        count.fetch_add(1, Ordering::SeqCst);
    }));
    let ctx = Arc::new(GpuContext::from_device(&device, &queue, &adapter.get_info()).unwrap());
    let camera = views(&mut rng("handler"), 1, 9, 9).0.remove(0);
    let model = model(ctx.clone(), 3);
    model.render(&camera).unwrap();
    // A destroyed texture passes wgnerf's checks: a validation error of wgnerf's copy.
    let gone = texture(&ctx, 9, 9, wgpu::TextureFormat::Rgba8Unorm, wgpu::TextureUsages::COPY_DST);
    gone.destroy();
    let e = model.render_into_texture(&camera, &gone).unwrap_err();
    assert!(matches!(e, Error::Gpu(_)), "{e}");
    assert_eq!(seen.load(Ordering::SeqCst), 0, "wgnerf's error reached the app's handler");
    // The app's own mistake (a mappable storage buffer) is the app's handler's to hear.
    let _bad = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("app's bad buffer"),
        size: 16,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    assert_eq!(seen.load(Ordering::SeqCst), 1, "the app's handler was replaced");
}

/// A render's progress callback stops it at the tile it is told after: `Error::Stopped`.
#[test]
fn a_render_stops_when_its_progress_says_so() {
    let ck = checkpoint(rng("render_stop").next_u64() as u32);
    let options = wgnerf_tests::with!(RenderOptions::default(), tile_rays = Some(64));
    let model = Model::from_checkpoint(context(), &ck, options).unwrap();
    let camera = &views(&mut rng("render_stop_view"), 1, 32, 24).0[0];
    let mut tiles = Vec::new();
    let stopped = model.render_with_progress(camera, &mut |done, total| {
        tiles.push((done, total));
        if tiles.len() == 2 {
            std::ops::ControlFlow::Break(())
        } else {
            std::ops::ControlFlow::Continue(())
        }
    });
    assert!(matches!(stopped, Err(Error::Stopped)), "{:?}", stopped.map(drop));
    assert_eq!(tiles, [(64, 768), (128, 768)], "tiles told before the stop");
}

/// A dataset an app filled in by hand, past `Dataset::from_views`'s checks: an image whose
/// bytes do not match its camera is refused with an error naming the view, in training and
/// in scoring, never a panic.
#[test]
fn mismatched_images_are_refused_not_panicked_on() {
    let good = wgnerf::scene::builtin(wgnerf::scene::SceneViews::new(16, 16, 3, 1, 0));
    let mut config = wgnerf::scene::ngp_config();
    config.samples_per_step = 1 << 12;
    config.occupancy_res = 16;
    let config = ModelConfig::Ngp(config);
    let mut bad = good.clone();
    bad.train[1].image.as_mut().unwrap().rgba.pop();
    let name = bad.train[1].name.clone();
    let refused = |r: wgnerf::Result<()>, what: &str| match r {
        Err(e) => {
            let e = e.to_string();
            assert!(e.contains(&name) && e.contains("bytes of RGBA"), "{what}: {e}");
        }
        Ok(()) => panic!("{what}: a short image was accepted"),
    };
    refused(wgnerf::Trainer::new(context(), config.clone(), &bad).map(drop), "training");
    let mut trainer = wgnerf::Trainer::new(context(), config, &good).unwrap();
    let mut val = vec![bad.train[1].clone()];
    val[0].name = name.clone();
    let go_on = &mut |_, _| std::ops::ControlFlow::Continue(());
    refused(trainer.final_evaluation(&val, None, go_on).map(drop), "scoring");
    let schedule = wgnerf::Schedule::steps(1);
    refused(trainer.run(&schedule, &val, &mut wgnerf::trainer::Quiet).map(drop), "a run's held-out views");
}

/// What an app hands the library by hand is checked before it is used: a checkpoint made or
/// edited in code, the cameras it renders, points it asks the field about, the views of a
/// dataset, a model's name. Each is refused with an error saying what is wrong.
#[test]
fn what_an_app_makes_by_hand_is_checked() {
    let ctx = context();
    let says = |r: wgnerf::Result<()>, want: &str, what: &str| match r {
        Err(e) => assert!(e.to_string().contains(want), "{what}: '{e}' does not say '{want}'"),
        Ok(()) => panic!("{what}: accepted"),
    };
    let data = wgnerf::scene::builtin(wgnerf::scene::SceneViews::new(8, 8, 3, 1, 0));
    let cams: Vec<_> = data.train.iter().map(|v| v.camera.clone()).collect();
    let good = ngp_checkpoint(&cams, 1);
    let load = |ck: &Checkpoint| Model::from_checkpoint(ctx.clone(), ck, RenderOptions::default()).map(drop);
    let mut short = good.clone();
    short.state.params.truncate(10);
    says(load(&short), "its model has", "a cut parameter vector");
    let mut nan = good.clone();
    nan.state.params[7] = f32::NAN;
    says(load(&nan), "NaN or infinite", "a NaN parameter");
    let mut grid = good.clone();
    grid.occupancy.as_mut().unwrap().bits.clear();
    says(load(&grid), "occupancy grid", "an empty occupancy grid");
    let resumed = wgnerf::Trainer::resume(ctx.clone(), &nan, &data).map(drop);
    says(resumed, "NaN or infinite", "resuming a NaN parameter");

    let model = Model::from_checkpoint(ctx.clone(), &good, RenderOptions::default()).unwrap();
    let cam = cams[0].clone();
    let with = |f: &dyn Fn(&mut wgnerf::Camera)| {
        let mut c = cam.clone();
        f(&mut c);
        c
    };
    for (bad, want) in [
        (with(&|c| c.c2w.w_axis.x = f64::NAN), "NaN"),
        (with(&|c| c.fx = 0.0), "focal length fx"),
        (with(&|c| c.fy = f64::NAN), "focal length fy"),
        (with(&|c| c.width = 0), "no pixels"),
        (with(&|c| c.c2w.x_axis *= 3.0), "not orthonormal"),
        (with(&|c| c.c2w.w_axis *= 1e9), "beyond"),
    ] {
        says(model.render(&bad).map(drop), want, want);
        if bad.width > 0 {
            // (No texture has no pixels.)
            let usage = wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::COPY_SRC;
            let text = texture(&ctx, bad.width, bad.height, wgpu::TextureFormat::Rgba8Unorm, usage);
            says(model.render_into_texture(&bad, &text).map(drop), want, want);
        }
    }
    says(model.densities(&[[0.5; 3], [f32::NAN, 0.5, 0.5]]).map(drop), "point 1", "a NaN point");
    says(model.colours(&[[f32::INFINITY, 0.5, 0.5]]).map(drop), "point 0", "an infinite point");

    let view = |name: &str, f: &dyn Fn(&mut wgnerf::Camera)| wgnerf::View {
        name: name.into(),
        camera: with(f),
        image: data.train[0].image.clone(),
    };
    let from = |train: Vec<wgnerf::View>| wgnerf::Dataset::from_views(train, vec![]).map(drop);
    says(from(vec![view("a", &|c| c.c2w.y_axis *= 3.0)]), "not orthonormal", "a scaled rotation");
    says(from(vec![view("a", &|c| c.fx = 1e-300)]), "focal length fx", "a vanishing focal length");
    says(from(vec![view("a", &|_| {}), view("a", &|_| {})]), "two training views are named 'a'", "a twin");
    says(from(vec![view("a\nb", &|_| {})]), "control characters", "a name with a newline");
    from(vec![view("a", &|_| {}), view("b", &|_| {})]).unwrap();

    let adapter = wgnerf::gpu::AdapterSummary::default();
    says(wgnerf::trainer::defaults("sed", false, &adapter).map(drop), "'sed' is not a model", "a typo");
    let mut options = RenderOptions::default();
    options.near = Some(f32::NAN);
    says(Model::from_checkpoint(ctx.clone(), &good, options).map(drop), "near NaN", "a NaN near bound");

    let mut config = wgnerf::scene::ngp_config();
    config.samples_per_step = 1 << 12;
    config.occupancy_res = 16;
    let mut trainer = wgnerf::Trainer::new(ctx.clone(), ModelConfig::Ngp(config), &data).unwrap();
    says(trainer.set_seconds(f64::NAN), "not a time", "NaN seconds");
    let mut schedule = wgnerf::Schedule::steps(1);
    schedule.max_seconds = Some(-1.0);
    let ran = trainer.run(&schedule, &[], &mut wgnerf::trainer::Quiet).map(drop);
    says(ran, "max_seconds -1", "a negative time budget");
    assert_eq!(trainer.step_count(), 0, "a refused schedule trains no step");
}
