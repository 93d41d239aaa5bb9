use wgnerf::cpu;
use wgnerf::cpu::visibility::Round;
use wgnerf::cpu::volume::Stop;
use wgnerf::estimator::{MarchIo, MarchSettings, OccupancyGrid, SceneCube};
use wgnerf::kernels::march::{block_sums_len, DROPPED, RESUME_DONE, RESUME_PAUSED};
use wgnerf::kernels::visibility::{min_tau, Visibility, VisibilityBuffers};
use wgnerf::kernels::BatchGpu;
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{ctx, rng, run};

const MIN_T: f32 = 1e-4;
/// Floats per geometry row and σ̂'s column in it (poison elsewhere).
const GEO_STRIDE: u32 = 5;
const SIGMA_COL: u32 = 2;

/// One round's packed samples: ranges, two vec4 per sample, σ̂ and dt.
#[derive(Default)]
struct Packed {
    ranges: Vec<[u32; 2]>,
    samples: Vec<[f32; 4]>,
    sigma_hat: Vec<f32>,
    dt: Vec<f32>,
}

impl Packed {
    fn push(&mut self, samples: &[[[f32; 4]; 2]], sh: &[f32], dt: &[f32]) {
        self.ranges.push([self.sigma_hat.len() as u32, sh.len() as u32]);
        self.samples.extend(samples.iter().flatten());
        self.sigma_hat.extend(sh);
        self.dt.extend(dt);
    }

    fn f64s(&self) -> (Vec<f64>, Vec<f64>) {
        (self.sigma_hat.iter().map(|&v| v as f64).collect(), self.dt.iter().map(|&v| v as f64).collect())
    }
}

/// A training step's two rounds: rays with 0–40 samples in all, the first round taking a
/// random part of each, the second the rest of the rays the first left going (none of the
/// opaque ones'); some rays dropped in the first round, some in the second. Per ray a density
/// scale so that some terminate early, some late and some never, and with `min_alpha` many
/// samples are too faint to keep. No sample's transmittance lies within 0.1% of the threshold,
/// nor its alpha within 0.1% of `min_alpha` (f32 rounding could decide those either way).
/// Also the one march: every ray's samples in one round.
struct Marched {
    first: Packed,
    rest: Packed,
    one: Packed,
}

/// The optical thickness of each sample, 0 for those fainter than `min_alpha` (skipped), and
/// whether any lies within rounding of a threshold.
fn thickness(sigma_hat: &[f32], dt: &[f32], min_alpha: f64) -> (Vec<f64>, bool) {
    let mut optical = 0.0;
    let mut ambiguous = false;
    let taus = sigma_hat
        .iter()
        .zip(dt)
        .map(|(&sh, &d)| {
            let tau = (sh as f64).exp() * d as f64;
            let alpha = -(-tau).exp_m1();
            ambiguous |= min_alpha > 0.0 && (alpha / min_alpha - 1.0).abs() < 1e-3;
            let tau = if alpha < min_alpha { 0.0 } else { tau };
            optical += tau;
            ambiguous |= ((-optical).exp() / MIN_T as f64 - 1.0).abs() < 1e-3;
            tau
        })
        .collect();
    (taus, ambiguous)
}

/// Whether the transmittance after `sigma_hat` and `dt` is below the threshold.
fn opaque(sigma_hat: &[f32], dt: &[f32], min_alpha: f64) -> bool {
    let optical: f64 = thickness(sigma_hat, dt, min_alpha).0.iter().sum();
    (-optical).exp() < MIN_T as f64
}

fn random_march(r: &mut SplitMix64, n_rays: usize, min_alpha: f64) -> Marched {
    let mut m = Marched { first: Packed::default(), rest: Packed::default(), one: Packed::default() };
    for i in 0..n_rays {
        let count = (r.next_u64() % 41) as usize;
        let (sh, dt) = loop {
            let level = r.range(-3.0, 6.0);
            let sh: Vec<f32> = (0..count).map(|_| (level + r.range(-2.0, 2.0)) as f32).collect();
            let dt: Vec<f32> = (0..count).map(|_| r.range(0.005, 0.05) as f32).collect();
            if !thickness(&sh, &dt, min_alpha).1 {
                break (sh, dt);
            }
        };
        let samples: Vec<[[f32; 4]; 2]> = dt
            .iter()
            .map(|&dt| {
                let d = [0; 3].map(|_| r.range(-1.0, 1.0) as f32);
                [[0; 4].map(|_| r.range(-1.0, 1.0) as f32), [d[0], d[1], d[2], dt]]
            })
            .collect();
        m.one.push(&samples, &sh, &dt);
        if i % 11 == 5 {
            m.first.ranges.push([DROPPED, 0]);
            m.rest.push(&[], &[], &[]);
            continue;
        }
        let c = (r.next_u64() % (count as u64 + 1)) as usize;
        m.first.push(&samples[..c], &sh[..c], &dt[..c]);
        let opaque = opaque(&sh[..c], &dt[..c], min_alpha);
        if i % 13 == 7 && !opaque {
            m.rest.ranges.push([DROPPED, 0]);
        } else if opaque {
            m.rest.push(&[], &[], &[]);
        } else {
            m.rest.push(&samples[c..], &sh[c..], &dt[c..]);
        }
    }
    m
}

/// Geometry rows of σ̂ at `SIGMA_COL`, poison elsewhere.
fn geo_rows(sigma_hat: &[f32]) -> Vec<f32> {
    let mut geo = vec![f32::NAN; sigma_hat.len().max(1) * GEO_STRIDE as usize];
    for (i, &sh) in sigma_hat.iter().enumerate() {
        geo[i * GEO_STRIDE as usize + SIGMA_COL as usize] = sh;
    }
    geo
}

fn check(r: &mut SplitMix64, n_rays: usize, capacity: u32, min_alpha: f32) {
    let ctx = ctx();
    let m = random_march(r, n_rays, min_alpha as f64);
    let n = m.first.sigma_hat.len();
    let batch = ctx.storage_init(
        "batch",
        &[BatchGpu { n_rays: n_rays as u32, n_samples: n as u32, n_points: 0, first_ray: 0 }],
    );
    let marched = ctx.storage_init("marched", &m.first.ranges);
    let samples = ctx.storage_init("samples", &m.first.samples);
    let geo = ctx.storage_init("geo", &geo_rows(&m.first.sigma_hat));
    let rest = ctx.storage_init("rest", &m.rest.ranges);
    let mut rest_samples = m.rest.samples.clone();
    rest_samples.resize(rest_samples.len().max(2), [f32::NAN; 4]);
    let rest_samples = ctx.storage_init("rest samples", &rest_samples);
    let rest_geo = ctx.storage_init("rest geo", &geo_rows(&m.rest.sigma_hat));
    // Where the first round paused each ray: `end_opaque` ends the opaque ones only.
    let paused: Vec<[u32; 4]> = (0..n_rays as u32).map(|i| [i, 7, 3, RESUME_PAUSED]).collect();
    let resume = ctx.storage_init("resume", &paused);
    // Poisoned by the test context: every output.
    let kept_batch = ctx.storage("kept batch", 16);
    let kept = ctx.storage("kept", n_rays as u64 * 8);
    let kept_samples = ctx.storage("kept samples", capacity as u64 * 32);
    let vis = Visibility::new(ctx, MIN_T, GEO_STRIDE, SIGMA_COL).unwrap();
    if min_alpha > 0.0 {
        vis.set_min_alpha(ctx, min_alpha);
    }
    let bind = vis.bind(
        ctx,
        &VisibilityBuffers {
            batch: &batch,
            marched: &marched,
            samples: &samples,
            geo: &geo,
            resume: &resume,
            rest: &rest,
            rest_samples: &rest_samples,
            rest_geo: &rest_geo,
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
            resume: None,
        },
    );
    let nr = n_rays as u32;
    run(|pass| {
        vis.record_end_opaque(pass, &bind, nr);
        vis.record_count(pass, &bind, nr);
        grid.record_scan(pass, &scan, nr);
        vis.record_copy(pass, &bind, nr);
    });

    let (sh, dt) = m.first.f64s();
    let first = Round { ranges: &m.first.ranges, sigma_hat: &sh, dt: &dt };
    let (rsh, rdt) = m.rest.f64s();
    let second = Round { ranges: &m.rest.ranges, sigma_hat: &rsh, dt: &rdt };
    // The first round's opaque rays (and its dropped ones) are done; the others wait.
    let stop = Stop { min_transmittance: MIN_T as f64, min_tau: min_tau(min_alpha) as f64 };
    let ended = cpu::visibility::ended(&first, stop);
    let want_resume: Vec<[u32; 4]> =
        (0..n_rays).map(|i| if ended[i] { [0, 0, 0, RESUME_DONE] } else { paused[i] }).collect();
    assert_eq!(ctx.read_all::<[u32; 4]>(&resume).unwrap(), want_resume, "resume entries");
    let live_ended = (0..n_rays).filter(|&i| ended[i] && m.first.ranges[i][0] != DROPPED).count();
    assert!(
        live_ended >= n_rays / 10 && n_rays - live_ended >= n_rays / 10,
        "{live_ended} of {n_rays} rays opaque after the first round"
    );

    let (want, n_kept, source) = cpu::visibility::visibility(&first, &second, stop, capacity);
    let got_batch = ctx.read_all::<BatchGpu>(&kept_batch).unwrap()[0];
    assert_eq!((got_batch.n_rays, got_batch.n_samples), (nr, n_kept), "kept batch");
    // Rays cut short and rays kept whole, both in numbers (and past a small capacity, rays
    // dropped by the cut). A tenth each: past a small capacity about 30 rays live, and a fifth
    // failed one draw in 150 (5 of 31 cut short). Skipping leaves few rays whole.
    let total = |i: usize| m.first.ranges[i][1] + m.rest.ranges[i][1];
    let live: Vec<usize> = (0..n_rays).filter(|&i| want[i][0] != DROPPED && total(i) > 0).collect();
    let cut = live.iter().filter(|&&i| want[i][1] < m.one.ranges[i][1]).count();
    assert!(
        cut >= live.len() / 10 && (min_alpha > 0.0 || live.len() - cut >= live.len() / 10),
        "{cut} of {} rays cut short",
        live.len()
    );
    let marched_whole = |i: usize| m.first.ranges[i][0] != DROPPED && m.rest.ranges[i][0] != DROPPED;
    let dropped = (0..n_rays).filter(|&i| want[i][0] == DROPPED && marched_whole(i)).count();
    let all = cpu::visibility::visibility(&first, &second, stop, u32::MAX).1;
    assert_eq!(dropped > 0, all > capacity, "rays dropped by the capacity");
    let got: Vec<[u32; 2]> = ctx.read_all(&kept).unwrap();
    assert_eq!(got, want, "kept ranges");
    let got_samples: Vec<[f32; 4]> = ctx.read_all(&kept_samples).unwrap();
    for (k, &(round, src)) in source.iter().enumerate() {
        let from = if round == 0 { &m.first.samples } else { &m.rest.samples };
        for h in 0..2 {
            let (g, w) = (got_samples[2 * k + h], from[2 * src as usize + h]);
            assert_eq!(g.map(f32::to_bits), w.map(f32::to_bits), "kept sample {k} (round {round}, {src})");
        }
    }
    // Past the kept set the buffer keeps its poison.
    assert!(
        got_samples[2 * n_kept as usize..].iter().flatten().all(|v| v.is_nan()),
        "written past the kept set"
    );

    // With min_alpha, faint samples are left out in numbers, within rays as well as after.
    if min_alpha > 0.0 {
        let all = Stop { min_tau: 0.0, ..stop };
        let (unskipped, ..) = cpu::visibility::visibility(&first, &second, all, u32::MAX);
        let (skipped, ..) = cpu::visibility::visibility(&first, &second, stop, u32::MAX);
        let fewer = live.iter().filter(|&&i| skipped[i][1] < unskipped[i][1]).count();
        assert!(fewer >= live.len() / 4, "{fewer} of {} rays kept fewer samples", live.len());
        let gapped = |i: &&usize| {
            let [at, n] = want[**i];
            let ray = &source[at as usize..(at + n) as usize];
            ray.windows(2).any(|w| w[0].0 == w[1].0 && w[1].1 > w[0].1 + 1)
        };
        let inner = live.iter().filter(gapped).count();
        assert!(inner >= live.len() / 10, "{inner} of {} rays skip samples between kept ones", live.len());
    }

    // The two rounds keep what one march of the same rays keeps, ray by ray.
    let (osh, odt) = m.one.f64s();
    let one = Round { ranges: &m.one.ranges, sigma_hat: &osh, dt: &odt };
    let none: Vec<[u32; 2]> = vec![[0, 0]; n_rays];
    let empty = Round { ranges: &none, sigma_hat: &[], dt: &[] };
    let (one_kept, ..) = cpu::visibility::visibility(&one, &empty, stop, u32::MAX);
    let (two_kept, ..) = cpu::visibility::visibility(&first, &second, stop, u32::MAX);
    for i in 0..n_rays {
        if two_kept[i][0] != DROPPED {
            assert_eq!(two_kept[i][1], one_kept[i][1], "ray {i}: kept samples over two rounds and one");
        }
    }
}

#[test]
fn visibility_matches_reference() {
    let mut r = rng("visibility");
    check(&mut r, 700, 1 << 16, 0.0);
}

#[test]
fn visibility_skips_faint_samples() {
    let mut r = rng("visibility faint");
    check(&mut r, 700, 1 << 16, 0.01);
}

#[test]
fn visibility_drops_rays_past_the_capacity() {
    let mut r = rng("visibility capacity");
    // About a third of the kept samples fit: the rays after the cut are dropped.
    check(&mut r, 300, 600, 0.01);
}
