use wgnerf::cpu;
use wgnerf::estimator::{MarchIo, MarchSettings, OccupancyGrid, SceneCube};
use wgnerf::kernels::march::{block_sums_len, DROPPED};
use wgnerf::kernels::visibility::{Visibility, VisibilityBuffers};
use wgnerf::kernels::BatchGpu;
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{ctx, rng, run};

const MIN_T: f32 = 1e-4;
/// Floats per geometry row and σ̂'s column in it (poison elsewhere).
const GEO_STRIDE: u32 = 5;
const SIGMA_COL: u32 = 2;

/// A march's output: rays with 0–40 samples, some dropped; per ray a density scale so that
/// some terminate early, some late and some never. No sample's transmittance lies within
/// 0.1% of the threshold (f32 rounding of the optical depth could decide those either way).
struct Marched {
    ranges: Vec<[u32; 2]>,
    samples: Vec<[f32; 4]>,
    sigma_hat: Vec<f32>,
    dt: Vec<f32>,
}

fn ambiguous(sigma_hat: &[f32], dt: &[f32]) -> bool {
    let mut optical = 0.0;
    for (&sh, &d) in sigma_hat.iter().zip(dt) {
        optical += (sh as f64).exp() * d as f64;
        let t = (-optical).exp();
        if (t / MIN_T as f64 - 1.0).abs() < 1e-3 {
            return true;
        }
    }
    false
}

fn random_march(r: &mut SplitMix64, n_rays: usize) -> Marched {
    let mut m = Marched { ranges: Vec::new(), samples: Vec::new(), sigma_hat: Vec::new(), dt: Vec::new() };
    for i in 0..n_rays {
        if i % 11 == 5 {
            m.ranges.push([DROPPED, 0]);
            continue;
        }
        let count = (r.next_u64() % 41) as usize;
        let (sh, dt) = loop {
            let level = r.range(-3.0, 6.0);
            let sh: Vec<f32> = (0..count).map(|_| (level + r.range(-2.0, 2.0)) as f32).collect();
            let dt: Vec<f32> = (0..count).map(|_| r.range(0.005, 0.05) as f32).collect();
            if !ambiguous(&sh, &dt) {
                break (sh, dt);
            }
        };
        m.ranges.push([m.sigma_hat.len() as u32, count as u32]);
        for &dt in &dt {
            m.samples.push([0; 4].map(|_| r.range(-1.0, 1.0) as f32));
            let d = [0; 3].map(|_| r.range(-1.0, 1.0) as f32);
            m.samples.push([d[0], d[1], d[2], dt]);
        }
        m.sigma_hat.extend(sh);
        m.dt.extend(dt);
    }
    m
}

fn check(r: &mut SplitMix64, n_rays: usize, capacity: u32) {
    let ctx = ctx();
    let m = random_march(r, n_rays);
    let n = m.sigma_hat.len();
    let batch = ctx.storage_init(
        "batch",
        &[BatchGpu { n_rays: n_rays as u32, n_samples: n as u32, n_points: 0, first_ray: 0 }],
    );
    let marched = ctx.storage_init("marched", &m.ranges);
    let samples = ctx.storage_init("samples", &m.samples);
    let mut geo = vec![f32::NAN; n * GEO_STRIDE as usize];
    for (i, &sh) in m.sigma_hat.iter().enumerate() {
        geo[i * GEO_STRIDE as usize + SIGMA_COL as usize] = sh;
    }
    let geo = ctx.storage_init("geo", &geo);
    // Poisoned by the test context: every output.
    let kept_batch = ctx.storage("kept batch", 16);
    let kept = ctx.storage("kept", n_rays as u64 * 8);
    let kept_samples = ctx.storage("kept samples", capacity as u64 * 32);
    let vis = Visibility::new(ctx, MIN_T, GEO_STRIDE, SIGMA_COL).unwrap();
    let bind = vis.bind(
        ctx,
        &VisibilityBuffers {
            batch: &batch,
            marched: &marched,
            samples: &samples,
            geo: &geo,
            kept_batch: &kept_batch,
            kept: &kept,
            kept_samples: &kept_samples,
        },
    );
    // The march's scan, as the trainer runs it over the kept counts.
    let cube = SceneCube { lo: [0.0; 3], size: 1.0 };
    let grid = OccupancyGrid::new(ctx, cube, 16, &[0; 128], cube.dt(64)).unwrap();
    let params = grid.march_params_buffer(ctx);
    let settings = MarchSettings { training: true, seed: 1, step: 0, capacity, max_samples_per_ray: 1024 };
    grid.write_march_params(ctx, &params, &settings);
    let rays = ctx.storage("rays (unused by the scan)", 32);
    let blocks = ctx.storage("block sums", block_sums_len(n_rays as u32) as u64 * 4);
    let scan = grid.bind_march(
        ctx,
        &MarchIo {
            params: &params,
            batch: &kept_batch,
            rays: &rays,
            ray_ranges: &kept,
            block_sums: &blocks,
            samples: &kept_samples,
        },
    );
    let nr = n_rays as u32;
    run(|pass| {
        vis.record_count(pass, &bind, nr);
        grid.record_scan(pass, &scan, nr);
        vis.record_copy(pass, &bind, nr);
    });

    let sh: Vec<f64> = m.sigma_hat.iter().map(|&v| v as f64).collect();
    let dt: Vec<f64> = m.dt.iter().map(|&v| v as f64).collect();
    let (want, n_kept, source) = cpu::visibility::visibility(&m.ranges, &sh, &dt, MIN_T as f64, capacity);
    let got_batch = ctx.read_all::<BatchGpu>(&kept_batch).unwrap()[0];
    assert_eq!((got_batch.n_rays, got_batch.n_samples), (nr, n_kept), "kept batch");
    // Rays cut short and rays kept whole, both in numbers (and past a small capacity, rays
    // dropped by the cut). A tenth each: past a small capacity about 30 rays live, and a fifth
    // failed one draw in 150 (5 of 31 cut short).
    let live: Vec<usize> = (0..n_rays).filter(|&i| want[i][0] != DROPPED && m.ranges[i][1] > 0).collect();
    let cut = live.iter().filter(|&&i| want[i][1] < m.ranges[i][1]).count();
    assert!(
        cut >= live.len() / 10 && live.len() - cut >= live.len() / 10,
        "{cut} of {} rays cut short",
        live.len()
    );
    let dropped = (0..n_rays).filter(|&i| want[i][0] == DROPPED && m.ranges[i][0] != DROPPED).count();
    let all = cpu::visibility::visibility(&m.ranges, &sh, &dt, MIN_T as f64, u32::MAX).1;
    assert_eq!(dropped > 0, all > capacity, "rays dropped by the capacity");
    let got: Vec<[u32; 2]> = ctx.read_all(&kept).unwrap();
    assert_eq!(got, want, "kept ranges");
    let got_samples: Vec<[f32; 4]> = ctx.read_all(&kept_samples).unwrap();
    for (k, &src) in source.iter().enumerate() {
        for h in 0..2 {
            let (g, w) = (got_samples[2 * k + h], m.samples[2 * src as usize + h]);
            assert_eq!(g.map(f32::to_bits), w.map(f32::to_bits), "kept sample {k} (marched {src})");
        }
    }
    // Past the kept set the buffer keeps its poison.
    assert!(
        got_samples[2 * n_kept as usize..].iter().flatten().all(|v| v.is_nan()),
        "written past the kept set"
    );
}

#[test]
fn visibility_matches_reference() {
    let mut r = rng("visibility");
    check(&mut r, 700, 1 << 16);
}

#[test]
fn visibility_drops_rays_past_the_capacity() {
    let mut r = rng("visibility capacity");
    // About a third of the kept samples fit: the rays after the cut are dropped.
    check(&mut r, 300, 600);
}
