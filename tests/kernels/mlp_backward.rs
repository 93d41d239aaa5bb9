use wgnerf::cpu;
use wgnerf::gpu::UniformSlots;
use wgnerf::kernels::mlp_backward::{BackwardBuffers, MlpBackward};
use wgnerf::kernels::mlp_forward::net_uniform;
use wgnerf::kernels::ChunkGpu;
use wgnerf_tests::{as_f32, assert_close, ctx, finite_diff, flat4, rng, rounded, run, uniform};

use super::mlp_forward::{configs, random_params};

/// The pre-activation gradients of every layer, against the reference run on the same
/// stored activations; then the chain (with the reference weight gradient) against finite
/// differences of the forward pass.
#[test]
fn backward_matches_reference_and_finite_differences() {
    let ctx = ctx();
    for cfg in configs() {
        let mut r = rng("mlp_backward");
        let net = cfg.layout().unwrap();
        let n = 70usize;
        let params = random_params(&mut r, &net);
        let enc = rounded(&uniform(&mut r, n * net.enc_stride as usize, -1.0, 1.0));
        let (acts, outs) = cpu::mlp::forward(&net, &params, &enc);
        let (acts, outs) =
            (rounded(&acts), outs.iter().map(|o| o.map(|v| v as f32 as f64)).collect::<Vec<_>>());
        let d_out: Vec<[f64; 4]> = (0..n).map(|_| [0; 4].map(|_| r.range(-1.0, 1.0) as f32 as f64)).collect();

        let chunks = UniformSlots::new(
            ctx,
            "chunks",
            &[ChunkGpu { ray_offset: 0, n_rays: 0, n_samples: n as u32, index: 0 }],
        );
        let net_buf = net_uniform(ctx, &net);
        let p_buf = ctx.storage_init("params", &as_f32(&params));
        let a_buf = ctx.storage_init("acts", &as_f32(&acts));
        let o_buf = ctx.storage_init("out", &as_f32(&flat4(&outs)));
        let d_buf = ctx.storage_init("d_out", &as_f32(&flat4(&d_out)));
        let dz = ctx.storage("dz", (n * net.dz_stride as usize * 4) as u64);
        let kernel = MlpBackward::new(ctx, &net).unwrap();
        let bind = kernel.bind(
            ctx,
            &BackwardBuffers {
                net: &net_buf,
                chunks: &chunks,
                params: &p_buf,
                acts: &a_buf,
                out: &o_buf,
                d_out: &d_buf,
                dz: &dz,
            },
        );
        run(|pass| kernel.record(pass, &bind, 0, n as u32));
        let want = cpu::mlp::backward(&net, &params, &acts, &outs, &d_out);
        let got = ctx.read_all::<f32>(&dz).unwrap();
        // Every gradient column, not the row padding.
        let used = net.layers.iter().map(|l| l.dz_off + l.fan_out).max().unwrap() as usize;
        let pick = |v: &[f32]| -> Vec<f32> {
            v.chunks(net.dz_stride as usize).flat_map(|r| r[..used].to_vec()).collect()
        };
        let want_used: Vec<f64> =
            want.chunks(net.dz_stride as usize).flat_map(|r| r[..used].to_vec()).collect();
        assert_close(&format!("dz {cfg:?}"), &pick(&got), &want_used, 1e-4, 0.1);

        // dL/dparams from the GPU's dz, against central differences of
        // L(params) = sum_s d_out_s . (sigma, rgb)_s.
        let got64: Vec<f64> = got.iter().map(|&v| v as f64).collect();
        let grad = cpu::mlp::weight_grad(&net, &acts, &enc, &got64);
        let loss = |p: &[f64]| -> f64 {
            let (_, o) = cpu::mlp::forward(&net, p, &enc);
            o.iter().zip(&d_out).map(|(o, d)| (0..4).map(|c| o[c] * d[c]).sum::<f64>()).sum()
        };
        let scale = grad.iter().map(|g| g.abs()).fold(0.0, f64::max);
        for l in &net.layers {
            for idx in [l.w_off, l.w_off + l.fan_in * l.fan_out / 2, l.b_off] {
                // A small step: a larger one would cross some ReLU kink among the samples.
                let fd = finite_diff(&params, idx as usize, 1e-7, loss);
                let g = grad[idx as usize];
                assert!(
                    (fd - g).abs() <= 1e-3 * (fd.abs() + 1e-3 * scale),
                    "{} param {idx}: backward {g} vs finite difference {fd}",
                    l.name
                );
            }
        }
    }
}
