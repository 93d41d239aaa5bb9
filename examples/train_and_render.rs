//! An app that embeds wgnerf on its own wgpu device: trains the default (ngp) model on the
//! built-in scene for a few steps, printing progress from an observer, then renders a held-out
//! view into the app's texture, reads it back and saves it as PNG, and the checkpoint beside it
//! (`OUT.wgnerf`, for the `orbit` example).
//!
//! `cargo run --release -p wgnerf-examples --example train_and_render [-- OUT.png]`

use std::path::Path;
use std::process::ExitCode;
use std::sync::Arc;

use wgnerf::trainer::{EvalEvent, LogEvent, Observer};
use wgnerf::{
    picture, scene, wgpu, Error, GpuContext, ModelConfig, RenderOptions, Result, Schedule, Trainer,
};

/// Prints what the training loop reports.
struct Progress;

impl Observer for Progress {
    fn logged(&mut self, e: &LogEvent) -> Result<()> {
        println!(
            "step {:4}: loss {:.5} ({:.2} dB), {:.0} rays/s",
            e.step, e.loss, e.train_psnr, e.rays_per_s
        );
        Ok(())
    }

    fn evaluated(&mut self, e: &EvalEvent<'_>) -> Result<()> {
        println!("step {:4}: held-out view {} at {:.2} dB", e.step, e.view.name, e.psnr);
        Ok(())
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The app's own device, as a renderer or game engine would have opened it.
fn app_device() -> Result<(wgpu::Device, wgpu::Queue, wgpu::AdapterInfo)> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends &= wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12;
    let instance = wgpu::Instance::new(desc);
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
        .map_err(|e| Error::NoAdapter(format!("no GPU adapter: {e}")))?;
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("app"),
        // The adapter's own limits let wgnerf size its chunks to the hardware.
        required_limits: adapter.limits(),
        ..Default::default()
    }))
    .map_err(|e| Error::Gpu(format!("could not open a device: {e}")))?;
    Ok((device, queue, adapter.get_info()))
}

fn run() -> Result<()> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "train_and_render.png".into());
    let (device, queue, info) = app_device()?;
    let ctx = Arc::new(GpuContext::from_device(&device, &queue, &info)?);
    println!("adapter: {}", ctx.adapter);

    // 48×48 views rendered on the CPU in memory: no files needed.
    let data = scene::builtin(scene::SceneViews::new(48, 48, 30, 2, 0));
    let mut config = scene::ngp_config();
    // Small steps and a coarse occupancy grid: a couple of minutes on a CPU rasterizer.
    config.samples_per_step = 1 << 13;
    config.occupancy_res = 32;
    // `Trainer::new` fits the hash grid's finest level, its levels and the march step to the
    // views, as `train` does.
    let mut trainer = Trainer::new(ctx.clone(), ModelConfig::Ngp(config), &data)?;
    let mut schedule = Schedule::steps(150);
    schedule.log_every = 25;
    schedule.eval_every = 75;
    let summary = trainer.run(&schedule, &data.val, &mut Progress)?;
    println!(
        "{} steps in {:.1} s: held-out {:.2} dB",
        summary.step,
        summary.seconds,
        summary.val_psnr.unwrap_or(f64::NAN)
    );

    let checkpoint = Path::new(&out).with_extension("wgnerf");
    trainer.checkpoint()?.save(&checkpoint)?;
    println!("checkpoint -> {}", checkpoint.display());

    // Render into a texture the app owns, then read it back the way an app would.
    let model = trainer.model(RenderOptions::default())?;
    let camera = &data.val[0].camera;
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("app view"),
        size: wgpu::Extent3d { width: camera.width, height: camera.height, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba8UnormSrgb,
        usage: wgpu::TextureUsages::COPY_DST
            | wgpu::TextureUsages::COPY_SRC
            | wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    });
    model.render_into_texture(camera, &texture)?;
    let rgba = read_texture(&device, &queue, &texture)?;
    let rgb: Vec<u8> = rgba.chunks(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
    let img = picture::Rgb::from_raw(camera.width, camera.height, rgb).expect("the texture's size");
    picture::save(&img, Path::new(&out))?;
    println!("held-out view {} -> {out}", data.val[0].name);
    Ok(())
}

/// The texture's RGBA8 texels, rows padded to wgpu's 256-byte copy alignment on the way.
fn read_texture(device: &wgpu::Device, queue: &wgpu::Queue, texture: &wgpu::Texture) -> Result<Vec<u8>> {
    let (w, h) = (texture.width(), texture.height());
    let row = (w * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
    let buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: (row * h) as u64,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    encoder.copy_texture_to_buffer(
        texture.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &buffer,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row),
                rows_per_image: Some(h),
            },
        },
        texture.size(),
    );
    queue.submit([encoder.finish()]);
    let (tx, rx) = std::sync::mpsc::channel();
    buffer.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    let failed = |e: String| Error::Gpu(format!("reading the texture back failed: {e}"));
    device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| failed(e.to_string()))?;
    rx.recv().map_err(|e| failed(e.to_string()))?.map_err(|e| failed(e.to_string()))?;
    let data = buffer.slice(..).get_mapped_range().map_err(|e| failed(e.to_string()))?;
    Ok(data.chunks(row as usize).flat_map(|r| &r[..(w * 4) as usize]).copied().collect())
}
