use wgnerf::cpu;
use wgnerf::kernels::dispatch_args::DispatchArgs;
use wgnerf::kernels::frequency_encoding::{
    FrequencyEncoding, FrequencyEncodingBuffers, FrequencyEncodingGpu,
};
use wgnerf::kernels::BatchGpu;
use wgnerf_tests::{assert_close, ctx, rng, run};

#[test]
fn frequency_encoding_matches_reference() {
    let mut r = rng("frequency_encoding");
    // The seed's encodings, and wider ones with columns off the quads.
    for (pos_freqs, dir_freqs, dir_col) in [(5u32, 2u32, 132u32), (10, 4, 7), (0, 0, 1)] {
        check(&mut r, pos_freqs, dir_freqs, dir_col, 300, 283);
    }
}

/// Past 32768 workgroups of 64 samples, dispatches spread over y (`gpu::split_groups`, and
/// `dispatch_args` for the indirect one) and the kernel folds y back (`groups.wgsl`).
#[test]
fn frequency_encoding_past_32768_workgroups() {
    let mut r = rng("frequency_encoding_large");
    let (n, n_valid) = (64 * 32768 + 3000, 64 * 32768 + 1000);
    check(&mut r, 0, 0, 1, n, n_valid);
}

/// `n` samples, `n_valid` of them in the batch, through both dispatches against the reference.
fn check(
    r: &mut wgnerf::rng::SplitMix64,
    pos_freqs: u32,
    dir_freqs: u32,
    dir_col: u32,
    n: usize,
    n_valid: usize,
) {
    let ctx = ctx();
    let args = DispatchArgs::new(ctx).unwrap();
    let pos_stride = (3 + 6 * pos_freqs).next_multiple_of(4);
    let dir_end = dir_col + (3 + 6 * dir_freqs).next_multiple_of(4);
    let dir_stride = dir_end + 3;
    let prm =
        FrequencyEncodingGpu { pos_freqs, dir_freqs, pos_stride, dir_stride, dir_col, dir_end, _pad: [0; 2] };
    let points: Vec<([f64; 3], [f64; 3])> = (0..n)
        .map(|_| {
            let x = [0; 3].map(|_| r.range(-6.0, 6.0) as f32 as f64);
            let d = [0; 3].map(|_| r.range(-1.0, 1.0));
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-3);
            (x, d.map(|c| (c / len) as f32 as f64))
        })
        .collect();
    let packed: Vec<f32> = points
        .iter()
        .flat_map(|(x, u)| [x[0], x[1], x[2], 2.5, u[0], u[1], u[2], 0.01].map(|v| v as f32))
        .collect();
    let samples = ctx.storage_init("samples", &packed);
    let batch =
        ctx.storage_init("batch", &[BatchGpu { n_rays: 1, n_samples: n_valid as u32, ..Default::default() }]);
    let kernel = FrequencyEncoding::new(ctx, &prm).unwrap();
    let args_bind = args.bind(ctx, &batch);
    for indirect in [false, true] {
        let pos = ctx.storage("pos", (n * pos_stride as usize * 4) as u64);
        let dir = ctx.storage("dir", (n * dir_stride as usize * 4) as u64);
        let bind = kernel
            .bind(ctx, &FrequencyEncodingBuffers { batch: &batch, samples: &samples, pos: &pos, dir: &dir });
        run(|pass| {
            if indirect {
                args.record(pass, &args_bind);
                kernel.record_indirect(pass, &bind, &args);
            } else {
                kernel.record(pass, &bind, n as u32);
            }
        });
        let got_pos: Vec<f32> = ctx.read_all(&pos).unwrap();
        let got_dir: Vec<f32> = ctx.read_all(&dir).unwrap();
        let (mut want_pos, mut want_dir, mut dir_cols) = (Vec::new(), Vec::new(), Vec::new());
        for (i, &(x, u)) in points[..n_valid].iter().enumerate() {
            let (p, d) = cpu::frequency_encoding::encode(&prm, x, u);
            want_pos.extend(p);
            want_dir.extend(d);
            dir_cols.extend_from_slice(
                &got_dir[i * dir_stride as usize + dir_col as usize..][..(dir_end - dir_col) as usize],
            );
        }
        let placed = n_valid * pos_stride as usize;
        // sin and cos near zero carry the rounding of their argument (up to 2^9 × 6).
        assert_close("position encoding", &got_pos[..placed], &want_pos, 1e-4, 1e-2);
        assert_close("direction encoding", &dir_cols, &want_dir, 1e-4, 1e-2);
        assert!(got_pos[placed..].iter().all(|v| v.is_nan()), "rows past the batch written");
        for (k, v) in got_dir.iter().enumerate() {
            let (row, col) = (k / dir_stride as usize, k as u32 % dir_stride);
            if row >= n_valid || col < dir_col || col >= dir_end {
                assert!(v.is_nan(), "dir[{row}][{col}] written: {v}");
            }
        }
    }
}
