use wgnerf::cpu;
use wgnerf::kernels::stratified::{Stratified, StratifiedBuffers, StratifiedGpu};
use wgnerf::kernels::BatchGpu;
use wgnerf_tests::{assert_close_to_scale, ctx, rng, run};

use crate::{random_rays, rays_gpu};

#[test]
fn stratified_samples_match_reference() {
    let ctx = ctx();
    let mut r = rng("stratified");
    for (n_samples, jitter) in [(1u32, 0u32), (7, 1), (64, 0), (64, 1)] {
        let (n, n_rays) = (150usize, 131u32);
        let rays = rays_gpu(&random_rays(&mut r, n, 1));
        let rays4: Vec<[f32; 4]> = rays.chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
        let (near, far) = (r.range(0.0, 2.0) as f32, r.range(3.0, 6.0) as f32);
        let (seed, step) = (r.next_u64() as u32, (r.next_u64() % 100_000) as u32);
        let prm = StratifiedGpu { near, far, n_samples, jitter, seed, step, _pad: [0; 2] };
        // A chunk of a step: its rays' jitter follows their index in the step.
        let first_ray = 1000u32;
        let kernel = Stratified::new(ctx, &prm).unwrap();
        let batch = ctx.storage_init("batch", &[BatchGpu { n_rays, first_ray, ..Default::default() }]);
        let rays_buf = ctx.storage_init("rays", &rays);
        let ranges = ctx.storage("ranges", n as u64 * 8);
        let samples = ctx.storage("samples", n as u64 * n_samples as u64 * 32);
        let bind = kernel.bind(
            ctx,
            &StratifiedBuffers { batch: &batch, rays: &rays_buf, ray_ranges: &ranges, samples: &samples },
        );
        run(|pass| kernel.record(pass, &bind, n as u32));
        let got_ranges: Vec<u32> = ctx.read_all(&ranges).unwrap();
        let got: Vec<f32> = ctx.read_all(&samples).unwrap();
        let (mut want, mut floor) = (Vec::new(), Vec::new());
        for i in 0..n_rays as usize {
            assert_eq!(got_ranges[2 * i..2 * i + 2], [i as u32 * n_samples, n_samples], "range of ray {i}");
            let (o, d) = (rays4[2 * i], rays4[2 * i + 1]);
            for s in cpu::stratified::place(&prm, &rays4, i, first_ray) {
                want.extend(s.into_iter().flatten());
                // x = o + z d may cancel: judged on its terms' size.
                let z = s[0][3] / o[3] as f64;
                floor.extend((0..3).map(|c| o[c].abs() as f64 + (z * d[c] as f64).abs()));
                floor.extend([0.0; 4]);
                // dt is the difference of two rounded depths: judged on their size.
                floor.push(s[0][3].abs() * 0.1);
            }
        }
        let placed = n_rays as usize * n_samples as usize * 8;
        assert_close_to_scale("samples", &got[..placed], &want, 1e-5, &floor);
        let tail = &got_ranges[2 * n_rays as usize..];
        assert!(tail.iter().all(|&w| f32::from_bits(w).is_nan()), "ranges past the batch's rays written");
        assert!(got[placed..].iter().all(|v| v.is_nan()), "samples past the batch's rays written");
    }
}
