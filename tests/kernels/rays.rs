use wgnerf::cpu;
use wgnerf::gpu::UniformSlots;
use wgnerf::kernels::rays::{upload_images, Rays, RaysBuffers, SamplingGpu, ALL_IMAGES};
use wgnerf::kernels::ChunkGpu;
use wgnerf::rng;
use wgnerf_tests::{assert_close, ctx, rng as test_rng, run};

use super::random_camera;

fn check(single_image: bool) {
    let ctx = ctx();
    let mut r = test_rng("rays");
    let (w, h, n_img) = (23u32, 17u32, 3usize);
    let cameras: Vec<_> = (0..n_img).map(|_| random_camera(&mut r, w, h)).collect();
    let images: Vec<Vec<u8>> =
        (0..n_img).map(|_| (0..w * h * 4).map(|_| (r.next_u64() % 256) as u8).collect()).collect();
    let image_refs: Vec<&[u8]> = images.iter().map(|v| v.as_slice()).collect();
    let (seed, step) = (r.next_u64() as u32, (r.next_u64() % 100_000) as u32);
    let n_samples = 1 + (r.next_u64() % 40) as u32;
    let smp = cpu::rays::Sampling { near: r.range(0.5, 2.0), far: r.range(4.0, 6.0), n_samples, seed, step };
    let image = single_image.then(|| rng::step_image(seed, step, n_img as u32));
    let key = rng::step_key(seed, step);
    // The chunk straddles the end of the first round of draws from one image (391 pixels).
    let (ray_offset, n_rays) = (300u32, 150u32);

    let gpu_cams: Vec<_> = cameras.iter().map(|c| c.gpu()).collect();
    let sampling = ctx.uniform_init(
        "sampling",
        &SamplingGpu {
            near: smp.near as f32,
            far: smp.far as f32,
            n_samples,
            seed,
            step,
            image: image.unwrap_or(ALL_IMAGES),
            key,
            n_images: n_img as u32,
        },
    );
    let chunks = UniformSlots::new(
        ctx,
        "chunks",
        &[ChunkGpu { ray_offset, n_rays, n_samples: n_rays * n_samples, index: 0 }],
    );
    let cams = ctx.storage_init("cameras", &gpu_cams);
    let rays_buf = ctx.storage("rays", n_rays as u64 * 32);
    let ts = ctx.storage("ts", (n_rays * n_samples) as u64 * 4);
    let targets = ctx.storage("targets", n_rays as u64 * 16);
    let view = upload_images(ctx, w, h, &image_refs);
    let kernel = Rays::new(ctx).unwrap();
    let bind = kernel.bind(
        ctx,
        &RaysBuffers {
            sampling: &sampling,
            chunks: &chunks,
            cameras: &cams,
            rays: &rays_buf,
            ts: &ts,
            images: &view,
            targets: &targets,
        },
    );
    ctx.poison(&rays_buf);
    ctx.poison(&ts);
    ctx.poison(&targets);
    run(|pass| kernel.record(pass, &bind, 0, n_rays));

    let (want, want_targets) = cpu::rays::train_rays(
        &cameras_f32(&cameras),
        &image_refs,
        &smp_f32(&smp),
        image,
        key,
        ray_offset,
        n_rays,
    );
    assert_close("rays", &ctx.read_all::<f32>(&rays_buf).unwrap(), &rays_flat(&want), 1e-4, 1e-2);
    assert_close("ts", &ctx.read_all::<f32>(&ts).unwrap(), &want.ts, 1e-4, 1e-2);
    let tg: Vec<f64> = want_targets.iter().flat_map(|t| [t[0], t[1], t[2], 1.0]).collect();
    assert_close("targets", &ctx.read_all::<f32>(&targets).unwrap(), &tg, 1e-4, 1e-2);
}

/// The reference at the f32 precision of the camera and sampling uniforms.
pub fn cameras_f32(cams: &[wgnerf::camera::Camera]) -> Vec<wgnerf::camera::Camera> {
    cams.iter()
        .map(|c| {
            let mut c = c.clone();
            c.c2w = c.c2w.as_mat4().as_dmat4();
            for v in [&mut c.fx, &mut c.fy, &mut c.cx, &mut c.cy] {
                *v = *v as f32 as f64;
            }
            c
        })
        .collect()
}

fn smp_f32(s: &cpu::rays::Sampling) -> cpu::rays::Sampling {
    cpu::rays::Sampling { near: s.near as f32 as f64, far: s.far as f32 as f64, ..*s }
}

pub fn rays_flat(r: &cpu::rays::Rays) -> Vec<f64> {
    (0..r.len())
        .flat_map(|i| {
            let (o, d) = (r.origins[i], r.dirs[i]);
            [o[0], o[1], o[2], r.norms[i], d[0], d[1], d[2], 0.0]
        })
        .collect()
}

#[test]
fn rays_match_reference_one_image() {
    check(true);
}

#[test]
fn rays_match_reference_all_images() {
    check(false);
}
