use wgnerf::cpu;
use wgnerf::kernels::adam::{Adam, AdamGpu};
use wgnerf_tests::{as_f32, assert_close, ctx, rng, rounded, run, uniform};

#[test]
fn adam_matches_reference() {
    let ctx = ctx();
    let mut r = rng("adam");
    let n = 3000usize;
    // Parameters start at zero so the result is the update itself, free of the rounding
    // of p + update (the parameters enter only additively).
    let mut p = vec![0.0; n];
    let g = rounded(&uniform(&mut r, n, -0.1, 0.1));
    let mut m = rounded(&uniform(&mut r, n, -0.05, 0.05));
    let mut v: Vec<f64> = rounded(&uniform(&mut r, n, 0.0, 0.01));
    let t = 1 + (r.next_u64() % 2000) as u32;
    let step =
        cpu::adam::AdamStep { lr: r.range(1e-4, 1e-2) as f32 as f64, beta1: 0.9, beta2: 0.999, eps: 1e-8, t };
    let kernel = Adam::new(ctx, n as u32).unwrap();
    kernel.set(ctx, &AdamGpu::at(t, step.lr, step.beta1, step.beta2, step.eps, n as u32));
    let (pb, gb, mb, vb) = (
        ctx.storage_init("p", &as_f32(&p)),
        ctx.storage_init("g", &as_f32(&g)),
        ctx.storage_init("m", &as_f32(&m)),
        ctx.storage_init("v", &as_f32(&v)),
    );
    let bind = kernel.bind(ctx, &pb, &gb, &mb, &vb);
    run(|pass| kernel.record(pass, &bind));
    cpu::adam::step(&mut p, &g, &mut m, &mut v, &step);
    assert_close("m", &ctx.read_all::<f32>(&mb).unwrap(), &m, 1e-4, 1e-2);
    assert_close("v", &ctx.read_all::<f32>(&vb).unwrap(), &v, 1e-4, 1e-2);
    assert_close("update", &ctx.read_all::<f32>(&pb).unwrap(), &p, 1e-4, 1e-2);
}
