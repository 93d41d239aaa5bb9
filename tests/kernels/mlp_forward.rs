use wgnerf::cpu;
use wgnerf::gpu::UniformSlots;
use wgnerf::kernels::mlp_forward::{net_uniform, ForwardBuffers, MlpForward};
use wgnerf::kernels::ChunkGpu;
use wgnerf::network::{NetConfig, NetLayout};
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{as_f32, assert_close, ctx, flat4, rng, rounded, run, uniform};

/// Glorot-scaled random weights and random (non-zero) biases, rounded to f32.
pub fn random_params(r: &mut SplitMix64, net: &NetLayout) -> Vec<f64> {
    let mut p = vec![0.0; net.n_params as usize];
    for l in &net.layers {
        let lim = (6.0 / (l.fan_in + l.fan_out) as f64).sqrt() * 1.3;
        for w in &mut p[l.w_off as usize..l.b_off as usize] {
            *w = r.range(-lim, lim);
        }
        for b in &mut p[l.b_off as usize..(l.b_off + l.fan_out) as usize] {
            *b = r.range(-0.3, 0.3);
        }
    }
    rounded(&p)
}

pub fn configs() -> Vec<NetConfig> {
    vec![
        NetConfig::default(),
        wgnerf_tests::with!(
            NetConfig::default(),
            pos_freqs = 2,
            dir_freqs = 1,
            hidden = 32,
            layers = 3,
            skip = 1
        ),
        wgnerf_tests::with!(
            NetConfig::default(),
            pos_freqs = 0,
            dir_freqs = 0,
            hidden = 16,
            layers = 1,
            skip = 0
        ),
    ]
}

fn check(cfg: NetConfig) {
    let ctx = ctx();
    let mut r = rng("mlp_forward");
    let net = cfg.layout().unwrap();
    let n = 75usize; // two full tiles and a partial one
    let params = random_params(&mut r, &net);
    let enc = rounded(&uniform(&mut r, n * net.enc_stride as usize, -1.0, 1.0));
    let chunks = UniformSlots::new(
        ctx,
        "chunks",
        &[ChunkGpu { ray_offset: 0, n_rays: 0, n_samples: n as u32, index: 0 }],
    );
    let net_buf = net_uniform(ctx, &net);
    let p_buf = ctx.storage_init("params", &as_f32(&params));
    let e_buf = ctx.storage_init("enc", &as_f32(&enc));
    let acts = ctx.storage("acts", (n * net.acts_stride as usize * 4) as u64);
    let out = ctx.storage("out", (n * 16) as u64);
    let kernel = MlpForward::new(ctx, &net).unwrap();
    let bind = kernel.bind(
        ctx,
        &ForwardBuffers {
            net: &net_buf,
            chunks: &chunks,
            params: &p_buf,
            enc: &e_buf,
            acts: &acts,
            out: &out,
        },
    );
    ctx.poison(&acts);
    ctx.poison(&out);
    run(|pass| kernel.record(pass, &bind, 0, n as u32));
    let (want_acts, want_out) = cpu::mlp::forward(&net, &params, &enc);
    assert_close("sigma, rgb", &ctx.read_all::<f32>(&out).unwrap(), &flat4(&want_out), 1e-4, 0.1);
    let got_acts = ctx.read_all::<f32>(&acts).unwrap();
    // Compare the columns that hold layer outputs (the row's padding stays unwritten).
    let used = (net.config.layers + 1) * net.config.hidden + net.config.dir_hidden();
    let pick = |v: &[f32]| -> Vec<f32> {
        v.chunks(net.acts_stride as usize).flat_map(|row| row[..used as usize].to_vec()).collect()
    };
    let want: Vec<f64> =
        want_acts.chunks(net.acts_stride as usize).flat_map(|row| row[..used as usize].to_vec()).collect();
    assert_close("activations", &pick(&got_acts), &want, 1e-4, 0.1);
}

#[test]
fn forward_matches_reference() {
    for cfg in configs() {
        check(cfg);
    }
}
