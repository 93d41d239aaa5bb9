use wgnerf::cpu;
use wgnerf::estimator::{OccupancyGrid, SceneCube};
use wgnerf::kernels::occupancy::Activation;
use wgnerf::kernels::BatchGpu;
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{assert_close, ctx, rng, run};

fn random_bits(r: &mut SplitMix64, n_cells: u32, p: f64) -> Vec<u32> {
    let mut w = vec![0u32; (n_cells / 32) as usize];
    for c in 0..n_cells as usize {
        if r.next_f64() < p {
            w[c / 32] |= 1 << (c % 32);
        }
    }
    w
}

fn cube() -> SceneCube {
    SceneCube { lo: [-1.5, -1.0, -2.0], size: 3.0 }
}

/// Warm-up (every cell) and later updates (uniform and occupied draws) pick the reference's
/// points bit for bit, and say how many in `batch.n_points`.
#[test]
fn occupancy_points_match_reference() {
    let ctx = ctx();
    let mut r = rng("occupancy_points");
    let res = 16;
    let mask = random_bits(&mut r, res * res * res, 0.8);
    let grid = OccupancyGrid::new(ctx, cube(), res, &mask, cube().dt(1024)).unwrap();
    let bits = random_bits(&mut r, grid.n_cells(), 0.1);
    ctx.queue.write_buffer(&grid.bits, 0, bytemuck::cast_slice(&bits));
    let batch = ctx.storage_init("batch", &[BatchGpu::default()]);
    let field = ctx.storage("field", 4);
    let bind = grid.bind_update(ctx, &batch, &field, 0, 1);
    let seed = r.next_u64() as u32;
    for step in [0u32, 16 * (16 + (r.next_u64() % 1000) as u32)] {
        ctx.poison(&grid.points);
        run(|pass| grid.record_points(ctx, pass, &bind, step, seed));
        let prm = grid.update_params(step, seed);
        let want = cpu::occupancy::points(&prm, &bits);
        let got: Vec<[f32; 4]> = ctx.read(&grid.points, 0, prm.n_points as usize).unwrap();
        let n: Vec<BatchGpu> = ctx.read_all(&batch).unwrap();
        assert_eq!(n[0].n_points, prm.n_points, "step {step}: batch.n_points");
        for (p, (g, w)) in got.iter().zip(&want).enumerate() {
            assert_eq!(g.map(f32::to_bits), w.map(f32::to_bits), "step {step} point {p}");
        }
        let cells: Vec<u32> = got.iter().map(|p| p[3].to_bits()).collect();
        if step == 0 {
            assert!(cells.iter().enumerate().all(|(i, &c)| c == i as u32), "warm-up: point p in cell p");
        } else {
            // The second half is drawn among the occupied cells: far more of them are.
            let occ = |s: &[u32]| s.iter().filter(|&&c| bits[c as usize / 32] >> (c % 32) & 1 == 1).count();
            let q = cells.len() / 2;
            assert!(occ(&cells[q..]) > 3 * occ(&cells[..q]), "occupied draws favour occupied cells");
        }
    }
}

/// Max over the points, decay, mask, mean and bitfield against the reference, for both
/// activations, twice in a row (the per-cell max is cleared between updates).
#[test]
fn occupancy_update_matches_reference() {
    let ctx = ctx();
    let mut r = rng("occupancy_update");
    let res = 32;
    let n = res * res * res;
    for activation in [Activation::Exp, Activation::Relu] {
        let mask = random_bits(&mut r, n, 0.7);
        let dt = cube().dt(1024);
        let grid = OccupancyGrid::with_activation(ctx, cube(), res, &mask, dt, activation).unwrap();
        let start: Vec<f32> = (0..n).map(|_| r.range(0.0, 0.05) as f32).collect();
        ctx.queue.write_buffer(&grid.density, 0, bytemuck::cast_slice(&start));
        let batch = ctx.storage_init("batch", &[BatchGpu::default()]);
        let (col, stride) = (1u32, 3u32);
        let seed = r.next_u64() as u32;
        let mut density = start;
        for step in [512u32, 528] {
            let m = grid.n_points(step) as usize;
            let pre: Vec<f32> = (0..m * stride as usize).map(|_| r.range(-6.0, 4.0) as f32).collect();
            let field = ctx.storage_init("field", &pre);
            let bind = grid.bind_update(ctx, &batch, &field, col, stride);
            ctx.poison(&grid.bits);
            ctx.poison(&grid.stats);
            run(|pass| {
                grid.record_points(ctx, pass, &bind, step, seed);
                grid.record_update(pass, &bind, step);
            });
            let points: Vec<[f32; 4]> = ctx.read(&grid.points, 0, m).unwrap();
            let cells: Vec<u32> = points.iter().map(|p| p[3].to_bits()).collect();
            let pre_col: Vec<f32> = (0..m).map(|p| pre[p * stride as usize + col as usize]).collect();
            let (want, want_mean) = cpu::occupancy::update(&density, &cells, &pre_col, &mask, dt, activation);
            let got: Vec<f32> = ctx.read_all(&grid.density).unwrap();
            assert_close(&format!("{activation:?} density"), &got, &want, 1e-5, 1e-6);
            for c in 0..n as usize {
                if mask[c / 32] >> (c % 32) & 1 == 0 {
                    assert_eq!(got[c], 0.0, "masked cell {c}");
                }
            }
            let stats: Vec<f32> = ctx.read(&grid.stats, 0, 2).unwrap();
            assert_close("mean", &stats[..1], &[want_mean], 1e-5, 0.0);
            assert_eq!(grid.read_mean(ctx).unwrap(), stats[0]);
            assert_eq!(stats[1], cpu::occupancy::threshold(stats[0]), "threshold");
            let bits: Vec<u32> = ctx.read_all(&grid.bits).unwrap();
            assert_eq!(bits, cpu::occupancy::bits(&got, stats[1]), "bitfield of the GPU's density");
            let ones: u32 = bits.iter().map(|w| w.count_ones()).sum();
            assert!(ones > 0 && ones < n, "some cells occupied, not all ({ones})");
            density = got;
        }
    }
}

#[test]
fn scene_cube_from_a_box_and_from_cameras() {
    let c = SceneCube::around([-1.0, -2.0, 0.0], [1.0, 2.0, 1.0]);
    assert_eq!(c, SceneCube { lo: [-2.0, -2.0, -1.5], size: 4.0 });
    assert_eq!(c.to_unit([0.0, 0.0, 0.5]), [0.5, 0.5, 0.5]);
    let mut r = rng("scene_cube");
    let cams: Vec<_> = (0..12).map(|_| super::random_camera(&mut r, 40, 30)).collect();
    let cube = SceneCube::from_cameras(&cams).unwrap();
    // The cameras look within 0.2 of the origin from 3.5 to 4.5 away.
    let centre = cube.lo.map(|l| l as f64 + cube.size as f64 / 2.0);
    assert!(centre.iter().all(|v| v.abs() < 0.35), "centre {centre:?}");
    assert!(cube.size > 1.0 && cube.size < 9.0, "side {}", cube.size);
    assert!(SceneCube::from_cameras(&cams[..1]).is_err(), "one camera fixes no point");
}

#[test]
fn visible_cells_are_the_ones_in_front_of_a_camera_and_in_its_image() {
    let mut r = rng("visible_cells");
    let cams: Vec<_> = (0..3).map(|_| super::random_camera(&mut r, 40, 30)).collect();
    let res = 16;
    // Larger than the cameras' distance: cells behind all of them exist.
    let cube = SceneCube { lo: [-10.0; 3], size: 20.0 };
    let mask = wgnerf::estimator::visible_cells(&cams, &cube, res, false);
    let seen = |c: u32| mask[c as usize / 32] >> (c % 32) & 1 == 1;
    assert!(seen(8 + 8 * res + 8 * res * res), "the cameras look at the centre");
    let ones: u32 = mask.iter().map(|w| w.count_ones()).sum();
    assert!(ones < res.pow(3), "some cells unseen ({ones})");
    // A cube behind a camera is unseen by it.
    let cam = &cams[0];
    let behind = cam.origin() - cam.c2w.transform_vector3(glam::DVec3::Z).normalize() * 5.0;
    let lo = (behind - glam::DVec3::splat(0.5)).as_vec3().to_array();
    let far = wgnerf::estimator::visible_cells(&cams[..1], &SceneCube { lo, size: 1.0 }, res, false);
    assert!(far.iter().all(|&w| w == 0), "cells behind the camera are unseen");
}

/// Update cost at res 128 on this adapter (`cargo test --release -p wgnerf-tests --test kernels
/// -- --ignored occupancy_bench --nocapture`).
#[test]
#[ignore]
fn occupancy_bench() {
    let ctx = ctx();
    let res = 128;
    let n = res * res * res;
    let mask = vec![u32::MAX; (n / 32) as usize];
    let grid = OccupancyGrid::new(ctx, cube(), res, &mask, cube().dt(1024)).unwrap();
    let batch = ctx.storage_init("batch", &[BatchGpu::default()]);
    let field = ctx.storage_init("field", &vec![-3.0f32; n as usize]);
    let bind = grid.bind_update(ctx, &batch, &field, 0, 1);
    for step in [0u32, 512] {
        let reps = 5;
        let t = std::time::Instant::now();
        for i in 0..reps {
            run(|pass| {
                grid.record_points(ctx, pass, &bind, step + 16 * i, 1);
                grid.record_update(pass, &bind, step + 16 * i);
            });
        }
        let ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
        eprintln!("res {res} update at step {step}: {} points, {ms:.1} ms", grid.n_points(step));
        let t = std::time::Instant::now();
        run(|pass| grid.record_points(ctx, pass, &bind, step, 1));
        let points = t.elapsed().as_secs_f64() * 1e3;
        let t = std::time::Instant::now();
        run(|pass| grid.record_update(pass, &bind, step));
        eprintln!("  of which points {points:.1} ms, the rest {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    }
}
