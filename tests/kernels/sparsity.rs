use wgnerf::cpu;
use wgnerf::kernels::sparsity::{Sparsity, SparsityBuffers, SparsityGpu};
use wgnerf::kernels::BatchGpu;
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{assert_close, ctx, finite_diff, rng, run};

/// Floats per geometry row and σ̂'s column in it (poison elsewhere).
const GEO_STRIDE: u32 = 3;
const SIGMA_COL: u32 = 1;

fn random_bits(r: &mut SplitMix64, n_cells: u32, p: f64) -> Vec<u32> {
    let mut w = vec![0u32; (n_cells / 32) as usize];
    for c in 0..n_cells as usize {
        if r.next_f64() < p {
            w[c / 32] |= 1 << (c % 32);
        }
    }
    w
}

/// The points (bit for bit, all in occupied cells where the draws found one), the room they
/// take behind the kept samples (all of them, or what the capacity leaves), and their
/// gradients against the reference, σ̂ past the derivative's clamp included. Everything
/// else the kernels may write keeps its poison.
#[test]
fn sparsity_matches_reference() {
    let ctx = ctx();
    let mut r = rng("sparsity");
    let res = 16u32;
    let n_cells = res * res * res;
    let kernel = Sparsity::new(ctx).unwrap();
    // Sparse bits: some points find no occupied cell in their draws.
    for (n_points, capacity, occupied) in [(300u32, 4096u32, 0.05), (1000, 1500, 0.3)] {
        let n_kept = 700 + (r.next_u64() % 200) as u32;
        let bits = random_bits(&mut r, n_cells, occupied);
        let prm = SparsityGpu {
            n_points,
            capacity,
            res,
            n_cells,
            seed: r.next_u64() as u32,
            step: (r.next_u64() % 5000) as u32,
            dt: r.range(0.005, 0.05) as f32,
            scale: r.range(0.1, 2.0) as f32 / n_points as f32,
            geo_stride: GEO_STRIDE,
            sigma_col: SIGMA_COL,
            ..Default::default()
        };
        let (first, count) = cpu::sparsity::reserve(&prm, n_kept);
        assert_eq!(count < n_points, capacity < n_kept + n_points, "the capacity case");
        let sh: Vec<f64> = (0..count).map(|_| r.range(-20.0, 20.0) as f32 as f64).collect();
        let mut geo = vec![f32::NAN; (capacity * GEO_STRIDE) as usize];
        for (p, &s) in sh.iter().enumerate() {
            geo[((first as usize + p) * GEO_STRIDE as usize) + SIGMA_COL as usize] = s as f32;
        }
        kernel.set(ctx, &prm);
        let kept_batch = ctx.storage_init(
            "kept batch",
            &[BatchGpu { n_rays: 77, n_samples: n_kept, n_points: 5, first_ray: 0 }],
        );
        let bits_buf = ctx.storage_init("bits", &bits);
        let geo = ctx.storage_init("geo", &geo);
        // Poisoned by the test context: every output.
        let placed = ctx.storage("placed", 8);
        let samples = ctx.storage("samples", capacity as u64 * 32);
        let d_sigma = ctx.storage("d_sigma", capacity as u64 * 4);
        let d_rgb = ctx.storage("d_rgb", capacity as u64 * 16);
        let bind = kernel.bind(
            ctx,
            &SparsityBuffers {
                kept_batch: &kept_batch,
                bits: &bits_buf,
                placed: &placed,
                samples: &samples,
                geo: &geo,
                d_sigma: &d_sigma,
                d_rgb: &d_rgb,
            },
        );
        run(|pass| {
            kernel.record_place(pass, &bind, n_points);
            kernel.record_grad(pass, &bind, n_points);
        });

        let got_batch = ctx.read_all::<BatchGpu>(&kept_batch).unwrap()[0];
        assert_eq!(got_batch, BatchGpu { n_rays: 77, n_samples: first + count, n_points: 5, first_ray: 0 });
        assert_eq!(ctx.read_all::<u32>(&placed).unwrap(), vec![first, count]);
        let want = cpu::sparsity::points(&prm, &bits, count);
        let in_occupied = want
            .iter()
            .filter(|u| {
                let c = u.map(|x| (x * res as f32) as u32);
                let cell = c[0] + res * (c[1] + res * c[2]);
                bits[(cell / 32) as usize] & (1 << (cell % 32)) != 0
            })
            .count();
        // Both branches: points that found an occupied cell and points that did not.
        assert!(
            in_occupied > count as usize / 10 && in_occupied < count as usize,
            "{in_occupied} of {count}"
        );
        let got: Vec<[f32; 4]> = ctx.read_all(&samples).unwrap();
        for (p, &u) in want.iter().enumerate() {
            let s = first as usize + p;
            let w = cpu::sparsity::sample(&prm, u);
            for h in 0..2 {
                assert_eq!(got[2 * s + h].map(f32::to_bits), w[h].map(f32::to_bits), "point {p}");
            }
        }
        let outside = |v: &[[f32; 4]], per: usize| {
            v[..first as usize * per]
                .iter()
                .chain(&v[(first + count) as usize * per..])
                .flatten()
                .all(|x| x.is_nan())
        };
        assert!(outside(&got, 2), "samples written outside the points");

        let want_d = cpu::sparsity::grad(&prm, &sh);
        assert!(want_d.iter().any(|&d| d > 1e-3 * prm.scale as f64), "no point with a real gradient");
        let got_d: Vec<f32> = ctx.read_all(&d_sigma).unwrap();
        assert_close("dL/dσ̂", &got_d[first as usize..(first + count) as usize], &want_d, 1e-5, 1e-6);
        let got_rgb: Vec<[f32; 4]> = ctx.read_all(&d_rgb).unwrap();
        assert!(got_rgb[first as usize..(first + count) as usize].iter().flatten().all(|&x| x == 0.0));
        assert!(outside(&got_rgb, 1), "dL/d rgb written outside the points");
        assert!(
            got_d[..first as usize].iter().chain(&got_d[(first + count) as usize..]).all(|x| x.is_nan()),
            "dL/dσ̂ written outside the points"
        );
    }
}

/// The prior's gradient against finite differences of its loss (inside the clamp).
#[test]
fn sparsity_gradient_matches_finite_differences() {
    let mut r = rng("sparsity_fd");
    let prm = SparsityGpu { n_points: 64, dt: 0.02, scale: 1.0 / 64.0, ..Default::default() };
    let sh: Vec<f64> = (0..64).map(|_| r.range(-8.0, 7.0)).collect();
    let grad = cpu::sparsity::grad(&prm, &sh);
    for i in 0..sh.len() {
        let fd = finite_diff(&sh, i, 1e-5, |x| cpu::sparsity::loss(&prm, x));
        assert!(
            (fd - grad[i]).abs() <= 1e-6 * grad[i].abs() + 1e-10,
            "[{i}] at σ̂ {}: {fd} vs {}",
            sh[i],
            grad[i]
        );
    }
}
