use wgnerf::cpu;
use wgnerf::kernels::dispatch_args::{Count, DispatchArgs};
use wgnerf::kernels::hash_grid::{HashGrid, HashGridBuffers, HashGridConfig, HashGridIo, HashGridLayout};
use wgnerf::kernels::BatchGpu;
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{as_f32, assert_close, assert_close_to_scale, ctx, norm_rel_err, rng, run};

/// Coarse levels dense, fine ones hashed.
fn small() -> HashGridLayout {
    let layout = wgnerf_tests::with!(
        HashGridConfig::default(),
        levels = 6,
        features = 2,
        log2_table = 12,
        base_resolution = 4,
        finest_resolution = 128
    )
    .layout()
    .unwrap();
    assert!(layout.levels.iter().any(|l| l.dense) && layout.levels.iter().any(|l| !l.dense));
    layout
}

/// Points in the unit cube (some on its faces), or `cluster` of them in a cube of side 2e-3.
fn random_points(r: &mut SplitMix64, n: usize, cluster: usize) -> Vec<[f64; 3]> {
    let centre = [0; 3].map(|_| r.range(0.01, 0.99));
    (0..n)
        .map(|i| {
            let p = if i < cluster {
                centre.map(|c| c + r.range(-1e-3, 1e-3))
            } else {
                [0; 3].map(|_| match r.next_u64() % 20 {
                    0 => 0.0,
                    1 => 1.0,
                    _ => r.next_f64(),
                })
            };
            p.map(|v| v as f32 as f64)
        })
        .collect()
}

/// Packed samples: (u, t) then (dir, dt), with junk where the grid must not look.
fn packed(points: &[[f64; 3]]) -> Vec<f32> {
    points.iter().flat_map(|p| [p[0] as f32, p[1] as f32, p[2] as f32, 7.0, 0.6, 0.0, 0.8, 0.01]).collect()
}

fn batch(ctx: &wgnerf::gpu::GpuContext, n_samples: u32, n_points: u32) -> wgpu::Buffer {
    ctx.storage_init("batch", &[BatchGpu { n_rays: 1, n_samples, n_points, first_ray: 0 }])
}

/// Rows of `n_cols` columns from `col` of a buffer with `stride` columns per row.
fn columns(v: &[f32], stride: usize, col: usize, n_cols: usize, rows: usize) -> Vec<f32> {
    (0..rows).flat_map(|i| v[i * stride + col..][..n_cols].to_vec()).collect()
}

/// Packed samples in, gradient rows of `stride` columns from `col` in (the backward passes').
fn gradient_io(stride: usize, col: usize) -> HashGridIo {
    HashGridIo {
        count: Count::Samples,
        in_stride: 2,
        in_first: 0,
        out_stride: 0,
        out_col: 0,
        d_stride: stride as u32,
        d_col: col as u32,
    }
}

/// `d_enc` (rows of `n_out`) in rows of `stride` columns from `col`, NaN around them.
fn gradient_rows(d_enc: &[f64], n_out: usize, stride: usize, col: usize) -> Vec<f32> {
    let n = d_enc.len() / n_out;
    let mut rows = vec![f32::NAN; n * stride];
    for i in 0..n {
        for k in 0..n_out {
            rows[i * stride + col + k] = d_enc[i * n_out + k] as f32;
        }
    }
    rows
}

struct Grid {
    layout: HashGridLayout,
    kernel: HashGrid,
    /// The grid's parameters (f32-exact) and where they sit in `params`.
    params: Vec<f64>,
    offset: usize,
    buf: wgpu::Buffer,
}

fn grid(r: &mut SplitMix64) -> Grid {
    let ctx = ctx();
    let layout = small();
    // Even: the forward reads an entry's two features at once.
    let offset = 2 * (19 + (r.next_u64() % 50) as usize);
    let params: Vec<f64> = (0..layout.n_params()).map(|_| r.range(-1.0, 1.0) as f32 as f64).collect();
    let mut all = vec![f32::NAN; offset];
    all.extend(as_f32(&params));
    all.extend([f32::NAN; 5]);
    let buf = ctx.storage_init("params", &all);
    let kernel = HashGrid::new(ctx, &layout, offset as u32, true).unwrap();
    Grid { layout, kernel, params, offset, buf }
}

#[test]
fn hash_grid_forward_matches_reference() {
    let ctx = ctx();
    let mut r = rng("hash_grid forward");
    let g = grid(&mut r);
    let (n, n_valid) = (3000usize, 2990usize);
    let points = random_points(&mut r, n, 200);
    let n_out = g.layout.n_outputs() as usize;
    let (stride, col) = (n_out + 4, 3usize);
    let pts = ctx.storage_init("points", &packed(&points));
    let enc = ctx.storage("enc", (n * stride * 4) as u64);
    let b = batch(ctx, n_valid as u32, 0);
    let io = HashGridIo {
        count: Count::Samples,
        in_stride: 2,
        in_first: 0,
        out_stride: stride as u32,
        out_col: col as u32,
        d_stride: 0,
        d_col: 0,
    };
    let want = cpu::hash_grid::forward(&g.layout, &g.params, &points[..n_valid]);
    // The inference kernel (forward only, no gradient buffers bound), then the training one.
    let inference = HashGrid::new(ctx, &g.layout, g.offset as u32, false).unwrap();
    let (d_unused, grad_unused) =
        (ctx.storage("d_enc (unread forwards)", 16), ctx.storage("grad (unwritten)", 16));
    for (kernel, grads) in [(&inference, None), (&g.kernel, Some((&d_unused, &grad_unused)))] {
        let bufs =
            HashGridBuffers { batch: &b, points: &pts, params: &g.buf, enc: &enc, grads, d_points: None };
        let bind = kernel.bind(ctx, &io, &bufs);
        // `n` dispatched, the batch bounds it to `n_valid`.
        ctx.poison(&enc);
        run(|pass| kernel.record(pass, &bind, n as u32));
        let got: Vec<f32> = ctx.read_all(&enc).unwrap();
        let enc_got = columns(&got, stride, col, n_out, n_valid);
        // f32 cell positions carry ~scale * 2^-24 of error into the weights.
        assert_close("enc", &enc_got, &want, 1e-3, 0.1);
        assert!(norm_rel_err(&enc_got, &want) < 1e-5);
        // Nothing outside the encoding's columns and the batch's rows was written.
        for (k, v) in got.iter().enumerate() {
            let (i, c) = (k / stride, k % stride);
            if i >= n_valid || c < col || c >= col + n_out {
                assert!(v.is_nan(), "enc[{i}][{c}] written: {v}");
            }
        }
    }
    // The forward reads no gradient and writes none.
    let untouched: Vec<f32> =
        [&d_unused, &grad_unused].iter().flat_map(|b| ctx.read_all::<f32>(b).unwrap()).collect();
    assert!(untouched.iter().all(|v| v.is_nan()), "the forward wrote its gradient buffers: {untouched:?}");
}

#[test]
fn hash_grid_backward_matches_reference_and_finite_differences() {
    let ctx = ctx();
    let mut r = rng("hash_grid backward");
    let g = grid(&mut r);
    let n = 4000usize;
    // Half of the points crowd into one cell of every level: many atomics on the same entries.
    let points = random_points(&mut r, n, n / 2);
    let n_out = g.layout.n_outputs() as usize;
    let d_enc: Vec<f64> = (0..n * n_out)
        .map(|k| if (k / n_out) % 9 == 4 { 0.0 } else { r.range(-1.0, 1.0) as f32 as f64 })
        .collect();
    let (stride, col) = (n_out + 2, 1usize);
    let d_rows = gradient_rows(&d_enc, n_out, stride, col);
    let pts = ctx.storage_init("points", &packed(&points));
    let d_buf = ctx.storage_init("d_enc", &d_rows);
    let grad_len = g.offset + g.layout.n_params() + 5;
    let grad = ctx.storage_init("grad", &vec![0.0f32; grad_len]);
    let unused_rw = ctx.storage("unused rw", 16);
    let b = batch(ctx, n as u32, 0);
    let io = gradient_io(stride, col);
    let bufs = HashGridBuffers {
        batch: &b,
        points: &pts,
        params: &g.buf,
        enc: &unused_rw,
        grads: Some((&d_buf, &grad)),
        d_points: None,
    };
    let bind = g.kernel.bind(ctx, &io, &bufs);
    run(|pass| g.kernel.record_backward(pass, &bind, n as u32));
    let got: Vec<f32> = ctx.read_all(&grad).unwrap();
    let want = cpu::hash_grid::backward(&g.layout, &points, &d_enc);
    let mine = &got[g.offset..][..want.len()];
    assert!(norm_rel_err(mine, &want) < 1e-4, "grad: {}", norm_rel_err(mine, &want));
    // Scatter-added sums of thousands of terms that may cancel: 5.3e-4 of an entry, or 8e-5
    // of the rms, seen over 15 runs; 2e-3 of it, or 1e-4 of the rms, passes.
    assert_close("grad", mine, &want, 2e-3, 0.05);
    // Entries no point touches, and everything outside the grid, stay exactly zero.
    let mut untouched = 0;
    for (k, v) in got.iter().enumerate() {
        let inside = k >= g.offset && k < g.offset + want.len();
        if !inside || want[k - g.offset] == 0.0 {
            assert_eq!(v.to_bits(), 0, "grad[{k}] = {v}, untouched");
            untouched += 1;
        }
    }
    assert!(untouched > 1000, "only {untouched} untouched entries checked");

    // The reference backward against finite differences of L = sum d_enc . enc.
    let few = &points[n / 2 - 40..n / 2 + 40];
    let d_few = &d_enc[(n / 2 - 40) * n_out..(n / 2 + 40) * n_out];
    let grad_few = cpu::hash_grid::backward(&g.layout, few, d_few);
    let loss = |p: &[f64]| -> f64 {
        cpu::hash_grid::forward(&g.layout, p, few).iter().zip(d_few).map(|(e, d)| e * d).sum()
    };
    let scale = grad_few.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let touched: Vec<usize> = (0..grad_few.len()).filter(|&k| grad_few[k] != 0.0).collect();
    assert!(touched.len() > 100);
    for &k in touched.iter().step_by(touched.len() / 100).chain([0, grad_few.len() - 1].iter()) {
        let fd = wgnerf_tests::finite_diff(&g.params, k, 1e-3, loss);
        assert!(
            (fd - grad_few[k]).abs() <= 1e-6 * (fd.abs() + scale),
            "param {k}: backward {} vs finite difference {fd}",
            grad_few[k]
        );
    }
}

/// `positions` (dL/dpoint, for camera refinement) against the reference, rows past the batch
/// keeping their poison and axes outside the cube zero; the reference against finite
/// differences of L = sum d_enc . enc over the points.
#[test]
fn hash_grid_positions_match_reference_and_finite_differences() {
    let ctx = ctx();
    let mut r = rng("hash_grid positions");
    let g = grid(&mut r);
    let kernel = HashGrid::with_positions(ctx, &g.layout, g.offset as u32).unwrap();
    let (n, n_valid) = (2000usize, 1985usize);
    let mut points = random_points(&mut r, n, 300);
    // A few just outside the cube, on one axis: that axis has no gradient.
    for (i, p) in points.iter_mut().enumerate().skip(500).step_by(97) {
        p[i % 3] = if i % 2 == 0 { -0.01 } else { 1.02 };
    }
    let n_out = g.layout.n_outputs() as usize;
    let d_enc: Vec<f64> = (0..n * n_out)
        .map(|k| if (k / n_out) % 11 == 3 { 0.0 } else { r.range(-1.0, 1.0) as f32 as f64 })
        .collect();
    let (stride, col) = (n_out + 3, 2usize);
    let d_rows = gradient_rows(&d_enc, n_out, stride, col);
    let pts = ctx.storage_init("points", &packed(&points));
    let d_buf = ctx.storage_init("d_enc", &d_rows);
    let (enc, grad) = (ctx.storage("enc (unwritten)", 16), ctx.storage("grad (unwritten)", 16));
    let d_points = ctx.storage("d_points", (n * 16) as u64);
    ctx.poison(&d_points);
    let b = batch(ctx, n_valid as u32, 0);
    let io = gradient_io(stride, col);
    let bufs = HashGridBuffers {
        batch: &b,
        points: &pts,
        params: &g.buf,
        enc: &enc,
        grads: Some((&d_buf, &grad)),
        d_points: Some(&d_points),
    };
    let bind = kernel.bind(ctx, &io, &bufs);
    run(|pass| kernel.record_positions(pass, &bind, n as u32));
    let untouched: Vec<f32> = [&enc, &grad].iter().flat_map(|b| ctx.read_all::<f32>(b).unwrap()).collect();
    assert!(
        untouched.iter().all(|v| v.is_nan()),
        "the positions pass wrote the encoding or the grid's gradient"
    );
    let got: Vec<f32> = ctx.read_all(&d_points).unwrap();
    let want = cpu::hash_grid::positions(&g.layout, &g.params, &points[..n_valid], &d_enc[..n_valid * n_out]);
    // The gradient jumps at cell faces: a component within rounding of one at some level may
    // take the other cell on the GPU, and is left out.
    let on_face = |v: f64, margin: f64| {
        g.layout.levels.iter().any(|l| {
            let pos = v.clamp(0.0, 1.0) * l.scale as f64 + 0.5;
            (pos - pos.round()).abs() < margin * l.scale as f64
        })
    };
    let compared: Vec<(usize, usize)> = (0..n_valid)
        .flat_map(|i| (0..3).map(move |k| (i, k)))
        .filter(|&(i, k)| !on_face(points[i][k], 1e-6))
        .collect();
    assert!(compared.len() > 3 * n_valid * 9 / 10, "{} compared", compared.len());
    let want_flat: Vec<f64> = compared.iter().map(|&(i, k)| want[i][k]).collect();
    let got_flat: Vec<f32> = compared.iter().map(|&(i, k)| got[4 * i + k]).collect();
    // Products of f32 cell fractions at up to 128 cells a side, summed over levels whose terms
    // may cancel: each element is judged against its terms' magnitude (parameters within ±1).
    assert!(norm_rel_err(&got_flat, &want_flat) < 1e-3, "{}", norm_rel_err(&got_flat, &want_flat));
    let floor: Vec<f64> = compared
        .iter()
        .map(|&(i, _)| {
            let m: f64 = (g.layout.levels.iter().enumerate())
                .map(|(l, lv)| {
                    lv.scale as f64 * (d_enc[i * n_out + 2 * l].abs() + d_enc[i * n_out + 2 * l + 1].abs())
                })
                .sum();
            1e-2 * m
        })
        .collect();
    assert_close_to_scale("dL/dpoint", &got_flat, &want_flat, 1e-3, &floor);
    assert!((0..n_valid).all(|i| got[4 * i + 3] == 0.0), "w written");
    assert!(got[4 * n_valid..].iter().all(|v| v.is_nan()), "rows past the batch written");
    let outside = (0..n_valid)
        .flat_map(|i| (0..3).map(move |k| (i, k)))
        .filter(|&(i, k)| !(0.0..=1.0).contains(&points[i][k]));
    let outside: Vec<(usize, usize)> = outside.collect();
    assert!(outside.len() >= 10);
    assert!(outside.iter().all(|&(i, k)| got[4 * i + k] == 0.0), "gradient along a clamped axis");
    // The reference against central differences: within a cell the encoding is linear along
    // each axis, so they agree to rounding; coordinates whose step would cross a cell face of
    // some level are skipped.
    let few: Vec<usize> = (0..n_valid).step_by(13).filter(|&i| d_enc[i * n_out] != 0.0).collect();
    let h = 1e-8;
    let mut checked = 0;
    for &i in &few {
        let d = &d_enc[i * n_out..][..n_out];
        let loss = |p: &[f64]| -> f64 {
            let enc = cpu::hash_grid::forward(&g.layout, &g.params, &[[p[0], p[1], p[2]]]);
            enc.iter().zip(d).map(|(e, d)| e * d).sum()
        };
        for k in 0..3 {
            if !(h..=1.0 - h).contains(&points[i][k]) || on_face(points[i][k], 2.0 * h) {
                continue;
            }
            let fd = wgnerf_tests::finite_diff(&points[i], k, h, loss);
            let an = want[i][k];
            assert!(
                (fd - an).abs() <= 1e-4 * (an.abs() + 1.0),
                "point {i} axis {k}: {an} vs finite difference {fd}"
            );
            checked += 1;
        }
    }
    assert!(checked > 300, "{checked} coordinates checked");
}

#[test]
fn hash_grid_indirect_matches_direct() {
    let ctx = ctx();
    let mut r = rng("hash_grid indirect");
    let g = grid(&mut r);
    let (n, m) = (1000usize, 777usize);
    let points = random_points(&mut r, n, 300);
    let n_out = g.layout.n_outputs() as usize;
    let pts = ctx.storage_init("points", &packed(&points));
    let d_enc: Vec<f32> = (0..n * n_out).map(|_| r.range(-1.0, 1.0) as f32).collect();
    let d_buf = ctx.storage_init("d_enc", &d_enc);
    let zeros = vec![0.0f32; g.offset + g.layout.n_params()];
    let args = DispatchArgs::new(ctx).unwrap();
    let b = batch(ctx, n as u32, m as u32);
    let args_bind = args.bind(ctx, &b);
    let mut results = Vec::new();
    for (count, direct) in [(Count::Samples, true), (Count::Samples, false), (Count::Points, false)] {
        let enc = ctx.storage("enc", (n * n_out * 4) as u64);
        let grad = ctx.storage_init("grad", &zeros);
        let io = HashGridIo {
            count,
            in_stride: 2,
            in_first: 0,
            out_stride: n_out as u32,
            out_col: 0,
            d_stride: n_out as u32,
            d_col: 0,
        };
        let bufs = HashGridBuffers {
            batch: &b,
            points: &pts,
            params: &g.buf,
            enc: &enc,
            grads: Some((&d_buf, &grad)),
            d_points: None,
        };
        let bind = g.kernel.bind(ctx, &io, &bufs);
        run(|pass| {
            if direct {
                g.kernel.record(pass, &bind, n as u32);
                g.kernel.record_backward(pass, &bind, n as u32);
            } else {
                args.record(pass, &args_bind);
                g.kernel.record_indirect(pass, &bind, &args);
                g.kernel.record_backward_indirect(pass, &bind, &args);
            }
        });
        results.push((ctx.read_all::<f32>(&enc).unwrap(), ctx.read_all::<f32>(&grad).unwrap()));
    }
    let (direct, indirect, by_points) = (&results[0], &results[1], &results[2]);
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&direct.0), bits(&indirect.0), "indirect encoding differs");
    let want: Vec<f64> = direct.1.iter().map(|&v| v as f64).collect();
    assert!(norm_rel_err(&indirect.1, &want) < 1e-6, "indirect gradient differs");
    // Counting points covers exactly the batch's n_points.
    assert_eq!(bits(&direct.0[..m * n_out]), bits(&by_points.0[..m * n_out]));
    assert!(by_points.0[m * n_out..].iter().all(|v| v.is_nan()), "points past n_points encoded");
    let want = cpu::hash_grid::backward(
        &g.layout,
        &points[..m],
        &d_enc[..m * n_out].iter().map(|&v| v as f64).collect::<Vec<_>>(),
    );
    assert!(norm_rel_err(&by_points.1[g.offset..], &want) < 1e-4);
}

#[test]
fn hash_grid_layout_follows_instant_ngp() {
    let layout = HashGridConfig::default().layout().unwrap();
    assert_eq!(layout.levels.len(), 16);
    let first = layout.levels[0];
    assert_eq!((first.scale, first.resolution, first.entries, first.dense), (15.0, 16, 4096, true));
    let last = layout.levels[15];
    assert!(!last.dense && last.entries == 1 << 19);
    assert!((last.scale - 2047.0).abs() < 1e-2, "{}", last.scale);
    let mut offset = 0;
    for l in &layout.levels {
        assert_eq!(l.offset, offset);
        assert_eq!(l.dense, (l.resolution as u64).pow(3) <= 1 << 19);
        assert_eq!(l.entries as u64, (1u64 << 19).min((l.resolution as u64).pow(3).next_multiple_of(8)));
        offset += 2 * l.entries;
    }
    assert_eq!(layout.n_params(), offset as usize);
    let mut a = vec![0.0; layout.n_params()];
    let mut b = vec![0.0; layout.n_params()];
    layout.init(&mut a, 5);
    layout.init(&mut b, 5);
    assert_eq!(a, b);
    assert!(a.iter().all(|v| v.abs() <= 1e-4) && a.iter().any(|v| v.abs() > 5e-5));
    let bad = |c: HashGridConfig, flag: &str| {
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains(flag) && !e.contains('\n'), "{e}");
    };
    let d = HashGridConfig::default();
    bad(wgnerf_tests::with!(d, levels = 0), "grid.levels");
    bad(wgnerf_tests::with!(d, levels = 33), "grid.levels");
    bad(wgnerf_tests::with!(d, log2_table = 9), "grid.log2_table");
    bad(wgnerf_tests::with!(d, log2_table = 25), "grid.log2_table");
    bad(wgnerf_tests::with!(d, base_resolution = 1), "grid.base_resolution");
    bad(wgnerf_tests::with!(d, finest_resolution = 8), "grid.finest_resolution");
    wgnerf_tests::with!(d, levels = 1, finest_resolution = 16).layout().unwrap();
}

/// Samples/s of the default grid and two smaller ones on this adapter:
/// `cargo test --release -p wgnerf-tests --test kernels -- --ignored hash_grid_throughput --nocapture`.
#[test]
#[ignore]
fn hash_grid_throughput() {
    let d = HashGridConfig::default();
    for config in [
        d,
        wgnerf_tests::with!(d, log2_table = 15),
        wgnerf_tests::with!(d, levels = 8, finest_resolution = 256),
    ] {
        throughput(config);
    }
}

fn throughput(config: HashGridConfig) {
    let ctx = ctx();
    let mut r = rng("hash_grid throughput");
    let layout = config.layout().unwrap();
    let n = 65536usize;
    let n_out = layout.n_outputs() as usize;
    let mut params = vec![0.0f32; layout.n_params()];
    layout.init(&mut params, 1);
    let params = ctx.storage_init("params", &params);
    let grad = ctx.storage_init("grad", &vec![0.0f32; layout.n_params()]);
    let pts = ctx.storage_init("points", &packed(&random_points(&mut r, n, 0)));
    let enc = ctx.storage("enc", (n * n_out * 4) as u64);
    let d_enc = ctx.storage_init("d_enc", &vec![1e-3f32; n * n_out]);
    let b = batch(ctx, n as u32, 0);
    let kernel = HashGrid::new(ctx, &layout, 0, true).unwrap();
    let io = HashGridIo {
        count: Count::Samples,
        in_stride: 2,
        in_first: 0,
        out_stride: n_out as u32,
        out_col: 0,
        d_stride: n_out as u32,
        d_col: 0,
    };
    let bufs = HashGridBuffers {
        batch: &b,
        points: &pts,
        params: &params,
        enc: &enc,
        grads: Some((&d_enc, &grad)),
        d_points: None,
    };
    let bind = kernel.bind(ctx, &io, &bufs);
    let time = |backward: bool| {
        let go = || {
            run(|pass| {
                if backward {
                    kernel.record_backward(pass, &bind, n as u32)
                } else {
                    kernel.record(pass, &bind, n as u32)
                }
            })
        };
        go();
        let reps = 3;
        let t = std::time::Instant::now();
        for _ in 0..reps {
            go();
        }
        (n * reps) as f64 / t.elapsed().as_secs_f64()
    };
    let (fwd, bwd) = (time(false), time(true));
    eprintln!("hash grid {config:?} ({} params), {n} samples on {}:", layout.n_params(), ctx.adapter);
    eprintln!("  forward {fwd:.3e} samples/s, backward {bwd:.3e} samples/s");
}
