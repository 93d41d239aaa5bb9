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
