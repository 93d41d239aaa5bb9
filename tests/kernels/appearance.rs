use wgnerf::cpu;
use wgnerf::kernels::appearance::{Appearance, AppearanceBuffers, AppearanceGpu, AppearanceGrads};
use wgnerf::kernels::march::DROPPED;
use wgnerf::kernels::BatchGpu;
use wgnerf_tests::{assert_close_to_scale, ctx, finite_diff, rng, run, uniform};

/// Random rays over `n_images` images with contiguous sample ranges (some empty, some
/// dropped), leaving `spare` samples after them that belong to no ray.
fn random_ranges(
    r: &mut wgnerf::rng::SplitMix64,
    n_rays: usize,
    n_images: u32,
    spare: u32,
) -> (Vec<u32>, Vec<[u32; 2]>, u32) {
    let (mut images, mut ranges, mut next) = (Vec::new(), Vec::new(), 0u32);
    for _ in 0..n_rays {
        images.push((r.next_u64() % n_images as u64) as u32);
        match r.next_u64() % 10 {
            0 => ranges.push([DROPPED, 0]),
            1 => ranges.push([next, 0]),
            _ => {
                let count = 1 + (r.next_u64() % 12) as u32;
                ranges.push([next, count]);
                next += count;
            }
        }
    }
    (images, ranges, next + spare)
}

/// The rays' GPU layout: the image index in the second vec4's w.
fn rays_gpu(images: &[u32]) -> Vec<f32> {
    images.iter().flat_map(|&i| [0.1, 0.2, 0.3, 1.0, 0.0, 0.6, 0.8, i as f32]).collect()
}

/// `fill` alone (inference), then `fill` and `gather` (training), against the reference rows,
/// the columns outside the embedding's keeping their poison; then `scatter` against the
/// reference gradient, which finite differences of the reference rows confirm.
#[test]
fn appearance_matches_reference() {
    let ctx = ctx();
    let mut r = rng("appearance");
    for (width, n_images, n_rays) in [(16u32, 7u32, 300usize), (5, 1, 90), (64, 40, 130)] {
        let (images, ranges, n_samples) = random_ranges(&mut r, n_rays, n_images, 37);
        let (stride, col, d_stride, d_col) = (width + 9, 4u32, width + 3, 2u32);
        let offset = 11u32;
        let n_params = offset + n_images * width + 5;
        let params = uniform(&mut r, n_params as usize, -1.0, 1.0);
        let table: Vec<f64> = params[offset as usize..][..(n_images * width) as usize].to_vec();
        let io = AppearanceGpu {
            width,
            n_images,
            offset,
            geo_stride: stride,
            geo_col: col,
            d_stride,
            d_col,
            _p0: 0,
        };
        let batch = ctx.storage_init(
            "batch",
            &[BatchGpu { n_rays: n_rays as u32, n_samples, n_points: 0, first_ray: 0 }],
        );
        let params_buf = ctx.storage_init("params", &wgnerf_tests::as_f32(&params));
        let rays = ctx.storage_init("rays", &rays_gpu(&images));
        let ranges_buf = ctx.storage_init("ranges", &ranges);
        let d_rows = uniform(&mut r, (n_samples * width) as usize, -1.0, 1.0);
        let mut d_geo = vec![f32::NAN; (n_samples * d_stride) as usize];
        for s in 0..n_samples as usize {
            for k in 0..width as usize {
                d_geo[s * d_stride as usize + d_col as usize + k] = d_rows[s * width as usize + k] as f32;
            }
        }
        let d_geo = ctx.storage_init("d_geo", &d_geo);
        let abs_table: Vec<f64> = table.iter().map(|t| t.abs()).collect();
        let abs_mean = cpu::appearance::mean(&abs_table, width as usize);
        let check_rows = |geo: &wgpu::Buffer, want: &[f64], what: &str| {
            let got: Vec<f32> = ctx.read_all(geo).unwrap();
            let mut rows = Vec::new();
            for (i, v) in got.iter().enumerate() {
                let (s, c) = (i / stride as usize, (i % stride as usize) as u32);
                if s < n_samples as usize && (col..col + width).contains(&c) {
                    rows.push(*v);
                } else {
                    assert!(v.is_nan(), "{what}: geo[{s}][{c}] written: {v}");
                }
            }
            // The mean is an f32 sum over up to 40 images that may cancel to near zero: each
            // element is judged against its summands' magnitude, not its own value.
            let floor: Vec<f64> = (0..want.len()).map(|i| 0.1 * abs_mean[i % width as usize]).collect();
            assert_close_to_scale(what, &rows, want, 1e-4, &floor);
        };

        // Inference: the mean everywhere.
        let inference = Appearance::new(ctx, &io, false).unwrap();
        let geo = ctx.storage("geo", ((n_samples + 50) * stride) as u64 * 4);
        let bind = inference
            .bind(ctx, &AppearanceBuffers { batch: &batch, params: &params_buf, geo: &geo, grads: None });
        run(|pass| inference.record_fill(pass, &bind, n_samples + 50));
        check_rows(
            &geo,
            &cpu::appearance::rows(&table, width as usize, &[], &[], n_samples as usize),
            "fill",
        );

        // Training: the mean, then each ray's own.
        let training = Appearance::new(ctx, &io, true).unwrap();
        let geo = ctx.storage("geo", ((n_samples + 50) * stride) as u64 * 4);
        let grad = ctx.storage_init("grad", &vec![0f32; n_params as usize]);
        let bind = training.bind(
            ctx,
            &AppearanceBuffers {
                batch: &batch,
                params: &params_buf,
                geo: &geo,
                grads: Some(AppearanceGrads { rays: &rays, ranges: &ranges_buf, d_geo: &d_geo, grad: &grad }),
            },
        );
        run(|pass| {
            training.record_fill(pass, &bind, n_samples);
            // Past the batch's rays: nothing more.
            training.record_gather(pass, &bind, n_rays as u32 + 64);
            training.record_scatter(pass, &bind, n_rays as u32 + 64);
        });
        let want_rows = cpu::appearance::rows(&table, width as usize, &images, &ranges, n_samples as usize);
        check_rows(&geo, &want_rows, "gather");
        // The last samples, of no ray, keep the mean, unlike the rays' (of one image, the mean).
        if n_images > 1 {
            assert_ne!(want_rows[..width as usize], want_rows[want_rows.len() - width as usize..]);
        }

        let got: Vec<f32> = ctx.read_all(&grad).unwrap();
        let w = width as usize;
        let want = cpu::appearance::grad(w, n_images as usize, &images, &ranges, &d_rows);
        assert!(want.iter().any(|&g| g.abs() > 0.1), "no embedding with a real gradient");
        let (before, table_grad, after) = (
            &got[..offset as usize],
            &got[offset as usize..][..want.len()],
            &got[offset as usize + want.len()..],
        );
        assert!(before.iter().chain(after).all(|&g| g == 0.0), "gradient outside the table");
        // Sums of up to hundreds of f32 terms in any order, which may cancel: each element is
        // judged against the magnitude of its terms (CI drew one at 1e-3 of the tensor's rms
        // whose terms summed to far more).
        let abs_d_rows: Vec<f64> = d_rows.iter().map(|d| d.abs()).collect();
        let magnitude = cpu::appearance::grad(w, n_images as usize, &images, &ranges, &abs_d_rows);
        let floor: Vec<f64> = magnitude.iter().map(|m| 0.1 * m).collect();
        assert_close_to_scale("embedding gradient", table_grad, &want, 1e-4, &floor);
        // Finite differences of L = sum(d_rows * rows) over the table: the gradient is its own.
        let loss = |t: &[f64]| {
            let rows = cpu::appearance::rows(t, w, &images, &ranges, n_samples as usize);
            let mean = cpu::appearance::mean(t, w);
            // The rows of no ray carry the mean, which the backward leaves alone: take it out.
            let orphan: f64 = (0..n_samples as usize)
                .filter(|&s| !ranges.iter().any(|&[f, c]| f != DROPPED && (f..f + c).contains(&(s as u32))))
                .map(|s| (0..w).map(|k| d_rows[s * w + k] * mean[k]).sum::<f64>())
                .sum();
            rows.iter().zip(&d_rows).map(|(a, b)| a * b).sum::<f64>() - orphan
        };
        for _ in 0..8 {
            let i = (r.next_u64() % want.len() as u64) as usize;
            let fd = finite_diff(&table, i, 1e-4, loss);
            assert!(
                (fd - want[i]).abs() <= 1e-6 * (1.0 + want[i].abs()),
                "d table[{i}]: {fd} vs {}",
                want[i]
            );
        }
    }
}
