use wgnerf::cpu;
use wgnerf::kernels::dispatch_args::DispatchArgs;
use wgnerf::kernels::spherical_harmonics::{ShIo, SphericalHarmonics, N_OUTPUTS};
use wgnerf::kernels::BatchGpu;
use wgnerf_tests::{assert_close, ctx, norm_rel_err, rng, run};

#[test]
fn spherical_harmonics_match_reference() {
    let ctx = ctx();
    let mut r = rng("spherical_harmonics");
    let (n, n_valid) = (1500usize, 1400usize);
    let dirs: Vec<[f64; 3]> = (0..n)
        .map(|_| {
            let v = [0; 3].map(|_| r.range(-1.0, 1.0));
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-3);
            v.map(|c| (c / len) as f32 as f64)
        })
        .collect();
    // Packed samples: the direction is the second vec4 of each.
    let packed: Vec<f32> =
        dirs.iter().flat_map(|d| [0.3, 0.4, 0.5, 2.0, d[0] as f32, d[1] as f32, d[2] as f32, 0.01]).collect();
    let dirs_buf = ctx.storage_init("samples", &packed);
    let (stride, col) = (32usize, 16usize);
    let batch = ctx.storage_init(
        "batch",
        &[BatchGpu { n_rays: 1, n_samples: n_valid as u32, n_points: 0, first_ray: 0 }],
    );
    let kernel = SphericalHarmonics::new(
        ctx,
        &ShIo { in_stride: 2, in_first: 1, out_stride: stride as u32, out_col: col as u32 },
    )
    .unwrap();
    let want: Vec<f64> = dirs[..n_valid].iter().flat_map(|&d| cpu::spherical_harmonics::encode(d)).collect();
    let args = DispatchArgs::new(ctx).unwrap();
    let args_bind = args.bind(ctx, &batch);
    for indirect in [false, true] {
        let out = ctx.storage("geo", (n * stride * 4) as u64);
        let bind = kernel.bind(ctx, &batch, &dirs_buf, &out);
        run(|pass| {
            if indirect {
                args.record(pass, &args_bind);
                kernel.record_indirect(pass, &bind, &args);
            } else {
                kernel.record(pass, &bind, n as u32);
            }
        });
        let got: Vec<f32> = ctx.read_all(&out).unwrap();
        let sh: Vec<f32> =
            (0..n_valid).flat_map(|i| got[i * stride + col..][..N_OUTPUTS as usize].to_vec()).collect();
        // Near-zero values carry the f32 rounding of their cancelling terms.
        assert_close("sh", &sh, &want, 1e-3, 1e-2);
        assert!(norm_rel_err(&sh, &want) < 1e-6);
        for (k, v) in got.iter().enumerate() {
            if k / stride >= n_valid || k % stride < col {
                assert!(v.is_nan(), "geo[{}][{}] written: {v}", k / stride, k % stride);
            }
        }
    }
}
