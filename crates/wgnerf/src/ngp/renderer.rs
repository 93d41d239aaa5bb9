//! Rendering the ngp model tile by tile: rays through a tile's pixels, marching through the
//! occupancy grid (no jitter), the field's inference pass over the packed samples and volume
//! rendering with early termination. A tile's packed samples have a fixed capacity: rays
//! that do not fit are dropped by the estimator and rendered again in smaller tiles, so
//! memory depends on the tile size only, never on the image or the scene. A pixel is the mean
//! of its `NgpConfig::rays_per_pixel` rays.

use std::sync::Arc;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::estimator::{march_params, MarchSettings};
use crate::gpu::GpuContext;
use crate::kernels::camera_rays::{CameraRays, CameraRaysBuffers, RayGenGpu, RaySource};
use crate::kernels::dispatch_args::DispatchArgs;
use crate::kernels::march::{block_sums_len, March, MarchBuffers, DROPPED};
use crate::kernels::volume::{RenderBuffers, Volume};
use crate::kernels::BatchGpu;
use crate::ngp::field::{FieldLayout, Inference, SampleBuffers};
use crate::ngp::trainer::volume_config;
use crate::ngp::{NgpConfig, GEO_WIDTH};
use crate::renderer::RenderedView;

/// Packed samples a tile has room for, per ray of the tile (on average).
const SAMPLES_PER_TILE_RAY: u32 = 64;

pub struct NgpRenderer {
    ctx: Arc<GpuContext>,
    config: NgpConfig,
    field: FieldLayout,
    tile_rays: u32,
    capacity: u32,
    /// Transmittance below which a ray stops.
    pub min_transmittance: f32,
    rays: CameraRays,
    march: March,
    args: DispatchArgs,
    inference: Inference,
    volume: Volume,
    camera: wgpu::Buffer,
    gen: wgpu::Buffer,
    batch: wgpu::Buffer,
    march_params: wgpu::Buffer,
    pixels: wgpu::Buffer,
    ray_buf: wgpu::Buffer,
    ray_ranges: wgpu::Buffer,
    block_sums: wgpu::Buffer,
    samples: wgpu::Buffer,
    enc: wgpu::Buffer,
    geo: wgpu::Buffer,
    rgb: wgpu::Buffer,
    color: wgpu::Buffer,
    depth: wgpu::Buffer,
    readback: wgpu::Buffer,
}

impl NgpRenderer {
    /// Tiles of at most `tile_rays` rays, whole pixels (fewer where the adapter's storage
    /// bindings are smaller than a tile's samples need; at least one pixel).
    pub fn new(ctx: Arc<GpuContext>, config: &NgpConfig, tile_rays: u32) -> Result<Self> {
        if tile_rays == 0 {
            return Err(Error::config("--tile-rays must be at least 1"));
        }
        let field = FieldLayout::new(config)?;
        let e = field.enc_width() as u64;
        let binding = ctx.limits.max_storage_buffer_binding_size;
        let per_sample = (e * 4).max(GEO_WIDTH as u64 * 4);
        let fit = (binding / per_sample / SAMPLES_PER_TILE_RAY as u64).min(u32::MAX as u64) as u32;
        let per_pixel = config.rays_per_pixel();
        let tile_rays = tile_rays.min(fit).max(per_pixel) / per_pixel * per_pixel;
        // Room for at least one pixel's rays of the most samples.
        let capacity = (tile_rays * SAMPLES_PER_TILE_RAY)
            .max(per_pixel * config.max_samples_per_ray)
            .next_multiple_of(256);
        let (t, s) = (tile_rays as u64, capacity as u64);
        let st = |label: &str, bytes: u64| ctx.storage(label, bytes);
        let volume = Volume::new(&ctx, &volume_config(config, &config.cube()?), false)?;
        Ok(NgpRenderer {
            rays: CameraRays::new(&ctx, false)?,
            march: March::new(&ctx)?,
            args: DispatchArgs::new(&ctx)?,
            inference: Inference::new(&ctx, &field)?,
            volume,
            camera: st("render camera", std::mem::size_of::<crate::camera::CameraGpu>() as u64),
            gen: ctx.uniform_init("render ray gen", &RayGenGpu::default()),
            batch: ctx.create_buffer("render batch", 16, crate::gpu::storage_usage()),
            march_params: ctx.uniform_init("render march", &crate::kernels::march::MarchGpu::default()),
            pixels: st("render pixel list", t * 4),
            ray_buf: st("render rays", t * 32),
            ray_ranges: st("render ray ranges", t * 8),
            block_sums: st("render block sums", block_sums_len(tile_rays) as u64 * 4),
            samples: st("render samples", s * 32),
            enc: st("render enc", s * e * 4),
            geo: st("render geo", s * GEO_WIDTH as u64 * 4),
            rgb: st("render rgb", s * 16),
            color: st("render color", t * 16),
            depth: st("render depth", t * 4),
            readback: st("render readback", t * 28),
            min_transmittance: crate::kernels::volume::TRAIN_MIN_TRANSMITTANCE,
            config: config.clone(),
            field,
            tile_rays,
            capacity,
            ctx,
        })
    }

    pub fn tile_rays(&self) -> u32 {
        self.tile_rays
    }

    /// Renders `cam` with parameters `params` and occupancy bits `bits`; `progress(done,
    /// total)` after each tile, in pixels.
    pub fn render(
        &self,
        params: &wgpu::Buffer,
        bits: &wgpu::Buffer,
        cam: &Camera,
        progress: &mut dyn FnMut(u64, u64),
    ) -> Result<RenderedView> {
        let ctx = &self.ctx;
        let cube = self.config.cube()?;
        let dt = cube.dt(self.config.steps_per_diagonal);
        let settings = MarchSettings {
            training: false,
            seed: 0,
            step: 0,
            capacity: self.capacity,
            max_samples_per_ray: self.config.max_samples_per_ray,
        };
        let mp = march_params(&cube, self.config.occupancy_res, dt, &settings);
        ctx.queue.write_buffer(&self.march_params, 0, bytemuck::bytes_of(&mp));
        ctx.queue.write_buffer(&self.camera, 0, bytemuck::bytes_of(&cam.gpu()));
        let bg = self.config.background;
        self.volume.set_render(ctx, self.min_transmittance, [bg; 3]);
        let rays_bind = self.rays.bind(
            ctx,
            &CameraRaysBuffers {
                gen: &self.gen,
                batch: &self.batch,
                cameras: &self.camera,
                rays: &self.ray_buf,
                source: RaySource::Render { pixels: &self.pixels },
            },
        );
        let march_bind = self.march.bind(
            ctx,
            &MarchBuffers {
                params: &self.march_params,
                batch: &self.batch,
                rays: &self.ray_buf,
                bits,
                ray_ranges: &self.ray_ranges,
                block_sums: &self.block_sums,
                samples: &self.samples,
            },
        );
        let args_bind = self.args.bind(ctx, &self.batch);
        let field_binds = self.inference.bind(
            ctx,
            &self.field,
            &SampleBuffers {
                batch: &self.batch,
                params,
                samples: &self.samples,
                enc: &self.enc,
                geo: &self.geo,
                rgb: &self.rgb,
            },
        );
        let volume_bind = self.volume.bind_render(
            ctx,
            &RenderBuffers {
                batch: &self.batch,
                ray_ranges: &self.ray_ranges,
                samples: &self.samples,
                geo: &self.geo,
                rgb: &self.rgb,
                rays: &self.ray_buf,
                color: &self.color,
                depth: &self.depth,
            },
        );
        let total = cam.pixels() as u64;
        let n = total as usize;
        let mut out = RenderedView {
            width: cam.width,
            height: cam.height,
            rgb: vec![[0.0; 3]; n],
            opacity: vec![0.0; n],
            depth: vec![0.0; n],
        };
        let mut done = 0u64;
        let per_pixel = self.config.rays_per_pixel();
        let tile_pixels = self.tile_rays / per_pixel;
        // Contiguous tiles first; then the dropped pixels from a list, in ever smaller tiles.
        let mut retry: Vec<u32> = Vec::new();
        let mut first = 0u32;
        let mut list_tile = (tile_pixels / 2).max(1);
        loop {
            let (pixels, use_list): (Vec<u32>, bool) = if (first as u64) < total {
                let k = tile_pixels.min(cam.pixels() - first);
                let p = (first..first + k).collect();
                first += k;
                (p, false)
            } else if !retry.is_empty() {
                let k = retry.len().min(list_tile as usize);
                (retry.drain(..k).collect(), true)
            } else {
                break;
            };
            let k = pixels.len() as u32;
            let n_rays = k * per_pixel;
            if use_list {
                ctx.queue.write_buffer(&self.pixels, 0, bytemuck::cast_slice(&pixels));
            }
            let gen = RayGenGpu {
                camera: 0,
                first: if use_list { 0 } else { pixels[0] },
                use_list: use_list as u32,
                sub: self.config.supersample,
                ..Default::default()
            };
            ctx.queue.write_buffer(&self.gen, 0, bytemuck::bytes_of(&gen));
            ctx.queue.write_buffer(
                &self.batch,
                0,
                bytemuck::bytes_of(&BatchGpu { n_rays, ..Default::default() }),
            );
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            {
                let mut pass = encoder.begin_compute_pass(&Default::default());
                self.rays.record(&mut pass, &rays_bind, n_rays);
                self.march.record(&mut pass, &march_bind, n_rays);
                self.args.record(&mut pass, &args_bind);
                self.inference.record(&mut pass, &field_binds, &self.args);
                self.volume.record_render(&mut pass, &volume_bind, n_rays);
            }
            let t = self.tile_rays as u64;
            encoder.copy_buffer_to_buffer(&self.color, 0, &self.readback, 0, k as u64 * 16);
            encoder.copy_buffer_to_buffer(&self.depth, 0, &self.readback, t * 16, k as u64 * 4);
            encoder.copy_buffer_to_buffer(&self.ray_ranges, 0, &self.readback, t * 20, n_rays as u64 * 8);
            ctx.queue.submit([encoder.finish()]);
            let words: Vec<u32> = ctx.read(&self.readback, 0, (t * 7) as usize)?;
            let retried = retry.len();
            for (i, &p) in pixels.iter().enumerate() {
                let ranges = &words[(t * 5) as usize + 2 * i * per_pixel as usize..];
                if (0..per_pixel as usize).any(|j| ranges[2 * j] == DROPPED) {
                    if k == 1 {
                        return Err(Error::Gpu(format!(
                            "the rays of pixel {p} do not fit {} samples",
                            self.capacity
                        )));
                    }
                    retry.push(p);
                    continue;
                }
                let c = &words[4 * i..4 * i + 4];
                let p = p as usize;
                out.rgb[p] = [0, 1, 2].map(|j| f32::from_bits(c[j]));
                out.opacity[p] = f32::from_bits(c[3]);
                out.depth[p] = f32::from_bits(words[(t * 4) as usize + i]);
                done += 1;
            }
            // Rays dropped from a list tile are too dense for its size: halve it.
            if use_list && retry.len() > retried {
                list_tile = (list_tile / 2).max(1);
            }
            progress(done, total);
        }
        Ok(out)
    }
}
