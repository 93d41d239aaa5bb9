use wgnerf::cpu;
use wgnerf::kernels::rounds::{RoundStateGpu, Rounds, RoundsGpu};
use wgnerf::kernels::BatchGpu;
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{ctx, rng, run};

fn random_settings(r: &mut SplitMix64) -> RoundsGpu {
    let tile_rays = 1 + (r.next_u64() % 8192) as u32;
    RoundsGpu {
        tile_rays,
        capacity: tile_rays * (1 + (r.next_u64() % 96) as u32),
        max_samples: 1 + (r.next_u64() % 2048) as u32,
        first: 1 + (r.next_u64() % 16) as u32,
    }
}

/// `start` and `size` against the reference on random settings and states (many rays going,
/// few, none; early rounds and rounds past the doubling's end): exactly, and every size fits
/// the tile's room shared among the rays going.
#[test]
fn rounds_match_reference() {
    let ctx = ctx();
    let mut r = rng("rounds");
    for case in 0..200 {
        let prm = random_settings(&mut r);
        let n_rays = 1 + (r.next_u64() % prm.tile_rays as u64) as u32;
        let sizing = Rounds::new(ctx, prm).unwrap();
        let batch =
            ctx.storage_init("batch", &[BatchGpu { n_rays, n_samples: 7, n_points: 0, first_ray: 0 }]);
        let bind = sizing.bind(ctx, &batch);
        ctx.poison(&sizing.state);
        run(|pass| sizing.record_start(pass, &bind));
        let got: RoundStateGpu = ctx.read_all(&sizing.state).unwrap()[0];
        assert_eq!(
            got,
            RoundStateGpu { alive: n_rays, round: 0, round_samples: 0, _pad: 0 },
            "start, case {case}"
        );
        let alive = match case % 4 {
            0 => 0,
            1 => n_rays,
            _ => (r.next_u64() % (n_rays as u64 + 1)) as u32,
        };
        let round = if case % 5 == 0 { 16 + (r.next_u64() % 30) as u32 } else { (r.next_u64() % 8) as u32 };
        let state = RoundStateGpu { alive, round, round_samples: r.next_u64() as u32, _pad: 0 };
        ctx.queue.write_buffer(&sizing.state, 0, bytemuck::bytes_of(&state));
        run(|pass| sizing.record_size(pass, &bind));
        let got: RoundStateGpu = ctx.read_all(&sizing.state).unwrap()[0];
        let want = cpu::rounds::size(&prm, state);
        assert_eq!(got, want, "size, case {case}: {prm:?}, {state:?}");
        let k = got.round_samples as u64;
        assert!(k >= 1 && k <= prm.max_samples.max(1) as u64, "case {case}: {k} samples a ray");
        if alive > 0 && alive <= prm.capacity {
            assert!(k * alive as u64 <= prm.capacity as u64, "case {case}: {k} x {alive} rays past the room");
        }
    }
}

/// However the rays going fall from round to round, `to_finish` rounds give a ray that never
/// ends `max_samples` samples: a texture render's fixed rounds take every ray to its end.
#[test]
fn rounds_to_finish_take_every_ray_to_its_end() {
    let ctx = ctx();
    let mut r = rng("rounds_to_finish");
    for case in 0..300 {
        let prm = random_settings(&mut r);
        let rounds = Rounds::new(ctx, prm).unwrap().to_finish();
        let mut alive = prm.tile_rays;
        let mut state = RoundStateGpu { alive, ..Default::default() };
        let mut marched = 0u64;
        for _ in 0..rounds {
            state = cpu::rounds::size(&prm, RoundStateGpu { alive, ..state });
            marched += state.round_samples as u64;
            alive = match r.next_u64() % 3 {
                0 => alive,
                1 => alive.div_ceil(2),
                _ => 1 + (r.next_u64() % alive as u64) as u32,
            };
        }
        assert!(
            marched >= prm.max_samples as u64,
            "case {case}: {marched} samples in {rounds} rounds, {prm:?}"
        );
        assert!(
            rounds <= 3 + prm.max_samples.div_ceil(prm.first.min(prm.capacity / prm.tile_rays).max(1)),
            "case {case}: {rounds} rounds"
        );
    }
}
