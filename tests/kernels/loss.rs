use wgnerf::cpu;
use wgnerf::gpu::UniformSlots;
use wgnerf::kernels::loss::{Loss, LossBuffers};
use wgnerf::kernels::ChunkGpu;
use wgnerf_tests::{assert_close, ctx, finite_diff, rng, run};

#[test]
fn mse_matches_reference_and_finite_differences() {
    let ctx = ctx();
    let mut r = rng("loss");
    let (n0, n1) = (600usize, 313usize);
    let total = n0 + n1;
    let colors: Vec<[f64; 4]> = (0..total).map(|_| [0; 4].map(|_| r.next_f64() as f32 as f64)).collect();
    let targets: Vec<[f64; 3]> = (0..total).map(|_| [0; 3].map(|_| r.next_f64() as f32 as f64)).collect();
    let chunks = UniformSlots::new(
        ctx,
        "chunks",
        &[
            ChunkGpu { ray_offset: 0, n_rays: n0 as u32, n_samples: 0, index: 0 },
            ChunkGpu { ray_offset: n0 as u32, n_rays: n1 as u32, n_samples: 0, index: 1 },
        ],
    );
    let kernel = Loss::new(ctx, total as u32, n0 as u32).unwrap();
    let partials = ctx.storage("partials", kernel.groups_per_chunk as u64 * 2 * 4);
    let mut got_grad = Vec::new();
    for (i, range) in [0..n0, n0..total].into_iter().enumerate() {
        let c: Vec<f32> = colors[range.clone()].iter().flatten().map(|&v| v as f32).collect();
        let t: Vec<f32> =
            targets[range.clone()].iter().flat_map(|t| [t[0], t[1], t[2], 1.0]).map(|v| v as f32).collect();
        let (cb, tb) = (ctx.storage_init("color", &c), ctx.storage_init("targets", &t));
        let d = ctx.storage("d_color", range.len() as u64 * 16);
        let bind = kernel.bind(
            ctx,
            &LossBuffers { chunks: &chunks, color: &cb, targets: &tb, d_color: &d, partials: &partials },
        );
        run(|pass| kernel.record(pass, &bind, chunks.offset(i)));
        got_grad.extend(ctx.read_all::<f32>(&d).unwrap().chunks(4).flat_map(|g| g[..3].to_vec()));
    }
    let (sum, grad) = cpu::loss::mse(&colors, &targets, total);
    let got_sum: f64 = ctx.read_all::<f32>(&partials).unwrap().iter().map(|&v| v as f64).sum();
    assert_close("squared error", &[got_sum as f32], &[sum], 1e-5, 0.0);
    let want: Vec<f64> = grad.iter().flatten().copied().collect();
    assert_close("dL/dC", &got_grad, &want, 1e-5, 1e-3);

    // dL/dC against finite differences of L = sum / (3 R).
    let flat: Vec<f64> = colors.iter().flat_map(|c| c[..3].to_vec()).collect();
    let loss = |x: &[f64]| -> f64 {
        x.chunks(3)
            .zip(&targets)
            .map(|(c, t)| (0..3).map(|k| (c[k] - t[k]).powi(2)).sum::<f64>())
            .sum::<f64>()
            / (3.0 * total as f64)
    };
    for i in (0..flat.len()).step_by(97) {
        let fd = finite_diff(&flat, i, 1e-6, loss);
        let g = got_grad[i] as f64;
        assert!((fd - g).abs() <= 1e-4 * fd.abs() + 1e-9, "dL/dC[{i}]: {g} vs finite difference {fd}");
    }
}
