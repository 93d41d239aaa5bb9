use wgnerf::cpu;
use wgnerf::gpu::UniformSlots;
use wgnerf::kernels::encode::Encode;
use wgnerf::kernels::ChunkGpu;
use wgnerf::network::NetConfig;
use wgnerf_tests::{as_f32, assert_close, ctx, rng, run};

use super::{random_rays, rays_gpu};

fn check(pos_freqs: u32, dir_freqs: u32, tol: f64) {
    let ctx = ctx();
    let mut r = rng("encode");
    let net = wgnerf_tests::with!(NetConfig::default(), pos_freqs = pos_freqs, dir_freqs = dir_freqs)
        .layout()
        .unwrap();
    let (n_rays, n_samples) = (37usize, 11usize);
    let rays = random_rays(&mut r, n_rays, n_samples);
    let n = (n_rays * n_samples) as u32;
    let chunks = UniformSlots::new(
        ctx,
        "chunks",
        &[ChunkGpu { ray_offset: 0, n_rays: n_rays as u32, n_samples: n, index: 0 }],
    );
    let rays_buf = ctx.storage_init("rays", &rays_gpu(&rays));
    let ts = ctx.storage_init("ts", &as_f32(&rays.ts));
    let enc = ctx.storage("enc", n as u64 * net.enc_stride as u64 * 4);
    let kernel = Encode::new(ctx, &net, n_samples as u32).unwrap();
    let bind = kernel.bind(ctx, &chunks, &rays_buf, &ts, &enc);
    run(|pass| kernel.record(pass, &bind, 0, n));
    let want = cpu::encode::encode(&rays, &net);
    // sin(2^k x) amplifies the f32 rounding of x = o + t d by 2^k (~5e-7 * 2^k here).
    assert_close("enc", &ctx.read_all::<f32>(&enc).unwrap(), &want, tol, 0.3);
}

#[test]
fn encoding_matches_reference() {
    check(5, 2, 1e-4);
}

#[test]
fn encoding_off_is_identity() {
    check(0, 0, 1e-5);
}

#[test]
fn encoding_high_frequencies() {
    check(10, 4, 3e-3);
}
