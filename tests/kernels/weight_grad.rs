use wgnerf::cpu;
use wgnerf::gpu::UniformSlots;
use wgnerf::kernels::mlp_forward::net_uniform;
use wgnerf::kernels::weight_grad::{WeightGrad, WeightGradBuffers};
use wgnerf::kernels::ChunkGpu;
use wgnerf_tests::{as_f32, assert_close, ctx, rng, rounded, run, uniform};

use super::mlp_forward::configs;

/// Split-K sums over two chunks (the second accumulates) against the reference.
#[test]
fn weight_gradients_match_reference() {
    let ctx = ctx();
    for cfg in configs() {
        let mut r = rng("weight_grad");
        let net = cfg.layout().unwrap();
        let (n0, n1) = (600usize, 170usize); // slices of 256 rows: both chunks end mid-slice
        let data = |r: &mut _, n: usize| {
            (
                rounded(&uniform(r, n * net.acts_stride as usize, -1.0, 1.0)),
                rounded(&uniform(r, n * net.enc_stride as usize, -1.0, 1.0)),
                rounded(&uniform(r, n * net.dz_stride as usize, -1.0, 1.0)),
            )
        };
        let c0 = data(&mut r, n0);
        let c1 = data(&mut r, n1);
        let chunks = UniformSlots::new(
            ctx,
            "chunks",
            &[
                ChunkGpu { ray_offset: 0, n_rays: 0, n_samples: n0 as u32, index: 0 },
                ChunkGpu { ray_offset: 0, n_rays: 0, n_samples: n1 as u32, index: 1 },
            ],
        );
        let net_buf = net_uniform(ctx, &net);
        let kernel = WeightGrad::new(ctx, &net, n0 as u32).unwrap();
        let partials = ctx.storage("partials", kernel.partials_len() * 4);
        let grad = ctx.storage("grad", net.n_params as u64 * 4);
        let mut want = vec![0.0; net.n_params as usize];
        for (i, (acts, enc, dz)) in [c0, c1].iter().enumerate() {
            let a = ctx.storage_init("acts", &as_f32(acts));
            let e = ctx.storage_init("enc", &as_f32(enc));
            let d = ctx.storage_init("dz", &as_f32(dz));
            ctx.poison(&partials);
            let bind = kernel.bind(
                ctx,
                &WeightGradBuffers {
                    net: &net_buf,
                    chunks: &chunks,
                    acts: &a,
                    enc: &e,
                    dz: &d,
                    partials: &partials,
                    grad: &grad,
                },
            );
            run(|pass| {
                kernel.record_partials(pass, &bind, chunks.offset(i));
                kernel.record_reduce(pass, &bind, chunks.offset(i));
            });
            for (w, g) in want.iter_mut().zip(cpu::mlp::weight_grad(&net, acts, enc, dz)) {
                *w += g;
            }
            let label = format!("grad after chunk {i} {cfg:?}");
            assert_close(&label, &ctx.read_all::<f32>(&grad).unwrap(), &want, 1e-4, 0.1);
        }
    }
}
