use wgnerf::cpu;
use wgnerf::estimator::{MarchIo, MarchSettings, OccupancyGrid, SceneCube};
use wgnerf::kernels::dispatch_args::DispatchArgs;
use wgnerf::kernels::march::{block_sums_len, March, MarchBuffers, MarchGpu, DROPPED, RESUME_DONE};
use wgnerf::kernels::BatchGpu;
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{ctx, rng, run};

/// Rays from around and inside the cube: most towards a point in it, some along a grid
/// axis or exactly parallel to a face, some missing it.
fn random_rays(r: &mut SplitMix64, cube: &SceneCube, n: usize) -> Vec<[f32; 4]> {
    let c = cube.lo.map(|l| l as f64 + cube.size as f64 / 2.0);
    let s = cube.size as f64;
    let mut out = Vec::new();
    for i in 0..n {
        let o: [f64; 3] = if i % 5 == 0 {
            [0; 3].map(|_| r.range(-0.4, 0.4) * s)
        } else {
            [0; 3].map(|_| r.range(-1.5, 1.5) * s)
        };
        let o = [0, 1, 2].map(|a| c[a] + o[a]);
        let target = [0; 3].map(|_| r.range(-0.5, 0.5) * s);
        let mut d: [f64; 3] = match i % 10 {
            0 => [0; 3].map(|_| r.range(-1.0, 1.0)),
            _ => [0, 1, 2].map(|a| c[a] + target[a] - o[a]),
        };
        if i % 7 == 3 {
            d[(i / 7) % 3] = 0.0;
        }
        let scale = r.range(0.3, 2.0) / d.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
        let d = d.map(|v| (v * scale) as f32);
        let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        out.push([o[0] as f32, o[1] as f32, o[2] as f32, norm]);
        out.push([d[0], d[1], d[2], 0.0]);
    }
    out
}

/// Occupied cells in blobs (runs along x), so rays see both long empty stretches and
/// occupied ones.
fn blobby_bits(r: &mut SplitMix64, res: u32) -> Vec<u32> {
    let n = res.pow(3) as usize;
    let mut w = vec![0u32; n / 32];
    let mut c = 0;
    while c < n {
        let run = 1 + (r.next_u64() % 12) as usize;
        let on = r.next_f64() < 0.3;
        for i in c..(c + run).min(n) {
            if on {
                w[i / 32] |= 1 << (i % 32);
            }
        }
        c += run;
    }
    w
}

struct Setup {
    grid: OccupancyGrid,
    rays: Vec<[f32; 4]>,
    bits: Vec<u32>,
}

fn setup(r: &mut SplitMix64, res: u32, n_rays: usize, steps: u32) -> Setup {
    let ctx = ctx();
    let cube = SceneCube { lo: [0; 3].map(|_| r.range(-2.0, 1.0) as f32), size: r.range(0.5, 4.0) as f32 };
    let bits = blobby_bits(r, res);
    let grid = OccupancyGrid::new(ctx, cube, res, &bits, cube.dt(steps)).unwrap();
    let rays = random_rays(r, &cube, n_rays);
    Setup { grid, rays, bits }
}

struct Marched {
    ranges: Vec<[u32; 2]>,
    samples: Vec<[[f32; 4]; 2]>,
    n_samples: u32,
}

/// A crop box inside the cube, in its unit coordinates.
type Crop = Option<([f32; 3], [f32; 3])>;

fn params(s: &Setup, settings: &MarchSettings, crop: Crop) -> MarchGpu {
    let prm = s.grid.march_params(settings);
    crop.map_or(prm, |(lo, hi)| prm.cropped(lo, hi))
}

fn march(s: &Setup, settings: &MarchSettings, indirect: bool) -> Marched {
    march_cropped(s, settings, None, indirect)
}

fn march_cropped(s: &Setup, settings: &MarchSettings, crop: Crop, indirect: bool) -> Marched {
    let ctx = ctx();
    let n = (s.rays.len() / 2) as u32;
    let params = ctx.uniform_init("march params", &params(s, settings, crop));
    let batch =
        ctx.storage_init("batch", &[BatchGpu { n_rays: n, n_samples: u32::MAX, n_points: 0, first_ray: 0 }]);
    let rays = ctx.storage_init("rays", &s.rays);
    let ranges = ctx.storage("ray ranges", n as u64 * 8);
    let blocks = ctx.storage("block sums", block_sums_len(n) as u64 * 4);
    let samples = ctx.storage("samples", settings.capacity as u64 * 32);
    let bind = s.grid.bind_march(
        ctx,
        &MarchIo {
            params: &params,
            batch: &batch,
            rays: &rays,
            ray_ranges: &ranges,
            block_sums: &blocks,
            samples: &samples,
            resume: None,
        },
    );
    if indirect {
        let args = DispatchArgs::new(ctx).unwrap();
        let args_bind = args.bind(ctx, &batch);
        run(|pass| args.record(pass, &args_bind));
        run(|pass| s.grid.record_march(pass, &bind, 0, Some(&args)));
    } else {
        run(|pass| s.grid.record_march(pass, &bind, n, None));
    }
    let n_samples = ctx.read_all::<BatchGpu>(&batch).unwrap()[0].n_samples;
    let ranges: Vec<[u32; 2]> = ctx.read_all(&ranges).unwrap();
    let samples: Vec<[[f32; 4]; 2]> = ctx
        .read(&samples, 0, 2 * n_samples as usize)
        .unwrap()
        .chunks(2)
        .map(|c: &[[f32; 4]]| [c[0], c[1]])
        .collect();
    Marched { ranges, samples, n_samples }
}

/// The reference's samples of every ray, and the GPU's packing checked against them.
fn check(s: &Setup, settings: &MarchSettings, got: &Marched) -> u32 {
    check_cropped(s, settings, None, got)
}

fn check_cropped(s: &Setup, settings: &MarchSettings, crop: Crop, got: &Marched) -> u32 {
    let prm = params(s, settings, crop);
    let n = s.rays.len() / 2;
    let want: Vec<_> = (0..n as u32).map(|r| cpu::march::march_ray(&prm, &s.rays, &s.bits, r)).collect();
    let counts: Vec<u32> = want.iter().map(|w| w.len() as u32).collect();
    let (ranges, n_samples) = cpu::march::pack(&counts, settings.capacity);
    assert_eq!(got.n_samples, n_samples, "batch.n_samples");
    for r in 0..n {
        assert_eq!(got.ranges[r], ranges[r], "ray {r}: (first, count) of {} samples", counts[r]);
        if ranges[r][0] == DROPPED {
            continue;
        }
        let first = ranges[r][0] as usize;
        for (k, w) in want[r].iter().enumerate() {
            let g = got.samples[first + k];
            assert_eq!(
                g.map(|v| v.map(f32::to_bits)),
                w.map(|v| v.map(f32::to_bits)),
                "ray {r} sample {k}: GPU {g:?} vs reference {w:?}"
            );
        }
    }
    counts.iter().sum()
}

/// Training (jittered) and rendering marches produce the reference's samples bit for bit;
/// rays past a workgroup and not a multiple of it.
#[test]
fn march_matches_reference() {
    let mut r = rng("march");
    let s = setup(&mut r, 32, 300, 1024);
    for training in [true, false] {
        let settings = MarchSettings {
            training,
            seed: r.next_u64() as u32,
            step: (r.next_u64() % 100_000) as u32,
            capacity: 300 * 1024,
            max_samples_per_ray: 1024,
        };
        let got = march(&s, &settings, false);
        let total = check(&s, &settings, &got);
        assert!(total > 300 * 20, "enough samples to mean something: {total}");
        // Samples lie on the ray, in order, dt apart on the lattice or further.
        for w in got.samples.windows(2) {
            if w[0][1] == w[1][1] && w[1][0][3] > w[0][0][3] {
                let gap = (w[1][0][3] - w[0][0][3]) / w[0][1][3];
                assert!(gap > 0.999, "samples at least dt apart: {gap}");
            }
        }
    }
}

/// The unbounded march (space beyond the cube contracted into the grid) produces the
/// reference's samples bit for bit, from cameras inside and outside the cube: in the grid,
/// in order along each ray, a cube step apart or more inside the cube, reaching far beyond it.
#[test]
fn contracted_march_matches_reference() {
    let mut r = rng("march_contracted");
    let mut s = setup(&mut r, 32, 300, 512);
    s.grid.contract = true;
    for training in [true, false] {
        let settings = MarchSettings {
            training,
            seed: r.next_u64() as u32,
            step: (r.next_u64() % 1000) as u32,
            capacity: 300 * 1024,
            max_samples_per_ray: 1024,
        };
        let got = march(&s, &settings, false);
        let total = check(&s, &settings, &got);
        assert!(total > 300 * 20, "enough samples to mean something: {total}");
        let size = s.grid.cube.size;
        let (mut outer, mut far) = (0, 0);
        for w in got.samples.windows(2) {
            let (a, b) = (w[0], w[1]);
            assert!(a[0][..3].iter().all(|u| (0.0..=1.0).contains(u)), "a sample outside the grid: {a:?}");
            let inner = |p: &[f32; 4]| p[..3].iter().all(|u| *u > 0.25 && *u < 0.75);
            outer += !inner(&a[0]) as u32;
            far += (a[0][3] > 4.0 * size) as u32;
            if a[1] == b[1] && b[0][3] > a[0][3] && inner(&a[0]) && inner(&b[0]) {
                let gap = (b[0][3] - a[0][3]) / s.grid.dt;
                assert!(gap > 0.999, "inner samples at least a step apart: {gap}");
            }
        }
        assert!(outer > 100 && far > 10, "samples beyond the cube ({outer}) and far beyond it ({far})");
    }
    // A crop box in the cube's unit coordinates, beyond the cube too: the reference's samples.
    let settings =
        MarchSettings { training: true, seed: 3, step: 4, capacity: 300 * 1024, max_samples_per_ray: 1024 };
    let crop = Some(([-0.5, 0.2, 0.1], [1.2, 0.9, 2.0]));
    let got = march_cropped(&s, &settings, crop, false);
    assert!(check_cropped(&s, &settings, crop, &got) > 300, "samples in the crop box");
}

/// The contraction and its inverse: points of the cube stay (the cube fills the grid's middle
/// half), points beyond it come back from the shell around.
#[test]
fn uncontract_inverts_the_contraction() {
    let mut r = rng("uncontract");
    for i in 0..2000 {
        let scale = [0.5, 2.0, 50.0, 400.0][i % 4];
        let p: [f32; 3] = [0; 3].map(|_| (0.5 + r.range(-scale, scale)) as f32);
        let (u, n) = wgnerf::estimator::contract_unit(p);
        assert!(u.iter().all(|v| (0.0..=1.0).contains(v)), "{p:?} -> {u:?}");
        if n <= 1.0 {
            assert!(u.iter().all(|v| (0.25..=0.75).contains(v)), "{p:?} in the cube -> {u:?}");
        }
        let back = wgnerf::estimator::uncontract(wgnerf::glam::DVec3::from(u.map(f64::from)));
        for a in 0..3 {
            let err = (back[a] - p[a] as f64).abs() / (p[a] as f64 - 0.5).abs().max(1.0);
            assert!(err < 1e-3 * n.max(1.0) as f64, "{p:?} -> {u:?} -> {back:?}");
        }
    }
}

/// A crop box: the samples match the reference's bit for bit, and every one lies inside the
/// box (what lies outside is never sampled), though the uncropped march samples outside it.
#[test]
fn march_crops_to_a_box() {
    let mut r = rng("march_crop");
    let s = setup(&mut r, 32, 300, 1024);
    let lo: [f32; 3] = [0; 3].map(|_| r.range(0.1, 0.4) as f32);
    let hi: [f32; 3] = [0; 3].map(|_| r.range(0.6, 0.9) as f32);
    let inside = |p: &[f32; 4]| (0..3).all(|a| p[a] >= lo[a] - 1e-5 && p[a] <= hi[a] + 1e-5);
    for training in [true, false] {
        let settings = MarchSettings {
            training,
            seed: r.next_u64() as u32,
            step: 9,
            capacity: 300 * 1024,
            max_samples_per_ray: 1024,
        };
        let got = march_cropped(&s, &settings, Some((lo, hi)), false);
        let total = check_cropped(&s, &settings, Some((lo, hi)), &got);
        assert!(total > 300, "samples inside the box: {total}");
        let out = got.samples.iter().filter(|p| !inside(&p[0])).count();
        assert_eq!(out, 0, "{out} of {total} samples outside the crop box");
        let all = march(&s, &settings, false);
        assert!(all.samples.iter().any(|p| !inside(&p[0])), "the uncropped march samples outside the box");
    }
}

/// A per-ray cap, and a capacity that cuts through the batch: the rays that do not fit
/// entirely are dropped, the rest packed as before.
#[test]
fn march_drops_rays_past_capacity() {
    let mut r = rng("march_capacity");
    let s = setup(&mut r, 16, 200, 512);
    let settings =
        MarchSettings { training: true, seed: 7, step: 3, capacity: 200 * 64, max_samples_per_ray: 40 };
    let all = march(&s, &settings, false);
    let total = check(&s, &settings, &all);
    assert!(all.ranges.iter().all(|r| r[1] <= 40), "max samples per ray");
    let capacity = (total as f64 * r.range(0.3, 0.7)) as u32;
    let cut = MarchSettings { capacity, ..settings };
    let got = march(&s, &cut, false);
    check(&s, &cut, &got);
    assert!(got.n_samples <= capacity && got.ranges.iter().any(|r| r[0] == DROPPED), "some rays dropped");
}

/// The scan over more than 256 blocks of rays (several per invocation of the block pass),
/// dispatched indirectly from `batch.n_rays`, with a capacity cut.
#[test]
fn march_scan_spans_many_blocks_indirect() {
    let mut r = rng("march_scan");
    let n_rays = 64 * 300 + 1 + (r.next_u64() % 5000) as usize;
    let s = setup(&mut r, 16, n_rays, 48);
    let settings = MarchSettings {
        training: true,
        seed: 11,
        step: 5,
        capacity: n_rays as u32 * 64,
        max_samples_per_ray: 1024,
    };
    let got = march(&s, &settings, true);
    let total = check(&s, &settings, &got);
    let cut = MarchSettings { capacity: total - total / 3, ..settings };
    let got = march(&s, &cut, true);
    check(&s, &cut, &got);
}

/// A render's march in rounds, with the room of a round too small for every ray: each round's
/// packing, samples and `resume` entries are the reference's bit for bit (a dropped ray keeps
/// its entry and waits), and a ray's samples over all its rounds are the one march's.
#[test]
fn march_in_rounds_resumes_the_one_march() {
    let ctx = ctx();
    let mut r = rng("march_rounds");
    for contract in [false, true] {
        let mut s = setup(&mut r, 32, 300, 512);
        s.grid.contract = contract;
        let n = (s.rays.len() / 2) as u32;
        let capacity = n * 4;
        let settings =
            MarchSettings { training: false, seed: 0, step: 0, capacity, max_samples_per_ray: 1024 };
        let whole = params(&s, &settings, None);
        let march = March::new(ctx).unwrap();
        let prm = ctx.uniform_init("march params", &whole);
        let batch =
            ctx.storage_init("batch", &[BatchGpu { n_rays: n, n_samples: 0, n_points: 0, first_ray: 0 }]);
        let rays = ctx.storage_init("rays", &s.rays);
        let ranges = ctx.storage("ray ranges", n as u64 * 8);
        let blocks = ctx.storage("block sums", block_sums_len(n) as u64 * 4);
        let samples = ctx.storage("samples", capacity as u64 * 32);
        // What an earlier march left: the first round starts afresh (`fresh`), as a training
        // step's does, with room for all its rays (a ray it dropped would keep this entry).
        let stale: Vec<[u32; 4]> = (0..n).map(|_| [0; 4].map(|_| r.next_u64() as u32 % 3)).collect();
        let resume = ctx.storage_init("resume", &stale);
        let bind = march.bind(
            ctx,
            &MarchBuffers {
                params: &prm,
                batch: &batch,
                rays: &rays,
                bits: &s.grid.bits,
                ray_ranges: &ranges,
                block_sums: &blocks,
                samples: &samples,
                resume: &resume,
            },
        );
        let mut state = stale.clone();
        let mut marched: Vec<Vec<[[f32; 4]; 2]>> = vec![Vec::new(); n as usize];
        let (mut rounds, mut dropped) = (0, 0);
        while state.iter().any(|e| e[3] != RESUME_DONE) {
            rounds += 1;
            assert!(rounds < 5000, "rays still marching after {rounds} rounds");
            let round = if rounds == 1 {
                MarchGpu { round_samples: 1 + (r.next_u64() % 4) as u32, fresh: 1, ..whole }
            } else {
                MarchGpu { round_samples: 1 + (r.next_u64() % 16) as u32, ..whole }
            };
            ctx.queue.write_buffer(&prm, 0, bytemuck::bytes_of(&round));
            ctx.poison(&ranges);
            ctx.poison(&samples);
            run(|pass| march.record(pass, &bind, n));
            let want: Vec<_> = (0..n)
                .map(|i| cpu::march::march_round(&round, &s.rays, &s.bits, i, state[i as usize]))
                .collect();
            let counts: Vec<u32> = want.iter().map(|w| w.0.len() as u32).collect();
            let (want_ranges, want_n) = cpu::march::pack(&counts, capacity);
            let got_n = ctx.read_all::<BatchGpu>(&batch).unwrap()[0].n_samples;
            assert_eq!(got_n, want_n, "round {rounds}: batch.n_samples");
            let got_ranges: Vec<[u32; 2]> = ctx.read_all(&ranges).unwrap();
            let got: Vec<[f32; 4]> = ctx.read(&samples, 0, 2 * want_n as usize).unwrap();
            for i in 0..n as usize {
                assert_eq!(got_ranges[i], want_ranges[i], "round {rounds}, ray {i}: (first, count)");
                if want_ranges[i][0] == DROPPED {
                    dropped += 1;
                    continue;
                }
                let first = want_ranges[i][0] as usize;
                for (k, w) in want[i].0.iter().enumerate() {
                    let g = [got[2 * (first + k)], got[2 * (first + k) + 1]];
                    assert_eq!(
                        g.map(|v| v.map(f32::to_bits)),
                        w.map(|v| v.map(f32::to_bits)),
                        "round {rounds}, ray {i}, sample {k}"
                    );
                }
                marched[i].extend(&want[i].0);
                state[i] = want[i].1;
            }
            let got_state: Vec<[u32; 4]> = ctx.read_all(&resume).unwrap();
            assert_eq!(got_state, state, "round {rounds}: resume entries");
        }
        assert!(dropped > 0 && rounds > 3, "{rounds} rounds, {dropped} rays dropped in some round");
        let mut total = 0;
        for i in 0..n {
            let one = cpu::march::march_ray(&whole, &s.rays, &s.bits, i);
            total += one.len();
            assert!(one == marched[i as usize], "ray {i}: its rounds' samples are not the one march's");
        }
        assert!(total > 300 * 20, "enough samples to mean something: {total}");
    }
}

/// Marching throughput at res 128 on this adapter (`cargo test --release -p wgnerf-tests
/// --test kernels -- --ignored march_bench --nocapture`).
#[test]
#[ignore]
fn march_bench() {
    let ctx = ctx();
    let mut r = rng("march_bench");
    let s = setup(&mut r, 128, 1 << 14, 1024);
    let n = (s.rays.len() / 2) as u32;
    let settings =
        MarchSettings { training: true, seed: 1, step: 1, capacity: n * 240, max_samples_per_ray: 1024 };
    let params = s.grid.march_params_buffer(ctx);
    s.grid.write_march_params(ctx, &params, &settings);
    let batch = ctx.storage_init("batch", &[BatchGpu { n_rays: n, n_samples: 0, n_points: 0, first_ray: 0 }]);
    let rays = ctx.storage_init("rays", &s.rays);
    let ranges = ctx.storage("ray ranges", n as u64 * 8);
    let blocks = ctx.storage("block sums", block_sums_len(n) as u64 * 4);
    let samples = ctx.storage("samples", settings.capacity as u64 * 32);
    let bind = s.grid.bind_march(
        ctx,
        &MarchIo {
            params: &params,
            batch: &batch,
            rays: &rays,
            ray_ranges: &ranges,
            block_sums: &blocks,
            samples: &samples,
            resume: None,
        },
    );
    run(|pass| s.grid.record_march(pass, &bind, n, None));
    let reps = 5;
    let t = std::time::Instant::now();
    for _ in 0..reps {
        run(|pass| s.grid.record_march(pass, &bind, n, None));
    }
    let secs = t.elapsed().as_secs_f64() / reps as f64;
    let n_samples = ctx.read_all::<BatchGpu>(&batch).unwrap()[0].n_samples;
    eprintln!(
        "march res 128: {n} rays, {n_samples} samples in {:.1} ms: {:.2} M rays/s, {:.1} M samples/s",
        secs * 1e3,
        n as f64 / secs / 1e6,
        n_samples as f64 / secs / 1e6
    );
}
