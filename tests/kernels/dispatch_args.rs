use wgnerf::kernels::dispatch_args::{DispatchArgs, ENTRIES};
use wgnerf::kernels::BatchGpu;
use wgnerf_tests::{ctx, rng, run};

/// Every entry covers its count in whole workgroups, split over y past 32768 groups.
#[test]
fn dispatch_args_cover_the_batch() {
    let ctx = ctx();
    let mut r = rng("dispatch_args");
    let kernel = DispatchArgs::new(ctx).unwrap();
    for batch in [
        BatchGpu { n_rays: 0, n_samples: 0, n_points: 0, first_ray: 0 },
        BatchGpu {
            n_rays: 1 + (r.next_u64() % 5000) as u32,
            n_samples: (r.next_u64() % 3_000_000) as u32 + 40_000_000,
            n_points: (r.next_u64() % 100_000) as u32,
            first_ray: 0,
        },
    ] {
        let b = ctx.storage_init("batch", &[batch]);
        let bind = kernel.bind(ctx, &b);
        ctx.poison(&kernel.args);
        run(|pass| kernel.record(pass, &bind));
        let args: Vec<u32> = ctx.read_all(&kernel.args).unwrap();
        let want = wgnerf::cpu::dispatch_args::dispatch_args(&batch);
        assert_eq!(args.len(), 3 * ENTRIES.len());
        for (i, &(count, g)) in ENTRIES.iter().enumerate() {
            assert_eq!(args[3 * i..3 * i + 3], want[i], "entry {i}");
            assert_eq!(DispatchArgs::offset(count, g), 12 * i as u64);
        }
    }
}
