use wgnerf::cpu;
use wgnerf::kernels::camera_rays::{
    upload_images, CameraRays, CameraRaysBuffers, RayGenGpu, RaySource, ALL_IMAGES,
};
use wgnerf::kernels::BatchGpu;
use wgnerf::rng;
use wgnerf_tests::{assert_close, ctx, rng as test_rng, run};

use super::random_camera;

/// `sub`² rays a pixel.
fn check(single_image: bool, sub: u32) {
    check_sized(single_image, sub, (23, 17, 3));
}

/// `check` with `n_img` images of `w`×`h`.
fn check_sized(single_image: bool, sub: u32, (w, h, n_img): (u32, u32, usize)) {
    let ctx = ctx();
    let mut r = test_rng("camera_rays");
    let cameras: Vec<_> = (0..n_img).map(|_| random_camera(&mut r, w, h)).collect();
    let images: Vec<Vec<u8>> =
        (0..n_img).map(|_| (0..w * h * 4).map(|_| (r.next_u64() % 256) as u8).collect()).collect();
    let image_refs: Vec<&[u8]> = images.iter().map(|v| v.as_slice()).collect();
    let (seed, step) = (r.next_u64() as u32, (r.next_u64() % 100_000) as u32);
    let image = single_image.then(|| rng::step_image(seed, step, n_img as u32));
    let key = rng::step_key(seed, step);
    // More pixels than one image has (391): the draws go on in a second round.
    let n_pixels = 450u32;
    let n_rays = n_pixels * sub * sub;
    let gen = RayGenGpu {
        seed,
        step,
        image: image.unwrap_or(ALL_IMAGES),
        key,
        n_images: n_img as u32,
        sub,
        ..Default::default()
    };
    let gen_buf = ctx.uniform_init("gen", &gen);
    // A chunk of a step: its rays draw from pixel 37 of the step's draws on.
    let first_pixel = 37u32;
    let batch = ctx.storage_init(
        "batch",
        &[BatchGpu { n_rays, first_ray: first_pixel * sub * sub, ..Default::default() }],
    );
    let gpu_cams: Vec<_> = cameras.iter().map(|c| c.gpu()).collect();
    let cams = ctx.storage_init("cameras", &gpu_cams);
    let rays_buf = ctx.storage("rays", n_rays as u64 * 32);
    let targets = ctx.storage("targets", n_pixels as u64 * 16);
    ctx.poison(&rays_buf);
    ctx.poison(&targets);
    let pixel_list: Vec<u32> = (0..n_pixels).map(|_| (r.next_u64() % (w * h) as u64) as u32).collect();
    let pixels = ctx.storage_init("pixels", &pixel_list);
    let view = upload_images(ctx, w, h, &image_refs);
    let kernel = CameraRays::new(ctx, true).unwrap();
    let render = CameraRays::new(ctx, false).unwrap();
    let bind = kernel.bind(
        ctx,
        &CameraRaysBuffers {
            gen: &gen_buf,
            batch: &batch,
            cameras: &cams,
            rays: &rays_buf,
            source: RaySource::Train { images: &view, targets: &targets },
        },
    );
    run(|pass| kernel.record(pass, &bind, n_rays));
    let cams64 = cameras_f32(&cameras);
    let (want, want_targets) =
        cpu::camera_rays::train(&cams64, &image_refs, image, key, (first_pixel, n_pixels), sub);
    assert_close("rays", &ctx.read_all::<f32>(&rays_buf).unwrap(), &rays_flat(&want), 1e-4, 1e-2);
    let tg: Vec<f64> = want_targets.iter().flatten().copied().collect();
    assert_close("targets", &ctx.read_all::<f32>(&targets).unwrap(), &tg, 1e-4, 1e-2);
    // The same draws as the seed's ray generator.
    let smp = cpu::rays::Sampling { near: 1.0, far: 2.0, n_samples: 1, seed, step };
    let (seed_rays, _) =
        cpu::rays::train_rays(&cams64, &image_refs, &smp, image, key, first_pixel, n_pixels, 1.0);
    if sub == 1 {
        assert_eq!(seed_rays.dirs, want.dirs, "the pipelines draw the same pixels");
    }

    // Rendering: a contiguous range, then a list.
    let cam = (r.next_u64() % n_img as u64) as u32;
    for use_list in [0u32, 1] {
        let first = 7u32;
        let n = if use_list == 1 { n_pixels - first } else { w * h - first };
        ctx.queue.write_buffer(
            &gen_buf,
            0,
            bytemuck::bytes_of(&RayGenGpu { camera: cam, first, use_list, ..gen }),
        );
        let n_rays = n * sub * sub;
        ctx.queue.write_buffer(&batch, 0, bytemuck::bytes_of(&BatchGpu { n_rays, ..Default::default() }));
        let out = ctx.storage("render rays", n_rays as u64 * 32);
        ctx.poison(&out);
        let b = CameraRaysBuffers {
            gen: &gen_buf,
            batch: &batch,
            cameras: &cams,
            rays: &out,
            source: RaySource::Render { pixels: &pixels },
        };
        let bind = render.bind(ctx, &b);
        run(|pass| render.record(pass, &bind, n_rays));
        let list: Vec<u32> =
            if use_list == 1 { pixel_list[first as usize..].to_vec() } else { (first..first + n).collect() };
        let want = cpu::camera_rays::render(&cams64[cam as usize], &list, sub);
        assert_close("render rays", &ctx.read_all::<f32>(&out).unwrap(), &rays_flat(&want), 1e-4, 1e-2);
    }
}

#[test]
fn camera_rays_match_reference_one_image() {
    check(true, 1);
}

#[test]
fn camera_rays_match_reference_supersampled() {
    check(true, 3);
}

#[test]
fn camera_rays_match_reference_all_images() {
    check(false, 1);
    check(false, 2);
}

/// Square images in 6 or 12 layers: wgpu's GL back end would make that texture a cube map
/// (its array view then reads zeros) without the spare layer `upload_images` adds there.
#[test]
fn camera_rays_read_square_images_in_multiples_of_six() {
    check_sized(false, 1, (12, 12, 6));
    check_sized(false, 1, (12, 12, 12));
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

pub fn rays_flat(r: &cpu::rays::Rays) -> Vec<f64> {
    (0..r.len())
        .flat_map(|i| {
            let (o, d) = (r.origins[i], r.dirs[i]);
            let image = r.images.get(i).map_or(0.0, |&m| m as f64);
            [o[0], o[1], o[2], r.norms[i], d[0], d[1], d[2], image]
        })
        .collect()
}
