use wgnerf::cpu;
use wgnerf::cpu::poses::{PoseRay, PoseSpace, PER_IMAGE};
use wgnerf::kernels::march::DROPPED;
use wgnerf::kernels::poses::{Poses, PosesBuffers, PosesGpu};
use wgnerf::kernels::BatchGpu;
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{as_f32, assert_close_to_scale, ctx, finite_diff, rng, run};

/// mip-NeRF 360's contraction in the max norm of a point in the cube's unit coordinates (an
/// independent f64 reading of `march.wgsl`'s `contract_unit`).
fn contract(p: [f64; 3]) -> [f64; 3] {
    let x = p.map(|v| 2.0 * v - 1.0);
    let n = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let c = if n > 1.0 { x.map(|v| v * (2.0 - 1.0 / n) / n) } else { x };
    c.map(|v| (v + 2.0) / 4.0)
}

/// A random correction table: rotations up to about 0.35 rad (some exactly zero), shifts up
/// to 5% of the cube, junk in the pads (never read).
fn random_table(r: &mut SplitMix64, n_images: usize) -> Vec<f64> {
    (0..n_images)
        .flat_map(|j| {
            let w = if j == 0 { [0.0; 3] } else { [0; 3].map(|_| r.range(-0.2, 0.2)) };
            let t = [0; 3].map(|_| r.range(-0.05, 0.05));
            [w[0], w[1], w[2], 9.0, t[0], t[1], t[2], -9.0].map(|v| v as f32 as f64)
        })
        .collect()
}

fn rays_gpu(rays: &[PoseRay]) -> Vec<f32> {
    rays.iter()
        .flat_map(|r| {
            let n = (r.d[0] * r.d[0] + r.d[1] * r.d[1] + r.d[2] * r.d[2]).sqrt();
            [r.o[0], r.o[1], r.o[2], n, r.d[0], r.d[1], r.d[2], r.image as f64]
        })
        .map(|v| v as f32)
        .collect()
}

fn rays_of(v: &[f32], n: usize) -> Vec<PoseRay> {
    (0..n)
        .map(|i| {
            let e = |k: usize| v[8 * i + k] as f64;
            PoseRay { o: [e(0), e(1), e(2)], d: [e(4), e(5), e(6)], image: v[8 * i + 7] as u32 }
        })
        .collect()
}

/// `correct` and `backward` against the reference, in the box and contracted; the reference
/// gradient against finite differences of L = Σ dL/du · u over the table, with u recomputed
/// from the uncorrected rays (the samples' depths held).
#[test]
fn poses_match_reference_and_finite_differences() {
    let ctx = ctx();
    let mut r = rng("poses");
    for contract_space in [false, true] {
        let n_images = 6usize;
        let (n_rays, dispatched) = (300usize, 340u32);
        let space = PoseSpace {
            lo: [0; 3].map(|_| r.range(-2.0, -1.0) as f32 as f64),
            size: r.range(1.5, 3.0) as f32 as f64,
            contract: contract_space,
        };
        let offset = 13u32;
        let table = random_table(&mut r, n_images);
        let mut params = vec![f32::NAN; offset as usize];
        params.extend(as_f32(&table));
        params.extend([f32::NAN; 3]);
        let centre: [f64; 3] = std::array::from_fn(|a| space.lo[a] + space.size / 2.0);
        let rays: Vec<PoseRay> = (0..n_rays + 40)
            .map(|_| {
                let o = [0; 3].map(|_| r.range(-1.5, 1.5) * space.size);
                let o: [f64; 3] = std::array::from_fn(|a| (centre[a] + o[a]) as f32 as f64);
                let d = [0; 3].map(|_| r.range(-1.0, 1.0) as f32 as f64);
                PoseRay { o, d, image: (r.next_u64() % n_images as u64) as u32 }
            })
            .collect();
        // Sample ranges (some dropped, some empty) and depths: out to 20 cube sides, so that the
        // contracted runs reach well into the shell.
        let (mut ranges, mut ts, mut next) = (Vec::new(), Vec::new(), 0u32);
        for _ in 0..n_rays + 40 {
            match r.next_u64() % 10 {
                0 => ranges.push([DROPPED, 0]),
                1 => ranges.push([next, 0]),
                _ => {
                    let count = 1 + (r.next_u64() % 10) as u32;
                    ranges.push([next, count]);
                    for _ in 0..count {
                        ts.push((r.range(0.05, 1.0).powi(3) * 20.0 * space.size) as f32 as f64);
                    }
                    next += count;
                }
            }
        }
        let n_samples = next as usize;
        let mut d_points: Vec<[f64; 3]> =
            (0..n_samples).map(|_| [0; 3].map(|_| r.range(-1.0, 1.0) as f32 as f64)).collect();
        // The contraction has a kink where the largest two |x_i| (x = 2p - 1) swap: a sample near
        // one may take either side on the GPU, and one step of the finite differences may cross
        // it. Such samples get no gradient.
        let point = |c: &PoseRay, t: f64| -> [f64; 3] {
            let n = (c.d[0] * c.d[0] + c.d[1] * c.d[1] + c.d[2] * c.d[2]).sqrt();
            let s = t / space.size;
            std::array::from_fn(|a| (c.o[a] - space.lo[a]) / space.size + c.d[a] / n * s)
        };
        let corrected: Vec<PoseRay> =
            rays[..n_rays].iter().map(|ray| cpu::poses::correct(&space, &table, ray)).collect();
        for (c, &[first, count]) in corrected.iter().zip(&ranges) {
            if first == DROPPED {
                continue;
            }
            for i in first as usize..(first + count) as usize {
                let mut a = point(c, ts[i]).map(|v| (2.0 * v - 1.0).abs());
                a.sort_by(f64::total_cmp);
                if space.contract && a[2] > 1.0 && a[2] - a[1] < 1e-3 {
                    d_points[i] = [0.0; 3];
                }
            }
        }
        let io = PosesGpu {
            lo: space.lo.map(|v| v as f32),
            size: space.size as f32,
            inv_size: (1.0 / space.size) as f32,
            offset,
            n_images: n_images as u32,
            contract: contract_space as u32,
        };
        let kernel = Poses::new(ctx, &io).unwrap();
        let batch = ctx.storage_init("batch", &[BatchGpu { n_rays: n_rays as u32, ..Default::default() }]);
        let params_buf = ctx.storage_init("params", &params);
        let rays_in = rays_gpu(&rays);
        let rays_buf = ctx.storage_init("rays", &rays_in);
        let ranges_buf = ctx.storage_init("ranges", &ranges);
        // The kernel reads only the depth (w) of a sample's first vec4; the rest is poison.
        let samples: Vec<f32> =
            ts.iter().flat_map(|&t| [f32::NAN, f32::NAN, f32::NAN, t as f32, 0.0, 0.0, 0.0, 0.0]).collect();
        let samples_buf = ctx.storage_init("samples", &samples);
        let d_points_buf = ctx.storage_init(
            "d_points",
            &d_points.iter().flat_map(|g| [g[0], g[1], g[2], f64::NAN]).map(|v| v as f32).collect::<Vec<_>>(),
        );
        let grad_len = offset as usize + table.len() + 3;
        let grad = ctx.storage_init("grad", &vec![0f32; grad_len]);
        let bind = kernel.bind(
            ctx,
            &PosesBuffers {
                batch: &batch,
                params: &params_buf,
                rays: &rays_buf,
                ranges: &ranges_buf,
                samples: &samples_buf,
                d_points: &d_points_buf,
                grad: &grad,
            },
        );
        // Past the batch's rays: nothing moved, nothing added.
        run(|pass| kernel.record_correct(pass, &bind, dispatched));
        let moved: Vec<f32> = ctx.read_all(&rays_buf).unwrap();
        let want: Vec<f64> = corrected.iter().flat_map(|c| [c.o, c.d].concat()).collect();
        let got_rays = rays_of(&moved, n_rays);
        let got: Vec<f32> = got_rays.iter().flat_map(|c| [c.o, c.d].concat()).map(|v| v as f32).collect();
        // f32 sums of terms of the origins' and directions' magnitudes.
        let floor: Vec<f64> =
            (0..want.len()).map(|k| if k % 6 < 3 { 0.05 * 3.0 * space.size } else { 0.05 }).collect();
        assert_close_to_scale("corrected rays", &got, &want, 1e-4, &floor);
        for i in 0..n_rays {
            // |d| and the image stay.
            assert_eq!(
                (moved[8 * i + 3], moved[8 * i + 7]),
                (rays_in[8 * i + 3], rays_in[8 * i + 7]),
                "ray {i}"
            );
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&moved[8 * n_rays..]), bits(&rays_in[8 * n_rays..]), "rays past the batch moved");
        // A zero correction leaves its rays exactly as they were.
        let still = (0..n_rays).find(|&i| rays[i].image == 0).expect("a ray of image 0");
        assert_eq!(
            bits(&moved[8 * still + 4..][..3]),
            bits(&rays_in[8 * still + 4..][..3]),
            "rotation of ω = 0"
        );

        // The gradient from the corrected rays as the GPU holds them.
        run(|pass| kernel.record_backward(pass, &bind, dispatched));
        let got: Vec<f32> = ctx.read_all(&grad).unwrap();
        let want = cpu::poses::backward(&space, &table, &got_rays, &ranges[..n_rays], &ts, &d_points);
        let mine = &got[offset as usize..][..table.len()];
        assert!(got[..offset as usize]
            .iter()
            .chain(&got[offset as usize + table.len()..])
            .all(|&g| g == 0.0));
        for j in 0..n_images {
            assert!(mine[j * PER_IMAGE + 3] == 0.0 && mine[j * PER_IMAGE + 7] == 0.0, "pad of image {j}");
        }
        // Sums over up to hundreds of terms that cancel: judged against the terms' magnitude.
        let abs_points: Vec<[f64; 3]> = d_points.iter().map(|g| g.map(f64::abs)).collect();
        let abs_ts: Vec<f64> = ts.iter().map(|t| t.abs()).collect();
        let magnitude = cpu::poses::backward(
            &space,
            &vec![0.0; table.len()],
            &got_rays,
            &ranges[..n_rays],
            &abs_ts,
            &abs_points,
        );
        let m_img: Vec<f64> = (0..table.len())
            .map(|k| {
                let e = &magnitude[k / PER_IMAGE * PER_IMAGE..][..PER_IMAGE];
                e.iter().map(|v| v.abs()).fold(0.0, f64::max)
            })
            .collect();
        let floor: Vec<f64> = m_img.iter().map(|m| 1e-3 * m).collect();
        assert_close_to_scale("pose gradient", mine, &want, 1e-3, &floor);
        assert!(want.iter().filter(|g| g.abs() > 1e-2).count() >= 5 * n_images, "too few real gradients");

        // The reference against finite differences, each table entry of ω and τ.
        let loss = |t: &[f64]| -> f64 {
            let mut l = 0.0;
            for (ray, &[first, count]) in rays[..n_rays].iter().zip(&ranges) {
                if first == DROPPED {
                    continue;
                }
                let c = cpu::poses::correct(&space, t, ray);
                for i in first as usize..(first + count) as usize {
                    let p = point(&c, ts[i]);
                    let u = if space.contract { contract(p) } else { p };
                    l += (0..3).map(|a| d_points[i][a] * u[a]).sum::<f64>();
                }
            }
            l
        };
        let exact = cpu::poses::backward(&space, &table, &corrected, &ranges[..n_rays], &ts, &d_points);
        for k in (0..table.len()).filter(|k| k % 4 != 3) {
            let fd = finite_diff(&table, k, 1e-6, loss);
            let scale = m_img[k].max(1.0);
            assert!(
                (fd - exact[k]).abs() <= 1e-4 * scale,
                "contract {contract_space}, entry {k}: gradient {} vs finite difference {fd}",
                exact[k]
            );
        }
    }
}
